//! State selection by the dummy-derivative method of Mattsson and Söderlind.
//!
//! Contract: input is a structure after [`pantelides`](super::pantelides::pantelides) and its
//! matching (every undifferentiated equation matched to a highest-order variable). For each BLT
//! block of that highest-order system, level by level from the highest derivatives down:
//! - the rows are the block's equations that are derivatives of other equations (at lower
//!   levels: the equations those were differentiated from, if they too are derivatives);
//! - the candidates are the block's matched variables (at lower levels: the variables one
//!   differentiation below the previous level's choice) that occur in the rows;
//! - as many candidates as rows are chosen so that rows × chosen has full structural rank
//!   (a greedy rank-increasing pass, which on this matroid yields the best choice for the
//!   preference order below); chosen derivative variables become dummy derivatives, i.e.
//!   algebraic unknowns.
//!
//! A variable `v` is then a state when its derivative `der(v)` occurs in the system and is not
//! a dummy. Leaving candidate `der(p)` out of the dummies keeps `p` (and everything below it in
//! its chain) a state. Which candidates become dummies is decided by a ranking; ranking only
//! picks among structurally valid choices, it never affects validity.
//!
//! Ranking uses *velocity links*: an equation with exactly two variables, `der(p)` and an
//! original variable `q` (as in `der(phi) = w`), links `q` below `p`, so that `phi, w, der(w)`
//! rank like one chain `phi, der(phi), der(der(phi))` and a position and its velocity tend to
//! stay states together. (Links that would close a loop, as in `der(x) = v, der(v) = x`, are
//! skipped.) Following real derivative edges and links downwards from `p` gives its
//! *ancestors*. Candidates are made dummies first when, in order:
//! 1. keeping them has the lowest priority: the most negative `stateSelect` among `p` and its
//!    ancestors if any is negative, else the highest `stateSelect` among the variables joined
//!    to `p` by links (a derivative variable `p` inherits no positive priority from its chain,
//!    since its base can stay a state anyway);
//! 2. `p` is deeper in its linked chain, then in its own derivative chain (original variables
//!    stay states rather than their derivatives);
//! 3. the root of `p`'s linked chain, then `p` itself, has the higher index (lower indices stay
//!    states).
//!
//! `stateSelect = always` on a `p` that must lose its state yields
//! [`StructuralError::NeedsDynamicStateSelection`]; `never` is only a strong preference and
//! offending variables are reported in [`StateSelection::never_states`].

use super::blt::blt;
use super::dm::Subsystem;
use super::errors::StructuralError;
use super::graph::{orders_and_roots, EqIdx, Neighbours, SystemStructure, VarIdx};
use super::matching::{Matching, PathSearch};
use std::cmp::Reverse;

/// Modelica's `stateSelect` attribute as the integer priority [`dummy_derivatives`] expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum StateSelect {
    /// Must not be a state (priority -2).
    Never,
    /// Should not be a state if avoidable (-1).
    Avoid,
    /// No preference (0).
    #[default]
    Default,
    /// Should be a state if possible (1).
    Prefer,
    /// Must be a state (2).
    Always,
}

impl StateSelect {
    /// The priority value: never = -2, avoid = -1, default = 0, prefer = 1, always = 2.
    pub fn priority(self) -> i32 {
        match self {
            Self::Never => -2,
            Self::Avoid => -1,
            Self::Default => 0,
            Self::Prefer => 1,
            Self::Always => 2,
        }
    }
}

const ALWAYS: i32 = 2;
const NEVER: i32 = -2;

/// The outcome of state selection.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StateSelection {
    /// Variables whose derivative variable stays a derivative (IDA differential variables),
    /// sorted.
    pub states: Vec<VarIdx>,
    /// Derivative variables that become algebraic unknowns (dummy derivatives), sorted.
    pub dummies: Vec<VarIdx>,
    /// States whose priority is `never`: kept because no other choice had full rank, sorted.
    pub never_states: Vec<VarIdx>,
}

impl StateSelection {
    /// True if `v` is a state.
    pub fn is_state(&self, v: VarIdx) -> bool {
        self.states.binary_search(&v).is_ok()
    }

    /// True if `v` is a dummy derivative.
    pub fn is_dummy(&self, v: VarIdx) -> bool {
        self.dummies.binary_search(&v).is_ok()
    }
}

