//! The FMI 2.0 C interface: every `fmi2*` function of model exchange and co-simulation.
//!
//! Contract: each function checks its pointers, runs the [`Instance`] method inside
//! `catch_unwind` (a panic becomes `fmi2Fatal`, never an unwind into C) and logs failures
//! through the master's logger callback (category `logError`; `logInfo` messages only when
//! logging is on). Functions hmcc does not provide (directional and input derivatives,
//! serialized states, strings) log why and return `fmi2Error`.

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use crate::data::FmuModel;
use crate::instance::{Instance, Kind, SavedState, StepOutcome};

type Status = c_int;
const OK: Status = 0;
const DISCARD: Status = 2;
const ERROR: Status = 3;
const FATAL: Status = 4;

type Logger =
    unsafe extern "C" fn(*mut c_void, *const c_char, Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    logger: Option<Logger>,
    allocate: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    free: Option<unsafe extern "C" fn(*mut c_void)>,
    step_finished: Option<unsafe extern "C" fn(*mut c_void, Status)>,
    environment: *mut c_void,
}

/// `fmi2EventInfo`.
#[repr(C)]
pub struct EventInfo {
    new_discrete_states_needed: c_int,
    terminate_simulation: c_int,
    nominals_changed: c_int,
    values_changed: c_int,
    next_event_time_defined: c_int,
    next_event_time: f64,
}

/// An instance with the master's callbacks.
struct Component {
    instance: Instance,
    logger: Option<Logger>,
    environment: *mut c_void,
}

impl Component {
    fn log(&self, status: Status, category: &str, message: &str) {
        if status == OK && !self.instance.logging {
            return;
        }
        let Some(logger) = self.logger else { return };
        let name = CString::new(self.instance.name.replace('\0', "")).unwrap_or_default();
        let cat = CString::new(category).unwrap_or_default();
        // the message is the printf format itself, with its '%' escaped: a master that
        // formats it prints the text, and one that cannot read C varargs (fmpy's Python
        // logger) still shows it rather than a bare "%s"
        let msg = CString::new(message.replace('\0', "").replace('%', "%%")).unwrap_or_default();
        // SAFETY: the master's logger takes a printf format; this one has no conversions.
        unsafe {
            logger(
                self.environment,
                name.as_ptr(),
                status,
                cat.as_ptr(),
                msg.as_ptr(),
            )
        };
    }
}

/// Runs `f` on the component behind `c`, mapping errors to `fmi2Error` and panics to
/// `fmi2Fatal`.
fn with(
    c: *mut c_void,
    call: &str,
    f: impl FnOnce(&mut Component) -> Result<Status, String>,
) -> Status {
    if c.is_null() {
        return ERROR;
    }
    // SAFETY: a non-null component is a pointer returned by fmi2Instantiate and not yet freed.
    let comp = unsafe { &mut *(c as *mut Component) };
    match catch_unwind(AssertUnwindSafe(|| f(comp))) {
        Ok(Ok(status)) => status,
        Ok(Err(msg)) => {
            comp.log(ERROR, "logError", &format!("{call}: {msg}"));
            ERROR
        }
        Err(_) => {
            comp.log(
                FATAL,
                "logError",
                &format!("{call}: internal error (panic)"),
            );
            FATAL
        }
    }
}

/// The slice behind a C array, or an error for a null pointer with a positive length.
///
/// # Safety
/// `p` must point to `n` readable values when not null.
unsafe fn slice<'a, T>(p: *const T, n: usize) -> Result<&'a [T], String> {
    if n == 0 {
        Ok(&[])
    } else if p.is_null() {
        Err("null array".into())
    } else {
        Ok(std::slice::from_raw_parts(p, n))
    }
}

/// The mutable slice behind a C array.
///
/// # Safety
/// `p` must point to `n` writable values when not null.
unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Result<&'a mut [T], String> {
    if n == 0 {
        Ok(&mut [])
    } else if p.is_null() {
        Err("null array".into())
    } else {
        Ok(std::slice::from_raw_parts_mut(p, n))
    }
}

