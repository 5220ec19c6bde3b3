//! Integer index graphs: the bipartite equation–variable incidence and the differentiation
//! relations of a DAE.
//!
//! Contract: equations and variables are dense indices `0..n_eqs` and `0..n_vars`. Every entry of
//! `eq_vars` is `< n_vars`, `var_to_diff` has one entry per variable and `eq_to_diff` one per
//! equation. The differentiation maps are chains: each variable (equation) is the derivative of at
//! most one other, and no chain loops back on itself. [`SystemStructure::validate`] checks all of
//! this; the algorithms that return `Result` call it, the others document it as a precondition.

use super::errors::StructuralError;

/// Index of an equation.
pub type EqIdx = usize;
/// Index of a variable.
pub type VarIdx = usize;

/// Bipartite incidence: for each equation the variables it contains.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BipartiteGraph {
    /// Number of variables (columns); variables need not appear in any equation.
    pub n_vars: usize,
    /// For each equation, the variables it contains (sorted, without repeats when built through
    /// the constructors of this type).
    pub eq_vars: Vec<Vec<VarIdx>>,
}

/// Neighbour lists of the nodes of one side of a bipartite graph.
pub(crate) trait Neighbours {
    /// The neighbours of `node`.
    fn of(&self, node: usize) -> &[usize];
}

impl Neighbours for Vec<Vec<usize>> {
    fn of(&self, node: usize) -> &[usize] {
        &self[node]
    }
}

/// Neighbour lists kept in one vector: node `i`'s are `items[start[i]..start[i + 1]]`.
#[derive(Debug, Clone, Default)]
pub(crate) struct Adjacency {
    start: Vec<usize>,
    items: Vec<usize>,
}

impl Adjacency {
    /// The lists in order, one per node.
    pub(crate) fn from_lists<L: IntoIterator<Item = usize>>(
        lists: impl Iterator<Item = L>,
    ) -> Self {
        let mut adjacency = Adjacency {
            start: vec![0],
            items: vec![],
        };
        for list in lists {
            adjacency.items.extend(list);
            adjacency.start.push(adjacency.items.len());
        }
        adjacency
    }
}

impl Neighbours for Adjacency {
    fn of(&self, node: usize) -> &[usize] {
        &self.items[self.start[node]..self.start[node + 1]]
    }
}

impl BipartiteGraph {
    /// An empty graph with `n_vars` variables and no equations.
    pub fn new(n_vars: usize) -> Self {
        Self {
            n_vars,
            eq_vars: Vec::new(),
        }
    }

    /// A graph from incidence lists; each list is sorted and repeats are removed.
    pub fn from_incidence(n_vars: usize, eq_vars: Vec<Vec<VarIdx>>) -> Self {
        let eq_vars = eq_vars.into_iter().map(normalized).collect();
        Self { n_vars, eq_vars }
    }

    /// Number of equations.
    pub fn n_eqs(&self) -> usize {
        self.eq_vars.len()
    }

    /// Number of (equation, variable) incidences.
    pub fn n_edges(&self) -> usize {
        self.eq_vars.iter().map(Vec::len).sum()
    }

    /// Appends an equation with the given variables (sorted, repeats removed); returns its index.
    pub fn add_equation(&mut self, vars: Vec<VarIdx>) -> EqIdx {
        self.eq_vars.push(normalized(vars));
        self.eq_vars.len() - 1
    }

    /// Appends a variable that appears in no equation yet; returns its index.
    pub fn add_variable(&mut self) -> VarIdx {
        self.n_vars += 1;
        self.n_vars - 1
    }

    /// The transpose: for each variable the equations containing it, in increasing order.
    pub fn var_eqs(&self) -> Vec<Vec<EqIdx>> {
        let adjacency = self.var_adjacency();
        (0..self.n_vars).map(|v| adjacency.of(v).to_vec()).collect()
    }

