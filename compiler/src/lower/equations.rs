//! Pass 2, equations: the flat equations as residuals of the working system. Constants are
//! folded; an equation with a discrete variable alone on one side becomes a discrete
//! assignment; `der()` of expressions is expanded by the chain rule.

use super::attributes::fold;
use super::codes;
use super::working::{flat_text, WEq, WVar};
use super::StructuralReport;
use crate::expr::{simplify, time_derivative, Expr, VarId};
use crate::flat::{FlatModel, VarKind, WhenStatement};
use hmcc_lang::{Diagnostic, Loc};

/// A discrete equation `var = expr` outside `when`, with its source.
pub(super) type DiscreteEquation = (VarId, Expr, Loc);

/// The equations of the working system, before alias elimination.
pub(super) struct Equations {
    /// Residuals of the continuous part.
    pub eqs: Vec<WEq>,
    /// Discrete equations, solved for their variable.
    pub discrete: Vec<DiscreteEquation>,
    /// Errors found, reported once the balance check has passed (it names the larger problem).
    pub diags: Vec<Diagnostic>,
}

/// The discrete equations so far: the variables they determine (with where), the errors,
/// and the equations.
type DiscreteSink<'a> = (
    &'a mut rustc_hash::FxHashMap<VarId, Loc>,
    &'a mut Vec<Diagnostic>,
    &'a mut Vec<DiscreteEquation>,
);

/// Records `var = value` (at `loc`) as the discrete equation of `var`; a second one for the
/// same variable is an error.
fn take_discrete(
    flat: &FlatModel,
    (defined, diags, discrete): DiscreteSink<'_>,
    (v, value, loc): DiscreteEquation,
) {
    if let Some(first) = defined.insert(v, loc) {
        diags.push(
            Diagnostic::error(
                codes::OVER_DETERMINED,
                format!(
                    "the discrete variable `{}` has two equations",
                    flat.var(v).name
                ),
            )
            .with_primary(loc, "a second equation")
            .with_secondary(first, "the first equation")
            .with_hint("remove one of them"),
        );
    }
    discrete.push((v, value, loc));
}

/// Orients the equations `a = b` between two discrete variables (connections of Boolean or
/// Integer signals): in each set of variables joined by such equations, the variable that
/// another equation or a `when` clause determines is the source, and every alias equation
/// determines the variable farther from it. Returns equation index -> (determined, source);
/// sets without such a variable are left to the general rule (the left side is determined).
fn orient_discrete_aliases(
    flat: &FlatModel,
    when_assigned: &rustc_hash::FxHashMap<VarId, Loc>,
) -> rustc_hash::FxHashMap<usize, (VarId, VarId)> {
    let discrete = |e: &Expr| match e {
        Expr::Var(v) if flat.var(*v).kind == VarKind::Discrete => Some(*v),
        _ => None,
    };
    let mut edges: rustc_hash::FxHashMap<VarId, Vec<(usize, VarId)>> = Default::default();
    let mut sources: Vec<VarId> = when_assigned.keys().copied().collect();
    for (i, e) in flat.equations.iter().enumerate() {
        match (discrete(&e.lhs), discrete(&e.rhs)) {
            (Some(a), Some(b)) => {
                edges.entry(a).or_default().push((i, b));
                edges.entry(b).or_default().push((i, a));
            }
            (Some(a), None) => sources.push(a),
            _ => {}
        }
    }
    sources.sort_unstable();
    sources.dedup();
    let mut oriented: rustc_hash::FxHashMap<usize, (VarId, VarId)> = Default::default();
    let mut reached: rustc_hash::FxHashSet<VarId> = sources.iter().copied().collect();
    let mut queue: std::collections::VecDeque<VarId> = sources.into_iter().collect();
    while let Some(u) = queue.pop_front() {
        for &(i, v) in edges.get(&u).map_or(&[][..], |x| x.as_slice()) {
            if oriented.contains_key(&i) {
                continue;
            }
            oriented.insert(i, (v, u));
            if reached.insert(v) {
                queue.push_back(v);
            }
        }
    }
    oriented
}

