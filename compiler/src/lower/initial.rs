//! Pass 9, initialization: the initial equations of the DAE. First the written `initial
//! equation`s (with `der(x)` mapped to the state derivative or the dummy derivative), then the
//! fixed start values of continuous variables. The structure of that system
//! ([`init_structure`]) then names the surplus initial conditions and picks the start values of
//! the states that still lack one.

use super::alias::{subst, Aliases};
use super::attributes::fold;
use super::codes;
use super::equations::expand_der;
use super::init_structure;
use super::roles::Roles;
use super::tables::remap;
use super::working::{flat_text, DenseIndex, WVar};
use super::StructuralReport;
use crate::dae::{DaeSystem, Residual};
use crate::expr::{simplify, Expr};
use crate::flat::{FlatModel, VarKind};
use hmcc_lang::{Diagnostic, Loc};

/// Appends the initial equations to `dae`; records the states whose start value was taken
/// although not fixed.
pub(super) fn initial_equations(
    flat: &FlatModel,
    wvars: &[WVar],
    aliases: &Aliases,
    roles: &Roles,
    new_id: &DenseIndex,
    dae: &mut DaeSystem,
    report: &mut StructuralReport,
) -> Result<(), Vec<Diagnostic>> {
    // initial equations: written ones, then fixed start values
    let der_map = |e: Expr| -> Result<Expr, String> {
        let mut err = None;
        let out = e.map(&mut |n| match n {
            Expr::Der(inner) => match *inner {
                Expr::Var(v) if roles.is_state(v) => Expr::Der(Box::new(Expr::Var(v))),
                Expr::Var(v) => match roles.der_of.get(v) {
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
        let mut x = fold(flat, Expr::sub(e.lhs.clone(), e.rhs.clone()));
        let r = expand_der(&mut x, wvars).and_then(|()| der_map(subst(x, aliases)));
        match r {
            Ok(x) => dae.initial_equations.push(Residual {
                expr: simplify(remap(x, new_id, wvars)),
                text,
                loc: e.loc,
            }),
            Err(m) => init_diags.push(
                Diagnostic::error(codes::INITIAL, m)
                    .with_primary(e.loc, "in this initial equation"),
            ),
        }
    }
    for (w, v) in wvars.iter().enumerate().take(flat.variables.len()) {
        if v.kind == VarKind::Continuous && v.fixed {
            let x = subst(Expr::Var(w), aliases);
            let start = start_expr(flat, w, v.start.unwrap_or(0.0));
            let expr = simplify(remap(Expr::sub(x, start.clone()), new_id, wvars));
            if expr.as_const().is_some() {
                continue; // an alias of a constant: nothing to initialise
            }
            dae.initial_equations.push(Residual {
                expr,
                text: format!("{} = {} (fixed start)", v.name, start_text(flat, &start)),
                loc: v.loc,
            });
        }
    }
    if !init_diags.is_empty() {
        return Err(init_diags);
    }
    // the initial system: start values for missing initial conditions, surplus ones named
    let init = init_structure::analyse(dae);
    let mut decl = vec![Loc::default(); dae.variables.len()];
    let mut flat_id = vec![None; dae.variables.len()];
    for (w, v) in wvars.iter().enumerate().take(flat.variables.len()) {
        if let Some(i) = new_id.get(w) {
            decl[i] = v.loc;
            flat_id[i] = Some(w);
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
        let start = match flat_id[var] {
            Some(w) => start_expr(flat, w, v.start),
            None => Expr::Const(v.start),
        };
        let text = format!(
            "{} = {} (start value, not fixed)",
            v.name,
            start_text(flat, &start)
        );
        dae.initial_equations.push(Residual {
            expr: simplify(Expr::sub(Expr::Var(var), remap(start, new_id, wvars))),
            text,
            loc: decl[var],
        });
    }
    Ok(())
}

/// The start value of flat variable `w` as an expression of run-time parameters, so that a
/// parameter set after compilation (by `hmcc fit`, `hmcc doe` or an FMU importer) moves the
/// initial condition its start attribute names; `compiled` (the value at compile time) where
/// the attribute reads anything but parameters and constants.
fn start_expr(flat: &FlatModel, w: usize, compiled: f64) -> Expr {
    let Some(e) = flat.var(w).start.as_ref() else {
        return Expr::Const(compiled);
    };
    let e = fold(flat, e.clone());
    let mut parametric = true;
    e.walk(&mut |n| match n {
        Expr::Var(v) => {
            parametric &= matches!(flat.var(*v).kind, VarKind::Parameter | VarKind::Constant)
        }
        Expr::Time
        | Expr::Der(_)
        | Expr::Pre(_)
        | Expr::Initial
        | Expr::Terminal
        | Expr::Sample(..)
        | Expr::Cond(_) => parametric = false,
        _ => {}
    });
    if parametric && e.as_const().is_none() {
        e
    } else {
        Expr::Const(compiled)
    }
}

/// The display text of a start expression: the number for a constant, else the expression
/// with flat variable names.
fn start_text(flat: &FlatModel, start: &Expr) -> String {
    match start.as_const() {
        Some(c) => crate::expr::fmt_number(c),
        None => {
            let names = |v: usize| super::working::flat_name(flat, v);
            crate::expr::ExprDisplay {
                expr: start,
                names: &names,
                tables: &flat.tables,
                functions: &flat.functions.base,
            }
            .to_string()
        }
    }
}