fn c_str(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        // SAFETY: FMI strings are NUL-terminated.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// The directory of a `file:` resource location.
fn resource_dir(location: &str) -> Result<PathBuf, String> {
    // `file:///p`, `file://localhost/p` and `file:/p` name the local path `/p`.
    let path = location
        .strip_prefix("file://localhost")
        .or_else(|| location.strip_prefix("file://"))
        .or_else(|| location.strip_prefix("file:"))
        .filter(|p| p.starts_with('/'))
        .ok_or_else(|| format!("resource location `{location}` is not a local file URI"))?;
    let decoded = percent_encoding::percent_decode_str(path)
        .decode_utf8()
        .map_err(|e| format!("resource location `{location}` is not UTF-8: {e}"))?;
    Ok(PathBuf::from(decoded.as_ref()))
}

fn load_model(location: &str, guid: &str) -> Result<FmuModel, String> {
    let dir = resource_dir(location)?;
    let path = dir.join("model.bin");
    let bytes = std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    // Deep expression trees recurse while decoding and compiling: use a large stack.
    let model = std::thread::Builder::new()
        .stack_size(256 << 20)
        .spawn(move || FmuModel::from_bytes(&bytes))
        .map_err(|e| format!("cannot start a thread: {e}"))?
        .join()
        .map_err(|_| "decoding the model data failed".to_string())??;
    if model.guid != guid {
        return Err(format!(
            "GUID {guid} does not match the model data ({})",
            model.guid
        ));
    }
    Ok(model)
}

/// `fmi2GetTypesPlatform`.
#[no_mangle]
pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
    c"default".as_ptr()
}

/// `fmi2GetVersion`.
#[no_mangle]
pub extern "C" fn fmi2GetVersion() -> *const c_char {
    c"2.0".as_ptr()
}

/// `fmi2Instantiate`.
///
/// # Safety
/// The arguments follow the FMI 2.0 standard.
#[no_mangle]
pub unsafe extern "C" fn fmi2Instantiate(
    name: *const c_char,
    kind: c_int,
    guid: *const c_char,
    resources: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> *mut c_void {
    let (logger, environment) = if functions.is_null() {
        (None, std::ptr::null_mut())
    } else {
        ((*functions).logger, (*functions).environment)
    };
    let name = c_str(name);
    let result = catch_unwind(AssertUnwindSafe(|| {
        let kind = match kind {
            0 => Kind::ModelExchange,
            1 => Kind::CoSimulation,
            k => return Err(format!("unknown FMU type {k}")),
        };
        let model = load_model(&c_str(resources), &c_str(guid))?;
        Instance::new(name.clone(), kind, logging_on != 0, model)
    }));
    let message = match result {
        Ok(Ok(instance)) => {
            let comp = Box::new(Component {
                instance,
                logger,
                environment,
            });
            return Box::into_raw(comp) as *mut c_void;
        }
        Ok(Err(msg)) => msg,
        Err(_) => "internal error (panic)".to_string(),
    };
    if let Some(logger) = logger {
        let n = CString::new(name).unwrap_or_default();
        // the text is the format, '%' escaped (see `Component::log`)
        let m = CString::new(format!("fmi2Instantiate: {message}").replace('%', "%%"))
            .unwrap_or_default();
        logger(
            environment,
            n.as_ptr(),
            ERROR,
            c"logError".as_ptr(),
            m.as_ptr(),
        );
    }
    std::ptr::null_mut()
}

/// `fmi2FreeInstance`.
///
/// # Safety
/// `c` comes from `fmi2Instantiate` and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeInstance(c: *mut c_void) {
    if !c.is_null() {
        let comp = Box::from_raw(c as *mut Component);
        let _ = catch_unwind(AssertUnwindSafe(move || drop(comp)));
    }
}

/// `fmi2SetDebugLogging`.
#[no_mangle]
pub extern "C" fn fmi2SetDebugLogging(
    c: *mut c_void,
    on: c_int,
    _n: usize,
    _categories: *const *const c_char,
) -> Status {
    with(c, "fmi2SetDebugLogging", |comp| {
        comp.instance.logging = on != 0;
        Ok(OK)
    })
}

/// `fmi2SetupExperiment`.
#[no_mangle]
pub extern "C" fn fmi2SetupExperiment(
    c: *mut c_void,
    tolerance_defined: c_int,
    tolerance: f64,
    start: f64,
    _stop_defined: c_int,
    _stop: f64,
) -> Status {
    with(c, "fmi2SetupExperiment", |comp| {
        let tol = (tolerance_defined != 0 && tolerance > 0.0).then_some(tolerance);
        comp.instance.setup(tol, start);
        Ok(OK)
    })
}

