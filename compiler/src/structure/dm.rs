//! Dulmage–Mendelsohn coarse decomposition and the balance check built on it.
//!
//! Contract: given a *maximum* matching of the graph (as from
//! [`maximum_matching`](super::matching::maximum_matching) with every incidence allowed), the
//! decomposition is unique and does not depend on which maximum matching was used:
//! - the over-determined part is everything reachable by alternating paths from unmatched
//!   equations (equation → any of its variables → that variable's equation);
//! - the under-determined part is everything reachable from unmatched variables
//!   (variable → any equation containing it → that equation's variable);
//! - the square part is the rest and is perfectly matched.
//!
//! A variable that occurs in no equation is unmatched and therefore under-determined.

use super::errors::StructuralError;
use super::graph::{BipartiteGraph, EqIdx, Neighbours, VarIdx};
use super::matching::{extend_to_maximum, maximum_matching, Matching};

/// The three parts of the coarse Dulmage–Mendelsohn decomposition, each list sorted.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DmDecomposition {
    /// Equations of the over-determined part (all unmatched equations and those reachable).
    pub over_eqs: Vec<EqIdx>,
    /// Variables of the over-determined part (all matched, fewer than `over_eqs`).
    pub over_vars: Vec<VarIdx>,
    /// Equations of the under-determined part (all matched, fewer than `under_vars`).
    pub under_eqs: Vec<EqIdx>,
    /// Variables of the under-determined part (all unmatched variables and those reachable).
    pub under_vars: Vec<VarIdx>,
    /// Equations of the well-determined part.
    pub square_eqs: Vec<EqIdx>,
    /// Variables of the well-determined part.
    pub square_vars: Vec<VarIdx>,
}

/// The Dulmage–Mendelsohn coarse decomposition of `graph` under the maximum matching
/// `matching`. Requires a valid graph and a matching of the right sizes.
pub fn dulmage_mendelsohn(graph: &BipartiteGraph, matching: &Matching) -> DmDecomposition {
    let n_eqs = graph.n_eqs();
    let n_vars = graph.n_vars;
    let mut eq_seen = vec![false; n_eqs];
    let mut var_seen = vec![false; n_vars];
    let mut dm = DmDecomposition::default();

    // Over-determined: alternate from unmatched equations.
    let mut stack: Vec<EqIdx> = matching.unmatched_eqs();
    for &e in &stack {
        eq_seen[e] = true;
    }
    while let Some(e) = stack.pop() {
        dm.over_eqs.push(e);
        for &v in &graph.eq_vars[e] {
            if std::mem::replace(&mut var_seen[v], true) {
                continue;
            }
            dm.over_vars.push(v);
            if let Some(f) = matching.var_to_eq[v] {
                if !std::mem::replace(&mut eq_seen[f], true) {
                    stack.push(f);
                }
            }
        }
    }

    // Under-determined: alternate from unmatched variables.
    let var_eqs = graph.var_adjacency();
    let mut stack: Vec<VarIdx> = matching.unmatched_vars();
    for &v in &stack {
        var_seen[v] = true;
    }
    while let Some(v) = stack.pop() {
        dm.under_vars.push(v);
        for &e in var_eqs.of(v) {
            if std::mem::replace(&mut eq_seen[e], true) {
                continue;
            }
            dm.under_eqs.push(e);
            if let Some(u) = matching.eq_to_var[e] {
                if !std::mem::replace(&mut var_seen[u], true) {
                    stack.push(u);
                }
            }
        }
    }

    dm.square_eqs = (0..n_eqs).filter(|&e| !eq_seen[e]).collect();
    dm.square_vars = (0..n_vars).filter(|&v| !var_seen[v]).collect();
    for list in [
        &mut dm.over_eqs,
        &mut dm.over_vars,
        &mut dm.under_eqs,
        &mut dm.under_vars,
    ] {
        list.sort_unstable();
    }
    dm
}

