//! Pass 5, structure: the structural index of every continuous unknown that is not an alias,
//! a derivative variable for each `der(x)`, index reduction (Pantelides, differentiating
//! equations through [`Hooks`]) and state selection by dummy derivatives.

use super::alias::Aliased;
use super::diagnostic::structural_diagnostic;
use super::working::{to_structural, DenseIndex, WEq, WVar};
use super::StructuralReport;
use crate::expr::{time_derivative, Expr};
use crate::flat::{FlatModel, StateSelect, VarKind};
use crate::structure::{self, BipartiteGraph, StateSelection, StructuralHooks, SystemStructure};
use hmcc_lang::Diagnostic;

/// The index-reduced structure of the working system.
pub(super) struct Structure {
    /// Residuals, with the differentiated equations appended and derivative variables in
    /// place of `der(x)`.
    pub eqs: Vec<WEq>,
    /// Structural index → working variable.
    pub s_to_w: Vec<usize>,
    /// Working variable → its working derivative variable, for the `der(x)` of the model
    /// equations (not those index reduction added).
    pub der_of: DenseIndex,
    /// The structural system after index reduction.
    pub s: SystemStructure,
    /// Which derivatives are dummies.
    pub selection: StateSelection,
}

/// Reduces the index of the aliased system; appends derivative variables to `wvars`.
pub(super) fn reduce(
    flat: &FlatModel,
    wvars: &mut Vec<WVar>,
    aliased: &mut Aliased,
    report: &mut StructuralReport,
) -> Result<Structure, Vec<Diagnostic>> {
    let aliases = &aliased.aliases;
    let mut eqs = std::mem::take(&mut aliased.eqs);
    // ---- structure: working index <-> structural index
    let mut w_to_s = DenseIndex::default();
    let mut s_to_w: Vec<usize> = vec![];
    for (v, wv) in wvars.iter().enumerate().take(flat.variables.len()) {
        if wv.kind == VarKind::Continuous && !aliases.contains_key(&v) {
            w_to_s.insert(v, s_to_w.len());
            s_to_w.push(v);
        }
    }
    // derivative variables for der(x)
    let mut der_of = DenseIndex::default(); // working var -> its working derivative var
    for eq in &mut eqs {
        eq.expr = std::mem::replace(&mut eq.expr, Expr::Const(0.0)).map(&mut |n| match n {
            Expr::Der(inner) => match *inner {
                Expr::Var(v) if w_to_s.get(v).is_some() => {
                    let dv = der_of.get(v).unwrap_or_else(|| {
                        let d = wvars[v].derivative();
                        wvars.push(d);
                        der_of.insert(v, wvars.len() - 1);
                        wvars.len() - 1
                    });
                    Expr::Var(dv)
                }
                Expr::Var(_) => Expr::Const(0.0),
                other => Expr::Der(Box::new(other)),
            },
            o => o,
        });
    }
    let derivs: Vec<(usize, usize)> = der_of.entries().collect();
    for (_, dv) in &derivs {
        w_to_s.insert(*dv, s_to_w.len());
        s_to_w.push(*dv);
    }
    let incidence = |e: &Expr, w_to_s: &DenseIndex| -> Vec<usize> {
        let mut inc = e.vars();
        to_structural(&mut inc, w_to_s);
        inc
    };
    let graph = BipartiteGraph::from_incidence(
        s_to_w.len(),
        eqs.iter().map(|e| incidence(&e.expr, &w_to_s)).collect(),
    );
    let mut s = SystemStructure::new(graph);
    // each variable has at most one derivative variable and each derivative one base by
    // construction, so the relation is recorded directly (set_derivative would re-check it
    // with a linear scan per call)
    for (v, dv) in &derivs {
        s.var_to_diff[w_to_s[*v]] = Some(w_to_s[*dv]);
    }
    let mut hooks = Hooks {
        wvars,
        eqs: &mut eqs,
        w_to_s: &mut w_to_s,
        s_to_w: &mut s_to_w,
    };
    let n_eqs_before = s.n_eqs();
    let matching = structure::pantelides(&mut s, &mut hooks, structure::DEFAULT_MAX_ITERS);
    let matching = match matching {
        Ok(m) => m,
        Err(e) => return Err(vec![structural_diagnostic(&e, &eqs, wvars, &s_to_w)]),
    };
    report.differentiated = eqs[n_eqs_before..].iter().map(|e| e.text.clone()).collect();
    let priority = |v: usize| match wvars[s_to_w[v]].state_select {
        StateSelect::Never => -2,
        StateSelect::Avoid => -1,
        StateSelect::Default => 0,
        StateSelect::Prefer => 1,
        StateSelect::Always => 2,
    };
    let selection = match structure::dummy_derivatives(&s, &matching, priority) {
        Ok(x) => x,
        Err(e) => return Err(vec![structural_diagnostic(&e, &eqs, wvars, &s_to_w)]),
    };
    Ok(Structure {
        eqs,
        s_to_w,
        der_of,
        s,
        selection,
    })
}

/// The symbolic side of Pantelides.
struct Hooks<'a> {
    wvars: &'a mut Vec<WVar>,
    eqs: &'a mut Vec<WEq>,
    w_to_s: &'a mut DenseIndex,
    s_to_w: &'a mut Vec<usize>,
}

impl StructuralHooks for Hooks<'_> {
    fn differentiate_equation(
        &mut self,
        s: &mut SystemStructure,
        eq: usize,
    ) -> Result<Vec<usize>, String> {
        let e = &self.eqs[eq];
        let w_to_s = &*self.w_to_s;
        let s_to_w = &*self.s_to_w;
        let d = time_derivative(&e.expr, &mut |v| match w_to_s.get(v) {
            Some(sv) => match s.var_to_diff[sv] {
                Some(sd) => Expr::Var(s_to_w[sd]),
                None => Expr::Const(f64::NAN),
            },
            None => Expr::Const(0.0),
        })
        .map_err(|m| m.to_string())?;
        let text = match e.text.split_once(" = ") {
            Some((l, r)) => format!("der({l}) = der({r})"),
            None => format!("der({})", e.text),
        };
        let loc = e.loc;
        let mut inc = d.vars();
        to_structural(&mut inc, self.w_to_s);
        inc.sort_unstable();
        let flat = e.flat;
        self.eqs.push(WEq {
            expr: d,
            text,
            loc,
            flat,
        });
        Ok(inc)
    }

    fn var_derivative(&mut self, s: &mut SystemStructure, v: usize) -> usize {
        if let Some(d) = s.var_to_diff[v] {
            return d;
        }
        let w = self.s_to_w[v];
        let dv = self.wvars[w].derivative();
        self.wvars.push(dv);
        let wid = self.wvars.len() - 1;
        let sd = s.add_derivative(v);
        self.w_to_s.insert(wid, sd);
        self.s_to_w.push(wid);
        sd
    }
}
