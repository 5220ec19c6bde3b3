//! Scaling benchmark of the whole tool chain on a generated model: a chain of N
//! `Rotational.Components.Inertia` joined by N − 1 `Rotational.Components.SpringDamper`, the
//! first inertia displaced at t = 0 (a free, damped oscillation travelling down the chain).
//!
//! For N = 100, 1000, 10000 it reports the median time (of 5 runs, 3 for N ≥ 10000) of: parsing
//! the model text; flattening (`flatten_file`: parse, class resolution, instantiation,
//! connection expansion, minus the parse time); lowering (`lower`: alias elimination,
//! Pantelides, dummy derivatives, BLT, DAE construction); and compiling the DAE for the
//! runtime (`CompiledModel::new`). For N = 10, 100, 1000 it also simulates 1 s. Each table ends
//! with the ratio t(10N)/t(N) per stage: about 10 means linear scaling, about 100 quadratic.
//! The compile table is repeated for the same chain written as arrays of components
//! (`Inertia J[N]`, `SpringDamper S[N - 1]`, `connect` in a `for` loop).
//!
//! Run with `cargo bench --bench scaling`. `HMCC_BENCH_COMPILE=100,1000` and
//! `HMCC_BENCH_SIMULATE=10,100` choose other sizes (an empty value skips the part).
//! `HMCC_BENCH_FORMS=array` (or `written`) times only that form of the chain, and
//! `HMCC_BENCH_RUNS=1` sets the number of compile runs per size (for a profiler).
//! The standard library is read from `stdlib/` of this repository. Like the `hmcc` binary, the
//! benchmark allocates with mimalloc.

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use hmcc_lang::SourceId;
use hmcc_runtime::simulate::{CompiledModel, SimOptions};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Reads top-level packages from the repository's `stdlib/`.
struct StdlibDir(PathBuf);

impl SourceLoader for StdlibDir {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = self.0.join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (p.display().to_string(), t))
    }
}

/// The `.hmc` text of a chain of `n` inertias.
fn chain_model(n: usize) -> String {
    let mut s = format!("model Chain{n} \"{n} inertias joined by spring-dampers\"\n");
    for i in 1..=n {
        let phi0 = if i == 1 { 0.1 } else { 0.0 };
        s.push_str(&format!(
            "  Rotational.Components.Inertia J{i}(J = 0.1, phi(start = {phi0}, fixed = true), w(start = 0, fixed = true));\n"
        ));
    }
    for i in 1..n {
        s.push_str(&format!(
            "  Rotational.Components.SpringDamper S{i}(c = 1000, d = 1);\n"
        ));
    }
    s.push_str("equation\n");
    for i in 1..n {
        s.push_str(&format!("  connect(J{i}.flange_b, S{i}.flange_a);\n"));
        s.push_str(&format!("  connect(S{i}.flange_b, J{}.flange_a);\n", i + 1));
    }
    s.push_str(&format!("end Chain{n};\n"));
    s
}

/// A generator of the model text for size N.
type ModelText = fn(usize) -> String;

