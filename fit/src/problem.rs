//! The calibration problem: which simulations a candidate needs and how their results are
//! scored against the targets.
//!
//! Contract: [`Problem::new`] groups the targets into runs ([`RunSpec`]): targets with the same
//! `set` share one simulation, whose recorded columns and metrics are the union of what they
//! compare. [`Problem::assignments`] gives the parameter values of one run of one candidate:
//! the fitted values, then the `[simulation]` parameters, then the run's `set` (later entries
//! win). [`Problem::evaluate`] scores the outputs of a candidate's runs:
//!
//! * a trajectory target costs `weight · mean over rows and columns of ((sim − ref)/s)²`,
//!   `sim` interpolated linearly at the reference times and `s` the root mean square of the
//!   reference column (1 if that is zero), so columns of different units weigh alike;
//! * a metric target costs `weight · ((sim − value)/|value|)²` (`weight · (sim − value)²`
//!   for a zero value).
//!
//! The objective is the sum of the costs; [`Evaluation::residuals`] are the signed terms whose
//! squares add up to it. A run that failed, or a result that does not cover a reference time,
//! makes the whole candidate fail; the optimizer gives it a penalty.

use crate::error::FitError;
use crate::reference::{interpolate, Reference};
use crate::spec::{FitSpec, TargetKind};
use hmcc_study::Metric;
use serde::Serialize;
use std::path::Path;

/// Objective value of a candidate whose simulation failed (before the optimizer's distance
/// term): far above any cost of a run that worked.
pub const FAILURE_OBJECTIVE: f64 = 1e10;

/// One simulation that every candidate needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSpec {
    /// Parameter values of this run besides the fitted ones: the `[simulation]` parameters and
    /// then the targets' `set`, sorted by name.
    pub set: Vec<(String, f64)>,
    /// Result variables to record (trajectory targets' columns).
    pub columns: Vec<String>,
    /// Metrics to measure (metric targets).
    pub metrics: Vec<Metric>,
}

/// What one simulation produced, in the order of its [`RunSpec`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunOutput {
    /// Output times (two rows at an event instant).
    pub time: Vec<f64>,
    /// One series per [`RunSpec::columns`] entry, on `time`.
    pub columns: Vec<Vec<f64>>,
    /// One value per [`RunSpec::metrics`] entry.
    pub metrics: Vec<f64>,
}

/// How one column of a trajectory target compares.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ColumnResult {
    /// Variable name.
    pub name: String,
    /// Root mean square of `sim − ref`, in the variable's unit.
    pub rms_error: f64,
    /// The normalizing scale `s` (RMS of the reference column).
    pub scale: f64,
    /// Simulated values at the reference times.
    pub simulated: Vec<f64>,
}

/// The simulated side of one target.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetDetail {
    /// Per compared column.
    Trajectory {
        /// One entry per column of the target.
        columns: Vec<ColumnResult>,
    },
    /// The measured metric.
    Metric {
        /// Simulated value.
        simulated: f64,
    },
}

/// The score of one target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetResult {
    /// Weighted cost (its share of the objective).
    pub cost: f64,
    /// What was simulated.
    pub detail: TargetDetail,
}

/// The score of one candidate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Sum of the target costs, or [`FAILURE_OBJECTIVE`] when the candidate failed.
    pub objective: f64,
    /// Why the candidate failed, if it did.
    pub failure: Option<String>,
    /// One entry per target (empty when the candidate failed).
    pub targets: Vec<TargetResult>,
    /// Signed weighted residuals, target by target; their squares sum to `objective`.
    pub residuals: Vec<f64>,
    /// Index of the first residual of each target.
    pub residual_start: Vec<usize>,
}

impl Evaluation {
    fn failed(message: String) -> Evaluation {
        Evaluation {
            objective: FAILURE_OBJECTIVE,
            failure: Some(message),
            targets: vec![],
            residuals: vec![],
            residual_start: vec![],
        }
    }
}

