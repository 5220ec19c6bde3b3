//! `hmcc fit FIT.toml`: calibrate model parameters with hmcc-fit.
//!
//! Contract: reads the fit file and its reference CSVs (unreadable or invalid: a usage error,
//! exit 2, located at file:line:column), compiles the model once with its own values (model
//! errors: exit 1; the `[simulation] parameters` are compiled in), checks that every fitted and `set` name is a parameter of the model and
//! that every compared column and metric variable is a result variable (else exit 2, located
//! in the fit file), and that the simulated time covers the reference times. Then it searches
//! with the fit's optimizer, evaluating each generation of candidates in parallel on the
//! shared compilation ([`crate::runs::ModelRuns`], `-j` threads, default all cores) through
//! hmcc-fit's `LocalExecutor`; a candidate whose simulation fails is penalized, not fatal. A
//! progress bar shows on a terminal, a line per generation otherwise. The result files
//! (`fit.json`, `report.md`, `fitted.toml`) go to `--out` (default `<name>_fit/` next to the
//! fit file), each written to a temporary file first and renamed into place once all three
//! are written. The fitted values and the objective are printed to stdout.

use crate::compile::{read_input, Compiled, Session};
use crate::error::CliError;
use crate::fitjob::SlurmExecutor;
use crate::runs::{metric_value, ModelRuns};
use crate::simulate::{options, recorded_columns, shift_quality_spec, RunSettings};
use crate::slurm::SlurmArgs;
use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::flat::VarKind;
use hmcc_compiler::flatten::Override;
use hmcc_fit::spec::TargetKind;
use hmcc_fit::{
    optimize, sensitivity, Executor, FitError, FitReport, FitSpec, LocalExecutor, Location,
    Problem, Progress, Reference, RunOutput, RunSpec, Simulator,
};
use hmcc_runtime::simulate::{result_columns, CompiledModel};
use hmcc_study::study::ShiftQualitySettings;
use hmcc_study::Metric;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything `hmcc fit` was asked to do.
#[derive(Debug, Clone)]
pub struct FitRequest {
    /// The fit file.
    pub file: PathBuf,
    /// `--out`: result directory.
    pub out: Option<PathBuf>,
    /// `-j`: parallel simulations.
    pub jobs: Option<usize>,
    /// `--executor slurm` and its options; `None`: the local executor.
    pub slurm: Option<SlurmArgs>,
}

fn usage(e: FitError) -> CliError {
    CliError::Usage(e.to_string())
}

/// Simulates one run of a fit on the shared compilation.
pub(crate) struct FitSimulator<'a> {
    runs: &'a ModelRuns<'a>,
}

/// The result variable a metric reads, if it reads one.
fn metric_variable(m: &Metric) -> Option<&str> {
    match m {
        Metric::Max(v) | Metric::Min(v) | Metric::Final(v) => Some(v),
        Metric::Mean { var, .. } => Some(var),
        Metric::VelocityDrop
        | Metric::DynamicLoadCoefficient
        | Metric::ImpactStrength
        | Metric::ImpactStrengthLow
        | Metric::SwitchingTime => None,
    }
}

impl Simulator for FitSimulator<'_> {
    fn simulate(&self, run: &RunSpec, parameters: &[(String, f64)]) -> Result<RunOutput, String> {
        let outputs = |dae: &DaeSystem| -> Vec<String> {
            let mut names: Vec<String> = run.columns.clone();
            names.extend(
                run.metrics
                    .iter()
                    .filter_map(metric_variable)
                    .map(str::to_string),
            );
            let spec = shift_quality_spec(dae).and_then(Result::ok);
            names.extend(recorded_columns(dae, &[], spec.as_ref()));
            names.sort();
            names.dedup();
            names
        };
        let s = self.runs.simulate(parameters, &outputs)?;
        let columns = run
            .columns
            .iter()
            .map(|c| {
                s.result
                    .series(c)
                    .ok_or_else(|| format!("the result has no column `{c}`"))
            })
            .collect::<Result<Vec<_>, String>>()?;
        let metrics = run
            .metrics
            .iter()
            .map(|m| metric_value(m, &s.result, s.quality.as_ref()))
            .collect::<Result<Vec<_>, String>>()?;
        Ok(RunOutput {
            time: s.result.time,
            columns,
            metrics,
        })
    }
}

