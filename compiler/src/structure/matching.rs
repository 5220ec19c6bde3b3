//! Bipartite matchings between equations and variables.
//!
//! Contract: a [`Matching`] is symmetric (`eq_to_var[e] == Some(v)` exactly when
//! `var_to_eq[v] == Some(e)`) and only pairs an equation with a variable it contains.
//! [`maximum_matching`] is Hopcroft–Karp with explicit stacks, `O(E √V)`, no recursion.
//! The crate-internal `extend_to_maximum` runs the same from a warm start (Pantelides' rounds).
//! The crate-internal [`PathSearch`] grows one augmenting path at a time from a given node (the
//! dummy-derivative rank test, and textbook Pantelides in the tests); it records which nodes it
//! visited, so clearing costs only what was touched.

use super::errors::StructuralError;
use super::graph::{Adjacency, BipartiteGraph, EqIdx, Neighbours, VarIdx};
use std::collections::VecDeque;

/// A matching of equations to variables.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Matching {
    /// The variable matched to each equation.
    pub eq_to_var: Vec<Option<VarIdx>>,
    /// The equation matched to each variable.
    pub var_to_eq: Vec<Option<EqIdx>>,
}

impl Matching {
    /// The empty matching for `n_eqs` equations and `n_vars` variables.
    pub fn new(n_eqs: usize, n_vars: usize) -> Self {
        Self {
            eq_to_var: vec![None; n_eqs],
            var_to_eq: vec![None; n_vars],
        }
    }

    /// Number of matched pairs.
    pub fn len(&self) -> usize {
        self.eq_to_var.iter().filter(|m| m.is_some()).count()
    }

    /// True if nothing is matched.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True if every equation and every variable is matched.
    pub fn is_perfect(&self) -> bool {
        self.eq_to_var.iter().all(Option::is_some) && self.var_to_eq.iter().all(Option::is_some)
    }

    /// Equations without a variable, in increasing order.
    pub fn unmatched_eqs(&self) -> Vec<EqIdx> {
        (0..self.eq_to_var.len())
            .filter(|&e| self.eq_to_var[e].is_none())
            .collect()
    }

    /// Variables without an equation, in increasing order.
    pub fn unmatched_vars(&self) -> Vec<VarIdx> {
        (0..self.var_to_eq.len())
            .filter(|&v| self.var_to_eq[v].is_none())
            .collect()
    }

    /// Checks sizes against `graph`, symmetry, and that matched pairs are incidences.
    pub fn validate(&self, graph: &BipartiteGraph) -> Result<(), StructuralError> {
        if self.eq_to_var.len() != graph.n_eqs() || self.var_to_eq.len() != graph.n_vars {
            return Err(StructuralError::InvalidStructure {
                what: "matching size differs from the graph",
                index: self.eq_to_var.len(),
            });
        }
        for (e, m) in self.eq_to_var.iter().enumerate() {
            if let Some(v) = *m {
                if v >= graph.n_vars
                    || self.var_to_eq[v] != Some(e)
                    || !graph.eq_vars[e].contains(&v)
                {
                    return Err(StructuralError::InvalidStructure {
                        what: "matched pair is asymmetric or not an incidence",
                        index: e,
                    });
                }
            }
        }
        for (v, m) in self.var_to_eq.iter().enumerate() {
            if let Some(e) = *m {
                if e >= graph.n_eqs() || self.eq_to_var[e] != Some(v) {
                    return Err(StructuralError::InvalidStructure {
                        what: "matching is asymmetric",
                        index: v,
                    });
                }
            }
        }
        Ok(())
    }
}

/// A maximum matching of `graph` using only the incidences `(eq, var)` for which `allowed`
/// holds (Hopcroft–Karp, iterative). Ties are broken deterministically by index order.
/// Requires a valid graph (see [`BipartiteGraph::validate`]).
pub fn maximum_matching(
    graph: &BipartiteGraph,
    allowed: impl Fn(EqIdx, VarIdx) -> bool,
) -> Matching {
    let mut m = Matching::new(graph.n_eqs(), graph.n_vars);
    extend_to_maximum(graph, allowed, &mut m);
    m
}

