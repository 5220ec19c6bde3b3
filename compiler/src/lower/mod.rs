//! Lowering: alias elimination, index reduction and state selection, BLT sorting, and the
//! construction of the [`DaeSystem`] with its [`StructuralReport`].
//!
//! Input: a [`FlatModel`]. Output: an index-1 DAE whose `Expr::Var` indices point into its own
//! variable table, plus a report of what the structural stages did. The working table used
//! here holds every flat variable and, appended, the derivative variables `der(x)`.

mod alias;
mod conditions;
mod initial;
mod report;

pub use report::StructuralReport;

use crate::dae::{Assignment, DaeSystem, DaeVariable, Residual, Unknown, VarRole};
use crate::expr::{simplify, solve_for, time_derivative, Expr, ExprDisplay, VarId};
use crate::flat::{FlatModel, ScalarType, StateSelect, VarKind, WhenStatement};
use crate::structure::{
    self, BipartiteGraph, BltBlock, StructuralError, StructuralHooks, SystemStructure,
};
use hmcc_lang::{Diagnostic, Loc};
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};
use std::borrow::Cow;
use std::fmt::Write;

/// Stable codes of the structural stage.
pub mod codes {
    /// Too many equations for some variables.
    pub const OVER_DETERMINED: &str = "E0301";
    /// Variables without equations.
    pub const UNDER_DETERMINED: &str = "E0302";
    /// Structurally singular.
    pub const SINGULAR: &str = "E0303";
    /// States cannot be selected statically.
    pub const DYNAMIC_STATE_SELECTION: &str = "E0304";
    /// Index reduction failed.
    pub const INDEX_REDUCTION: &str = "E0305";
    /// A discrete equation cannot be solved for its variable.
    pub const DISCRETE: &str = "E0306";
    /// An initial condition refers to a derivative that does not exist.
    pub const INITIAL: &str = "E0307";
    /// `reinit` of a variable that is not a state.
    pub const REINIT: &str = "E0308";
}

/// A variable of the working table.
#[derive(Debug, Clone)]
pub(crate) struct WVar {
    pub name: String,
    pub kind: VarKind,
    pub ty: ScalarType,
    pub start: Option<f64>,
    pub fixed: bool,
    pub nominal: f64,
    pub unit: Option<String>,
    pub state_select: StateSelect,
    pub value: Option<f64>,
    pub structural: bool,
    pub flow: bool,
    pub loc: Loc,
}

impl WVar {
    /// The working variable `der(self)`: the same type, unit and nominal, without a start
    /// value, not fixed, and with the default state selection.
    fn derivative(&self) -> WVar {
        WVar {
            name: format!("der({})", self.name),
            start: None,
            fixed: false,
            unit: self.unit.clone(),
            state_select: StateSelect::Default,
            ..*self
        }
    }
}

/// A residual equation of the working system.
#[derive(Debug, Clone)]
pub(crate) struct WEq {
    pub expr: Expr,
    /// Display text. For equations of the flat model it is written only once alias elimination
    /// has removed the trivial ones (most of them): until then it is empty and
    /// [`WEq::display`] renders it from the flat equation.
    pub text: String,
    pub loc: Loc,
    /// The flat equation this one is, or was differentiated from.
    pub flat: Option<usize>,
}

impl WEq {
    /// The display text, rendered from the flat equation while `text` is not written yet.
    fn display<'a>(&'a self, flat: &FlatModel) -> Cow<'a, str> {
        match self.flat {
            Some(i) if self.text.is_empty() => Cow::Owned(flat_text(flat, &flat.equations[i])),
            _ => Cow::Borrowed(&self.text),
        }
    }
}

