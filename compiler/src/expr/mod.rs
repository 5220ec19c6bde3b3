//! The symbolic expression IR shared by the middle and the back end.
//!
//! Variables are referred to by index ([`VarId`]) into the variable table of the model that
//! owns the expression (`FlatModel::variables` or `DaeSystem::variables`). Booleans are
//! represented as reals 0/1 when evaluated.

mod diff;
mod display;
mod simplify;

pub use diff::{partial, time_derivative, DiffError};
pub use display::{fmt_number, ExprDisplay};
pub use simplify::{contains, simplify, solve_for};

/// Evaluates a binary operator on numbers (Booleans as 0/1).
pub fn eval_binary(op: BinOp, a: f64, b: f64) -> f64 {
    simplify::fold_binary(op, a, b)
}

/// Evaluates a built-in on numbers; `None` if the arity is wrong.
pub fn eval_builtin(f: Builtin, args: &[f64]) -> Option<f64> {
    simplify::fold_call(f, args)
}

/// Index of a variable in its model's variable table.
pub type VarId = usize;

/// Binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum BinOp {
    /// `a + b`
    Add,
    /// `a - b`
    Sub,
    /// `a * b`
    Mul,
    /// `a / b`
    Div,
    /// `a ^ b`
    Pow,
    /// `a and b`
    And,
    /// `a or b`
    Or,
    /// `a < b`
    Lt,
    /// `a <= b`
    Le,
    /// `a > b`
    Gt,
    /// `a >= b`
    Ge,
    /// `a == b`
    Eq,
    /// `a <> b`
    Ne,
}

impl BinOp {
    /// True for `< <= > >= == <>`.
    pub fn is_relation(self) -> bool {
        matches!(
            self,
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge | BinOp::Eq | BinOp::Ne
        )
    }
}

/// Built-in scalar functions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Builtin {
    /// sin
    Sin,
    /// cos
    Cos,
    /// tan
    Tan,
    /// asin
    Asin,
    /// acos
    Acos,
    /// atan
    Atan,
    /// atan2(y, x)
    Atan2,
    /// sinh
    Sinh,
    /// cosh
    Cosh,
    /// tanh
    Tanh,
    /// exp
    Exp,
    /// log (natural)
    Log,
    /// log10
    Log10,
    /// sqrt
    Sqrt,
    /// abs
    Abs,
    /// sign
    Sign,
    /// min(a, b)
    Min,
    /// max(a, b)
    Max,
    /// floor
    Floor,
    /// ceil
    Ceil,
    /// mod(a, b) = a - floor(a/b)*b
    Mod,
    /// rem(a, b) = a - div(a, b)*b
    Rem,
    /// div(a, b): truncated quotient
    Div,
    /// integer(x) = floor(x)
    Integer,
}

impl Builtin {
    /// Looks a built-in up by its Modelica name.
    pub fn from_name(name: &str) -> Option<Builtin> {
        use Builtin::*;
        Some(match name {
            "sin" => Sin,
            "cos" => Cos,
            "tan" => Tan,
            "asin" => Asin,
            "acos" => Acos,
            "atan" => Atan,
            "atan2" => Atan2,
            "sinh" => Sinh,
            "cosh" => Cosh,
            "tanh" => Tanh,
            "exp" => Exp,
            "log" => Log,
            "log10" => Log10,
            "sqrt" => Sqrt,
            "abs" => Abs,
            "sign" => Sign,
            "min" => Min,
            "max" => Max,
            "floor" => Floor,
            "ceil" => Ceil,
            "mod" => Mod,
            "rem" => Rem,
            "div" => Div,
            "integer" => Integer,
            _ => return None,
        })
    }

    /// The Modelica name.
    pub fn name(self) -> &'static str {
        use Builtin::*;
        match self {
            Sin => "sin",
            Cos => "cos",
            Tan => "tan",
            Asin => "asin",
            Acos => "acos",
            Atan => "atan",
            Atan2 => "atan2",
            Sinh => "sinh",
            Cosh => "cosh",
            Tanh => "tanh",
            Exp => "exp",
            Log => "log",
            Log10 => "log10",
            Sqrt => "sqrt",
            Abs => "abs",
            Sign => "sign",
            Min => "min",
            Max => "max",
            Floor => "floor",
            Ceil => "ceil",
            Mod => "mod",
            Rem => "rem",
            Div => "div",
            Integer => "integer",
        }
    }

    /// Number of arguments.
    pub fn arity(self) -> usize {
        use Builtin::*;
        match self {
            Atan2 | Min | Max | Mod | Rem | Div => 2,
            _ => 1,
        }
    }

    /// True where the function is piecewise constant or has jumps (its relations generate events).
    pub fn is_discontinuous(self) -> bool {
        use Builtin::*;
        matches!(self, Sign | Floor | Ceil | Mod | Rem | Div | Integer)
    }
}

