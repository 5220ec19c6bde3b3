//! Pass 4, alias and trivial-equation elimination on the working system.
//!
//! Equations that are linear in at most two continuous unknowns with constant coefficients
//! (`a = b`, `a = -b`, `a + b = 0`, `a = 2*b + 1`, `a = const`) are removed; one variable of
//! each pair is kept as the representative (higher `stateSelect`, a fixed start value, not a
//! flow, fewer dots in the name, declared first), and the other is expressed through it.
//! The equations that remain get their display text here.

use super::equations::{DiscreteEquation, Equations};
use super::working::{WEq, WVar};
use super::StructuralReport;
use crate::expr::{simplify, BinOp, Expr};
use crate::flat::{FlatModel, VarKind};
use hmcc_lang::Diagnostic;
use rustc_hash::FxHashMap as HashMap;

/// How each eliminated variable follows its representative (or a constant).
pub(super) type Aliases = HashMap<usize, AliasOf>;

/// The working system after alias elimination.
pub(super) struct Aliased {
    /// Residuals that remain, with their display texts.
    pub eqs: Vec<WEq>,
    /// Discrete equations, with aliases substituted.
    pub discrete: Vec<DiscreteEquation>,
    /// The eliminated variables.
    pub aliases: Aliases,
}

/// Eliminates aliases from `equations` (updating start values and nominals of the
/// representatives in `wvars`); records the `alias` stage. Fails with the errors the
/// equations pass collected, if any.
pub(super) fn run(
    flat: &FlatModel,
    wvars: &mut [WVar],
    equations: Equations,
    report: &mut StructuralReport,
) -> Result<Aliased, Vec<Diagnostic>> {
    let Equations {
        mut eqs,
        mut discrete,
        diags,
    } = equations;
    // alias elimination, then the texts of the equations that remain
    let aliases = eliminate(wvars, &mut eqs);
    for eq in &mut eqs {
        eq.text = eq.display(flat).into_owned();
    }
    for d in &mut discrete {
        d.1 = subst(d.1.clone(), &aliases);
    }
    let n_unknown = (0..flat.variables.len())
        .filter(|&v| wvars[v].kind == VarKind::Continuous && !aliases.contains_key(&v))
        .count();
    report.stage("alias", n_unknown, eqs.len());
    report.aliases = aliases.len();
    if !diags.is_empty() {
        return Err(diags);
    }
    Ok(Aliased {
        eqs,
        discrete,
        aliases,
    })
}

/// `e` with the eliminated variables replaced by their representatives, simplified.
pub(super) fn subst(e: Expr, aliases: &Aliases) -> Expr {
    simplify(substitute(e, aliases))
}

/// `x = scale * var + offset`, or a constant when `var` is `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct AliasOf {
    pub var: Option<usize>,
    pub scale: f64,
    pub offset: f64,
}

/// Σ coef·var + constant, if `e` has that form with constant coefficients.
fn linear(e: &Expr, wvars: &[WVar], out: &mut Vec<(usize, f64)>, k: f64, c: &mut f64) -> bool {
    match e {
        Expr::Const(x) => {
            *c += k * x;
            true
        }
        Expr::Var(v) if wvars[*v].kind == VarKind::Continuous => {
            out.push((*v, k));
            true
        }
        Expr::Neg(a) => linear(a, wvars, out, -k, c),
        Expr::Binary(BinOp::Add, a, b) => {
            linear(a, wvars, out, k, c) && linear(b, wvars, out, k, c)
        }
        Expr::Binary(BinOp::Sub, a, b) => {
            linear(a, wvars, out, k, c) && linear(b, wvars, out, -k, c)
        }
        Expr::Binary(BinOp::Mul, a, b) => match (a.as_const(), b.as_const()) {
            (Some(x), _) => linear(b, wvars, out, k * x, c),
            (_, Some(x)) => linear(a, wvars, out, k * x, c),
            _ => false,
        },
        Expr::Binary(BinOp::Div, a, b) => match b.as_const() {
            Some(x) if x != 0.0 => linear(a, wvars, out, k / x, c),
            _ => false,
        },
        _ => false,
    }
}

fn rank(w: &WVar, index: usize) -> (i32, bool, bool, i64, i64) {
    let ss = w.state_select as i32;
    let dots = w.name.matches('.').count() as i64;
    (
        ss,
        w.fixed && w.start.is_some(),
        !w.flow,
        -dots,
        -(index as i64),
    )
}

/// Follows `v` to its representative, compressing the path so later look-ups are short.
fn resolve(rel: &mut HashMap<usize, AliasOf>, v: usize) -> AliasOf {
    let mut path = vec![];
    let mut cur = v;
    while let Some(a) = rel.get(&cur) {
        path.push(cur);
        match a.var {
            Some(r) => cur = r,
            None => break,
        }
    }
    // compose from the end: each visited variable gets its relation to the final representative
    let mut acc = AliasOf {
        var: Some(cur),
        scale: 1.0,
        offset: 0.0,
    };
    for &p in path.iter().rev() {
        let a = rel[&p];
        acc = match a.var {
            None => AliasOf {
                var: None,
                scale: 0.0,
                offset: a.offset,
            },
            Some(_) if acc.var.is_none() => AliasOf {
                var: None,
                scale: 0.0,
                offset: a.scale * acc.offset + a.offset,
            },
            Some(_) => AliasOf {
                var: acc.var,
                scale: a.scale * acc.scale,
                offset: a.scale * acc.offset + a.offset,
            },
        };
        rel.insert(p, acc);
    }
    acc
}

