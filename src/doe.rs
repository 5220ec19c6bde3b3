//! `hmcc doe`: run an orthogonal-array study through the simulator, or analyse given results.
//!
//! Contract: `hmcc doe STUDY.toml` reads the study (hmcc-study), simulates every array row ×
//! repeat in parallel on one compilation of the model, with the factor values and the study's
//! fixed parameters as run-time parameters (a run that sets a structural parameter is compiled
//! afresh with them as `--set` modifiers), measures the responses, analyses them (range
//! analysis, ANOVA, comprehensive optimum) and writes the report files (`report.md`,
//! `runs.csv`, `analysis.csv`, `analysis.json`, `main_effects_*.svg`) to the output directory
//! (default `<study name>_results/` next to the study file; a plot that cannot be drawn is a
//! warning). `--confirm` simulates the comprehensive optimum and the baseline (the model's own
//! values) and adds both to the report. `hmcc doe analyze DATA.csv --study STUDY.toml`
//! analyses results measured elsewhere. A failed run does not stop the study: it is listed in
//! the report and left out of the analysis. While the runs go, stderr shows a progress bar on
//! a terminal and one line per finished run otherwise.

use crate::compile::{read_input, Session};
use crate::error::CliError;
use crate::runs::{metric_value, ModelRuns, Simulated};
use crate::simulate::{recorded_columns, RunSettings};
use hmcc_runtime::metrics::{jerk_series, ShiftQualitySpec};
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::{result_columns, CompiledModel};
use hmcc_study::report::{
    analysis_csv, analysis_json, level_code, main_effects_svg, markdown, paper_comparison,
    paper_reference, runs_csv,
};
use hmcc_study::{
    analyze as analyze_results, analyze_csv, execute, Analysis, Metric, RunResult, Runner, Study,
};
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Everything `hmcc doe STUDY.toml` was asked to do.
#[derive(Debug, Clone)]
pub struct DoeRequest {
    /// The study file.
    pub study: PathBuf,
    /// `--confirm`: simulate the comprehensive optimum.
    pub confirm: bool,
    /// `--plot`: with `--confirm`, Figure 19 (speed, torque, jerk before and after).
    pub plot: Option<PathBuf>,
    /// `--out`: report directory.
    pub out: Option<PathBuf>,
    /// `--dry-run`: list the runs only.
    pub dry_run: bool,
    /// `--jobs`: parallel simulations.
    pub jobs: Option<usize>,
}

pub(crate) fn load_study(path: &Path) -> Result<Study, CliError> {
    read_input(path)?;
    Study::from_file(path).map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))
}

/// One simulated run: response values, trajectories, and the model's shift-quality spec.
pub(crate) struct Measured {
    pub(crate) values: Vec<(String, f64)>,
    pub(crate) result: SimResult,
    pub(crate) spec: Option<ShiftQualitySpec>,
}

/// Simulates one run of a study on the study's [`ModelRuns`] (one shared compilation).
pub(crate) struct ModelRunner<'a> {
    runs: ModelRuns<'a>,
    study: &'a Study,
}

impl<'a> ModelRunner<'a> {
    /// A runner for `study` with the model compiled once without overrides; when that
    /// compilation fails every run compiles on its own (and reports the failure).
    pub(crate) fn new(session: &'a Session, study: &'a Study) -> Self {
        let base = session
            .compile(&study.model, study.class.as_deref(), &[])
            .ok()
            .and_then(|c| CompiledModel::new(&c.dae).ok().map(|m| (c, m)));
        let s = &study.simulation;
        ModelRunner {
            runs: ModelRuns {
                session,
                file: study.model.clone(),
                class: study.class.clone(),
                settings: RunSettings {
                    start_time: s.start_time,
                    stop_time: s.stop_time,
                    tolerance: s.rtol,
                    interval: s.output_interval,
                },
                base,
                base_overrides: vec![],
                quality: study.shift_quality.clone(),
            },
            study,
        }
    }

    /// The sources of the shared compilation (model and library files as read).
    pub(crate) fn sources(&self) -> Option<&hmcc_lang::SourceMap> {
        self.runs.base.as_ref().map(|(c, _)| &c.flattened.sources)
    }

