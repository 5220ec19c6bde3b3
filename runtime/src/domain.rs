//! Why a value is not finite: the operation that made a NaN or an infinity out of finite
//! operands, for the messages of E0403 and E0405.
//!
//! Contract: [`explain`] re-evaluates an equation's expression tree at the loaded point, with
//! the same arithmetic as the compiled programs, and names the innermost operation whose
//! operands are all finite but whose result is not: `sqrt` or `log` of an argument outside
//! their domain, a division, `mod`, `rem` or `div` by zero, a power, an overflow. A variable
//! that is already not finite is followed into the assignment that computes it. It is a
//! diagnosis run only after a failure, never on the integration path.

use hmcc_compiler::expr::{fmt_number, BinOp, Builtin, Expr, ExprDisplay, VarId};
use std::borrow::Cow;

use crate::eval::{call1, call2, cmp, interp1, interp2, EVENT, INITIAL, TIME};
use crate::model::Evaluator;

fn num(x: f64) -> String {
    fmt_number(x)
}

struct Diagnosis<'e, 'm> {
    ev: &'e Evaluator<'m>,
    /// Assignment expression of each observed variable.
    assigned: Vec<Option<&'m Expr>>,
    found: Option<String>,
    /// Assignments already followed (no cycles, each once).
    followed: Vec<bool>,
    /// The `assert` of a function that failed, when that is the reason.
    assertion: Option<hmcc_lang::Loc>,
}