/// Lowers a flat model. See the module contract.
pub fn lower_model(flat: &FlatModel) -> Result<(DaeSystem, StructuralReport), Vec<Diagnostic>> {
    let mut report = StructuralReport::default();
    let mut wvars: Vec<WVar> = flat
        .variables
        .values()
        .map(|v| WVar {
            name: v.name.clone(),
            kind: v.kind,
            ty: v.ty,
            start: None,
            fixed: v
                .fixed
                .unwrap_or(matches!(v.kind, VarKind::Parameter | VarKind::Constant)),
            nominal: 1.0,
            unit: v.unit.clone(),
            state_select: v.state_select,
            value: v.value,
            structural: v.structural,
            flow: v.flow,
            loc: v.loc,
        })
        .collect();
    // attribute values (parameter expressions)
    let values: Vec<Option<f64>> = wvars.iter().map(|v| v.value).collect();
    let eval = |e: &Expr| -> Option<f64> {
        let e = simplify(e.clone().map(&mut |n| match n {
            Expr::Var(v) => values[v].map(Expr::Const).unwrap_or(Expr::Var(v)),
            o => o,
        }));
        e.as_const()
    };
    for (i, v) in flat.variables.values().enumerate() {
        wvars[i].start = v.start.as_ref().and_then(eval);
        wvars[i].nominal = v
            .nominal
            .as_ref()
            .and_then(eval)
            .map(f64::abs)
            .filter(|x| *x > 0.0)
            .unwrap_or(1.0);
    }
    // constants and structural parameters are folded
    let fold = |e: Expr| -> Expr {
        simplify(e.map(&mut |n| match n {
            Expr::Var(v)
                if matches!(flat.var(v).kind, VarKind::Constant)
                    || (flat.var(v).structural && flat.var(v).kind == VarKind::Parameter) =>
            {
                flat.var(v).value.map(Expr::Const).unwrap_or(Expr::Var(v))
            }
            o => o,
        }))
    };
    let mut diags = vec![];
    // continuous and discrete equations
    let mut eqs: Vec<WEq> = vec![];
    let mut discrete: Vec<(VarId, Expr, Loc)> = vec![];
    let is_discrete =
        |e: &Expr| matches!(e, Expr::Var(v) if flat.var(*v).kind == VarKind::Discrete);
    for (i, e) in flat.equations.iter().enumerate() {
        let (lhs, rhs) = (fold(e.lhs.clone()), fold(e.rhs.clone()));
        if is_discrete(&lhs) {
            if let Expr::Var(v) = lhs {
                discrete.push((v, rhs, e.loc));
                continue;
            }
        }
        if is_discrete(&rhs) && !lhs.any_var(|v| flat.var(v).kind == VarKind::Discrete) {
            if let Expr::Var(v) = rhs {
                discrete.push((v, lhs, e.loc));
                continue;
            }
        }
        let expr = simplify(Expr::sub(lhs, rhs));
        let has_unknown =
            expr.any_var(|v| flat.var(v).kind == VarKind::Continuous) || expr.has_der();
        if !has_unknown {
            let discrete_vars: Vec<String> = expr
                .vars()
                .into_iter()
                .filter(|v| flat.var(*v).kind == VarKind::Discrete)
                .map(|v| flat.var(v).name.clone())
                .collect();
            if !discrete_vars.is_empty() {
                diags.push(
                    Diagnostic::error(codes::DISCRETE, format!("the discrete equation `{}` must have a discrete variable alone on one side", flat_text(flat, e)))
                        .with_primary(e.loc, "cannot be solved for a discrete variable")
                        .with_hint(format!("write it as `{} = ...`", discrete_vars[0])),
                );
                continue;
            }
        }
        eqs.push(WEq {
            expr,
            text: String::new(),
            loc: e.loc,
            flat: Some(i),
        });
    }
    let n_flat = wvars.len();
    let unknowns_before = wvars
        .iter()
        .filter(|v| v.kind == VarKind::Continuous)
        .count();
    report.stage("flat", unknowns_before, eqs.len());
    // der() of expressions
    for eq in &mut eqs {
        match expand_der(&mut eq.expr, &wvars) {
            Ok(()) => {}
            Err(m) => diags.push(
                Diagnostic::error(codes::INDEX_REDUCTION, m)
                    .with_primary(eq.loc, "in this equation"),
            ),
        }
    }
    // balance, with der(x) counted as x, before anything is eliminated: names the culprits
    if let Err(d) = balance_check(&eqs, &wvars, flat) {
        return Err(vec![d]);
    }
    // alias elimination, then the texts of the equations that remain
    let aliases = alias::eliminate(&mut wvars, &mut eqs);
    for eq in &mut eqs {
        eq.text = eq.display(flat).into_owned();
    }
    let alias_subst = |e: Expr| simplify(alias::substitute(e, &aliases));
    for d in &mut discrete {
        d.1 = alias_subst(d.1.clone());
    }
    let n_unknown = (0..n_flat)
        .filter(|&v| wvars[v].kind == VarKind::Continuous && !aliases.contains_key(&v))
        .count();
    report.stage("alias", n_unknown, eqs.len());
    report.aliases = aliases.len();
    if !diags.is_empty() {
        return Err(diags);
    }

    // ---- structure: working index <-> structural index
    let mut w_to_s = DenseIndex::default();
    let mut s_to_w: Vec<usize> = vec![];
    for (v, wv) in wvars.iter().enumerate().take(n_flat) {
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
        wvars: &mut wvars,
        eqs: &mut eqs,
        w_to_s: &mut w_to_s,
        s_to_w: &mut s_to_w,
    };
    let n_eqs_before = s.n_eqs();
    let matching = structure::pantelides(&mut s, &mut hooks, structure::DEFAULT_MAX_ITERS);
    let matching = match matching {
        Ok(m) => m,
        Err(e) => return Err(vec![structural_diagnostic(&e, &eqs, &wvars, &s_to_w)]),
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
        Err(e) => return Err(vec![structural_diagnostic(&e, &eqs, &wvars, &s_to_w)]),
    };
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
    let blt_incidence = |e: &Expr| -> Vec<usize> {
        let mut out = vec![];
        e.walk(&mut |n| match n {
            Expr::Der(inner) => {
                if let Expr::Var(v) = **inner {
                    if let Some(i) = u_index.get(v) {
                        out.push(i);
                    }
                }
            }
            Expr::Var(v) if !is_state(*v) => {
                if let Some(i) = u_index.get(*v) {
                    out.push(i);
                }
            }
            _ => {}
        });
        out.sort();
        out.dedup();
        out
    };
    let g2 = BipartiteGraph::from_incidence(
        unknowns.len(),
        residuals.iter().map(|e| blt_incidence(&e.expr)).collect(),
    );
    let m2 = structure::maximum_matching(&g2, |_, _| true);
    if let Err(e) = structure::check_balance(&g2, &m2) {
        let map: Vec<usize> = unknowns.clone();
        return Err(vec![structural_diagnostic(&e, &residuals, &wvars, &map)]);
    }
    let blocks = structure::blt(&g2, &m2);
    let mut assignments: Vec<(usize, Expr)> = vec![];
    let mut ida_eqs: Vec<usize> = vec![];
    let mut ida_vars: Vec<usize> = vec![];
    // a state stands for its derivative in the blocks
    let block_name = |w: usize| {
        if is_state(w) {
            format!("der({})", wvars[w].name)
        } else {
            wvars[w].name.clone()
        }
    };
    let solved_line = |indent: &str, w: usize, x: &Expr, from: &str| {
        let value = WorkingDisplay {
            expr: x,
            wvars: &wvars,
            tables: &flat.tables,
        };
        solved_text(indent, &wvars[w].name, value, from)
    };
    for b in &blocks {
        match b {
            BltBlock::Scalar { eq, var } => {
                let w = unknowns[*var];
                let solved = if is_state(w) {
                    None
                } else {
                    solve_for(&residuals[*eq].expr, &Expr::Var(w))
                };
                match solved {
                    Some(x) => {
                        report
                            .blocks
                            .push(solved_line("", w, &x, &residuals[*eq].text));
                        assignments.push((w, x));
                    }
                    None => {
                        report.blocks.push(format!(
                            "solve {} from {}",
                            block_name(w),
                            residuals[*eq].text
                        ));
                        ida_eqs.push(*eq);
                        ida_vars.push(w);
                    }
                }
            }
            BltBlock::AlgebraicLoop { eqs: es, vars } => {
                let shown: Vec<String> = vars.iter().map(|v| block_name(unknowns[*v])).collect();
                report.blocks.push(format!(
                    "loop of {} equations in {}",
                    es.len(),
                    shown.join(", ")
                ));
                // tearing: equations with constant or parameter coefficients are solved in
                // turn; the rest stays with IDA
                let solvable = |e: usize, v: usize| {
                    let w = unknowns[v];
                    !is_state(w) && parameter_coefficient(&residuals[e].expr, w, &wvars)
                };
                let torn =
                    structure::tear(es, vars, |e| blt_incidence(&residuals[e].expr), solvable);
                for &(e, v) in &torn.inner {
                    let w = unknowns[v];
                    match solve_for(&residuals[e].expr, &Expr::Var(w)) {
                        Some(x) => {
                            report
                                .blocks
                                .push(solved_line("  ", w, &x, &residuals[e].text));
                            assignments.push((w, x));
                        }
                        None => {
                            ida_eqs.push(e);
                            ida_vars.push(w);
                        }
                    }
                }
                let iterated: Vec<String> = torn
                    .tearing
                    .iter()
                    .map(|v| block_name(unknowns[*v]))
                    .collect();
                report
                    .blocks
                    .push(format!("  iterated by IDA: {}", iterated.join(", ")));
                ida_eqs.extend(torn.residuals.iter().copied());
                ida_vars.extend(torn.tearing.iter().map(|v| unknowns[*v]));
            }
        }
    }
    report.stage(
        "reduced",
        ida_vars.len() + assignments.len(),
        residuals.len(),
    );
    report.stage("ida", ida_vars.len(), ida_eqs.len());

    // ---- the DAE's own variable table
    let mut dae = DaeSystem {
        name: flat.name.clone(),
        tables: flat.tables.clone(),
        experiment: flat.experiment,
        vendor_annotation: flat.vendor_annotation.clone(),
        ..Default::default()
    };
    let mut new_id = DenseIndex::default();
    let mut add = |dae: &mut DaeSystem, w: usize, role: VarRole| {
        let v = &wvars[w];
        new_id.insert(w, dae.variables.len());
        let start = match role {
            VarRole::Parameter => v.value.or(v.start).unwrap_or(0.0),
            _ => v.start.unwrap_or(0.0),
        };
        dae.variables.push(DaeVariable {
            name: v.name.clone(),
            role,
            ty: v.ty,
            start,
            nominal: v.nominal,
            unit: v.unit.clone(),
        });
    };
    for &w in &ida_vars {
        add(
            &mut dae,
            w,
            if is_state(w) {
                VarRole::State
            } else {
                VarRole::Algebraic
            },
        );
    }
    for (w, _) in &assignments {
        add(&mut dae, *w, VarRole::Observed);
    }
    for (w, wv) in wvars.iter().enumerate().take(n_flat) {
        match wv.kind {
            VarKind::Discrete if !aliases.contains_key(&w) => add(&mut dae, w, VarRole::Discrete),
            VarKind::Parameter if !wv.structural => add(&mut dae, w, VarRole::Parameter),
            _ => {}
        }
    }
    // unknowns that occur in no equation are reported by check_balance; everything else is mapped
    let remap = |e: Expr, new_id: &DenseIndex| -> Expr {
        e.map(&mut |n| match n {
            Expr::Var(v) => match new_id.get(v) {
                Some(i) => Expr::Var(i),
                None => wvars[v]
                    .value
                    .map(Expr::Const)
                    .unwrap_or(Expr::Const(f64::NAN)),
            },
            Expr::Pre(v) => match new_id.get(v) {
                Some(i) => Expr::Pre(i),
                None => Expr::Const(f64::NAN),
            },
            o => o,
        })
    };
    if ida_vars.is_empty() {
        // IDA needs at least one unknown: der($dummy) = 0, as Modelica tools do
        let id = dae.variables.len();
        dae.variables.push(DaeVariable {
            name: crate::dae::DUMMY_STATE.into(),
            role: VarRole::State,
            ty: ScalarType::Real,
            start: 0.0,
            nominal: 1.0,
            unit: None,
        });
        dae.unknowns.push(Unknown {
            var: id,
            differential: true,
        });
        dae.residuals.push(Residual {
            expr: Expr::Der(Box::new(Expr::Var(id))),
            text: format!("der({}) = 0", crate::dae::DUMMY_STATE),
            loc: Loc::default(),
        });
        dae.initial_equations.push(Residual {
            expr: Expr::Var(id),
            text: format!("{} = 0", crate::dae::DUMMY_STATE),
            loc: Loc::default(),
        });
    }
    for &e in &ida_eqs {
        let r = &mut residuals[e];
        dae.residuals.push(Residual {
            expr: simplify(remap(
                std::mem::replace(&mut r.expr, Expr::Const(0.0)),
                &new_id,
            )),
            text: std::mem::take(&mut r.text),
            loc: r.loc,
        });
    }
    for &w in &ida_vars {
        dae.unknowns.push(Unknown {
            var: new_id[w],
            differential: is_state(w),
        });
    }
    for (w, x) in assignments {
        dae.assignments.push(Assignment {
            var: new_id[w],
            expr: simplify(remap(x, &new_id)),
        });
    }
    // discrete equations in dependency order
    let mut disc: Vec<(usize, Expr)> = discrete
        .into_iter()
        .map(|(v, e, _)| {
            (
                new_id.get(v).unwrap_or(usize::MAX),
                simplify(remap(e, &new_id)),
            )
        })
        .collect();
    disc.retain(|(v, _)| *v != usize::MAX);
    dae.discrete_equations = topo_sort(disc)
        .into_iter()
        .map(|(var, expr)| Assignment { var, expr })
        .collect();
    // when clauses
    let mut reinit_diags = vec![];
    for w in &flat.when_clauses {
        let mut c = w.clone();
        for b in &mut c.branches {
            b.condition = simplify(remap(alias_subst(fold(b.condition.clone())), &new_id));
            for st in &mut b.statements {
                match st {
                    WhenStatement::Assign { var, value, .. } => {
                        *value = simplify(remap(alias_subst(fold(value.clone())), &new_id));
                        *var = new_id.get(*var).unwrap_or(*var);
                    }
                    WhenStatement::Reinit { var, value, loc } => {
                        let x = alias_subst(fold(value.clone()));
                        match reinit_target(*var, x, &wvars, &aliases, &is_state) {
                            Ok((state, x)) => {
                                *value = simplify(remap(x, &new_id));
                                *var = new_id[state];
                            }
                            Err(why) => reinit_diags.push(
                                Diagnostic::error(
                                    codes::REINIT,
                                    format!(
                                        "reinit needs a state; `{}` {why}",
                                        wvars[*var].name
                                    ),
                                )
                                .with_primary(*loc, "in this reinit")
                                .with_hint(
                                    "reinit a variable that appears differentiated, der(x), \
                                     and is selected as a state (stateSelect = StateSelect.always \
                                     keeps it one)",
                                ),
                            ),
                        }
                    }
                    WhenStatement::Assert(a) => {
                        a.condition =
                            simplify(remap(alias_subst(fold(a.condition.clone())), &new_id))
                    }
                    WhenStatement::Terminate { .. } => {}
                }
            }
        }
        dae.when_clauses.push(c);
    }
    if !reinit_diags.is_empty() {
        return Err(reinit_diags);
    }
    for a in &flat.assertions {
        let mut a = a.clone();
        a.condition = simplify(remap(alias_subst(fold(a.condition.clone())), &new_id));
        dae.assertions.push(a);
    }
    // parameter bindings
    let mut pb = vec![];
    for w in 0..n_flat {
        if wvars[w].kind == VarKind::Parameter && !wvars[w].structural {
            // the working table's first variables are the flat model's
            if let Some(b) = &flat.var(w).binding {
                let b = fold(b.clone());
                if b.as_const().is_none() {
                    pb.push((new_id[w], remap(b, &new_id)));
                }
            }
        }
    }
    dae.parameter_bindings = topo_sort(pb)
        .into_iter()
        .map(|(var, expr)| Assignment { var, expr })
        .collect();
    // initial equations: written ones, then fixed start values
    let der_map = |e: Expr| -> Result<Expr, String> {
        let mut err = None;
        let out = e.map(&mut |n| match n {
            Expr::Der(inner) => match *inner {
                Expr::Var(v) if is_state(v) => Expr::Der(Box::new(Expr::Var(v))),
                Expr::Var(v) => match der_of.get(v) {
                    Some(dv) => Expr::Var(dv),
                    None => {
                        err = Some(format!(
                            "der({}) does not occur in the model equations",
                            wvars[v].name
                        ));
                        Expr::Const(0.0)
                    }
                },
                o => Expr::Der(Box::new(o)),
            },
            o => o,
        });
        match err {
            Some(m) => Err(m),
            None => Ok(out),
        }
    };
    let mut init_diags = vec![];
    for e in &flat.initial_equations {
        let text = flat_text(flat, e);
        let mut x = fold(Expr::sub(e.lhs.clone(), e.rhs.clone()));
        let r = expand_der(&mut x, &wvars).and_then(|()| der_map(alias_subst(x)));
        match r {
            Ok(x) => dae.initial_equations.push(Residual {
                expr: simplify(remap(x, &new_id)),
                text,
                loc: e.loc,
            }),
            Err(m) => init_diags.push(
                Diagnostic::error(codes::INITIAL, m)
                    .with_primary(e.loc, "in this initial equation"),
            ),
        }
    }
    for (w, v) in wvars.iter().enumerate().take(n_flat) {
        if v.kind == VarKind::Continuous && v.fixed {
            let start = v.start.unwrap_or(0.0);
            let x = alias_subst(Expr::Var(w));
            let expr = simplify(remap(Expr::sub(x, Expr::Const(start)), &new_id));
            if expr.as_const().is_some() {
                continue; // an alias of a constant: nothing to initialise
            }
            dae.initial_equations.push(Residual {
                expr,
                text: format!(
                    "{} = {} (fixed start)",
                    v.name,
                    crate::expr::fmt_number(start)
                ),
                loc: v.loc,
            });
        }
    }
    if !init_diags.is_empty() {
        return Err(init_diags);
    }
    // the initial system: start values for missing initial conditions, surplus ones named
    let init = initial::analyse(&dae);
    let mut decl = vec![Loc::default(); dae.variables.len()];
    for w in 0..n_flat {
        if let Some(i) = new_id.get(w) {
            decl[i] = wvars[w].loc;
        }
    }
    for &i in &init.surplus {
        let r = &dae.initial_equations[i];
        report.surplus_initial.push((r.text.clone(), r.loc));
    }
    for &i in &init.defaulted {
        let var = dae.unknowns[i].var;
        let v = &dae.variables[var];
        report
            .defaulted_starts
            .push((v.name.clone(), v.start, decl[var]));
        dae.initial_equations.push(Residual {
            expr: Expr::sub(Expr::Var(var), Expr::Const(v.start)),
            text: format!(
                "{} = {} (start value, not fixed)",
                v.name,
                crate::expr::fmt_number(v.start)
            ),
            loc: decl[var],
        });
    }
    // aliases for output
    for (w, a) in &aliases {
        let target = a.var.and_then(|r| new_id.get(r));
        dae.aliases.push(crate::dae::Alias {
            name: wvars[*w].name.clone(),
            var: target,
            scale: if target.is_some() { a.scale } else { 0.0 },
            offset: a.offset,
        });
    }
    // names are unique, so an unstable sort gives the one order
    dae.aliases.sort_unstable_by(|a, b| a.name.cmp(&b.name));
    conditions::extract(&mut dae);
    Ok((dae, report))
}

