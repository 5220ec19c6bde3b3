//! End-to-end tests of `hmcc fit` and `hmcc simulate --params` on the self-contained
//! `tests/data/fit/Mech.hmc`, with known answers.
//!
//! `tests/data/fit/ref.csv` was written by hmcc itself from the model's own values
//! (sd.c = 1e4, sd.d = 20):
//! `hmcc simulate tests/data/fit/Mech.hmc --model Mech.TwoInertia --vars J1.w,J2.w -o ref.csv`.
//! The fits start 3× off and must land within 1 %. `steady_speeds_are_the_right_reference`
//! checks the analytic answer of the metric fit independently; `velocity_drop.toml` fits
//! shift-quality metrics (δ = 1 − b/b2 for a load that steps from b to b2).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn data(name: &str) -> PathBuf {
    root().join("tests/data/fit").join(name)
}

fn hmcc(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(dir)
        .args(args)
        .env_remove("HMC_PATH")
        .output()
        .expect("run hmcc")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Removes a scratch folder when the test that made it passes (a failing test keeps it).
struct Remove(PathBuf);

impl Drop for Remove {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-fit-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}

/// Runs `hmcc fit` on a shipped fit file into a scratch folder; returns fit.json and the folder.
fn fit(name: &str) -> (Value, PathBuf) {
    let out = scratch(name);
    let file = data(name);
    let o = hmcc(
        root(),
        &[
            "fit",
            file.to_str().expect("path"),
            "--out",
            out.to_str().expect("path"),
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(out.join("fit.json")).expect("fit.json");
    (serde_json::from_str(&text).expect("fit.json is JSON"), out)
}

fn param(j: &Value, name: &str) -> f64 {
    j["parameters"][name]
        .as_f64()
        .unwrap_or_else(|| panic!("no parameter {name} in {j}"))
}

fn assert_within(j: &Value, name: &str, truth: f64, tolerance: f64) {
    let x = param(j, name);
    assert!(
        (x / truth - 1.0).abs() < tolerance,
        "{name} = {x}, wanted {truth} within {} %",
        100.0 * tolerance
    );
}

/// The checks every successful fit passes: files, counts, targets.
fn check_outputs(j: &Value, out: &Path, max_evaluations: u64) {
    let evaluations = j["evaluations"].as_u64().expect("evaluations");
    assert!(
        evaluations > 0 && evaluations <= max_evaluations,
        "{evaluations}"
    );
    let objective = j["objective"].as_f64().expect("objective");
    let start = j["start_objective"].as_f64().expect("start objective");
    assert!(objective < start, "{objective} !< {start}");
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for section in [
        "## Fitted parameters",
        "## Residuals",
        "## Sensitivity",
        "## Identifiability",
    ] {
        assert!(report.contains(section), "{section} missing:\n{report}");
    }
    let fitted = std::fs::read_to_string(out.join("fitted.toml")).expect("fitted.toml");
    for (name, value) in j["parameters"].as_object().expect("parameters") {
        let line = format!("\"{name}\" = {}", value.as_f64().expect("number"));
        assert!(
            fitted
                .lines()
                .any(|l| l.starts_with(&format!("\"{name}\" = "))),
            "{line} not in\n{fitted}"
        );
    }
    // no temporary files are left behind
    let names: Vec<String> = std::fs::read_dir(out)
        .expect("out dir")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
}

#[test]
fn cmaes_recovers_the_coupling_from_an_exact_trajectory() {
    let (j, out) = fit("two_inertia.toml");
    let _rm = Remove(out.clone());
    assert_eq!(j["method"], "cmaes");
    assert_within(&j, "sd.c", 1e4, 0.01);
    assert_within(&j, "sd.d", 20.0, 0.01);
    check_outputs(&j, &out, 300);
    // the trajectory target lists wanted and simulated series on the reference times
    let t = &j["targets"][0];
    assert_eq!(t["kind"], "trajectory");
    let times = t["time"].as_array().expect("time").len();
    assert!(times > 400, "{times}");
    for c in t["columns"].as_array().expect("columns") {
        let wanted = c["wanted"].as_array().expect("wanted");
        let simulated = c["simulated"].as_array().expect("simulated");
        assert_eq!((wanted.len(), simulated.len()), (times, times));
        let rms = c["rms_error"].as_f64().expect("rms");
        assert!(rms < 1e-3 * c["scale"].as_f64().expect("scale"), "{rms}");
    }
    // two parameters that the trajectory separates well
    let report = std::fs::read_to_string(out.join("report.md")).expect("report");
    assert!(
        report.contains("the targets determine each fitted value"),
        "{report}"
    );
}

#[test]
fn nelder_mead_recovers_the_coupling_from_an_exact_trajectory() {
    let (j, out) = fit("two_inertia_nm.toml");
    let _rm = Remove(out.clone());
    assert_eq!(j["method"], "nelder-mead");
    assert_within(&j, "sd.c", 1e4, 0.01);
    assert_within(&j, "sd.d", 20.0, 0.01);
    check_outputs(&j, &out, 300);
}

#[test]
fn a_start_value_given_by_a_parameter_follows_the_fitted_parameter() {
    // `w(start = w0, fixed = true)` and `v(start = w0)` without fixed: the candidates set w0 at
    // run time, on one compiled model, and both initial conditions must move with it (they
    // stayed at the compiled w0 = 1 before)
    let (j, out) = fit("decay.toml");
    let _rm = Remove(out.clone());
    assert_within(&j, "w0", 3.0, 0.01);
    assert_within(&j, "b", 0.8, 0.01);
    check_outputs(&j, &out, 200);
}

#[test]
fn metric_targets_run_with_their_own_settings() {
    let (j, out) = fit("load_metric.toml");
    let _rm = Remove(out.clone());
    assert_within(&j, "load.b", 2.0, 0.01);
    check_outputs(&j, &out, 80);
    let targets = j["targets"].as_array().expect("targets");
    for (t, wanted, torque) in [(&targets[0], 5.0, 10.0), (&targets[1], 10.0, 20.0)] {
        assert_eq!(t["kind"], "metric");
        assert_eq!(t["metric"], "final(J2.w)");
        assert_eq!(t["wanted"].as_f64(), Some(wanted));
        assert_eq!(t["set"]["src.tau0"].as_f64(), Some(torque));
        let sim = t["simulated"].as_f64().expect("simulated");
        assert!((sim / wanted - 1.0).abs() < 0.01, "{sim} vs {wanted}");
    }
}

#[test]
fn steady_speeds_are_the_right_reference() {
    // independent of the fit: with b = 2 the model settles at tau0 / b
    let dir = scratch("steady");
    let _rm = Remove(dir.clone());
    let m = data("Mech.hmc");
    let o = hmcc(
        &dir,
        &[
            "simulate",
            m.to_str().expect("path"),
            "--model",
            "Mech.TwoInertia",
            "--stop-time",
            "25",
            "--interval",
            "0.05",
            "--set",
            "sd.d=200",
            "--set",
            "src.tau0=20",
            "--vars",
            "J2.w",
            "-o",
            "s.csv",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(dir.join("s.csv")).expect("csv");
    let last: f64 = text
        .lines()
        .last()
        .and_then(|l| l.split(',').nth(1))
        .and_then(|v| v.parse().ok())
        .expect("last speed");
    assert!((last - 10.0).abs() < 1e-5, "{last}");
}

#[test]
fn failing_candidates_are_penalized_not_fatal() {
    let (j, out) = fit("rated_coupling.toml");
    let _rm = Remove(out.clone());
    let failed = j["failed_evaluations"].as_u64().expect("failed");
    assert!(
        failed > 0,
        "no candidate reached the rated stiffness: the test tests nothing"
    );
    assert_within(&j, "sd.c", 1e4, 0.01);
    assert_within(&j, "sd.d", 20.0, 0.01);
    check_outputs(&j, &out, 300);
    let report = std::fs::read_to_string(out.join("report.md")).expect("report");
    assert!(
        report.contains("failed to simulate and were penalized")
            && report.contains("exceeds its rating cMax"),
        "{report}"
    );
}

#[test]
fn the_report_names_what_the_targets_cannot_tell_apart() {
    let (j, out) = fit("confounded.toml");
    let _rm = Remove(out.clone());
    let report = std::fs::read_to_string(out.join("report.md")).expect("report");
    assert!(
        report.contains("cannot tell `src.tau0` and `load.b` apart"),
        "{report}"
    );
    assert!(
        report.contains("`J2.J` does not noticeably affect any target"),
        "{report}"
    );
    let c = &j["sensitivity"]["correlation"];
    let r = c[0][1].as_f64().expect("correlation");
    assert!(r < -0.99, "{r}");
    // the fit still matched the one thing the target fixes: tau0 / b = 5
    let ratio = param(&j, "src.tau0") / param(&j, "load.b");
    assert!((ratio / 5.0 - 1.0).abs() < 0.01, "{ratio}");
}

/// A scratch copy of the model, the reference and a fit file with `text`.
fn fit_dir(tag: &str, text: &str) -> PathBuf {
    let d = scratch(tag);
    for f in ["Mech.hmc", "ref.csv"] {
        std::fs::copy(data(f), d.join(f)).expect("copy");
    }
    std::fs::write(d.join("fit.toml"), text).expect("write fit file");
    d
}

fn shipped() -> String {
    std::fs::read_to_string(data("two_inertia.toml")).expect("fit file")
}

#[test]
fn bad_fit_files_give_located_errors() {
    let good = shipped();
    // (replace, with, exit code, expected start of the message after "fit.toml:")
    let cases = [
        (
            "scale = \"log\"",
            "scale = \"logarithmic\"",
            2,
            "12:9: unknown scale",
        ),
        ("min = 1e3", "min = 1e3 1", 2, "9:11: expected newline"),
        (
            "name = \"sd.c\"",
            "name = \"sd.k\"",
            2,
            "8:8: Mech.TwoInertia has no parameter `sd.k`",
        ),
        (
            "name = \"sd.d\"",
            "name = \"J1.w\"",
            2,
            "15:8: `J1.w` (fitted) is a variable",
        ),
        (
            "columns = [\"J1.w\", \"J2.w\"]",
            "columns = [\"J1.w\", \"J3.w\"]",
            2,
            "24:11: column `J3.w` is not in",
        ),
        ("file = \"ref.csv\"", "file = \"nothing.csv\"", 2, ""),
        (
            "max_evaluations = 300",
            "max_evaluations = 2",
            2,
            "29:19: `max_evaluations`",
        ),
    ];
    for (from, to, code, message) in cases {
        assert!(good.contains(from), "{from}");
        let d = fit_dir("bad", &good.replacen(from, to, 1));
        let _rm = Remove(d.clone());
        let o = hmcc(&d, &["fit", "fit.toml"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(code), "{to}: {err}");
        if message.is_empty() {
            assert!(
                err.contains("cannot read") && err.contains("nothing.csv"),
                "{err}"
            );
        } else {
            assert!(
                err.contains(&format!("fit.toml:{message}")),
                "{to}: wanted fit.toml:{message} in\n{err}"
            );
        }
        assert!(
            !d.join("two_inertia_fit_fit").exists(),
            "{to}: results written"
        );
    }
    // an unknown name among the fixed parameters is located too
    let text = std::fs::read_to_string(data("rated_coupling.toml"))
        .expect("fit file")
        .replace("sd.cMax = 2e4", "sd.cMin = 2e4");
    let d = fit_dir("badfixed", &text);
    let _rm1 = Remove(d.clone());
    let o = hmcc(&d, &["fit", "fit.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("fit.toml:8:14: Mech.TwoInertia has no parameter `sd.cMin`"),
        "{}",
        stderr(&o)
    );
    // a model that does not compile is a model error (1)
    let d = fit_dir("badmodel", &good);
    let _rm2 = Remove(d.clone());
    let model = std::fs::read_to_string(d.join("Mech.hmc")).expect("model");
    std::fs::write(
        d.join("Mech.hmc"),
        model.replace("J * der(w)", "J * der(ww)"),
    )
    .expect("write");
    let o = hmcc(&d, &["fit", "fit.toml"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // a missing fit file is a usage error (2)
    let o = hmcc(&d, &["fit", "missing.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // a bad reference CSV is located in the CSV
    let d = fit_dir("badcsv", &good);
    let _rm3 = Remove(d.clone());
    std::fs::write(
        d.join("ref.csv"),
        "\"time\",\"J2.w\",\"J1.w\"\n0,0,0\n0.1,x,1\n",
    )
    .expect("w");
    let o = hmcc(&d, &["fit", "fit.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("ref.csv:3:5: `x` is not a finite number"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn default_output_folder_is_next_to_the_fit_file() {
    let text = shipped().replace("max_evaluations = 300", "max_evaluations = 12");
    let d = fit_dir("default_out", &text);
    let elsewhere = scratch("default_out_cwd");
    let _rm = (Remove(d.clone()), Remove(elsewhere.clone()));
    let fit_file = d.join("fit.toml");
    let o = hmcc(
        &elsewhere,
        &["fit", fit_file.to_str().expect("path"), "-j", "1"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    for f in ["fit.json", "report.md", "fitted.toml"] {
        assert!(d.join("two_inertia_fit_fit").join(f).is_file(), "{f}");
    }
    let o = hmcc(
        &elsewhere,
        &["fit", fit_file.to_str().expect("path"), "-j", "0"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn params_file_equals_repeated_set_and_set_wins() {
    let d = scratch("params");
    let _rm = Remove(d.clone());
    let m = data("Mech.hmc");
    let m = m.to_str().expect("path");
    std::fs::write(
        d.join("p.toml"),
        "# as fitted.toml writes it, and as nested tables\n\"sd.c\" = 12345.5\n[sd]\nd = 7\n",
    )
    .expect("write");
    let run = |args: &[&str], out: &str| -> String {
        let mut all = vec!["simulate", m, "--model", "Mech.TwoInertia", "-o", out];
        all.extend_from_slice(args);
        let o = hmcc(&d, &all);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        std::fs::read_to_string(d.join(out)).expect("result")
    };
    let with_set = run(&["--set", "sd.c=12345.5", "--set", "sd.d=7"], "a.csv");
    let with_params = run(&["--params", "p.toml"], "b.csv");
    assert_eq!(with_set, with_params);
    // --set wins over --params for the same name
    let mixed = run(&["--params", "p.toml", "--set", "sd.d=3"], "c.csv");
    let both_set = run(&["--set", "sd.c=12345.5", "--set", "sd.d=3"], "d.csv");
    assert_eq!(mixed, both_set);
    assert_ne!(mixed, with_params);
    // a bad parameter file is a located usage error
    std::fs::write(d.join("bad.toml"), "\"sd.c\" = 1\nsd.d = \"soft\"\n").expect("write");
    let o = hmcc(
        &d,
        &[
            "simulate",
            m,
            "--model",
            "Mech.TwoInertia",
            "--params",
            "bad.toml",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("bad.toml:2:8: `sd.d` must be a finite number"),
        "{}",
        stderr(&o)
    );
    let o = hmcc(&d, &["simulate", m, "--params", "none.toml"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn shift_quality_metrics_are_targets_and_fitted_toml_applies() {
    let (j, out) = fit("velocity_drop.toml");
    let _rm = Remove(out.clone());
    assert_within(&j, "load.b2", 4.0, 0.01);
    check_outputs(&j, &out, 40);
    let targets = j["targets"].as_array().expect("targets");
    assert_eq!(targets[0]["metric"], "velocity_drop");
    assert_eq!(targets[1]["set"]["load.b"].as_f64(), Some(1.6));
    // the fitted file, applied by simulate --params, gives the wanted δ = 1 − b/b2 = 0.5
    let m = data("Mech.hmc");
    let fitted = out.join("fitted.toml");
    let o = hmcc(
        &out,
        &[
            "simulate",
            m.to_str().expect("path"),
            "--model",
            "Mech.SwitchedLoad",
            "--params",
            fitted.to_str().expect("path"),
            "--vars",
            "J2.w",
            "-o",
            "check.csv",
            "--metrics-json",
            "m.json",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let metrics: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("m.json")).expect("m.json"))
            .expect("json");
    let delta = metrics["velocity_drop"].as_f64().expect("velocity_drop");
    assert!((delta - 0.5).abs() < 0.005, "{delta}");
}