/// A parameter table used by the interpolation built-ins (rows of numbers).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Table {
    /// Name for display (the parameter it came from).
    pub name: String,
    /// Row-major data.
    pub rows: Vec<Vec<f64>>,
}

/// A symbolic scalar expression.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Expr {
    /// A number (also Booleans as 0/1 and Integers).
    Const(f64),
    /// The independent variable `time`.
    Time,
    /// A variable (state, algebraic, discrete or parameter).
    Var(VarId),
    /// `der(e)`; after expansion only `Der(Var(_))` remains.
    Der(Box<Expr>),
    /// `pre(v)`: the value of `v` before the current event.
    Pre(VarId),
    /// Unary minus.
    Neg(Box<Expr>),
    /// Logical not.
    Not(Box<Expr>),
    /// A binary operation.
    Binary(BinOp, Box<Expr>, Box<Expr>),
    /// A built-in function call.
    Call(Builtin, Vec<Expr>),
    /// `if c then a else b`.
    If(Box<Expr>, Box<Expr>, Box<Expr>),
    /// `noEvent(e)`: relations inside do not generate events.
    NoEvent(Box<Expr>),
    /// `smooth(n, e)`: e is n times continuously differentiable.
    Smooth(u32, Box<Expr>),
    /// `initial()`: true during initialization.
    Initial,
    /// `terminal()`: true at the end of a successful simulation.
    Terminal,
    /// `sample(start, interval)`: true at `start + k*interval`.
    Sample(Box<Expr>, Box<Expr>),
    /// Linear interpolation in column `column` (0-based) of table `table` against column 0,
    /// extrapolating linearly from the last two points (constant for a one-row table).
    /// `deriv = 1` gives the slope d/dx instead of the value.
    Interp1 {
        /// Index into the model's tables.
        table: usize,
        /// Output column, 0-based (at least 1).
        column: usize,
        /// Abscissa.
        x: Box<Expr>,
        /// 0: value; 1: derivative with respect to `x`.
        deriv: u8,
    },
    /// Bilinear interpolation in a 2-D table: first row holds u2 breakpoints, first column u1;
    /// clamped at the ends. `deriv` 1 or 2 gives the partial derivative with respect to u1 or u2.
    Interp2 {
        /// Index into the model's tables.
        table: usize,
        /// Row abscissa.
        u1: Box<Expr>,
        /// Column abscissa.
        u2: Box<Expr>,
        /// 0: value; 1: d/du1; 2: d/du2.
        deriv: u8,
    },
    /// The held value of condition `k` of a `DaeSystem` (only after lowering).
    Cond(usize),
    /// A call of a user-defined function (or of one of its derivatives) with all its
    /// inputs; the value is the output the reference names.
    Fn(crate::function::FuncRef, Vec<Expr>),
}

impl Expr {
    /// `a + b`
    #[allow(clippy::should_implement_trait)] // builds a node; not an operator overload
    pub fn add(a: Expr, b: Expr) -> Expr {
        Expr::Binary(BinOp::Add, Box::new(a), Box::new(b))
    }
    /// `a - b`
    #[allow(clippy::should_implement_trait)] // builds a node; not an operator overload
    pub fn sub(a: Expr, b: Expr) -> Expr {
        Expr::Binary(BinOp::Sub, Box::new(a), Box::new(b))
    }
    /// `a * b`
    #[allow(clippy::should_implement_trait)] // builds a node; not an operator overload
    pub fn mul(a: Expr, b: Expr) -> Expr {
        Expr::Binary(BinOp::Mul, Box::new(a), Box::new(b))
    }
    /// `a / b`
    #[allow(clippy::should_implement_trait)] // builds a node; not an operator overload
    pub fn div(a: Expr, b: Expr) -> Expr {
        Expr::Binary(BinOp::Div, Box::new(a), Box::new(b))
    }
    /// `a ^ b`
    pub fn pow(a: Expr, b: Expr) -> Expr {
        Expr::Binary(BinOp::Pow, Box::new(a), Box::new(b))
    }
    /// `-a`
    #[allow(clippy::should_implement_trait)] // builds a node; not an operator overload
    pub fn neg(a: Expr) -> Expr {
        Expr::Neg(Box::new(a))
    }
    /// `der(v)`
    pub fn der_var(v: VarId) -> Expr {
        Expr::Der(Box::new(Expr::Var(v)))
    }

