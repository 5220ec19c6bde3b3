//! Pantelides' index reduction on integer index graphs, in the variant of StateSelection.jl.
//!
//! Contract: only highest-order variables (see [`SystemStructure::highest_derivative_vars`])
//! may be matched, and only equations that have not been differentiated are matched. For every
//! such equation without an assignment, an augmenting path is searched; when there is none,
//! every variable and equation visited by the search (coloured) is differentiated through the
//! [`StructuralHooks`], the matching is moved up to the derivatives, and the search is repeated
//! from the derivative of the equation. On success the returned matching pairs every
//! undifferentiated equation with a distinct highest-order variable; nothing else is matched.
//!
//! Before starting, the system is checked for structural nonsingularity with each derivative
//! chain merged into one variable: an equation set that no assignment of chains can satisfy is
//! reported as `OverDetermined` (or `Singular`), since differentiating would never end.
//! Under-determined parts are left to the caller's final balance check.

use super::dm::Subsystem;
use super::errors::StructuralError;
use super::graph::{orders_and_roots, EqIdx, SystemStructure, VarIdx};
use super::hooks::StructuralHooks;
use super::matching::{maximum_matching, Matching, PathSearch};

/// A generous default for `max_iters`: the number of differentiations of one equation.
pub const DEFAULT_MAX_ITERS: usize = 100;

/// Runs Pantelides' algorithm on `s`, differentiating through `hooks`; see the module contract.
/// `max_iters` bounds how often any single equation may be differentiated.
pub fn pantelides(
    s: &mut SystemStructure,
    hooks: &mut impl StructuralHooks,
    max_iters: usize,
) -> Result<Matching, StructuralError> {
    s.validate()?;
    check_merged_chains(s)?;

    let mut matchable = s.highest_derivative_vars();
    let undifferentiated = s.highest_equations();
    let mut m = maximum_matching(&s.graph, |e, v| undifferentiated[e] && matchable[v]);
    let mut search = PathSearch::new(s.n_eqs(), s.n_vars());

    let pending: Vec<EqIdx> = (0..s.n_eqs())
        .filter(|&e| undifferentiated[e] && m.eq_to_var[e].is_none())
        .collect();
    for original in pending {
        let mut eq = original;
        let mut assigned = false;
        for _ in 0..max_iters {
            search.resize(s.n_eqs(), s.n_vars());
            search.clear();
            let matchable_ref = &matchable;
            if search.augment(
                &s.graph.eq_vars,
                eq,
                |v| matchable_ref[v],
                &mut m.eq_to_var,
                &mut m.var_to_eq,
            ) {
                assigned = true;
                break;
            }
            let mut coloured_eqs = search.marked_left.clone();
            let mut coloured_vars = search.marked_right.clone();
            search.clear();
            coloured_eqs.sort_unstable();
            coloured_vars.sort_unstable();

            for &v in &coloured_vars {
                let w = derivative_of(s, hooks, v)?;
                matchable.resize(s.n_vars(), false);
                m.var_to_eq.resize(s.n_vars(), None);
                matchable[v] = false;
                matchable[w] = true;
            }
            for &e in &coloured_eqs {
                let mut vars = differentiate(s, hooks, e)?;
                // Keep the edge the matching moves onto even if the symbolic derivative lost it.
                if let Some(w) = m.eq_to_var[e].and_then(|v| s.var_to_diff[v]) {
                    vars.push(w);
                }
                let d = s.add_equation(vars);
                s.eq_to_diff[e] = Some(d);
                m.eq_to_var.push(None);
            }
            for &v in &coloured_vars {
                let (Some(e), Some(w)) = (m.var_to_eq[v], s.var_to_diff[v]) else {
                    continue;
                };
                let Some(d) = s.eq_to_diff[e] else { continue };
                m.var_to_eq[v] = None;
                m.eq_to_var[e] = None;
                m.var_to_eq[w] = Some(d);
                m.eq_to_var[d] = Some(w);
            }
            match s.eq_to_diff[eq] {
                Some(d) => eq = d,
                None => break,
            }
        }
        if !assigned {
            return Err(StructuralError::IndexTooHigh {
                eq: original,
                max_iters,
            });
        }
    }
    Ok(m)
}

/// Asks the hook for `der(v)` and checks it kept the structure consistent.
fn derivative_of(
    s: &mut SystemStructure,
    hooks: &mut impl StructuralHooks,
    v: VarIdx,
) -> Result<VarIdx, StructuralError> {
    let before = s.n_vars();
    let w = hooks.var_derivative(s, v);
    let consistent = s.var_to_diff.len() == s.n_vars()
        && s.var_to_diff.get(v) == Some(&Some(w))
        && (s.n_vars() == before || (s.n_vars() == before + 1 && w == before));
    if !consistent {
        return Err(StructuralError::InvalidStructure {
            what: "var_derivative hook left var_to_diff and n_vars inconsistent",
            index: v,
        });
    }
    Ok(w)
}

/// Asks the hook for the incidence of `d/dt eq` and checks it respected the contract.
fn differentiate(
    s: &mut SystemStructure,
    hooks: &mut impl StructuralHooks,
    eq: EqIdx,
) -> Result<Vec<VarIdx>, StructuralError> {
    let (n_vars, n_eqs) = (s.n_vars(), s.n_eqs());
    let vars = hooks
        .differentiate_equation(s, eq)
        .map_err(|message| StructuralError::DifferentiationFailed { eq, message })?;
    let broken = if s.n_vars() != n_vars || s.var_to_diff.len() != n_vars {
        Some("the hook created variables; pantelides creates every needed derivative beforehand")
    } else if s.n_eqs() != n_eqs || s.eq_to_diff.len() != n_eqs {
        Some("the hook added equations; pantelides appends the returned incidence itself")
    } else if vars.iter().any(|&v| v >= n_vars) {
        Some("the returned incidence names a variable that does not exist")
    } else {
        None
    };
    match broken {
        Some(message) => Err(StructuralError::DifferentiationFailed {
            eq,
            message: message.to_string(),
        }),
        None => Ok(vars),
    }
}

/// Fails if the undifferentiated equations cannot all be matched to distinct derivative chains.
fn check_merged_chains(s: &SystemStructure) -> Result<(), StructuralError> {
    let (_, root) = orders_and_roots(&s.diff_to_var());
    let mut col_of_root = vec![None; s.n_vars()];
    let mut roots = Vec::new();
    for v in 0..s.n_vars() {
        if root[v] == v {
            col_of_root[v] = Some(roots.len());
            roots.push(v);
        }
    }
    let col_of: Vec<Option<usize>> = (0..s.n_vars()).map(|v| col_of_root[root[v]]).collect();
    let eqs = (0..s.n_eqs())
        .filter(|&e| s.eq_to_diff[e].is_none())
        .collect();
    let sub = Subsystem::new(&s.graph, eqs, &col_of, roots);
    let (_, dm) = sub.analyse();
    if dm.over_eqs.is_empty() {
        return Ok(());
    }
    let err = if dm.under_vars.is_empty() {
        StructuralError::OverDetermined {
            eqs: dm.over_eqs,
            vars: dm.over_vars,
        }
    } else {
        let mut eqs = dm.over_eqs;
        eqs.extend(dm.under_eqs);
        let mut vars = dm.over_vars;
        vars.extend(dm.under_vars);
        StructuralError::Singular { eqs, vars }
    };
    Err(err.remap(&sub.eqs, &sub.vars))
}