/// Checks the fit's names against the compiled model; warns about structural parameters.
fn check_names(problem: &Problem, c: &Compiled) -> Result<(), CliError> {
    let flat = &c.flattened.flat;
    let model = &c.dae.name;
    let parameter = |name: &str, at: &Location, what: &str| -> Result<(), CliError> {
        match flat.variables.get(name) {
            Some(v) if v.kind == VarKind::Parameter => Ok(()),
            Some(_) => Err(usage(FitError::at(
                at.clone(),
                format!("`{name}` ({what}) is a variable of {model}, not a parameter"),
            ))),
            None => {
                let near: Vec<&str> = flat
                    .variables
                    .values()
                    .filter(|v| v.kind == VarKind::Parameter)
                    .map(|v| v.name.as_str())
                    .filter(|n| n.ends_with(name.rsplit('.').next().unwrap_or(name)))
                    .take(5)
                    .collect();
                let hint = if near.is_empty() {
                    String::new()
                } else {
                    format!(" (parameters with that last part: {})", near.join(", "))
                };
                Err(usage(FitError::at(
                    at.clone(),
                    format!("{model} has no parameter `{name}` ({what}){hint}"),
                )))
            }
        }
    };
    let runtime = |name: &str| {
        c.dae
            .var_id(name)
            .is_some_and(|v| c.dae.variables[v].role == VarRole::Parameter)
    };
    for p in &problem.spec.parameters {
        parameter(&p.name, &p.location, "fitted")?;
        if !runtime(&p.name) {
            eprintln!(
                "warning: {}: `{}` is a structural parameter of {model}: every candidate compiles the model again (slow)",
                p.location, p.name
            );
        }
    }
    let columns = result_columns(&c.dae);
    let is_column = |n: &str| columns.iter().any(|c| c.name == n);
    for t in &problem.spec.targets {
        for (name, _) in &t.set {
            parameter(name, &t.location, "set by this target")?;
            if !runtime(name) {
                eprintln!(
                    "warning: {}: `{name}` is a structural parameter of {model}: this target's run compiles the model again for every candidate (fix it in [simulation] parameters if it is the same for all runs)",
                    t.location
                );
            }
        }
        match &t.kind {
            TargetKind::Trajectory {
                columns: cols,
                columns_location,
                ..
            } => {
                if let Some(missing) = cols.iter().find(|n| !is_column(n)) {
                    return Err(usage(FitError::at(
                        columns_location.clone(),
                        format!("{model} has no result variable `{missing}`"),
                    )));
                }
            }
            TargetKind::Metric { metric, .. } => {
                if let Some(v) = metric_variable(metric).filter(|v| !is_column(v)) {
                    return Err(usage(FitError::at(
                        t.location.clone(),
                        format!("metric {metric}: {model} has no result variable `{v}`"),
                    )));
                }
                if metric_variable(metric).is_none() && shift_quality_spec(&c.dae).is_none() {
                    return Err(usage(FitError::at(
                        t.location.clone(),
                        format!("metric {metric} needs a __hmc(shiftQuality(...)) annotation on {model}"),
                    )));
                }
            }
        }
    }
    let sim = &problem.spec.simulation;
    if let Some(at) = &sim.parameters_location {
        for (name, _) in &sim.parameters {
            parameter(name, at, "fixed in [simulation] parameters")?;
        }
    }
    Ok(())
}

/// Writes `files` into `dir`: every file to a temporary name first, then all renamed.
fn write_all(dir: &Path, files: &[(String, String)]) -> Result<(), CliError> {
    let fail = |what: &str, p: &Path, e: std::io::Error| {
        CliError::Model(format!("cannot {what} {}: {e}", p.display()))
    };
    std::fs::create_dir_all(dir).map_err(|e| fail("create", dir, e))?;
    let pid = std::process::id();
    let mut written = Vec::new();
    for (name, text) in files {
        let tmp = dir.join(format!(".{name}.tmp-{pid}"));
        if let Err(e) = std::fs::write(&tmp, text) {
            for (t, _) in &written {
                let _ = std::fs::remove_file(t);
            }
            let _ = std::fs::remove_file(&tmp);
            return Err(fail("write", &tmp, e));
        }
        written.push((tmp, dir.join(name)));
    }
    for (tmp, path) in &written {
        std::fs::rename(tmp, path).map_err(|e| fail("write", path, e))?;
    }
    Ok(())
}

