//! Algebraic simplification (constant folding, neutral elements, cheap like-term collection)
//! and solving an equation for one unknown when it is linear in it.

use super::diff::partial;
use super::{BinOp, Builtin, Expr};

/// Simplifies bottom-up: folds constants, drops neutral elements (`x + 0`, `x * 1`, `x ^ 1`),
/// annihilates (`x * 0`), removes double negation, collects `a - a` and `a + a`, and picks the
/// branch of an `if` with a constant condition. Never changes the value where it is defined.
pub fn simplify(e: Expr) -> Expr {
    e.map(&mut simplify_node)
}

fn is(e: &Expr, v: f64) -> bool {
    e.as_const() == Some(v)
}

fn simplify_node(e: Expr) -> Expr {
    use Expr::*;
    match e {
        Neg(a) => match *a {
            Const(c) => Const(-c),
            Neg(b) => *b,
            Binary(BinOp::Sub, x, y) => Binary(BinOp::Sub, y, x),
            other => Neg(Box::new(other)),
        },
        Not(a) => match *a {
            Const(c) => Const(if c != 0.0 { 0.0 } else { 1.0 }),
            Not(b) => *b,
            other => Not(Box::new(other)),
        },
        Binary(op, a, b) => binary(op, a, b),
        If(c, a, b) => match c.as_const() {
            Some(v) if v != 0.0 => *a,
            Some(_) => *b,
            None if a == b => *a,
            None => If(c, a, b),
        },
        NoEvent(a) if matches!(*a, Const(_) | Var(_) | Time) => *a,
        Smooth(_, a) if matches!(*a, Const(_) | Var(_) | Time) => *a,
        Call(f, args) => {
            if args.iter().all(|a| a.as_const().is_some()) && !args.is_empty() {
                let v: Vec<f64> = args.iter().filter_map(Expr::as_const).collect();
                if let Some(r) = fold_call(f, &v) {
                    if r.is_finite() {
                        return Const(r);
                    }
                }
            }
            Call(f, args)
        }
        other => other,
    }
}

