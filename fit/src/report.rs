//! The result files of a fit: `fit.json`, `report.md` and `fitted.toml`.
//!
//! Contract: [`FitReport`] gathers what a fit produced; [`FitReport::files`] renders the three
//! files as `(name, text)` pairs for the caller to write. `fit.json` holds `parameters` (name →
//! value), `objective`, `evaluations`, and `targets` with the simulated and wanted values
//! (whole series for a trajectory target), plus the bounds, the start's objective, the stop
//! reason and the sensitivity analysis. `report.md` shows the fitted values against their
//! bounds, the residual of each target, the sensitivity and correlation tables and the
//! parameters the targets cannot tell apart. `fitted.toml` is a parameter file
//! ([`crate::params`]) that `hmcc simulate --params` applies.

use crate::optimize::FitOutcome;
use crate::params::params_toml;
use crate::problem::{Problem, TargetDetail};
use crate::sensitivity::{Sensitivity, CONFOUNDED, NO_EFFECT};
use crate::spec::TargetKind;
use serde_json::{json, Map, Value};
use std::fmt::Write as _;

/// Everything a fit produced.
#[derive(Debug, Clone)]
pub struct FitReport<'a> {
    /// The problem.
    pub problem: &'a Problem,
    /// The search result.
    pub outcome: &'a FitOutcome,
    /// The sensitivity analysis at the optimum.
    pub sensitivity: &'a Sensitivity,
    /// Wall-clock time of the fit in seconds.
    pub seconds: f64,
    /// The fit file as the user named it.
    pub fit_file: String,
}

/// Normalized position of a value within its bounds above which (or below 1 minus which) it
/// is reported as at a bound.
const AT_BOUND: f64 = 0.99;