    /// The equations of each variable, as [`BipartiteGraph::var_eqs`] but in one allocation.
    pub(crate) fn var_adjacency(&self) -> Adjacency {
        let mut start = vec![0usize; self.n_vars + 1];
        for vars in &self.eq_vars {
            for &v in vars {
                start[v + 1] += 1;
            }
        }
        for v in 0..self.n_vars {
            start[v + 1] += start[v];
        }
        let mut next = start.clone();
        let mut items = vec![0; start[self.n_vars]];
        for (e, vars) in self.eq_vars.iter().enumerate() {
            for &v in vars {
                items[next[v]] = e;
                next[v] += 1;
            }
        }
        Adjacency { start, items }
    }

    /// For each variable, whether it appears in at least one equation.
    pub fn var_appears(&self) -> Vec<bool> {
        let mut appears = vec![false; self.n_vars];
        for vars in &self.eq_vars {
            for &v in vars {
                appears[v] = true;
            }
        }
        appears
    }

    /// Checks that every incidence names an existing variable.
    pub fn validate(&self) -> Result<(), StructuralError> {
        for (eq, vars) in self.eq_vars.iter().enumerate() {
            if let Some(&var) = vars.iter().find(|&&v| v >= self.n_vars) {
                return Err(StructuralError::InvalidIncidence { eq, var });
            }
        }
        Ok(())
    }
}

/// Sorts an incidence list and removes repeats.
fn normalized(mut vars: Vec<VarIdx>) -> Vec<VarIdx> {
    vars.sort_unstable();
    vars.dedup();
    vars
}

/// The structure of a DAE on indices only.
///
/// `var_to_diff[v] = Some(w)` means variable `w` is the time derivative of `v`;
/// `eq_to_diff[e] = Some(f)` means equation `f` is the time derivative of equation `e`.
/// Derivative variables appear in equations as variables of their own.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SystemStructure {
    /// Equation–variable incidence.
    pub graph: BipartiteGraph,
    /// The derivative variable of each variable, if any.
    pub var_to_diff: Vec<Option<VarIdx>>,
    /// The differentiated equation of each equation, if any.
    pub eq_to_diff: Vec<Option<EqIdx>>,
}

impl SystemStructure {
    /// A structure with no differentiation relations.
    pub fn new(graph: BipartiteGraph) -> Self {
        Self {
            var_to_diff: vec![None; graph.n_vars],
            eq_to_diff: vec![None; graph.n_eqs()],
            graph,
        }
    }

    /// Number of variables.
    pub fn n_vars(&self) -> usize {
        self.graph.n_vars
    }

    /// Number of equations.
    pub fn n_eqs(&self) -> usize {
        self.graph.n_eqs()
    }

    /// Records that `der` is the derivative of `var`. Both must exist; `var` must not have a
    /// derivative yet and `der` must not be the derivative of another variable.
    pub fn set_derivative(&mut self, var: VarIdx, der: VarIdx) -> Result<(), StructuralError> {
        let n = self.n_vars();
        if var >= n || der >= n || var == der {
            return Err(StructuralError::InvalidStructure {
                what: "derivative relation names a missing variable or a variable itself",
                index: var,
            });
        }
        if self.var_to_diff[var].is_some() || self.var_to_diff.contains(&Some(der)) {
            return Err(StructuralError::InvalidStructure {
                what: "variable already has a derivative or is already a derivative",
                index: var,
            });
        }
        self.var_to_diff[var] = Some(der);
        Ok(())
    }

    /// The derivative variable of `v`: the existing one, or a new variable (index `n_vars`)
    /// appended to the graph and recorded in `var_to_diff`. `v` must be `< n_vars`.
    pub fn add_derivative(&mut self, v: VarIdx) -> VarIdx {
        if let Some(w) = self.var_to_diff[v] {
            return w;
        }
        let w = self.graph.add_variable();
        self.var_to_diff.push(None);
        self.var_to_diff[v] = Some(w);
        w
    }