    /// The columns a run of `dae` records: the variables the responses read and the
    /// shift-quality columns (a name the model lacks is left to the response's own error).
    fn outputs(&self, dae: &hmcc_compiler::dae::DaeSystem) -> Vec<String> {
        let cols = result_columns(dae);
        let selected: Vec<usize> = self
            .study
            .responses
            .iter()
            .filter_map(|r| match &r.metric {
                Metric::Max(v) | Metric::Min(v) | Metric::Final(v) => Some(v.as_str()),
                Metric::Mean { var, .. } => Some(var.as_str()),
                Metric::VelocityDrop
                | Metric::DynamicLoadCoefficient
                | Metric::ImpactStrength
                | Metric::ImpactStrengthLow
                | Metric::SwitchingTime => None,
            })
            .filter_map(|v| cols.iter().position(|c| c.name == v))
            .collect();
        let spec = self.runs.spec(dae).and_then(Result::ok);
        recorded_columns(dae, &selected, spec.as_ref())
    }

    /// Simulates with `params`; returns each response's value.
    fn measure(&self, params: &[(String, f64)]) -> Result<Vec<(String, f64)>, String> {
        self.measure_full(params).map(|m| m.values)
    }

    /// As [`ModelRunner::measure`], also returning the trajectories and the shift-quality spec.
    pub(crate) fn measure_full(&self, params: &[(String, f64)]) -> Result<Measured, String> {
        let Simulated {
            result,
            quality,
            spec,
        } = self.runs.simulate(params, &|dae| self.outputs(dae))?;
        let values = self
            .study
            .responses
            .iter()
            .map(|r| {
                Ok((
                    r.name.clone(),
                    metric_value(&r.metric, &result, quality.as_ref())?,
                ))
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Measured {
            values,
            result,
            spec,
        })
    }
}

impl Runner for ModelRunner<'_> {
    fn run(
        &self,
        _run_index: usize,
        params: &[(String, f64)],
    ) -> Result<Vec<(String, f64)>, String> {
        self.measure(params)
    }
}

/// The report directory: `--out`, else `<study name>_results` next to the study file.
pub(crate) fn output_dir(study: &Study, study_file: &Path, out: Option<&Path>) -> PathBuf {
    out.map(Path::to_path_buf).unwrap_or_else(|| {
        study_file
            .parent()
            .unwrap_or(Path::new(""))
            .join(format!("{}_results", study.name))
    })
}

/// The paper comparison, for a study that measures the paper's four indices.
fn paper_section(study: &Study, analysis: &Analysis) -> Option<String> {
    let paper = paper_reference();
    let all = paper
        .responses
        .iter()
        .all(|p| study.responses.iter().any(|r| r.metric == p.metric));
    all.then(|| paper_comparison(study, analysis, &paper))
}

/// Writes the report files into the output directory and prints the Markdown report.
///
/// The files are those of `hmcc_study::report::write_all`, written one by one so that a plot
/// that cannot be drawn (a warning) does not cost the tables.
pub(crate) fn write_reports(
    study: &Study,
    results: Option<&hmcc_study::StudyResults>,
    analysis: &Analysis,
    extra: &str,
    study_file: &Path,
    out: Option<&Path>,
) -> Result<(), CliError> {
    let dir = output_dir(study, study_file, out);
    let mut extra = extra.to_string();
    if let Some(p) = paper_section(study, analysis) {
        extra.push_str(&p);
    }
    let mut md = markdown(study, analysis);
    if !extra.is_empty() {
        md.push('\n');
        md.push_str(&extra);
    }
    let mut files: Vec<(String, String)> = vec![("report.md".to_string(), md.clone())];
    if let Some(r) = results {
        files.push(("runs.csv".to_string(), runs_csv(study, r)));
    }
    files.push(("analysis.csv".to_string(), analysis_csv(analysis)));
    files.push((
        "analysis.json".to_string(),
        analysis_json(analysis).map_err(|e| CliError::Model(e.to_string()))?,
    ));
    for r in analysis.responses.iter().filter(|r| r.range.is_some()) {
        match main_effects_svg(study, r) {
            Ok(svg) => files.push((format!("main_effects_{}.svg", r.name), svg)),
            Err(e) => eprintln!("warning: no main-effects plot for {}: {e}", r.name),
        }
    }
    std::fs::create_dir_all(&dir)
        .map_err(|e| CliError::Model(format!("cannot create {}: {e}", dir.display())))?;
    for (name, text) in &files {
        let path = dir.join(name);
        std::fs::write(&path, text)
            .map_err(|e| CliError::Model(format!("cannot write {}: {e}", path.display())))?;
    }
    print!("{md}");
    eprintln!("wrote {} files to {}", files.len(), dir.display());
    Ok(())
}

