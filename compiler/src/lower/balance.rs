//! Pass 3, balance: before anything is eliminated, checks that the equations can determine
//! the continuous unknowns (a derivative counting as its variable) and otherwise names the
//! over- and under-determined parts with the Dulmage–Mendelsohn decomposition.

use super::codes;
use super::working::{DenseIndex, WEq, WVar};
use crate::flat::{EquationOrigin, FlatModel, VarKind};
use crate::structure::{self, BipartiteGraph};
use hmcc_lang::{Diagnostic, Loc};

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
    if !dm.under_vars.is_empty() {
        if let Some(d) = unconnected_inputs(flat) {
            return Err(d);
        }
    }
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

/// The error for the inputs of components that nothing outside their component gives a value
/// (no connection, binding, equation or `when` assignment): in a model that lacks equations
/// they are the cause, whichever variable the matching happens to leave without one.
fn unconnected_inputs(flat: &FlatModel) -> Option<Diagnostic> {
    let mut assigned = rustc_hash::FxHashSet::default();
    for w in &flat.when_clauses {
        for b in &w.branches {
            for st in &b.statements {
                if let crate::flat::WhenStatement::Assign { var, .. } = st {
                    assigned.insert(*var);
                }
            }
        }
    }
    let owner = |name: &str| name.rsplit_once('.').map_or("", |(o, _)| o).to_string();
    let missing: Vec<(usize, Loc)> = flat
        .component_inputs
        .iter()
        .copied()
        .filter(|(v, _)| !assigned.contains(v))
        .filter(|&(v, _)| {
            let name = &flat.var(v).name;
            let own = owner(name);
            let inside = |p: &str| p == own || p.starts_with(&format!("{own}."));
            !flat.equations.iter().any(|e| {
                let of_component = match &e.origin {
                    EquationOrigin::Component(p) | EquationOrigin::Algorithm(p) => inside(p),
                    EquationOrigin::Binding(b) => b != name && inside(&owner(b)),
                    _ => false,
                };
                !of_component && (e.lhs.any_var(|x| x == v) || e.rhs.any_var(|x| x == v))
            })
        })
        .collect();
    let (first, decl) = *missing.first()?;
    let names: Vec<String> = missing
        .iter()
        .take(6)
        .map(|(v, _)| format!("`{}`", flat.var(*v).name))
        .collect();
    let more = missing.len().saturating_sub(names.len());
    let (what, verb, them) = if missing.len() == 1 {
        ("the input", "is", "it")
    } else {
        ("the inputs", "are", "them")
    };
    let mut message = format!(
        "{what} {} {verb} not connected and no equation gives {them} a value",
        names.join(", ")
    );
    if more > 0 {
        message.push_str(&format!(" (and {more} more)"));
    }
    let input = &flat.var(first).name;
    let (component, port) = input.split_once('.').unwrap_or((input, input));
    let mut d = Diagnostic::error(codes::UNDER_DETERMINED, message).with_primary(
        decl,
        format!("`{component}` has the unconnected input `{port}`"),
    );
    for (v, _) in missing.iter().take(6) {
        d = d.with_secondary(
            flat.var(*v).loc,
            format!("input `{}` declared here", flat.var(*v).name),
        );
    }
    Some(d.with_hint(format!(
        "connect it to a signal (`connect(source.y, {input})`) or give it a value (`{component}({port} = ...)` or an equation)"
    )))
}