    /// Appends an equation that is nobody's derivative (yet); returns its index.
    pub fn add_equation(&mut self, vars: Vec<VarIdx>) -> EqIdx {
        self.eq_to_diff.push(None);
        self.graph.add_equation(vars)
    }

    /// Inverse of `var_to_diff`: for each variable, the variable it is the derivative of.
    pub fn diff_to_var(&self) -> Vec<Option<VarIdx>> {
        invert(&self.var_to_diff, self.n_vars())
    }

    /// Inverse of `eq_to_diff`: for each equation, the equation it is the derivative of.
    pub fn diff_to_eq(&self) -> Vec<Option<EqIdx>> {
        invert(&self.eq_to_diff, self.n_eqs())
    }

    /// Equations that have not been differentiated (`eq_to_diff[e]` is `None`): the equations of
    /// the highest-order system that Pantelides matches.
    pub fn highest_equations(&self) -> Vec<bool> {
        self.eq_to_diff.iter().map(Option::is_none).collect()
    }

    /// The highest-order variable of every derivative chain that appears in some equation.
    ///
    /// For each chain `v, der(v), der(der(v)), …` the highest member that occurs in an equation is
    /// marked; a chain none of whose members occurs marks its top member. These are the
    /// variables Pantelides' algorithm may match. Requires a valid structure.
    pub fn highest_derivative_vars(&self) -> Vec<bool> {
        let appears = self.graph.var_appears();
        let diff_to_var = self.diff_to_var();
        let mut highest = vec![false; self.n_vars()];
        for top in 0..self.n_vars() {
            if self.var_to_diff[top].is_some() {
                continue;
            }
            let mut v = top;
            while !appears[v] {
                match diff_to_var[v] {
                    Some(parent) => v = parent,
                    None => {
                        v = top;
                        break;
                    }
                }
            }
            highest[v] = true;
        }
        highest
    }

    /// Checks sizes, index ranges and that both differentiation maps are loop-free chains.
    pub fn validate(&self) -> Result<(), StructuralError> {
        self.graph.validate()?;
        if self.var_to_diff.len() != self.n_vars() {
            return Err(StructuralError::InvalidStructure {
                what: "var_to_diff length differs from the number of variables",
                index: self.var_to_diff.len(),
            });
        }
        if self.eq_to_diff.len() != self.n_eqs() {
            return Err(StructuralError::InvalidStructure {
                what: "eq_to_diff length differs from the number of equations",
                index: self.eq_to_diff.len(),
            });
        }
        check_chains(
            &self.var_to_diff,
            [
                "var_to_diff names a missing variable",
                "variable is the derivative of two variables",
                "var_to_diff contains a loop",
            ],
        )?;
        check_chains(
            &self.eq_to_diff,
            [
                "eq_to_diff names a missing equation",
                "equation is the derivative of two equations",
                "eq_to_diff contains a loop",
            ],
        )
    }
}

/// Inverts an injective partial map on `0..n`.
pub(crate) fn invert(map: &[Option<usize>], n: usize) -> Vec<Option<usize>> {
    let mut inverse = vec![None; n];
    for (from, to) in map.iter().enumerate() {
        if let Some(to) = *to {
            inverse[to] = Some(from);
        }
    }
    inverse
}

