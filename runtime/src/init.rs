//! Nonlinear solves on the residuals: consistent initialization and the algebraic re-solve at
//! events.
//!
//! Contract: [`newton`] adjusts a chosen subset of `y` / `y'` (the [`Col`]umns) so that the
//! residuals — plus, if asked, the initial equations — vanish: Newton with a backtracking line
//! search from the current values, using the analytic rows (`dF/dy` from `cj = 0`, `dF/dy'` as
//! the difference with `cj = 1`), faer's sparse LU when square and sparse QR least squares when
//! there are more equations than unknowns (redundant but consistent start values). On failure it
//! reports the rows with the largest residuals. [`initialize`] runs it with `initial()` true,
//! iterating with the discrete equations until the discrete values are stable.

use std::panic::{catch_unwind, AssertUnwindSafe};

use faer::sparse::linalg::solvers::{SpSolver, SpSolverLstsq};
use faer::sparse::SparseColMat;
use hmcc_compiler::dae::VarRole;

use crate::error::{EquationResidual, SimError, SimErrorKind};
use crate::events::{update_discrete, DiscreteState};
use crate::model::Evaluator;

/// One unknown of a nonlinear solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Col {
    /// `y[i]`.
    Y(usize),
    /// `y'[i]`.
    Yp(usize),
}

/// Why Newton stopped without converging.
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonFailure {
    /// What happened.
    pub reason: String,
    /// (row, residual) with the largest magnitudes, largest first (rows ≥ n are initial equations).
    pub worst: Vec<(usize, f64)>,
}

fn norm(f: &[f64]) -> f64 {
    f.iter().map(|x| x * x).sum::<f64>()
}

fn worst(f: &[f64], k: usize) -> Vec<(usize, f64)> {
    let key = |x: f64| {
        if x.is_finite() {
            x.abs()
        } else {
            f64::INFINITY
        }
    };
    let mut v: Vec<(usize, f64)> = f
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, x)| *x != 0.0)
        .collect();
    v.sort_by(|a, b| key(b.1).total_cmp(&key(a.1)));
    v.truncate(k);
    v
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

/// Triplets of the Jacobian of the rows with respect to `cols`.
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

/// Solves `J δ = -f` (least squares if `J` has more rows than columns).
fn solve(trip: &[(usize, usize, f64)], rows: usize, cols: usize, f: &[f64]) -> Option<Vec<f64>> {
    let mut hit_row = vec![false; rows];
    let mut hit_col = vec![false; cols];
    for &(i, j, _) in trip {
        hit_row[i] = true;
        hit_col[j] = true;
    }
    if hit_col.iter().any(|h| !h) || (rows == cols && hit_row.iter().any(|h| !h)) {
        return None;
    }
    // a structurally rank-deficient matrix is singular; faer's sparse LU is not given one
    // (it overflows an index on such input)
    let mut incidence = vec![Vec::new(); rows];
    for &(i, j, _) in trip {
        incidence[i].push(j);
    }
    for row in &mut incidence {
        row.sort_unstable();
        row.dedup();
    }
    let graph = hmcc_compiler::structure::BipartiteGraph::from_incidence(cols, incidence);
    if hmcc_compiler::structure::maximum_matching(&graph, |_, _| true).len() < cols {
        return None;
    }
    let result = catch_unwind(AssertUnwindSafe(|| {
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(rows, cols, trip).ok()?;
        let mut rhs = faer::Col::<f64>::from_fn(rows, |i| -f[i]);
        if rows == cols {
            let lu = a.sp_lu().ok()?;
            lu.solve_in_place(rhs.as_mut());
        } else {
            let qr = a.sp_qr().ok()?;
            qr.solve_lstsq_in_place(rhs.as_mut());
        }
        let x: Vec<f64> = (0..cols).map(|i| rhs[i]).collect();
        x.iter().all(|v| v.is_finite()).then_some(x)
    }));
    result.ok().flatten()
}