/// The progress display: a bar on a terminal, a line per generation otherwise.
struct Reporter {
    bar: Option<ProgressBar>,
    last_generation: Option<usize>,
}

impl Reporter {
    fn new(max: usize) -> Reporter {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(max as u64);
            if let Ok(style) = ProgressStyle::with_template(
                "fit [{bar:30}] {pos}/{len} evaluations, {elapsed} ({eta} left) {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Reporter {
            bar,
            last_generation: None,
        }
    }

    fn update(&mut self, p: &Progress) {
        let best = p.best.map_or("–".to_string(), |b| format!("{b:.4e}"));
        match &self.bar {
            Some(bar) => {
                bar.set_position(p.evaluations as u64);
                bar.set_message(format!("best {best}, {} failed", p.failed));
            }
            None if self.last_generation != Some(p.generation) => {
                self.last_generation = Some(p.generation);
                eprintln!(
                    "generation {}: {}/{} evaluations, best objective {best}, {} failed",
                    p.generation, p.evaluations, p.max_evaluations, p.failed
                );
            }
            None => {}
        }
    }

    /// Leaves the bar where the search stopped (it may stop before the budget is spent).
    fn finish(&self) {
        if let Some(bar) = &self.bar {
            if let Ok(style) = ProgressStyle::with_template(
                "fit [{bar:30}] {pos}/{len} evaluations in {elapsed} {msg}",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.abandon();
        }
    }
}

/// A fit file, checked against its compiled model: the problem and the shared compilation
/// that every candidate runs on.
pub(crate) struct Prepared<'a> {
    /// The targets grouped into runs, with their references.
    pub(crate) problem: Problem,
    /// The model compiled once, with the `[simulation] parameters` compiled in.
    pub(crate) runs: ModelRuns<'a>,
}

impl Prepared<'_> {
    /// The local executor on the shared compilation (the current rayon pool).
    pub(crate) fn local(&self) -> LocalExecutor<FitSimulator<'_>> {
        LocalExecutor {
            simulator: FitSimulator { runs: &self.runs },
        }
    }
}

/// Parses the fit file `shown` (its text, with paths relative to `dir`), loads its reference
/// CSVs, compiles the model and checks the fit's names against it. `copy` maps each file the
/// fit names (the model and the CSVs, as resolved against `dir`) to the file that is read:
/// the file itself for `hmcc fit`, the job's copy in a cluster task.
pub(crate) fn prepare<'a>(
    session: &'a Session,
    text: &str,
    shown: &str,
    dir: &Path,
    copy: &dyn Fn(&Path) -> PathBuf,
) -> Result<Prepared<'a>, CliError> {
    let mut spec = FitSpec::parse(text, shown, dir).map_err(usage)?;
    spec.model = copy(&spec.model);
    let problem = Problem::new(spec, |path| {
        let path = copy(path);
        let csv = std::fs::read_to_string(&path)
            .map_err(|e| FitError::new(format!("cannot read {}: {e}", path.display())))?;
        Reference::parse(&csv, &path.display().to_string())
    })
    .map_err(usage)?;
    let spec = &problem.spec;
    read_input(&spec.model)?;
    let plain = session.compile(&spec.model, spec.model_name.as_deref(), &[])?;
    check_names(&problem, &plain)?;
    // the fixed parameters are compiled in, so that structural ones need no recompilation
    let base_overrides: Vec<Override> = spec
        .simulation
        .parameters
        .iter()
        .map(|(name, value)| Override {
            name: name.clone(),
            value: *value,
        })
        .collect();
    let compiled = if base_overrides.is_empty() {
        plain
    } else {
        session.compile(&spec.model, spec.model_name.as_deref(), &base_overrides)?
    };
    compiled.print_warnings();
    let sim = &spec.simulation;
    let settings = RunSettings {
        start_time: sim.start_time,
        stop_time: sim.stop_time,
        tolerance: sim.rtol,
        interval: sim.output_interval,
    };
    let opts = options(&compiled.dae, settings)?;
    if let Some((lo, hi)) = problem.time_span() {
        if lo < opts.start_time || hi > opts.stop_time {
            return Err(CliError::Usage(format!(
                "{shown}: the reference data span {lo} s to {hi} s, but the runs simulate {} s to {} s: set [simulation] start_time and stop_time to cover them",
                opts.start_time, opts.stop_time
            )));
        }
    }
    let model = CompiledModel::new(&compiled.dae).map_err(|e| {
        crate::compile::model_error(&compiled.flattened.sources, &[e.to_diagnostic()])
    })?;
    let runs = ModelRuns {
        session,
        file: problem.spec.model.clone(),
        class: problem.spec.model_name.clone(),
        settings,
        base: Some((compiled, model)),
        base_overrides,
        quality: ShiftQualitySettings::default(),
    };
    Ok(Prepared { problem, runs })
}