/// The confirmation run: the comprehensive optimum and the baseline (the model's own values),
/// simulated and shown side by side with the array rows, as the paper's Table 7 does.
fn confirmation(
    runner: &ModelRunner<'_>,
    analysis: &Analysis,
    plot: Option<&Path>,
) -> Result<String, CliError> {
    let study = runner.study;
    let Some(opt) = &analysis.comprehensive else {
        return Err(CliError::Model(
            "--confirm: no comprehensive optimum (no response has a range analysis)".to_string(),
        ));
    };
    let mut params: Vec<(String, f64)> = vec![];
    let code = level_code(study, &opt.levels, &opt.order);
    for (f, &level) in study.factors.iter().zip(&opt.levels) {
        let value = f
            .levels
            .get(usize::from(level).saturating_sub(1))
            .copied()
            .ok_or_else(|| {
                CliError::Model(format!("--confirm: factor {} has no level {level}", f.name))
            })?;
        params.push((f.parameter.clone(), value));
    }
    params.extend(
        study
            .simulation
            .parameters
            .iter()
            .map(|(k, v)| (k.clone(), *v)),
    );
    let Measured {
        values,
        result: opt_result,
        spec,
    } = runner
        .measure_full(&params)
        .map_err(|e| CliError::Model(format!("--confirm run {code} failed:\n{e}")))?;
    // the baseline is the model as written: its own parameter values for every factor
    let base_params: Vec<(String, f64)> = study
        .simulation
        .parameters
        .iter()
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    let Measured {
        values: baseline,
        result: base_result,
        ..
    } = runner
        .measure_full(&base_params)
        .map_err(|e| CliError::Model(format!("--confirm baseline run failed:\n{e}")))?;
    if let Some(path) = plot {
        let spec = spec.ok_or_else(|| {
            CliError::Model("--plot: the model declares no shiftQuality annotation".to_string())
        })?;
        figure19(&base_result, &opt_result, &spec, &code, path)?;
        eprintln!("  plot written to {}", path.display());
    }
    let mut s = format!("## Confirmation run at the comprehensive optimum {code}\n\n");
    s.push_str("The baseline is the model with its own parameter values (no factor changed).\n\n");
    s.push_str(
        "| response | baseline | optimum run | change | best array row | mean of the array rows |\n|---|---|---|---|---|---|\n",
    );
    for r in &analysis.responses {
        let v = values.iter().find(|(n, _)| *n == r.name).map(|x| x.1);
        let means: Vec<(usize, f64)> = (0..r.data.len())
            .filter_map(|row| Some((row + 1, r.row_mean(row)?)))
            .collect();
        let best = means
            .iter()
            .copied()
            .reduce(|a, b| if r.goal.better(b.1, a.1) { b } else { a });
        let mean = (!means.is_empty())
            .then(|| means.iter().map(|x| x.1).sum::<f64>() / means.len() as f64);
        let num = |x: Option<f64>| x.map_or("–".to_string(), |x| format!("{x:.6}"));
        let best = best.map_or("–".to_string(), |(row, x)| format!("{x:.6} (row {row})"));
        let b = baseline.iter().find(|(n, _)| *n == r.name).map(|x| x.1);
        let change = match (b, v) {
            (Some(b), Some(v)) if b != 0.0 => format!("{:+.1} %", 100.0 * (v - b) / b.abs()),
            _ => "–".to_string(),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {change} | {best} | {} |",
            r.name,
            num(b),
            num(v),
            num(mean)
        );
    }
    s.push('\n');
    Ok(s)
}

/// Output speed, torque and filtered jerk of the baseline and of the optimum on one time grid,
/// the two overlaid in one panel per quantity, from 1 s before to 3 s after the switch (the
/// paper's Figure 19).
fn figure19(
    base: &SimResult,
    opt: &SimResult,
    spec: &ShiftQualitySpec,
    code: &str,
    path: &Path,
) -> Result<(), CliError> {
    use hmcc_runtime::result::Column;
    let err = |e: String| CliError::Model(format!("--plot: {e}"));
    let series = |r: &SimResult| -> Result<[Vec<f64>; 3], String> {
        let col = |n: &str| r.series(n).ok_or_else(|| format!("no column `{n}`"));
        Ok([col(&spec.speed)?, col(&spec.torque)?, jerk_series(r, spec)?])
    };
    let (b, o) = (series(base).map_err(err)?, series(opt).map_err(err)?);
    // the baseline's output times; the optimum is interpolated onto them
    let at = |t: &[f64], y: &[f64], x: f64| -> f64 {
        let i = t.partition_point(|&s| s < x).min(t.len() - 1);
        if i == 0 || t[i] == x {
            return y[i];
        }
        let w = (x - t[i - 1]) / (t[i] - t[i - 1]);
        y[i - 1] + w * (y[i] - y[i - 1])
    };
    let unit = |c: &str| base.column(c).and_then(|i| base.columns[i].unit.clone());
    let quantities = [
        (spec.speed.clone(), unit(&spec.speed)),
        (spec.torque.clone(), unit(&spec.torque)),
        ("jerk (filtered)".to_string(), Some("m/s3".to_string())),
    ];
    let columns = quantities
        .iter()
        .flat_map(|(n, u)| {
            [format!("{n} (baseline)"), format!("{n} ({code})")].map(|name| Column {
                name,
                unit: u.clone(),
                ..Column::default()
            })
        })
        .collect();
    let data = base
        .time
        .iter()
        .enumerate()
        .map(|(i, &t)| {
            (0..3)
                .flat_map(|k| [b[k][i], at(&opt.time, &o[k], t)])
                .collect()
        })
        .collect();
    let fig = SimResult {
        model: base.model.clone(),
        columns,
        time: base.time.clone(),
        data,
        ..SimResult::default()
    };
    // the switch instant of the baseline (a parameter column or the annotation's number)
    let ts = match &spec.switch_time_from {
        Some(c) => base.series(c).and_then(|v| v.first().copied()),
        None => Some(spec.switch_time),
    };
    let (first, last) = (base.time[0], base.time[base.time.len() - 1]);
    let window = ts
        .filter(|t| t.is_finite())
        .map(|t| ((t - 1.0).max(first), (t + 3.0).min(last)))
        .filter(|(a, b)| a < b);
    let figure = hmcc_runtime::plot::Figure {
        title: format!("{}: baseline and optimum {code}", base.model),
        panels: vec![vec![0, 1], vec![2, 3], vec![4, 5]],
        window,
    };
    hmcc_runtime::plot::plot_figure(&fig, &figure, path).map_err(CliError::Model)
}

