//! Pantelides' index reduction on integer index graphs, in the variant of StateSelection.jl.
//!
//! Contract: only highest-order variables (see [`SystemStructure::highest_derivative_vars`])
//! may be matched, and only equations that have not been differentiated. When some of those
//! equations cannot be assigned, the equations and variables reachable from them by
//! alternating paths (the colouring of a failed augmenting-path search) are differentiated
//! through the [`StructuralHooks`], the matching moves up to the derivatives, and the search is
//! repeated. On success the returned matching pairs every undifferentiated equation with a
//! distinct highest-order variable; nothing else is matched.
//!
//! Where StateSelection.jl searches from one unassigned equation at a time, this version
//! works in rounds: a Hopcroft–Karp maximum matching of the current highest-order system,
//! then one colouring from all unassigned equations at once (the over-determined
//! Dulmage–Mendelsohn part), differentiated together. Each equation in that part must be
//! differentiated in any case, so the differentiations are the same (a unit test compares
//! against the one-at-a-time algorithm), but the cost is near-linear per round instead of one
//! long path search per equation, and the number of rounds is the index of the system.
//!
//! Before the first differentiation, the system is checked for structural nonsingularity with
//! each derivative chain merged into one variable: an equation set that no assignment of chains can satisfy is
//! reported as `OverDetermined` (or `Singular`), since differentiating would never end.
//! Under-determined parts are left to the caller's final balance check.

use super::dm::Subsystem;
use super::errors::StructuralError;
use super::graph::{orders_and_roots, EqIdx, SystemStructure, VarIdx};
use super::hooks::StructuralHooks;
use super::matching::{extend_to_maximum, Matching};

/// A generous default for `max_iters`: the number of differentiations of one equation.
pub const DEFAULT_MAX_ITERS: usize = 100;

/// Runs Pantelides' algorithm on `s`, differentiating through `hooks`; see the module contract.
/// `max_iters` bounds how often any single equation may be differentiated; exceeding it gives
/// [`StructuralError::IndexTooHigh`] for the original equation.
pub fn pantelides(
    s: &mut SystemStructure,
    hooks: &mut impl StructuralHooks,
    max_iters: usize,
) -> Result<Matching, StructuralError> {
    s.validate()?;

    let mut matchable = s.highest_derivative_vars();
    let mut m = Matching::new(s.n_eqs(), s.n_vars());
    let mut rounds = 0;
    loop {
        let undifferentiated = s.highest_equations();
        extend_to_maximum(&s.graph, |e, v| undifferentiated[e] && matchable[v], &mut m);
        let unassigned: Vec<EqIdx> = (0..s.n_eqs())
            .filter(|&e| undifferentiated[e] && m.eq_to_var[e].is_none())
            .collect();
        let Some(&first) = unassigned.first() else {
            return Ok(m);
        };
        if rounds == 0 {
            // Only a system that needs differentiating can fail to terminate.
            check_merged_chains(s)?;
        }
        if rounds == max_iters {
            let (_, eq_root) = orders_and_roots(&s.diff_to_eq());
            return Err(StructuralError::IndexTooHigh {
                eq: eq_root[first],
                max_iters,
            });
        }
        rounds += 1;
        let (coloured_eqs, coloured_vars) = colour(s, &m, &matchable, unassigned);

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
    }
}

