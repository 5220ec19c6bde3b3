//! Regression tests of the paper's model (`models/hm1_switch.hmc`) and its shipped L16 study.
//!
//! Contract: the four shift-quality metrics of the baseline (all clutches at 20 s, the paper's
//! run 16) and of the paper's optimum timing A1D1C1B2 (C1, C4, C5 at 19.5 s, C2 at 20 s,
//! run 5) are pinned to the values the calibrated defaults give (models/README.md, "Calibration"),
//! and the shipped study's comparison with the paper to its tally, so that a change to the
//! model, the library or the solver cannot move them silently. The pinned values are
//! simulation results recorded when the defaults were calibrated, not the paper's numbers;
//! the paper's are in the README beside them. Tolerances allow solver-level noise only.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A fresh temporary directory for one test.
fn scratch(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmcc-hm1-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a temporary directory");
    dir
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `hmcc simulate models/hm1_switch.hmc` with `--set` values; returns the metrics JSON.
fn metrics(tag: &str, sets: &[(&str, f64)]) -> Value {
    let dir = scratch(tag);
    let json = dir.join("m.json");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hmcc"));
    cmd.arg("simulate")
        .arg(root().join("models/hm1_switch.hmc"))
        .arg("-o")
        .arg(dir.join("r.csv"))
        .arg("--vars")
        .arg("n_e")
        .arg("--metrics-json")
        .arg(&json);
    for (n, v) in sets {
        cmd.arg("--set").arg(format!("{n}={v}"));
    }
    let out = cmd.output().expect("run hmcc");
    assert!(
        out.status.success(),
        "hmcc simulate failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("metrics file")).expect("JSON");
    let _ = std::fs::remove_dir_all(&dir);
    v
}

/// Checks the four metrics against pinned values, each within `rel` relative.
fn check(v: &Value, pinned: [f64; 4], rel: f64) {
    for (key, want) in [
        "velocity_drop",
        "dynamic_load_coefficient",
        "impact_strength",
        "switching_time",
    ]
    .iter()
    .zip(pinned)
    {
        let got = v[*key].as_f64().unwrap_or(f64::NAN);
        assert!(
            (got - want).abs() <= rel * want.abs(),
            "{key}: {got} moved from the pinned {want}"
        );
    }
}

// Pinned metrics of the calibrated defaults (δ as a fraction, γ, J in m/s³, t in s), recorded
// with `hmcc simulate models/hm1_switch.hmc --metrics-json`; they equal the simulated values of
// the fit's report (`hmcc fit studies/hm1_switch_fit.toml`).
const BASELINE: [f64; 4] = [0.1790697, 2.877580, 12.81751, 2.021049];
const OPTIMUM: [f64; 4] = [0.06320487, 1.545327, 6.507882, 1.715645];

/// The comparison summary of the shipped study with the calibrated defaults.
const PINNED_SUMMARY: &str = "Summary: the study agrees with the paper on 12 of 29 compared items: 12 of 25 simulation items (section 3.3, Tables 3–7) and 0 of 4 MIL-significance items (Tables 8–11).";

#[test]
fn baseline_metrics_are_pinned() {
    check(&metrics("baseline", &[]), BASELINE, 0.01);
}

#[test]
fn paper_optimum_metrics_are_pinned_and_improve_on_the_baseline() {
    let v = metrics(
        "optimum",
        &[("tC1", 19.5), ("tC2", 20.0), ("tC4", 19.5), ("tC5", 19.5)],
    );
    check(&v, OPTIMUM, 0.01);
    // the paper's optimum timing improves all four metrics here (the switching times both
    // counted from the study's earliest command, 19.5 s: models/README.md)
    for (i, key) in [
        "velocity_drop",
        "dynamic_load_coefficient",
        "impact_strength",
        "switching_time",
    ]
    .iter()
    .enumerate()
    {
        let got = v[*key].as_f64().unwrap_or(f64::NAN);
        assert!(
            got < BASELINE[i],
            "{key}: {got} does not improve on {}",
            BASELINE[i]
        );
    }
}

#[test]
fn shipped_study_comparison_tally_is_pinned() {
    let dir = scratch("study");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("doe")
        .arg(root().join("studies/hm1_switch_l16.toml"))
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("run hmcc doe");
    assert!(
        out.status.success(),
        "hmcc doe failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    let _ = std::fs::remove_dir_all(&dir);
    let summary = report
        .lines()
        .find(|l| l.starts_with("Summary: the study agrees with the paper on"))
        .expect("the report has a comparison summary");
    assert_eq!(summary, PINNED_SUMMARY, "the comparison tally moved");
    // every one of the 16 runs simulates (none is left out of the range analysis and ANOVA)
    assert!(
        !report.contains("## Failed runs"),
        "runs of the shipped study failed:\n{}",
        report
            .lines()
            .skip_while(|l| !l.starts_with("## Failed runs"))
            .take(20)
            .collect::<Vec<_>>()
            .join("\n")
    );
    let rows = report
        .lines()
        .filter(|l| {
            l.starts_with("| ")
                && l.split('|')
                    .nth(1)
                    .is_some_and(|c| c.trim().parse::<u32>().is_ok())
        })
        .count();
    assert!(rows >= 16, "the run table has {rows} rows, not 16");
    // the paper's self-contradiction is stated
    assert!(report.contains("The paper's two optima"));
}

/// `hmcc fit` (and `hmcc doe`) set the fitted parameters at run time on one compiled model.
/// An engaged clutch starts at the stroke where the main pressure balances spring and pack,
/// x = (p_main·A − F_0 + k_pack·s_clear)/(k_s + k_pack), which depends on `k_pack` and
/// `s_clear`: set at run time far from their defaults, the start must follow them (a start
/// value fixed at compile time kept the defaults' stroke, 10.1 mm instead of 3.1 mm here). The
/// fit's bounds pin `k_pack` to within 0.03 % of 3e8, the run sets `s_clear` = 3 mm, and the
/// largest stroke of C1 (engaged from the start until 20 s) must be that closed form.
#[test]
fn run_time_parameters_move_the_engaged_clutch_start() {
    let dir = scratch("runtime-start");
    let s_clear = 3e-3;
    let fit = dir.join("probe.toml");
    std::fs::write(
        &fit,
        format!(
            "name = \"probe\"\nmodel = {:?}\n\
             [[parameter]]\nname = \"k_pack\"\nmin = 2.999e8\nmax = 3.001e8\nstart = 3e8\nscale = \"linear\"\n\
             [[target]]\nkind = \"metric\"\nmetric = \"max(C1.x)\"\nvalue = 3.1e-3\nset = {{ s_clear = {s_clear} }}\n\
             [optimizer]\nmethod = \"nelder-mead\"\nmax_evaluations = 4\nseed = 7\n",
            root().join("models/hm1_switch.hmc")
        ),
    )
    .expect("write the fit file");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("fit")
        .arg(&fit)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .expect("run hmcc fit");
    assert!(
        out.status.success(),
        "hmcc fit failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/fit.json")).expect("fit.json"))
            .expect("JSON");
    let _ = std::fs::remove_dir_all(&dir);
    let k_pack = report["parameters"]["k_pack"]
        .as_f64()
        .expect("fitted k_pack");
    let got = report["targets"][0]["simulated"]
        .as_f64()
        .expect("simulated max(C1.x)");
    // HydraulicClutch defaults: A = 0.0106 m², F_0 = 1500 N, k_s = 1e5 N/m; p_main = 3.5 MPa
    let want = (3.5e6 * 0.0106 - 1500.0 + k_pack * s_clear) / (1e5 + k_pack);
    assert!(
        (got - want).abs() <= 1e-4 * want,
        "engaged stroke at the start: {got} m from hmcc fit, {want} m for k_pack = {k_pack}"
    );
}

/// A parameter set at run time on one compilation (as `hmcc doe` and `hmcc fit` do) gives the
/// run that `hmcc simulate --set` (the value compiled in) gives: `k_pack` and `s_clear` move
/// the engaged pistons' start stroke, whose guess comes from the compiled defaults. Before the
/// initialization converged past its tolerance, that start differed by its tolerance, and γ
/// by 4e-6. The steady strokes and pressures before the switch are compared to 1e-10; the
/// metrics only to 1e-4, because with the calibrated friction curve a relative change of 1e-9
/// in `s_clear` already moves γ and δ by about 7e-6 (the solver's noise at its tolerance;
/// models/README.md, "Calibration").
#[test]
fn run_time_and_compiled_in_parameters_give_the_same_metrics() {
    let dir = scratch("runtime-vs-compiled");
    let study = dir.join("one.toml");
    std::fs::write(
        &study,
        format!(
            "name = \"one\"\nmodel = {:?}\narray = \"L4\"\n\
             [[factor]]\nname = \"A\"\nparameter = \"k_pack\"\nlevels = [6e6, 6e6]\n\
             [[factor]]\nname = \"B\"\nparameter = \"s_clear\"\nlevels = [0.003, 0.003]\n\
             [[factor]]\nname = \"C\"\nparameter = \"tC1\"\nlevels = [20, 20]\n\
             [[response]]\nname = \"x1\"\nmetric = \"mean(C1.x, 0, 19)\"\n\
             [[response]]\nname = \"p5\"\nmetric = \"mean(C5.p, 0, 19)\"\n\
             [[response]]\nname = \"gamma\"\nmetric = \"dynamic_load_coefficient\"\ngoal = \"smaller\"\n\
             [[response]]\nname = \"delta\"\nmetric = \"velocity_drop\"\ngoal = \"smaller\"\n",
            root().join("models/hm1_switch.hmc").display().to_string()
        ),
    )
    .expect("write the study");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .args(["doe", "-j", "1", "--out"])
        .arg(dir.join("out"))
        .arg(&study)
        .output()
        .expect("run hmcc doe");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let runs = std::fs::read_to_string(dir.join("out/runs.csv")).expect("runs.csv");
    let header: Vec<&str> = runs.lines().next().unwrap_or_default().split(',').collect();
    let row: Vec<&str> = runs.lines().nth(1).unwrap_or_default().split(',').collect();
    let column = |name: &str| -> f64 {
        let k = header
            .iter()
            .position(|h| *h == name)
            .expect("a column of runs.csv");
        row[k].parse().expect("a number")
    };
    // the same values compiled in: metrics, and the strokes and pressures on the output grid
    let set_dir = scratch("runtime-vs-compiled-set");
    let (csv, json) = (set_dir.join("r.csv"), set_dir.join("m.json"));
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(root().join("models/hm1_switch.hmc"))
        .args([
            "--set",
            "k_pack=6e6",
            "--set",
            "s_clear=0.003",
            "--vars",
            "C1.x,C5.p",
        ])
        .arg("-o")
        .arg(&csv)
        .arg("--metrics-json")
        .arg(&json)
        .output()
        .expect("run hmcc simulate");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let compiled: Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("metrics file")).expect("JSON");
    let text = std::fs::read_to_string(&csv).expect("result CSV");
    let names: Vec<String> = text
        .lines()
        .next()
        .unwrap_or_default()
        .split(',')
        .map(|h| h.trim_matches('"').to_string())
        .collect();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    // time mean over [0, 19] s of the piecewise-linear result, as the study's `mean(v, 0, 19)`
    let mean = |name: &str| -> f64 {
        let k = names
            .iter()
            .position(|n| n == name)
            .expect("a result column");
        let mut integral = 0.0;
        for w in rows.windows(2) {
            let (t0, t1) = (w[0][0], w[1][0].min(19.0));
            if t1 > t0 {
                let y1 = w[0][k] + (w[1][k] - w[0][k]) * (t1 - t0) / (w[1][0] - t0);
                integral += 0.5 * (w[0][k] + y1) * (t1 - t0);
            }
        }
        integral / 19.0
    };
    for (column_name, name) in [("x1", "C1.x"), ("p5", "C5.p")] {
        let (a, b) = (column(column_name), mean(name));
        assert!(
            (a - b).abs() <= 1e-10 * b.abs(),
            "mean of {name} over 0..19 s: run time {a}, compiled in {b}"
        );
    }
    for (column_name, key) in [
        ("gamma", "dynamic_load_coefficient"),
        ("delta", "velocity_drop"),
    ] {
        let (a, b) = (
            column(column_name),
            compiled[key].as_f64().unwrap_or(f64::NAN),
        );
        assert!(
            (a - b).abs() <= 1e-4 * b.abs(),
            "{key}: run time {a}, compiled in {b}"
        );
    }
    let _ = std::fs::remove_dir_all(&set_dir);
    let _ = std::fs::remove_dir_all(&dir);
}
