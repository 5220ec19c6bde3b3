//! Simulating one model many times with different parameter values, on one compilation:
//! what `hmcc doe` and `hmcc fit` share.
//!
//! Contract: [`ModelRuns`] holds the model compiled once (with its own values, or with given
//! `--set` modifiers). A run whose parameters are all run-time parameters of that compilation,
//! or values it was compiled with, only changes the run-time values
//! (`SimOptions::parameters`); a run that sets anything else (a structural parameter, which
//! the flat model marks, or a name the shared compilation does not have) is compiled afresh
//! with its values as `--set`
//! modifiers, so structural changes take effect. [`ModelRuns::simulate`] records the columns
//! the caller asks for and measures the shift-quality metrics when the model's annotation
//! declares them. A failure comes back as its rendered text, never as a panic or an exit.
//! [`metric_value`] measures one study [`Metric`] on a result.

use crate::compile::{Compiled, Session};
use crate::simulate::{options, run_compiled, shift_quality_spec, RunSettings};
use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::flatten::Override;
use hmcc_runtime::metrics::{
    shift_quality, SettleRule, ShiftQuality, ShiftQualitySpec, SpeedSignal,
};
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::CompiledModel;
use hmcc_study::study::ShiftQualitySettings;
use hmcc_study::Metric;
use std::path::PathBuf;

/// One simulated run: trajectories and the shift-quality metrics, if the model declares them.
pub struct Simulated {
    /// The recorded columns.
    pub result: SimResult,
    /// The shift-quality metrics (`None`: the model has no annotation).
    pub quality: Option<Result<ShiftQuality, String>>,
    /// The model's shift-quality annotation, if valid.
    pub spec: Option<ShiftQualitySpec>,
}

/// A model file, its run settings, and its shared compilation.
pub struct ModelRuns<'a> {
    /// Compiles runs that cannot share the base compilation.
    pub session: &'a Session,
    /// The model file.
    pub file: PathBuf,
    /// `--model` class, if given.
    pub class: Option<String>,
    /// Run settings applied to every run.
    pub settings: RunSettings,
    /// The shared compilation (`None` if it failed: every run compiles).
    pub base: Option<(Compiled, CompiledModel)>,
    /// The `--set` modifiers `base` was compiled with (empty: the model's own values).
    pub base_overrides: Vec<Override>,
    /// Shift-quality settings that override the model's annotation (a study's
    /// `[shift_quality]`; the default keeps the annotation).
    pub quality: ShiftQualitySettings,
}

impl ModelRuns<'_> {
    /// The model's shift-quality spec with [`ModelRuns::quality`] applied.
    pub fn spec(&self, dae: &DaeSystem) -> Option<Result<ShiftQualitySpec, String>> {
        let settings = &self.quality;
        shift_quality_spec(dae).map(|spec| {
            let mut spec = spec?;
            if let Some(rule) = settings.settle.as_deref().and_then(SettleRule::parse) {
                spec.settle_rule = rule;
            }
            if let Some(signal) = settings.signal.as_deref().and_then(SpeedSignal::parse) {
                spec.signal = signal;
            }
            if let Some(f) = settings.filter_hz {
                spec.filter_hz = f;
            }
            if let Some(f) = settings.low_filter_hz {
                spec.low_filter_hz = f;
            }
            if let Some(t) = settings.time_origin {
                spec.time_origin = Some(t);
                spec.time_origin_from = None;
            }
            spec.validate()?;
            Ok(spec)
        })
    }

    /// The metrics of `result` by [`ModelRuns::spec`].
    fn metrics(
        &self,
        dae: &DaeSystem,
        result: &SimResult,
    ) -> (
        Option<Result<ShiftQuality, String>>,
        Option<ShiftQualitySpec>,
    ) {
        let spec = self.spec(dae);
        let quality = spec
            .clone()
            .map(|s| s.and_then(|s| shift_quality(result, &s)));
        (quality, spec.and_then(Result::ok))
    }

    /// Simulates with `params` (a later entry wins), recording the columns `outputs` names for
    /// the compiled system.
    pub fn simulate(
        &self,
        params: &[(String, f64)],
        outputs: &dyn Fn(&DaeSystem) -> Vec<String>,
    ) -> Result<Simulated, String> {
        // a structural parameter (an `if` condition, a conditional component) is folded into
        // the compiled system, so setting it needs a new compilation
        let runtime = |c: &Compiled, n: &str| {
            let structural = c
                .flattened
                .flat
                .variables
                .get(n)
                .is_some_and(|v| v.structural);
            !structural
                && c.dae
                    .var_id(n)
                    .is_some_and(|v| c.dae.variables[v].role == VarRole::Parameter)
        };
        // a value the base was compiled with needs no run-time change
        let compiled_in = |n: &str, v: f64| {
            self.base_overrides
                .iter()
                .any(|o| o.name == n && o.value == v)
        };
        let reusable = self.base.as_ref().filter(|(c, _)| {
            params
                .iter()
                .all(|(n, v)| runtime(c, n) || compiled_in(n, *v))
        });
        let (result, quality, spec) = match reusable {
            Some((c, model)) => {
                let mut opts = options(&c.dae, self.settings).map_err(|e| e.to_string())?;
                opts.parameters = params
                    .iter()
                    .filter(|(n, _)| runtime(c, n))
                    .cloned()
                    .collect();
                opts.outputs = Some(outputs(&c.dae));
                let r = model
                    .simulate(&opts)
                    .map_err(|e| hmcc_lang::render(&c.flattened.sources, &[e.to_diagnostic()]))?;
                let (q, spec) = self.metrics(&c.dae, &r);
                (r, q, spec)
            }
            None => {
                // later entries win, as they do for run-time parameters
                let mut overrides: Vec<Override> = Vec::with_capacity(params.len());
                for (n, v) in params {
                    overrides.retain(|o| &o.name != n);
                    overrides.push(Override {
                        name: n.clone(),
                        value: *v,
                    });
                }
                let c = self
                    .session
                    .compile(&self.file, self.class.as_deref(), &overrides)
                    .map_err(|e| e.to_string())?;
                let mut opts = options(&c.dae, self.settings).map_err(|e| e.to_string())?;
                opts.outputs = Some(outputs(&c.dae));
                let r = run_compiled(&c, &opts).map_err(|e| e.to_string())?;
                let (q, spec) = self.metrics(&c.dae, &r);
                (r, q, spec)
            }
        };
        Ok(Simulated {
            result,
            quality,
            spec,
        })
    }
}

