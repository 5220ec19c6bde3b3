//! `hmcc fmu`: the exported FMUs checked by an independent FMI 2.0 client, fmpy (PyPI).
//!
//! fmpy is installed once into a virtual environment under the build directory
//! (`target/tmp/fmpy-venv`, from `/usr/bin/python3 -m venv`). When that fails because no
//! package registry is reachable, every test here prints why and passes without checking;
//! any other failure fails the test. `tests/fmu/fmpy_driver.py` runs fmpy: validation,
//! `simulate_fmu` (co-simulation, and model exchange with fmpy's CVode) and a rig loop that
//! sets an input before every `fmi2DoStep`.

mod common;

use common::{root, wait_limited};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::Duration;

use hmcc_runtime::metrics::{shift_quality, ShiftQualitySpec, SpeedUnit};
use hmcc_runtime::result::{Column, ColumnKind, SimResult, SimStats};

/// Longest an hmcc or fmpy run of these tests may take (the model-exchange run of hm1_switch
/// takes minutes on a loaded machine with a debug build).
const LIMIT: Duration = Duration::from_secs(1200);

/// Runs `c` with the time limit, capturing its output.
fn output(c: &mut Command, what: &str) -> Output {
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {what}: {e}"));
    wait_limited(child, LIMIT, what)
}

fn work_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("fmu")
        .join(name);
    std::fs::create_dir_all(&d).expect("create the test directory");
    d
}

/// The venv's python with fmpy, or `None` (reason printed) when PyPI cannot be reached.
fn fmpy() -> Option<&'static Path> {
    static PYTHON: OnceLock<Option<PathBuf>> = OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fmpy-venv");
            let python = venv.join("bin").join("python");
            let has_fmpy = |p: &Path| {
                Command::new(p)
                    .args(["-c", "import fmpy"])
                    .status()
                    .is_ok_and(|s| s.success())
            };
            if has_fmpy(&python) {
                return Some(python);
            }
            let made = Command::new("/usr/bin/python3")
                .args(["-m", "venv"])
                .arg(&venv)
                .status()
                .expect("run /usr/bin/python3 -m venv");
            assert!(
                made.success(),
                "python3 -m venv failed (install python3-venv)"
            );
            let pip = Command::new(venv.join("bin").join("pip"))
                .args(["install", "--quiet", "fmpy"])
                .output()
                .expect("run pip");
            if !pip.status.success() {
                let err = String::from_utf8_lossy(&pip.stderr);
                let offline = [
                    "Network",
                    "connection",
                    "resolve",
                    "Temporary failure",
                    "No matching distribution",
                ]
                .iter()
                .any(|w| err.contains(w));
                assert!(offline, "pip install fmpy failed:\n{err}");
                eprintln!(
                    "SKIPPED: fmpy cannot be installed, no package registry reachable:\n{err}"
                );
                return None;
            }
            assert!(has_fmpy(&python), "fmpy installed but cannot be imported");
            Some(python)
        })
        .as_deref()
}