/// A validated fit with its reference data: everything needed to score a candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The fit file.
    pub spec: FitSpec,
    /// The distinct simulations of a candidate.
    pub runs: Vec<RunSpec>,
    /// Per target: its run.
    target_run: Vec<usize>,
    /// Per target: its reference data (trajectory targets).
    references: Vec<Option<Reference>>,
    /// Per target: the RMS scale of each column.
    scales: Vec<Vec<f64>>,
}

impl Problem {
    /// Builds the problem; `load` reads the CSV of each trajectory target.
    pub fn new(
        spec: FitSpec,
        mut load: impl FnMut(&Path) -> Result<Reference, FitError>,
    ) -> Result<Problem, FitError> {
        let mut runs: Vec<RunSpec> = Vec::new();
        let mut target_run = Vec::new();
        let mut references = Vec::new();
        let mut scales = Vec::new();
        for t in &spec.targets {
            let mut set = spec.simulation.parameters.clone();
            for (k, v) in &t.set {
                match set.iter_mut().find(|(n, _)| n == k) {
                    Some(slot) => slot.1 = *v,
                    None => set.push((k.clone(), *v)),
                }
            }
            set.sort_by(|a, b| a.0.cmp(&b.0));
            let r = match runs.iter().position(|r| r.set == set) {
                Some(r) => r,
                None => {
                    runs.push(RunSpec {
                        set,
                        columns: vec![],
                        metrics: vec![],
                    });
                    runs.len() - 1
                }
            };
            target_run.push(r);
            match &t.kind {
                TargetKind::Trajectory {
                    file,
                    columns,
                    columns_location,
                } => {
                    let reference = load(file)?;
                    let mut s = Vec::new();
                    for c in columns {
                        let data = reference.column(c).ok_or_else(|| {
                            FitError::at(
                                columns_location.clone(),
                                format!(
                                    "column `{c}` is not in {} (it has: {})",
                                    reference.file,
                                    reference.names.join(", ")
                                ),
                            )
                        })?;
                        let rms =
                            (data.iter().map(|x| x * x).sum::<f64>() / data.len() as f64).sqrt();
                        s.push(if rms > 0.0 { rms } else { 1.0 });
                        if !runs[r].columns.contains(c) {
                            runs[r].columns.push(c.clone());
                        }
                    }
                    references.push(Some(reference));
                    scales.push(s);
                }
                TargetKind::Metric { metric, .. } => {
                    if !runs[r].metrics.contains(metric) {
                        runs[r].metrics.push(metric.clone());
                    }
                    references.push(None);
                    scales.push(vec![]);
                }
            }
        }
        Ok(Problem {
            spec,
            runs,
            target_run,
            references,
            scales,
        })
    }

    /// Number of fitted parameters.
    pub fn dimension(&self) -> usize {
        self.spec.parameters.len()
    }

    /// The fitted parameters' starting values.
    pub fn start(&self) -> Vec<f64> {
        self.spec.parameters.iter().map(|p| p.start).collect()
    }

    /// The reference data of target `k`, if it is a trajectory target.
    pub fn reference(&self, k: usize) -> Option<&Reference> {
        self.references.get(k).and_then(Option::as_ref)
    }

    /// The earliest and latest reference time over all trajectory targets.
    pub fn time_span(&self) -> Option<(f64, f64)> {
        let refs = self.references.iter().flatten();
        let lo = refs
            .clone()
            .filter_map(|r| r.time.first().copied())
            .reduce(f64::min)?;
        let hi = refs
            .filter_map(|r| r.time.last().copied())
            .reduce(f64::max)?;
        Some((lo, hi))
    }

    /// Parameter values of run `run` for the fitted values `candidate`: the fitted values, then
    /// the run's `set`.
    pub fn assignments(&self, candidate: &[f64], run: usize) -> Vec<(String, f64)> {
        let mut out: Vec<(String, f64)> = self
            .spec
            .parameters
            .iter()
            .zip(candidate)
            .map(|(p, &x)| (p.name.clone(), x))
            .collect();
        if let Some(r) = self.runs.get(run) {
            out.extend(r.set.iter().cloned());
        }
        out
    }