/// The value of one study metric on a simulation result.
pub fn metric_value(
    metric: &Metric,
    result: &SimResult,
    quality: Option<&Result<ShiftQuality, String>>,
) -> Result<f64, String> {
    let quality = || match quality {
        Some(Ok(q)) => Ok(*q),
        Some(Err(e)) => Err(e.clone()),
        None => Err(format!(
            "metric {metric} needs a __hmc(shiftQuality(...)) annotation on the model"
        )),
    };
    let series = |v: &str| {
        result
            .series(v)
            .ok_or_else(|| format!("metric {metric}: the result has no variable `{v}`"))
    };
    match metric {
        Metric::VelocityDrop => Ok(quality()?.velocity_drop),
        Metric::DynamicLoadCoefficient => Ok(quality()?.dynamic_load_coefficient),
        Metric::ImpactStrength => Ok(quality()?.impact_strength),
        Metric::ImpactStrengthLow => Ok(quality()?.impact_strength_low),
        Metric::SwitchingTime => Ok(quality()?.switching_time),
        Metric::Max(v) => series(v)?
            .into_iter()
            .reduce(f64::max)
            .ok_or_else(|| "empty result".to_string()),
        Metric::Min(v) => series(v)?
            .into_iter()
            .reduce(f64::min)
            .ok_or_else(|| "empty result".to_string()),
        Metric::Final(v) => series(v)?
            .last()
            .copied()
            .ok_or_else(|| "empty result".to_string()),
        Metric::Mean { var, t0, t1 } => window_mean(&result.time, &series(var)?, *t0, *t1)
            .ok_or_else(|| {
                format!("metric {metric}: the window [{t0}, {t1}] is not inside the simulated time")
            }),
    }
}

/// Time average of the piecewise-linear signal `(t, y)` over `[t0, t1]`; `None` if the window
/// is not covered by the samples.
fn window_mean(t: &[f64], y: &[f64], t0: f64, t1: f64) -> Option<f64> {
    let (first, last) = (*t.first()?, *t.last()?);
    if t.len() != y.len() || t0 < first || t1 > last || t1 <= t0 {
        return None;
    }
    let at = |k: usize, s: f64| {
        let dt = t[k + 1] - t[k];
        if dt > 0.0 {
            y[k] + (y[k + 1] - y[k]) * (s - t[k]) / dt
        } else {
            y[k + 1]
        }
    };
    let mut integral = 0.0;
    for k in 0..t.len() - 1 {
        let (a, b) = (t[k].max(t0), t[k + 1].min(t1));
        if b > a {
            integral += 0.5 * (at(k, a) + at(k, b)) * (b - a);
        }
    }
    Some(integral / (t1 - t0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_mean_of_a_ramp_is_its_midpoint() {
        let t: Vec<f64> = (0..=10).map(|k| k as f64 * 0.1).collect();
        let y: Vec<f64> = t.iter().map(|x| 3.0 * x + 1.0).collect();
        // mean of 3t + 1 over [0.25, 0.75] is 3 * 0.5 + 1
        let m = window_mean(&t, &y, 0.25, 0.75).expect("inside");
        assert!((m - 2.5).abs() < 1e-12, "{m}");
        assert_eq!(window_mean(&t, &y, -0.1, 0.5), None);
        assert_eq!(window_mean(&t, &y, 0.5, 0.5), None);
    }

    #[test]
    fn window_mean_weights_a_jump_by_time() {
        // a step from 0 to 1 at t = 1 (two rows at the event instant)
        let t = [0.0, 1.0, 1.0, 4.0];
        let y = [0.0, 0.0, 1.0, 1.0];
        let m = window_mean(&t, &y, 0.0, 4.0).expect("inside");
        assert!((m - 0.75).abs() < 1e-12, "{m}");
    }
}