fn driver(python: &Path, args: &[&str]) -> String {
    let out = output(
        Command::new(python)
            .arg(root().join("tests/fmu/fmpy_driver.py"))
            .args(args),
        "the fmpy driver",
    );
    assert!(
        out.status.success(),
        "fmpy driver {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn hmcc(args: &[&str]) {
    let out = output(
        Command::new(env!("CARGO_BIN_EXE_hmcc"))
            .current_dir(root())
            .args(args),
        "hmcc",
    );
    assert!(
        out.status.success(),
        "hmcc {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Exports `model` and checks that fmpy's validation finds no problem.
fn export_valid(python: &Path, model: &str, kind: &str, fmu: &Path) {
    hmcc(&["fmu", model, "--kind", kind, "-o", fmu.to_str().unwrap()]);
    let problems = driver(python, &["validate", fmu.to_str().unwrap()]);
    assert!(
        problems.trim().is_empty(),
        "fmpy validation of {model}:\n{problems}"
    );
}

/// A CSV with a header of (possibly quoted) names.
struct Table {
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Table {
    fn read(path: &Path) -> Table {
        let text = std::fs::read_to_string(path).expect("read a CSV");
        let mut lines = text.lines();
        let names = lines
            .next()
            .expect("a header")
            .split(',')
            .map(|s| s.trim_matches('"').to_string())
            .collect();
        let rows = lines
            .filter(|l| !l.is_empty())
            .map(|l| l.split(',').map(|x| x.parse().expect("a number")).collect())
            .collect();
        Table { names, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.names))
    }

    /// Linear interpolation of column `c` at `t` (right-hand value at a duplicated instant).
    fn at(&self, c: usize, t: f64) -> f64 {
        let i = self.rows.partition_point(|r| r[0] <= t).max(1);
        let (a, b) = (&self.rows[i - 1], &self.rows[i.min(self.rows.len() - 1)]);
        if b[0] == a[0] {
            return a[c];
        }
        a[c] + (b[c] - a[c]) * (t - a[0]) / (b[0] - a[0])
    }

    /// Instants that appear twice (hmcc writes event instants before and after).
    fn events(&self) -> Vec<f64> {
        self.rows
            .windows(2)
            .filter(|w| w[0][0] == w[1][0])
            .map(|w| w[0][0])
            .collect()
    }

    /// A result with these columns, for the shift-quality metrics.
    fn result(&self) -> SimResult {
        SimResult {
            model: "fmu".into(),
            columns: self.names[1..]
                .iter()
                .map(|n| Column {
                    name: n.clone(),
                    unit: None,
                    description: None,
                    kind: ColumnKind::Variable,
                    repeats: None,
                })
                .collect(),
            time: self.rows.iter().map(|r| r[0]).collect(),
            data: self.rows.iter().map(|r| r[1..].to_vec()).collect(),
            event_times: Vec::new(),
            stats: SimStats::default(),
            bound_violations: Vec::new(),
            terminated: None,
        }
    }
}

/// Largest |difference| of `cols` between two tables on a grid, outside `guard` s of an event.
fn max_difference(a: &Table, b: &Table, cols: &[&str], t_end: f64, step: f64, guard: f64) -> f64 {
    let events = a.events();
    let n = (t_end / step).round() as usize;
    let mut worst = 0.0f64;
    for k in 0..=n {
        let t = k as f64 * step;
        if events.iter().any(|e| (t - e).abs() < guard) {
            continue;
        }
        for c in cols {
            let d = (a.at(a.col(c), t) - b.at(b.col(c), t)).abs();
            worst = worst.max(d);
        }
    }
    worst
}

#[test]
fn coupled_clutches_matches_simulate_in_co_simulation_and_model_exchange() {
    let Some(py) = fmpy() else { return };
    let dir = work_dir("coupled_clutches");
    let fmu = dir.join("CoupledClutches.fmu");
    export_valid(py, "models/coupled_clutches.hmc", "both", &fmu);
    let reference = dir.join("ref.csv");
    let vars = "J1.w,J2.w,J3.w,J4.w";
    hmcc(&[
        "simulate",
        "models/coupled_clutches.hmc",
        "--vars",
        vars,
        "-o",
        reference.to_str().unwrap(),
    ]);
    let reference = Table::read(&reference);
    let cols = ["J1.w", "J2.w", "J3.w", "J4.w"];
    for kind in ["CS", "ME"] {
        let out = dir.join(format!("{kind}.csv"));
        driver(
            py,
            &[
                "simulate",
                fmu.to_str().unwrap(),
                kind,
                out.to_str().unwrap(),
                vars,
                "0.001",
            ],
        );
        let ours = Table::read(&out);
        let d = max_difference(&reference, &ours, &cols, 1.5, 0.001, 0.002);
        eprintln!("CoupledClutches {kind}: max |Δw| = {d:e} rad/s");
        let bound = 1e-4;
        assert!(
            d <= bound,
            "{kind}: speeds differ from hmcc simulate by {d} rad/s"
        );
    }
}

#[test]
fn saved_states_and_reset_reproduce_a_co_simulation() {
    let Some(py) = fmpy() else { return };
    let dir = work_dir("replay");
    let fmu = dir.join("CoupledClutches.fmu");
    export_valid(py, "models/coupled_clutches.hmc", "cs", &fmu);
    let out = driver(py, &["replay", fmu.to_str().unwrap(), "J1.w"]);
    let v: Vec<f64> = out.split_whitespace().map(|x| x.parse().unwrap()).collect();
    eprintln!(
        "J1.w at 1 s: straight {}, after fmi2SetFMUstate {}, after fmi2Reset {}",
        v[0], v[1], v[2]
    );
    // J1.w(1 s) = 3.0 rad/s (the reference of tests/coupled_clutches.rs)
    assert!((v[0] - 3.0).abs() < 1e-4, "J1.w(1 s) = {}", v[0]);
    // A restored state restarts IDA (its step history is not part of the state), so the
    // continued run agrees to the solver tolerance, not bit for bit; a reset run is identical.
    assert!((v[1] - v[0]).abs() <= 1e-5, "restored run: {v:?}");
    assert_eq!(v[2], v[0], "reset run: {v:?}");
}

fn hm1_metrics(table: &Table) -> [f64; 4] {
    let mut spec = ShiftQualitySpec::new("J_O.w", "torqueSensor.tau", 20.0, 0.85, 29.0);
    spec.speed_unit = Some(SpeedUnit::RadPerSec);
    let q = shift_quality(&table.result(), &spec).expect("shift-quality metrics");
    [
        q.velocity_drop,
        q.dynamic_load_coefficient,
        q.impact_strength,
        q.switching_time,
    ]
}

/// Runs the exported hm1_switch in fmpy (`kind` CS or ME, results every `step` s) and checks
/// its shift-quality metrics against `hmcc simulate` on the same output grid.
fn hm1_switch_agrees(kind: &str, step: &str) {
    let Some(py) = fmpy() else { return };
    let dir = work_dir(&format!("hm1_switch_{kind}"));
    let fmu = dir.join("HM1Switch.fmu");
    let exported = if kind == "CS" { "cs" } else { "me" };
    export_valid(py, "models/hm1_switch.hmc", exported, &fmu);
    let vars = "J_O.w,torqueSensor.tau";
    let reference = dir.join("ref.csv");
    hmcc(&[
        "simulate",
        "models/hm1_switch.hmc",
        "--vars",
        vars,
        "--interval",
        step,
        "-o",
        reference.to_str().unwrap(),
    ]);
    let out = dir.join(format!("{kind}.csv"));
    driver(
        py,
        &[
            "simulate",
            fmu.to_str().unwrap(),
            kind,
            out.to_str().unwrap(),
            vars,
            step,
        ],
    );
    let (want, got) = (
        hm1_metrics(&Table::read(&reference)),
        hm1_metrics(&Table::read(&out)),
    );
    for (name, (w, g)) in ["delta", "gamma", "J", "switching time"]
        .iter()
        .zip(want.iter().zip(&got))
    {
        let rel = (g - w).abs() / w.abs();
        eprintln!("HM1Switch {kind} {name}: simulate {w}, FMU {g}, relative difference {rel:e}");
        assert!(
            rel <= 0.01,
            "{kind} {name}: {g} from the FMU, {w} from hmcc simulate"
        );
    }
}

#[test]
fn hm1_switch_co_simulation_matches_shift_quality_metrics() {
    hm1_switch_agrees("CS", "0.001");
}

/// fmpy's CVode integrates the ODE form; every right-hand side solves the algebraic part by
/// Newton inside the FMU, which is slow in a debug build, so the results are sampled every
/// 10 ms (the reference too).
#[test]
fn hm1_switch_model_exchange_matches_shift_quality_metrics() {
    hm1_switch_agrees("ME", "0.01");
}

#[test]
fn a_rig_commands_the_clutch_input_every_step() {
    let Some(py) = fmpy() else { return };
    let dir = work_dir("rig");
    let fmu = dir.join("ClutchRig.fmu");
    export_valid(py, "tests/data/fmu/ClutchRig.hmc", "cs", &fmu);
    let out = dir.join("rig.csv");
    let h = 0.0005;
    driver(
        py,
        &[
            "rig",
            fmu.to_str().unwrap(),
            out.to_str().unwrap(),
            &h.to_string(),
        ],
    );
    let t = Table::read(&out);
    let (cmd, w1, w2, wo) = (t.col("cmd"), t.col("J1.w"), t.col("J2.w"), t.col("w_out"));
    // The command is held over each step: while sliding, J1 loses 15*cmd*h/J1 per step.
    let (mut e1, mut e2) = (10.0f64, 0.0f64);
    let mut locked_checked = 0;
    let mut worst = 0.0f64;
    for k in 0..t.rows.len() {
        let r = &t.rows[k];
        if e1 - e2 > 1e-9 {
            worst = worst.max((r[w1] - e1).abs()).max((r[w2] - e2).abs());
            let torque = 15.0 * r[cmd];
            let next1 = e1 - torque * h / 1.0;
            let next2 = e2 + torque * h / 2.0;
            // the step in which they lock ends at the common speed
            if next1 > next2 {
                e1 = next1;
                e2 = next2;
            } else {
                e1 = 10.0 / 3.0;
                e2 = 10.0 / 3.0;
            }
        } else {
            worst = worst
                .max((r[w1] - 10.0 / 3.0).abs())
                .max((r[w2] - 10.0 / 3.0).abs());
            locked_checked += 1;
        }
        assert_eq!(r[wo], r[w2], "the output w_out is J2.w");
    }
    eprintln!("ClutchRig: max deviation from the held-input closed form {worst:e} rad/s");
    assert!(locked_checked > 100, "the clutch must lock well before 1 s");
    assert!(
        worst <= 1e-6,
        "speeds deviate from the closed form by {worst}"
    );
}

#[test]
fn an_unseen_model_matches_its_closed_form_at_half_millisecond_steps() {
    let Some(py) = fmpy() else { return };
    let dir = work_dir("oscillator");
    let fmu = dir.join("Oscillator.fmu");
    export_valid(py, "tests/data/fmu/Oscillator.hmc", "both", &fmu);
    for kind in ["CS", "ME"] {
        let out = dir.join(format!("{kind}.csv"));
        driver(
            py,
            &[
                "simulate",
                fmu.to_str().unwrap(),
                kind,
                out.to_str().unwrap(),
                "inertia.w",
                "0.0005",
            ],
        );
        let t = Table::read(&out);
        let w = t.col("inertia.w");
        assert!(
            t.rows.len() >= 2000,
            "{kind}: {} rows for 1 s at 0.5 ms",
            t.rows.len()
        );
        let worst = t
            .rows
            .iter()
            .map(|r| (r[w] + 2.0 * (20.0 * r[0]).sin()).abs())
            .fold(0.0f64, f64::max);
        eprintln!("Oscillator {kind}: max |w - (-2 sin 20t)| = {worst:e} rad/s");
        assert!(
            worst <= 1e-3,
            "{kind}: w deviates from -2 sin(20 t) by {worst}"
        );
    }
}

#[test]
fn tunable_parameters_change_mid_run_and_fixed_ones_are_refused() {
    let Some(py) = fmpy() else { return };
    let dir = work_dir("tunable");
    let fmu = dir.join("Tunable.fmu");
    export_valid(py, "tests/data/fmu/Tunable.hmc", "both", &fmu);
    let out = driver(py, &["tune", fmu.to_str().unwrap()]);
    eprintln!("{out}");
    let get = |key: &str| -> &str {
        out.lines()
            .find_map(|l| l.strip_prefix(key)?.strip_prefix(' '))
            .unwrap_or_else(|| panic!("no `{key}` in:\n{out}"))
    };
    let num = |key: &str| -> f64 { get(key).parse().expect("a number") };
    assert_eq!(get("variability.rate"), "tunable");
    assert_eq!(get("variability.gain"), "tunable");
    assert_eq!(get("variability.tStep"), "fixed");
    // rate 1 for 0.5 s, then 3: x(1) = 0.5 + 1.5, and gain = 2 rate follows the change
    assert!((num("cs.x_half") - 0.5).abs() < 1e-9);
    assert_eq!(get("cs.set_rate"), "ok");
    assert_eq!(num("cs.gain_after_set"), 6.0);
    assert!((num("cs.x_end") - 2.0).abs() < 1e-9, "{out}");
    assert!((num("cs.y_end") - 12.0).abs() < 1e-8, "{out}");
    assert_eq!(num("cs.u_end"), 1.0, "the time event at tStep still fires");
    // fmi2Error (3) and the reason, through the logger
    let refused = get("cs.set_tStep");
    assert!(refused.starts_with("status=3"), "{refused}");
    assert!(refused.contains("`tStep` is fixed"), "{refused}");
    let refused = get("me.set_rate_continuous");
    assert!(refused.starts_with("status=3"), "{refused}");
    assert!(refused.contains("fmi2EnterEventMode"), "{refused}");
    assert_eq!(get("me.set_rate_event"), "ok");
    assert_eq!(num("me.derivative"), 3.0);
    assert_eq!(num("me.gain"), 6.0);
}

#[test]
fn the_shipped_binary_needs_no_sundials_or_suitesparse() {
    let dir = work_dir("ldd");
    let fmu = dir.join("Oscillator.fmu");
    hmcc(&[
        "fmu",
        "tests/data/fmu/Oscillator.hmc",
        "-o",
        fmu.to_str().unwrap(),
    ]);
    let so = dir.join("Oscillator.so");
    let unzip = Command::new("/usr/bin/python3")
        .args([
            "-c",
            "import sys, zipfile; open(sys.argv[2], 'wb').write(zipfile.ZipFile(sys.argv[1]).read('binaries/linux64/Oscillator.so'))",
        ])
        .arg(&fmu)
        .arg(&so)
        .status()
        .expect("run python3");
    assert!(
        unzip.success(),
        "the FMU has no binaries/linux64/Oscillator.so"
    );
    let ldd = Command::new("ldd").arg(&so).output().expect("run ldd");
    let text = String::from_utf8_lossy(&ldd.stdout).into_owned();
    eprintln!("ldd Oscillator.so:\n{text}");
    assert!(
        ldd.status.success(),
        "ldd failed: {}",
        String::from_utf8_lossy(&ldd.stderr)
    );
    for lib in [
        "sundials",
        "klu",
        "suitesparse",
        "amd",
        "colamd",
        "btf",
        "not found",
    ] {
        assert!(
            !text.contains(lib),
            "the FMU binary depends on {lib}:\n{text}"
        );
    }
    let nm = Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&so)
        .output();
    if let Ok(nm) = nm {
        let syms = String::from_utf8_lossy(&nm.stdout);
        for f in [
            "fmi2Instantiate",
            "fmi2DoStep",
            "fmi2GetDerivatives",
            "fmi2NewDiscreteStates",
        ] {
            assert!(syms.contains(f), "{f} is not exported");
        }
    }
}