/// `hmcc fit FIT.toml`.
pub fn run(session: &Session, req: &FitRequest) -> Result<(), CliError> {
    let clock = Instant::now();
    let text = read_input(&req.file)?;
    let dir = match req.file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let shown = req.file.display().to_string();
    if let Some(n) = req.jobs {
        if req.slurm.is_some() {
            return Err(CliError::Usage(
                "--executor slurm: -j works with the local executor only (a task runs SLURM_CPUS_PER_TASK simulations at once)".to_string(),
            ));
        }
        if n == 0 {
            return Err(CliError::Usage("-j must be at least 1".to_string()));
        }
        // fails only if the pool was built already, which cannot happen before this point
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
    let prepared = prepare(session, &text, &shown, &dir, &|p| p.to_path_buf())?;
    let problem = &prepared.problem;
    let spec = &problem.spec;
    let out = req
        .out
        .clone()
        .unwrap_or_else(|| dir.join(format!("{}_fit", spec.name)));
    let local = prepared.local();
    let cluster = match &req.slurm {
        Some(options) => Some(SlurmExecutor::create(
            session, &req.file, &dir, &prepared, &out, options,
        )?),
        None => None,
    };
    let executor: &dyn Executor = match &cluster {
        Some(c) => c,
        None => &local,
    };
    eprintln!(
        "{}: fitting {} parameter(s) to {} target(s) ({} run(s) per candidate) with {}, at most {} evaluations",
        spec.name,
        spec.parameters.len(),
        spec.targets.len(),
        problem.runs.len(),
        spec.optimizer.method,
        spec.optimizer.max_evaluations
    );
    let mut reporter = Reporter::new(spec.optimizer.max_evaluations);
    let outcome = optimize(problem, executor, &mut |p| reporter.update(p));
    reporter.finish();
    if let Some(e) = cluster.as_ref().and_then(SlurmExecutor::fatal) {
        return Err(e);
    }
    let outcome = outcome.map_err(|e| CliError::Model(format!("{shown}: {e}")))?;
    let sens = sensitivity(problem, executor, &outcome.parameters, &outcome.evaluation);
    if let Some(e) = cluster.as_ref().and_then(SlurmExecutor::fatal) {
        return Err(e);
    }
    let report = FitReport {
        problem,
        outcome: &outcome,
        sensitivity: &sens,
        seconds: clock.elapsed().as_secs_f64(),
        fit_file: shown.clone(),
    };
    write_all(&out, &report.files())?;
    eprintln!(
        "{}: {} evaluations ({} failed) in {:.1} s; {}",
        spec.name, outcome.evaluations, outcome.failed, report.seconds, outcome.stop
    );
    println!(
        "objective {:.6e} (start {:.6e})",
        outcome.evaluation.objective, outcome.start.objective
    );
    for (name, value) in report.fitted() {
        println!("{name} = {value}");
    }
    for (a, b, r) in &sens.confounded {
        eprintln!("warning: the targets cannot tell `{a}` and `{b}` apart (correlation {r:+.3}); see report.md");
    }
    for name in &sens.unidentifiable {
        eprintln!("warning: `{name}` does not affect any target; see report.md");
    }
    eprintln!(
        "wrote fit.json, report.md and fitted.toml to {}",
        out.display()
    );
    Ok(())
}
