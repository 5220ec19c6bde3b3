//! Times flattening and lowering of one `.hmc` file (library root `stdlib/`), printing the
//! median of several runs per stage; a profiling driver for compiler developers:
//! `cargo run --release -p hmcc-compiler --example stage_times -- FILE [RUNS]`.
//! As in the scaling benchmark, the flatten time is that of `pipeline::flatten_file` less the
//! time of parsing the file on its own (timed first). Besides wall
//! time it reports the CPU time of the thread (from `/proc/thread-self/schedstat`), which is
//! steadier on a shared machine.

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use std::time::Instant;

/// Reads top-level packages from a directory of `.hmc` files.
struct DirLoader(std::path::PathBuf);

impl SourceLoader for DirLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = self.0.join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (p.display().to_string(), t))
    }
}

/// CPU time of this thread so far, seconds (0 where `/proc` does not tell).
fn cpu_time() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |ns| ns * 1e-9)
}

/// Wall and CPU seconds since `(wall, cpu)`.
fn since((wall, cpu): (Instant, f64)) -> (f64, f64) {
    (wall.elapsed().as_secs_f64(), cpu_time() - cpu)
}

/// The middle value of `v` (the upper one of an even count).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// `wall s (cpu s)`: the medians of a stage's times.
fn show(times: Vec<(f64, f64)>) -> String {
    let (wall, cpu): (Vec<f64>, Vec<f64>) = times.into_iter().unzip();
    format!("{:.3} s (cpu {:.3} s)", median(wall), median(cpu))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: stage_times FILE [RUNS]");
        std::process::exit(2);
    };
    let runs: usize = args.get(2).and_then(|r| r.parse().ok()).unwrap_or(3);
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../stdlib");
    let input = CompileInput {
        file_name: path.clone(),
        text,
        model: None,
        overrides: vec![],
    };
    let (mut parse_times, mut flatten_times, mut lower_times) = (vec![], vec![], vec![]);
    for _ in 0..runs.max(1) {
        let t = (Instant::now(), cpu_time());
        if hmcc_lang::parse(hmcc_lang::SourceId(0), &input.text).is_err() {
            eprintln!("{path} does not parse");
            std::process::exit(1);
        }
        let parse = since(t);
        parse_times.push(parse);
        let t = (Instant::now(), cpu_time());
        let flat = match flatten_file(&mut DirLoader(root.clone()), &input) {
            Ok(f) => f,
            Err(f) => {
                eprint!("{}", hmcc_lang::render(&f.sources, &f.diagnostics));
                std::process::exit(1);
            }
        };
        let (wall, cpu) = since(t);
        flatten_times.push(((wall - parse.0).max(0.0), (cpu - parse.1).max(0.0)));
        let t = (Instant::now(), cpu_time());
        if let Err(d) = lower(&flat.flat) {
            eprint!("{}", hmcc_lang::render(&flat.sources, &d));
            std::process::exit(1);
        }
        lower_times.push(since(t));
    }
    println!(
        "parse {}, flatten {}, lower {} (median of {runs})",
        show(parse_times),
        show(flatten_times),
        show(lower_times)
    );
}
