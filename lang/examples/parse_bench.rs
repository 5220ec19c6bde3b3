//! Times `hmcc_lang::parse` on `.hmc` files given on the command line. Per file it prints the
//! size and, over several runs (default 9, `HMCC_PARSE_RUNS`), the median and minimum time of
//! the parse alone and of the parse plus dropping the tree (what `benches/scaling.rs` counts
//! as parse time), and the parse-plus-drop time of the first run (fresh heap, as in one
//! `hmcc` invocation).
//!
//! `cargo run --release -p hmcc-lang --example parse_bench -- /tmp/chain1000.hmc /tmp/chain10000.hmc`

use std::time::Instant;

fn main() {
    let runs: usize = std::env::var("HMCC_PARSE_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(9);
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
        let mut parse = Vec::with_capacity(runs);
        let mut with_drop = Vec::with_capacity(runs);
        let mut ok = true;
        for _ in 0..runs {
            let t = Instant::now();
            let result = hmcc_lang::parse(hmcc_lang::SourceId(0), &text);
            parse.push(t.elapsed().as_secs_f64());
            ok = result.is_ok();
            drop(result);
            with_drop.push(t.elapsed().as_secs_f64());
        }
        let first = with_drop[0];
        let stats = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            (v[v.len() / 2], v[0])
        };
        let (median, min) = stats(&mut parse);
        let (median_d, min_d) = stats(&mut with_drop);
        println!(
            "{path}: {} bytes, {runs} runs: parse median {median:.4} s (min {min:.4}, {:.1} MB/s); \
             parse+drop median {median_d:.4} s (min {min_d:.4}, first {first:.4}){}",
            text.len(),
            text.len() as f64 / median / 1e6,
            if ok { "" } else { "; parse error" }
        );
    }
}
