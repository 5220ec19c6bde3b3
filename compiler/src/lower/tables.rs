//! Pass 8, DAE tables: the [`DaeSystem`]'s own variable table (IDA unknowns, observed,
//! discrete and parameter variables, in that order) and everything expressed in it: residuals,
//! assignments, discrete equations in dependency order, `when` clauses, assertions, parameter
//! bindings and the aliases written to results.

use super::alias::{subst, Aliases};
use super::attributes::fold;
use super::blt::Sorted;
use super::codes;
use super::equations::DiscreteEquation;
use super::roles::Roles;
use super::working::{DenseIndex, WVar};
use crate::dae::{Assignment, DaeSystem, DaeVariable, Residual, Unknown, VarRole};
use crate::expr::{simplify, Expr};
use crate::flat::{FlatModel, ScalarType, VarKind, WhenStatement};
use hmcc_lang::{Diagnostic, Loc};
use rustc_hash::FxHashMap as HashMap;

/// Builds the DAE (without initial equations and event conditions) from the sorted system;
/// returns it with the map from working variables to DAE variables.
pub(super) fn build(
    flat: &FlatModel,
    wvars: &[WVar],
    aliases: &Aliases,
    discrete: Vec<DiscreteEquation>,
    roles: &mut Roles,
    sorted: Sorted,
) -> Result<(DaeSystem, DenseIndex), Vec<Diagnostic>> {
    let Sorted {
        assignments,
        ida_eqs,
        ida_vars,
    } = sorted;
    let n_flat = flat.variables.len();
    let state_flags = &roles.state_flags;
    let is_state = |w: usize| state_flags.get(w).copied().unwrap_or(false);
    let residuals = &mut roles.residuals;
    let mut dae = DaeSystem {
        name: flat.name.clone(),
        tables: flat.tables.clone(),
        experiment: flat.experiment,
        vendor_annotation: flat.vendor_annotation.clone(),
        ..Default::default()
    };
    // the tables are sized up front: growing vectors of a quarter million entries by doubling
    // copies them and touches fresh memory again
    let kept = |w: usize, wv: &WVar| match wv.kind {
        VarKind::Discrete => !aliases.contains_key(&w),
        VarKind::Parameter => !wv.structural,
        _ => false,
    };
    let n_kept = wvars
        .iter()
        .enumerate()
        .take(n_flat)
        .filter(|(w, wv)| kept(*w, wv))
        .count();
    dae.variables
        .reserve_exact(ida_vars.len().max(1) + assignments.len() + n_kept);
    dae.residuals.reserve_exact(ida_eqs.len().max(1));
    dae.unknowns.reserve_exact(ida_vars.len().max(1));
    dae.assignments.reserve_exact(assignments.len());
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
            description: flat
                .variables
                .get_index(w)
                .and_then(|(_, f)| f.description.clone()),
            declared: w,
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
        if kept(w, wv) {
            let role = if wv.kind == VarKind::Discrete {
                VarRole::Discrete
            } else {
                VarRole::Parameter
            };
            add(&mut dae, w, role);
        }
    }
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
            description: None,
            declared: usize::MAX,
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
                wvars,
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
            expr: simplify(remap(x, &new_id, wvars)),
        });
    }
    // discrete equations in dependency order
    let mut disc: Vec<(usize, Expr)> = discrete
        .into_iter()
        .map(|(v, e, _)| {
            (
                new_id.get(v).unwrap_or(usize::MAX),
                simplify(remap(e, &new_id, wvars)),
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
            b.condition = simplify(remap(
                subst(fold(flat, b.condition.clone()), aliases),
                &new_id,
                wvars,
            ));
            for st in &mut b.statements {
                match st {
                    WhenStatement::Assign { var, value, .. } => {
                        *value = simplify(remap(
                            subst(fold(flat, value.clone()), aliases),
                            &new_id,
                            wvars,
                        ));
                        *var = new_id.get(*var).unwrap_or(*var);
                    }
                    WhenStatement::Reinit { var, value, loc } => {
                        let x = subst(fold(flat, value.clone()), aliases);
                        match reinit_target(*var, x, wvars, aliases, &is_state) {
                            Ok((state, x)) => {
                                *value = simplify(remap(x, &new_id, wvars));
                                *var = new_id[state];
                            }
                            Err(why) => reinit_diags.push(
                                Diagnostic::error(
                                    codes::REINIT,
                                    format!("reinit needs a state; `{}` {why}", wvars[*var].name),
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
                        a.condition = simplify(remap(
                            subst(fold(flat, a.condition.clone()), aliases),
                            &new_id,
                            wvars,
                        ))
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
        a.condition = simplify(remap(
            subst(fold(flat, a.condition.clone()), aliases),
            &new_id,
            wvars,
        ));
        dae.assertions.push(a);
    }
    // min/max attributes, watched during the run (parameters at its start)
    let in_dae = |e: &Expr| simplify(remap(subst(fold(flat, e.clone()), aliases), &new_id, wvars));
    for (w, v) in flat.variables.values().enumerate() {
        if v.kind == VarKind::Constant {
            continue;
        }
        let integer = v.ty == ScalarType::Integer;
        let min = v
            .min
            .as_ref()
            .map(in_dae)
            .or(integer.then_some(Expr::Const(crate::dae::INTEGER_MIN)));
        let max = v
            .max
            .as_ref()
            .map(in_dae)
            .or(integer.then_some(Expr::Const(crate::dae::INTEGER_MAX)));
        if min.is_none() && max.is_none() {
            continue;
        }
        dae.bounds.push(crate::dae::VarBounds {
            name: v.name.clone(),
            value: in_dae(&Expr::Var(w)),
            min,
            max,
            loc: v.loc,
        });
    }
    // parameter bindings
    let mut pb = vec![];
    for w in 0..n_flat {
        if wvars[w].kind == VarKind::Parameter && !wvars[w].structural {
            // the working table's first variables are the flat model's
            if let Some(b) = &flat.var(w).binding {
                let b = fold(flat, b.clone());
                if b.as_const().is_none() {
                    pb.push((new_id[w], remap(b, &new_id, wvars)));
                }
            }
        }
    }
    dae.parameter_bindings = topo_sort(pb)
        .into_iter()
        .map(|(var, expr)| Assignment { var, expr })
        .collect();
    // aliases for output, each with its own unit and description
    let description = |w: usize| {
        flat.variables
            .get_index(w)
            .and_then(|(_, f)| f.description.clone())
    };
    for (w, a) in aliases {
        let target = a.var.and_then(|r| new_id.get(r));
        dae.aliases.push(crate::dae::Alias {
            name: wvars[*w].name.clone(),
            var: target,
            scale: if target.is_some() { a.scale } else { 0.0 },
            offset: a.offset,
            unit: wvars[*w].unit.clone(),
            description: description(*w),
            declared: *w,
        });
    }
    // structural parameters (array sizes, table data such as an engine map) were folded into
    // the equations: they stay in the results as constants
    for (w, v) in wvars.iter().enumerate().take(n_flat) {
        if v.kind == VarKind::Parameter && v.structural && !aliases.contains_key(&w) {
            if let Some(value) = v.value {
                dae.aliases.push(crate::dae::Alias {
                    name: v.name.clone(),
                    var: None,
                    scale: 0.0,
                    offset: value,
                    unit: v.unit.clone(),
                    description: description(w),
                    declared: w,
                });
            }
        }
    }
    // declaration order: the order of the model text, which result columns follow
    dae.aliases.sort_unstable_by_key(|a| a.declared);
    Ok((dae, new_id))
}

/// The state that `reinit(var, value)` sets and the value it gets: `var` itself if it is a
/// state, the state it is an alias of (`var = scale·state + offset`, so the state gets
/// `(value - offset)/scale`), or why there is none.
fn reinit_target(
    var: usize,
    value: Expr,
    wvars: &[WVar],
    aliases: &Aliases,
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
                Expr::div(
                    Expr::sub(value, Expr::Const(a.offset)),
                    Expr::Const(a.scale),
                ),
            )),
            Some(s) => Err(format!(
                "is an alias of `{}`, which is algebraic (no selected state)",
                wvars[s].name
            )),
            None => Err("is an alias of a constant".to_string()),
        },
    }
}

/// `e` in the DAE's variables: working variables without a DAE variable (structural
/// parameters) become their values. Unknowns that occur in no equation were reported by the
/// balance checks; everything else is mapped.
pub(super) fn remap(e: Expr, new_id: &DenseIndex, wvars: &[WVar]) -> Expr {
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