/// The state that `reinit(var, value)` sets and the value it gets: `var` itself if it is a
/// state, the state it is an alias of (`var = scale·state + offset`, so the state gets
/// `(value - offset)/scale`), or why there is none.
fn reinit_target(
    var: usize,
    value: Expr,
    wvars: &[WVar],
    aliases: &HashMap<usize, alias::AliasOf>,
    is_state: &dyn Fn(usize) -> bool,
) -> Result<(usize, Expr), String> {
    let kind = |w: usize| match wvars[w].kind {
        VarKind::Parameter => "is a parameter",
        VarKind::Constant => "is a constant",
        VarKind::Discrete => "is a discrete variable",
        VarKind::Continuous => "is algebraic (no selected state)",
    };
    if wvars[var].kind != VarKind::Continuous {
        return Err(kind(var).to_string());
    }
    match aliases.get(&var) {
        None if is_state(var) => Ok((var, value)),
        None => Err(kind(var).to_string()),
        Some(a) => match a.var {
            Some(s) if is_state(s) && a.scale != 0.0 => Ok((
                s,
                Expr::div(Expr::sub(value, Expr::Const(a.offset)), Expr::Const(a.scale)),
            )),
            Some(s) => Err(format!(
                "is an alias of `{}`, which is algebraic (no selected state)",
                wvars[s].name
            )),
            None => Err("is an alias of a constant".to_string()),
        },
    }
}