impl FitReport<'_> {
    /// `fit.json`, `report.md` and `fitted.toml`.
    pub fn files(&self) -> Vec<(String, String)> {
        vec![
            ("fit.json".to_string(), self.json()),
            ("report.md".to_string(), self.markdown()),
            ("fitted.toml".to_string(), self.fitted_toml()),
        ]
    }

    /// The fitted values as (name, value) pairs.
    pub fn fitted(&self) -> Vec<(String, f64)> {
        self.problem
            .spec
            .parameters
            .iter()
            .zip(&self.outcome.parameters)
            .map(|(p, &x)| (p.name.clone(), x))
            .collect()
    }

    /// `fitted.toml`.
    pub fn fitted_toml(&self) -> String {
        params_toml(
            &self.fitted(),
            &format!(
                "{}: fitted by hmcc fit {} (objective {:e}); apply with hmcc simulate --params",
                self.problem.spec.name, self.fit_file, self.outcome.evaluation.objective
            ),
        )
    }

    /// `fit.json`.
    pub fn json(&self) -> String {
        let spec = &self.problem.spec;
        let o = self.outcome;
        let mut parameters = Map::new();
        let mut bounds = Map::new();
        for (p, &x) in spec.parameters.iter().zip(&o.parameters) {
            parameters.insert(p.name.clone(), json!(x));
            bounds.insert(
                p.name.clone(),
                json!({"min": p.min, "max": p.max, "start": p.start, "scale": p.scale}),
            );
        }
        let targets: Vec<Value> = spec
            .targets
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let result = o.evaluation.targets.get(k);
                let cost = result.map(|r| r.cost);
                let set: Map<String, Value> =
                    t.set.iter().map(|(n, v)| (n.clone(), json!(v))).collect();
                match (&t.kind, result.map(|r| &r.detail)) {
                    (
                        TargetKind::Metric { metric, value },
                        Some(TargetDetail::Metric { simulated }),
                    ) => {
                        json!({
                            "kind": "metric",
                            "metric": metric.to_string(),
                            "set": set,
                            "weight": t.weight,
                            "wanted": value,
                            "simulated": simulated,
                            "cost": cost,
                        })
                    }
                    (
                        TargetKind::Trajectory { file, .. },
                        Some(TargetDetail::Trajectory { columns }),
                    ) => {
                        let reference = self.problem.reference(k);
                        let cols: Vec<Value> = columns
                            .iter()
                            .map(|c| {
                                json!({
                                    "name": c.name,
                                    "rms_error": c.rms_error,
                                    "scale": c.scale,
                                    "wanted": reference.and_then(|r| r.column(&c.name)),
                                    "simulated": c.simulated,
                                })
                            })
                            .collect();
                        json!({
                            "kind": "trajectory",
                            "file": file.display().to_string(),
                            "set": set,
                            "weight": t.weight,
                            "time": reference.map(|r| &r.time),
                            "columns": cols,
                            "cost": cost,
                        })
                    }
                    _ => json!({"kind": "unknown", "cost": cost}),
                }
            })
            .collect();
        let s = self.sensitivity;
        let doc = json!({
            "name": spec.name,
            "model": spec.model.display().to_string(),
            "model_name": spec.model_name,
            "method": spec.optimizer.method,
            "parameters": parameters,
            "objective": o.evaluation.objective,
            "start_objective": o.start.objective,
            "evaluations": o.evaluations,
            "simulations": o.simulations,
            "failed_evaluations": o.failed,
            "generations": o.generations,
            "stop": o.stop,
            "seconds": self.seconds,
            "bounds": bounds,
            "targets": targets,
            "sensitivity": {
                "by_target": s.by_target,
                "total": s.total,
                "correlation": s.correlation,
                "condition": s.condition.filter(|c| c.is_finite()),
                "unidentifiable": s.unidentifiable,
                "confounded": s.confounded,
                "failures": s.failures,
            },
        });
        let mut text = serde_json::to_string_pretty(&doc).unwrap_or_else(|e| format!("{e}"));
        text.push('\n');
        text
    }

    /// `report.md`.
    pub fn markdown(&self) -> String {
        let spec = &self.problem.spec;
        let o = self.outcome;
        let mut s = String::new();
        let _ = writeln!(s, "# Fit {}\n", spec.name);
        let _ = writeln!(
            s,
            "Model `{}`{}, fit file `{}`. Method {}, seed {}: {} evaluations ({} simulations, {} failed) in {:.1} s; {}.\n",
            spec.model.display(),
            spec.model_name
                .as_ref()
                .map_or(String::new(), |m| format!(" (`{m}`)")),
            self.fit_file,
            spec.optimizer.method,
            spec.optimizer.seed,
            o.evaluations,
            o.simulations,
            o.failed,
            self.seconds,
            o.stop
        );
        let _ = writeln!(
            s,
            "Objective: {:.6e} at the start, {:.6e} fitted.\n",
            o.start.objective, o.evaluation.objective
        );
        if let Some(f) = &o.first_failure {
            let first = f.lines().next().unwrap_or("");
            let _ = writeln!(
                s,
                "{} candidate(s) failed to simulate and were penalized; the first: {first}\n",
                o.failed
            );
        }
        s.push_str("## Fitted parameters\n\n");
        s.push_str("| parameter | fitted | start | min | max | scale | position in bounds |\n|---|---|---|---|---|---|---|\n");
        for (p, &x) in spec.parameters.iter().zip(&o.parameters) {
            let u = p.to_unit(x);
            let note = if u >= AT_BOUND {
                " **at the upper bound**"
            } else if u <= 1.0 - AT_BOUND {
                " **at the lower bound**"
            } else {
                ""
            };
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} | {} | {} | {:.1} %{note} |",
                p.name,
                num(x),
                num(p.start),
                num(p.min),
                num(p.max),
                p.scale,
                100.0 * u
            );
        }
        s.push_str("\nA value at a bound means the bound, not the targets, decided it: widen the bounds or question the model.\n\n");
        s.push_str("## Residuals\n\n");
        s.push_str("| target | wanted | simulated | residual | cost (weighted) | share |\n|---|---|---|---|---|---|\n");
        let total = o.evaluation.objective;
        for (k, t) in spec.targets.iter().enumerate() {
            let Some(r) = o.evaluation.targets.get(k) else {
                continue;
            };
            let share = if total > 0.0 {
                format!("{:.1} %", 100.0 * r.cost / total)
            } else {
                "–".to_string()
            };
            match (&t.kind, &r.detail) {
                (TargetKind::Metric { value, .. }, TargetDetail::Metric { simulated }) => {
                    let rel = if *value != 0.0 {
                        format!("{:+.3} %", 100.0 * (simulated - value) / value.abs())
                    } else {
                        format!("{:+.4e}", simulated - value)
                    };
                    let _ = writeln!(
                        s,
                        "| {} | {} | {} | {rel} | {:.4e} | {share} |",
                        t.label(),
                        num(*value),
                        num(*simulated),
                        r.cost
                    );
                }
                (TargetKind::Trajectory { .. }, TargetDetail::Trajectory { columns }) => {
                    for c in columns {
                        let _ = writeln!(
                            s,
                            "| {} `{}` | RMS {} | RMS error {} | {:.3e} of RMS | {:.4e} | {share} |",
                            t.label(),
                            c.name,
                            num(c.scale),
                            num(c.rms_error),
                            c.rms_error / c.scale,
                            r.cost
                        );
                    }
                }
                _ => {}
            }
        }
        s.push_str("\nA trajectory's residual is the RMS of simulated − wanted over the reference times, relative to the RMS of the reference column; a metric's is relative to the wanted value.\n\n");
        s.push_str(&self.sensitivity_markdown());
        s
    }

    fn sensitivity_markdown(&self) -> String {
        let spec = &self.problem.spec;
        let sens = self.sensitivity;
        let mut s = String::new();
        s.push_str("## Sensitivity\n\n");
        s.push_str("‖∂r/∂ln x‖: how much each target's root cost moves for a relative change of each parameter, at the fitted values (central differences, normalized step 1e-3).\n\n");
        s.push_str("| parameter |");
        for (k, t) in spec.targets.iter().enumerate() {
            let _ = write!(s, " {}: {} |", k + 1, t.label());
        }
        s.push_str(" all |\n|---|");
        for _ in &spec.targets {
            s.push_str("---|");
        }
        s.push_str("---|\n");
        let cell = |x: Option<f64>| x.map_or("failed".to_string(), |v| format!("{v:.3e}"));
        for (i, p) in spec.parameters.iter().enumerate() {
            let _ = write!(s, "| `{}` |", p.name);
            for x in &sens.by_target[i] {
                let _ = write!(s, " {} |", cell(*x));
            }
            let _ = writeln!(s, " {} |", cell(sens.total[i]));
        }
        s.push('\n');
        match &sens.correlation {
            Some(c) => {
                s.push_str("## Correlation of the fitted values\n\n");
                s.push_str("From the Gauss–Newton covariance (JᵀJ)⁺. Near ±1: the targets fix only a combination of the two.\n\n|   |");
                for p in &spec.parameters {
                    let _ = write!(s, " `{}` |", p.name);
                }
                s.push_str("\n|---|");
                for _ in &spec.parameters {
                    s.push_str("---|");
                }
                s.push('\n');
                for (i, p) in spec.parameters.iter().enumerate() {
                    let _ = write!(s, "| `{}` |", p.name);
                    for v in &c[i] {
                        let _ = write!(s, " {v:+.3} |");
                    }
                    s.push('\n');
                }
                if let Some(k) = sens.condition {
                    let _ = writeln!(
                        s,
                        "\nCondition number of the Jacobian: {}.",
                        if k.is_finite() {
                            format!("{k:.3e}")
                        } else {
                            "∞ (singular)".to_string()
                        }
                    );
                }
                s.push('\n');
            }
            None => s.push_str("No correlation table: a perturbed run failed.\n\n"),
        }
        s.push_str("## Identifiability\n\n");
        let mut any = false;
        for name in &sens.unidentifiable {
            any = true;
            let _ = writeln!(
                s,
                "- `{name}` does not noticeably affect any target (sensitivity below {NO_EFFECT:e} of the largest): the targets cannot determine it; its fitted value is arbitrary."
            );
        }
        for (a, b, r) in &sens.confounded {
            any = true;
            let _ = writeln!(
                s,
                "- The targets cannot tell `{a}` and `{b}` apart (correlation {r:+.3}): only a combination of them is determined. Add a target that separates them, or fix one."
            );
        }
        for f in &sens.failures {
            any = true;
            let _ = writeln!(s, "- A perturbed run failed: {f}");
        }
        if !any {
            let _ = writeln!(
                s,
                "Every parameter moves the targets, and no two have a correlation of magnitude ≥ {CONFOUNDED}: the targets determine each fitted value."
            );
        }
        s
    }
}

/// A number in a short form that keeps its significant digits.
fn num(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-3) {
        format!("{x:.6e}")
    } else {
        format!("{:.6}", x)
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::num;

    #[test]
    fn numbers_are_short() {
        assert_eq!(num(10000.0), "10000");
        assert_eq!(num(0.17647), "0.17647");
        assert_eq!(num(1.5e7), "1.500000e7");
        assert_eq!(num(0.0), "0");
    }
}
