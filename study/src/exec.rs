//! Running a study through a caller-supplied [`Runner`] and analysing its results.
//!
//! Contract: [`execute`] performs every row × repeat of the study in parallel (rayon) and
//! hands each finished run to the caller's progress callback (the CLI draws a bar or prints
//! a line). A run fails when the runner returns an error or panics; a
//! single response is missing when the runner omits it or returns a non-finite value. Failures
//! are kept in [`StudyResults`] and listed by [`analyze`], which analyses each response on the
//! observations it has: range analysis whenever every level has data, ANOVA only when every
//! row has the same number of observations. [`analyze_csv`] does the same from a CSV text with
//! a `run` column (1-based array row; a row given twice is a repeat) and one column per
//! response; an optional `error` column marks failed runs.

use crate::anova::{anova, AnovaOptions, AnovaTable};
use crate::error::StudyError;
use crate::range::{comprehensive_optimum, range_analysis, ComprehensiveOptimum, RangeAnalysis};
use crate::study::{Goal, Study};
use rayon::prelude::*;
use serde::Serialize;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Instant;

pub use crate::study::RunPlan;

/// Performs one simulation. Implemented by the CLI; must be callable from several threads.
pub trait Runner: Sync {
    /// Simulates run `run_index` (0-based over rows × repeats) with the given parameter
    /// values and returns response name → value, or a message saying why it failed.
    fn run(&self, run_index: usize, params: &[(String, f64)])
        -> Result<Vec<(String, f64)>, String>;
}

/// Outcome of one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunResult {
    /// What was run.
    pub plan: RunPlan,
    /// Value of each study response (same order as `Study::responses`); `None` if missing.
    pub values: Vec<Option<f64>>,
    /// Why the run failed as a whole, if it did.
    pub error: Option<String>,
    /// Remarks about single missing responses.
    pub notes: Vec<String>,
    /// Wall-clock time of the run in seconds.
    pub seconds: f64,
}

/// All runs of a study, in plan order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyResults {
    /// One entry per row × repeat.
    pub runs: Vec<RunResult>,
}

/// A run (or a single response of a run) left out of the analysis.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FailedRun {
    /// 1-based array row.
    pub row: usize,
    /// 1-based repeat.
    pub repeat: usize,
    /// Why.
    pub reason: String,
}

/// Analysis of one response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResponseAnalysis {
    /// Response name.
    pub name: String,
    /// Goal.
    pub goal: Goal,
    /// Observations per row (0-based rows).
    pub data: Vec<Vec<f64>>,
    /// Range analysis, when possible.
    pub range: Option<RangeAnalysis>,
    /// ANOVA, when possible.
    pub anova: Option<AnovaTable>,
    /// Why one of the two is missing, and other remarks.
    pub notes: Vec<String>,
}

impl ResponseAnalysis {
    /// Mean of the observations of 0-based `row`.
    pub fn row_mean(&self, row: usize) -> Option<f64> {
        let d = self.data.get(row)?;
        (!d.is_empty()).then(|| d.iter().sum::<f64>() / d.len() as f64)
    }
}

/// Result of [`analyze`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Analysis {
    /// Study name.
    pub study: String,
    /// Array, e.g. `L16(2^15)`.
    pub array: String,
    /// Label of every column (`e` for empty ones).
    pub column_labels: Vec<String>,
    /// Factor names in declaration order.
    pub factors: Vec<String>,
    /// One entry per study response, most important first.
    pub responses: Vec<ResponseAnalysis>,
    /// Comprehensive optimum over the responses that have a range analysis.
    pub comprehensive: Option<ComprehensiveOptimum>,
    /// Runs and responses left out.
    pub failed: Vec<FailedRun>,
}

/// Runs every row × repeat of `study` through `runner` in parallel; `progress` is called
/// with each run as soon as it has finished (from the worker thread that ran it).
pub fn execute(
    study: &Study,
    runner: &impl Runner,
    progress: &(dyn Fn(&RunResult) + Sync),
) -> StudyResults {
    let plans = study.runs();
    let runs: Vec<RunResult> = plans
        .into_par_iter()
        .map(|plan| {
            let run = run_one(study, runner, plan);
            progress(&run);
            run
        })
        .collect();
    StudyResults { runs }
}

/// Performs one planned run through `runner`, timing it; a panic of the runner is a failed
/// run. Every executor (the local pool, a cluster task) goes through here.
pub fn run_one(study: &Study, runner: &impl Runner, plan: RunPlan) -> RunResult {
    let names: Vec<&str> = study.responses.iter().map(|r| r.name.as_str()).collect();
    let start = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(|| runner.run(plan.index, &plan.params)))
        .unwrap_or_else(|_| Err("the simulation panicked".to_string()));
    let seconds = start.elapsed().as_secs_f64();
    match outcome {
        Ok(values) => {
            let (values, notes) = collect_values(&names, &values);
            RunResult {
                plan,
                values,
                error: None,
                notes,
                seconds,
            }
        }
        Err(e) => RunResult {
            plan,
            values: vec![None; names.len()],
            error: Some(e),
            notes: Vec::new(),
            seconds,
        },
    }
}

fn collect_values(names: &[&str], values: &[(String, f64)]) -> (Vec<Option<f64>>, Vec<String>) {
    let mut notes = Vec::new();
    let out = names
        .iter()
        .map(|n| match values.iter().find(|(k, _)| k == n) {
            Some((_, v)) if v.is_finite() => Some(*v),
            Some((_, v)) => {
                notes.push(format!("response '{n}' is {v}"));
                None
            }
            None => {
                notes.push(format!("no value for response '{n}'"));
                None
            }
        })
        .collect();
    (out, notes)
}

