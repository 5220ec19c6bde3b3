//! `hmcc simulate`: compile a model, run it with IDA and write the results.
//!
//! Contract: the run settings come from the command line, else from the model's
//! `experiment(...)` annotation, else the defaults StartTime 0, StopTime 1, Tolerance 1e-6 and
//! Interval (stop − start)/500. `--params FILE` (a TOML table of `name = value`, read by
//! `hmcc_fit::parse_params`) and `--set` values are applied as modifiers when the model is
//! compiled (a name in both takes the `--set` value), so structural parameters (array sizes, conditional components, `if` equations on
//! parameters) take effect too. The result goes to `-o FILE` (`.csv` or `.mat`, MAT v4;
//! default `<Model>_res.csv` in the current directory); `--vars` picks the columns written and
//! plotted (default plot: the shift-quality speed and torque, then states, six at most). A summary of the solver statistics goes to stderr. When the model's vendor
//! annotation holds `__hmc(shiftQuality(...))`, the shift-quality table is printed to stdout
//! and, with `--metrics-json`, written as JSON.

use crate::compile::{model_error, Compiled, Session};
use crate::error::CliError;
use hmcc_compiler::dae::DaeSystem;
use hmcc_compiler::flat::AnnotationValue;
use hmcc_compiler::flatten::Override;
use hmcc_runtime::metrics::{shift_quality, ShiftQualitySpec};
use hmcc_runtime::output::{csv::write_csv, mat::write_mat, select_columns};
use hmcc_runtime::result::{ColumnKind, SimResult};
use hmcc_runtime::simulate::{result_columns, CompiledModel, SimOptions};
use std::path::{Path, PathBuf};

/// Largest number of variables plotted when `--vars` is not given.
const DEFAULT_PLOT_VARS: usize = 6;

/// Everything `hmcc simulate` was asked to do.
#[derive(Debug, Clone, Default)]
pub struct SimulateRequest {
    /// The model file.
    pub file: PathBuf,
    /// `--model`.
    pub model: Option<String>,
    /// `--start-time`.
    pub start_time: Option<f64>,
    /// `--stop-time`.
    pub stop_time: Option<f64>,
    /// `--tolerance`.
    pub tolerance: Option<f64>,
    /// `--interval`.
    pub interval: Option<f64>,
    /// `--set` values.
    pub overrides: Vec<Override>,
    /// `--params` file: more overrides, which `--set` wins over.
    pub params: Option<PathBuf>,
    /// `-o`.
    pub output: Option<PathBuf>,
    /// `--vars` patterns.
    pub vars: Vec<String>,
    /// `--plot`.
    pub plot: Option<PathBuf>,
    /// `--metrics-json`.
    pub metrics_json: Option<PathBuf>,
}

/// Run settings given explicitly (command line or study file); `None` falls back to the model.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunSettings {
    /// Start time.
    pub start_time: Option<f64>,
    /// Stop time.
    pub stop_time: Option<f64>,
    /// Relative tolerance.
    pub tolerance: Option<f64>,
    /// Output interval.
    pub interval: Option<f64>,
}

/// The solver options for `dae`: explicit settings, then the experiment annotation, then the
/// defaults. Inconsistent values are usage errors.
pub fn options(dae: &DaeSystem, s: RunSettings) -> Result<SimOptions, CliError> {
    let e = &dae.experiment;
    let start_time = s.start_time.or(e.start_time).unwrap_or(0.0);
    let stop_time = s.stop_time.or(e.stop_time).unwrap_or(1.0);
    let tolerance = s.tolerance.or(e.tolerance).unwrap_or(1e-6);
    let interval = s
        .interval
        .or(e.interval)
        .unwrap_or((stop_time - start_time) / 500.0);
    let bad = |m: String| Err(CliError::Usage(m));
    if !(start_time.is_finite() && stop_time.is_finite()) || stop_time <= start_time {
        return bad(format!(
            "the stop time ({stop_time}) must be after the start time ({start_time})"
        ));
    }
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return bad(format!(
            "the tolerance must be a positive number, not {tolerance}"
        ));
    }
    if !(interval.is_finite() && interval > 0.0) {
        return bad(format!(
            "the output interval must be a positive number, not {interval}"
        ));
    }
    Ok(SimOptions {
        start_time,
        stop_time,
        tolerance,
        interval,
        ..SimOptions::from_experiment(dae)
    })
}