/// `hmcc doe STUDY.toml`.
pub fn run(session: &Session, req: &DoeRequest) -> Result<(), CliError> {
    let study = load_study(&req.study)?;
    read_input(&study.model)?;
    if req.dry_run {
        println!(
            "{}: {} runs of {} on {}",
            study.name,
            study.runs().len(),
            study.model.display(),
            study.design.array().long_name()
        );
        for p in study.runs() {
            let params: Vec<String> = p.params.iter().map(|(n, v)| format!("{n}={v}")).collect();
            println!(
                "run {:>3} (row {}, repeat {}): {}",
                p.index + 1,
                p.row,
                p.repeat,
                params.join(" ")
            );
        }
        return Ok(());
    }
    if let Some(n) = req.jobs {
        if n == 0 {
            return Err(CliError::Usage("--jobs must be at least 1".to_string()));
        }
        // fails only if the pool was built already, which cannot happen before this point
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
    if study.simulation.atol.is_some() {
        eprintln!(
            "warning: {}: `atol` is not used; each unknown's absolute tolerance is rtol × its nominal value",
            req.study.display()
        );
    }
    let runner = ModelRunner::new(session, &study);
    let total = study.runs().len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(total as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} runs, {elapsed} ({eta} left)",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(study.name.clone());
        bar
    });
    let progress = |r: &RunResult| {
        let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        match &bar {
            Some(bar) => bar.inc(1),
            None => eprintln!(
                "{}: run {k}/{total} finished (array row {}, repeat {}) in {:.3} s{}",
                study.name,
                r.plan.row,
                r.plan.repeat,
                r.seconds,
                if r.error.is_some() { ", failed" } else { "" }
            ),
        }
    };
    let results = execute(&study, &runner, &progress);
    if let Some(bar) = bar {
        bar.finish();
    }
    let failed = results.runs.iter().filter(|r| r.error.is_some()).count();
    for r in results.runs.iter().filter(|r| r.error.is_some()) {
        eprintln!(
            "run {} (row {}, repeat {}) failed: {}",
            r.plan.index + 1,
            r.plan.row,
            r.plan.repeat,
            r.error.as_deref().unwrap_or("")
        );
    }
    if failed == results.runs.len() {
        return Err(CliError::Model(format!(
            "all {failed} runs of {} failed",
            study.name
        )));
    }
    let analysis = analyze_results(&study, &results);
    let extra = if req.confirm {
        confirmation(&runner, &analysis, req.plot.as_deref())?
    } else {
        String::new()
    };
    write_reports(
        &study,
        Some(&results),
        &analysis,
        &extra,
        &req.study,
        req.out.as_deref(),
    )
}

/// `hmcc doe analyze DATA.csv --study STUDY.toml`.
pub fn analyze(data: &Path, study_file: &Path, out: Option<&Path>) -> Result<(), CliError> {
    let study = load_study(study_file)?;
    let csv = read_input(data)?;
    let analysis = analyze_csv(&study, &csv)
        .map_err(|e| CliError::Model(format!("{}: {e}", data.display())))?;
    write_reports(&study, None, &analysis, "", study_file, out)
}
