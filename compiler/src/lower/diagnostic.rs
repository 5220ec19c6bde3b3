//! Structural errors of the lowering passes rendered as diagnostics, with the names and
//! locations of the equations and variables involved.

use super::codes;
use super::working::{WEq, WVar};
use crate::structure::StructuralError;
use hmcc_lang::Diagnostic;

/// Renders a structural error with the names and locations of its equations and variables.
pub(super) fn structural_diagnostic(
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
