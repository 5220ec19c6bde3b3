//! Symbolic differentiation: partial derivatives (for Jacobians) and time derivatives (for
//! index reduction), sharing one set of chain rules.

use super::simplify::simplify;
use super::{BinOp, Builtin, Expr, VarId};

/// Why an expression could not be differentiated.
#[derive(Debug, Clone, PartialEq)]
pub enum DiffError {
    /// A construct whose time derivative is not defined here (e.g. `der` of a non-variable).
    Unsupported(String),
}

impl std::fmt::Display for DiffError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DiffError::Unsupported(what) => write!(f, "cannot differentiate {what}"),
        }
    }
}

/// ∂e/∂wrt, where `wrt` is `Var(v)`, `Der(Var(v))` or `Time`; everything else is held
/// constant.
pub fn partial(e: &Expr, wrt: &Expr) -> Expr {
    let r = chain(e, &mut |leaf| match leaf {
        Expr::Var(_) | Expr::Der(_) | Expr::Time => {
            Ok(Expr::Const(if leaf == wrt { 1.0 } else { 0.0 }))
        }
        _ => Ok(Expr::Const(0.0)),
    });
    // The leaf rule never fails, so neither does the chain rule.
    simplify(r.unwrap_or(Expr::Const(0.0)))
}

/// d e/dt. `der_of(v)` gives the time derivative of variable `v` (for instance `Der(Var(v))`,
/// a derivative variable, or `Const(0)` for a parameter). `der(...)` inside `e` is an error:
/// replace derivatives by variables first.
pub fn time_derivative(e: &Expr, der_of: &mut dyn FnMut(VarId) -> Expr) -> Result<Expr, DiffError> {
    let r = chain(e, &mut |leaf| match leaf {
        Expr::Var(v) => Ok(der_of(*v)),
        Expr::Time => Ok(Expr::Const(1.0)),
        Expr::Der(_) => Err(DiffError::Unsupported(
            "a derivative (second derivatives are introduced as variables)".into(),
        )),
        _ => Ok(Expr::Const(0.0)),
    })?;
    Ok(simplify(r))
}

type Leaf<'a> = dyn FnMut(&Expr) -> Result<Expr, DiffError> + 'a;

fn c(x: f64) -> Expr {
    Expr::Const(x)
}

fn call(b: Builtin, args: Vec<Expr>) -> Expr {
    Expr::Call(b, args)
}

/// The derivative of `e`, with `leaf` giving the derivative of `Var`, `Der` and `Time`.
fn chain(e: &Expr, leaf: &mut Leaf<'_>) -> Result<Expr, DiffError> {
    use Expr::*;
    Ok(match e {
        Const(_) | Pre(_) | Cond(_) | Initial | Terminal | Sample(..) | Not(_) => c(0.0),
        Var(_) | Der(_) | Time => leaf(e)?,
        Neg(a) => Expr::neg(chain(a, leaf)?),
        NoEvent(a) => NoEvent(Box::new(chain(a, leaf)?)),
        Smooth(n, a) => Smooth(n.saturating_sub(1), Box::new(chain(a, leaf)?)),
        Binary(op, a, b) => {
            let (a, b) = (a.as_ref(), b.as_ref());
            match op {
                BinOp::Add => Expr::add(chain(a, leaf)?, chain(b, leaf)?),
                BinOp::Sub => Expr::sub(chain(a, leaf)?, chain(b, leaf)?),
                BinOp::Mul => Expr::add(
                    Expr::mul(chain(a, leaf)?, b.clone()),
                    Expr::mul(a.clone(), chain(b, leaf)?),
                ),
                BinOp::Div => {
                    let da = simplify(chain(a, leaf)?);
                    let db = simplify(chain(b, leaf)?);
                    // (da*b - a*db) / b^2, written as da/b - a*db/b^2; a vanishing term is
                    // left out, so that `0/b` does not stand where the derivative is 0
                    let first = if da.as_const() == Some(0.0) {
                        c(0.0)
                    } else {
                        Expr::div(da, b.clone())
                    };
                    let second = if db.as_const() == Some(0.0) {
                        c(0.0)
                    } else {
                        Expr::div(Expr::mul(a.clone(), db), Expr::pow(b.clone(), c(2.0)))
                    };
                    Expr::sub(first, second)
                }
                BinOp::Pow => {
                    let da = chain(a, leaf)?;
                    let db = chain(b, leaf)?;
                    if let Some(k) = simplify(b.clone()).as_const() {
                        Expr::mul(Expr::mul(c(k), Expr::pow(a.clone(), c(k - 1.0))), da)
                    } else if simplify(db.clone()).as_const() == Some(0.0) {
                        // an exponent that does not change (an Integer loop variable): the
                        // power rule, which stays finite at a = 0
                        Expr::mul(
                            Expr::mul(
                                b.clone(),
                                Expr::pow(a.clone(), Expr::sub(b.clone(), c(1.0))),
                            ),
                            da,
                        )
                    } else {
                        // a^b * (db*log(a) + b*da/a)
                        Expr::mul(
                            e.clone(),
                            Expr::add(
                                Expr::mul(db, call(Builtin::Log, vec![a.clone()])),
                                Expr::div(Expr::mul(b.clone(), da), a.clone()),
                            ),
                        )
                    }
                }
                _ => c(0.0),
            }
        }
        If(cond, a, b) => If(
            cond.clone(),
            Box::new(chain(a, leaf)?),
            Box::new(chain(b, leaf)?),
        ),
        Call(f, args) => call_derivative(*f, args, leaf)?,
        // f(u)' = f'(u, u'): the derivative function is linear in its last inputs
        Fn(r, args) => {
            let mut all = args.clone();
            let mut zero = true;
            for a in args {
                let d = simplify(chain(a, leaf)?);
                zero &= d.as_const() == Some(0.0);
                all.push(d);
            }
            if zero {
                c(0.0)
            } else {
                let d = r.derivative().ok_or_else(|| {
                    DiffError::Unsupported("a function derivative of order 256".into())
                })?;
                Fn(d, all)
            }
        }
        Interp1 {
            table,
            column,
            x,
            deriv,
        } => {
            if *deriv > 0 {
                c(0.0)
            } else {
                Expr::mul(
                    Interp1 {
                        table: *table,
                        column: *column,
                        x: x.clone(),
                        deriv: 1,
                    },
                    chain(x, leaf)?,
                )
            }
        }
        Interp2 {
            table,
            u1,
            u2,
            deriv,
        } => {
            if *deriv > 0 {
                c(0.0)
            } else {
                let d1 = Interp2 {
                    table: *table,
                    u1: u1.clone(),
                    u2: u2.clone(),
                    deriv: 1,
                };
                let d2 = Interp2 {
                    table: *table,
                    u1: u1.clone(),
                    u2: u2.clone(),
                    deriv: 2,
                };
                Expr::add(
                    Expr::mul(d1, chain(u1, leaf)?),
                    Expr::mul(d2, chain(u2, leaf)?),
                )
            }
        }
    })
}

