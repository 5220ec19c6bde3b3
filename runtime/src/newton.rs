//! Newton's method on a chosen subset of `y` / `y'`, scaled as IDA scales its unknowns.
//!
//! Contract: [`newton`] adjusts the [`Col`]umns so that the residuals — plus, if asked, the
//! initial equations — vanish. Every measure is taken in the units of the unknowns, never of
//! the residuals, so the answer does not change when an equation is multiplied by 1e7:
//!
//! - the weights are IDA's error weights `w_j = 1/(rtol·|x_j| + atol_j)` with
//!   `atol_j = rtol·nominal_j` ([`Tolerances`]), taken at the start of each iteration;
//! - the iteration has converged when the weighted RMS norm of the full Newton step
//!   `δ = -J⁻¹F` is at most [`STEP_TOLERANCE`] (IDA's `IDACalcIC` uses 0.0033 on the same norm);
//! - the line search measures a trial point by `‖J₀⁻¹F(x₀ + αδ)‖_W`, the Newton step the
//!   current factorization would take from there (IDA's `IDALineSrch` does the same), and
//!   accepts it by the Armijo rule on that measure;
//! - after convergence every row must be consistent: `|F_i|` at most what moving each unknown
//!   of the row by its tolerance changes (`Σ_j |J_ij|/w_j`); a least-squares solution of an
//!   over-determined, inconsistent system fails this test and is reported as such.
//!
//! The Jacobian is analytic (`dF/dy` from `cj = 0`, `dF/dy'` as the difference with `cj = 1`).
//! Square systems are solved by faer's sparse LU, systems with more rows than columns
//! (redundant but consistent start values) by its sparse QR in the least-squares sense. A
//! panic inside the factorization is caught and reported as a singular Jacobian without its
//! text reaching stderr ([`quietly`]).

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

use faer::sparse::linalg::solvers::{Lu, Qr, SpSolver, SpSolverLstsq};
use faer::sparse::SparseColMat;

use crate::model::Evaluator;

/// Converged when the weighted RMS norm of the Newton step is at most this.
pub const STEP_TOLERANCE: f64 = 1e-3;

/// Newton iterations before giving up.
pub const MAX_NEWTON_ITERATIONS: usize = 50;

/// Halvings of the step in one line search.
const MAX_HALVINGS: usize = 30;

/// One unknown of a nonlinear solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Col {
    /// `y[i]`.
    Y(usize),
    /// `y'[i]`.
    Yp(usize),
}

/// The tolerances IDA integrates with: the relative tolerance and each unknown's absolute
/// tolerance `rtol · |nominal|`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tolerances {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance of each IDA unknown (also used for its derivative).
    pub atol: Vec<f64>,
}

impl Tolerances {
    /// IDA's tolerances for relative tolerance `rtol` and the unknowns' nominal values.
    pub fn new(rtol: f64, nominal: impl Iterator<Item = f64>) -> Tolerances {
        Tolerances {
            rtol,
            atol: nominal.map(|x| rtol * x.abs().max(1e-12)).collect(),
        }
    }

    /// IDA's error weight of a column at its current value `x`.
    pub fn weight(&self, c: Col, x: f64) -> f64 {
        let i = match c {
            Col::Y(i) | Col::Yp(i) => i,
        };
        let atol = self.atol.get(i).copied().unwrap_or(self.rtol);
        1.0 / (self.rtol * x.abs() + atol)
    }
}

/// Why Newton stopped without converging.
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonFailure {
    /// What happened.
    pub reason: String,
    /// (row, residual) of the rows farthest from consistency, worst first (rows ≥ n are
    /// initial equations).
    pub worst: Vec<(usize, f64)>,
}

thread_local! {
    static QUIET: Cell<bool> = const { Cell::new(false) };
}
static QUIET_HOOK: Once = Once::new();

/// Runs `f`, turning a panic into `None` without printing it. The process-wide panic hook is
/// wrapped once so that it stays silent on this thread while `f` runs and behaves as before
/// everywhere else.
pub fn quietly<R>(f: impl FnOnce() -> R) -> Option<R> {
    QUIET_HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info);
            }
        }));
    });
    QUIET.with(|q| q.set(true));
    let r = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(false));
    r.ok()
}