    /// Calls `f` on every direct child.
    pub fn for_each_child(&self, mut f: impl FnMut(&Expr)) {
        match self {
            Expr::Const(_)
            | Expr::Time
            | Expr::Var(_)
            | Expr::Pre(_)
            | Expr::Initial
            | Expr::Terminal
            | Expr::Cond(_) => {}
            Expr::Der(a) | Expr::Neg(a) | Expr::Not(a) | Expr::NoEvent(a) | Expr::Smooth(_, a) => {
                f(a)
            }
            Expr::Interp1 { x, .. } => f(x),
            Expr::Binary(_, a, b) | Expr::Sample(a, b) | Expr::Interp2 { u1: a, u2: b, .. } => {
                f(a);
                f(b)
            }
            Expr::Call(_, args) | Expr::Fn(_, args) => args.iter().for_each(f),
            Expr::If(c, a, b) => {
                f(c);
                f(a);
                f(b)
            }
        }
    }

    /// Rebuilds the expression bottom-up, replacing each node by `f(node)` after its children.
    pub fn map(mut self, f: &mut impl FnMut(Expr) -> Expr) -> Expr {
        self.map_in_place(f);
        self
    }

    /// In-place form of [`Expr::map`]: children are rewritten where they are, so unchanged
    /// nodes keep their allocations.
    pub fn map_in_place(&mut self, f: &mut impl FnMut(Expr) -> Expr) {
        match self {
            Expr::Der(a) | Expr::Neg(a) | Expr::Not(a) | Expr::NoEvent(a) | Expr::Smooth(_, a) => {
                a.map_in_place(f)
            }
            Expr::Interp1 { x, .. } => x.map_in_place(f),
            Expr::Binary(_, a, b) | Expr::Sample(a, b) | Expr::Interp2 { u1: a, u2: b, .. } => {
                a.map_in_place(f);
                b.map_in_place(f);
            }
            Expr::Call(_, args) | Expr::Fn(_, args) => {
                args.iter_mut().for_each(|a| a.map_in_place(f))
            }
            Expr::If(c, a, b) => {
                c.map_in_place(f);
                a.map_in_place(f);
                b.map_in_place(f);
            }
            Expr::Const(_)
            | Expr::Time
            | Expr::Var(_)
            | Expr::Pre(_)
            | Expr::Initial
            | Expr::Terminal
            | Expr::Cond(_) => {}
        }
        let e = std::mem::replace(self, Expr::Const(0.0));
        // the placeholder owns nothing: forgetting it spares a call of `Expr`'s drop glue for
        // every node rewritten (a measurable share of lowering a large model)
        std::mem::forget(std::mem::replace(self, f(e)));
    }

    /// Visits every node, parents before children.
    pub fn walk(&self, f: &mut impl FnMut(&Expr)) {
        f(self);
        self.for_each_child(|c| c.walk(f));
    }

    /// Variables that occur (outside `der` and `pre`), each once, in first-occurrence order.
    pub fn vars(&self) -> Vec<VarId> {
        fn go(e: &Expr, out: &mut Vec<VarId>) {
            match e {
                Expr::Var(v) if !out.contains(v) => out.push(*v),
                Expr::Der(_) => {}
                _ => e.for_each_child(|c| go(c, out)),
            }
        }
        let mut out = Vec::new();
        go(self, &mut out);
        out
    }

    /// Whether a variable of [`Expr::vars`] (outside `der` and `pre`) satisfies `pred`.
    pub fn any_var(&self, mut pred: impl FnMut(VarId) -> bool) -> bool {
        fn go(e: &Expr, pred: &mut dyn FnMut(VarId) -> bool) -> bool {
            match e {
                Expr::Var(v) => pred(*v),
                Expr::Der(_) => false,
                _ => {
                    let mut found = false;
                    e.for_each_child(|c| found = found || go(c, pred));
                    found
                }
            }
        }
        go(self, &mut pred)
    }

    /// Variables whose derivative `der(v)` occurs, each once.
    pub fn der_vars(&self) -> Vec<VarId> {
        let mut out = Vec::new();
        self.walk(&mut |e| {
            if let Expr::Der(inner) = e {
                if let Expr::Var(v) = **inner {
                    if !out.contains(&v) {
                        out.push(v);
                    }
                }
            }
        });
        out
    }

    /// The constant value, if the expression is a constant.
    pub fn as_const(&self) -> Option<f64> {
        match self {
            Expr::Const(c) => Some(*c),
            _ => None,
        }
    }

    /// True if `der(...)` occurs anywhere.
    pub fn has_der(&self) -> bool {
        let mut found = false;
        self.walk(&mut |e| found |= matches!(e, Expr::Der(_)));
        found
    }
}
