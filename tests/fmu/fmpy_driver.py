"""Runs an FMU in fmpy for tests/fmu.rs (an FMI client independent of hmcc).

  validate FMU                                   print the problems fmpy finds, one per line
  simulate FMU CS|ME OUT.csv VARS STEP           simulate_fmu with the FMU's default experiment,
                                                 recording VARS (comma-separated) every STEP s
  replay FMU VAR                                 co-simulate to 0.5 s in 1 ms steps, save the FMU
                                                 state, go on to 1 s; restore the state and go on
                                                 to 1 s again; reset and run 0..1 s; print VAR at
                                                 1 s of the three runs
  rig FMU OUT.csv STEP                           co-simulate ClutchRig, setting the input `cmd`
                                                 before every step: 0 before 0.2 s, then a ramp
                                                 to 1 over 0.1 s; writes time,cmd,J1.w,J2.w,w_out
  tune FMU                                       Tunable: co-simulate to 0.5 s, set rate = 3, go
                                                 on to 1 s, try to set tStep; then as model
                                                 exchange try rate in continuous-time mode and
                                                 in event mode. Prints one `key value` a line;
                                                 refused calls print their status and the
                                                 message the FMU logged
"""
import csv
import sys

import fmpy
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu


def write(path, names, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        w.writerows(rows)


def simulate(fmu, kind, out, names, step):
    result = fmpy.simulate_fmu(
        fmu,
        fmi_type="CoSimulation" if kind == "CS" else "ModelExchange",
        output=names,
        output_interval=step,
    )
    columns = [result["time"]] + [result[n] for n in names]
    write(out, ["time"] + names, zip(*columns))


def command(t):
    return min(1.0, max(0.0, (t - 0.2) / 0.1))


def rig(fmu, out, step):
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="rig")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    names = ["J1.w", "J2.w", "w_out"]
    refs = [vr[n] for n in names]
    rows = []
    n = round(1.0 / step)
    for k in range(n + 1):
        t = k * step
        u = command(t)
        slave.setReal([vr["cmd"]], [u])
        rows.append([t, u] + slave.getReal(refs))
        if k < n:
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
    slave.terminate()
    slave.freeInstance()
    write(out, ["time", "cmd"] + names, rows)


def replay(fmu, var):
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}[var]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="replay")
    slave.instantiate()

    def start():
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()

    def run(k0, k1):
        for k in range(k0, k1):
            slave.doStep(currentCommunicationPoint=k * 0.001, communicationStepSize=0.001)
        return slave.getReal([vr])[0]

    start()
    run(0, 500)
    state = slave.getFMUstate()
    first = run(500, 1000)
    slave.setFMUstate(state)
    second = run(500, 1000)
    slave.freeFMUstate(state)
    slave.reset()
    start()
    third = run(0, 1000)
    slave.terminate()
    slave.freeInstance()
    print(repr(first), repr(second), repr(third))


def tune(fmu):
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for name in ["rate", "gain", "tStep"]:
        v = next(v for v in md.modelVariables if v.name == name)
        print(f"variability.{name}", v.variability)
    logged = []

    def logger(component, instance, status, category, message):
        logged.append(message.decode("utf-8"))

    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
        fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, FMU2Model
    from fmpy.fmi1 import FMICallException
    from fmpy import calloc, free
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(logger)
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def attempt(key, call):
        logged.clear()
        try:
            call()
            print(key, "ok")
        except FMICallException as e:
            print(key, f"status={e.status}", " | ".join(logged))

    unzipped = extract(fmu)
    cs = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cs")
    cs.instantiate(callbacks=callbacks)
    cs.setupExperiment(startTime=0.0)
    cs.enterInitializationMode()
    cs.exitInitializationMode()
    h = 0.01
    for k in range(50):
        cs.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    print("cs.x_half", repr(cs.getReal([vr["x"]])[0]))
    attempt("cs.set_rate", lambda: cs.setReal([vr["rate"]], [3.0]))
    print("cs.gain_after_set", repr(cs.getReal([vr["gain"]])[0]))
    for k in range(50, 100):
        cs.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    x, y, u = cs.getReal([vr["x"], vr["y"], vr["u"]])
    print("cs.x_end", repr(x))
    print("cs.y_end", repr(y))
    print("cs.u_end", repr(u))
    attempt("cs.set_tStep", lambda: cs.setReal([vr["tStep"]], [0.5]))
    cs.terminate()
    cs.freeInstance()

    me = FMU2Model(guid=md.guid, unzipDirectory=unzipped,
                   modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me")
    me.instantiate(callbacks=callbacks)
    me.setupExperiment(startTime=0.0)
    me.enterInitializationMode()
    me.exitInitializationMode()
    me.newDiscreteStates()
    me.enterContinuousTimeMode()
    attempt("me.set_rate_continuous", lambda: me.setReal([vr["rate"]], [3.0]))
    me.enterEventMode()
    attempt("me.set_rate_event", lambda: me.setReal([vr["rate"]], [3.0]))
    me.newDiscreteStates()
    me.enterContinuousTimeMode()
    from ctypes import c_double
    dx = (c_double * 1)()
    me.getDerivatives(dx, 1)
    print("me.derivative", repr(dx[0]))
    print("me.gain", repr(me.getReal([vr["gain"]])[0]))
    me.terminate()
    me.freeInstance()


def main():
    what = sys.argv[1]
    if what == "validate":
        for p in validate_fmu(sys.argv[2]):
            print(p)
    elif what == "simulate":
        simulate(sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5].split(","), float(sys.argv[6]))
    elif what == "replay":
        replay(sys.argv[2], sys.argv[3])
    elif what == "tune":
        tune(sys.argv[2])
    elif what == "rig":
        rig(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    else:
        sys.exit(f"unknown action {what}")


if __name__ == "__main__":
    main()