fn get(ev: &Evaluator, c: Col) -> f64 {
    match c {
        Col::Y(i) => ev.regs[ev.m.y0 + i],
        Col::Yp(i) => ev.regs[ev.m.yp0 + i],
    }
}

fn set(ev: &mut Evaluator, c: Col, x: f64) {
    match c {
        Col::Y(i) => ev.regs[ev.m.y0 + i] = x,
        Col::Yp(i) => ev.regs[ev.m.yp0 + i] = x,
    }
}

/// Evaluates the residuals (and initial equations if `with_init`) at the loaded point.
pub fn eval_rows(ev: &mut Evaluator, with_init: bool, f: &mut Vec<f64>) {
    f.clear();
    if with_init {
        ev.run_init(0.0);
    } else {
        ev.run_main();
    }
    f.extend(ev.m.res_out.iter().map(|&r| ev.regs[r as usize]));
    if with_init {
        f.extend(ev.m.init_out.iter().map(|&r| ev.regs[r as usize]));
    }
}

/// Triplets `(row, column, value)` of the Jacobian of the rows with respect to `cols`.
fn jacobian(ev: &mut Evaluator, cols: &[Col], with_init: bool) -> Vec<(usize, usize, f64)> {
    let m = ev.m;
    let n = m.n;
    let mut col_y = vec![usize::MAX; n];
    let mut col_yp = vec![usize::MAX; n];
    for (k, c) in cols.iter().enumerate() {
        match *c {
            Col::Y(i) => col_y[i] = k,
            Col::Yp(i) => col_yp[i] = k,
        }
    }
    let rows = || {
        m.res_rows
            .iter()
            .chain(if with_init { &m.init_rows[..] } else { &[][..] })
    };
    let run = |ev: &mut Evaluator, cj: f64| {
        if with_init {
            ev.run_init(cj)
        } else {
            ev.run_jacobian(cj)
        }
    };
    run(ev, 0.0);
    let a: Vec<Vec<f64>> = rows()
        .map(|r| r.values().map(|&g| ev.regs[g as usize]).collect())
        .collect();
    run(ev, 1.0);
    let mut trip = Vec::new();
    for (i, (row, a_row)) in rows().zip(&a).enumerate() {
        for ((&j, &g), &dy) in row.iter().zip(a_row) {
            let dyp = ev.regs[g as usize] - dy;
            if col_y[j] != usize::MAX && dy != 0.0 {
                trip.push((i, col_y[j], dy));
            }
            if col_yp[j] != usize::MAX && dyp != 0.0 {
                trip.push((i, col_yp[j], dyp));
            }
        }
    }
    trip
}

/// A factorized Jacobian.
// One lives per Newton iteration, on the stack; boxing the larger variant would buy nothing.
#[allow(clippy::large_enum_variant)]
enum Factor {
    /// Square: LU.
    Lu(Box<Lu<usize, f64>>),
    /// More rows than columns: QR for least squares.
    Qr(Qr<usize, f64>),
}

impl Factor {
    /// Factorizes the triplets; `None` if the matrix is structurally or numerically singular
    /// (an empty row or column, a failed or panicking factorization).
    fn new(trip: &[(usize, usize, f64)], rows: usize, cols: usize) -> Option<Factor> {
        let mut hit_row = vec![false; rows];
        let mut hit_col = vec![false; cols];
        for &(i, j, v) in trip {
            if v.is_finite() {
                hit_row[i] = true;
                hit_col[j] = true;
            } else {
                return None;
            }
        }
        if hit_col.iter().any(|h| !h) || (rows == cols && hit_row.iter().any(|h| !h)) {
            return None;
        }
        quietly(|| {
            let a = SparseColMat::<usize, f64>::try_new_from_triplets(rows, cols, trip).ok()?;
            if rows == cols {
                a.sp_lu().ok().map(|lu| Factor::Lu(Box::new(lu)))
            } else {
                a.sp_qr().ok().map(Factor::Qr)
            }
        })
        .flatten()
    }

    /// The Newton step `-J⁻¹f` (least squares for QR); `None` if not finite.
    fn step(&self, f: &[f64], cols: usize) -> Option<Vec<f64>> {
        quietly(|| {
            let mut rhs = faer::Col::<f64>::from_fn(f.len(), |i| -f[i]);
            match self {
                Factor::Lu(lu) => lu.solve_in_place(rhs.as_mut()),
                Factor::Qr(qr) => qr.solve_lstsq_in_place(rhs.as_mut()),
            }
            let x: Vec<f64> = (0..cols).map(|i| rhs[i]).collect();
            x.iter().all(|v| v.is_finite()).then_some(x)
        })
        .flatten()
    }
}

