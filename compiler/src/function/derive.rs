//! Forward-mode differentiation of a function's algorithm.
//!
//! Contract: for `f` with inputs `x` (n), slots `s` (S in all) and outputs `y`, the derivative
//! function has the inputs `x, dx` and the outputs `dy`, where `dy` is the directional
//! derivative of `y` along `dx`. Its slots are `x`, `dx`, then f's other slots, then a tangent
//! per other slot: slot `k` of f keeps index `k` (k < n) or moves to `k + n`; its tangent is
//! `n + k` or `S + k`. Every assignment `v := e` of a Real slot becomes `dv := de; v := e`
//! (the tangent first, as `e` may read `v`), where `de` is the time derivative of `e` with
//! `der(w) = dw` (zero for Integer and Boolean slots); control flow is kept as it is, and a
//! call `(a, b) := g(u)` gets `(da, db) := g'(u, du)` before it. With a `derivative`
//! annotation the first derivative is a call of the named function instead, with the inputs
//! and the derivatives of the Real inputs.

use super::{FuncRef, Function, Functions, Slot, Stmt};
use crate::expr::{time_derivative, Expr};
use crate::flat::ScalarType;

/// The derivative function of `f` (which is `r`'s function; `r.output` is ignored).
pub(super) fn derivative(f: &Function, r: FuncRef, table: &Functions) -> Result<Function, String> {
    if r.order == 0 {
        if let Some(d) = f.derivative {
            return annotated(f, d, table);
        }
    }
    let n = f.n_inputs;
    let s = f.slots.len();
    let prim = |k: usize| if k < n { k } else { k + n };
    let tan = |k: usize| if k < n { n + k } else { s + k };
    let mut slots = Vec::with_capacity(2 * s);
    slots.extend(f.slots[..n].iter().cloned());
    slots.extend(f.slots[..n].iter().map(tangent_slot));
    slots.extend(f.slots[n..].iter().cloned());
    slots.extend(f.slots[n..].iter().map(tangent_slot));
    let mut d = Derive {
        f,
        prim: &prim,
        tan: &tan,
    };
    let body = d.stmts(&f.body)?;
    Ok(Function {
        name: format!("{}'", f.name),
        slots,
        n_inputs: 2 * n,
        outputs: f.outputs.iter().map(|&k| tan(k)).collect(),
        body,
        derivative: None,
        loc: f.loc,
    })
}

fn tangent_slot(s: &Slot) -> Slot {
    Slot {
        name: format!("$d.{}", s.name),
        ty: s.ty,
    }
}

struct Derive<'a> {
    f: &'a Function,
    prim: &'a dyn Fn(usize) -> usize,
    tan: &'a dyn Fn(usize) -> usize,
}

impl Derive<'_> {
    fn real(&self, k: usize) -> bool {
        self.f.slots[k].ty == ScalarType::Real
    }

    /// `e` over the new slot numbering.
    fn moved(&self, e: &Expr) -> Expr {
        e.clone().map(&mut |x| match x {
            Expr::Var(k) => Expr::Var((self.prim)(k)),
            o => o,
        })
    }

    /// The tangent of `e` (over f's numbering), over the new numbering.
    fn tangent(&self, e: &Expr) -> Result<Expr, String> {
        let n = self.f.n_inputs;
        time_derivative(&self.moved(e), &mut |k| {
            let old = if k < n { k } else { k - n };
            if self.real(old) {
                Expr::Var((self.tan)(old))
            } else {
                Expr::Const(0.0)
            }
        })
        .map_err(|err| format!("function `{}`: {err}", self.f.name))
    }

    fn stmts(&mut self, body: &[Stmt]) -> Result<Vec<Stmt>, String> {
        let mut out = Vec::with_capacity(body.len() * 2);
        for st in body {
            match st {
                Stmt::Assign(k, e) => {
                    if self.real(*k) {
                        out.push(Stmt::Assign((self.tan)(*k), self.tangent(e)?));
                    }
                    out.push(Stmt::Assign((self.prim)(*k), self.moved(e)));
                }
                Stmt::Call {
                    targets,
                    func,
                    args,
                } => {
                    let dfunc = func.derivative().ok_or_else(|| {
                        format!("function `{}`: derivative order too high", self.f.name)
                    })?;
                    let mut dargs: Vec<Expr> = args.iter().map(|a| self.moved(a)).collect();
                    for a in args {
                        dargs.push(self.tangent(a)?);
                    }
                    out.push(Stmt::Call {
                        targets: targets
                            .iter()
                            .map(|t| t.filter(|&k| self.real(k)).map(|k| (self.tan)(k)))
                            .collect(),
                        func: dfunc,
                        args: dargs,
                    });
                    out.push(Stmt::Call {
                        targets: targets.iter().map(|t| t.map(|k| (self.prim)(k))).collect(),
                        func: *func,
                        args: args.iter().map(|a| self.moved(a)).collect(),
                    });
                }
                Stmt::If(branches, other) => {
                    let mut bs = Vec::with_capacity(branches.len());
                    for (c, b) in branches {
                        bs.push((self.moved(c), self.stmts(b)?));
                    }
                    out.push(Stmt::If(bs, self.stmts(other)?));
                }
                Stmt::For {
                    var,
                    start,
                    step,
                    stop,
                    body,
                } => out.push(Stmt::For {
                    var: (self.prim)(*var),
                    start: self.moved(start),
                    step: self.moved(step),
                    stop: self.moved(stop),
                    body: self.stmts(body)?,
                }),
                Stmt::While(c, body) => out.push(Stmt::While(self.moved(c), self.stmts(body)?)),
                Stmt::Break => out.push(Stmt::Break),
                Stmt::Return => out.push(Stmt::Return),
                Stmt::Assert {
                    condition,
                    message,
                    loc,
                } => out.push(Stmt::Assert {
                    condition: self.moved(condition),
                    message: message.clone(),
                    loc: *loc,
                }),
            }
        }
        Ok(out)
    }
}

/// The first derivative of `f` as a call of its annotated derivative function `d`.
fn annotated(f: &Function, d: u32, table: &Functions) -> Result<Function, String> {
    let target = table
        .base
        .get(d as usize)
        .ok_or_else(|| format!("function `{}`: no derivative function", f.name))?;
    let n = f.n_inputs;
    let reals: Vec<usize> = (0..n)
        .filter(|&k| f.slots[k].ty == ScalarType::Real)
        .collect();
    if target.n_inputs != n + reals.len() || target.outputs.len() != f.outputs.len() {
        return Err(format!(
            "the derivative `{}` of `{}` must have {} inputs (the inputs, then the derivatives of the Real inputs) and {} outputs",
            target.name,
            f.name,
            n + reals.len(),
            f.outputs.len()
        ));
    }
    let mut slots: Vec<Slot> = f.slots[..n].to_vec();
    slots.extend(f.slots[..n].iter().map(tangent_slot));
    let outputs: Vec<usize> = (0..f.outputs.len()).map(|k| 2 * n + k).collect();
    for &k in &f.outputs {
        slots.push(tangent_slot(&f.slots[k]));
    }
    let mut args: Vec<Expr> = (0..n).map(Expr::Var).collect();
    args.extend(reals.iter().map(|&k| Expr::Var(n + k)));
    Ok(Function {
        name: format!("{}'", f.name),
        slots,
        n_inputs: 2 * n,
        outputs: outputs.clone(),
        body: vec![Stmt::Call {
            targets: outputs.into_iter().map(Some).collect(),
            func: FuncRef {
                id: d,
                order: 0,
                output: 0,
            },
            args,
        }],
        derivative: None,
        loc: f.loc,
    })
}