/// Names of the columns a run records: the columns `selected` (indices into
/// [`result_columns`]) and those of them or of the shift-quality metrics (`spec`) that exist.
pub fn recorded_columns(
    dae: &DaeSystem,
    selected: &[usize],
    spec: Option<&ShiftQualitySpec>,
) -> Vec<String> {
    let cols = result_columns(dae);
    let mut names: Vec<String> = selected.iter().map(|&i| cols[i].name.clone()).collect();
    for n in spec.iter().flat_map(|s| s.columns()) {
        if cols.iter().any(|c| c.name == n) {
            names.push(n.to_string());
        }
    }
    names
}

/// Compiles the DAE for the runtime and simulates it; errors are rendered against `c`'s sources.
pub fn run_compiled(c: &Compiled, opts: &SimOptions) -> Result<SimResult, CliError> {
    let sources = &c.flattened.sources;
    let model =
        CompiledModel::new(&c.dae).map_err(|e| model_error(sources, &[e.to_diagnostic()]))?;
    model
        .simulate(opts)
        .map_err(|e| model_error(sources, &[e.to_diagnostic()]))
}

/// The `shiftQuality(...)` record of the model's `__hmc` annotation, if it has one.
pub fn shift_quality_spec(dae: &DaeSystem) -> Option<Result<ShiftQualitySpec, String>> {
    match dae.vendor_annotation.get("shiftQuality")? {
        AnnotationValue::Record(r) => Some(ShiftQualitySpec::from_annotation(r)),
        _ => Some(Err(
            "__hmc(shiftQuality = ...) must be a record: shiftQuality(speed = ..., ...)"
                .to_string(),
        )),
    }
}

fn seconds(x: f64) -> String {
    if x < 1.0 {
        format!("{:.1} ms", x * 1e3)
    } else {
        format!("{x:.3} s")
    }
}

/// The default result file: `<Model>_res.csv`.
pub fn default_output(model: &str) -> PathBuf {
    PathBuf::from(format!("{model}_res.csv"))
}

fn is_mat(path: &Path) -> Result<bool, CliError> {
    match path
        .extension()
        .and_then(|x| x.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("csv") => Ok(false),
        Some("mat") => Ok(true),
        _ => Err(CliError::Usage(format!(
            "{}: the result file must end in .csv or .mat",
            path.display()
        ))),
    }
}

/// Columns to plot: the `--vars` selection; else the speed and torque named by the
/// shift-quality annotation, if any, followed by the first states, up to
/// [`DEFAULT_PLOT_VARS`]; else the first time-varying columns.
fn plot_columns(
    dae: &DaeSystem,
    result: &SimResult,
    vars: &[String],
    spec: Option<&ShiftQualitySpec>,
) -> Result<Vec<usize>, CliError> {
    if !vars.is_empty() {
        return select_columns(&result.columns, vars).map_err(CliError::Usage);
    }
    let mut cols: Vec<usize> = spec
        .into_iter()
        .flat_map(|s| [s.speed.as_str(), s.torque.as_str()])
        .filter_map(|n| result.column(n))
        .collect();
    let states = dae
        .unknowns
        .iter()
        .filter(|u| u.differential)
        .filter_map(|u| {
            dae.variables
                .get(u.var)
                .and_then(|v| result.column(&v.name))
        });
    for c in states {
        if cols.len() >= DEFAULT_PLOT_VARS {
            break;
        }
        if !cols.contains(&c) {
            cols.push(c);
        }
    }
    if cols.is_empty() {
        cols = result
            .columns
            .iter()
            .enumerate()
            .filter(|(_, c)| c.kind == ColumnKind::Variable)
            .map(|(i, _)| i)
            .take(DEFAULT_PLOT_VARS)
            .collect();
    }
    Ok(cols)
}

/// The `--params` file's values, then the `--set` values (a name given with both takes the
/// `--set` value).
fn merged_overrides(req: &SimulateRequest) -> Result<Vec<Override>, CliError> {
    let Some(path) = &req.params else {
        return Ok(req.overrides.clone());
    };
    let text = crate::compile::read_input(path)?;
    let pairs = hmcc_fit::parse_params(&text, &path.display().to_string())
        .map_err(|e| CliError::Usage(format!("--params: {e}")))?;
    let mut out: Vec<Override> = pairs
        .into_iter()
        .filter(|(n, _)| !req.overrides.iter().any(|o| &o.name == n))
        .map(|(name, value)| Override { name, value })
        .collect();
    out.extend(req.overrides.iter().cloned());
    Ok(out)
}