/// `fmi2EnterInitializationMode`.
#[no_mangle]
pub extern "C" fn fmi2EnterInitializationMode(c: *mut c_void) -> Status {
    with(c, "fmi2EnterInitializationMode", |comp| {
        comp.instance.enter_initialization().map(|()| OK)
    })
}

/// `fmi2ExitInitializationMode`.
#[no_mangle]
pub extern "C" fn fmi2ExitInitializationMode(c: *mut c_void) -> Status {
    with(c, "fmi2ExitInitializationMode", |comp| {
        comp.instance.exit_initialization()?;
        comp.log(OK, "logInfo", "initialized");
        Ok(OK)
    })
}

/// `fmi2Terminate`.
#[no_mangle]
pub extern "C" fn fmi2Terminate(c: *mut c_void) -> Status {
    with(c, "fmi2Terminate", |comp| {
        comp.instance.phase = crate::instance::Phase::Terminated;
        Ok(OK)
    })
}

/// `fmi2Reset`.
#[no_mangle]
pub extern "C" fn fmi2Reset(c: *mut c_void) -> Status {
    with(c, "fmi2Reset", |comp| {
        comp.instance.reset();
        Ok(OK)
    })
}

fn get_values<T>(
    c: *mut c_void,
    call: &str,
    vr: *const c_uint,
    n: usize,
    out: *mut T,
    convert: impl Fn(f64) -> T,
) -> Status {
    with(c, call, |comp| {
        // SAFETY: the master passes `n` references and room for `n` values.
        let (vr, out) = unsafe { (slice(vr, n)?, slice_mut(out, n)?) };
        for (r, o) in vr.iter().zip(out.iter_mut()) {
            *o = convert(comp.instance.get(*r)?);
        }
        Ok(OK)
    })
}

fn set_values<T: Copy>(
    c: *mut c_void,
    call: &str,
    vr: *const c_uint,
    n: usize,
    values: *const T,
    convert: impl Fn(T) -> f64,
) -> Status {
    with(c, call, |comp| {
        // SAFETY: the master passes `n` references and `n` values.
        let (vr, values) = unsafe { (slice(vr, n)?, slice(values, n)?) };
        for (r, v) in vr.iter().zip(values) {
            comp.instance.set(*r, convert(*v))?;
        }
        Ok(OK)
    })
}

/// `fmi2GetReal`.
#[no_mangle]
pub extern "C" fn fmi2GetReal(c: *mut c_void, vr: *const c_uint, n: usize, v: *mut f64) -> Status {
    get_values(c, "fmi2GetReal", vr, n, v, |x| x)
}

/// `fmi2GetInteger`.
#[no_mangle]
pub extern "C" fn fmi2GetInteger(
    c: *mut c_void,
    vr: *const c_uint,
    n: usize,
    v: *mut c_int,
) -> Status {
    get_values(c, "fmi2GetInteger", vr, n, v, |x| x.round() as c_int)
}

/// `fmi2GetBoolean`.
#[no_mangle]
pub extern "C" fn fmi2GetBoolean(
    c: *mut c_void,
    vr: *const c_uint,
    n: usize,
    v: *mut c_int,
) -> Status {
    get_values(c, "fmi2GetBoolean", vr, n, v, |x| c_int::from(x != 0.0))
}

/// `fmi2SetReal`.
#[no_mangle]
pub extern "C" fn fmi2SetReal(
    c: *mut c_void,
    vr: *const c_uint,
    n: usize,
    v: *const f64,
) -> Status {
    set_values(c, "fmi2SetReal", vr, n, v, |x| x)
}

/// `fmi2SetInteger`.
#[no_mangle]
pub extern "C" fn fmi2SetInteger(
    c: *mut c_void,
    vr: *const c_uint,
    n: usize,
    v: *const c_int,
) -> Status {
    set_values(c, "fmi2SetInteger", vr, n, v, f64::from)
}