/// Equations and matchable variables reachable by alternating paths from the `unassigned`
/// equations, each sorted. Under a maximum matching every variable reached is matched.
fn colour(
    s: &SystemStructure,
    m: &Matching,
    matchable: &[bool],
    unassigned: Vec<EqIdx>,
) -> (Vec<EqIdx>, Vec<VarIdx>) {
    let mut eq_seen = vec![false; s.n_eqs()];
    let mut var_seen = vec![false; s.n_vars()];
    for &e in &unassigned {
        eq_seen[e] = true;
    }
    let mut eqs = Vec::new();
    let mut vars = Vec::new();
    let mut stack = unassigned;
    while let Some(e) = stack.pop() {
        eqs.push(e);
        for &v in &s.graph.eq_vars[e] {
            if !matchable[v] || std::mem::replace(&mut var_seen[v], true) {
                continue;
            }
            vars.push(v);
            if let Some(f) = m.var_to_eq[v] {
                if !std::mem::replace(&mut eq_seen[f], true) {
                    stack.push(f);
                }
            }
        }
    }
    eqs.sort_unstable();
    vars.sort_unstable();
    (eqs, vars)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::structure::graph::BipartiteGraph;
    use crate::structure::hooks::IncidenceHooks;
    use crate::structure::matching::PathSearch;

    /// Pantelides as published: one unassigned equation at a time, one augmenting-path search
    /// per attempt, differentiating the colouring of each failed search.
    fn one_at_a_time(s: &mut SystemStructure) -> Matching {
        let hooks = &mut IncidenceHooks;
        let mut matchable = s.highest_derivative_vars();
        let mut m = Matching::new(s.n_eqs(), s.n_vars());
        for original in 0..s.n_eqs() {
            if s.eq_to_diff[original].is_some() {
                continue;
            }
            let mut eq = original;
            loop {
                let mut search = PathSearch::new(s.n_eqs(), s.n_vars());
                let allowed = &matchable;
                if search.augment(
                    &s.graph.eq_vars,
                    eq,
                    |v| allowed[v],
                    &mut m.eq_to_var,
                    &mut m.var_to_eq,
                ) {
                    break;
                }
                let mut eqs = search.marked_left.clone();
                let mut vars = search.marked_right.clone();
                eqs.sort_unstable();
                vars.sort_unstable();
                for &v in &vars {
                    let w = hooks.var_derivative(s, v);
                    matchable.resize(s.n_vars(), false);
                    m.var_to_eq.resize(s.n_vars(), None);
                    matchable[v] = false;
                    matchable[w] = true;
                }
                for &e in &eqs {
                    let inc = hooks.differentiate_equation(s, e).unwrap();
                    let d = s.add_equation(inc);
                    s.eq_to_diff[e] = Some(d);
                    m.eq_to_var.push(None);
                }
                for &v in &vars {
                    let e = m.var_to_eq[v].unwrap();
                    let (w, d) = (s.var_to_diff[v].unwrap(), s.eq_to_diff[e].unwrap());
                    m.var_to_eq[v] = None;
                    m.eq_to_var[e] = None;
                    m.var_to_eq[w] = Some(d);
                    m.eq_to_var[d] = Some(w);
                }
                eq = s.eq_to_diff[eq].unwrap();
            }
        }
        m
    }

    /// How often each of the first `n` equations was differentiated.
    fn differentiations(s: &SystemStructure, n: usize) -> Vec<usize> {
        (0..n)
            .map(|mut e| {
                let mut k = 0;
                while let Some(d) = s.eq_to_diff[e] {
                    e = d;
                    k += 1;
                }
                k
            })
            .collect()
    }

    #[test]
    fn rounds_differentiate_like_the_one_at_a_time_algorithm() {
        let mut seed = 99u64;
        let mut rand = move |n: usize| {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as usize) % n
        };
        let (mut compared, mut reduced) = (0, 0);
        for _ in 0..3000 {
            // n base variables; some have a derivative variable. One equation per base
            // variable, mixing base variables and derivatives, gives a square system.
            let n = 2 + rand(7);
            let mut s = SystemStructure::new(BipartiteGraph::new(n));
            let derivs: Vec<Option<VarIdx>> = (0..n)
                .map(|v| (rand(2) == 0).then(|| s.add_derivative(v)))
                .collect();
            for _ in 0..n {
                let mut vars = Vec::new();
                for (v, der) in derivs.iter().enumerate() {
                    if rand(3) == 0 {
                        vars.push(v);
                    }
                    if let Some(d) = *der {
                        if rand(4) == 0 {
                            vars.push(d);
                        }
                    }
                }
                s.add_equation(vars);
            }
            let mut reference = s.clone();
            let Ok(m) = pantelides(&mut s, &mut IncidenceHooks, 50) else {
                continue;
            };
            let m_ref = one_at_a_time(&mut reference);
            assert_eq!(
                differentiations(&s, n),
                differentiations(&reference, n),
                "system {:?}",
                reference.graph.eq_vars[..n].to_vec()
            );
            assert_eq!(s.n_vars(), reference.n_vars());
            assert_eq!(m.len(), m_ref.len());
            compared += 1;
            if s.n_eqs() > n {
                reduced += 1;
            }
        }
        assert!(
            compared > 500,
            "only {compared} random systems were nonsingular"
        );
        assert!(
            reduced > 100,
            "only {reduced} random systems needed index reduction"
        );
    }
}