/// Classifies a system that is not well-determined, using the decomposition under `matching`
/// (any valid matching of `graph`; it is first grown to a maximum one, which costs one
/// Hopcroft–Karp phase when it already is maximum):
/// only an over-determined part → [`StructuralError::OverDetermined`] with that part; only an
/// under-determined part → [`StructuralError::UnderDetermined`] with that part; both →
/// [`StructuralError::Singular`] with their union. `Ok(())` means the matching is perfect.
pub fn check_balance(graph: &BipartiteGraph, matching: &Matching) -> Result<(), StructuralError> {
    graph.validate()?;
    matching.validate(graph)?;
    let mut maximum = matching.clone();
    extend_to_maximum(graph, |_, _| true, &mut maximum);
    classify(dulmage_mendelsohn(graph, &maximum))
}

/// The error (if any) that a decomposition stands for; see [`check_balance`].
fn classify(dm: DmDecomposition) -> Result<(), StructuralError> {
    let over = !dm.over_eqs.is_empty() || !dm.over_vars.is_empty();
    let under = !dm.under_eqs.is_empty() || !dm.under_vars.is_empty();
    match (over, under) {
        (false, false) => Ok(()),
        (true, false) => Err(StructuralError::OverDetermined {
            eqs: dm.over_eqs,
            vars: dm.over_vars,
        }),
        (false, true) => Err(StructuralError::UnderDetermined {
            eqs: dm.under_eqs,
            vars: dm.under_vars,
        }),
        (true, true) => Err(StructuralError::Singular {
            eqs: merged(dm.over_eqs, dm.under_eqs),
            vars: merged(dm.over_vars, dm.under_vars),
        }),
    }
}

/// Sorted union of two disjoint sorted lists.
fn merged(mut a: Vec<usize>, b: Vec<usize>) -> Vec<usize> {
    a.extend(b);
    a.sort_unstable();
    a
}

/// A subsystem of a larger graph, renumbered densely: rows `eqs` (global equation indices) and
/// columns `vars` (global variable indices). Incidences to variables outside `vars` are dropped.
pub(crate) struct Subsystem {
    /// The compact graph.
    pub(crate) graph: BipartiteGraph,
    /// Global index of each compact equation.
    pub(crate) eqs: Vec<EqIdx>,
    /// Global index of each compact variable.
    pub(crate) vars: Vec<VarIdx>,
}

impl Subsystem {
    /// Builds the subsystem; `col_of[v]` is the compact column of global variable `v`, if any,
    /// and `vars[c]` the global variable reported for column `c`.
    pub(crate) fn new(
        graph: &BipartiteGraph,
        eqs: Vec<EqIdx>,
        col_of: &[Option<usize>],
        vars: Vec<VarIdx>,
    ) -> Self {
        let eq_vars = eqs
            .iter()
            .map(|&e| graph.eq_vars[e].iter().filter_map(|&v| col_of[v]).collect())
            .collect();
        Self {
            graph: BipartiteGraph::from_incidence(vars.len(), eq_vars),
            eqs,
            vars,
        }
    }

    /// Maximum matching of the subsystem and its decomposition, both in compact indices.
    pub(crate) fn analyse(&self) -> (Matching, DmDecomposition) {
        let m = maximum_matching(&self.graph, |_, _| true);
        let dm = dulmage_mendelsohn(&self.graph, &m);
        (m, dm)
    }

    /// [`check_balance`] for the subsystem, reported in global indices; returns the compact
    /// matching when well-determined.
    pub(crate) fn check(&self) -> Result<Matching, StructuralError> {
        let (m, dm) = self.analyse();
        classify(dm).map_err(|e| e.remap(&self.eqs, &self.vars))?;
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decomposition_is_a_partition() {
        // e0: {x0}, e1: {x0}  (over); e2: {x1, x2} (under); e3: {x3} (square).
        let g = BipartiteGraph::from_incidence(4, vec![vec![0], vec![0], vec![1, 2], vec![3]]);
        let m = maximum_matching(&g, |_, _| true);
        let dm = dulmage_mendelsohn(&g, &m);
        assert_eq!(dm.over_eqs, vec![0, 1]);
        assert_eq!(dm.over_vars, vec![0]);
        assert_eq!(dm.under_eqs, vec![2]);
        assert_eq!(dm.under_vars, vec![1, 2]);
        assert_eq!(dm.square_eqs, vec![3]);
        assert_eq!(dm.square_vars, vec![3]);
    }
}