/// Removes alias equations from `eqs`; returns how each eliminated variable follows its representative.
pub(crate) fn eliminate(wvars: &mut [WVar], eqs: &mut Vec<WEq>) -> HashMap<usize, AliasOf> {
    let mut rel: HashMap<usize, AliasOf> = HashMap::default();
    let mut keep = vec![true; eqs.len()];
    // (variable, coefficient) lists of one equation, reused from one to the next
    let mut terms = vec![];
    let mut by_rep: Vec<(usize, f64)> = vec![];
    for (i, eq) in eqs.iter().enumerate() {
        if eq.expr.has_der() {
            continue;
        }
        terms.clear();
        let mut c = 0.0;
        if !linear(&eq.expr, wvars, &mut terms, 1.0, &mut c) {
            continue;
        }
        // in terms of representatives
        by_rep.clear();
        for &(v, k) in &terms {
            let a = resolve(&mut rel, v);
            c += k * a.offset;
            if let Some(r) = a.var {
                match by_rep.iter_mut().find(|(x, _)| *x == r) {
                    Some(e) => e.1 += k * a.scale,
                    None => by_rep.push((r, k * a.scale)),
                }
            }
        }
        by_rep.retain(|(_, k)| *k != 0.0);
        match by_rep.as_slice() {
            [(r, a)] => {
                rel.insert(
                    *r,
                    AliasOf {
                        var: None,
                        scale: 0.0,
                        offset: -c / a,
                    },
                );
                keep[i] = false;
            }
            [(r1, a1), (r2, a2)] => {
                let (elim, ae, kept, ak) = if rank(&wvars[*r1], *r1) >= rank(&wvars[*r2], *r2) {
                    (*r2, *a2, *r1, *a1)
                } else {
                    (*r1, *a1, *r2, *a2)
                };
                // ae*elim + ak*kept + c = 0
                let a = AliasOf {
                    var: Some(kept),
                    scale: -ak / ae,
                    offset: -c / ae,
                };
                // carry start values over to the representative
                if wvars[kept].start.is_none() {
                    if let Some(s) = wvars[elim].start {
                        wvars[kept].start = Some((s - a.offset) / a.scale);
                    }
                }
                if wvars[elim].nominal > wvars[kept].nominal {
                    wvars[kept].nominal = wvars[elim].nominal / a.scale.abs().max(1e-300);
                }
                rel.insert(elim, a);
                keep[i] = false;
            }
            _ => {}
        }
    }
    let mut k = keep.into_iter();
    eqs.retain(|_| k.next().unwrap_or(true));
    let all: Vec<usize> = rel.keys().copied().collect();
    let final_map: HashMap<usize, AliasOf> =
        all.into_iter().map(|v| (v, resolve(&mut rel, v))).collect();
    for eq in eqs.iter_mut() {
        eq.expr = crate::expr::simplify(substitute(
            std::mem::replace(&mut eq.expr, Expr::Const(0.0)),
            &final_map,
        ));
    }
    final_map
}

/// Replaces eliminated variables by their representatives.
pub(crate) fn substitute(e: Expr, aliases: &HashMap<usize, AliasOf>) -> Expr {
    let lin = |r: Expr, a: &AliasOf| {
        let scaled = if a.scale == 1.0 {
            r
        } else {
            Expr::mul(Expr::Const(a.scale), r)
        };
        if a.offset == 0.0 {
            scaled
        } else {
            Expr::add(scaled, Expr::Const(a.offset))
        }
    };
    e.map(&mut |n| match n {
        Expr::Var(v) => match aliases.get(&v) {
            Some(a) => match a.var {
                Some(r) => lin(Expr::Var(r), a),
                None => Expr::Const(a.offset),
            },
            None => Expr::Var(v),
        },
        Expr::Pre(v) => match aliases.get(&v) {
            Some(a) => match a.var {
                Some(r) => lin(Expr::Pre(r), a),
                None => Expr::Const(a.offset),
            },
            None => Expr::Pre(v),
        },
        Expr::Der(inner) => match *inner {
            // the inner variable was already replaced: der(scale*r + offset) = scale*der(r)
            Expr::Const(_) => Expr::Const(0.0),
            Expr::Var(r) => Expr::Der(Box::new(Expr::Var(r))),
            Expr::Binary(BinOp::Add, a, b) if b.as_const().is_some() => match *a {
                Expr::Binary(BinOp::Mul, k, r) => Expr::mul(*k, Expr::Der(r)),
                other => Expr::Der(Box::new(other)),
            },
            Expr::Binary(BinOp::Mul, k, r) => Expr::mul(*k, Expr::Der(r)),
            other => Expr::Der(Box::new(other)),
        },
        o => o,
    })
}
