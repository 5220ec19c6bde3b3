//! Block lower triangular (BLT) ordering of a matched system.
//!
//! Contract: every matched equation lands in exactly one block; its block comes after the
//! blocks of all matched variables it uses (other than its own), so evaluating the blocks in
//! order computes each variable before it is used. Unmatched equations are left out and
//! unmatched variables count as known inputs (states, lower derivatives, parameters), which is
//! what the highest-order system of Pantelides and the final index-1 system need. Within a
//! block, equations are in increasing index order and `vars[i]` is matched to `eqs[i]`.
//!
//! The strongly connected components come from petgraph's `kosaraju_scc`, which is iterative.
//! (petgraph 0.6's `tarjan_scc` recurses once per DFS level, which overflows the stack on long
//! chains of 100k equations.) Both return components sinks-first; the graph built here points
//! from an equation to the equations it depends on, so sinks-first is dependencies-first.

use super::graph::{BipartiteGraph, EqIdx, VarIdx};
use super::matching::Matching;
use petgraph::algo::kosaraju_scc;
use petgraph::graph::{DiGraph, NodeIndex};

/// One block of the BLT ordering.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BltBlock {
    /// One equation solved for one variable.
    Scalar {
        /// The equation.
        eq: EqIdx,
        /// The variable it is solved for.
        var: VarIdx,
    },
    /// Equations that must be solved together for as many variables.
    AlgebraicLoop {
        /// The equations, increasing.
        eqs: Vec<EqIdx>,
        /// `vars[i]` is the variable matched to `eqs[i]`.
        vars: Vec<VarIdx>,
    },
}

impl BltBlock {
    /// The equations of the block.
    pub fn eqs(&self) -> Vec<EqIdx> {
        self.eq_slice().to_vec()
    }

    /// The variables of the block, in the order of [`BltBlock::eqs`].
    pub fn vars(&self) -> Vec<VarIdx> {
        self.var_slice().to_vec()
    }

    /// The equations of the block, borrowed.
    pub fn eq_slice(&self) -> &[EqIdx] {
        match self {
            Self::Scalar { eq, .. } => std::slice::from_ref(eq),
            Self::AlgebraicLoop { eqs, .. } => eqs,
        }
    }

    /// The variables of the block, borrowed, in the order of [`BltBlock::eq_slice`].
    pub fn var_slice(&self) -> &[VarIdx] {
        match self {
            Self::Scalar { var, .. } => std::slice::from_ref(var),
            Self::AlgebraicLoop { vars, .. } => vars,
        }
    }
}

/// The BLT blocks of the matched part of `graph`, in evaluation order (dependencies first).
/// Requires a valid graph and a matching of the right sizes for it.
pub fn blt(graph: &BipartiteGraph, matching: &Matching) -> Vec<BltBlock> {
    let matched: Vec<EqIdx> = (0..graph.n_eqs())
        .filter(|&e| matching.eq_to_var[e].is_some())
        .collect();
    let mut node_of = vec![None; graph.n_eqs()];
    let mut dag: DiGraph<EqIdx, ()> = DiGraph::with_capacity(matched.len(), graph.n_edges());
    for &e in &matched {
        node_of[e] = Some(dag.add_node(e));
    }
    for &e in &matched {
        let (Some(from), Some(own)) = (node_of[e], matching.eq_to_var[e]) else {
            continue;
        };
        let uses = graph.eq_vars[e].iter().filter(|&&v| v != own);
        for to in uses.filter_map(|&v| matching.var_to_eq[v].and_then(|f| node_of[f])) {
            dag.add_edge(from, to, ());
        }
    }
    kosaraju_scc(&dag)
        .into_iter()
        .map(|component| block(&dag, component, matching))
        .collect()
}

/// Turns one strongly connected component into a block.
fn block(dag: &DiGraph<EqIdx, ()>, component: Vec<NodeIndex>, matching: &Matching) -> BltBlock {
    let mut eqs: Vec<EqIdx> = component.into_iter().map(|n| dag[n]).collect();
    eqs.sort_unstable();
    let vars: Vec<VarIdx> = eqs.iter().filter_map(|&e| matching.eq_to_var[e]).collect();
    if let ([eq], [var]) = (eqs.as_slice(), vars.as_slice()) {
        return BltBlock::Scalar { eq: *eq, var: *var };
    }
    BltBlock::AlgebraicLoop { eqs, vars }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::structure::matching::maximum_matching;

    #[test]
    fn chain_is_ordered_dependencies_first() {
        // e2: {x2}, e0: {x0, x1}, e1: {x1, x2}  =>  x2, then x1, then x0.
        let g = BipartiteGraph::from_incidence(3, vec![vec![0, 1], vec![1, 2], vec![2]]);
        let m = maximum_matching(&g, |_, _| true);
        let order: Vec<_> = blt(&g, &m).iter().flat_map(BltBlock::eqs).collect();
        assert_eq!(order, vec![2, 1, 0]);
    }
}
