//! Pass 3, balance: before anything is eliminated, checks that the equations can determine
//! the continuous unknowns (a derivative counting as its variable) and otherwise names the
//! over- and under-determined parts with the Dulmage–Mendelsohn decomposition.

use super::codes;
use super::working::{DenseIndex, WEq, WVar};
use crate::flat::{FlatModel, VarKind};
use crate::structure::{self, BipartiteGraph};
use hmcc_lang::Diagnostic;

/// Checks that the equations can determine the continuous unknowns (a derivative counting as
/// its variable) and, where not, names the over- and under-determined parts.
pub(super) fn check(eqs: &[WEq], wvars: &[WVar], flat: &FlatModel) -> Result<(), Diagnostic> {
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
