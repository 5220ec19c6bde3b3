//! Tearing of an algebraic loop: most of its variables are computed one after another from
//! explicit assignments, and only a few (the tearing variables) stay unknowns of the solver.
//!
//! Contract: [`tear`] takes the equations and variables of one BLT loop, the incidence of each
//! equation restricted to those variables, and a hook saying whether an equation may be solved
//! explicitly for a variable. It returns `inner` pairs (equation, variable) in evaluation order:
//! each inner equation, once the tearing variables and the earlier inner variables are known,
//! has its own variable as its only unknown, so it can be evaluated as an assignment. The other
//! equations are the residuals, as many as there are tearing variables. Every equation and every
//! variable of the loop lands in exactly one place.
//!
//! The heuristic is the greedy one of Cellier and Kofman's *Continuous System Simulation*: solve
//! any equation left with a single unknown that it can be solved for; when there is none, make
//! the unknown that occurs in the most remaining equations a tearing variable (ties: the lowest
//! index). It is linear in the size of the loop apart from the choice of tearing variables.

use super::graph::{EqIdx, VarIdx};
use std::collections::HashMap;

/// How one algebraic loop is torn.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TornLoop {
    /// Equations evaluated as assignments of their variable, in evaluation order.
    pub inner: Vec<(EqIdx, VarIdx)>,
    /// Variables that stay solver unknowns.
    pub tearing: Vec<VarIdx>,
    /// Equations that stay solver residuals (as many as `tearing`), increasing.
    pub residuals: Vec<EqIdx>,
}

/// Tears the loop of `eqs` in `vars`. `incidence(e)` lists the loop variables of equation `e`;
/// `solvable(e, v)` says whether `e` may be solved explicitly for `v`.
pub fn tear(
    eqs: &[EqIdx],
    vars: &[VarIdx],
    incidence: impl Fn(EqIdx) -> Vec<VarIdx>,
    solvable: impl Fn(EqIdx, VarIdx) -> bool,
) -> TornLoop {
    let var_pos: HashMap<VarIdx, usize> = vars.iter().enumerate().map(|(i, &v)| (v, i)).collect();
    // local incidence: equation position -> variable positions, and the transpose
    let eq_vars: Vec<Vec<usize>> = eqs
        .iter()
        .map(|&e| {
            let mut vs: Vec<usize> = incidence(e)
                .into_iter()
                .filter_map(|v| var_pos.get(&v).copied())
                .collect();
            vs.sort_unstable();
            vs.dedup();
            vs
        })
        .collect();
    let mut var_eqs: Vec<Vec<usize>> = vec![Vec::new(); vars.len()];
    for (e, vs) in eq_vars.iter().enumerate() {
        for &v in vs {
            var_eqs[v].push(e);
        }
    }
    let mut known = vec![false; vars.len()];
    let mut done = vec![false; eqs.len()];
    // unknowns left in each equation, and equations that may have reached one
    let mut open: Vec<usize> = eq_vars.iter().map(Vec::len).collect();
    let mut queue: Vec<usize> = (0..eqs.len()).filter(|&e| open[e] == 1).collect();
    // occurrences of each unknown in unfinished equations
    let mut occurs: Vec<usize> = var_eqs.iter().map(Vec::len).collect();
    let mut out = TornLoop::default();
    loop {
        while let Some(e) = queue.pop() {
            if done[e] || open[e] != 1 {
                continue;
            }
            let Some(&v) = eq_vars[e].iter().find(|&&v| !known[v]) else {
                continue;
            };
            if !solvable(eqs[e], vars[v]) {
                continue;
            }
            done[e] = true;
            for &w in &eq_vars[e] {
                occurs[w] -= 1;
            }
            out.inner.push((eqs[e], vars[v]));
            mark_known(v, &var_eqs, &done, &mut known, &mut open, &mut queue);
        }
        // no equation can be solved: open the loop with another tearing variable
        let pick = (0..vars.len())
            .filter(|&v| !known[v])
            .max_by(|&a, &b| occurs[a].cmp(&occurs[b]).then(b.cmp(&a)));
        match pick {
            Some(v) => {
                out.tearing.push(vars[v]);
                mark_known(v, &var_eqs, &done, &mut known, &mut open, &mut queue);
            }
            None => break,
        }
    }
    out.residuals = (0..eqs.len())
        .filter(|&e| !done[e])
        .map(|e| eqs[e])
        .collect();
    out.residuals.sort_unstable();
    out
}

