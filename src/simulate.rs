//! `hmcc simulate`: compile a model, run it with IDA and write the results.
//!
//! Contract: the run settings come from the command line, else from the model's
//! `experiment(...)` annotation, else the defaults StartTime 0, StopTime 1, Tolerance 1e-6 and
//! Interval (stop − start)/500. `--params FILE` (a TOML table of `name = value`, read by
//! `hmcc_fit::parse_params`) and `--set` values are applied as modifiers when the model is
//! compiled (a name in both takes the `--set` value), so structural parameters (array sizes, conditional components, `if` equations on
//! parameters) take effect too. The result goes to `-o FILE` (`.csv` or `.mat`, MAT v4;
//! default `<Model>_res.csv` in the current directory); `--vars` picks the columns recorded,
//! written and plotted, and without it a run records the top-level variables, the states and
//! the shift-quality columns (with a MAT file also the top-level parameters; `--vars '*'`:
//! every column). `--plot` draws one panel per `--vars` column in the order given,
//! `--plot-group` overlays columns in panels, `--plot-window` limits the time range (default
//! plot: the shift-quality speed, torque and filtered jerk, then the top-level variables, then
//! states that are not angles, six panels at most). A summary of the solver statistics goes to
//! stderr. When the model's vendor
//! annotation holds `__hmc(shiftQuality(...))`, the shift-quality table is printed to stdout
//! and, with `--metrics-json`, written as JSON.

use crate::compile::{model_error, Compiled, Session};
use crate::error::CliError;
use hmcc_compiler::dae::DaeSystem;
use hmcc_compiler::flat::AnnotationValue;
use hmcc_compiler::flatten::Override;
use hmcc_runtime::metrics::{shift_quality, ShiftQualitySpec};
use hmcc_runtime::output::{csv::write_csv, mat::write_mat, select_columns};
use hmcc_runtime::plot::{plot_figure, Figure};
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
    /// `--plot-group`: panels separated by `;`, globs of one panel by `,`.
    pub plot_group: Option<String>,
    /// `--plot-window`: the plotted time range; an open side is the run's start or end.
    pub plot_window: Option<(Option<f64>, Option<f64>)>,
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
    // a value read from the experiment annotation is an error in the model file (exit 1),
    // one given on the command line is a usage error (exit 2)
    let annotated = [
        s.start_time.is_none() && e.start_time.is_some(),
        s.stop_time.is_none() && e.stop_time.is_some(),
        s.tolerance.is_none() && e.tolerance.is_some(),
        s.interval.is_none() && e.interval.is_some(),
    ];
    let blame = |which: &[usize], m: String| {
        if which.iter().any(|&i| annotated[i]) {
            CliError::Model(format!(
                "the experiment annotation of model {}: {m}",
                dae.name
            ))
        } else {
            CliError::Usage(m)
        }
    };
    if !(start_time.is_finite() && stop_time.is_finite()) || stop_time <= start_time {
        return Err(blame(
            &[0, 1],
            format!("the stop time ({stop_time}) must be after the start time ({start_time})"),
        ));
    }
    if !(stop_time - start_time).is_finite() {
        return Err(blame(
            &[0, 1],
            format!(
                "the run from {start_time} s to {stop_time} s spans more time than a \
                 floating-point number holds; give a shorter run with --start-time/--stop-time"
            ),
        ));
    }
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(blame(
            &[2],
            format!("the tolerance must be a positive number, not {tolerance}"),
        ));
    }
    if !(interval.is_finite() && interval > 0.0) {
        return Err(blame(
            &[3],
            format!("the output interval must be a positive number, not {interval}"),
        ));
    }
    check_grid(start_time, stop_time, interval, max_output_rows()?).map_err(|e| match e {
        CliError::Usage(m) => blame(&[0, 1, 3], m),
        other => other,
    })?;
    Ok(SimOptions {
        start_time,
        stop_time,
        tolerance,
        interval,
        ..SimOptions::from_experiment(dae)
    })
}

/// The default of the largest output grid a run may ask for, in rows.
pub const DEFAULT_MAX_OUTPUT_ROWS: u64 = 10_000_000;

/// The environment variable that lifts (or lowers) [`DEFAULT_MAX_OUTPUT_ROWS`].
pub const MAX_ROWS_VAR: &str = "HMCC_MAX_ROWS";

/// The row limit: `HMCC_MAX_ROWS` if set, else [`DEFAULT_MAX_OUTPUT_ROWS`].
fn max_output_rows() -> Result<u64, CliError> {
    match std::env::var(MAX_ROWS_VAR) {
        Err(_) => Ok(DEFAULT_MAX_OUTPUT_ROWS),
        Ok(v) => v.trim().parse::<u64>().map_err(|_| {
            CliError::Usage(format!(
                "{MAX_ROWS_VAR}={v}: give the largest number of output rows as a whole number"
            ))
        }),
    }
}