/// Selects states and dummy derivatives; see the module contract. `priority(v)` is the
/// `stateSelect` priority of variable `v` (see [`StateSelect::priority`]); values beyond
/// -2..=2 act as `never` / `always`. Derivative variables created by Pantelides normally get
/// the default 0.
pub fn dummy_derivatives(
    s: &SystemStructure,
    matching: &Matching,
    priority: impl Fn(VarIdx) -> i32,
) -> Result<StateSelection, StructuralError> {
    s.validate()?;
    matching.validate(&s.graph)?;
    check_highest_order_matching(s, matching)?;
    let prio = |v: VarIdx| priority(v).clamp(NEVER, ALWAYS);

    let diff_to_var = s.diff_to_var();
    let diff_to_eq = s.diff_to_eq();
    let (var_order, _) = orders_and_roots(&diff_to_var);
    let (_, eq_root) = orders_and_roots(&diff_to_eq);
    let var_eqs = s.graph.var_adjacency();
    let (n_vars, n_eqs) = (s.n_vars(), s.n_eqs());

    let link = velocity_links(s, &diff_to_var);
    let below: Vec<Option<VarIdx>> = (0..n_vars).map(|v| diff_to_var[v].or(link[v])).collect();
    let (linked_order, linked_root) = orders_and_roots(&below);
    // Groups of variables joined by links only, with the highest priority of their members.
    let (_, group) = orders_and_roots(&link);
    let mut group_priority = vec![NEVER; n_vars];
    for v in 0..n_vars {
        group_priority[group[v]] = group_priority[group[v]].max(prio(v));
    }

    // Lowest priority among each variable and its ancestors, filled parents first.
    let mut by_depth: Vec<VarIdx> = (0..n_vars).collect();
    by_depth.sort_unstable_by_key(|&v| linked_order[v]);
    let mut lowest_below = vec![ALWAYS; n_vars];
    for v in by_depth {
        let inherited = below[v].map_or(ALWAYS, |q| lowest_below[q]);
        lowest_below[v] = prio(v).min(inherited);
    }

    // Priority of keeping candidate `c` out of the dummies; see the module documentation.
    let keep_priority = |c: VarIdx| -> i32 {
        let Some(p) = diff_to_var[c] else {
            return ALWAYS + 1;
        };
        if lowest_below[p] < 0 {
            lowest_below[p]
        } else {
            group_priority[group[p]]
        }
    };
    let dummy_rank = |c: VarIdx| {
        let p = diff_to_var[c].unwrap_or(c);
        (
            keep_priority(c),
            Reverse(linked_order[p]),
            Reverse(var_order[p]),
            Reverse(linked_root[p]),
            Reverse(p),
        )
    };

    let mut is_dummy = vec![false; n_vars];
    let mut in_rows = vec![false; n_eqs];
    let mut search = PathSearch::new(n_vars, n_eqs);
    let mut var_to_row: Vec<Option<EqIdx>> = vec![None; n_vars];
    let mut row_to_var: Vec<Option<VarIdx>> = vec![None; n_eqs];
    for block in blt(&s.graph, matching) {
        let block_eqs = block.eq_slice();
        if block_eqs.iter().all(|&e| diff_to_eq[e].is_none()) {
            continue; // no differentiated equation: no dummy to choose
        }
        let mut rows: Vec<EqIdx> = block_eqs
            .iter()
            .copied()
            .filter(|&e| diff_to_eq[e].is_some())
            .collect();
        let mut cols: Vec<VarIdx> = block.vars();
        while !rows.is_empty() {
            for &e in &rows {
                in_rows[e] = true;
            }
            let mut candidates: Vec<VarIdx> = cols
                .iter()
                .copied()
                .filter(|&v| var_eqs.of(v).iter().any(|&e| in_rows[e]))
                .collect();
            candidates.sort_by_key(|&c| dummy_rank(c));
            let mut chosen = Vec::with_capacity(rows.len());
            for &c in &candidates {
                search.clear();
                let rows_ref = &in_rows;
                if search.augment(
                    &var_eqs,
                    c,
                    |e| rows_ref[e],
                    &mut var_to_row,
                    &mut row_to_var,
                ) {
                    chosen.push(c);
                    if chosen.len() == rows.len() {
                        break;
                    }
                }
            }
            search.clear();
            for &c in &chosen {
                var_to_row[c] = None;
            }
            for &e in &rows {
                row_to_var[e] = None;
                in_rows[e] = false;
            }
            rows.sort_unstable();
            if chosen.len() < rows.len() {
                candidates.sort_unstable();
                return Err(StructuralError::Singular {
                    eqs: rows,
                    vars: candidates,
                });
            }
            let loses_always = chosen
                .iter()
                .any(|&c| diff_to_var[c].is_some_and(|p| prio(p) == ALWAYS));
            if loses_always {
                let mut eqs: Vec<EqIdx> = rows.iter().map(|&e| eq_root[e]).collect();
                eqs.sort_unstable();
                eqs.dedup();
                let mut vars: Vec<VarIdx> = candidates
                    .iter()
                    .filter_map(|&c| diff_to_var[c])
                    .filter(|&p| prio(p) == ALWAYS)
                    .collect();
                vars.sort_unstable();
                return Err(StructuralError::NeedsDynamicStateSelection { eqs, vars });
            }
            for &c in &chosen {
                if diff_to_var[c].is_some() {
                    is_dummy[c] = true;
                }
            }
            rows = rows
                .iter()
                .filter_map(|&e| diff_to_eq[e])
                .filter(|&e| diff_to_eq[e].is_some())
                .collect();
            cols = chosen.iter().filter_map(|&c| diff_to_var[c]).collect();
        }
    }

    let appears = s.graph.var_appears();
    let states: Vec<VarIdx> = (0..n_vars)
        .filter(|&v| s.var_to_diff[v].is_some_and(|w| appears[w] && !is_dummy[w]))
        .collect();
    let never_states = states
        .iter()
        .copied()
        .filter(|&v| prio(v) == NEVER)
        .collect();
    Ok(StateSelection {
        states,
        dummies: (0..n_vars).filter(|&v| is_dummy[v]).collect(),
        never_states,
    })
}