/// Newton with line search on `cols`; `ftol` is the convergence bound on max |row|.
pub fn newton(
    ev: &mut Evaluator,
    cols: &[Col],
    with_init: bool,
    ftol: f64,
) -> Result<(), NewtonFailure> {
    let nrows = ev.m.n + if with_init { ev.m.init_out.len() } else { 0 };
    let mut f = Vec::with_capacity(nrows);
    let mut f_try = Vec::with_capacity(nrows);
    eval_rows(ev, with_init, &mut f);
    for _ in 0..60 {
        let fmax = f.iter().fold(0.0f64, |m, x| {
            if x.is_nan() {
                f64::INFINITY
            } else {
                m.max(x.abs())
            }
        });
        if fmax <= ftol {
            return Ok(());
        }
        if !fmax.is_finite() {
            return Err(NewtonFailure {
                reason: "a residual is not finite".into(),
                worst: worst(&f, 5),
            });
        }
        let trip = jacobian(ev, cols, with_init);
        let Some(delta) = solve(&trip, nrows, cols.len(), &f) else {
            return Err(NewtonFailure {
                reason: "the Jacobian is singular".into(),
                worst: worst(&f, 5),
            });
        };
        let x0: Vec<f64> = cols.iter().map(|&c| get(ev, c)).collect();
        let n0 = norm(&f);
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k] + alpha * delta[k]);
            }
            eval_rows(ev, with_init, &mut f_try);
            let n1 = norm(&f_try);
            if n1.is_finite() && n1 <= (1.0 - 1e-4 * alpha) * n0 {
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        let step = delta.iter().zip(&x0).fold(0.0f64, |m, (d, x)| {
            m.max((alpha * d).abs() / (1.0 + x.abs()))
        });
        if !accepted {
            // Least squares minimum of an inconsistent system, or a stalled line search.
            for (k, &c) in cols.iter().enumerate() {
                set(ev, c, x0[k]);
            }
            eval_rows(ev, with_init, &mut f);
            return Err(NewtonFailure {
                reason: "no step reduces the residuals".into(),
                worst: worst(&f, 5),
            });
        }
        std::mem::swap(&mut f, &mut f_try);
        if step < 1e-15 {
            break;
        }
    }
    let fmax = f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if fmax <= ftol.max(1e-8) {
        Ok(())
    } else {
        Err(NewtonFailure {
            reason: "Newton's method did not converge".into(),
            worst: worst(&f, 5),
        })
    }
}

/// Turns Newton's worst rows into equation residuals.
pub fn named(ev: &Evaluator, worst: &[(usize, f64)]) -> Vec<EquationResidual> {
    let m = ev.m;
    worst
        .iter()
        .map(|&(i, value)| {
            let info = if i < m.n {
                &m.residual_info[i]
            } else {
                &m.initial_info[i - m.n]
            };
            EquationResidual {
                text: info.text.clone(),
                loc: info.loc,
                value,
            }
        })
        .collect()
}

/// Convergence bound of the nonlinear solves.
pub const FTOL: f64 = 1e-10;

/// Finds consistent `y`, `y'` and discrete values at `t0`.
pub fn initialize(ev: &mut Evaluator, ds: &mut DiscreteState, t0: f64) -> Result<(), SimError> {
    let m = ev.m;
    let mut cols: Vec<Col> = (0..m.n).map(Col::Y).collect();
    cols.extend((0..m.n).filter(|&i| m.differential[i]).map(Col::Yp));
    let n_eq = m.n + m.init_out.len();
    if n_eq < cols.len() {
        let mentioned: Vec<usize> = m
            .dae
            .initial_equations
            .iter()
            .flat_map(|r| r.expr.vars())
            .collect();
        let missing: Vec<String> = m
            .dae
            .unknowns
            .iter()
            .filter(|u| u.differential && !mentioned.contains(&u.var))
            .map(|u| m.dae.variables[u.var].name.clone())
            .collect();
        return Err(SimError::new(
            SimErrorKind::Initialization,
            format!(
                "the initial system has {n_eq} equations for {} unknowns; no initial equation or fixed start value for: {}",
                cols.len(),
                if missing.is_empty() { "(undetermined)".to_string() } else { missing.join(", ") }
            ),
        )
        .at(t0));
    }
    let y: Vec<f64> = ev.y().to_vec();
    let yp = vec![0.0; m.n];
    ev.load(t0, &y, &yp);
    ds.start(ev);
    ev.set_initial(true);
    ev.set_event(true);
    let mut result = Ok(());
    for _ in 0..100 {
        if let Err(fail) = newton(ev, &cols, true, FTOL) {
            let mut e = SimError::new(
                SimErrorKind::Initialization,
                format!("initialization failed: {}", fail.reason),
            )
            .at(t0);
            e.equations = named(ev, &fail.worst);
            result = Err(e);
            break;
        }
        match update_discrete(ev, ds, &[]) {
            Ok(changed) if changed.is_empty() => break,
            Ok(_) => ds.commit_pre(ev),
            Err(e) => {
                result = Err(e.at(t0));
                break;
            }
        }
    }
    ev.set_initial(false);
    ev.set_event(false);
    result?;
    ds.commit_all(ev);
    // Algebraic unknowns carry no derivative.
    for i in 0..m.n {
        if !m.differential[i] || m.dae.variables[m.dae.unknowns[i].var].role == VarRole::Algebraic {
            ev.regs[m.yp0 + i] = 0.0;
        }
    }
    Ok(())
}
