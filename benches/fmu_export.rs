//! Benchmark of `hmcc fmu`: whole-process wall time of exporting `models/hm1_switch.hmc`
//! (co-simulation, and both interfaces), median of several runs, against the floor of
//! issue 13 (under 2 s).
//!
//! Run with `cargo bench --bench fmu_export`. The FMUs go to a temporary directory.
//! `HMCC_BENCH_FMU_TIMES=n` sets the number of timings (default 7).

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

fn run() -> Result<(), String> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("hmcc-bench-fmu-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| e.to_string())?;
    let times = std::env::var("HMCC_BENCH_FMU_TIMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(7usize)
        .max(1);
    let model = root.join("models/hm1_switch.hmc").display().to_string();
    println!("hmcc fmu, median of {times} runs (whole process, wall time)");
    for kind in ["cs", "both"] {
        let fmu = dir.join(format!("HM1Switch_{kind}.fmu"));
        let fmu = fmu.display().to_string();
        let args = ["fmu", model.as_str(), "--kind", kind, "-o", fmu.as_str()];
        let mut v = Vec::with_capacity(times);
        for _ in 0..times {
            let start = Instant::now();
            let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
                .args(args)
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
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2];
        let verdict = if median < 2.0 { "meets" } else { "MISSES" };
        println!(
            "hmcc fmu models/hm1_switch.hmc --kind {kind}: median {median:.3} s (min {:.3} s, max {:.3} s); {verdict} the 2 s floor",
            v[0],
            v[v.len() - 1]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