/// `fmi2SetBoolean`.
#[no_mangle]
pub extern "C" fn fmi2SetBoolean(
    c: *mut c_void,
    vr: *const c_uint,
    n: usize,
    v: *const c_int,
) -> Status {
    set_values(c, "fmi2SetBoolean", vr, n, v, |b| {
        if b != 0 {
            1.0
        } else {
            0.0
        }
    })
}

fn unsupported(c: *mut c_void, call: &str, what: &str) -> Status {
    with(c, call, |_| Err(format!("not supported: {what}")))
}

/// `fmi2GetString` (the models have no String variables).
#[no_mangle]
pub extern "C" fn fmi2GetString(
    c: *mut c_void,
    _vr: *const c_uint,
    n: usize,
    _v: *mut *const c_char,
) -> Status {
    if n == 0 {
        return OK;
    }
    unsupported(c, "fmi2GetString", "the model has no String variables")
}

/// `fmi2SetString` (the models have no String variables).
#[no_mangle]
pub extern "C" fn fmi2SetString(
    c: *mut c_void,
    _vr: *const c_uint,
    n: usize,
    _v: *const *const c_char,
) -> Status {
    if n == 0 {
        return OK;
    }
    unsupported(c, "fmi2SetString", "the model has no String variables")
}

/// `fmi2GetFMUstate`.
///
/// # Safety
/// `state` points to a writable state pointer.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Status {
    with(c, "fmi2GetFMUstate", |comp| {
        if state.is_null() {
            return Err("null state pointer".into());
        }
        let saved = Box::new(comp.instance.save());
        if !(*state).is_null() {
            drop(Box::from_raw(*state as *mut SavedState));
        }
        *state = Box::into_raw(saved) as *mut c_void;
        Ok(OK)
    })
}

/// `fmi2SetFMUstate`.
///
/// # Safety
/// `state` comes from `fmi2GetFMUstate` of this FMU.
#[no_mangle]
pub unsafe extern "C" fn fmi2SetFMUstate(c: *mut c_void, state: *mut c_void) -> Status {
    with(c, "fmi2SetFMUstate", |comp| {
        if state.is_null() {
            return Err("null state".into());
        }
        comp.instance
            .restore(&*(state as *const SavedState))
            .map(|()| OK)
    })
}

/// `fmi2FreeFMUstate`.
///
/// # Safety
/// `state` points to a state pointer from `fmi2GetFMUstate` (or null).
#[no_mangle]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: *mut c_void, state: *mut *mut c_void) -> Status {
    with(c, "fmi2FreeFMUstate", |_| {
        if !state.is_null() && !(*state).is_null() {
            drop(Box::from_raw(*state as *mut SavedState));
            *state = std::ptr::null_mut();
        }
        Ok(OK)
    })
}

/// `fmi2SerializedFMUstateSize` (not supported: `canSerializeFMUstate` is false).
#[no_mangle]
pub extern "C" fn fmi2SerializedFMUstateSize(
    c: *mut c_void,
    _s: *mut c_void,
    _size: *mut usize,
) -> Status {
    unsupported(c, "fmi2SerializedFMUstateSize", "serialized FMU states")
}

/// `fmi2SerializeFMUstate` (not supported).
#[no_mangle]
pub extern "C" fn fmi2SerializeFMUstate(
    c: *mut c_void,
    _s: *mut c_void,
    _bytes: *mut c_char,
    _size: usize,
) -> Status {
    unsupported(c, "fmi2SerializeFMUstate", "serialized FMU states")
}

/// `fmi2DeSerializeFMUstate` (not supported).
#[no_mangle]
pub extern "C" fn fmi2DeSerializeFMUstate(
    c: *mut c_void,
    _bytes: *const c_char,
    _size: usize,
    _s: *mut *mut c_void,
) -> Status {
    unsupported(c, "fmi2DeSerializeFMUstate", "serialized FMU states")
}

/// `fmi2GetDirectionalDerivative` (not supported: `providesDirectionalDerivative` is false).
#[no_mangle]
pub extern "C" fn fmi2GetDirectionalDerivative(
    c: *mut c_void,
    _u: *const c_uint,
    _nu: usize,
    _z: *const c_uint,
    _nz: usize,
    _dv: *const f64,
    _out: *mut f64,
) -> Status {
    unsupported(c, "fmi2GetDirectionalDerivative", "directional derivatives")
}

