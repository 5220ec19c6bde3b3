//! Which parameters the targets determine: finite-difference sensitivities and the
//! correlation of the fitted values.
//!
//! Contract: [`sensitivity`] perturbs each fitted parameter at the optimum by ±`STEP` in the
//! normalized space (one-sided, inward, at a bound) and evaluates all 2n candidates as one
//! batch. From the residual vector `r` (whose squares sum to the objective) it forms the
//! Jacobian `J = ∂r/∂ln x = |x| ∂r/∂x` (for a parameter fitted as 0: its range times ∂r/∂x)
//! and reports, per parameter and target, the norm of that target's
//! rows of `J`: how much the target's root cost moves for a relative change of the parameter.
//! The correlation of the fitted values is that of the Gauss–Newton covariance
//! `(JᵀJ)⁺` (pseudo-inverse; scale-free). A parameter whose total sensitivity is below
//! [`NO_EFFECT`] times the largest is unidentifiable (no target responds to it); two whose correlation has a magnitude of at least [`CONFOUNDED`] are ones
//! the targets cannot tell apart (only a combination of them is determined).

use crate::executor::Executor;
use crate::problem::{Evaluation, Problem};
use nalgebra::DMatrix;
use serde::Serialize;

/// Perturbation in the normalized parameter space.
pub const STEP: f64 = 1e-3;
/// |correlation| from which two parameters count as indistinguishable.
pub const CONFOUNDED: f64 = 0.95;
/// Sensitivity, relative to the largest, below which a parameter counts as having no effect
/// (finite differences of solver results carry noise of about the solver tolerance).
pub const NO_EFFECT: f64 = 1e-4;

/// The sensitivity analysis at the optimum.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sensitivity {
    /// `[parameter][target]`: ‖∂r_target/∂ln x‖; `None` where a perturbed run failed.
    pub by_target: Vec<Vec<Option<f64>>>,
    /// Per parameter: ‖∂r/∂ln x‖ over all targets.
    pub total: Vec<Option<f64>>,
    /// Correlation matrix of the fitted values, when every perturbation worked.
    pub correlation: Option<Vec<Vec<f64>>>,
    /// Ratio of the largest to the smallest singular value of `J` (∞ when singular).
    pub condition: Option<f64>,
    /// Parameters no target responds to.
    pub unidentifiable: Vec<String>,
    /// Pairs the targets cannot tell apart, with their correlation.
    pub confounded: Vec<(String, String, f64)>,
    /// Perturbed runs that failed.
    pub failures: Vec<String>,
}

/// The finite-difference sensitivities at `best` (parameter values) with evaluation `at`.
pub fn sensitivity(
    problem: &Problem,
    executor: &dyn Executor,
    best: &[f64],
    at: &Evaluation,
) -> Sensitivity {
    let params = &problem.spec.parameters;
    let n = params.len();
    let targets = problem.spec.targets.len();
    let u: Vec<f64> = params
        .iter()
        .zip(best)
        .map(|(p, &x)| p.to_unit(x))
        .collect();
    // two points per parameter: (low, high) in the normalized space
    let mut candidates = Vec::with_capacity(2 * n);
    for i in 0..n {
        let lo = (u[i] - STEP).max(0.0);
        let hi = (u[i] + STEP).min(1.0);
        for v in [lo, hi] {
            let mut x = best.to_vec();
            x[i] = params[i].from_unit(v);
            candidates.push(x);
        }
    }
    let outputs = executor.evaluate(problem, &candidates);
    let evals: Vec<Evaluation> = outputs.iter().map(|o| problem.evaluate(o)).collect();
    let m = at.residuals.len();
    let mut jac = DMatrix::<f64>::zeros(m, n);
    let mut ok = vec![true; n];
    let mut failures = Vec::new();
    for i in 0..n {
        let (lo, hi) = (&evals[2 * i], &evals[2 * i + 1]);
        if let Some(f) = lo.failure.as_ref().or(hi.failure.as_ref()) {
            ok[i] = false;
            failures.push(format!("{}: {f}", params[i].name));
            continue;
        }
        if lo.residuals.len() != m || hi.residuals.len() != m {
            ok[i] = false;
            failures.push(format!("{}: the residuals changed length", params[i].name));
            continue;
        }
        // ∂r/∂ln x = |x| ∂r/∂x (at x = 0: the range times ∂r/∂x)
        let (xlo, xhi) = (candidates[2 * i][i], candidates[2 * i + 1][i]);
        let x = best[i];
        let scale = if x != 0.0 {
            x.abs()
        } else {
            params[i].max - params[i].min
        };
        for k in 0..m {
            jac[(k, i)] = scale * (hi.residuals[k] - lo.residuals[k]) / (xhi - xlo);
        }
    }
    let norm = |i: usize, range: std::ops::Range<usize>| -> f64 {
        range.map(|k| jac[(k, i)] * jac[(k, i)]).sum::<f64>().sqrt()
    };
    let bounds: Vec<std::ops::Range<usize>> = (0..targets)
        .map(|t| {
            let s = at.residual_start.get(t).copied().unwrap_or(m);
            let e = at.residual_start.get(t + 1).copied().unwrap_or(m);
            s..e
        })
        .collect();
    let by_target: Vec<Vec<Option<f64>>> = (0..n)
        .map(|i| {
            bounds
                .iter()
                .map(|r| ok[i].then(|| norm(i, r.clone())).filter(|x| x.is_finite()))
                .collect()
        })
        .collect();
    let total: Vec<Option<f64>> = (0..n)
        .map(|i| ok[i].then(|| norm(i, 0..m)).filter(|x| x.is_finite()))
        .collect();
    let largest = total.iter().flatten().copied().fold(0.0, f64::max);
    let unidentifiable: Vec<String> = (0..n)
        .filter(|&i| total[i].is_some_and(|s| s <= NO_EFFECT * largest))
        .map(|i| params[i].name.clone())
        .collect();
    let (correlation, condition) = if ok.iter().all(|&b| b) && total.iter().all(Option::is_some) {
        let svd = jac.clone().svd(false, false);
        let sv = &svd.singular_values;
        let smax = sv.iter().copied().fold(0.0, f64::max);
        let smin = sv.iter().copied().fold(f64::INFINITY, f64::min);
        let condition = if smin > 0.0 {
            smax / smin
        } else {
            f64::INFINITY
        };
        let fisher = jac.transpose() * &jac;
        let cov = fisher
            .clone()
            .pseudo_inverse(1e-12 * smax * smax)
            .unwrap_or_else(|_| DMatrix::zeros(n, n));
        let corr: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        let d = (cov[(i, i)] * cov[(j, j)]).sqrt();
                        if i == j {
                            1.0
                        } else if d > 0.0 {
                            (cov[(i, j)] / d).clamp(-1.0, 1.0)
                        } else {
                            0.0
                        }
                    })
                    .collect()
            })
            .collect();
        (Some(corr), Some(condition))
    } else {
        (None, None)
    };
    let mut confounded = Vec::new();
    if let Some(c) = &correlation {
        for i in 0..n {
            for j in i + 1..n {
                let skip = unidentifiable.contains(&params[i].name)
                    || unidentifiable.contains(&params[j].name);
                if !skip && c[i][j].abs() >= CONFOUNDED {
                    confounded.push((params[i].name.clone(), params[j].name.clone(), c[i][j]));
                }
            }
        }
    }
    Sensitivity {
        by_target,
        total,
        correlation,
        condition,
        unidentifiable,
        confounded,
        failures,
    }
}