/// The text `lhs = rhs` of a flat equation, with flat variable names.
fn flat_text(flat: &FlatModel, e: &crate::flat::FlatEquation) -> String {
    let f = |v: usize| flat_name(flat, v);
    let show = |e| ExprDisplay {
        expr: e,
        names: &f,
        tables: &flat.tables,
    };
    let mut text = String::with_capacity(64);
    // writing into a String cannot fail
    let _ = write!(text, "{} = {}", show(&e.lhs), show(&e.rhs));
    text
}

/// The report line `name := value    // from equation` of a solved block, after `indent`.
fn solved_text(indent: &str, name: &str, value: WorkingDisplay<'_>, from: &str) -> String {
    let mut text = String::with_capacity(indent.len() + 2 * name.len() + from.len() + 16);
    // writing into a String cannot fail
    let _ = write!(text, "{indent}{name} := {value}    // from {from}");
    text
}

/// The name of flat variable `v` (`v7` for an index out of range).
fn flat_name(flat: &FlatModel, v: VarId) -> Cow<'_, str> {
    flat.variables.get_index(v).map_or_else(
        || Cow::Owned(format!("v{v}")),
        |(k, _)| Cow::Borrowed(k.as_str()),
    )
}

/// Whether `eq` is linear in variable `w` with a coefficient made of constants and
/// parameters only, which cannot vanish while the model runs (unless a parameter is zero).
fn parameter_coefficient(eq: &Expr, w: usize, wvars: &[WVar]) -> bool {
    let a = crate::expr::partial(eq, &Expr::Var(w));
    if a.as_const() == Some(0.0) {
        return false;
    }
    let mut ok = true;
    a.walk(&mut |n| match n {
        Expr::Var(v) => ok &= wvars.get(*v).is_some_and(|x| x.kind == VarKind::Parameter),
        Expr::Const(_) | Expr::Binary(..) | Expr::Neg(_) | Expr::Call(..) => {}
        _ => ok = false,
    });
    ok
}

