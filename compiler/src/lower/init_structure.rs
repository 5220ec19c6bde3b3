//! The structure of the initialization problem: which unknowns the residuals and the initial
//! equations determine at the start, which states still need a start value, and which initial
//! conditions are more than the system can take.
//!
//! Contract: the columns are every IDA unknown `y_i` and the derivative `y'_i` of every
//! differential one; the rows are the residuals, then the initial equations (fixed start values
//! included). A row depends on the columns it reads directly or through the observed
//! variables it reads (transitively through their assignments; both branches of an `if`).
//! [`analyse`] takes a maximum matching of that graph. Initial equations in its over-determined
//! Dulmage–Mendelsohn part are [`InitStructure::surplus`]. If columns stay unmatched, it adds
//! one candidate row `x = start` per state and grows the matching from where it was (augmenting
//! paths never unmatch a matched row): the states whose candidate rows get matched are
//! [`InitStructure::defaulted`], the fewest that make the system structurally square. This is
//! what OpenModelica and Dymola do with missing initial conditions: they use the start values
//! of states that are not fixed, and say which.

use crate::dae::DaeSystem;
use crate::expr::Expr;
use crate::structure::{
    dulmage_mendelsohn, extend_to_maximum, maximum_matching, BipartiteGraph, Matching,
};

/// What [`analyse`] found.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct InitStructure {
    /// Unknown indices (into `dae.unknowns`) of the states that take their start value.
    pub defaulted: Vec<usize>,
    /// Indices into `dae.initial_equations` of the rows of the over-determined part.
    pub surplus: Vec<usize>,
}

/// Columns read by `e`: `y` columns of unknowns, `y'` columns of `der(state)`, and through
/// observed variables the columns of their assignments (`through[v]`).
fn columns(
    e: &Expr,
    y_col: &[Option<usize>],
    yp_col: &[Option<usize>],
    through: &[Option<Vec<usize>>],
    out: &mut Vec<usize>,
) {
    match e {
        Expr::Var(v) => {
            if let Some(c) = y_col.get(*v).copied().flatten() {
                out.push(c);
            } else if let Some(Some(cols)) = through.get(*v) {
                out.extend_from_slice(cols);
            }
        }
        Expr::Der(inner) => {
            if let Expr::Var(v) = **inner {
                if let Some(c) = yp_col.get(v).copied().flatten() {
                    out.push(c);
                }
            }
        }
        _ => e.for_each_child(|c| columns(c, y_col, yp_col, through, out)),
    }
}

/// The structure of the initial system of `dae` (see the module documentation).
pub(crate) fn analyse(dae: &DaeSystem) -> InitStructure {
    let nv = dae.variables.len();
    let mut y_col = vec![None; nv];
    let mut yp_col = vec![None; nv];
    let mut n_cols = 0;
    for u in &dae.unknowns {
        y_col[u.var] = Some(n_cols);
        n_cols += 1;
    }
    for u in dae.unknowns.iter().filter(|u| u.differential) {
        yp_col[u.var] = Some(n_cols);
        n_cols += 1;
    }
    let mut through: Vec<Option<Vec<usize>>> = vec![None; nv];
    for a in &dae.assignments {
        let mut cols = Vec::new();
        columns(&a.expr, &y_col, &yp_col, &through, &mut cols);
        cols.sort_unstable();
        cols.dedup();
        through[a.var] = Some(cols);
    }
    let row = |e: &Expr| {
        let mut cols = Vec::new();
        columns(e, &y_col, &yp_col, &through, &mut cols);
        cols.sort_unstable();
        cols.dedup();
        cols
    };
    let n_res = dae.residuals.len();
    let mut eq_vars: Vec<Vec<usize>> = dae
        .residuals
        .iter()
        .chain(&dae.initial_equations)
        .map(|r| row(&r.expr))
        .collect();
    let graph = BipartiteGraph::from_incidence(n_cols, eq_vars.clone());
    let matching = maximum_matching(&graph, |_, _| true);
    let dm = dulmage_mendelsohn(&graph, &matching);
    let surplus = dm
        .over_eqs
        .iter()
        .filter(|&&e| e >= n_res)
        .map(|&e| e - n_res)
        .collect();
    let mut defaulted = Vec::new();
    if matching.var_to_eq.iter().any(Option::is_none) {
        let states: Vec<usize> = (0..dae.unknowns.len())
            .filter(|&i| dae.unknowns[i].differential)
            .collect();
        let n_rows = eq_vars.len();
        eq_vars.extend(states.iter().map(|&i| vec![i]));
        let augmented = BipartiteGraph::from_incidence(n_cols, eq_vars);
        let mut warm = Matching::new(augmented.n_eqs(), n_cols);
        for (e, v) in matching.eq_to_var.iter().enumerate() {
            if let Some(v) = *v {
                warm.eq_to_var[e] = Some(v);
                warm.var_to_eq[v] = Some(e);
            }
        }
        extend_to_maximum(&augmented, |_, _| true, &mut warm);
        defaulted = states
            .iter()
            .enumerate()
            .filter(|(k, _)| warm.eq_to_var[n_rows + k].is_some())
            .map(|(_, &i)| i)
            .collect();
    }
    InitStructure { defaulted, surplus }
}
