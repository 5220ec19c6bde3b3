//! Conversion of AST expressions and equations into the IR, with `for` loops unrolled,
//! parameter `if`s decided, and `when` clauses collected.

use super::connect::Connection;
use super::eval::{EvalError, Resolved, Val};
use super::tree::{Bound, Flattener, Scope};
use crate::expr::{BinOp, Builtin, Expr};
use crate::flat::{
    Assertion, EquationOrigin, FlatEquation, ScalarType, WhenBranch, WhenClause, WhenStatement,
};
use crate::resolve::codes;
use hmcc_lang::ast::{self, EquationKind, ExprKind, UnaryOp};
use hmcc_lang::{Diagnostic, Loc};

type Iters = Vec<(String, f64)>;

/// Modelica built-in operators and functions that hmcc does not provide: a call gets an
/// "unsupported" error rather than "unknown function".
const UNSUPPORTED_BUILTINS: [&str; 12] = [
    "delay",
    "spatialDistribution",
    "cardinality",
    "inStream",
    "actualStream",
    "getInstanceName",
    "ndims",
    "cross",
    "skew",
    "outerProduct",
    "symmetric",
    "diagonal",
];

impl Flattener<'_, '_> {
    /// The IR expression of a modifier value.
    pub fn bound_expr(&mut self, b: &Bound) -> Expr {
        match b {
            Bound::Value(v) => Expr::Const(*v),
            Bound::Ast(e, s) => self.convert_or_report(e, *s, &vec![]),
        }
    }

    fn convert_or_report(&mut self, e: &ast::Expr, scope: Scope, iters: &Iters) -> Expr {
        self.array_hit = false;
        let r = match self.convert(e, scope, iters) {
            Err(_) if self.array_hit => self.shaped(e, scope, iters).and_then(|s| {
                if s.dims.is_empty() {
                    Ok(s.elems.into_iter().next().unwrap_or(Expr::Const(0.0)))
                } else {
                    Err(
                        Diagnostic::error(codes::INVALID, "expected a scalar, found an array")
                            .with_primary(self.loc_in(scope, e.span), "array value"),
                    )
                }
            }),
            r => r,
        };
        match r {
            Ok(x) => x,
            Err(d) => {
                self.error(d);
                Expr::Const(0.0)
            }
        }
    }