/// An expression displayed with the names of the working table (`v7` for an index out of range).
struct WorkingDisplay<'a> {
    expr: &'a Expr,
    wvars: &'a [WVar],
    tables: &'a [crate::expr::Table],
}

impl std::fmt::Display for WorkingDisplay<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names = |v: usize| {
            self.wvars.get(v).map_or_else(
                || Cow::Owned(format!("v{v}")),
                |w| Cow::Borrowed(w.name.as_str()),
            )
        };
        let shown = ExprDisplay {
            expr: self.expr,
            names: &names,
            tables: self.tables,
        };
        std::fmt::Display::fmt(&shown, f)
    }
}

/// Sorts assignments so that each uses only variables assigned before it (stable otherwise).
fn topo_sort(items: Vec<(usize, Expr)>) -> Vec<(usize, Expr)> {
    let defined: HashMap<usize, usize> = items
        .iter()
        .enumerate()
        .map(|(i, (v, _))| (*v, i))
        .collect();
    let mut state = vec![0u8; items.len()];
    let mut order = vec![];
    for start in 0..items.len() {
        if state[start] != 0 {
            continue;
        }
        let mut stack = vec![(start, 0usize)];
        state[start] = 1;
        while let Some((i, k)) = stack.pop() {
            let deps: Vec<usize> = items[i]
                .1
                .vars()
                .into_iter()
                .filter_map(|v| defined.get(&v).copied())
                .filter(|&j| j != i)
                .collect();
            if k < deps.len() {
                stack.push((i, k + 1));
                let j = deps[k];
                if state[j] == 0 {
                    state[j] = 1;
                    stack.push((j, 0));
                }
            } else {
                state[i] = 2;
                order.push(i);
            }
        }
    }
    let mut slots: Vec<Option<(usize, Expr)>> = items.into_iter().map(Some).collect();
    order.into_iter().filter_map(|i| slots[i].take()).collect()
}