    /// Scores a candidate from the outputs of its runs (one per [`Problem::runs`] entry).
    pub fn evaluate(&self, outputs: &[Result<RunOutput, String>]) -> Evaluation {
        let mut ok: Vec<&RunOutput> = Vec::with_capacity(outputs.len());
        let mut failed: Vec<String> = Vec::new();
        for (r, o) in outputs.iter().enumerate() {
            match o {
                Ok(out) => ok.push(out),
                Err(e) => failed.push(format!("{}: {e}", self.run_label(r))),
            }
        }
        if !failed.is_empty() {
            return Evaluation::failed(failed.join("\n"));
        }
        if ok.len() != self.runs.len() {
            return Evaluation::failed(format!(
                "{} run outputs for {} runs",
                ok.len(),
                self.runs.len()
            ));
        }
        let mut targets = Vec::new();
        let mut residuals = Vec::new();
        let mut residual_start = Vec::new();
        for (k, t) in self.spec.targets.iter().enumerate() {
            let r = self.target_run[k];
            let (run, out) = (&self.runs[r], ok[r]);
            residual_start.push(residuals.len());
            let result = match (&t.kind, self.reference(k)) {
                (TargetKind::Trajectory { columns, .. }, Some(reference)) => {
                    let n = (reference.time.len() * columns.len()) as f64;
                    let root_weight = (t.weight / n).sqrt();
                    let mut cost = 0.0;
                    let mut results = Vec::new();
                    for (c, name) in columns.iter().enumerate() {
                        let (Some(want), Some(j)) = (
                            reference.column(name),
                            run.columns.iter().position(|x| x == name),
                        ) else {
                            return Evaluation::failed(format!("column `{name}` is missing"));
                        };
                        let Some(series) = out.columns.get(j) else {
                            return Evaluation::failed(format!(
                                "the simulation did not return column `{name}`"
                            ));
                        };
                        let s = self.scales[k][c];
                        let mut simulated = Vec::with_capacity(want.len());
                        let mut sq = 0.0;
                        for (&time, &w) in reference.time.iter().zip(want) {
                            let Some(v) = interpolate(&out.time, series, time) else {
                                return Evaluation::failed(format!(
                                    "the result ({} s to {} s) does not cover the reference time {time} s of {}",
                                    out.time.first().copied().unwrap_or(f64::NAN),
                                    out.time.last().copied().unwrap_or(f64::NAN),
                                    reference.file
                                ));
                            };
                            let e = (v - w) / s;
                            residuals.push(root_weight * e);
                            cost += root_weight * root_weight * e * e;
                            sq += (v - w) * (v - w);
                            simulated.push(v);
                        }
                        results.push(ColumnResult {
                            name: name.clone(),
                            rms_error: (sq / want.len() as f64).sqrt(),
                            scale: s,
                            simulated,
                        });
                    }
                    TargetResult {
                        cost,
                        detail: TargetDetail::Trajectory { columns: results },
                    }
                }
                (TargetKind::Metric { metric, value }, _) => {
                    let Some(sim) = run
                        .metrics
                        .iter()
                        .position(|m| m == metric)
                        .and_then(|j| out.metrics.get(j).copied())
                    else {
                        return Evaluation::failed(format!(
                            "the simulation did not return metric {metric}"
                        ));
                    };
                    if !sim.is_finite() {
                        return Evaluation::failed(format!("metric {metric} is {sim}"));
                    }
                    let e = if *value != 0.0 {
                        (sim - value) / value.abs()
                    } else {
                        sim - value
                    };
                    let re = t.weight.sqrt() * e;
                    residuals.push(re);
                    TargetResult {
                        cost: re * re,
                        detail: TargetDetail::Metric { simulated: sim },
                    }
                }
                (TargetKind::Trajectory { .. }, None) => {
                    return Evaluation::failed("a trajectory target has no reference".to_string())
                }
            };
            targets.push(result);
        }
        Evaluation {
            objective: targets.iter().map(|t| t.cost).sum(),
            failure: None,
            targets,
            residuals,
            residual_start,
        }
    }