/// The same chain written as arrays of components, joined in a `for` loop.
fn chain_array_model(n: usize) -> String {
    let starts: Vec<&str> = (1..=n).map(|i| if i == 1 { "0.1" } else { "0" }).collect();
    format!(
        "model ChainArray{n} \"{n} inertias joined by spring-dampers, as arrays\"\n\
        \x20 Rotational.Components.Inertia J[{n}](each J = 0.1, phi(start = {{{}}}, each fixed = true), each w(start = 0, fixed = true));\n\
        \x20 Rotational.Components.SpringDamper S[{}](each c = 1000, each d = 1);\n\
        equation\n\
        \x20 for i in 1:{} loop\n\
        \x20   connect(J[i].flange_b, S[i].flange_a);\n\
        \x20   connect(S[i].flange_b, J[i + 1].flange_a);\n\
        \x20 end for;\n\
        end ChainArray{n};\n",
        starts.join(", "),
        n - 1,
        n - 1
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn sizes(var: &str, default: &[usize]) -> Vec<usize> {
    match std::env::var(var) {
        Ok(v) => v.split(',').filter_map(|x| x.trim().parse().ok()).collect(),
        Err(_) => default.to_vec(),
    }
}

/// Times of one compilation, seconds: parse, flatten, lower, runtime compile.
fn compile_once(n: usize, text: &str, stdlib: &Path) -> Result<([f64; 4], usize), String> {
    let t = Instant::now();
    hmcc_lang::parse(SourceId(0), text).map_err(|e| format!("parse: {e:?}"))?;
    let parse = t.elapsed().as_secs_f64();
    let input = CompileInput {
        file_name: format!("chain{n}.hmc"),
        text: text.to_string(),
        model: None,
        overrides: vec![],
    };
    let t = Instant::now();
    let flat = flatten_file(&mut StdlibDir(stdlib.to_path_buf()), &input)
        .map_err(|f| hmcc_lang::render(&f.sources, &f.diagnostics))?;
    let flatten = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (dae, _) = lower(&flat.flat).map_err(|d| hmcc_lang::render(&flat.sources, &d))?;
    let lowered = t.elapsed().as_secs_f64();
    let t = Instant::now();
    CompiledModel::new(&dae).map_err(|e| e.message.clone())?;
    let runtime = t.elapsed().as_secs_f64();
    Ok((
        [parse, (flatten - parse).max(0.0), lowered, runtime],
        flat.flat.variables.len(),
    ))
}

fn ratios(rows: &[(usize, Vec<f64>)], columns: usize) {
    for w in rows.windows(2) {
        let ((n0, a), (n1, b)) = (&w[0], &w[1]);
        let r: Vec<String> = (0..columns)
            .map(|k| format!("{:>10.1}", b[k] / a[k].max(1e-12)))
            .collect();
        println!("ratio t({n1})/t({n0}) {}", r.join(""));
    }
}

fn main() -> Result<(), String> {
    let stdlib = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("stdlib");
    let compile_sizes = sizes("HMCC_BENCH_COMPILE", &[100, 1000, 10000]);
    let variants: [(&str, ModelText); 2] = [
        ("compile (median seconds)", chain_model),
        (
            "\ncompile, the chain as arrays of components (median seconds)",
            chain_array_model,
        ),
    ];
    let forms = std::env::var("HMCC_BENCH_FORMS").unwrap_or_else(|_| "written,array".into());
    for ((title, model), form) in variants.into_iter().zip(["written", "array"]) {
        if compile_sizes.is_empty() {
            break;
        }
        if !forms.split(',').any(|f| f.trim() == form) {
            continue;
        }
        println!("{title}");
        println!(
            "{:>8} {:>9} {:>10}{:>10}{:>10}{:>10}",
            "N", "flat vars", "parse", "flatten", "lower", "runtime"
        );
        let mut rows = vec![];
        for &n in &compile_sizes {
            let text = model(n);
            let runs = std::env::var("HMCC_BENCH_RUNS")
                .ok()
                .and_then(|r| r.parse().ok())
                .unwrap_or(if n >= 10_000 { 3 } else { 5 });
            let mut per_stage = vec![vec![]; 4];
            let mut vars = 0;
            for _ in 0..runs {
                let (t, v) = compile_once(n, &text, &stdlib)?;
                vars = v;
                for (k, x) in t.iter().enumerate() {
                    per_stage[k].push(*x);
                }
            }
            let m: Vec<f64> = per_stage.into_iter().map(median).collect();
            println!(
                "{n:>8} {vars:>9} {:>10.4}{:>10.4}{:>10.4}{:>10.4}",
                m[0], m[1], m[2], m[3]
            );
            rows.push((n, m));
        }
        ratios(&rows, 4);
    }
    let sim_sizes = sizes("HMCC_BENCH_SIMULATE", &[10, 100, 1000]);
    if !sim_sizes.is_empty() {
        println!("\nsimulate 1 s (median seconds of 3 runs)");
        println!(
            "{:>8} {:>9} {:>10} {:>8} {:>10}",
            "N", "unknowns", "simulate", "steps", "res.evals"
        );
        let mut rows = vec![];
        for &n in &sim_sizes {
            let input = CompileInput {
                file_name: format!("chain{n}.hmc"),
                text: chain_model(n),
                model: None,
                overrides: vec![],
            };
            let flat = flatten_file(&mut StdlibDir(stdlib.to_path_buf()), &input)
                .map_err(|f| hmcc_lang::render(&f.sources, &f.diagnostics))?;
            let (dae, _) = lower(&flat.flat).map_err(|d| hmcc_lang::render(&flat.sources, &d))?;
            let model = CompiledModel::new(&dae).map_err(|e| e.message.clone())?;
            let opts = SimOptions {
                stop_time: 1.0,
                interval: 1e-3,
                ..SimOptions::from_experiment(&dae)
            };
            let mut times = vec![];
            let mut stats = None;
            for _ in 0..3 {
                let t = Instant::now();
                let r = model.simulate(&opts).map_err(|e| e.message.clone())?;
                times.push(t.elapsed().as_secs_f64());
                stats = Some(r.stats);
            }
            let s = stats.unwrap_or_default();
            let m = median(times);
            println!(
                "{n:>8} {:>9} {m:>10.4} {:>8} {:>10}",
                dae.unknowns.len(),
                s.steps,
                s.residual_evals
            );
            rows.push((n, vec![m]));
        }
        ratios(&rows, 1);
    }
    if std::env::var("HMCC_BENCH_MODELS").map_or(true, |v| !v.is_empty()) {
        shipped_models(&stdlib)?;
    }
    Ok(())
}

/// Compile (parse to `CompiledModel`) and simulate time of each shipped model over its own
/// experiment, median of 3 runs; the 25 s `hm1_switch` scenario is the one with a floor (0.5 s).
fn shipped_models(stdlib: &Path) -> Result<(), String> {
    println!("\nshipped models (median seconds of 3 runs, experiment annotation settings)");
    println!(
        "{:>18} {:>10} {:>10} {:>8} {:>8}",
        "model", "compile", "simulate", "steps", "events"
    );
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| e.to_string())?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
        .collect();
    files.sort();
    for f in files {
        let text = std::fs::read_to_string(&f).map_err(|e| e.to_string())?;
        let (mut tc, mut ts) = (vec![], vec![]);
        let mut stats = None;
        for _ in 0..3 {
            let t0 = Instant::now();
            let input = CompileInput {
                file_name: f.display().to_string(),
                text: text.clone(),
                model: None,
                overrides: vec![],
            };
            let flat = flatten_file(&mut StdlibDir(stdlib.to_path_buf()), &input)
                .map_err(|e| hmcc_lang::render(&e.sources, &e.diagnostics))?;
            let (dae, _) = lower(&flat.flat).map_err(|d| hmcc_lang::render(&flat.sources, &d))?;
            let model = CompiledModel::new(&dae).map_err(|e| e.message.clone())?;
            tc.push(t0.elapsed().as_secs_f64());
            let t1 = Instant::now();
            let r = model
                .simulate(&SimOptions::from_experiment(&dae))
                .map_err(|e| e.message.clone())?;
            ts.push(t1.elapsed().as_secs_f64());
            stats = Some(r.stats);
        }
        let s = stats.unwrap_or_default();
        let name = f
            .file_stem()
            .map(|x| x.to_string_lossy().to_string())
            .unwrap_or_default();
        println!(
            "{name:>18} {:>10.4} {:>10.4} {:>8} {:>8}",
            median(tc),
            median(ts),
            s.steps,
            s.events
        );
    }
    Ok(())
}