/// Marks local variable `v` known: each unfinished equation of it loses an unknown, and one
/// left with a single unknown is queued.
fn mark_known(
    v: usize,
    var_eqs: &[Vec<usize>],
    done: &[bool],
    known: &mut [bool],
    open: &mut [usize],
    queue: &mut Vec<usize>,
) {
    known[v] = true;
    for &e in &var_eqs[v] {
        if !done[e] {
            open[e] -= 1;
            if open[e] == 1 {
                queue.push(e);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_partition(t: &TornLoop, eqs: &[usize], vars: &[usize]) {
        let mut e: Vec<usize> = t
            .inner
            .iter()
            .map(|p| p.0)
            .chain(t.residuals.clone())
            .collect();
        let mut v: Vec<usize> = t
            .inner
            .iter()
            .map(|p| p.1)
            .chain(t.tearing.clone())
            .collect();
        e.sort_unstable();
        v.sort_unstable();
        assert_eq!(e, eqs);
        assert_eq!(v, vars);
        assert_eq!(t.tearing.len(), t.residuals.len());
    }

    /// A cycle x0 -> x1 -> ... -> x4 -> x0 (each equation links two neighbours): one tearing
    /// variable opens it.
    #[test]
    fn a_cycle_needs_one_tearing_variable() {
        let n = 5;
        let inc: Vec<Vec<usize>> = (0..n).map(|i| vec![i, (i + 1) % n]).collect();
        let eqs: Vec<usize> = (0..n).collect();
        let t = tear(&eqs, &eqs, |e| inc[e].clone(), |_, _| true);
        check_partition(&t, &eqs, &eqs);
        assert_eq!(t.tearing.len(), 1);
        // every inner equation has its variable as its only unknown at its turn
        let mut known: Vec<usize> = t.tearing.clone();
        for &(e, v) in &t.inner {
            let unknown: Vec<usize> = inc[e]
                .iter()
                .copied()
                .filter(|x| !known.contains(x))
                .collect();
            assert_eq!(unknown, vec![v]);
            known.push(v);
        }
    }

    /// A dense 3x3 linear system cannot be opened below two tearing variables by this
    /// heuristic: after one choice every equation still has two unknowns.
    #[test]
    fn a_dense_loop_keeps_what_it_must() {
        let inc = [vec![0, 1, 2], vec![0, 1, 2], vec![0, 1, 2]];
        let eqs = [0, 1, 2];
        let t = tear(&eqs, &eqs, |e| inc[e].clone(), |_, _| true);
        check_partition(&t, &eqs, &eqs);
        assert_eq!(t.tearing.len(), 2);
        assert_eq!(t.inner.len(), 1);
    }

    /// Equations that may not be solved for a variable leave it to the solver.
    #[test]
    fn unsolvable_pairs_are_respected() {
        let inc = [vec![0, 1], vec![1, 0]];
        let eqs = [0, 1];
        let t = tear(&eqs, &eqs, |e| inc[e].clone(), |_, _| false);
        check_partition(&t, &eqs, &eqs);
        assert!(t.inner.is_empty());
        assert_eq!(t.tearing, vec![0, 1]);
        // only equation 1 may be solved, and only for variable 1
        let t = tear(&eqs, &eqs, |e| inc[e].clone(), |e, v| e == 1 && v == 1);
        check_partition(&t, &eqs, &eqs);
        assert_eq!(t.inner, vec![(1, 1)]);
        assert_eq!((t.tearing.clone(), t.residuals.clone()), (vec![0], vec![0]));
    }
}
