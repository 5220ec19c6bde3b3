//! Pass 1, attributes and constants: the working variable table of a flat model, with start
//! and nominal values evaluated from the parameter values, and the folding of constants and
//! structural parameters into expressions (used by every later pass that reads flat
//! expressions).

use super::working::WVar;
use crate::expr::{simplify, Expr};
use crate::flat::{FlatModel, VarKind};

/// The working variable table of `flat`: one entry per flat variable, in the same order.
pub(super) fn working_table(flat: &FlatModel) -> Vec<WVar> {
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
    wvars
}

/// `e` with constants and structural parameters replaced by their values, simplified.
pub(super) fn fold(flat: &FlatModel, e: Expr) -> Expr {
    simplify(e.map(&mut |n| match n {
        Expr::Var(v)
            if matches!(flat.var(v).kind, VarKind::Constant)
                || (flat.var(v).structural && flat.var(v).kind == VarKind::Parameter) =>
        {
            flat.var(v).value.map(Expr::Const).unwrap_or(Expr::Var(v))
        }
        o => o,
    }))
}