/// Refuses an output grid that cannot be walked: an interval too small to advance time from
/// the start or stop time (in floating point `t + dt == t`), a span that overflows, or more
/// rows than `max_rows`.
pub fn check_grid(start: f64, stop: f64, interval: f64, max_rows: u64) -> Result<(), CliError> {
    let span = stop - start;
    let advances = start + interval > start && stop - interval < stop;
    if !span.is_finite() {
        return Err(CliError::Usage(format!(
            "the run from {start} s to {stop} s spans more time than a floating-point number holds; \
             give a shorter run with --start-time/--stop-time"
        )));
    }
    if !advances {
        return Err(CliError::Usage(format!(
            "the output interval {interval} s is too small to advance time at {} s \
             (t + interval == t in floating point); give a larger --interval",
            if start + interval > start {
                stop
            } else {
                start
            }
        )));
    }
    let rows = span / interval + 1.0;
    if rows > max_rows as f64 {
        return Err(CliError::Usage(format!(
            "the output interval {interval} s asks for {rows:.3e} rows from {start} s to {stop} s, \
             more than the limit of {max_rows}; give an --interval of at least {:e} s, or lift \
             the limit with the environment variable {MAX_ROWS_VAR}=N",
            span / (max_rows as f64 - 1.0).max(1.0)
        )));
    }
    Ok(())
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

/// Indices of the columns (into `columns`) that the glob `patterns` match, in the order of
/// the patterns (within one pattern, in column order), each once.
fn ordered_selection(
    columns: &[hmcc_runtime::result::Column],
    patterns: &[String],
) -> Result<Vec<usize>, String> {
    let mut out = Vec::new();
    for p in patterns {
        for c in select_columns(columns, std::slice::from_ref(p))? {
            if !out.contains(&c) {
                out.push(c);
            }
        }
    }
    Ok(out)
}

/// The panels of `--plot-group`: `;` separates panels, `,` the glob patterns of one panel.
fn plot_groups(text: &str) -> Result<Vec<Vec<String>>, CliError> {
    let groups: Vec<Vec<String>> = text
        .split(';')
        .map(|g| {
            g.split(',')
                .map(|p| p.trim().to_string())
                .filter(|p| !p.is_empty())
                .collect::<Vec<_>>()
        })
        .filter(|g| !g.is_empty())
        .collect();
    if groups.is_empty() {
        return Err(CliError::Usage(format!(
            "--plot-group `{text}` names no variables (example: 'C1.tau,C2.tau;J_O.w')"
        )));
    }
    Ok(groups)
}

/// Whether a result column is a model-level one: declared in the model itself, not inside a
/// component (no `.` in its name) and not a derivative.
fn top_level(name: &str) -> bool {
    !name.contains('.') && !name.contains('(')
}

/// Indices into [`result_columns`] of what a run records without `--vars`: the top-level
/// variables (with `parameters`, the top-level parameters too) and the states, in
/// declaration order. The shift-quality columns are added by [`recorded_columns`].
pub fn default_columns(dae: &DaeSystem, parameters: bool) -> Vec<usize> {
    let states: std::collections::HashSet<&str> = dae
        .unknowns
        .iter()
        .filter(|u| u.differential)
        .filter_map(|u| dae.variables.get(u.var).map(|v| v.name.as_str()))
        .collect();
    result_columns(dae)
        .iter()
        .enumerate()
        .filter(|(_, c)| match c.kind {
            ColumnKind::Variable => top_level(&c.name) || states.contains(c.name.as_str()),
            ColumnKind::Parameter => parameters && top_level(&c.name),
        })
        .map(|(i, _)| i)
        .collect()
}

/// Panels of the default plot: the speed and torque named by the shift-quality annotation
/// (the filtered jerk is inserted after them by the caller), then the top-level variables,
/// then the states that are not angles (unit `rad`), up to [`DEFAULT_PLOT_VARS`] in all; for a
/// result without such columns, its first time-varying columns.
fn default_plot_columns(
    dae: &DaeSystem,
    result: &SimResult,
    spec: Option<&ShiftQualitySpec>,
) -> Vec<usize> {
    let mut cols: Vec<usize> = spec
        .into_iter()
        .flat_map(|s| [s.speed.as_str(), s.torque.as_str()])
        .filter_map(|n| result.column(n))
        .collect();
    let limit = DEFAULT_PLOT_VARS - usize::from(spec.is_some());
    let top = result
        .columns
        .iter()
        .enumerate()
        .filter(|(_, c)| c.kind == ColumnKind::Variable && top_level(&c.name))
        .map(|(i, _)| i);
    let states = dae
        .unknowns
        .iter()
        .filter(|u| u.differential)
        .filter_map(|u| dae.variables.get(u.var))
        .filter(|v| v.unit.as_deref() != Some("rad"))
        .filter_map(|v| result.column(&v.name));
    for c in top.chain(states) {
        if cols.len() >= limit {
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
    cols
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
    let mut opts = options(&c.dae, settings).map_err(|e| match e {
        CliError::Model(m) => CliError::Model(format!("{}: {m}", req.file.display())),
        usage => usage,
    })?;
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
    let output = output.unwrap_or_else(|| default_output(&c.dae.name));
    let all_columns = result_columns(&c.dae);
    let mut selected = if req.vars.is_empty() {
        default_columns(&c.dae, is_mat(&output)?)
    } else {
        select_columns(&all_columns, &req.vars)
            .map_err(|e| CliError::Usage(format!("--vars: {e}")))?
    };
    let groups = req.plot_group.as_deref().map(plot_groups).transpose()?;
    for g in groups.iter().flatten() {
        selected.extend(
            select_columns(&all_columns, g)
                .map_err(|e| CliError::Usage(format!("--plot-group: {e}")))?,
        );
    }
    opts.outputs = Some(recorded_columns(&c.dae, &selected, spec.as_ref()));
    let result = run_compiled(&c, &opts)?;
    for v in &result.bound_violations {
        eprintln!("{}: warning: {v}", c.flattened.sources.describe(v.loc));
    }
    let vars = (!req.vars.is_empty()).then_some(req.vars.as_slice());
    let written = if is_mat(&output)? {
        write_mat(&result, vars, &output)
    } else {
        write_csv(&result, vars, &output)
    };
    written.map_err(|e| CliError::Model(format!("cannot write {}: {e}", output.display())))?;
    let s = &result.stats;
    let end = result
        .terminated
        .as_ref()
        .map_or(opts.stop_time, |(t, _)| *t);
    eprintln!(
        "{}: simulated {} s to {} s: {} steps, {} residual evaluations, {} Jacobian evaluations, {} events",
        c.dae.name, opts.start_time, end, s.steps, s.residual_evals, s.jacobian_evals, s.events
    );
    if let Some((t, message)) = &result.terminated {
        eprintln!("  terminated by terminate() at t = {t} s: {message}");
    }
    eprintln!(
        "  initialization {}, integration {}; {} rows written to {}",
        seconds(s.init_seconds),
        seconds(s.integration_seconds),
        result.time.len(),
        output.display()
    );
    if let Some(p) = &req.plot {
        let default_plot = req.vars.is_empty() && groups.is_none();
        let mut cols = if default_plot {
            default_plot_columns(&c.dae, &result, spec.as_ref())
        } else if groups.is_none() {
            ordered_selection(&result.columns, &req.vars).map_err(CliError::Usage)?
        } else {
            Vec::new()
        };
        // with a shift-quality annotation and no --vars, the filtered jerk joins speed and
        // torque (the paper's Figure 19)
        let jerk = match (&spec, default_plot) {
            (Some(s), true) => hmcc_runtime::metrics::jerk_series(&result, s).ok(),
            _ => None,
        };
        let plotted = match jerk {
            Some(j) => {
                let mut r = result.clone();
                r.columns.push(hmcc_runtime::result::Column {
                    name: "jerk (filtered)".to_string(),
                    unit: Some("m/s3".to_string()),
                    ..Default::default()
                });
                for (row, x) in r.data.iter_mut().zip(j) {
                    row.push(x);
                }
                cols.insert(2.min(cols.len()), r.columns.len() - 1);
                std::borrow::Cow::Owned(r)
            }
            None => std::borrow::Cow::Borrowed(&result),
        };
        let panels = match &groups {
            Some(groups) => groups
                .iter()
                .map(|g| ordered_selection(&plotted.columns, g))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| CliError::Usage(format!("--plot-group: {e}")))?,
            None => cols.iter().map(|&c| vec![c]).collect(),
        };
        let (first, last) = (result.time[0], result.time[result.time.len() - 1]);
        let window = req
            .plot_window
            .map(|(a, b)| (a.unwrap_or(first), b.unwrap_or(last)));
        if let Some((a, b)) = window {
            if a >= b || b < first || a > last {
                return Err(CliError::Usage(format!(
                    "--plot-window {a}:{b} does not overlap the run ({first} to {last} s)"
                )));
            }
        }
        let figure = Figure {
            title: c.dae.name.clone(),
            panels,
            window,
        };
        plot_figure(&plotted, &figure, p).map_err(CliError::Model)?;
        eprintln!("  plot written to {}", p.display());
    }
    if let Some(spec) = spec {
        // the result is written: metrics that cannot be computed (a run too short for the
        // switch time, say) are a warning, unless --metrics-json asked for them
        let q = match (shift_quality(&result, &spec), &req.metrics_json) {
            (Ok(q), _) => q,
            (Err(e), Some(_)) => return Err(CliError::Model(e)),
            (Err(e), None) => {
                eprintln!("warning: {e}");
                return Ok(());
            }
        };
        print!("{}", q.table());
        if let Some(path) = &req.metrics_json {
            std::fs::write(path, q.to_json())
                .map_err(|e| CliError::Model(format!("cannot write {}: {e}", path.display())))?;
            eprintln!("  metrics written to {}", path.display());
        }
    }
    Ok(())
}