/// Checks that `map` is an injective, loop-free partial map of `0..map.len()` into itself.
/// `messages` describe, in order: an index out of range, two preimages, a loop.
fn check_chains(map: &[Option<usize>], messages: [&'static str; 3]) -> Result<(), StructuralError> {
    let [out_of_range, two_parents, has_loop] = messages;
    let n = map.len();
    let mut has_parent = vec![false; n];
    for (from, to) in map.iter().enumerate() {
        let Some(to) = *to else { continue };
        if to >= n {
            return Err(StructuralError::InvalidStructure {
                what: out_of_range,
                index: from,
            });
        }
        if std::mem::replace(&mut has_parent[to], true) {
            return Err(StructuralError::InvalidStructure {
                what: two_parents,
                index: to,
            });
        }
    }
    // With injectivity a chain started at a root never enters a loop, so the nodes not reached
    // from any root are exactly the nodes on loops.
    let mut reached = vec![false; n];
    for root in (0..n).filter(|&i| !has_parent[i]) {
        let mut cur = Some(root);
        while let Some(i) = cur {
            reached[i] = true;
            cur = map[i];
        }
    }
    if let Some(index) = reached.iter().position(|&r| !r) {
        return Err(StructuralError::InvalidStructure {
            what: has_loop,
            index,
        });
    }
    Ok(())
}

/// Depth and root of every node of a forest given by parent pointers (`parent[i]`), e.g. the
/// derivative order and original variable of each variable from `diff_to_var`. Several nodes
/// may share a parent; the pointers must not form a loop.
pub(crate) fn orders_and_roots(parent: &[Option<usize>]) -> (Vec<usize>, Vec<usize>) {
    let n = parent.len();
    let mut order = vec![usize::MAX; n];
    let mut root = vec![usize::MAX; n];
    let mut path = Vec::new();
    for start in 0..n {
        let mut i = start;
        while order[i] == usize::MAX {
            match parent[i] {
                Some(up) => {
                    path.push(i);
                    i = up;
                }
                None => {
                    order[i] = 0;
                    root[i] = i;
                }
            }
        }
        while let Some(child) = path.pop() {
            order[child] = order[i] + 1;
            root[child] = root[i];
            i = child;
        }
    }
    (order, root)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transpose_and_normalization() {
        let g = BipartiteGraph::from_incidence(3, vec![vec![2, 0, 2], vec![1], vec![]]);
        assert_eq!(g.eq_vars, vec![vec![0, 2], vec![1], vec![]]);
        assert_eq!(g.var_eqs(), vec![vec![0], vec![1], vec![0]]);
        assert_eq!(g.n_edges(), 3);
    }

    #[test]
    fn validation_rejects_bad_indices_and_loops() {
        let g = BipartiteGraph::from_incidence(2, vec![vec![0, 5]]);
        assert_eq!(
            g.validate(),
            Err(StructuralError::InvalidIncidence { eq: 0, var: 5 })
        );
        let mut s = SystemStructure::new(BipartiteGraph::from_incidence(2, vec![vec![0, 1]]));
        s.var_to_diff = vec![Some(1), Some(0)];
        assert!(matches!(
            s.validate(),
            Err(StructuralError::InvalidStructure { .. })
        ));
        s.var_to_diff = vec![Some(1), None];
        assert_eq!(s.validate(), Ok(()));
    }

    #[test]
    fn highest_derivatives_skip_absent_members() {
        // x (0) -> der(x) (1) -> der(der(x)) (2, appears nowhere); y (3) without derivative.
        let mut s = SystemStructure::new(BipartiteGraph::from_incidence(4, vec![vec![0, 1, 3]]));
        s.var_to_diff = vec![Some(1), Some(2), None, None];
        assert_eq!(s.highest_derivative_vars(), vec![false, true, false, true]);
        let (order, root) = orders_and_roots(&s.diff_to_var());
        assert_eq!(order, vec![0, 1, 2, 0]);
        assert_eq!(root, vec![0, 0, 0, 3]);
    }

    #[test]
    fn add_derivative_reuses_existing() {
        let mut s = SystemStructure::new(BipartiteGraph::from_incidence(1, vec![vec![0]]));
        let d = s.add_derivative(0);
        assert_eq!(d, 1);
        assert_eq!(s.add_derivative(0), 1);
        assert_eq!(s.var_to_diff, vec![Some(1), None]);
        assert_eq!(s.validate(), Ok(()));
    }
}
