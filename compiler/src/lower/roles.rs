//! Pass 6, roles: a variable whose derivative variable is not a dummy is a state. Derivative
//! variables of states become `der(state)` again; the IDA unknowns are the states and the
//! algebraic variables, and for BLT sorting a state stands for its derivative.

use super::index_reduction::Structure;
use super::working::{DenseIndex, WEq, WVar};
use super::StructuralReport;
use crate::expr::Expr;
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};

/// The working system with the role of every unknown decided.
pub(super) struct Roles {
    /// Whether each working variable is a state (indexed by working variable).
    pub state_flags: Vec<bool>,
    /// Residuals in terms of states, their derivatives and the algebraic unknowns.
    pub residuals: Vec<WEq>,
    /// The IDA unknowns (states and algebraic variables) as working variables.
    pub unknowns: Vec<usize>,
    /// Working variable → its position in `unknowns`.
    pub u_index: DenseIndex,
    /// Working variable → its derivative variable, for the `der(x)` of the model equations.
    pub der_of: DenseIndex,
}

impl Roles {
    /// Whether working variable `w` is a state.
    pub(super) fn is_state(&self, w: usize) -> bool {
        self.state_flags.get(w).copied().unwrap_or(false)
    }

    /// The unknowns (positions in `unknowns`) that `e` determines: a state through its
    /// derivative, every other unknown directly; sorted, without repetitions.
    pub(super) fn blt_incidence(&self, e: &Expr) -> Vec<usize> {
        let mut out = vec![];
        e.walk(&mut |n| match n {
            Expr::Der(inner) => {
                if let Expr::Var(v) = **inner {
                    if let Some(i) = self.u_index.get(v) {
                        out.push(i);
                    }
                }
            }
            Expr::Var(v) if !self.is_state(*v) => {
                if let Some(i) = self.u_index.get(*v) {
                    out.push(i);
                }
            }
            _ => {}
        });
        out.sort();
        out.dedup();
        out
    }
}

/// Decides the roles from the state selection; records states and dummy derivatives.
pub(super) fn assign(wvars: &[WVar], structure: Structure, report: &mut StructuralReport) -> Roles {
    let Structure {
        eqs,
        s_to_w,
        s,
        selection,
        der_of,
        ..
    } = structure;
    // roles: a state is a variable whose derivative variable is not a dummy
    let dummies: HashSet<usize> = selection.dummies.iter().map(|v| s_to_w[*v]).collect();
    let mut state_of_der: HashMap<usize, usize> = HashMap::default(); // derivative var -> state
    let mut states: Vec<usize> = vec![];
    let appears = s.graph.var_appears();
    for sv in 0..s.n_vars() {
        if let Some(sd) = s.var_to_diff[sv] {
            let (v, dv) = (s_to_w[sv], s_to_w[sd]);
            if !dummies.contains(&dv) && appears[sd] {
                states.push(v);
                state_of_der.insert(dv, v);
            }
        }
    }
    let mut state_flags = vec![false; wvars.len()];
    for &v in &states {
        state_flags[v] = true;
    }
    let is_state = |w: usize| state_flags.get(w).copied().unwrap_or(false);
    report.states = states.iter().map(|v| wvars[*v].name.clone()).collect();
    report.dummy_derivatives = selection
        .dummies
        .iter()
        .map(|v| wvars[s_to_w[*v]].name.clone())
        .collect();
    // replace derivative variables of states by der(state); link chains
    let mut residuals: Vec<WEq> = eqs;
    for e in &mut residuals {
        e.expr.map_in_place(&mut |n| match n {
            Expr::Var(v) if state_of_der.contains_key(&v) && !is_state(v) => {
                Expr::Der(Box::new(Expr::Var(state_of_der[&v])))
            }
            o => o,
        });
    }
    for (dv, v) in &state_of_der {
        if is_state(*dv) {
            let expr = Expr::sub(Expr::Der(Box::new(Expr::Var(*v))), Expr::Var(*dv));
            residuals.push(WEq {
                text: format!("der({}) = {}", wvars[*v].name, wvars[*dv].name),
                expr,
                loc: wvars[*v].loc,
                flat: None,
            });
        }
    }
    // IDA unknowns: states and the algebraic variables; for BLT, a state stands for its derivative
    let mut unknowns: Vec<usize> = vec![];
    for &w in s_to_w.iter() {
        if is_state(w) || !state_of_der.contains_key(&w) {
            unknowns.push(w);
        }
    }
    let mut u_index = DenseIndex::default();
    for (i, &w) in unknowns.iter().enumerate() {
        u_index.insert(w, i);
    }
    Roles {
        state_flags,
        residuals,
        unknowns,
        u_index,
        der_of,
    }
}
