//! End-to-end tests of the initial system (`tests/data/init/`): missing start values are picked
//! and named, surplus ones are named by `check` and `simulate` alike and refused when they
//! disagree, and `reinit` of anything but a state is refused at compile time. No run prints a
//! panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/init")
        .join(name)
}

fn hmcc(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .args(args)
        .env_remove("HMC_PATH")
        .output()
        .expect("run hmcc");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked"), "a panic reached stderr:\n{err}");
    o
}

fn check(name: &str) -> (i32, String) {
    let path = data(name);
    let o = hmcc(&["check", path.to_str().unwrap()]);
    (o.status.code().unwrap_or(-1), stderr(&o))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Simulates into a CSV in a scratch directory; returns the exit code, stderr and the CSV.
fn simulate(name: &str, extra: &[&str]) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("hmcc-init-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("out.csv");
    let path = data(name);
    let mut args = vec![
        "simulate",
        path.to_str().unwrap(),
        "-o",
        csv.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = hmcc(&args);
    let text = std::fs::read_to_string(&csv).unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    (o.status.code().unwrap_or(-1), stderr(&o), text)
}

#[test]
fn missing_start_values_are_picked_and_named_by_check_and_simulate() {
    let (code, err) = check("under_determined.hmc");
    assert_eq!(code, 0, "{err}");
    for w in [
        "`phi2` starts at its start value 0.25",
        "`w2` starts at its start value -2",
    ] {
        assert!(err.contains(w), "check does not say {w}:\n{err}");
    }
    assert!(err.contains("under_determined.hmc:6:3"), "{err}");
    let (code, err2, csv) = simulate("under_determined.hmc", &["--interval", "0.5"]);
    assert_eq!(code, 0, "{err2}");
    assert_eq!(err2.matches("W0310").count(), 2, "{err2}");
    // the first row holds the picked values: phi2 = 0.25, w2 = -2
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<f64> = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == format!("\"{n}\""))
            .unwrap()
    };
    assert_eq!(row[col("phi2")], 0.25);
    assert_eq!(row[col("w2")], -2.0);
    // momentum is conserved: w1 + w2 = 1 - 2 at every row
    for line in csv.lines().skip(1) {
        let r: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        assert!((r[col("w1")] + r[col("w2")] + 1.0).abs() < 1e-4, "{line}");
    }
}

#[test]
fn conflicting_start_values_are_named_by_check_and_refused_by_simulate() {
    let (code, err) = check("over_determined.hmc");
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("W0311") && err.contains("over-determined"),
        "{err}"
    );
    assert!(
        err.contains("x = 1 (fixed start)") && err.contains("y = 3 (fixed start)"),
        "{err}"
    );
    assert!(err.contains("over_determined.hmc:2:3") && err.contains("over_determined.hmc:3:3"));
    let (code, err, csv) = simulate("over_determined.hmc", &[]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("E0403") && err.contains("contradict"), "{err}");
    assert!(err.contains("`x = 1 (fixed start)` has residual"), "{err}");
    assert!(err.contains("`y = 3 (fixed start)` has residual"), "{err}");
    assert!(csv.is_empty(), "a failed run wrote a result");
}

#[test]
fn surplus_start_values_that_agree_are_accepted_with_the_warning() {
    let (code, err, csv) = simulate("over_consistent.hmc", &["--interval", "0.5"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("W0311"), "{err}");
    // x = exp(-t), y = 2 x
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((last[1] - (-1.0f64).exp()).abs() < 1e-5, "{csv}");
    assert!((last[2] - 2.0 * (-1.0f64).exp()).abs() < 2e-5, "{csv}");
}

#[test]
fn reinit_of_a_non_state_is_refused_at_compile_time() {
    for (file, says, at) in [
        (
            "reinit_algebraic.hmc",
            "reinit needs a state; `y` is algebraic",
            ":8:5",
        ),
        (
            "reinit_parameter.hmc",
            "reinit needs a state; `k` is a parameter",
            ":7:5",
        ),
    ] {
        let (code, err) = check(file);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains("E0308") && err.contains(says), "{err}");
        assert!(err.contains(&format!("{file}{at}")), "{err}");
        let (code, err, _) = simulate(file, &[]);
        assert_eq!(code, 1, "{err}");
        assert!(err.contains("E0308"), "{err}");
    }
}

#[test]
fn reinit_through_an_alias_sets_the_state() {
    // v = -u; reinit(v, -3) at t = 0.5 makes u = 3, then du/dt = 1
    let (code, err, csv) = simulate("reinit_alias.hmc", &["--interval", "0.25"]);
    assert_eq!(code, 0, "{err}");
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert!((last[1] - 3.5).abs() < 1e-6, "{csv}");
}

#[test]
fn coupled_clutches_with_a_free_inertia_angle_initializes_without_a_panic() {
    // the case: one inertia of CoupledClutches with phi(fixed = false)
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("models/coupled_clutches.hmc")).unwrap();
    let text = text.replace(
        "Inertia J2(J = 1, phi(start = 0, fixed = true)",
        "Inertia J2(J = 1, phi(start = 0, fixed = false)",
    );
    assert!(text.contains("fixed = false"));
    let dir = std::env::temp_dir().join(format!("hmcc-init-cc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("cc.hmc");
    std::fs::write(&model, text).unwrap();
    let csv = dir.join("cc.csv");
    let o = hmcc(&[
        "simulate",
        model.to_str().unwrap(),
        "-o",
        csv.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("W0310") && err.contains("starts at its start value 0"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
