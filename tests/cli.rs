//! End-to-end tests of the `hmcc` binary: exit codes, the JSON form of `flatten`, library
//! roots, and simulations of the self-contained `tests/data/selfcontained/Drive.hmc` package
//! checked against closed-form results (momentum balance, reflected inertia of a gear).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn drive() -> PathBuf {
    root().join("tests/data/selfcontained/Drive.hmc")
}

fn hmcc(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(dir)
        .args(args)
        .env_remove("HMC_PATH")
        .output()
        .expect("run hmcc")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh scratch directory for one test.
fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}

fn flat_json(model: &str) -> Value {
    let d = drive();
    let out = hmcc(
        root(),
        &[
            "flatten",
            d.to_str().expect("path"),
            "--model",
            model,
            "--format",
            "json",
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    serde_json::from_str(&stdout(&out)).expect("flatten --format json prints JSON")
}

/// Names of the unknowns (continuous and discrete variables) of a flat JSON model.
fn unknowns(j: &Value) -> Vec<String> {
    j["variables"]
        .as_array()
        .expect("variables array")
        .iter()
        .filter(|v| matches!(v["kind"].as_str(), Some("continuous" | "discrete")))
        .map(|v| v["name"].as_str().expect("name").to_string())
        .collect()
}

/// A CSV result file: header names and rows.
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(|h| h.trim_matches('"').to_string())
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|x| x.parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    (header, rows)
}

fn column(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

#[test]
fn usage_errors_exit_with_2() {
    let no_args = hmcc(root(), &[]);
    assert_eq!(no_args.status.code(), Some(2));
    let bad_sub = hmcc(root(), &["frobnicate"]);
    assert_eq!(bad_sub.status.code(), Some(2));
    let missing = hmcc(root(), &["check", "no/such/file.hmc"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        stderr(&missing).contains("cannot read no/such/file.hmc"),
        "{}",
        stderr(&missing)
    );
    let d = drive();
    let d = d.to_str().expect("path");
    let bad_set = hmcc(
        root(),
        &["simulate", d, "--model", "Drive.Chain", "--set", "J1.J"],
    );
    assert_eq!(bad_set.status.code(), Some(2), "{}", stderr(&bad_set));
    let bad_format = hmcc(root(), &["flatten", d, "--format", "xml"]);
    assert_eq!(bad_format.status.code(), Some(2));
    let out = scratch("usage");
    let bad_ext = hmcc(
        &out,
        &["simulate", d, "--model", "Drive.Chain", "-o", "result.txt"],
    );
    assert_eq!(bad_ext.status.code(), Some(2), "{}", stderr(&bad_ext));
    let bad_times = hmcc(
        &out,
        &[
            "simulate",
            d,
            "--model",
            "Drive.Chain",
            "--start-time",
            "2",
            "--stop-time",
            "1",
        ],
    );
    assert_eq!(bad_times.status.code(), Some(2), "{}", stderr(&bad_times));
    assert!(
        std::fs::read_dir(&out).expect("list").next().is_none(),
        "a usage error must not write results"
    );
    let help = hmcc(root(), &["--help"]);
    assert_eq!(help.status.code(), Some(0));
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn model_errors_exit_with_1_and_ok_with_0() {
    let d = drive();
    let d = d.to_str().expect("path");
    // several models and no --model
    let ambiguous = hmcc(root(), &["check", d]);
    assert_eq!(ambiguous.status.code(), Some(1));
    assert!(
        stderr(&ambiguous).contains("error[E0211]"),
        "{}",
        stderr(&ambiguous)
    );
    let unknown = hmcc(root(), &["check", d, "--model", "Drive.NoSuchModel"]);
    assert_eq!(unknown.status.code(), Some(1));
    let ok = hmcc(root(), &["check", d, "--model", "Drive.TwoInertias"]);
    assert_eq!(ok.status.code(), Some(0), "{}", stderr(&ok));
    assert_eq!(
        stdout(&ok).trim(),
        format!("{d}: ok — 20 variables, 20 equations, 4 states")
    );
    let stats = hmcc(
        root(),
        &["check", d, "--model", "Drive.TwoInertias", "--stats"],
    );
    assert_eq!(stats.status.code(), Some(0));
    assert!(
        stdout(&stats).lines().count() > 1,
        "--stats adds the report:\n{}",
        stdout(&stats)
    );
}

#[test]
fn flatten_json_lists_the_functions_the_model_calls() {
    let file = "tests/components/functions.hmc";
    let out = hmcc(root(), &["flatten", file, "--format", "json"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let j: Value = serde_json::from_str(&stdout(&out)).expect("JSON");
    let text = stdout(&hmcc(root(), &["flatten", file]));
    let functions = j["functions"].as_array().expect("functions");
    let find = |name: &str| {
        functions
            .iter()
            .find(|f| f["name"] == name)
            .unwrap_or_else(|| panic!("no function {name} in {functions:?}"))
    };
    let names = |v: &Value| -> Vec<String> {
        v.as_array()
            .expect("array")
            .iter()
            .map(|s| {
                format!(
                    "{} {}",
                    s["type"].as_str().unwrap_or("?"),
                    s["name"].as_str().unwrap_or("?")
                )
            })
            .collect()
    };
    let drag = find("Functions.dragForce");
    assert_eq!(names(&drag["inputs"]), ["Real v", "Real cdA", "Real rho"]);
    assert_eq!(names(&drag["outputs"]), ["Real F"]);
    assert_eq!(names(&drag["protected"]), ["Real q"]);
    assert!(drag["location"]
        .as_str()
        .is_some_and(|l| l.starts_with("tests/components/functions.hmc:")));
    assert_eq!(find("Functions.cube")["derivative"], "Functions.cubeDer");
    let polar = find("Functions.polar");
    assert_eq!(names(&polar["outputs"]), ["Real r", "Real phi"]);
    // each function's text is the one `hmcc flatten` prints, and every function is listed
    for f in functions {
        let t = f["text"].as_str().expect("text");
        assert!(text.contains(t), "not in the flat text:\n{t}");
    }
    assert_eq!(functions.len(), text.matches("\nend Functions.").count());
}

#[test]
fn flatten_json_lists_array_and_record_functions_element_by_element() {
    let json = |file: &str| -> Value {
        let out = hmcc(root(), &["flatten", file, "--format", "json"]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        serde_json::from_str(&stdout(&out)).expect("JSON")
    };
    let slots = |f: &Value, part: &str| -> Vec<String> {
        f[part]
            .as_array()
            .expect("array")
            .iter()
            .map(|s| s["name"].as_str().unwrap_or("?").to_string())
            .collect()
    };
    let find = |j: &Value, name: &str| -> Value {
        j["functions"]
            .as_array()
            .expect("functions")
            .iter()
            .find(|f| f["name"] == name)
            .unwrap_or_else(|| panic!("no function {name}"))
            .clone()
    };
    let arrays = json("tests/components/array_functions.hmc");
    let mat_vec = find(&arrays, "ArrayFunctions.matVec");
    assert_eq!(
        slots(&mat_vec, "inputs"),
        ["A[1,1]", "A[1,2]", "A[2,1]", "A[2,2]", "x[1]", "x[2]"]
    );
    assert_eq!(slots(&mat_vec, "outputs"), ["y[1]", "y[2]"]);
    // the derivative of an array function is translated for the sizes of its call
    assert_eq!(
        find(&arrays, "ArrayFunctions.sqNorm")["derivative"],
        "ArrayFunctions.sqNormDer"
    );
    assert_eq!(
        slots(&find(&arrays, "ArrayFunctions.sqNormDer"), "inputs"),
        ["x[1]", "x[2]", "dx[1]", "dx[2]"]
    );
    let records = json("tests/components/record_functions.hmc");
    let compose = find(&records, "RecordFunctions.compose");
    assert_eq!(
        slots(&compose, "inputs"),
        ["a.ratio", "a.eff", "b.ratio", "b.eff"]
    );
    assert_eq!(slots(&compose, "outputs"), ["g.ratio", "g.eff"]);
}

#[test]
fn flatten_json_has_names_equations_and_origins() {
    let j = flat_json("Drive.TwoInertias");
    assert_eq!(j["model"], "Drive.TwoInertias");
    let names: Vec<&str> = j["variables"]
        .as_array()
        .expect("array")
        .iter()
        .filter_map(|v| v["name"].as_str())
        .collect();
    for n in [
        "J1.w",
        "J1.phi",
        "J2.a.tau",
        "spring.phi_rel",
        "source.tau0",
    ] {
        assert!(names.contains(&n), "missing {n} in {names:?}");
    }
    let eqs = j["equations"].as_array().expect("equations");
    assert!(!eqs.is_empty());
    for e in eqs {
        assert!(e["text"].as_str().is_some_and(|t| t.contains('=')), "{e}");
        assert!(e["origin"].as_str().is_some_and(|o| !o.is_empty()), "{e}");
    }
    // one equation per connection joins the potentials of J1.b and spring.a
    assert!(
        eqs.iter().any(|e| e["text"] == "J1.b.phi = spring.a.phi"),
        "{eqs:?}"
    );
}

#[test]
fn self_contained_package_models_are_balanced() {
    let expected: [(&str, &[&str]); 3] = [
        (
            "Drive.TwoInertias",
            &[
                "J1.phi",
                "J1.w",
                "J2.phi",
                "J2.w",
                "spring.tau",
                "source.flange.tau",
                "J2.b.tau",
            ],
        ),
        (
            "Drive.GearedLoad",
            &[
                "rotor.w",
                "load.w",
                "gear.a.phi",
                "gear.b.tau",
                "motor.flange.phi",
            ],
        ),
        (
            "Drive.Chain",
            &["J1.w", "J2.w", "J3.w", "S1.phi_rel", "S2.tau", "J3.b.tau"],
        ),
    ];
    for (model, names) in expected {
        let j = flat_json(model);
        let unknowns = unknowns(&j);
        let n_eq = j["equations"].as_array().expect("equations").len();
        assert_eq!(
            unknowns.len(),
            n_eq,
            "{model}: {} unknowns, {n_eq} equations",
            unknowns.len()
        );
        for n in names {
            assert!(
                unknowns.iter().any(|u| u == n),
                "{model}: no unknown {n} in {unknowns:?}"
            );
        }
        // every component variable is a dotted name below a component of the model
        assert!(
            unknowns.iter().all(|u| u.contains('.')),
            "{model}: {unknowns:?}"
        );
    }
}

#[test]
fn library_roots_lib_flag_and_hmc_path() {
    let lib = scratch("lib");
    let work = scratch("work");
    std::fs::copy(drive(), lib.join("Drive.hmc")).expect("copy Drive.hmc");
    let model = "model UsesDrive\n  Drive.TorqueSource s(tau0 = 3);\n  Drive.Inertia J(J = 2);\nequation\n  connect(s.flange, J.a);\nend UsesDrive;\n";
    std::fs::write(work.join("uses_drive.hmc"), model).expect("write model");
    let without = hmcc(&work, &["check", "uses_drive.hmc"]);
    assert_eq!(without.status.code(), Some(1));
    assert!(
        stderr(&without).contains("error[E0201]"),
        "{}",
        stderr(&without)
    );
    let with = hmcc(
        &work,
        &[
            "--lib",
            lib.to_str().expect("path"),
            "check",
            "uses_drive.hmc",
        ],
    );
    assert_eq!(with.status.code(), Some(0), "{}", stderr(&with));
    // the flag is global: after the subcommand works too
    let after = hmcc(
        &work,
        &[
            "check",
            "uses_drive.hmc",
            "--lib",
            lib.to_str().expect("path"),
        ],
    );
    assert_eq!(after.status.code(), Some(0), "{}", stderr(&after));
    let env = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(&work)
        .args(["check", "uses_drive.hmc"])
        .env("HMC_PATH", format!("/nonexistent:{}", lib.display()))
        .output()
        .expect("run hmcc");
    assert_eq!(env.status.code(), Some(0), "{}", stderr(&env));
    // the model's own directory is a root too
    std::fs::copy(drive(), work.join("Drive.hmc")).expect("copy");
    let local = hmcc(&work, &["check", "uses_drive.hmc"]);
    assert_eq!(local.status.code(), Some(0), "{}", stderr(&local));
    let _ = std::fs::remove_dir_all(lib);
    let _ = std::fs::remove_dir_all(work);
}

#[test]
fn simulate_conserves_momentum_and_applies_set() {
    // TwoInertias: a constant torque tau0 on J1 (1 kg.m2), coupled by a spring-damper to J2
    // (2 kg.m2); internal torques cancel, so J1.w + 2*J2.w = tau0 * t exactly.
    let dir = scratch("momentum");
    let d = drive();
    let d = d.to_str().expect("path");
    for (tau0, set) in [(5.0, None), (10.0, Some("source.tau0=10"))] {
        let mut args = vec![
            "simulate",
            d,
            "--model",
            "Drive.TwoInertias",
            "--stop-time",
            "2",
            "-o",
            "r.csv",
        ];
        if let Some(s) = set {
            args.extend(["--set", s]);
        }
        let out = hmcc(&dir, &args);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        assert!(
            stderr(&out).contains("steps"),
            "summary on stderr:\n{}",
            stderr(&out)
        );
        let (h, rows) = read_csv(&dir.join("r.csv"));
        assert_eq!(h[0], "time");
        let (t, w1, w2) = (column(&h, "time"), column(&h, "J1.w"), column(&h, "J2.w"));
        // default interval (stop - start)/500
        assert_eq!(rows.len(), 501);
        assert!((rows[rows.len() - 1][t] - 2.0).abs() < 1e-12);
        for r in &rows {
            let p = r[w1] + 2.0 * r[w2];
            assert!(
                (p - tau0 * r[t]).abs() < 1e-3 * (1.0 + tau0 * r[t]),
                "t = {}: {p} vs {}",
                r[t],
                tau0 * r[t]
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn simulate_geared_load_mat_output_and_var_selection() {
    // GearedLoad: the load inertia 3 kg.m2 behind a 4:1 gear adds 3/16 to the rotor's 0.1,
    // so under 2 N.m the rotor accelerates at 2/0.2875 rad/s2 and the load at a quarter of it.
    let dir = scratch("gear");
    let d = drive();
    let d = d.to_str().expect("path");
    let out = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.GearedLoad",
            "--vars",
            "rotor.w,load.*",
        ],
    );
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    // default file name: <Model>_res.csv
    let (h, rows) = read_csv(&dir.join("Drive.GearedLoad_res.csv"));
    assert!(
        h.iter()
            .all(|c| c == "time" || c == "rotor.w" || c.starts_with("load.")),
        "{h:?}"
    );
    let (t, wr, wl) = (
        column(&h, "time"),
        column(&h, "rotor.w"),
        column(&h, "load.w"),
    );
    let alpha = 2.0 / (0.1 + 3.0 / 16.0);
    let last = rows.last().expect("rows");
    assert!((last[t] - 1.0).abs() < 1e-12, "default stop time 1 s");
    assert!(
        (last[wr] - alpha).abs() < 1e-4 * alpha,
        "{} vs {alpha}",
        last[wr]
    );
    assert!(
        (last[wl] - alpha / 4.0).abs() < 1e-4 * alpha,
        "{} vs {}",
        last[wl],
        alpha / 4.0
    );
    let mat = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.GearedLoad",
            "-o",
            "g.mat",
            "--interval",
            "0.01",
        ],
    );
    assert_eq!(mat.status.code(), Some(0), "{}", stderr(&mat));
    let bytes = std::fs::read(dir.join("g.mat")).expect("mat file");
    // MAT v4: the first matrix is `Aclass`, a text matrix (type 51) whose name follows the header
    assert!(
        bytes.len() > 20 && &bytes[20..26] == b"Aclass",
        "not a MAT v4 result file"
    );
    let bad_vars = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.GearedLoad",
            "--vars",
            "nothing.here",
        ],
    );
    assert_eq!(bad_vars.status.code(), Some(2), "{}", stderr(&bad_vars));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn doe_runs_every_row_with_its_factor_values_and_analyses_the_csv() {
    // L4 over (tau0, J2.J) on TwoInertias: each run's final speeds must satisfy the momentum
    // balance J1.w + J2.J * J2.w = tau0 * t at t = 1 with that run's own factor values.
    let dir = scratch("doe");
    std::fs::copy(drive(), dir.join("Drive.hmc")).expect("copy");
    let study = r#"
name = "drive_l4"
model = "Drive.hmc"
class = "Drive.TwoInertias"
array = "L4"

[[factor]]
name = "A"
parameter = "source.tau0"
levels = [5.0, 10.0]

[[factor]]
name = "B"
parameter = "J2.J"
levels = [2.0, 4.0]

[[response]]
name = "w1"
metric = "final(J1.w)"

[[response]]
name = "w2"
metric = "final(J2.w)"
goal = "larger"

[simulation]
stop_time = 1.0
"#;
    std::fs::write(dir.join("s.toml"), study).expect("write study");
    let dry = hmcc(&dir, &["doe", "s.toml", "--dry-run"]);
    assert_eq!(dry.status.code(), Some(0), "{}", stderr(&dry));
    assert_eq!(
        stdout(&dry)
            .lines()
            .filter(|l| l.starts_with("run "))
            .count(),
        4
    );
    let out = hmcc(&dir, &["doe", "s.toml", "--out", "res", "-j", "2"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("Comprehensive optimum"),
        "{}",
        stdout(&out)
    );
    let runs = std::fs::read_to_string(dir.join("res/runs.csv")).expect("runs.csv");
    let (h, lines) = read_csv_text(&runs);
    let rows: Vec<Vec<&str>> = lines.iter().map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4);
    let (tau0, j2, w1, w2) = (
        column(&h, "source.tau0"),
        column(&h, "J2.J"),
        column(&h, "w1"),
        column(&h, "w2"),
    );
    let num = |r: &Vec<&str>, c: usize| r[c].parse::<f64>().expect("number");
    let mut seen = vec![];
    for r in &rows {
        let p = num(r, w1) + num(r, j2) * num(r, w2);
        assert!(
            (p - num(r, tau0)).abs() < 1e-3 * num(r, tau0),
            "row {r:?}: momentum {p}"
        );
        seen.push((num(r, tau0), num(r, j2)));
    }
    seen.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
    assert_eq!(seen, vec![(5.0, 2.0), (5.0, 4.0), (10.0, 2.0), (10.0, 4.0)]);
    for f in ["report.md", "analysis.csv", "analysis.json"] {
        assert!(dir.join("res").join(f).is_file(), "missing {f}");
    }
    // the same results analysed from the CSV
    let again = hmcc(
        &dir,
        &[
            "doe",
            "analyze",
            "res/runs.csv",
            "--study",
            "s.toml",
            "--out",
            "res2",
        ],
    );
    assert_eq!(again.status.code(), Some(0), "{}", stderr(&again));
    assert!(dir.join("res2/report.md").is_file());
    let missing = hmcc(&dir, &["doe", "nope.toml"]);
    assert_eq!(missing.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn study_time_origin_counts_every_run_from_one_instant() {
    // a speed that holds 80 until tS, then approaches 100 with time constant tau: counted
    // from tS the switching time is tau ln(20 / (0.01 w_f)); `time_origin = 0.5` in the
    // study's [shift_quality] adds tS - 0.5 to every run, and the model's settings (no
    // origin) count from tS
    let dir = scratch("doe-origin");
    let model = r#"
model Approach
  parameter Real tS = 1;
  parameter Real tau = 0.1;
  Real w(start = 80, fixed = true);
  Real tq;
equation
  der(w) = if time < tS then 0 else (100 - w) / tau;
  tq = 10 + w / 10;
  annotation(experiment(StopTime = 4, Interval = 1e-3),
    __hmc(shiftQuality(speed = "w", torque = "tq", switchTime = "tS", wheelRadius = 1,
      axleRatio = 1)));
end Approach;
"#;
    std::fs::write(dir.join("Approach.hmc"), model).expect("write model");
    let study = |origin: &str| {
        format!(
            r#"
model = "Approach.hmc"
array = "L4"
[[factor]]
name = "A"
parameter = "tS"
levels = [1.0, 1.5]
[[factor]]
name = "B"
parameter = "tau"
levels = [0.1, 0.2]
[[response]]
name = "t"
metric = "switching_time"
{origin}
"#
        )
    };
    let mut tables = vec![];
    for (name, origin) in [
        ("own", ""),
        ("origin", "[shift_quality]\ntime_origin = 0.5"),
    ] {
        std::fs::write(dir.join(format!("{name}.toml")), study(origin)).expect("write study");
        let out = hmcc(
            &dir,
            &["doe", &format!("{name}.toml"), "--out", name, "-j", "2"],
        );
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        let runs = std::fs::read_to_string(dir.join(name).join("runs.csv")).expect("runs.csv");
        let (h, lines) = read_csv_text(&runs);
        let (ts, tau, t) = (column(&h, "tS"), column(&h, "tau"), column(&h, "t"));
        let rows: Vec<[f64; 3]> = lines
            .iter()
            .map(|l| {
                let r: Vec<f64> = l
                    .split(',')
                    .map(|x| x.parse().unwrap_or(f64::NAN))
                    .collect();
                [r[ts], r[tau], r[t]]
            })
            .collect();
        assert_eq!(rows.len(), 4);
        tables.push(rows);
    }
    for (own, origin) in tables[0].iter().zip(&tables[1]) {
        let [ts, tau, t] = *own;
        // w_f: the final mean is 100 to within e^-(2.5/0.2) of 20
        let analytic = tau * (20.0_f64 / (0.01 * 100.0)).ln();
        assert!(
            (t - analytic).abs() < 2e-3,
            "tS {ts}, tau {tau}: {t} vs {analytic}"
        );
        assert!(
            (origin[2] - (t + ts - 0.5)).abs() < 1e-9,
            "tS {ts}: {} vs {}",
            origin[2],
            t + ts - 0.5
        );
    }
    std::fs::write(
        dir.join("bad.toml"),
        study("[shift_quality]\ntime_origin = nan"),
    )
    .expect("write study");
    let bad = hmcc(&dir, &["doe", "bad.toml"]);
    assert_ne!(bad.status.code(), Some(0));
    assert!(stderr(&bad).contains("time_origin"), "{}", stderr(&bad));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn terminate_is_reported_with_its_time_and_message() {
    // a ball dropped from 1 m with restitution 0.8 stops at its third bounce:
    // t3 = t1 (1 + 2·0.8 + 2·0.8²), t1 = sqrt(2 h / g)
    let dir = scratch("terminate");
    let model = r#"
model Ball
  parameter Real e = 0.8;
  Real h(start = 1, fixed = true);
  Real v(start = 0, fixed = true);
  Integer bounces(start = 0, fixed = true);
equation
  der(h) = v;
  der(v) = -Modelica.Constants.g_n;
  when h <= 0 and v < 0 then
    reinit(v, -e * pre(v));
    bounces = pre(bounces) + 1;
  end when;
  when bounces >= 3 then
    terminate("three bounces");
  end when;
  annotation(experiment(StopTime = 5));
end Ball;
"#;
    std::fs::write(dir.join("Ball.hmc"), model).expect("write model");
    let out = hmcc(&dir, &["simulate", "Ball.hmc", "-o", "b.csv"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let t1 = (2.0_f64 / 9.80665).sqrt();
    let t3 = t1 * (1.0 + 2.0 * 0.8 + 2.0 * 0.64);
    let err = stderr(&out);
    let line = err
        .lines()
        .find(|l| l.contains("terminated by terminate() at t = "))
        .unwrap_or_else(|| panic!("no termination line in:\n{err}"));
    assert!(line.ends_with(": three bounces"), "{line}");
    let t: f64 = line
        .split("at t = ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .expect("a time");
    assert!((t - t3).abs() < 1e-6, "terminated at {t}, closed form {t3}");
    assert!(
        err.contains(&format!("simulated 0 s to {t} s")),
        "the summary names the end of the run:\n{err}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Header names of a CSV text (quotes removed) and the raw lines after it.
fn read_csv_text(text: &str) -> (Vec<String>, Vec<String>) {
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(|h| h.trim_matches('"').to_string())
        .collect();
    (header, lines.map(str::to_string).collect())
}

#[test]
fn simulate_plot_metrics_flag_and_runtime_failure() {
    let dir = scratch("plot");
    let d = drive();
    let d = d.to_str().expect("path");
    let plot = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.Chain",
            "--plot",
            "chain.svg",
        ],
    );
    assert_eq!(plot.status.code(), Some(0), "{}", stderr(&plot));
    let svg = std::fs::read_to_string(dir.join("chain.svg")).expect("plot written");
    assert!(svg.contains("<svg"), "not an SVG file");
    let bad_plot = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.Chain",
            "--plot",
            "chain.pdf",
        ],
    );
    assert_eq!(bad_plot.status.code(), Some(2));
    // no shiftQuality annotation: --metrics-json cannot be honoured
    let metrics = hmcc(
        &dir,
        &[
            "simulate",
            d,
            "--model",
            "Drive.Chain",
            "--metrics-json",
            "m.json",
        ],
    );
    assert_eq!(metrics.status.code(), Some(2), "{}", stderr(&metrics));
    assert!(!dir.join("m.json").exists());
    // x' = 1/(1 - x) from x(0) = 0 gives (1 - x)^2 = 1 - 2t: x' blows up at t = 0.5, so the
    // integration must fail there with a runtime error (E04xx) and write no result
    let model = "model Blowup\n  Real x(start = 0, fixed = true);\nequation\n  der(x) = 1 / (1 - x);\nend Blowup;\n";
    std::fs::write(dir.join("blowup.hmc"), model).expect("write model");
    let fail = hmcc(&dir, &["simulate", "blowup.hmc"]);
    assert_eq!(fail.status.code(), Some(1), "{}", stderr(&fail));
    let err = stderr(&fail);
    assert!(err.starts_with("blowup.hmc:4:3: error[E04"), "{err}");
    let at = err
        .split("at time ")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .and_then(|x| x.parse::<f64>().ok());
    assert!(
        at.is_some_and(|t| (t - 0.5).abs() < 1e-3),
        "failure time should be 0.5: {err}"
    );
    assert!(
        !dir.join("Blowup_res.csv").exists(),
        "a failed run writes no result file"
    );
    let _ = std::fs::remove_dir_all(dir);
}