/// Replaces `der(e)` of expressions by the chain rule, leaving `der(x)` of variables, and
/// simplifies. Only the chain rule can fail; then `e` is left as it was.
fn expand_der(e: &mut Expr, wvars: &[WVar]) -> Result<(), String> {
    let mut chain_rule = false;
    e.walk(&mut |n| {
        chain_rule |=
            matches!(n, Expr::Der(inner) if !matches!(**inner, Expr::Var(_) | Expr::Const(_)))
    });
    // without the chain rule nothing can fail, and the expression is rewritten where it is
    let mut out = if chain_rule {
        e.clone()
    } else {
        std::mem::replace(e, Expr::Const(0.0))
    };
    let mut err = None;
    out.map_in_place(&mut |n| match n {
        Expr::Der(inner) => match *inner {
            Expr::Var(v) if wvars[v].kind == VarKind::Continuous => Expr::Der(inner),
            Expr::Var(_) => Expr::Const(0.0),
            Expr::Const(_) => Expr::Const(0.0),
            other => match time_derivative(&other, &mut |v| match wvars[v].kind {
                VarKind::Continuous => Expr::Der(Box::new(Expr::Var(v))),
                _ => Expr::Const(0.0),
            }) {
                Ok(x) => x,
                Err(m) => {
                    err = Some(format!(
                        "{m}: write an auxiliary variable for the inner derivative"
                    ));
                    Expr::Const(0.0)
                }
            },
        },
        o => o,
    });
    match err {
        Some(m) => Err(m),
        None => {
            *e = simplify(out);
            Ok(())
        }
    }
}