/// For each original variable `q`, the variable `p` it is linked below by a velocity equation
/// (exactly two variables: `der(p)` and `q`), if any; the first such equation wins and links
/// that would close a loop through derivative edges and earlier links are skipped.
fn velocity_links(s: &SystemStructure, diff_to_var: &[Option<VarIdx>]) -> Vec<Option<VarIdx>> {
    let n = s.n_vars();
    // Union–find over the forest of derivative edges and accepted links.
    let mut set: Vec<usize> = (0..n).collect();
    fn find(set: &mut [usize], mut v: usize) -> usize {
        while set[v] != v {
            set[v] = set[set[v]];
            v = set[v];
        }
        v
    }
    for (v, parent) in diff_to_var.iter().enumerate() {
        if let Some(p) = *parent {
            let (a, b) = (find(&mut set, v), find(&mut set, p));
            set[a] = b;
        }
    }
    let mut link = vec![None; n];
    for vars in &s.graph.eq_vars {
        let &[a, b] = vars.as_slice() else { continue };
        for (d, q) in [(a, b), (b, a)] {
            let Some(p) = diff_to_var[d] else { continue };
            if diff_to_var[q].is_some() || link[q].is_some() || q == p {
                continue;
            }
            let (root_q, root_p) = (find(&mut set, q), find(&mut set, p));
            if root_q != root_p {
                link[q] = Some(p);
                set[root_q] = root_p;
                break;
            }
        }
    }
    link
}

/// Checks that `matching` pairs exactly the undifferentiated equations with highest-order
/// variables, each once; reports the highest-order system's imbalance otherwise.
fn check_highest_order_matching(
    s: &SystemStructure,
    matching: &Matching,
) -> Result<(), StructuralError> {
    let highest_vars = s.highest_derivative_vars();
    for (e, m) in matching.eq_to_var.iter().enumerate() {
        let wrong = match *m {
            Some(v) => s.eq_to_diff[e].is_some() || !highest_vars[v],
            None => false,
        };
        if wrong {
            return Err(StructuralError::InvalidStructure {
                what: "matching pairs a differentiated equation or a lower-order variable",
                index: e,
            });
        }
    }
    let complete =
        (0..s.n_eqs()).all(|e| s.eq_to_diff[e].is_some() || matching.eq_to_var[e].is_some());
    if complete {
        return Ok(());
    }
    let eqs: Vec<EqIdx> = (0..s.n_eqs())
        .filter(|&e| s.eq_to_diff[e].is_none())
        .collect();
    let vars: Vec<VarIdx> = (0..s.n_vars()).filter(|&v| highest_vars[v]).collect();
    let mut col_of = vec![None; s.n_vars()];
    for (c, &v) in vars.iter().enumerate() {
        col_of[v] = Some(c);
    }
    Subsystem::new(&s.graph, eqs, &col_of, vars)
        .check()
        .map(|_| ())
}

/// The matching of the final index-1 system: every equation (original and differentiated)
/// against every variable that occurs in some equation and is not a state. States are the
/// known values of IDA's `y`; their derivatives, the dummies and the algebraic variables are
/// solved for. Fails with the Dulmage–Mendelsohn classification (global indices) when that
/// system is not square and structurally nonsingular; on success the result can be passed
/// to [`blt`] with `s.graph`.
pub fn index_one_matching(
    s: &SystemStructure,
    selection: &StateSelection,
) -> Result<Matching, StructuralError> {
    s.validate()?;
    let appears = s.graph.var_appears();
    let mut col_of = vec![None; s.n_vars()];
    let mut vars = Vec::new();
    for v in 0..s.n_vars() {
        if appears[v] && !selection.is_state(v) {
            col_of[v] = Some(vars.len());
            vars.push(v);
        }
    }
    let sub = Subsystem::new(&s.graph, (0..s.n_eqs()).collect(), &col_of, vars);
    let compact = sub.check()?;
    let mut m = Matching::new(s.n_eqs(), s.n_vars());
    for (local_eq, local_var) in compact.eq_to_var.iter().enumerate() {
        if let Some(c) = *local_var {
            let (e, v) = (sub.eqs[local_eq], sub.vars[c]);
            m.eq_to_var[e] = Some(v);
            m.var_to_eq[v] = Some(e);
        }
    }
    Ok(m)
}