/// Grows `m` into a maximum matching of the allowed incidences of `graph` (Hopcroft–Karp from
/// a warm start); augmenting never unmatches a matched equation or variable. Every pair
/// already in `m` must be an allowed incidence, and `m` must have the graph's sizes.
pub(crate) fn extend_to_maximum(
    graph: &BipartiteGraph,
    allowed: impl Fn(EqIdx, VarIdx) -> bool,
    m: &mut Matching,
) {
    let n_eqs = graph.n_eqs();
    // the allowed incidences of each equation, in graph order
    let allowed = &allowed;
    let adj = Adjacency::from_lists(
        graph
            .eq_vars
            .iter()
            .enumerate()
            .map(|(e, vars)| vars.iter().copied().filter(move |&v| allowed(e, v))),
    );

    // Cheap start: match each free equation to its first free variable.
    for e in 0..n_eqs {
        if m.eq_to_var[e].is_some() {
            continue;
        }
        let vars = adj.of(e);
        if let Some(&v) = vars.iter().find(|&&v| m.var_to_eq[v].is_none()) {
            m.eq_to_var[e] = Some(v);
            m.var_to_eq[v] = Some(e);
        }
    }

    const UNREACHED: usize = usize::MAX;
    let mut dist = vec![UNREACHED; n_eqs];
    let mut queue = VecDeque::new();
    let mut next_edge = vec![0usize; n_eqs];
    let mut stack: Vec<EqIdx> = Vec::new();
    loop {
        // Breadth-first layering from all free equations.
        queue.clear();
        for (e, d) in dist.iter_mut().enumerate() {
            if m.eq_to_var[e].is_none() {
                *d = 0;
                queue.push_back(e);
            } else {
                *d = UNREACHED;
            }
        }
        // Layer of the shortest augmenting paths; deeper layers are not needed this phase.
        let mut free_layer = UNREACHED;
        while let Some(e) = queue.pop_front() {
            if dist[e] > free_layer {
                break;
            }
            for &v in adj.of(e) {
                match m.var_to_eq[v] {
                    None => free_layer = free_layer.min(dist[e]),
                    Some(f) if dist[f] == UNREACHED => {
                        dist[f] = dist[e] + 1;
                        queue.push_back(f);
                    }
                    Some(_) => {}
                }
            }
        }
        if free_layer == UNREACHED {
            return;
        }

        // Depth-first search for vertex-disjoint shortest augmenting paths.
        next_edge.iter_mut().for_each(|p| *p = 0);
        for root in 0..n_eqs {
            if m.eq_to_var[root].is_some() || dist[root] != 0 {
                continue;
            }
            stack.clear();
            stack.push(root);
            while let Some(&e) = stack.last() {
                let Some(&v) = adj.of(e).get(next_edge[e]) else {
                    // Dead end: never enter `e` again in this phase.
                    dist[e] = UNREACHED;
                    stack.pop();
                    continue;
                };
                next_edge[e] += 1;
                match m.var_to_eq[v] {
                    None => {
                        // Flip the path: each equation on the stack takes the variable it
                        // left through (the edge just before its `next_edge`).
                        for &f in stack.iter() {
                            let w = adj.of(f)[next_edge[f] - 1];
                            m.eq_to_var[f] = Some(w);
                            m.var_to_eq[w] = Some(f);
                        }
                        for &f in stack.iter() {
                            dist[f] = UNREACHED;
                        }
                        break;
                    }
                    Some(f) if dist[f] != UNREACHED && dist[f] == dist[e] + 1 => stack.push(f),
                    Some(_) => {}
                }
            }
        }
    }
}

/// One augmenting-path search at a time on a bipartite graph given as left-to-right adjacency
/// (`adj[l]` lists the right nodes of left node `l`).
///
/// [`PathSearch::augment`] starts from one left node, marks (colours) every left and right node
/// it visits, and on success flips the path in the matching. After a failed search the marked
/// nodes are exactly those reachable by alternating paths from the start, which is the
/// colouring Pantelides' algorithm differentiates. [`PathSearch::clear`] unmarks in time
/// proportional to the number of marked nodes.
#[derive(Debug, Default)]
pub(crate) struct PathSearch {
    left_marked: Vec<bool>,
    right_marked: Vec<bool>,
    /// Left nodes marked since the last clear, in visiting order.
    pub(crate) marked_left: Vec<usize>,
    /// Right nodes marked since the last clear, in visiting order.
    pub(crate) marked_right: Vec<usize>,
    /// (left node, next adjacency position) of the current path.
    stack: Vec<(usize, usize)>,
    /// `via[i]` is the right node leading from `stack[i]` to `stack[i + 1]`.
    via: Vec<usize>,
}

impl PathSearch {
    /// Scratch space for `n_left` left and `n_right` right nodes.
    pub(crate) fn new(n_left: usize, n_right: usize) -> Self {
        Self {
            left_marked: vec![false; n_left],
            right_marked: vec![false; n_right],
            ..Self::default()
        }
    }

    /// Unmarks everything marked since the last clear.
    pub(crate) fn clear(&mut self) {
        for &l in &self.marked_left {
            self.left_marked[l] = false;
        }
        for &r in &self.marked_right {
            self.right_marked[r] = false;
        }
        self.marked_left.clear();
        self.marked_right.clear();
    }

    fn mark_left(&mut self, l: usize) {
        self.left_marked[l] = true;
        self.marked_left.push(l);
    }