/// Weighted RMS norm.
fn wrms(x: &[f64], w: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    let s: f64 = x.iter().zip(w).map(|(a, b)| (a * b) * (a * b)).sum();
    (s / x.len() as f64).sqrt()
}

/// For each row, `|F_i| / Σ_j |J_ij|/w_j`: its residual measured against the change that
/// moving each of its unknowns by one tolerance makes (∞ for a non-zero residual of a row
/// that depends on none of the columns).
fn scaled_residuals(trip: &[(usize, usize, f64)], w: &[f64], f: &[f64]) -> Vec<f64> {
    let mut reach = vec![0.0; f.len()];
    for &(i, j, v) in trip {
        reach[i] += v.abs() / w[j];
    }
    f.iter()
        .zip(&reach)
        .map(|(&r, &s)| {
            if r == 0.0 {
                0.0
            } else if s > 0.0 && r.is_finite() {
                r.abs() / s
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// The `k` rows with the largest `key`, as (row, residual), largest first.
fn worst_by(f: &[f64], key: &[f64], k: usize) -> Vec<(usize, f64)> {
    let mut v: Vec<usize> = (0..f.len())
        .filter(|&i| f[i] != 0.0 && key[i] != 0.0)
        .collect();
    let k_of = |i: usize| {
        if key[i].is_nan() {
            f64::INFINITY
        } else {
            key[i].abs()
        }
    };
    v.sort_by(|&a, &b| k_of(b).total_cmp(&k_of(a)));
    v.truncate(k);
    v.into_iter().map(|i| (i, f[i])).collect()
}

fn fail(reason: &str, f: &[f64], key: &[f64]) -> NewtonFailure {
    NewtonFailure {
        reason: reason.to_string(),
        worst: worst_by(f, key, 5),
    }
}

/// After convergence, further full Newton steps while each is smaller than the one before:
/// the consistent point then depends on the initial guess only through round-off, so a run
/// whose guesses come from other parameter values (a model compiled with other defaults,
/// then given these at run time) starts from the same point. A step that makes a row
/// inconsistent (a discontinuity crossed) is not taken.
fn polish(
    ev: &mut Evaluator,
    cols: &[Col],
    with_init: bool,
    w: &[f64],
    mut last: f64,
    mut f: Vec<f64>,
) {
    let nrows = f.len();
    let mut f_try = Vec::with_capacity(nrows);
    for _ in 0..POLISH_STEPS {
        let trip = jacobian(ev, cols, with_init);
        let Some(delta) =
            Factor::new(&trip, nrows, cols.len()).and_then(|lu| lu.step(&f, cols.len()))
        else {
            return;
        };
        let norm = wrms(&delta, w);
        if !(norm.is_finite() && norm < last) || norm == 0.0 {
            return;
        }
        let x0: Vec<f64> = cols.iter().map(|&c| get(ev, c)).collect();
        for (k, &c) in cols.iter().enumerate() {
            set(ev, c, x0[k] + delta[k]);
        }
        eval_rows(ev, with_init, &mut f_try);
        if !scaled_residuals(&trip, w, &f_try).iter().all(|&s| s <= 1.0) {
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k]);
            }
            eval_rows(ev, with_init, &mut f_try);
            return;
        }
        std::mem::swap(&mut f, &mut f_try);
        last = norm;
    }
}

/// Most Newton steps [`polish`] takes after convergence.
const POLISH_STEPS: usize = 3;

/// Newton with a line search on `cols`, every measure weighted by `tol` (see the module
/// documentation). On failure the columns are left at the best point found.
pub fn newton(
    ev: &mut Evaluator,
    cols: &[Col],
    with_init: bool,
    tol: &Tolerances,
) -> Result<(), NewtonFailure> {
    let nrows = ev.m.n + if with_init { ev.m.init_out.len() } else { 0 };
    let mut f = Vec::with_capacity(nrows);
    let mut f_try = Vec::with_capacity(nrows);
    eval_rows(ev, with_init, &mut f);
    for _ in 0..MAX_NEWTON_ITERATIONS {
        if f.iter().any(|x| !x.is_finite()) {
            return Err(fail("a residual is not finite", &f, &f));
        }
        if f.iter().all(|&x| x == 0.0) {
            return Ok(());
        }
        let x0: Vec<f64> = cols.iter().map(|&c| get(ev, c)).collect();
        let w: Vec<f64> = cols
            .iter()
            .zip(&x0)
            .map(|(&c, &x)| tol.weight(c, x))
            .collect();
        let trip = jacobian(ev, cols, with_init);
        let factor = Factor::new(&trip, nrows, cols.len());
        let Some(delta) = factor.as_ref().and_then(|lu| lu.step(&f, cols.len())) else {
            eval_rows(ev, with_init, &mut f);
            return Err(fail("the Jacobian is singular", &f, &f));
        };
        let factor = factor.expect("a step came from a factorization");
        let norm0 = wrms(&delta, &w);
        if norm0 <= STEP_TOLERANCE {
            // Converged. The last step is taken unless it lands on the far side of a
            // discontinuity (a `sign` of a quantity that is exactly zero) where the point
            // before it was consistent.
            let before = scaled_residuals(&trip, &w, &f);
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k] + delta[k]);
            }
            eval_rows(ev, with_init, &mut f_try);
            let after = scaled_residuals(&trip, &w, &f_try);
            if after.iter().all(|&s| s <= 1.0) {
                polish(ev, cols, with_init, &w, norm0, f_try);
                return Ok(());
            }
            if before.iter().all(|&s| s <= 1.0) {
                for (k, &c) in cols.iter().enumerate() {
                    set(ev, c, x0[k]);
                }
                eval_rows(ev, with_init, &mut f);
                return Ok(());
            }
            return Err(fail(
                "the equations contradict each other: no values satisfy all of them",
                &f_try,
                &after,
            ));
        }
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..MAX_HALVINGS {
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k] + alpha * delta[k]);
            }
            eval_rows(ev, with_init, &mut f_try);
            let norm1 = if f_try.iter().all(|x| x.is_finite()) {
                factor
                    .step(&f_try, cols.len())
                    .map_or(f64::INFINITY, |d| wrms(&d, &w))
            } else {
                f64::INFINITY
            };
            if norm1 <= (1.0 - 1e-4 * alpha) * norm0 {
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k]);
            }
            eval_rows(ev, with_init, &mut f);
            let scaled = scaled_residuals(&trip, &w, &f);
            return Err(fail(
                &format!(
                    "no step reduces the Newton correction (weighted norm {norm0:.3e}, {} is converged)",
                    STEP_TOLERANCE
                ),
                &f,
                &scaled,
            ));
        }
        std::mem::swap(&mut f, &mut f_try);
    }
    Err(fail(
        &format!("Newton's method did not converge in {MAX_NEWTON_ITERATIONS} iterations"),
        &f,
        &f,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_exactly_singular_matrix_is_refused_without_a_panic() {
        // [[1, 1], [1, 1]]: faer's LU meets an exact zero pivot (and panics inside)
        let trip = [(0, 0, 1.0), (0, 1, 1.0), (1, 0, 1.0), (1, 1, 1.0)];
        assert!(Factor::new(&trip, 2, 2).is_none_or(|f| f.step(&[1.0, 2.0], 2).is_none()));
        // a regular one still solves: [[2, 0], [1, 1]] δ = -(2, 3) → δ = (-1, -2)
        let trip = [(0, 0, 2.0), (1, 0, 1.0), (1, 1, 1.0)];
        let d = Factor::new(&trip, 2, 2)
            .unwrap()
            .step(&[2.0, 3.0], 2)
            .unwrap();
        assert!((d[0] + 1.0).abs() < 1e-15 && (d[1] + 2.0).abs() < 1e-15);
    }

    #[test]
    fn the_weighted_norm_follows_ida() {
        let tol = Tolerances::new(1e-6, [1.0, 1e-4].into_iter());
        assert_eq!(tol.atol, vec![1e-6, 1e-10]);
        assert!((tol.weight(Col::Y(1), 0.0) - 1e10).abs() < 1.0);
        assert!((tol.weight(Col::Yp(0), 1.0) - 1.0 / 2e-6).abs() < 1e-3);
        assert!((wrms(&[3.0, 4.0], &[1.0, 1.0]) - 12.5f64.sqrt()).abs() < 1e-15);
    }
}