// Co-simulation.

/// `fmi2SetRealInputDerivatives` (not supported: `canInterpolateInputs` is false).
#[no_mangle]
pub extern "C" fn fmi2SetRealInputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _n: usize,
    _order: *const c_int,
    _v: *const f64,
) -> Status {
    unsupported(
        c,
        "fmi2SetRealInputDerivatives",
        "input derivatives (inputs are held over a step)",
    )
}

/// `fmi2GetRealOutputDerivatives` (not supported: `maxOutputDerivativeOrder` is 0).
#[no_mangle]
pub extern "C" fn fmi2GetRealOutputDerivatives(
    c: *mut c_void,
    _vr: *const c_uint,
    _n: usize,
    _order: *const c_int,
    _v: *mut f64,
) -> Status {
    unsupported(c, "fmi2GetRealOutputDerivatives", "output derivatives")
}

/// `fmi2DoStep`.
#[no_mangle]
pub extern "C" fn fmi2DoStep(c: *mut c_void, t: f64, h: f64, _no_prior_state: c_int) -> Status {
    with(c, "fmi2DoStep", |comp| {
        match comp.instance.do_step(t, h)? {
            StepOutcome::Done => Ok(OK),
            StepOutcome::Terminated(msg) => {
                comp.log(OK, "logInfo", &format!("terminate: {msg}"));
                Ok(DISCARD)
            }
        }
    })
}

/// `fmi2CancelStep` (steps are synchronous: nothing to cancel).
#[no_mangle]
pub extern "C" fn fmi2CancelStep(c: *mut c_void) -> Status {
    unsupported(c, "fmi2CancelStep", "asynchronous steps")
}

/// `fmi2GetStatus`.
///
/// # Safety
/// `v` points to a writable status.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetStatus(c: *mut c_void, kind: c_int, v: *mut Status) -> Status {
    with(c, "fmi2GetStatus", |_| {
        if kind != 0 || v.is_null() {
            return Err(format!("status kind {kind} is not available"));
        }
        *v = OK;
        Ok(OK)
    })
}

/// `fmi2GetRealStatus` (`fmi2LastSuccessfulTime`).
///
/// # Safety
/// `v` points to a writable real.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetRealStatus(c: *mut c_void, kind: c_int, v: *mut f64) -> Status {
    with(c, "fmi2GetRealStatus", |comp| {
        if kind != 2 || v.is_null() {
            return Err(format!("status kind {kind} is not a real status"));
        }
        *v = comp.instance.last_time();
        Ok(OK)
    })
}

/// `fmi2GetIntegerStatus` (no integer status exists).
#[no_mangle]
pub extern "C" fn fmi2GetIntegerStatus(c: *mut c_void, kind: c_int, _v: *mut c_int) -> Status {
    unsupported(
        c,
        "fmi2GetIntegerStatus",
        &format!("integer status kind {kind}"),
    )
}

/// `fmi2GetBooleanStatus` (`fmi2Terminated`).
///
/// # Safety
/// `v` points to a writable Boolean.
#[no_mangle]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: *mut c_void,
    kind: c_int,
    v: *mut c_int,
) -> Status {
    with(c, "fmi2GetBooleanStatus", |comp| {
        if kind != 3 || v.is_null() {
            return Err(format!("status kind {kind} is not a Boolean status"));
        }
        *v = c_int::from(comp.instance.terminated_by_model());
        Ok(OK)
    })
}

/// `fmi2GetStringStatus` (no string status exists).
#[no_mangle]
pub extern "C" fn fmi2GetStringStatus(
    c: *mut c_void,
    kind: c_int,
    _v: *mut *const c_char,
) -> Status {
    unsupported(
        c,
        "fmi2GetStringStatus",
        &format!("string status kind {kind}"),
    )
}

// Model exchange.

/// `fmi2EnterEventMode`.
#[no_mangle]
pub extern "C" fn fmi2EnterEventMode(c: *mut c_void) -> Status {
    with(c, "fmi2EnterEventMode", |comp| {
        comp.instance.enter_event_mode().map(|()| OK)
    })
}