/// A map from working-variable indices to the indices of another table (structural indices,
/// IDA unknowns, DAE variables), stored by position: working indices are dense.
#[derive(Debug, Clone, Default)]
struct DenseIndex(Vec<Option<usize>>);

impl DenseIndex {
    /// The index of working variable `w`, if it has one.
    fn get(&self, w: usize) -> Option<usize> {
        self.0.get(w).copied().flatten()
    }

    /// The (working variable, index) pairs, by increasing working variable.
    fn entries(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.0
            .iter()
            .enumerate()
            .filter_map(|(w, i)| i.map(|i| (w, i)))
    }

    /// Gives working variable `w` the index `i`.
    fn insert(&mut self, w: usize, i: usize) {
        if self.0.len() <= w {
            self.0.resize(w + 1, None);
        }
        self.0[w] = Some(i);
    }
}

impl std::ops::Index<usize> for DenseIndex {
    type Output = usize;

    /// The index of `w`, which must have one (as for a map's index).
    fn index(&self, w: usize) -> &usize {
        match &self.0[w] {
            Some(i) => i,
            None => panic!("working variable {w} has no index"),
        }
    }
}

/// Maps working variables to structural indices in place, dropping those without one.
fn to_structural(vars: &mut Vec<usize>, w_to_s: &DenseIndex) {
    vars.retain_mut(|v| match w_to_s.get(*v) {
        Some(s) => {
            *v = s;
            true
        }
        None => false,
    });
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

/// Checks that the equations can determine the continuous unknowns (a derivative counting as
/// its variable) and, where not, names the over- and under-determined parts.
fn balance_check(eqs: &[WEq], wvars: &[WVar], flat: &FlatModel) -> Result<(), Diagnostic> {
    let unknowns: Vec<usize> = (0..wvars.len())
        .filter(|&v| wvars[v].kind == VarKind::Continuous)
        .collect();
    let mut index = DenseIndex::default();
    for (i, &v) in unknowns.iter().enumerate() {
        index.insert(v, i);
    }
    let inc: Vec<Vec<usize>> = eqs
        .iter()
        .map(|e| {
            e.expr
                .vars()
                .into_iter()
                .chain(e.expr.der_vars())
                .filter_map(|v| index.get(v))
                .collect()
        })
        .collect();
    let g = BipartiteGraph::from_incidence(unknowns.len(), inc);
    let m = structure::maximum_matching(&g, |_, _| true);
    if m.eq_to_var.iter().all(Option::is_some) && m.var_to_eq.iter().all(Option::is_some) {
        return Ok(());
    }
    let dm = structure::dulmage_mendelsohn(&g, &m);
    let name = |v: &usize| format!("`{}`", wvars[unknowns[*v]].name);
    let eq_text = |e: &usize| format!("`{}`", eqs[*e].display(flat));
    let join = |items: Vec<String>| match items.len() {
        0 => String::new(),
        1 => items[0].clone(),
        _ => format!(
            "{} and {}",
            items[..items.len() - 1].join(", "),
            items[items.len() - 1]
        ),
    };
    let mut parts = vec![];
    if !dm.over_eqs.is_empty() {
        let verb = if dm.over_eqs.len() == 2 {
            "both determine"
        } else if dm.over_eqs.len() == 1 {
            "determines"
        } else {
            "all determine"
        };
        let what = if dm.over_vars.is_empty() {
            "nothing: they contain no unknown".to_string()
        } else {
            join(dm.over_vars.iter().map(name).collect())
        };
        parts.push(format!(
            "{} {verb} {what}",
            join(dm.over_eqs.iter().map(eq_text).collect())
        ));
    }
    let unmatched_under: Vec<usize> = dm
        .under_vars
        .iter()
        .copied()
        .filter(|v| m.var_to_eq[*v].is_none())
        .collect();
    if !dm.under_vars.is_empty() {
        let shown = if unmatched_under.is_empty() {
            &dm.under_vars
        } else {
            &unmatched_under
        };
        parts.push(format!(
            "no equation determines {}",
            join(shown.iter().map(name).collect())
        ));
    }
    let code = match (dm.over_eqs.is_empty(), dm.under_vars.is_empty()) {
        (false, true) => codes::OVER_DETERMINED,
        (true, false) => codes::UNDER_DETERMINED,
        _ => codes::SINGULAR,
    };
    let mut d = Diagnostic::error(code, parts.join("; "));
    let mut first = true;
    for e in &dm.over_eqs {
        let msg = eqs[*e].display(flat).into_owned();
        d = if first {
            d.with_primary(eqs[*e].loc, msg)
        } else {
            d.with_secondary(eqs[*e].loc, msg)
        };
        first = false;
    }
    let shown_under = if unmatched_under.is_empty() {
        dm.under_vars.clone()
    } else {
        unmatched_under
    };
    for v in shown_under.iter().take(12) {
        let w = &wvars[unknowns[*v]];
        let msg = format!("`{}` declared here", w.name);
        d = if first {
            d.with_primary(w.loc, msg)
        } else {
            d.with_secondary(w.loc, msg)
        };
        first = false;
    }
    let hint = match code {
        codes::OVER_DETERMINED => "remove one of these equations, or declare the variable they should determine",
        codes::UNDER_DETERMINED => "add an equation for each of these variables (an unconnected input needs a value)",
        _ => "some equations determine the same variables while others have none: move one equation's job to the free variable",
    };
    Err(d.with_hint(hint))
}

/// Renders a structural error with the names and locations of its equations and variables.
fn structural_diagnostic(
    e: &StructuralError,
    eqs: &[WEq],
    wvars: &[WVar],
    map: &[usize],
) -> Diagnostic {
    let vname = |v: &usize| {
        map.get(*v)
            .map(|w| wvars[*w].name.clone())
            .unwrap_or_else(|| format!("#{v}"))
    };
    let list_vars = |vs: &[usize]| {
        vs.iter()
            .map(|v| format!("`{}`", vname(v)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let eq_desc = |i: &usize| {
        eqs.get(*i)
            .map(|e| format!("`{}`", e.text))
            .unwrap_or_else(|| format!("#{i}"))
    };
    let with_eqs = |mut d: Diagnostic, es: &[usize]| {
        for (k, i) in es.iter().enumerate().take(12) {
            if let Some(e) = eqs.get(*i) {
                d = if k == 0 {
                    d.with_primary(e.loc, e.text.clone())
                } else {
                    d.with_secondary(e.loc, e.text.clone())
                };
            }
        }
        d
    };
    let with_vars = |mut d: Diagnostic, vs: &[usize], primary: bool| {
        for (k, v) in vs.iter().enumerate().take(12) {
            if let Some(w) = map.get(*v) {
                let msg = format!("`{}` declared here", wvars[*w].name);
                d = if k == 0 && primary {
                    d.with_primary(wvars[*w].loc, msg)
                } else {
                    d.with_secondary(wvars[*w].loc, msg)
                };
            }
        }
        d
    };
    match e {
        StructuralError::OverDetermined { eqs: es, vars } => {
            let names: Vec<String> = es.iter().map(eq_desc).collect();
            let d = Diagnostic::error(
                codes::OVER_DETERMINED,
                format!(
                    "too many equations: {} all determine {} ({} equations for {} variables)",
                    names.join(" and "),
                    if vars.is_empty() {
                        "no unknown".to_string()
                    } else {
                        list_vars(vars)
                    },
                    es.len(),
                    vars.len()
                ),
            );
            with_eqs(d, es).with_hint("remove one of these equations or declare one more variable")
        }
        StructuralError::UnderDetermined { eqs: es, vars } => {
            let d = Diagnostic::error(
                codes::UNDER_DETERMINED,
                format!("too few equations: no equation determines {} ({} variables, {} equations in this part)", list_vars(vars), vars.len(), es.len()),
            );
            let d = with_vars(d, vars, true);
            with_eqs(d, es).with_hint(
                "add an equation for each of these variables, or connect the unconnected inputs",
            )
        }
        StructuralError::Singular { eqs: es, vars } => {
            let names: Vec<String> = es.iter().map(eq_desc).collect();
            let d = Diagnostic::error(
                codes::SINGULAR,
                format!(
                    "structurally singular: the equations {} cannot determine {}",
                    names.join(", "),
                    list_vars(vars)
                ),
            );
            with_vars(with_eqs(d, es), vars, false)
                .with_hint("some equations determine the same variables while others have none")
        }
        StructuralError::NeedsDynamicStateSelection { eqs: es, vars } => {
            let d = Diagnostic::error(
                codes::DYNAMIC_STATE_SELECTION,
                format!("the states {} (stateSelect = always) are tied by constraints and cannot all be states; this would need dynamic state selection, which hmcc does not do", list_vars(vars)),
            );
            with_vars(with_eqs(d, es), vars, false).with_hint("use stateSelect = StateSelect.prefer on these variables, or always on only one of them")
        }
        other => Diagnostic::error(
            codes::INDEX_REDUCTION,
            format!("index reduction failed: {other}"),
        ),
    }
}