/// `hmcc simulate`.
pub fn command(session: &Session, req: &SimulateRequest) -> Result<(), CliError> {
    let output = req.output.clone();
    if let Some(o) = &output {
        is_mat(o)?;
    }
    if let Some(p) = &req.plot {
        match p
            .extension()
            .and_then(|x| x.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("svg" | "png") => {}
            _ => {
                return Err(CliError::Usage(format!(
                    "{}: the plot file must end in .svg or .png",
                    p.display()
                )))
            }
        }
    }
    let overrides = merged_overrides(req)?;
    let c = session.compile(&req.file, req.model.as_deref(), &overrides)?;
    c.print_warnings();
    let settings = RunSettings {
        start_time: req.start_time,
        stop_time: req.stop_time,
        tolerance: req.tolerance,
        interval: req.interval,
    };
    let mut opts = options(&c.dae, settings)?;
    // a malformed metrics annotation is reported before the (possibly long) run
    let spec = shift_quality_spec(&c.dae)
        .transpose()
        .map_err(|e| CliError::Model(format!("{}: {e}", req.file.display())))?;
    if req.metrics_json.is_some() && spec.is_none() {
        return Err(CliError::Usage(format!(
            "--metrics-json: model {} has no __hmc(shiftQuality(...)) annotation",
            c.dae.name
        )));
    }
    if !req.vars.is_empty() {
        let names = select_columns(&result_columns(&c.dae), &req.vars)
            .map_err(|e| CliError::Usage(format!("--vars: {e}")))?;
        opts.outputs = Some(recorded_columns(&c.dae, &names, spec.as_ref()));
    }
    let result = run_compiled(&c, &opts)?;
    let output = output.unwrap_or_else(|| default_output(&c.dae.name));
    let vars = (!req.vars.is_empty()).then_some(req.vars.as_slice());
    let written = if is_mat(&output)? {
        write_mat(&result, vars, &output)
    } else {
        write_csv(&result, vars, &output)
    };
    written.map_err(|e| CliError::Model(format!("cannot write {}: {e}", output.display())))?;
    let s = &result.stats;
    eprintln!(
        "{}: simulated {} s to {} s: {} steps, {} residual evaluations, {} Jacobian evaluations, {} events",
        c.dae.name, opts.start_time, opts.stop_time, s.steps, s.residual_evals, s.jacobian_evals, s.events
    );
    eprintln!(
        "  initialization {}, integration {}; {} rows written to {}",
        seconds(s.init_seconds),
        seconds(s.integration_seconds),
        result.time.len(),
        output.display()
    );
    if let Some(p) = &req.plot {
        let mut cols = plot_columns(&c.dae, &result, &req.vars, spec.as_ref())?;
        // with a shift-quality annotation and no --vars, the filtered jerk joins speed and
        // torque (the paper's Figure 19)
        let jerk = match (&spec, req.vars.is_empty()) {
            (Some(s), true) => hmcc_runtime::metrics::jerk_series(&result, s).ok(),
            _ => None,
        };
        let plotted = match jerk {
            Some(j) => {
                let mut r = result.clone();
                r.columns.push(hmcc_runtime::result::Column {
                    name: "jerk (filtered)".to_string(),
                    unit: Some("m/s3".to_string()),
                    description: None,
                    kind: ColumnKind::Variable,
                });
                for (row, x) in r.data.iter_mut().zip(j) {
                    row.push(x);
                }
                cols.insert(2.min(cols.len()), r.columns.len() - 1);
                std::borrow::Cow::Owned(r)
            }
            None => std::borrow::Cow::Borrowed(&result),
        };
        hmcc_runtime::plot::plot(&plotted, &cols, p, &c.dae.name).map_err(CliError::Model)?;
        eprintln!("  plot written to {}", p.display());
    }
    if let Some(spec) = spec {
        let q = shift_quality(&result, &spec)
            .map_err(|e| CliError::Model(format!("shift quality: {e}")))?;
        print!("{}", q.table());
        if let Some(path) = &req.metrics_json {
            std::fs::write(path, q.to_json())
                .map_err(|e| CliError::Model(format!("cannot write {}: {e}", path.display())))?;
            eprintln!("  metrics written to {}", path.display());
        }
    }
    Ok(())
}