fn call_derivative(f: Builtin, args: &[Expr], leaf: &mut Leaf<'_>) -> Result<Expr, DiffError> {
    use Builtin::*;
    let x = args.first().cloned().unwrap_or(c(0.0));
    let one = |b: Builtin, x: &Expr| call(b, vec![x.clone()]);
    Ok(match f {
        Sign | Floor | Ceil | Integer | Div => c(0.0),
        Atan2 => {
            let y = x;
            let xx = args.get(1).cloned().unwrap_or(c(1.0));
            let dy = chain(&y, leaf)?;
            let dx = chain(&xx, leaf)?;
            let den = Expr::add(Expr::pow(xx.clone(), c(2.0)), Expr::pow(y.clone(), c(2.0)));
            Expr::div(Expr::sub(Expr::mul(xx, dy), Expr::mul(y, dx)), den)
        }
        Min | Max => {
            let b = args.get(1).cloned().unwrap_or(c(0.0));
            let da = chain(&x, leaf)?;
            let db = chain(&b, leaf)?;
            let op = if f == Min { BinOp::Lt } else { BinOp::Gt };
            let cond = Expr::NoEvent(Box::new(Expr::Binary(op, Box::new(x), Box::new(b))));
            Expr::If(Box::new(cond), Box::new(da), Box::new(db))
        }
        Mod | Rem => chain(&x, leaf)?,
        _ => {
            let dx = chain(&x, leaf)?;
            let outer = match f {
                Sin => one(Cos, &x),
                Cos => Expr::neg(one(Sin, &x)),
                Tan => Expr::div(c(1.0), Expr::pow(one(Cos, &x), c(2.0))),
                Asin => Expr::div(
                    c(1.0),
                    one(Sqrt, &Expr::sub(c(1.0), Expr::pow(x.clone(), c(2.0)))),
                ),
                Acos => Expr::neg(Expr::div(
                    c(1.0),
                    one(Sqrt, &Expr::sub(c(1.0), Expr::pow(x.clone(), c(2.0)))),
                )),
                Atan => Expr::div(c(1.0), Expr::add(c(1.0), Expr::pow(x.clone(), c(2.0)))),
                Sinh => one(Cosh, &x),
                Cosh => one(Sinh, &x),
                Tanh => Expr::sub(c(1.0), Expr::pow(one(Tanh, &x), c(2.0))),
                Exp => one(Exp, &x),
                Log => Expr::div(c(1.0), x.clone()),
                Log10 => Expr::div(c(1.0 / std::f64::consts::LN_10), x.clone()),
                Sqrt => Expr::div(c(0.5), one(Sqrt, &x)),
                Abs => Expr::NoEvent(Box::new(one(Sign, &x))),
                _ => c(0.0),
            };
            Expr::mul(outer, dx)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(e: &Expr, x: f64) -> f64 {
        match e {
            Expr::Const(c) => *c,
            Expr::Var(_) => x,
            Expr::Neg(a) => -eval(a, x),
            Expr::NoEvent(a) | Expr::Smooth(_, a) => eval(a, x),
            Expr::Binary(op, a, b) => {
                let (a, b) = (eval(a, x), eval(b, x));
                match op {
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Mul => a * b,
                    BinOp::Div => a / b,
                    BinOp::Pow => a.powf(b),
                    BinOp::Lt => (a < b) as i32 as f64,
                    BinOp::Gt => (a > b) as i32 as f64,
                    _ => f64::NAN,
                }
            }
            Expr::If(c, a, b) => {
                if eval(c, x) != 0.0 {
                    eval(a, x)
                } else {
                    eval(b, x)
                }
            }
            Expr::Call(f, args) => {
                let a = eval(&args[0], x);
                let b = args.get(1).map(|e| eval(e, x)).unwrap_or(0.0);
                match f {
                    Builtin::Sin => a.sin(),
                    Builtin::Cos => a.cos(),
                    Builtin::Tan => a.tan(),
                    Builtin::Asin => a.asin(),
                    Builtin::Acos => a.acos(),
                    Builtin::Atan => a.atan(),
                    Builtin::Atan2 => a.atan2(b),
                    Builtin::Sinh => a.sinh(),
                    Builtin::Cosh => a.cosh(),
                    Builtin::Tanh => a.tanh(),
                    Builtin::Exp => a.exp(),
                    Builtin::Log => a.ln(),
                    Builtin::Log10 => a.log10(),
                    Builtin::Sqrt => a.sqrt(),
                    Builtin::Abs => a.abs(),
                    Builtin::Sign => a.signum(),
                    Builtin::Min => a.min(b),
                    Builtin::Max => a.max(b),
                    _ => f64::NAN,
                }
            }
            _ => f64::NAN,
        }
    }

    /// Every chain rule agrees with a central finite difference.
    #[test]
    fn partial_matches_finite_differences() {
        let x = || Expr::Var(0);
        let cases = [
            Expr::mul(x(), x()),
            Expr::div(c(1.0), x()),
            Expr::pow(x(), c(3.0)),
            Expr::pow(c(2.0), x()),
            Expr::pow(x(), x()),
            call(Builtin::Sin, vec![Expr::mul(c(2.0), x())]),
            call(Builtin::Cos, vec![x()]),
            call(Builtin::Tan, vec![x()]),
            call(Builtin::Asin, vec![Expr::mul(c(0.3), x())]),
            call(Builtin::Acos, vec![Expr::mul(c(0.3), x())]),
            call(Builtin::Atan, vec![x()]),
            call(Builtin::Atan2, vec![x(), c(0.7)]),
            call(Builtin::Atan2, vec![c(0.7), x()]),
            call(Builtin::Sinh, vec![x()]),
            call(Builtin::Cosh, vec![x()]),
            call(Builtin::Tanh, vec![x()]),
            call(Builtin::Exp, vec![Expr::neg(x())]),
            call(Builtin::Log, vec![x()]),
            call(Builtin::Log10, vec![x()]),
            call(Builtin::Sqrt, vec![x()]),
            call(Builtin::Abs, vec![Expr::sub(c(0.5), x())]),
            call(Builtin::Min, vec![x(), c(2.0)]),
            call(Builtin::Max, vec![Expr::mul(x(), x()), c(0.1)]),
        ];
        for e in &cases {
            let d = partial(e, &Expr::Var(0));
            for &x0 in &[0.8, 1.3] {
                let h = 1e-6;
                let fd = (eval(e, x0 + h) - eval(e, x0 - h)) / (2.0 * h);
                let an = eval(&d, x0);
                assert!(
                    (fd - an).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{e:?}: fd {fd} vs {an} at {x0}"
                );
            }
        }
    }

    #[test]
    fn partial_distinguishes_variables_and_derivatives() {
        // f = 3*der(x) + 2*x*y
        let f = Expr::add(
            Expr::mul(c(3.0), Expr::der_var(0)),
            Expr::mul(Expr::mul(c(2.0), Expr::Var(0)), Expr::Var(1)),
        );
        assert_eq!(partial(&f, &Expr::der_var(0)), c(3.0));
        assert_eq!(partial(&f, &Expr::Var(1)), Expr::mul(c(2.0), Expr::Var(0)));
    }

    #[test]
    fn time_derivative_uses_the_given_derivatives() {
        // d/dt (x^2 + time) = 2*x*dx + 1, with der(x) the variable 5
        let e = Expr::add(Expr::pow(Expr::Var(0), c(2.0)), Expr::Time);
        let d = time_derivative(&e, &mut |v| if v == 0 { Expr::Var(5) } else { c(0.0) }).unwrap();
        for &(x, dx) in &[(1.0, 2.0), (-0.5, 3.0)] {
            let val = eval(
                &d.clone().map(&mut |n| match n {
                    Expr::Var(5) => c(dx),
                    Expr::Var(0) => c(x),
                    o => o,
                }),
                0.0,
            );
            assert!((val - (2.0 * x * dx + 1.0)).abs() < 1e-12);
        }
        assert!(time_derivative(&Expr::der_var(0), &mut |_| c(0.0)).is_err());
    }
}