/// Collects the equations of `flat` over the working table `wvars`; records the `flat` stage.
pub(super) fn collect(
    flat: &FlatModel,
    wvars: &[WVar],
    report: &mut StructuralReport,
) -> Equations {
    let mut diags = vec![];
    // continuous and discrete equations
    let mut eqs: Vec<WEq> = vec![];
    let mut discrete: Vec<DiscreteEquation> = vec![];
    // a variable assigned in a `when` clause has its equation there: an equation elsewhere
    // that defines it over-determines it, and one that merely reads it defines something else
    let mut when_assigned: rustc_hash::FxHashMap<VarId, Loc> = Default::default();
    for w in &flat.when_clauses {
        for b in &w.branches {
            for st in &b.statements {
                if let WhenStatement::Assign { var, loc, .. } = st {
                    when_assigned.entry(*var).or_insert(*loc);
                }
            }
        }
    }
    let mut defined: rustc_hash::FxHashMap<VarId, Loc> = Default::default();
    let aliases = orient_discrete_aliases(flat, &when_assigned);
    // discrete variables that an equation has alone on its left side, or that an oriented
    // connection determines: `y = m` with such an `m` on the right determines `y`, not `m`
    let left_defined: rustc_hash::FxHashSet<VarId> = flat
        .equations
        .iter()
        .filter_map(|e| match e.lhs {
            Expr::Var(v) if flat.var(v).kind == VarKind::Discrete => Some(v),
            _ => None,
        })
        .chain(aliases.values().map(|&(to, _)| to))
        .collect();
    let is_discrete = |e: &Expr| {
        matches!(e, Expr::Var(v) if flat.var(*v).kind == VarKind::Discrete
            && !when_assigned.contains_key(v))
    };
    for (i, e) in flat.equations.iter().enumerate() {
        if let Some(&(to, from)) = aliases.get(&i) {
            // `a = b` between discrete variables (a connection of Boolean signals): it
            // determines the side away from the variable that has its own equation
            take_discrete(
                flat,
                (&mut defined, &mut diags, &mut discrete),
                (to, Expr::Var(from), e.loc),
            );
            continue;
        }
        let (lhs, rhs) = (fold(flat, e.lhs.clone()), fold(flat, e.rhs.clone()));
        if let Expr::Var(v) = lhs {
            if let Some(at) = when_assigned.get(&v) {
                if flat.var(v).kind == VarKind::Discrete {
                    diags.push(
                        Diagnostic::error(
                            codes::OVER_DETERMINED,
                            format!(
                                "`{}` is assigned in a `when` clause and by this equation",
                                flat.var(v).name
                            ),
                        )
                        .with_primary(e.loc, "a second equation for the variable")
                        .with_secondary(*at, "assigned here at events")
                        .with_hint("keep one of the two; a variable assigned in `when` keeps its value between events"),
                    );
                    continue;
                }
            }
        }
        if is_discrete(&lhs) {
            if let Expr::Var(v) = lhs {
                take_discrete(
                    flat,
                    (&mut defined, &mut diags, &mut discrete),
                    (v, rhs, e.loc),
                );
                continue;
            }
        }
        if is_discrete(&rhs) && !lhs.any_var(|v| flat.var(v).kind == VarKind::Discrete) {
            if let Expr::Var(v) = rhs {
                if left_defined.contains(&v) {
                    eqs.push(WEq {
                        expr: simplify(Expr::sub(lhs, rhs)),
                        text: String::new(),
                        loc: e.loc,
                        flat: Some(i),
                    });
                    continue;
                }
                take_discrete(
                    flat,
                    (&mut defined, &mut diags, &mut discrete),
                    (v, lhs, e.loc),
                );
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
    let unknowns_before = wvars
        .iter()
        .filter(|v| v.kind == VarKind::Continuous)
        .count();
    report.stage("flat", unknowns_before, eqs.len());
    // der() of expressions
    for eq in &mut eqs {
        match expand_der(&mut eq.expr, wvars) {
            Ok(()) => {}
            Err(m) => diags.push(
                Diagnostic::error(codes::INDEX_REDUCTION, m)
                    .with_primary(eq.loc, "in this equation"),
            ),
        }
    }
    Equations {
        eqs,
        discrete,
        diags,
    }
}

/// Replaces `der(e)` of expressions by the chain rule, leaving `der(x)` of variables, and
/// simplifies. Only the chain rule can fail; then `e` is left as it was.
pub(super) fn expand_der(e: &mut Expr, wvars: &[WVar]) -> Result<(), String> {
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