/// `fmi2NewDiscreteStates`.
///
/// # Safety
/// `info` points to a writable `fmi2EventInfo`.
#[no_mangle]
pub unsafe extern "C" fn fmi2NewDiscreteStates(c: *mut c_void, info: *mut EventInfo) -> Status {
    with(c, "fmi2NewDiscreteStates", |comp| {
        if info.is_null() {
            return Err("null event info".into());
        }
        let (changed, terminate, next) = comp.instance.new_discrete_states()?;
        let info = &mut *info;
        info.new_discrete_states_needed = 0;
        info.terminate_simulation = c_int::from(terminate);
        info.nominals_changed = 0;
        info.values_changed = c_int::from(changed);
        info.next_event_time_defined = c_int::from(next.is_some());
        info.next_event_time = next.unwrap_or(0.0);
        Ok(OK)
    })
}

/// `fmi2EnterContinuousTimeMode`.
#[no_mangle]
pub extern "C" fn fmi2EnterContinuousTimeMode(c: *mut c_void) -> Status {
    with(c, "fmi2EnterContinuousTimeMode", |comp| {
        comp.instance.enter_continuous_mode().map(|()| OK)
    })
}

/// `fmi2CompletedIntegratorStep`.
///
/// # Safety
/// `enter_event` and `terminate` point to writable Booleans.
#[no_mangle]
pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
    c: *mut c_void,
    _no_prior_state: c_int,
    enter_event: *mut c_int,
    terminate: *mut c_int,
) -> Status {
    with(c, "fmi2CompletedIntegratorStep", |comp| {
        if enter_event.is_null() || terminate.is_null() {
            return Err("null output pointer".into());
        }
        let (event, term) = comp.instance.completed_step()?;
        *enter_event = c_int::from(event);
        *terminate = c_int::from(term);
        Ok(OK)
    })
}

/// `fmi2SetTime`.
#[no_mangle]
pub extern "C" fn fmi2SetTime(c: *mut c_void, t: f64) -> Status {
    with(c, "fmi2SetTime", |comp| {
        comp.instance.set_time(t).map(|()| OK)
    })
}

/// `fmi2SetContinuousStates`.
#[no_mangle]
pub extern "C" fn fmi2SetContinuousStates(c: *mut c_void, x: *const f64, n: usize) -> Status {
    with(c, "fmi2SetContinuousStates", |comp| {
        // SAFETY: the master passes `n` states.
        let x = unsafe { slice(x, n)? };
        comp.instance.set_states(x).map(|()| OK)
    })
}

fn copy_out(
    c: *mut c_void,
    call: &str,
    out: *mut f64,
    n: usize,
    f: impl FnOnce(&mut Instance) -> Result<Vec<f64>, String>,
) -> Status {
    with(c, call, |comp| {
        let v = f(&mut comp.instance)?;
        if v.len() != n {
            return Err(format!("{n} values asked for, the model has {}", v.len()));
        }
        // SAFETY: the master passes room for `n` values.
        unsafe { slice_mut(out, n)? }.copy_from_slice(&v);
        Ok(OK)
    })
}

/// `fmi2GetDerivatives`.
#[no_mangle]
pub extern "C" fn fmi2GetDerivatives(c: *mut c_void, dx: *mut f64, n: usize) -> Status {
    copy_out(c, "fmi2GetDerivatives", dx, n, Instance::derivatives)
}

/// `fmi2GetEventIndicators`.
#[no_mangle]
pub extern "C" fn fmi2GetEventIndicators(c: *mut c_void, g: *mut f64, n: usize) -> Status {
    copy_out(c, "fmi2GetEventIndicators", g, n, Instance::indicators)
}

/// `fmi2GetContinuousStates`.
#[no_mangle]
pub extern "C" fn fmi2GetContinuousStates(c: *mut c_void, x: *mut f64, n: usize) -> Status {
    copy_out(c, "fmi2GetContinuousStates", x, n, Instance::states)
}

/// `fmi2GetNominalsOfContinuousStates`.
#[no_mangle]
pub extern "C" fn fmi2GetNominalsOfContinuousStates(
    c: *mut c_void,
    x: *mut f64,
    n: usize,
) -> Status {
    copy_out(
        c,
        "fmi2GetNominalsOfContinuousStates",
        x,
        n,
        Instance::nominals,
    )
}