    /// The variable that `r`, resolved to the scalar element `elem` of node `node`, denotes
    /// (an array element when `r` has subscripts).
    fn flat_var(
        &mut self,
        (node, elem): (usize, usize),
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &Iters,
    ) -> Result<Expr, Diagnostic> {
        let subs = r
            .parts
            .last()
            .map(|p| p.subscripts.clone())
            .unwrap_or_default();
        if subs.is_empty() {
            if let Some(id) = self.scalar_var(node, elem) {
                return Ok(Expr::Var(id));
            }
        }
        let flat = self.flat_name(node, elem);
        let name = if subs.is_empty() {
            flat.clone()
        } else {
            let mut idx = vec![];
            let dims = self
                .array_vars
                .get(&flat)
                .map(|(_, d)| d.clone())
                .unwrap_or_default();
            for (k, s) in subs.iter().enumerate() {
                let inner = super::eval::with_end(iters, dims.get(k).copied().unwrap_or(0));
                match s {
                    ast::Subscript::Expr(x) => match self.eval(x, scope, &inner) {
                        Ok(Val::Num(v)) => idx.push((v as i64).to_string()),
                        Ok(Val::Arr(_)) => {
                            // a slice (`a[2:n]`): the array path converts the equation
                            self.array_hit = true;
                            return Err(Diagnostic::error(
                                codes::INVALID,
                                "a slice is an array, where a scalar is needed",
                            )
                            .with_primary(self.loc_in(scope, x.span), "slice"));
                        }
                        Err(EvalError::NotConstant(_)) => {
                            return Err(Diagnostic::error(
                                codes::NOT_CONSTANT,
                                "subscripts must be known at compile time",
                            )
                            .with_primary(
                                self.loc_in(scope, x.span),
                                "not a parameter expression",
                            ))
                        }
                        Err(EvalError::Error(d)) => return Err(d),
                    },
                    ast::Subscript::Colon(span) => {
                        self.array_hit = true;
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            "a slice is an array, where a scalar is needed",
                        )
                        .with_primary(self.loc_in(scope, *span), "slice"));
                    }
                }
            }
            format!("{flat}[{}]", idx.join(","))
        };
        match self.model.var_id(&name) {
            Some(id) => Ok(Expr::Var(id)),
            None => {
                let decl = std::rc::Rc::clone(self.nodes[node].elements.at(elem));
                if matches!(
                    decl.kind,
                    super::tree::ElemKind::Scalar {
                        base: super::tree::Base::String,
                        ..
                    }
                ) {
                    return Err(Diagnostic::error(
                        codes::UNSUPPORTED,
                        format!("`{name}` is a String variable, and hmcc has no String values in equations"),
                    )
                    .with_primary(self.loc_in(scope, r.span), "a String used as a value")
                    .with_secondary(decl.loc, "declared as a String here")
                    .with_hint("Strings may only be literals (in `assert`, `terminate` and descriptions); use an Integer or an enumeration to tell cases apart"));
                }
                let is_array = self
                    .model
                    .variables
                    .keys()
                    .any(|k| k.starts_with(&format!("{flat}[")));
                self.array_hit |= is_array;
                let msg = if is_array {
                    format!("`{name}` is an array (or the index is out of range); index it, e.g. `{flat}[1]`")
                } else {
                    format!("unknown variable `{name}`")
                };
                Err(Diagnostic::error(codes::UNKNOWN_VARIABLE, msg)
                    .with_primary(self.loc_in(scope, r.span), "here"))
            }
        }
    }

    /// Converts an expression written in `scope`.
    pub fn convert(
        &mut self,
        e: &ast::Expr,
        scope: Scope,
        iters: &Iters,
    ) -> Result<Expr, Diagnostic> {
        Ok(match &e.kind {
            ExprKind::Integer(i) => Expr::Const(*i as f64),
            ExprKind::Real(r) => Expr::Const(*r),
            ExprKind::Bool(b) => Expr::Const(if *b { 1.0 } else { 0.0 }),
            ExprKind::String(_) => {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    "a string cannot be used as a value here",
                )
                .with_primary(self.loc_in(scope, e.span), "string"))
            }
            ExprKind::End | ExprKind::Range { .. } | ExprKind::Array(_) | ExprKind::Matrix(_) => {
                self.array_hit = true;
                return Err(Diagnostic::error(
                    codes::UNSUPPORTED,
                    "array expressions are only supported in parameter bindings",
                )
                .with_primary(self.loc_in(scope, e.span), "array expression")
                .with_hint("write scalar equations, using a `for` loop for arrays"));
            }
            ExprKind::Ref(r) => match self.resolve_ref(r, scope, iters) {
                Ok(Resolved::Time) => Expr::Time,
                Ok(Resolved::Value(Val::Num(v))) => Expr::Const(v),
                Ok(Resolved::Value(Val::Arr(_)))
                | Ok(Resolved::Composite { .. })
                | Ok(Resolved::CompositeArray { .. })
                | Ok(Resolved::Removed) => {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!("`{}` is not a scalar", ref_text(r)),
                    )
                    .with_primary(self.loc_in(scope, r.span), "expected a scalar variable"))
                }
                Ok(Resolved::Scalar { node, elem }) => {
                    self.flat_var((node, elem), r, scope, iters)?
                }
                Err(EvalError::Error(d)) => return Err(d),
                Err(EvalError::NotConstant(v)) => {
                    return Err(Diagnostic::error(
                        codes::UNKNOWN_VARIABLE,
                        format!("cannot resolve `{v}`"),
                    )
                    .with_primary(self.loc_in(scope, r.span), "here"))
                }
            },
            ExprKind::Unary { op, operand } => {
                let x = self.convert(operand, scope, iters)?;
                if *op == UnaryOp::Neg
                    && (super::eval::boolean_syntax(operand) || self.boolean_var(&x))
                {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "a Boolean cannot be negated with `-`",
                    )
                    .with_primary(self.loc_in(scope, operand.span), "a Boolean")
                    .with_hint("use `not` for a Boolean, or `if b then -1 else 0` for a number"));
                }
                match op {
                    UnaryOp::Neg => Expr::neg(x),
                    UnaryOp::Plus => x,
                    UnaryOp::Not => Expr::Not(Box::new(x)),
                }
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let a = self.convert(lhs, scope, iters)?;
                let b = self.convert(rhs, scope, iters)?;
                let (ba, bb) = (self.boolean_var(&a), self.boolean_var(&b));
                let typed = |x: &ast::Expr| {
                    (std::ptr::eq(x, &**lhs) && ba) || (std::ptr::eq(x, &**rhs) && bb)
                };
                if let Some(side) = super::eval::boolean_arithmetic(*op, lhs, rhs, typed) {
                    return Err(super::eval::boolean_operand_error(
                        *op,
                        self.loc_in(scope, side.span),
                    ));
                }
                Expr::Binary(super::eval::map_op(*op), Box::new(a), Box::new(b))
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                let mut out = self.convert(else_value, scope, iters)?;
                for (c, v) in branches.iter().rev() {
                    let c = self.convert(c, scope, iters)?;
                    let v = self.convert(v, scope, iters)?;
                    out = Expr::If(Box::new(c), Box::new(v), Box::new(out));
                }
                out
            }
            ExprKind::Call { func, args } => self.convert_call(e, func, args, scope, iters)?,
            ExprKind::Reduction {
                func,
                body,
                iterators,
            } => self.reduction_expr(e, func.as_ref(), body, iterators, scope, iters)?,
        })
    }

    fn convert_call(
        &mut self,
        e: &ast::Expr,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        scope: Scope,
        iters: &Iters,
    ) -> Result<Expr, Diagnostic> {
        let name = ref_text(func);
        let loc = self.loc_in(scope, e.span);
        let arity = |n: usize| check_arity(&name, args.len(), n, loc);
        let var_of = |me: &mut Self, a: &ast::Expr| -> Result<usize, Diagnostic> {
            match me.convert(a, scope, iters)? {
                Expr::Var(v) => Ok(v),
                _ => Err(Diagnostic::error(
                    codes::INVALID,
                    format!("the argument of `{name}` must be a variable"),
                )
                .with_primary(me.loc_in(scope, a.span), "here")),
            }
        };
        Ok(match name.as_str() {
            "der" => {
                arity(1)?;
                Expr::Der(Box::new(self.convert(&args[0].value, scope, iters)?))
            }
            "pre" => {
                arity(1)?;
                Expr::Pre(var_of(self, &args[0].value)?)
            }
            "edge" => {
                arity(1)?;
                let v = var_of(self, &args[0].value)?;
                if self.model.variables[v].ty != ScalarType::Boolean {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "`edge` needs a Boolean, but `{}` is {}",
                            self.model.variables[v].name,
                            match self.model.variables[v].ty {
                                ScalarType::Integer => "an Integer",
                                _ => "a Real",
                            }
                        ),
                    )
                    .with_primary(self.loc_in(scope, args[0].value.span), "not a Boolean")
                    .with_hint("edge(b) is true when b becomes true; for a number, write edge(x > threshold)"));
                }
                Expr::Binary(
                    BinOp::And,
                    Box::new(Expr::Var(v)),
                    Box::new(Expr::Not(Box::new(Expr::Pre(v)))),
                )
            }
            "change" => {
                arity(1)?;
                let v = var_of(self, &args[0].value)?;
                Expr::Binary(BinOp::Ne, Box::new(Expr::Var(v)), Box::new(Expr::Pre(v)))
            }
            // the position of an enumeration literal: enumeration values already are
            "Integer" => {
                arity(1)?;
                let x = self.convert(&args[0].value, scope, iters)?;
                let real = match &x {
                    Expr::Var(v) => (self.model.var(*v).ty == ScalarType::Real)
                        .then(|| format!("`{}`", self.model.var(*v).name)),
                    Expr::Const(c) => (c.fract() != 0.0).then(|| crate::expr::fmt_number(*c)),
                    Expr::Time => Some("`time`".to_string()),
                    _ => None,
                };
                if let Some(what) = real {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!("`Integer` converts an enumeration value, and {what} is a Real"),
                    )
                    .with_primary(loc, "not an enumeration value")
                    .with_hint("`integer(x)` gives the largest Integer not above a Real x"));
                }
                x
            }
            "initial" => Expr::Initial,
            "terminal" => Expr::Terminal,
            "noEvent" => {
                arity(1)?;
                Expr::NoEvent(Box::new(self.convert(&args[0].value, scope, iters)?))
            }
            // semiLinear(x, k_pos, k_neg) = if x >= 0 then k_pos*x else k_neg*x, continuous in
            // x, so without an event at x = 0
            "semiLinear" => {
                arity(3)?;
                let x = self.convert(&args[0].value, scope, iters)?;
                let pos = self.convert(&args[1].value, scope, iters)?;
                let neg = self.convert(&args[2].value, scope, iters)?;
                Expr::NoEvent(Box::new(Expr::If(
                    Box::new(Expr::Binary(
                        BinOp::Ge,
                        Box::new(x.clone()),
                        Box::new(Expr::Const(0.0)),
                    )),
                    Box::new(Expr::mul(pos, x.clone())),
                    Box::new(Expr::mul(neg, x)),
                )))
            }
            "smooth" => {
                arity(2)?;
                let n = self
                    .eval_num_in(&args[0].value, scope, iters)
                    .unwrap_or(0.0);
                Expr::Smooth(
                    n as u32,
                    Box::new(self.convert(&args[1].value, scope, iters)?),
                )
            }
            "homotopy" => {
                if args.is_empty() {
                    arity(2)?;
                }
                self.convert(&args[0].value, scope, iters)?
            }
            "sample" => {
                arity(2)?;
                // a known interval must advance time, or the sample instants never end
                for (k, what) in [(0, "start"), (1, "interval")] {
                    if let Ok(Val::Num(x)) = self.eval(&args[k].value, scope, iters) {
                        let bad = !x.is_finite() || (k == 1 && x <= 0.0);
                        if bad {
                            return Err(Diagnostic::error(
                                codes::INVALID,
                                format!("the {what} of `sample(start, interval)` is {x}"),
                            )
                            .with_primary(self.loc_in(scope, args[k].value.span), "here")
                            .with_hint("the start must be finite and the interval positive"));
                        }
                    }
                }
                let a = self.convert(&args[0].value, scope, iters)?;
                let b = self.convert(&args[1].value, scope, iters)?;
                Expr::Sample(Box::new(a), Box::new(b))
            }
            "size" => match self.eval(e, scope, iters) {
                Ok(Val::Num(x)) => Expr::Const(x),
                Ok(_) => {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "size(A) without a dimension is an array",
                    )
                    .with_primary(loc, "give the dimension: size(A, 1)"))
                }
                Err(EvalError::Error(d)) => return Err(d),
                Err(EvalError::NotConstant(v)) => {
                    return Err(Diagnostic::error(
                        codes::NOT_CONSTANT,
                        format!("size of `{v}` is not known"),
                    )
                    .with_primary(loc, "here"))
                }
            },
            "interpolate1D" | "interpolate2D" => {
                arity(3)?;
                if let Some(named) = args.iter().find_map(|a| a.name.as_ref()) {
                    let form = if name == "interpolate1D" {
                        "interpolate1D(table, u, column)"
                    } else {
                        "interpolate2D(table, u1, u2)"
                    };
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!("`{name}` has no argument named `{}`", named.name),
                    )
                    .with_primary(self.loc_in(scope, named.span), "named argument")
                    .with_hint(format!("give the arguments by position: `{form}`")));
                }
                let two_d = name == "interpolate2D";
                let (table_name, rows) = self.table_arg(&args[0].value, scope, iters, two_d)?;
                let t = self.table_for(&table_name, rows.clone());
                let u = self.convert(&args[1].value, scope, iters)?;
                if name == "interpolate1D" {
                    let at = self.loc_in(scope, args[2].value.span);
                    let width = rows.first().map(|r| r.len()).unwrap_or(0);
                    let Some(col) = self.eval_num_in(&args[2].value, scope, iters) else {
                        return Err(Diagnostic::error(
                            codes::NOT_CONSTANT,
                            format!(
                                "the column of table `{table_name}` must be known at compile time"
                            ),
                        )
                        .with_primary(at, "column index")
                        .with_hint("give the column as an Integer parameter or literal"));
                    };
                    if col.fract() != 0.0 || col < 2.0 || col > width as f64 {
                        let mut d = Diagnostic::error(codes::INVALID, format!("column {col} is outside the table `{table_name}` (columns 2..{width} hold values)"))
                            .with_hint(format!("column 1 holds the abscissa; pick a column from 2 to {width}"));
                        d = match self.written_at(&args[2].value, scope, iters) {
                            Some(w) => d
                                .with_primary(w, "column index given here")
                                .with_secondary(at, "used here"),
                            None => d.with_primary(at, "column index"),
                        };
                        return Err(d);
                    }
                    let col = col as usize;
                    Expr::Interp1 {
                        table: t,
                        column: col - 1,
                        x: Box::new(u),
                        deriv: 0,
                    }
                } else {
                    let u2 = self.convert(&args[2].value, scope, iters)?;
                    Expr::Interp2 {
                        table: t,
                        u1: Box::new(u),
                        u2: Box::new(u2),
                        deriv: 0,
                    }
                }
            }
            _ if super::array::ARRAY_FUNCTIONS.contains(&name.as_str())
                || (matches!(name.as_str(), "min" | "max") && args.len() == 1) =>
            {
                self.array_hit = true;
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!("`{name}` of an array cannot be used here"),
                )
                .with_primary(loc, "array function"));
            }
            _ => match Builtin::from_name(&name) {
                Some(b) => {
                    arity(b.arity())?;
                    let xs = args
                        .iter()
                        .map(|a| self.convert(&a.value, scope, iters))
                        .collect::<Result<Vec<_>, _>>()?;
                    Expr::Call(b, xs)
                }
                None if UNSUPPORTED_BUILTINS.contains(&name.as_str()) => {
                    return Err(Diagnostic::error(
                        codes::UNSUPPORTED,
                        format!("the Modelica built-in `{name}` is not supported by hmcc"),
                    )
                    .with_primary(self.loc_in(scope, func.span), "unsupported built-in")
                    .with_hint("see docs/language.md for the built-in functions hmcc provides"));
                }
                None => {
                    if let Some(class) = self.user_function(func, scope.lexical) {
                        let v = self.function_value(
                            class,
                            func,
                            args,
                            (loc, scope.lexical),
                            &mut |me, a| me.shaped(a, scope, iters),
                        )?;
                        return match v {
                            v if v.is_scalar() => {
                                Ok(v.elems.into_iter().next().unwrap_or(Expr::Const(0.0)))
                            }
                            v => {
                                // an array-valued call: the array path converts the equation
                                self.array_hit = true;
                                Err(Diagnostic::error(
                                    codes::INVALID,
                                    format!(
                                        "`{name}` returns an array of size {}, where a scalar is needed",
                                        super::array::dims_text(&v.dims)
                                    ),
                                )
                                .with_primary(loc, "array value"))
                            }
                        };
                    }
                    let known = [
                        "der",
                        "pre",
                        "edge",
                        "change",
                        "noEvent",
                        "smooth",
                        "sample",
                        "size",
                        "interpolate1D",
                        "interpolate2D",
                        "sin",
                        "cos",
                        "exp",
                        "sqrt",
                        "abs",
                        "max",
                        "min",
                    ];
                    let mut d = Diagnostic::error(
                        codes::UNKNOWN_FUNCTION,
                        format!("unknown function `{name}`"),
                    )
                    .with_primary(self.loc_in(scope, func.span), "not a built-in function");
                    if let Some(s) = crate::resolve::closest(&name, known.iter().copied()) {
                        d = d.with_hint(format!("did you mean `{s}`?"));
                    }
                    return Err(d);
                }
            },
        })
    }

    /// Where the value of the parameter that `a` names was written (the modifier of the
    /// user's component, say), if `a` names one with a binding.
    fn written_at(&mut self, a: &ast::Expr, scope: Scope, iters: &Iters) -> Option<Loc> {
        let ExprKind::Ref(r) = &a.kind else {
            return None;
        };
        let Ok(Resolved::Scalar { node, elem }) = self.resolve_ref(r, scope, iters) else {
            return None;
        };
        match &self.nodes[node].elements.at(elem).modifier.binding {
            Some(Bound::Ast(b, s)) => Some(self.loc_in(*s, b.span)),
            _ => None,
        }
    }

    /// The text of a String expression known at compile time: a literal, a String parameter
    /// or constant bound to one, or a concatenation of those with `+`.
    fn string_value(&mut self, a: &ast::Expr, scope: Scope, iters: &Iters) -> Option<String> {
        self.string_within(a, scope, iters, 32)
    }

    /// [`Self::string_value`], following at most `depth` parameter bindings (they may cycle).
    fn string_within(
        &mut self,
        a: &ast::Expr,
        scope: Scope,
        iters: &Iters,
        depth: usize,
    ) -> Option<String> {
        let depth = depth.checked_sub(1)?;
        match &a.kind {
            ExprKind::String(s) => Some(s.clone()),
            ExprKind::Binary {
                op: ast::BinaryOp::Add,
                lhs,
                rhs,
            } => Some(
                self.string_within(lhs, scope, iters, depth)?
                    + &self.string_within(rhs, scope, iters, depth)?,
            ),
            ExprKind::Ref(r) => {
                let Ok(Resolved::Scalar { node, elem }) = self.resolve_ref(r, scope, iters) else {
                    return None;
                };
                let Some(Bound::Ast(b, s)) =
                    self.nodes[node].elements.at(elem).modifier.binding.clone()
                else {
                    return None;
                };
                self.string_within(&b, s, &Vec::new(), depth)
            }
            _ => None,
        }
    }

    /// Whether `x` is a Boolean variable or its `pre`.
    fn boolean_var(&self, x: &Expr) -> bool {
        matches!(x, Expr::Var(v) | Expr::Pre(v) if self.model.variables[*v].ty == ScalarType::Boolean)
    }

    /// The table `a` of an interpolation: its name and rows, rectangular, with abscissae
    /// (column 1, and for `two_d` also row 1) that never decrease.
    fn table_arg(
        &mut self,
        a: &ast::Expr,
        scope: Scope,
        iters: &Iters,
        two_d: bool,
    ) -> Result<(String, Vec<Vec<f64>>), Diagnostic> {
        let here = self.loc_in(scope, a.span);
        let written = self.written_at(a, scope, iters);
        let name = match &a.kind {
            ExprKind::Ref(r) => match self.resolve_ref(r, scope, iters) {
                Ok(Resolved::Scalar { node, elem }) => self.flat_name(node, elem),
                _ => ref_text(r),
            },
            _ => "table".to_string(),
        };
        match self.eval(a, scope, iters) {
            Ok(v) => match v.rows() {
                Some(rows) if !rows.is_empty() && rows.iter().all(|r| r.len() == rows[0].len()) => {
                    let column: Vec<f64> =
                        rows.iter().skip(usize::from(two_d)).map(|r| r[0]).collect();
                    let header: Vec<f64> = if two_d {
                        rows[0].iter().skip(1).copied().collect()
                    } else {
                        vec![]
                    };
                    for (what, xs) in [("column 1", &column), ("row 1", &header)] {
                        let bad = xs
                            .iter()
                            .position(|x| !x.is_finite())
                            .or_else(|| xs.windows(2).position(|w| w[1] < w[0]));
                        if let Some(k) = bad {
                            let shown =
                                |k: usize| xs.get(k).map_or(String::new(), |x| x.to_string());
                            let mut d = Diagnostic::error(
                                codes::INVALID,
                                format!(
                                    "the abscissa ({what}) of table `{name}` must not decrease and must be finite: {} is followed by {}",
                                    shown(k),
                                    shown(k + 1)
                                ),
                            )
                            .with_primary(written.unwrap_or(here), "table written here")
                            .with_hint(format!("sort the table by its {what}; a value repeated once makes a jump"));
                            if written.is_some() {
                                d = d.with_secondary(here, "interpolated here");
                            }
                            return Err(d);
                        }
                    }
                    Ok((name, rows))
                }
                _ => Err(Diagnostic::error(
                    codes::INVALID,
                    format!("`{name}` is not a rectangular table"),
                )
                .with_primary(self.loc_in(scope, a.span), "here")),
            },
            Err(EvalError::Error(d)) => Err(d),
            Err(EvalError::NotConstant(v)) => Err(Diagnostic::error(
                codes::NOT_CONSTANT,
                format!("table `{name}` must be a parameter (depends on `{v}`)"),
            )
            .with_primary(self.loc_in(scope, a.span), "here")),
        }
    }

    /// Flattens one equation into `out` (or into the model when `out` is the model list).
    pub fn flatten_equation(
        &mut self,
        eq: &ast::Equation,
        scope: Scope,
        initial: bool,
        path: &str,
        iters: &mut Iters,
    ) {
        let mut list = vec![];
        self.equation_into(eq, scope, initial, path, iters, &mut list, false);
        if initial {
            self.model.initial_equations.extend(list);
        } else {
            self.model.equations.extend(list);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn equation_into(
        &mut self,
        eq: &ast::Equation,
        scope: Scope,
        initial: bool,
        path: &str,
        iters: &mut Iters,
        out: &mut Vec<FlatEquation>,
        in_branch: bool,
    ) {
        let loc = self.loc_in(scope, eq.span);
        let origin = EquationOrigin::Component(path.to_string());
        match &eq.kind {
            EquationKind::Simple { lhs, rhs } => {
                // `r = f(x)` with a record output: one equation per field
                let record =
                    self.record_equation((lhs, rhs), (loc, scope.lexical), &mut |me, a| {
                        me.shaped(a, scope, iters)
                    });
                if let Some(pairs) = record {
                    match pairs {
                        Ok(pairs) => out.extend(pairs.into_iter().map(|(l, r)| FlatEquation {
                            lhs: l,
                            rhs: r,
                            origin: origin.clone(),
                            loc,
                        })),
                        Err(d) => self.error(d),
                    }
                    return;
                }
                self.array_hit = false;
                let l = self.convert(lhs, scope, iters);
                let r = self.convert(rhs, scope, iters);
                match (l, r) {
                    (Ok(l), Ok(r)) => out.push(FlatEquation {
                        lhs: l,
                        rhs: r,
                        origin,
                        loc,
                    }),
                    _ if self.array_hit => {
                        // an array equation: one scalar equation per element
                        if let Err(d) =
                            self.array_equation((lhs, rhs), scope, iters, origin, loc, out)
                        {
                            self.error(d);
                        }
                    }
                    (Err(d), _) | (_, Err(d)) => self.error(d),
                }
            }
            EquationKind::Tuple { targets, rhs } => {
                let values =
                    self.function_outputs(rhs, targets.len(), loc, scope.lexical, &mut |me, a| {
                        me.shaped(a, scope, iters)
                    });
                let values = match values {
                    Ok(v) => v,
                    Err(d) => return self.error(d),
                };
                for (t, (value, record)) in targets.iter().zip(values) {
                    let Some(t) = t else { continue };
                    let e = ast::Expr {
                        kind: ExprKind::Ref(t.clone()),
                        span: t.span,
                    };
                    if let Some((rc, fields)) = record {
                        // a record output: one equation per field of the target
                        let at = self.loc_in(scope, t.span);
                        match self.record_arg(
                            &e,
                            (rc, &fields),
                            (at, scope.lexical),
                            &mut |me, a| me.shaped(a, scope, iters),
                        ) {
                            Ok(lhs) => {
                                out.extend(lhs.into_iter().zip(value.elems).map(|(l, r)| {
                                    FlatEquation {
                                        lhs: l,
                                        rhs: r,
                                        origin: origin.clone(),
                                        loc,
                                    }
                                }))
                            }
                            Err(d) => self.error(d),
                        }
                        continue;
                    }
                    let lhs = match self.shaped(&e, scope, iters) {
                        Ok(l) => l,
                        Err(d) => {
                            self.error(d);
                            continue;
                        }
                    };
                    if lhs.dims != value.dims {
                        self.error(
                            Diagnostic::error(
                                codes::INVALID,
                                format!(
                                    "the target `{}` has size {}, but its output has size {}",
                                    ref_text(t),
                                    super::array::dims_text(&lhs.dims),
                                    super::array::dims_text(&value.dims)
                                ),
                            )
                            .with_primary(self.loc_in(scope, t.span), "sizes differ"),
                        );
                        continue;
                    }
                    for (l, r) in lhs.elems.into_iter().zip(value.elems) {
                        out.push(FlatEquation {
                            lhs: l,
                            rhs: r,
                            origin: origin.clone(),
                            loc,
                        });
                    }
                }
            }
            EquationKind::Connect { a, b } => {
                if in_branch {
                    self.error(
                        Diagnostic::error(
                            codes::UNSUPPORTED,
                            "`connect` inside a non-parameter `if` or `when` is not allowed",
                        )
                        .with_primary(loc, "here"),
                    );
                    return;
                }
                self.connections.push(Connection {
                    a: a.clone(),
                    b: b.clone(),
                    scope,
                    iters: iters.clone(),
                    loc,
                });
            }
            EquationKind::For { iterators, body } => self.for_loop(
                iterators, 0, body, scope, initial, path, iters, out, in_branch,
            ),
            EquationKind::If {
                branches,
                else_branch,
            } => {
                // parameter conditions choose a branch now
                let mut structural = true;
                let mut chosen = None;
                for (i, (c, _)) in branches.iter().enumerate() {
                    match self.eval(c, scope, iters) {
                        Ok(Val::Num(x)) => {
                            if x != 0.0 {
                                chosen = Some(i);
                                break;
                            }
                        }
                        Ok(_) => {}
                        Err(EvalError::NotConstant(_)) => {
                            structural = false;
                            break;
                        }
                        Err(EvalError::Error(d)) => {
                            self.error(d);
                            return;
                        }
                    }
                }
                if structural {
                    let body = match chosen {
                        Some(i) => &branches[i].1,
                        None => else_branch,
                    };
                    for e in body {
                        self.equation_into(e, scope, initial, path, iters, out, in_branch);
                    }
                    return;
                }
                let mut lists = vec![];
                let mut conds = vec![];
                for (c, body) in branches {
                    match self.convert(c, scope, iters) {
                        Ok(x) => conds.push(x),
                        Err(d) => {
                            self.error(d);
                            return;
                        }
                    }
                    let mut l = vec![];
                    for e in body {
                        self.equation_into(e, scope, initial, path, iters, &mut l, true);
                    }
                    lists.push(l);
                }
                let mut l = vec![];
                for e in else_branch {
                    self.equation_into(e, scope, initial, path, iters, &mut l, true);
                }
                lists.push(l);
                let n = lists[0].len();
                if lists.iter().any(|l| l.len() != n) {
                    let counts: Vec<String> = lists.iter().map(|l| l.len().to_string()).collect();
                    self.error(
                        Diagnostic::error(codes::INVALID, format!("the branches of this `if` have different numbers of equations ({})", counts.join(", ")))
                            .with_primary(loc, "if-equation with a non-parameter condition")
                            .with_hint("every branch must have the same number of equations; add an `else` branch if it is missing"),
                    );
                    return;
                }
                for k in 0..n {
                    let same_lhs = lists.iter().all(|l| l[k].lhs == lists[0][k].lhs);
                    let pick = |f: &dyn Fn(&FlatEquation) -> Expr| {
                        let mut acc = f(&lists[lists.len() - 1][k]);
                        for (i, c) in conds.iter().enumerate().rev() {
                            acc = Expr::If(
                                Box::new(c.clone()),
                                Box::new(f(&lists[i][k])),
                                Box::new(acc),
                            );
                        }
                        acc
                    };
                    let (lhs, rhs) = if same_lhs {
                        (
                            lists[0][k].lhs.clone(),
                            pick(&|e: &FlatEquation| e.rhs.clone()),
                        )
                    } else {
                        (
                            Expr::Const(0.0),
                            pick(&|e: &FlatEquation| Expr::sub(e.lhs.clone(), e.rhs.clone())),
                        )
                    };
                    out.push(FlatEquation {
                        lhs,
                        rhs,
                        origin: origin.clone(),
                        loc: lists[0][k].loc,
                    });
                }
            }
            EquationKind::When { branches } => {
                if initial {
                    self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            "`when` is not allowed in an initial equation section",
                        )
                        .with_primary(loc, "here"),
                    );
                    return;
                }
                let mut clause = WhenClause {
                    branches: vec![],
                    loc,
                };
                for (c, body) in branches {
                    // `when {c1, c2}` fires when any of them becomes true: one branch each,
                    // with the same body (the first rising one fires, once)
                    let mut conditions = vec![];
                    for c in when_conditions(c) {
                        match self.convert(c, scope, iters) {
                            Ok(x) => conditions.push(x),
                            Err(d) => {
                                self.error(d);
                                return;
                            }
                        }
                    }
                    let mut statements = vec![];
                    for e in body {
                        self.when_statement(e, scope, iters, &mut statements);
                    }
                    for condition in conditions {
                        clause.branches.push(WhenBranch {
                            condition,
                            statements: statements.clone(),
                        });
                    }
                }
                self.model.when_clauses.push(clause);
            }
            EquationKind::Call { name, args } => {
                let fname = ref_text(name);
                match fname.as_str() {
                    "assert" => {
                        if let Some(a) = self.assertion(args, scope, iters, loc) {
                            self.model.assertions.push(a);
                        }
                    }
                    "reinit" => self.error(
                        Diagnostic::error(codes::INVALID, "`reinit` is only allowed inside `when`")
                            .with_primary(loc, "here"),
                    ),
                    _ => self.error(
                        Diagnostic::error(
                            codes::UNKNOWN_FUNCTION,
                            format!("`{fname}(...)` cannot be used as an equation"),
                        )
                        .with_primary(loc, "here"),
                    ),
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn for_loop(
        &mut self,
        its: &[ast::ForIterator],
        k: usize,
        body: &[ast::Equation],
        scope: Scope,
        initial: bool,
        path: &str,
        iters: &mut Iters,
        out: &mut Vec<FlatEquation>,
        in_branch: bool,
    ) {
        if k == its.len() {
            for e in body {
                self.equation_into(e, scope, initial, path, iters, out, in_branch);
            }
            return;
        }
        let it = &its[k];
        let values = match self.eval(&it.range, scope, iters) {
            Ok(Val::Arr(items)) => items
                .into_iter()
                .filter_map(|v| if let Val::Num(x) = v { Some(x) } else { None })
                .collect::<Vec<_>>(),
            Ok(Val::Num(x)) => vec![x],
            Err(EvalError::Error(d)) => {
                self.error(d);
                return;
            }
            Err(EvalError::NotConstant(v)) => {
                self.error(
                    Diagnostic::error(
                        codes::NOT_CONSTANT,
                        format!("a `for` range must be known at compile time (depends on `{v}`)"),
                    )
                    .with_primary(self.loc_in(scope, it.range.span), "range"),
                );
                return;
            }
        };
        for v in values {
            iters.push((it.name.name.clone(), v));
            self.for_loop(
                its,
                k + 1,
                body,
                scope,
                initial,
                path,
                iters,
                out,
                in_branch,
            );
            iters.pop();
        }
    }

    pub(super) fn assertion(
        &mut self,
        args: &[ast::FunctionArg],
        scope: Scope,
        iters: &Iters,
        loc: Loc,
    ) -> Option<Assertion> {
        let cond = args.first()?;
        let condition = match self.convert(&cond.value, scope, iters) {
            Ok(c) => c,
            Err(d) => {
                self.error(d);
                return None;
            }
        };
        let message = args
            .get(1)
            .and_then(|a| self.string_value(&a.value, scope, iters))
            .unwrap_or_else(|| "assertion failed".to_string());
        Some(Assertion {
            condition,
            message,
            loc,
        })
    }

    fn when_statement(
        &mut self,
        e: &ast::Equation,
        scope: Scope,
        iters: &mut Iters,
        out: &mut Vec<WhenStatement>,
    ) {
        let loc = self.loc_in(scope, e.span);
        match &e.kind {
            EquationKind::Simple { lhs, rhs } => {
                let l = self.convert(lhs, scope, iters);
                let r = self.convert(rhs, scope, iters);
                match (l, r) {
                    (Ok(Expr::Var(v)), Ok(value)) => {
                        self.assigned_in_when.insert(v);
                        out.push(WhenStatement::Assign { var: v, value, loc });
                    }
                    (Ok(_), Ok(_)) => self.error(
                        Diagnostic::error(codes::INVALID, "the left side of an equation inside `when` must be a variable")
                            .with_primary(self.loc_in(scope, lhs.span), "not a variable"),
                    ),
                    (Err(d), _) | (_, Err(d)) => self.error(d),
                }
            }
            EquationKind::Call { name, args } => match ref_text(name).as_str() {
                "reinit" if args.len() == 2 => {
                    let v = self.convert(&args[0].value, scope, iters);
                    let x = self.convert(&args[1].value, scope, iters);
                    match (v, x) {
                        (Ok(Expr::Var(var)), Ok(value)) => out.push(WhenStatement::Reinit { var, value, loc }),
                        (Ok(_), Ok(_)) => self.error(reinit_target_error(loc)),
                        (Err(d), _) | (_, Err(d)) => self.error(d),
                    }
                }
                "terminate" => out.push(WhenStatement::Terminate {
                    message: terminate_message(args),
                    loc,
                }),
                "assert" => {
                    if let Some(a) = self.assertion(args, scope, iters, loc) {
                        out.push(WhenStatement::Assert(a));
                    }
                }
                other => self.error(Diagnostic::error(codes::UNKNOWN_FUNCTION, format!("`{other}(...)` cannot be used inside `when`")).with_primary(loc, "here")),
            },
            EquationKind::For { iterators, body } => {
                if let Some(it) = iterators.first() {
                    if let Ok(Val::Arr(items)) = self.eval(&it.range, scope, iters) {
                        for v in items {
                            if let Val::Num(x) = v {
                                iters.push((it.name.name.clone(), x));
                                for b in body {
                                    self.when_statement(b, scope, iters, out);
                                }
                                iters.pop();
                            }
                        }
                    }
                }
            }
            _ => self.error(Diagnostic::error(codes::UNSUPPORTED, "only assignments, `reinit`, `assert`, `terminate` and `for` are supported inside `when`").with_primary(loc, "here")),
        }
    }
}

/// The dotted text of a component reference (subscripts omitted).
pub(super) fn ref_text(r: &ast::ComponentRef) -> String {
    r.parts
        .iter()
        .map(|p| p.ident.name.as_str())
        .collect::<Vec<_>>()
        .join(".")
}

/// An error unless the call of `name` at `loc` has `want` arguments (it has `given`).
pub(super) fn check_arity(
    name: &str,
    given: usize,
    want: usize,
    loc: Loc,
) -> Result<(), Diagnostic> {
    if given == want {
        Ok(())
    } else {
        Err(Diagnostic::error(
            codes::INVALID,
            format!("`{name}` takes {want} argument(s), {given} given"),
        )
        .with_primary(loc, "here"))
    }
}

/// The message of `terminate(...)`: its string argument, or a default one.
pub(super) fn terminate_message(args: &[ast::FunctionArg]) -> String {
    match args.first().map(|a| &a.value.kind) {
        Some(ExprKind::String(s)) => s.clone(),
        _ => "terminate() called".into(),
    }
}

/// The error for a `reinit` whose first argument is not a variable.
pub(super) fn reinit_target_error(loc: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        "the first argument of `reinit` must be a state variable",
    )
    .with_primary(loc, "here")
}

/// The conditions of a `when` branch: the elements of `{c1, c2, ...}`, or the one condition.
pub(super) fn when_conditions(c: &ast::Expr) -> Vec<&ast::Expr> {
    match &c.kind {
        ExprKind::Array(items) => items.iter().collect(),
        _ => vec![c],
    }
}