/// Folds a built-in with constant arguments.
pub(crate) fn fold_call(f: Builtin, v: &[f64]) -> Option<f64> {
    use Builtin::*;
    let a = *v.first()?;
    let b = v.get(1).copied();
    Some(match f {
        Sin => a.sin(),
        Cos => a.cos(),
        Tan => a.tan(),
        Asin => a.asin(),
        Acos => a.acos(),
        Atan => a.atan(),
        Atan2 => a.atan2(b?),
        Sinh => a.sinh(),
        Cosh => a.cosh(),
        Tanh => a.tanh(),
        Exp => a.exp(),
        Log => a.ln(),
        Log10 => a.log10(),
        Sqrt => a.sqrt(),
        Abs => a.abs(),
        Sign => {
            if a > 0.0 {
                1.0
            } else if a < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
        Min => a.min(b?),
        Max => a.max(b?),
        Floor | Integer => a.floor(),
        Ceil => a.ceil(),
        Mod => a - (a / b?).floor() * b?,
        Rem => a - (a / b?).trunc() * b?,
        Div => (a / b?).trunc(),
    })
}

/// Evaluates a binary operator on numbers (Booleans as 0/1).
pub(crate) fn fold_binary(op: BinOp, x: f64, y: f64) -> f64 {
    let t = |b: bool| if b { 1.0 } else { 0.0 };
    match op {
        BinOp::Add => x + y,
        BinOp::Sub => x - y,
        BinOp::Mul => x * y,
        BinOp::Div => x / y,
        BinOp::Pow => x.powf(y),
        BinOp::And => t(x != 0.0 && y != 0.0),
        BinOp::Or => t(x != 0.0 || y != 0.0),
        BinOp::Lt => t(x < y),
        BinOp::Le => t(x <= y),
        BinOp::Gt => t(x > y),
        BinOp::Ge => t(x >= y),
        BinOp::Eq => t(x == y),
        BinOp::Ne => t(x != y),
    }
}

fn binary(op: BinOp, a: Box<Expr>, b: Box<Expr>) -> Expr {
    use Expr::*;
    if let (Some(x), Some(y)) = (a.as_const(), b.as_const()) {
        let r = fold_binary(op, x, y);
        if r.is_finite() {
            return Const(r);
        }
    }
    // the common case keeps both boxes
    let trivial = match op {
        BinOp::Add | BinOp::Sub => {
            !(is(&a, 0.0) || is(&b, 0.0) || a == b || matches!(*a, Neg(_)) || matches!(*b, Neg(_)))
        }
        BinOp::Mul => {
            a.as_const().is_none()
                && b.as_const().is_none()
                && !(matches!(*a, Neg(_)) && matches!(*b, Neg(_)))
        }
        BinOp::Div => !is(&b, 1.0) && !is(&a, 0.0),
        BinOp::Pow => !is(&b, 1.0) && !is(&b, 0.0),
        BinOp::And | BinOp::Or => a.as_const().is_none() && b.as_const().is_none(),
        _ => true,
    };
    if trivial {
        return Binary(op, a, b);
    }
    let (a, b) = (*a, *b);
    match op {
        BinOp::Add => {
            if is(&a, 0.0) {
                b
            } else if is(&b, 0.0) {
                a
            } else if a == b {
                Expr::mul(Const(2.0), a)
            } else if let Neg(nb) = b {
                binary(BinOp::Sub, Box::new(a), nb)
            } else if let Neg(na) = a {
                binary(BinOp::Sub, Box::new(b), na)
            } else {
                Expr::add(a, b)
            }
        }
        BinOp::Sub => {
            if is(&b, 0.0) {
                a
            } else if is(&a, 0.0) {
                simplify_node(Neg(Box::new(b)))
            } else if a == b {
                Const(0.0)
            } else if let Neg(nb) = b {
                binary(BinOp::Add, Box::new(a), nb)
            } else {
                Expr::sub(a, b)
            }
        }
        BinOp::Mul => {
            if is(&a, 0.0) || is(&b, 0.0) {
                Const(0.0)
            } else if is(&a, 1.0) {
                b
            } else if is(&b, 1.0) {
                a
            } else if is(&a, -1.0) {
                simplify_node(Neg(Box::new(b)))
            } else if is(&b, -1.0) {
                simplify_node(Neg(Box::new(a)))
            } else if let (Some(x), Binary(BinOp::Mul, ba, bb)) = (a.as_const(), &b) {
                // c1 * (c2 * e) -> (c1*c2) * e
                if let Some(y) = ba.as_const() {
                    Expr::mul(Const(x * y), (**bb).clone())
                } else {
                    Expr::mul(a, b)
                }
            } else if b.as_const().is_some() && a.as_const().is_none() {
                // constants first
                binary(BinOp::Mul, Box::new(b), Box::new(a))
            } else if let (Neg(na), Neg(nb)) = (&a, &b) {
                binary(BinOp::Mul, na.clone(), nb.clone())
            } else {
                Expr::mul(a, b)
            }
        }
        BinOp::Div => {
            if is(&b, 1.0) {
                a
            } else if is(&a, 0.0) && b.as_const().is_some_and(|v| v != 0.0) {
                Const(0.0)
            } else {
                Expr::div(a, b)
            }
        }
        BinOp::Pow => {
            if is(&b, 1.0) {
                a
            } else if is(&b, 0.0) {
                Const(1.0)
            } else {
                Expr::pow(a, b)
            }
        }
        BinOp::And => {
            if is(&a, 0.0) || is(&b, 0.0) {
                Const(0.0)
            } else if a.as_const().is_some() {
                b
            } else if b.as_const().is_some() {
                a
            } else {
                Binary(op, Box::new(a), Box::new(b))
            }
        }
        BinOp::Or => {
            if a.as_const().is_some_and(|v| v != 0.0) || b.as_const().is_some_and(|v| v != 0.0) {
                Const(1.0)
            } else if is(&a, 0.0) {
                b
            } else if is(&b, 0.0) {
                a
            } else {
                Binary(op, Box::new(a), Box::new(b))
            }
        }
        _ => Binary(op, Box::new(a), Box::new(b)),
    }
}

/// True if `e` contains `wrt` (a `Var` or `Der(Var)`), outside `pre`.
pub fn contains(e: &Expr, wrt: &Expr) -> bool {
    let mut found = false;
    e.walk(&mut |n| found |= n == wrt);
    found
}

/// Solves `residual = 0` for `wrt` when the residual is linear in it with a coefficient that
/// does not vanish structurally: returns `Some(value)` with `wrt = value`, else `None`.
pub fn solve_for(residual: &Expr, wrt: &Expr) -> Option<Expr> {
    if !contains(residual, wrt) {
        return None;
    }
    let a = partial(residual, wrt);
    if contains(&a, wrt) || is(&a, 0.0) {
        return None;
    }
    // A coefficient that depends on an `if` may vanish in one branch: not safely solvable.
    let mut has_if = false;
    a.walk(&mut |n| has_if |= matches!(n, Expr::If(..)));
    if has_if {
        return None;
    }
    let rest =
        simplify(
            residual
                .clone()
                .map(&mut |n| if &n == wrt { Expr::Const(0.0) } else { n }),
        );
    let value = match a.as_const() {
        Some(1.0) => Expr::neg(rest),
        Some(-1.0) => rest,
        _ => Expr::div(Expr::neg(rest), a),
    };
    Some(simplify(value))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_and_drops_neutral_elements() {
        let x = Expr::Var(0);
        assert_eq!(
            simplify(Expr::add(
                Expr::mul(Expr::Const(1.0), x.clone()),
                Expr::Const(0.0)
            )),
            x
        );
        assert_eq!(
            simplify(Expr::mul(Expr::Const(2.0), Expr::Const(3.5))),
            Expr::Const(7.0)
        );
        assert_eq!(simplify(Expr::sub(x.clone(), x.clone())), Expr::Const(0.0));
        assert_eq!(
            simplify(Expr::mul(x.clone(), Expr::Const(0.0))),
            Expr::Const(0.0)
        );
        assert_eq!(simplify(Expr::neg(Expr::neg(x.clone()))), x);
        assert_eq!(simplify(Expr::pow(x.clone(), Expr::Const(1.0))), x);
        assert_eq!(
            simplify(Expr::If(
                Box::new(Expr::Const(1.0)),
                Box::new(x.clone()),
                Box::new(Expr::Const(3.0))
            )),
            x
        );
        // 1/0 is not folded into inf
        assert!(matches!(
            simplify(Expr::div(Expr::Const(1.0), Expr::Const(0.0))),
            Expr::Binary(..)
        ));
    }

    #[test]
    fn solves_linear_equations() {
        // 2*x + y - 4 = 0  ->  x = (4 - y)/2
        let r = Expr::sub(
            Expr::add(Expr::mul(Expr::Const(2.0), Expr::Var(0)), Expr::Var(1)),
            Expr::Const(4.0),
        );
        let s = solve_for(&r, &Expr::Var(0)).unwrap();
        let back = simplify(
            r.clone()
                .map(&mut |n| if n == Expr::Var(0) { s.clone() } else { n }),
        );
        // substitute y = 1 and check the residual vanishes
        let at = simplify(back.map(&mut |n| {
            if n == Expr::Var(1) {
                Expr::Const(1.0)
            } else {
                n
            }
        }));
        assert_eq!(at, Expr::Const(0.0));
        // time - 0.5 = 0 for time (the instant of a time event); 3*time is linear too
        let te = Expr::sub(Expr::Time, Expr::Const(0.5));
        assert_eq!(solve_for(&te, &Expr::Time), Some(Expr::Const(0.5)));
        let te3 = Expr::sub(Expr::mul(Expr::Const(3.0), Expr::Time), Expr::Var(1));
        let at3 = solve_for(&te3, &Expr::Time).unwrap();
        assert!(!contains(&at3, &Expr::Time) && contains(&at3, &Expr::Var(1)));
        // nonlinear: x^2 - 1 = 0 is not solved
        let nl = Expr::sub(Expr::pow(Expr::Var(0), Expr::Const(2.0)), Expr::Const(1.0));
        assert!(solve_for(&nl, &Expr::Var(0)).is_none());
        // der(x) - v = 0 for der(x)
        let d = Expr::sub(Expr::der_var(0), Expr::Var(1));
        assert_eq!(solve_for(&d, &Expr::der_var(0)), Some(Expr::Var(1)));
    }
}