    /// `run 2 (tC1=19.5)`: a run named by its settings, for messages.
    pub fn run_label(&self, run: usize) -> String {
        let set = &self.runs[run].set;
        if set.is_empty() {
            format!("run {}", run + 1)
        } else {
            let s: Vec<String> = set.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("run {} ({})", run + 1, s.join(", "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> Problem {
        let text = r#"
name = "p"
model = "m.hmc"
[[parameter]]
name = "k"
min = 0.1
max = 10
start = 1
[[target]]
kind = "trajectory"
file = "a.csv"
columns = ["y"]
[[target]]
kind = "metric"
metric = "final(y)"
value = 4
weight = 4
[[target]]
kind = "metric"
metric = "max(y)"
value = 0
set = { g = 2 }
[simulation]
parameters = { g = 1, h = 3 }
"#;
        let spec = FitSpec::parse(text, "p.toml", Path::new("")).expect("valid");
        Problem::new(spec, |_| {
            Reference::parse("time,y\n0,0\n1,2\n2,4\n", "a.csv")
        })
        .expect("problem")
    }

    #[test]
    fn targets_with_the_same_settings_share_a_run() {
        let p = problem();
        assert_eq!(p.runs.len(), 2);
        assert_eq!(
            p.runs[0].set,
            [("g".to_string(), 1.0), ("h".to_string(), 3.0)]
        );
        assert_eq!(p.runs[0].columns, ["y"]);
        assert_eq!(p.runs[0].metrics.len(), 1);
        // the target's `set` wins over the [simulation] parameters
        assert_eq!(
            p.runs[1].set,
            [("g".to_string(), 2.0), ("h".to_string(), 3.0)]
        );
        assert_eq!(
            p.assignments(&[2.5], 1),
            [
                ("k".to_string(), 2.5),
                ("g".to_string(), 2.0),
                ("h".to_string(), 3.0)
            ]
        );
        assert_eq!(p.time_span(), Some((0.0, 2.0)));
    }

    #[test]
    fn costs_follow_the_documented_formulas() {
        let p = problem();
        // simulated y = t on a finer grid: errors 0, -1, -2 against 0, 2, 4
        let out = RunOutput {
            time: vec![0.0, 0.5, 1.0, 1.5, 2.0],
            columns: vec![vec![0.0, 0.5, 1.0, 1.5, 2.0]],
            metrics: vec![2.0],
        };
        let other = RunOutput {
            metrics: vec![0.5],
            ..RunOutput::default()
        };
        let e = p.evaluate(&[Ok(out), Ok(other)]);
        assert_eq!(e.failure, None);
        let s2 = (0.0 + 4.0 + 16.0) / 3.0; // mean square of the reference
        let traj = (0.0 + 1.0 + 4.0) / 3.0 / s2;
        let metric = 4.0 * ((2.0f64 - 4.0) / 4.0).powi(2);
        let zero = 0.5 * 0.5;
        assert!((e.targets[0].cost - traj).abs() < 1e-12);
        assert!((e.targets[1].cost - metric).abs() < 1e-12);
        assert!((e.targets[2].cost - zero).abs() < 1e-12);
        assert!((e.objective - (traj + metric + zero)).abs() < 1e-12);
        let sq: f64 = e.residuals.iter().map(|r| r * r).sum();
        assert!((sq - e.objective).abs() < 1e-12);
        assert_eq!(e.residual_start, [0, 3, 4]);
    }

    #[test]
    fn a_failed_run_or_a_short_result_fails_the_candidate() {
        let p = problem();
        let e = p.evaluate(&[Err("IDA failed".into()), Ok(RunOutput::default())]);
        assert_eq!(e.objective, FAILURE_OBJECTIVE);
        assert!(e
            .failure
            .as_deref()
            .is_some_and(|f| f.contains("run 1 (g=1, h=3): IDA failed")));
        let short = RunOutput {
            time: vec![0.0, 1.0],
            columns: vec![vec![0.0, 1.0]],
            metrics: vec![1.0],
        };
        let e = p.evaluate(&[
            Ok(short),
            Ok(RunOutput {
                metrics: vec![0.0],
                ..Default::default()
            }),
        ]);
        assert!(e
            .failure
            .as_deref()
            .is_some_and(|f| f.contains("does not cover the reference time 2")));
    }
}
