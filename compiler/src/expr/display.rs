//! Canonical text of expressions, with Modelica syntax and minimal parentheses.

use super::{BinOp, Expr, Table, VarId};
use std::borrow::Cow;
use std::fmt;

/// Displays an expression with variable names taken from `names` (indexed by [`VarId`]).
pub struct ExprDisplay<'a, 'n> {
    /// The expression.
    pub expr: &'a Expr,
    /// Variable names (borrowed from a name table where possible: names are written often).
    pub names: &'a dyn Fn(VarId) -> Cow<'n, str>,
    /// Tables, for the names of interpolation calls.
    pub tables: &'a [Table],
    /// User-defined functions, for the names of their calls.
    pub functions: &'a [crate::function::Function],
}

/// Formats a number canonically: integers without a fraction, others in shortest round-trip form.
pub fn fmt_number(v: f64) -> String {
    Number(v).to_string()
}

/// A number in its canonical form (see [`fmt_number`]), written without an intermediate string.
struct Number(f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_finite() && v == v.trunc() && v.abs() < 1e15 {
            write!(f, "{}", v as i64)
        } else {
            write!(f, "{v:?}")
        }
    }
}

fn prec(e: &Expr) -> u8 {
    match e {
        Expr::If(..) => 0,
        Expr::Binary(op, ..) => match op {
            BinOp::Or => 1,
            BinOp::And => 2,
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne => 4,
            BinOp::Add | BinOp::Sub => 5,
            BinOp::Mul | BinOp::Div => 6,
            BinOp::Pow => 8,
        },
        Expr::Not(_) => 3,
        Expr::Neg(_) => 5,
        Expr::Const(c) if *c < 0.0 => 5,
        _ => 9,
    }
}

impl<'a, 'n> ExprDisplay<'a, 'n> {
    fn sub(&self, e: &'a Expr) -> ExprDisplay<'a, 'n> {
        ExprDisplay {
            expr: e,
            names: self.names,
            tables: self.tables,
            functions: self.functions,
        }
    }

    fn child(&self, f: &mut fmt::Formatter<'_>, e: &'a Expr, min: u8) -> fmt::Result {
        if prec(e) < min {
            f.write_str("(")?;
            fmt::Display::fmt(&self.sub(e), f)?;
            f.write_str(")")
        } else {
            fmt::Display::fmt(&self.sub(e), f)
        }
    }

    fn table_name(&self, t: usize) -> String {
        self.tables
            .get(t)
            .map(|t| t.name.clone())
            .unwrap_or_else(|| format!("table{t}"))
    }
}

impl fmt::Display for ExprDisplay<'_, '_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.expr {
            Expr::Const(c) => fmt::Display::fmt(&Number(*c), f),
            Expr::Time => f.write_str("time"),
            Expr::Var(v) => f.write_str(&(self.names)(*v)),
            Expr::Der(a) => write!(f, "der({})", self.sub(a)),
            Expr::Pre(v) => write!(f, "pre({})", (self.names)(*v)),
            Expr::Neg(a) => {
                f.write_str("-")?;
                self.child(f, a, 6)
            }
            Expr::Not(a) => {
                f.write_str("not ")?;
                self.child(f, a, 4)
            }
            Expr::Binary(op, a, b) => {
                let p = prec(self.expr);
                let sym = match op {
                    BinOp::Add => " + ",
                    BinOp::Sub => " - ",
                    BinOp::Mul => "*",
                    BinOp::Div => "/",
                    BinOp::Pow => "^",
                    BinOp::And => " and ",
                    BinOp::Or => " or ",
                    BinOp::Lt => " < ",
                    BinOp::Le => " <= ",
                    BinOp::Gt => " > ",
                    BinOp::Ge => " >= ",
                    BinOp::Eq => " == ",
                    BinOp::Ne => " <> ",
                };
                // left-associative: the right operand needs parentheses at equal precedence
                let (lmin, rmin) = match op {
                    BinOp::Pow => (p + 1, p + 1),
                    _ if op.is_relation() => (p + 1, p + 1),
                    _ => (p, p + 1),
                };
                self.child(f, a, lmin)?;
                f.write_str(sym)?;
                self.child(f, b, rmin)
            }
            Expr::Call(func, args) => {
                write!(f, "{}(", func.name())?;
                for (i, a) in args.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    write!(f, "{}", self.sub(a))?;
                }
                write!(f, ")")
            }
            Expr::If(c, a, b) => {
                write!(
                    f,
                    "if {} then {} else {}",
                    self.sub(c),
                    self.sub(a),
                    self.sub(b)
                )
            }
            Expr::NoEvent(a) => write!(f, "noEvent({})", self.sub(a)),
            Expr::Smooth(n, a) => write!(f, "smooth({n}, {})", self.sub(a)),
            Expr::Initial => write!(f, "initial()"),
            Expr::Terminal => write!(f, "terminal()"),
            Expr::Sample(a, b) => write!(f, "sample({}, {})", self.sub(a), self.sub(b)),
            Expr::Interp1 {
                table,
                column,
                x,
                deriv,
            } => {
                let name = if *deriv == 0 {
                    "interpolate1D"
                } else {
                    "interpolate1D_der"
                };
                write!(
                    f,
                    "{name}({}, {}, {})",
                    self.table_name(*table),
                    self.sub(x),
                    column + 1
                )
            }
            Expr::Interp2 {
                table,
                u1,
                u2,
                deriv,
            } => {
                let name = match deriv {
                    0 => "interpolate2D",
                    1 => "interpolate2D_du1",
                    _ => "interpolate2D_du2",
                };
                write!(
                    f,
                    "{name}({}, {}, {})",
                    self.table_name(*table),
                    self.sub(u1),
                    self.sub(u2)
                )
            }
            Expr::Cond(k) => write!(f, "cond[{k}]"),
            Expr::Fn(r, args) => {
                let func = self.functions.get(r.id as usize);
                match func {
                    Some(func) => f.write_str(&func.name)?,
                    None => write!(f, "function{}", r.id)?,
                }
                for _ in 0..r.order {
                    f.write_str("'")?;
                }
                f.write_str("(")?;
                for (i, a) in args.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{}", self.sub(a))?;
                }
                f.write_str(")")?;
                // which output, when the function has several (and this is not a derivative,
                // whose slots have generated names)
                match func {
                    Some(func) if func.outputs.len() > 1 && r.order == 0 => {
                        let slot = func.outputs.get(r.output as usize);
                        match slot.and_then(|&k| func.slots.get(k)) {
                            Some(s) => write!(f, ".{}", s.name),
                            None => write!(f, ".{}", r.output + 1),
                        }
                    }
                    _ if r.output > 0 => write!(f, ".{}", r.output + 1),
                    _ => Ok(()),
                }
            }
        }
    }
}