/// Range analysis, ANOVA and comprehensive optimum of executed (or loaded) results.
pub fn analyze(study: &Study, results: &StudyResults) -> Analysis {
    let rows = study.rows();
    let mut failed = Vec::new();
    for run in &results.runs {
        if let Some(e) = &run.error {
            failed.push(FailedRun {
                row: run.plan.row,
                repeat: run.plan.repeat,
                reason: e.clone(),
            });
        }
        for note in &run.notes {
            failed.push(FailedRun {
                row: run.plan.row,
                repeat: run.plan.repeat,
                reason: note.clone(),
            });
        }
    }
    let options = AnovaOptions {
        error: study.error_term,
        pooling: study.pooling.clone(),
    };
    let mut responses = Vec::new();
    for (k, response) in study.responses.iter().enumerate() {
        let mut data = vec![Vec::new(); rows];
        for run in &results.runs {
            if let Some(Some(v)) = run.values.get(k) {
                if let Some(slot) = data.get_mut(run.plan.row.wrapping_sub(1)) {
                    slot.push(*v);
                }
            }
        }
        let mut notes = Vec::new();
        let range = match range_analysis(&study.design, &data, response.goal) {
            Ok(r) => Some(r),
            Err(e) => {
                notes.push(format!("no range analysis: {e}"));
                None
            }
        };
        let counts: Vec<usize> = data.iter().map(Vec::len).collect();
        if range.is_some() && counts.iter().any(|&c| c != counts[0]) {
            notes.push(
                "rows have different numbers of observations: level means are unbalanced".into(),
            );
        }
        let anova = match anova(&study.design, &data, &options) {
            Ok(t) => Some(t),
            Err(e) => {
                notes.push(format!("no ANOVA: {e}"));
                None
            }
        };
        responses.push(ResponseAnalysis {
            name: response.name.clone(),
            goal: response.goal,
            data,
            range,
            anova,
            notes,
        });
    }
    let inputs: Vec<(&RangeAnalysis, f64)> = responses
        .iter()
        .zip(&study.responses)
        .filter_map(|(a, r)| Some((a.range.as_ref()?, r.weight)))
        .collect();
    let comprehensive = (!inputs.is_empty()).then(|| comprehensive_optimum(&study.design, &inputs));
    Analysis {
        study: study.name.clone(),
        array: study.design.array().long_name(),
        column_labels: study.design.column_labels(),
        factors: study.design.factor_names().to_vec(),
        responses,
        comprehensive,
        failed,
    }
}

/// Splits one CSV line (RFC 4180 quoting with `"`, no embedded newlines).
fn split_csv(line: &str) -> Vec<String> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => fields.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    fields.push(cur);
    fields.into_iter().map(|f| f.trim().to_string()).collect()
}

/// Reads results from CSV text and analyses them (see the module contract for the format).
pub fn analyze_csv(study: &Study, csv_text: &str) -> Result<Analysis, StudyError> {
    Ok(analyze(study, &results_from_csv(study, csv_text)?))
}

/// Reads results from CSV text: `run` column (1-based array row), one column per response,
/// optional `error` column; other columns are ignored.
pub fn results_from_csv(study: &Study, csv_text: &str) -> Result<StudyResults, StudyError> {
    let mut lines = csv_text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or(StudyError::Csv {
        line: 0,
        message: "the text is empty".into(),
    })?;
    let header = split_csv(header.trim_start_matches('\u{feff}'));
    let find = |name: &str| header.iter().position(|h| h == name);
    let run_col = find("run").ok_or(StudyError::Csv {
        line: 1,
        message: format!("no 'run' column (header: {})", header.join(", ")),
    })?;
    let mut response_cols = Vec::new();
    for r in &study.responses {
        response_cols.push(find(&r.name).ok_or_else(|| StudyError::Csv {
            line: 1,
            message: format!("no column for response '{}'", r.name),
        })?);
    }
    let error_col = find("error");
    let rows = study.rows();
    let mut repeats = vec![0usize; rows];
    let mut runs = Vec::new();
    for (i, text) in lines {
        let line = i + 1;
        let fields = split_csv(text);
        let get = |c: usize| fields.get(c).map(String::as_str).unwrap_or("");
        let row = get(run_col)
            .parse::<f64>()
            .ok()
            .filter(|v| v.fract() == 0.0 && *v >= 0.0 && *v <= usize::MAX as f64)
            .map(|v| v as usize)
            .ok_or_else(|| StudyError::Csv {
                line,
                message: format!("run '{}' is not a row number", get(run_col)),
            })?;
        if row == 0 || row > rows {
            return Err(StudyError::Csv {
                line,
                message: format!(
                    "run {row} is outside 1..={rows} of {}",
                    study.design.array().name()
                ),
            });
        }
        repeats[row - 1] += 1;
        let repeat = repeats[row - 1];
        let error = error_col
            .map(|c| get(c).to_string())
            .filter(|e| !e.is_empty());
        let mut values = Vec::new();
        let mut notes = Vec::new();
        for (r, &c) in study.responses.iter().zip(&response_cols) {
            let raw = get(c);
            match raw.parse::<f64>() {
                Ok(v) if v.is_finite() && error.is_none() => values.push(Some(v)),
                _ => {
                    if error.is_none() {
                        notes.push(format!("response '{}' is '{raw}'", r.name));
                    }
                    values.push(None);
                }
            }
        }
        runs.push(RunResult {
            plan: RunPlan {
                index: runs.len(),
                row,
                repeat,
                levels: study.row_levels(row - 1),
                params: study.row_params(row - 1),
            },
            values,
            error,
            notes,
            seconds: 0.0,
        });
    }
    if runs.is_empty() {
        return Err(StudyError::Csv {
            line: 0,
            message: "no data lines".into(),
        });
    }
    Ok(StudyResults { runs })
}