impl<'m> Diagnosis<'_, 'm> {
    fn text(&self, e: &Expr) -> String {
        let dae = self.ev.m.dae();
        let names = |v: VarId| Cow::Borrowed(dae.variables.get(v).map_or("?", |x| x.name.as_str()));
        ExprDisplay {
            expr: e,
            names: &names,
            tables: &dae.tables,
            functions: &dae.functions.base,
        }
        .to_string()
    }

    fn note(&mut self, what: String) {
        if self.found.is_none() {
            self.found = Some(what);
        }
    }

    fn var(&mut self, v: VarId) -> f64 {
        let x = self.ev.var(v);
        if !x.is_finite() && !self.followed.get(v).copied().unwrap_or(true) {
            self.followed[v] = true;
            if let Some(e) = self.assigned[v] {
                self.eval(e);
                if self.found.is_none() {
                    let name = &self.ev.m.dae().variables[v].name;
                    self.note(format!("`{name}` is {}", num(x)));
                }
            }
        }
        x
    }

    fn eval(&mut self, e: &Expr) -> f64 {
        let ev = self.ev;
        let m = ev.m;
        let v = match e {
            Expr::Const(c) => *c,
            Expr::Time => ev.reg(TIME),
            Expr::Initial => ev.reg(INITIAL),
            Expr::Terminal => 0.0,
            Expr::Var(v) => self.var(*v),
            Expr::Der(inner) => match **inner {
                Expr::Var(v) => m
                    .dae()
                    .unknowns
                    .iter()
                    .position(|u| u.var == v)
                    .map_or(f64::NAN, |i| ev.regs[m.yp0 + i]),
                _ => f64::NAN,
            },
            Expr::Pre(v) => ev.reg(m.pre_reg[*v]),
            Expr::Cond(k) => ev.reg(m.cond_reg[*k]),
            Expr::Sample(..) => ev.reg(EVENT),
            Expr::Neg(a) => -self.eval(a),
            Expr::Not(a) => f64::from(self.eval(a) == 0.0),
            Expr::NoEvent(a) | Expr::Smooth(_, a) => self.eval(a),
            Expr::If(c, a, b) => {
                if self.eval(c) != 0.0 {
                    self.eval(a)
                } else {
                    self.eval(b)
                }
            }
            Expr::Binary(op, a, b) => {
                let (x, y) = (self.eval(a), self.eval(b));
                let r = match op {
                    BinOp::Add => x + y,
                    BinOp::Sub => x - y,
                    BinOp::Mul => x * y,
                    BinOp::Div => x / y,
                    BinOp::Pow => x.powf(y),
                    BinOp::And => f64::from(x != 0.0 && y != 0.0),
                    BinOp::Or => f64::from(x != 0.0 || y != 0.0),
                    rel => cmp(*rel, x, y),
                };
                if !r.is_finite() && x.is_finite() && y.is_finite() {
                    let what = match op {
                        BinOp::Div if y == 0.0 => format!(
                            "division by zero: `{}` with `{}` = 0",
                            self.text(e),
                            self.text(b)
                        ),
                        BinOp::Pow => format!(
                            "`{}` with base {} and exponent {} has no real value",
                            self.text(e),
                            num(x),
                            num(y)
                        ),
                        _ => format!("`{}` overflows ({} and {})", self.text(e), num(x), num(y)),
                    };
                    self.note(what);
                }
                r
            }
            Expr::Fn(f, args) => {
                let xs: Vec<f64> = args.iter().map(|a| self.eval(a)).collect();
                let r = m.dae().functions.call(*f, &xs);
                let failed = (!r.is_finite() && xs.iter().all(|x| x.is_finite()))
                    .then(|| m.dae().functions.failed_assertion(*f, &xs))
                    .flatten();
                if let (Some((message, at)), None) = (failed, &self.found) {
                    self.assertion = Some(at);
                    self.note(format!(
                        "`{}` failed an assertion of the function: {message} (inputs {})",
                        self.text(e),
                        xs.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
                    ));
                } else if !r.is_finite() && xs.iter().all(|x| x.is_finite()) {
                    let what = format!(
                        "`{}` has no finite value (inputs {}; a failed call, a `while` loop over {} iterations or a domain error inside the function)",
                        self.text(e),
                        xs.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", "),
                        hmcc_compiler::function::MAX_LOOP_ITERATIONS
                    );
                    self.note(what);
                }
                r
            }
            Expr::Call(f, args) => {
                let xs: Vec<f64> = args.iter().map(|a| self.eval(a)).collect();
                let r = match xs[..] {
                    [x] => call1(*f, x),
                    [x, y] => call2(*f, x, y),
                    _ => f64::NAN,
                };
                if !r.is_finite() && xs.iter().all(|x| x.is_finite()) {
                    let t = self.text(e);
                    let what = match (f, &xs[..]) {
                        (Builtin::Sqrt, [x]) => {
                            format!("sqrt of the negative number {} in `{t}`", num(*x))
                        }
                        (Builtin::Log | Builtin::Log10, [x]) => {
                            format!("logarithm of {} (not positive) in `{t}`", num(*x))
                        }
                        (Builtin::Mod | Builtin::Rem | Builtin::Div, [_, y]) if *y == 0.0 => {
                            format!("{} by zero in `{t}`", f.name())
                        }
                        (Builtin::Asin | Builtin::Acos, [x]) => {
                            format!("{} of {} (outside -1 … 1) in `{t}`", f.name(), num(*x))
                        }
                        _ => format!("`{t}` is {} for argument(s) {:?}", num(r), xs),
                    };
                    self.note(what);
                }
                r
            }
            Expr::Interp1 {
                table,
                column,
                x,
                deriv,
            } => {
                let x = self.eval(x);
                interp1(&m.dae().tables[*table], *column, x, *deriv)
            }
            Expr::Interp2 {
                table,
                u1,
                u2,
                deriv,
            } => {
                let (a, b) = (self.eval(u1), self.eval(u2));
                interp2(&m.dae().tables[*table], a, b, *deriv)
            }
        };
        v
    }
}

/// The operation that makes `e` not finite at the loaded point (after `main` ran), if one
/// can be named, and the failed `assert` of a function when that is the reason.
pub fn explain(ev: &Evaluator, e: &Expr) -> Option<(String, Option<hmcc_lang::Loc>)> {
    let dae = ev.m.dae();
    let mut assigned = vec![None; dae.variables.len()];
    for a in &dae.assignments {
        assigned[a.var] = Some(&a.expr);
    }
    let mut d = Diagnosis {
        ev,
        assigned,
        found: None,
        followed: vec![false; dae.variables.len()],
        assertion: None,
    };
    let v = d.eval(e);
    if v.is_finite() {
        return None;
    }
    Some((d.found?, d.assertion))
}
