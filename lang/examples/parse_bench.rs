//! Times `hmcc_lang::parse` on `.hmc` files given on the command line and prints, per file,
//! the size, the median and the minimum of several runs (default 7, `HMCC_PARSE_RUNS`).
//!
//! `cargo run --release -p hmcc-lang --example parse_bench -- /tmp/chain1000.hmc /tmp/chain10000.hmc`

use std::time::Instant;

fn main() {
    let runs: usize = std::env::var("HMCC_PARSE_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(7);
    let paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.is_empty() {
        eprintln!("usage: parse_bench FILE.hmc...");
        std::process::exit(2);
    }
    for path in paths {
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("{path}: {e}");
                std::process::exit(1);
            }
        };
        let mut times = Vec::with_capacity(runs);
        let mut ok = true;
        for _ in 0..runs {
            let t = Instant::now();
            let result = hmcc_lang::parse(hmcc_lang::SourceId(0), &text);
            times.push(t.elapsed().as_secs_f64());
            ok = result.is_ok();
            drop(result);
        }
        times.sort_by(f64::total_cmp);
        let median = times[runs / 2];
        println!(
            "{path}: {} bytes, {} runs, median {:.4} s, min {:.4} s ({:.1} MB/s){}",
            text.len(),
            runs,
            median,
            times[0],
            text.len() as f64 / median / 1e6,
            if ok { "" } else { ", parse error" }
        );
    }
}
