//! Benchmark of the results path as a user meets it: whole-process wall times (median of 5)
//! of `hmcc simulate` with its default output, next to the floors and goals of the project.
//!
//! * `hmcc simulate models/hm1_switch.hmc` (25 s at 1 ms, default recording, CSV);
//! * the same with `--vars '*'` (every column) to CSV and to MAT, for comparison;
//! * `hmcc simulate benches/data/two_inertias.hmc` (two inertias and a spring-damper,
//!   2,000 output intervals, default output);
//! * `hmcc doe studies/hm1_switch_l16.toml` with `-j 1` and `-j 2`.
//!
//! Run with `cargo bench --bench results`. Each command runs in a fresh temporary directory
//! (its result files go there). `HMCC_BENCH_RESULTS_TIMES=n` sets the number of timings.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median wall time of `times` runs of `hmcc args...` in `dir`.
fn time_hmcc(dir: &Path, args: &[&str], times: usize) -> Result<f64, String> {
    let mut v = Vec::new();
    for _ in 0..times {
        let start = Instant::now();
        let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
            .args(args)
            .current_dir(dir)
            .output()
            .map_err(|e| format!("cannot run hmcc: {e}"))?;
        v.push(start.elapsed().as_secs_f64());
        if !o.status.success() {
            return Err(format!(
                "hmcc {} failed: {}",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr)
            ));
        }
    }
    Ok(median(v))
}

/// The shipped study with an absolute model path, written into `dir`.
fn study_file(root: &Path, dir: &Path) -> Result<PathBuf, String> {
    let path = root.join("studies/hm1_switch_l16.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let model = root.join("models/hm1_switch.hmc");
    let out: String = text
        .lines()
        .map(|l| {
            if l.starts_with("model = ") {
                format!("model = {:?}\n", model.display().to_string())
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    let study = dir.join("study.toml");
    std::fs::write(&study, out).map_err(|e| e.to_string())?;
    Ok(study)
}

/// One timed command: its label, the arguments of `hmcc`, and (floor, goal) in seconds.
struct Case<'a> {
    label: &'a str,
    args: Vec<&'a str>,
    limits: Option<(f64, f64)>,
}

fn run() -> Result<(), String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("hmcc-bench-results-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let times = std::env::var("HMCC_BENCH_RESULTS_TIMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5usize)
        .max(1);
    let hm1 = root.join("models/hm1_switch.hmc").display().to_string();
    let small = root
        .join("benches/data/two_inertias.hmc")
        .display()
        .to_string();
    let study = study_file(&root, &dir)?.display().to_string();
    let out = dir.join("doe_out").display().to_string();
    // no floor for the comparison rows
    let case = |label, args, limits| Case {
        label,
        args,
        limits,
    };
    let cases = [
        case(
            "simulate hm1_switch (default output)",
            vec!["simulate", &hm1],
            Some((0.5, 0.1)),
        ),
        case(
            "simulate hm1_switch --vars '*' (CSV)",
            vec!["simulate", &hm1, "--vars", "*"],
            None,
        ),
        case(
            "simulate hm1_switch --vars '*' -o .mat",
            vec!["simulate", &hm1, "--vars", "*", "-o", "all.mat"],
            None,
        ),
        case(
            "simulate two_inertias (default output)",
            vec!["simulate", &small],
            Some((0.03, 0.02)),
        ),
        case(
            "doe hm1_switch_l16 -j 1",
            vec!["doe", &study, "--out", &out, "-j", "1"],
            None,
        ),
        case(
            "doe hm1_switch_l16 -j 2",
            vec!["doe", &study, "--out", &out, "-j", "2"],
            Some((1.0, 0.5)),
        ),
    ];
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("whole-process wall time, median of {times} ({cores} cores)");
    println!(
        "{:<42} {:>9} {:>7} {:>7}  verdict",
        "command", "median s", "floor", "goal"
    );
    let mut doe = Vec::new();
    for Case {
        label,
        args,
        limits,
    } in cases
    {
        let t = time_hmcc(&dir, &args, times)?;
        if label.starts_with("doe") {
            doe.push(t);
        }
        let (floor, goal, verdict) = match limits {
            Some((f, g)) => (
                format!("{f}"),
                format!("{g}"),
                if t <= g {
                    "goal met"
                } else if t <= f {
                    "floor met"
                } else {
                    "over the floor"
                },
            ),
            None => ("–".to_string(), "–".to_string(), ""),
        };
        println!("{label:<42} {t:>9.3} {floor:>7} {goal:>7}  {verdict}");
    }
    if let [one, two] = doe[..] {
        println!(
            "doe -j 2 / -j 1 = {:.2} ({})",
            two / one,
            if two < one {
                "two threads are faster"
            } else {
                "two threads are not faster: is the machine idle?"
            }
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench results: {e}");
        std::process::exit(1);
    }
}
