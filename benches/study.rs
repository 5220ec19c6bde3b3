//! Benchmark of `hmcc doe` as a user runs it: the wall time of the shipped L16 study of
//! `models/hm1_switch.hmc` (16 simulations of the 25 s scenario, range analysis, ANOVA, report
//! files), and of the same study with 16 repeats of every row (256 simulations), whose time
//! should be 16 times larger if the study scales linearly in the number of runs.
//!
//! Run with `cargo bench --bench study`. It prints the median of 5 timings of the 16-run study
//! and of 3 timings of the 256-run study, the time per run of each and their ratio.
//! `HMCC_BENCH_STUDY_TIMES=n` sets the number of timings of the 16-run study,
//! `HMCC_BENCH_STUDY_LARGE=0` skips the 256-run study, and `HMCC_BENCH_STUDY_JOBS=n` passes
//! `--jobs n` (default: all cores).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The shipped study file with an absolute model path and `repeats` repeats.
fn study_text(root: &Path, repeats: usize) -> Result<String, String> {
    let path = root.join("studies/hm1_switch_l16.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let model = root.join("models/hm1_switch.hmc");
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with("model = ") {
            out.push_str(&format!("model = {:?}\n", model.display().to_string()));
        } else if line.starts_with("repeats = ") {
            out.push_str(&format!("repeats = {repeats}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(out)
}

/// Seconds of one `hmcc doe` run of `study` writing into `out`.
fn time_doe(study: &Path, out: &Path, jobs: Option<usize>) -> Result<f64, String> {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hmcc"));
    cmd.arg("doe").arg(study).arg("--out").arg(out);
    if let Some(j) = jobs {
        cmd.arg("--jobs").arg(j.to_string());
    }
    let start = Instant::now();
    let o = cmd.output().map_err(|e| format!("cannot run hmcc: {e}"))?;
    let t = start.elapsed().as_secs_f64();
    if !o.status.success() {
        return Err(format!(
            "hmcc doe failed: {}",
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(t)
}

fn run() -> Result<(), String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("hmcc-bench-study-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let jobs = std::env::var("HMCC_BENCH_STUDY_JOBS")
        .ok()
        .and_then(|v| v.parse().ok());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "hmcc doe on studies/hm1_switch_l16.toml ({} parallel simulations, {cores} cores)",
        jobs.map_or_else(|| "default".to_string(), |j: usize| j.to_string())
    );
    println!(
        "{:>6} {:>8} {:>12} {:>12}",
        "runs", "timings", "median s", "s per run"
    );
    let mut per_run = Vec::new();
    let large = env_usize("HMCC_BENCH_STUDY_LARGE", 1) != 0;
    let cases: &[(usize, usize)] = if large {
        &[(1, env_usize("HMCC_BENCH_STUDY_TIMES", 5)), (16, 3)]
    } else {
        &[(1, env_usize("HMCC_BENCH_STUDY_TIMES", 5))]
    };
    for &(repeats, timings) in cases {
        let study = dir.join(format!("study_{repeats}.toml"));
        std::fs::write(&study, study_text(&root, repeats)?).map_err(|e| e.to_string())?;
        let out = dir.join(format!("out_{repeats}"));
        let mut times = Vec::new();
        for _ in 0..timings.max(1) {
            times.push(time_doe(&study, &out, jobs)?);
        }
        let runs = 16 * repeats;
        let m = median(times);
        per_run.push(m / runs as f64);
        println!(
            "{runs:>6} {:>8} {m:>12.3} {:>12.4}",
            timings.max(1),
            m / runs as f64
        );
    }
    if let [small, big] = per_run[..] {
        println!(
            "t(256)/t(16) = {:.2} (16 is linear; below 16, the fixed cost of compiling and reporting is spread over more runs)",
            16.0 * big / small
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench study: {e}");
        std::process::exit(1);
    }
}