    /// Searches an augmenting path from the unmatched left node `start` through right nodes for
    /// which `allowed` holds; on success updates `l2r`/`r2l` and returns true. A right node
    /// adjacent to a marked left node is tried for a free match before any deeper search.
    pub(crate) fn augment(
        &mut self,
        adj: &impl Neighbours,
        start: usize,
        allowed: impl Fn(usize) -> bool,
        l2r: &mut [Option<usize>],
        r2l: &mut [Option<usize>],
    ) -> bool {
        self.stack.clear();
        self.via.clear();
        if self.left_marked[start] {
            return false;
        }
        self.mark_left(start);
        self.stack.push((start, 0));
        while let Some(&(l, pos)) = self.stack.last() {
            if pos == 0 {
                if let Some(&r) = adj.of(l).iter().find(|&&r| allowed(r) && r2l[r].is_none()) {
                    self.flip(r, l2r, r2l);
                    return true;
                }
            }
            let next = adj.of(l)[pos..]
                .iter()
                .position(|&r| allowed(r) && !self.right_marked[r]);
            let Some(offset) = next else {
                self.stack.pop();
                self.via.pop();
                continue;
            };
            let r = adj.of(l)[pos + offset];
            if let Some(top) = self.stack.last_mut() {
                top.1 = pos + offset + 1;
            }
            self.right_marked[r] = true;
            self.marked_right.push(r);
            match r2l[r] {
                None => {
                    self.flip(r, l2r, r2l);
                    return true;
                }
                Some(owner) if !self.left_marked[owner] => {
                    self.mark_left(owner);
                    self.via.push(r);
                    self.stack.push((owner, 0));
                }
                Some(_) => {}
            }
        }
        false
    }

    /// Flips the current path, ending at the free right node `last`.
    fn flip(&mut self, last: usize, l2r: &mut [Option<usize>], r2l: &mut [Option<usize>]) {
        let mut right = last;
        for i in (0..self.stack.len()).rev() {
            let l = self.stack[i].0;
            l2r[l] = Some(right);
            r2l[right] = Some(l);
            if i > 0 {
                right = self.via[i - 1];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Size of a maximum matching by brute force over variable permutations (tiny graphs).
    fn brute_force_size(g: &BipartiteGraph) -> usize {
        fn go(g: &BipartiteGraph, e: usize, used: &mut Vec<bool>) -> usize {
            if e == g.n_eqs() {
                return 0;
            }
            let mut best = go(g, e + 1, used);
            for &v in &g.eq_vars[e] {
                if !used[v] {
                    used[v] = true;
                    best = best.max(1 + go(g, e + 1, used));
                    used[v] = false;
                }
            }
            best
        }
        go(g, 0, &mut vec![false; g.n_vars])
    }

    #[test]
    fn hopcroft_karp_is_maximum_on_small_graphs() {
        // A deterministic pseudo-random family of small graphs.
        let mut seed = 12345u64;
        let mut rand = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as usize
        };
        for _ in 0..300 {
            let n_eqs = 1 + rand() % 6;
            let n_vars = 1 + rand() % 6;
            let eq_vars = (0..n_eqs)
                .map(|_| (0..n_vars).filter(|_| rand() % 3 == 0).collect())
                .collect();
            let g = BipartiteGraph::from_incidence(n_vars, eq_vars);
            let m = maximum_matching(&g, |_, _| true);
            assert_eq!(m.validate(&g), Ok(()));
            assert_eq!(m.len(), brute_force_size(&g), "graph {:?}", g.eq_vars);
        }
    }

    #[test]
    fn allowed_filter_is_respected() {
        let g = BipartiteGraph::from_incidence(2, vec![vec![0, 1], vec![0]]);
        let m = maximum_matching(&g, |_, v| v != 0);
        assert_eq!(m.eq_to_var, vec![Some(1), None]);
        let m = maximum_matching(&g, |_, _| true);
        assert!(m.is_perfect());
        assert_eq!(m.eq_to_var, vec![Some(1), Some(0)]);
    }

    #[test]
    fn path_search_colours_reachable_nodes_on_failure() {
        // Left 0 and 1 both only reach right 0.
        let adj = vec![vec![0], vec![0]];
        let mut l2r = vec![None; 2];
        let mut r2l = vec![None; 1];
        let mut search = PathSearch::new(2, 1);
        assert!(search.augment(&adj, 0, |_| true, &mut l2r, &mut r2l));
        search.clear();
        assert!(!search.augment(&adj, 1, |_| true, &mut l2r, &mut r2l));
        let mut left = search.marked_left.clone();
        left.sort_unstable();
        assert_eq!(left, vec![0, 1]);
        assert_eq!(search.marked_right, vec![0]);
        assert_eq!(l2r, vec![Some(0), None]);
    }
}
