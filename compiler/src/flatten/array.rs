//! Array expansion: array-valued expressions and equations turned into scalar ones before
//! anything else sees them, so that the flat model, and every stage after it, stays scalar.
//!
//! An expression converts to a [`Shaped`] value: its dimensions and its elements (scalar IR
//! expressions) in row-major order. Covered: references to arrays of variables (whole, with
//! subscripts, ranges of indices and `:`), `J.w` over an array of components, array literals
//! `{...}` and matrices `[...; ...]`, ranges `a:b:c`, `+` and `-` of equal shapes, scalar
//! multiples and quotients, matrix–vector, vector–matrix, matrix–matrix and dot products,
//! element-wise built-in functions and `der`, `if` with parameter conditions or equal shapes,
//! and the array functions `sum`, `product`, `min`, `max` (of one array), `fill`, `zeros`,
//! `ones`, `identity`, `transpose`, `cat`, `scalar` and `vector`. An equation whose sides have
//! the same shape becomes one scalar equation per element.
//!
//! The scalar converter ([`Flattener::convert`]) tries first; it marks `array_hit` when it
//! meets an array, and only then is an equation converted here. Scalar models never enter
//! this module.

use super::eval::{EvalError, Resolved, Val};
use super::tree::{expand_indices, Flattener, Scope};
use crate::expr::{BinOp, Builtin, Expr};
use crate::flat::{EquationOrigin, FlatEquation};
use crate::resolve::codes;
use hmcc_lang::ast::{self, BinaryOp, ExprKind, UnaryOp};
use hmcc_lang::{Diagnostic, Loc};

type Iters = Vec<(String, f64)>;

/// The functions whose result or argument is an array: a call to one of them in a scalar
/// context sends the equation here.
pub(super) const ARRAY_FUNCTIONS: [&str; 11] = [
    "sum",
    "product",
    "fill",
    "zeros",
    "ones",
    "identity",
    "transpose",
    "cat",
    "scalar",
    "vector",
    "linspace",
];

/// An array of scalar expressions: dimensions and elements in row-major order (a scalar has
/// no dimensions and one element).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Shaped {
    pub dims: Vec<usize>,
    pub elems: Vec<Expr>,
}

impl Shaped {
    pub(super) fn scalar(e: Expr) -> Shaped {
        Shaped {
            dims: vec![],
            elems: vec![e],
        }
    }

    pub(super) fn is_scalar(&self) -> bool {
        self.dims.is_empty()
    }

    pub(super) fn map(self, f: impl FnMut(Expr) -> Expr) -> Shaped {
        Shaped {
            dims: self.dims,
            elems: self.elems.into_iter().map(f).collect(),
        }
    }

    /// The value of a compile-time array.
    pub(super) fn from_val(v: &Val) -> Shaped {
        let dims = v.shape();
        let mut elems = vec![];
        fn flatten(v: &Val, out: &mut Vec<Expr>) {
            match v {
                Val::Num(x) => out.push(Expr::Const(*x)),
                Val::Arr(items) => items.iter().for_each(|i| flatten(i, out)),
            }
        }
        flatten(v, &mut elems);
        Shaped { dims, elems }
    }
}

/// `[3, 2]` as written in messages.
pub(super) fn dims_text(d: &[usize]) -> String {
    format!(
        "[{}]",
        d.iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

pub(super) fn add_all(items: impl Iterator<Item = Expr>, op: BinOp, empty: f64) -> Expr {
    let mut acc: Option<Expr> = None;
    for x in items {
        acc = Some(match acc {
            None => x,
            Some(a) => Expr::Binary(op, Box::new(a), Box::new(x)),
        });
    }
    acc.unwrap_or(Expr::Const(empty))
}

impl Flattener<'_, '_> {
    /// Converts the equation `lhs = rhs` whose sides may be arrays into scalar equations.
    pub(super) fn array_equation(
        &mut self,
        (lhs, rhs): (&ast::Expr, &ast::Expr),
        scope: Scope,
        iters: &Iters,
        origin: EquationOrigin,
        loc: Loc,
        out: &mut Vec<FlatEquation>,
    ) -> Result<(), Diagnostic> {
        let l = self.shaped(lhs, scope, iters)?;
        let r = self.shaped(rhs, scope, iters)?;
        if l.dims != r.dims {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "the sides of this equation have different sizes: {} and {}",
                    dims_text(&l.dims),
                    dims_text(&r.dims)
                ),
            )
            .with_primary(loc, "sizes differ")
            .with_hint("both sides of an array equation must have the same dimensions"));
        }
        for (a, b) in l.elems.into_iter().zip(r.elems) {
            out.push(FlatEquation {
                lhs: a,
                rhs: b,
                origin: origin.clone(),
                loc,
            });
        }
        Ok(())
    }

    /// The equations `var[i] = value[i]` of the binding `value` of the array of variables
    /// whose first element is `first`, with dimensions `dims`.
    pub(super) fn array_binding(
        &mut self,
        (first, dims): (usize, &[usize]),
        value: (&ast::Expr, Scope),
        origin: EquationOrigin,
        loc: Loc,
    ) -> Result<Vec<FlatEquation>, Diagnostic> {
        let r = self.shaped(value.0, value.1, &vec![])?;
        if r.dims != dims {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "this binding has size {}, but the variable has size {}",
                    dims_text(&r.dims),
                    dims_text(dims)
                ),
            )
            .with_primary(loc, "sizes differ"));
        }
        Ok(r.elems
            .into_iter()
            .enumerate()
            .map(|(k, e)| FlatEquation {
                lhs: Expr::Var(first + k),
                rhs: e,
                origin: origin.clone(),
                loc,
            })
            .collect())
    }

    /// Converts an expression that may be an array.
    pub(super) fn shaped(
        &mut self,
        e: &ast::Expr,
        scope: Scope,
        iters: &Iters,
    ) -> Result<Shaped, Diagnostic> {
        let here = self.loc_in(scope, e.span);
        Ok(match &e.kind {
            ExprKind::Reduction {
                func: None,
                body,
                iterators,
            } => self.comprehension_shaped(e, body, iterators, scope, iters)?,
            ExprKind::Array(items) => {
                let mut parts = vec![];
                for i in items {
                    parts.push(self.shaped(i, scope, iters)?);
                }
                self.stack(parts, here)?
            }
            ExprKind::Matrix(rows) => {
                let mut out = vec![];
                let mut width = None;
                for row in rows {
                    let mut elems = vec![];
                    for x in row {
                        let s = self.shaped(x, scope, iters)?;
                        if !s.is_scalar() {
                            return Err(Diagnostic::error(
                                codes::UNSUPPORTED,
                                "matrix literals of arrays (block matrices) are not supported",
                            )
                            .with_primary(self.loc_in(scope, x.span), "not a scalar")
                            .with_hint("use `cat` to join arrays"));
                        }
                        elems.extend(s.elems);
                    }
                    if width.is_some_and(|w| w != elems.len()) {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            "the rows of this matrix have different lengths",
                        )
                        .with_primary(here, "ragged matrix"));
                    }
                    width = Some(elems.len());
                    out.push(Shaped {
                        dims: vec![elems.len()],
                        elems,
                    });
                }
                self.stack(out, here)?
            }
            ExprKind::Range { .. } => match self.eval(e, scope, iters) {
                Ok(v) => Shaped::from_val(&v),
                Err(EvalError::Error(d)) => return Err(d),
                Err(EvalError::NotConstant(v)) => {
                    return Err(Diagnostic::error(
                        codes::NOT_CONSTANT,
                        format!(
                            "the bounds of a range must be known at compile time (`{v}` is not)"
                        ),
                    )
                    .with_primary(here, "range"))
                }
            },
            ExprKind::Ref(r) => self.shaped_ref(e, r, scope, iters)?,
            ExprKind::Unary { op, operand } => {
                let x = self.shaped(operand, scope, iters)?;
                match op {
                    UnaryOp::Neg => x.map(Expr::neg),
                    UnaryOp::Plus => x,
                    UnaryOp::Not => x.map(|a| Expr::Not(Box::new(a))),
                }
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let a = self.shaped(lhs, scope, iters)?;
                let b = self.shaped(rhs, scope, iters)?;
                binary(*op, a, b).map_err(|m| {
                    Diagnostic::error(codes::INVALID, m)
                        .with_primary(here, format!("`{}` of these operands", op.text()))
                })?
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                // parameter conditions choose the branch now
                let mut chosen = None;
                let mut all_known = true;
                for (c, v) in branches {
                    match self.eval(c, scope, iters) {
                        Ok(Val::Num(x)) if x != 0.0 => {
                            chosen = Some(v);
                            break;
                        }
                        Ok(Val::Num(_)) => {}
                        _ => {
                            all_known = false;
                            break;
                        }
                    }
                }
                if all_known {
                    return self.shaped(chosen.unwrap_or(else_value), scope, iters);
                }
                let mut out = self.shaped(else_value, scope, iters)?;
                for (c, v) in branches.iter().rev() {
                    let c = self.convert(c, scope, iters)?;
                    let v = self.shaped(v, scope, iters)?;
                    if v.dims != out.dims {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "the branches of this `if` have different sizes: {} and {}",
                                dims_text(&v.dims),
                                dims_text(&out.dims)
                            ),
                        )
                        .with_primary(here, "sizes differ"));
                    }
                    out.elems = v
                        .elems
                        .into_iter()
                        .zip(out.elems)
                        .map(|(a, b)| Expr::If(Box::new(c.clone()), Box::new(a), Box::new(b)))
                        .collect();
                }
                out
            }
            ExprKind::Call { func, args } => self.shaped_call(e, func, args, scope, iters)?,
            _ => Shaped::scalar(self.convert(e, scope, iters)?),
        })
    }

    /// `{a, b, c}` of equal shapes: one more leading dimension.
    pub(super) fn stack(&mut self, parts: Vec<Shaped>, here: Loc) -> Result<Shaped, Diagnostic> {
        let inner = parts.first().map(|p| p.dims.clone()).unwrap_or_default();
        if parts.iter().any(|p| p.dims != inner) {
            return Err(Diagnostic::error(
                codes::INVALID,
                "the elements of this array have different sizes",
            )
            .with_primary(here, "ragged array"));
        }
        let mut dims = vec![parts.len()];
        dims.extend(inner);
        Ok(Shaped {
            dims,
            elems: parts.into_iter().flat_map(|p| p.elems).collect(),
        })
    }

    /// A reference: an array of variables (maybe subscripted), `J.w` over an array of
    /// components, a compile-time array, or a scalar.
    fn shaped_ref(
        &mut self,
        e: &ast::Expr,
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &Iters,
    ) -> Result<Shaped, Diagnostic> {
        match self.resolve_ref(r, scope, iters) {
            Ok(Resolved::Scalar { node, elem }) => {
                let name = self.flat_name(node, elem);
                match self.array_vars.get(&name).cloned() {
                    Some((first, dims)) => {
                        let subs = r
                            .parts
                            .last()
                            .map(|p| p.subscripts.as_slice())
                            .unwrap_or_default();
                        self.subscripted((first, &dims), subs, scope, iters)
                    }
                    None => Ok(Shaped::scalar(self.convert(e, scope, iters)?)),
                }
            }
            Ok(Resolved::Value(v)) if r.parts.last().is_some_and(|p| p.subscripts.is_empty()) => {
                Ok(Shaped::from_val(&v))
            }
            Err(_) => match self.component_array_prefix(r, scope, iters) {
                Some((k, dims)) => {
                    // `J.w`: one element per component, `J[i].w`
                    let mut parts = vec![];
                    for idx in expand_indices(&dims) {
                        let mut ri = r.clone();
                        ri.parts[k].subscripts = idx
                            .iter()
                            .map(|i| {
                                ast::Subscript::Expr(ast::Expr {
                                    kind: ExprKind::Integer(*i as i64),
                                    span: r.parts[k].ident.span,
                                })
                            })
                            .collect();
                        let ei = ast::Expr {
                            kind: ExprKind::Ref(ri.clone()),
                            span: e.span,
                        };
                        parts.push(self.shaped_ref(&ei, &ri, scope, iters)?);
                    }
                    let here = self.loc_in(scope, e.span);
                    let mut s = self.stack(parts, here)?;
                    // a multi-dimensional array of components: its dimensions in front
                    if dims.len() > 1 {
                        let inner = s.dims.split_off(1);
                        s.dims = dims;
                        s.dims.extend(inner);
                    }
                    Ok(s)
                }
                None => Ok(Shaped::scalar(self.convert(e, scope, iters)?)),
            },
            _ => Ok(Shaped::scalar(self.convert(e, scope, iters)?)),
        }
    }

    /// The part `k` of `r` that names an array of components without subscripts (with its
    /// dimensions), when the parts before it resolve.
    fn component_array_prefix(
        &mut self,
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &Iters,
    ) -> Option<(usize, Vec<usize>)> {
        for k in 0..r.parts.len().saturating_sub(1) {
            let prefix = ast::ComponentRef {
                parts: r.parts[..=k].to_vec(),
                span: r.span,
            };
            match self.resolve_ref(&prefix, scope, iters) {
                Ok(Resolved::CompositeArray { dims }) => return Some((k, dims)),
                Ok(Resolved::Composite { .. }) => {}
                _ => return None,
            }
        }
        None
    }

    /// The elements of the array of variables starting at `first` with dimensions `dims`
    /// that the subscripts `subs` choose (`:` or a missing trailing subscript: all; an index:
    /// that one, dropping the dimension; an array of indices: those).
    pub(super) fn subscripted(
        &mut self,
        (first, dims): (usize, &[usize]),
        subs: &[ast::Subscript],
        scope: Scope,
        iters: &Iters,
    ) -> Result<Shaped, Diagnostic> {
        if subs.len() > dims.len() {
            let span = match &subs[0] {
                ast::Subscript::Expr(x) => x.span,
                ast::Subscript::Colon(s) => *s,
            };
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "{} subscripts for an array with {} dimensions",
                    subs.len(),
                    dims.len()
                ),
            )
            .with_primary(self.loc_in(scope, span), "too many subscripts"));
        }
        // per dimension: the chosen indices (1-based) and whether the dimension stays
        let mut chosen: Vec<(Vec<usize>, bool)> = vec![];
        for (k, &n) in dims.iter().enumerate() {
            match subs.get(k) {
                None | Some(ast::Subscript::Colon(_)) => chosen.push(((1..=n).collect(), true)),
                Some(ast::Subscript::Expr(x)) => {
                    let v = match self.eval(x, scope, &super::eval::with_end(iters, n)) {
                        Ok(v) => v,
                        Err(EvalError::Error(d)) => return Err(d),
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
                    };
                    let (list, keep) = match &v {
                        Val::Num(i) => (vec![*i], false),
                        Val::Arr(items) => (
                            items
                                .iter()
                                .map(|i| if let Val::Num(i) = i { *i } else { f64::NAN })
                                .collect(),
                            true,
                        ),
                    };
                    let mut idx = vec![];
                    for i in list {
                        if i.fract() != 0.0 || i < 1.0 || i > n as f64 {
                            return Err(Diagnostic::error(
                                codes::INVALID,
                                format!("index {i} is out of range 1..{n}"),
                            )
                            .with_primary(self.loc_in(scope, x.span), "index out of range"));
                        }
                        idx.push(i as usize);
                    }
                    chosen.push((idx, keep));
                }
            }
        }
        let out_dims: Vec<usize> = chosen
            .iter()
            .filter(|(_, keep)| *keep)
            .map(|(l, _)| l.len())
            .collect();
        let mut elems = vec![];
        let sizes: Vec<usize> = chosen.iter().map(|(l, _)| l.len()).collect();
        for pick in expand_indices(&sizes) {
            let mut lin = 0;
            for (k, p) in pick.iter().enumerate() {
                lin = lin * dims[k] + (chosen[k].0[p - 1] - 1);
            }
            elems.push(Expr::Var(first + lin));
        }
        Ok(Shaped {
            dims: out_dims,
            elems,
        })
    }

    /// A call in an array context.
    fn shaped_call(
        &mut self,
        e: &ast::Expr,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        scope: Scope,
        iters: &Iters,
    ) -> Result<Shaped, Diagnostic> {
        let name = super::expr::ref_text(func);
        let here = self.loc_in(scope, e.span);
        let arity = |n: usize| super::expr::check_arity(&name, args.len(), n, here);
        let mut operands = EquationOperands { scope, iters };
        if let Some(x) = self.array_builtin(&name, args, here, &mut operands)? {
            return Ok(x);
        }
        Ok(match name.as_str() {
            "der" | "noEvent" => {
                arity(1)?;
                let x = self.shaped(&args[0].value, scope, iters)?;
                if name == "der" {
                    x.map(|a| Expr::Der(Box::new(a)))
                } else {
                    x.map(|a| Expr::NoEvent(Box::new(a)))
                }
            }
            // homotopy(actual, simplified) is its actual expression (see the scalar path)
            "homotopy" if !args.is_empty() => self.shaped(&args[0].value, scope, iters)?,
            "smooth" => {
                arity(2)?;
                let n = self
                    .eval_num_in(&args[0].value, scope, iters)
                    .unwrap_or(0.0);
                let x = self.shaped(&args[1].value, scope, iters)?;
                x.map(|a| Expr::Smooth(n as u32, Box::new(a)))
            }
            "linspace" => {
                arity(3)?;
                let a = self.shaped(&args[0].value, scope, iters)?;
                let b = self.shaped(&args[1].value, scope, iters)?;
                let n = operands.size(self, &args[2].value)?;
                if !a.is_scalar() || !b.is_scalar() || n < 2 {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "`linspace(x1, x2, n)` needs two scalars and n >= 2",
                    )
                    .with_primary(here, "here"));
                }
                let (a, b) = (a.elems[0].clone(), b.elems[0].clone());
                Shaped {
                    dims: vec![n],
                    elems: (0..n)
                        .map(|k| {
                            let f = k as f64 / (n - 1) as f64;
                            crate::expr::simplify(Expr::add(
                                a.clone(),
                                Expr::mul(Expr::Const(f), Expr::sub(b.clone(), a.clone())),
                            ))
                        })
                        .collect(),
                }
            }
            _ => match Builtin::from_name(&name) {
                // element-wise built-in functions of one argument
                Some(b) if b.arity() == 1 && args.len() == 1 => {
                    let x = self.shaped(&args[0].value, scope, iters)?;
                    x.map(|a| Expr::Call(b, vec![a]))
                }
                _ => match self.user_function(func, scope.lexical) {
                    Some(class) => self.function_value(
                        class,
                        func,
                        args,
                        (here, scope.lexical),
                        &mut |me, a| me.shaped(a, scope, iters),
                    )?,
                    None => Shaped::scalar(self.convert(e, scope, iters)?),
                },
            },
        })
    }
}

/// Where the array built-ins read their arguments: equations evaluate a size as a parameter
/// expression, function bodies from the sizes of the inputs.
pub(super) trait ArrayOperands {
    /// The argument as an array (a scalar has no dimensions).
    fn shaped(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<Shaped, Diagnostic>;
    /// The argument as an array size known at compile time.
    fn size(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<usize, Diagnostic>;
}

/// The operands of an array built-in in an equation or binding.
struct EquationOperands<'a> {
    scope: Scope,
    iters: &'a Iters,
}

impl ArrayOperands for EquationOperands<'_> {
    fn shaped(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<Shaped, Diagnostic> {
        f.shaped(e, self.scope, self.iters)
    }

    fn size(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<usize, Diagnostic> {
        match f.eval(e, self.scope, self.iters) {
            Ok(Val::Num(n)) if n >= 0.0 && n.fract() == 0.0 && n <= 1e6 => Ok(n as usize),
            Err(EvalError::Error(d)) => Err(d),
            _ => Err(Diagnostic::error(
                codes::NOT_CONSTANT,
                "array sizes must be non-negative integers known at compile time",
            )
            .with_primary(f.loc_in(self.scope, e.span), "not a size")),
        }
    }
}

impl Flattener<'_, '_> {
    /// The array built-ins that equations and function bodies share: `sum`, `product`, `min`
    /// and `max` of one array, `fill`, `zeros`, `ones`, `identity`, `transpose`, `cat`,
    /// `scalar` and `vector`; `None` for any other call.
    pub(super) fn array_builtin(
        &mut self,
        name: &str,
        args: &[ast::FunctionArg],
        here: Loc,
        ops: &mut dyn ArrayOperands,
    ) -> Result<Option<Shaped>, Diagnostic> {
        let arity = |n: usize| super::expr::check_arity(name, args.len(), n, here);
        let invalid = |m: String, label: &str| {
            Diagnostic::error(codes::INVALID, m).with_primary(here, label.to_string())
        };
        Ok(Some(match name {
            "sum" | "product" => {
                arity(1)?;
                let x = ops.shaped(self, &args[0].value)?;
                Shaped::scalar(if name == "sum" {
                    add_all(x.elems.into_iter(), BinOp::Add, 0.0)
                } else {
                    add_all(x.elems.into_iter(), BinOp::Mul, 1.0)
                })
            }
            "min" | "max" if args.len() == 1 => {
                let x = ops.shaped(self, &args[0].value)?;
                let b = if name == "min" {
                    Builtin::Min
                } else {
                    Builtin::Max
                };
                let mut it = x.elems.into_iter();
                let Some(first) = it.next() else {
                    return Err(invalid(format!("`{name}` of an empty array"), "empty"));
                };
                Shaped::scalar(it.fold(first, |a, x| Expr::Call(b, vec![a, x])))
            }
            "fill" => {
                if args.len() < 2 {
                    arity(2)?;
                }
                let v = ops.shaped(self, &args[0].value)?;
                let mut dims = vec![];
                for a in &args[1..] {
                    dims.push(ops.size(self, &a.value)?);
                }
                let n: usize = dims.iter().product();
                let mut elems = Vec::with_capacity(n * v.elems.len());
                for _ in 0..n {
                    elems.extend(v.elems.iter().cloned());
                }
                dims.extend(v.dims);
                Shaped { dims, elems }
            }
            "zeros" | "ones" => {
                let mut dims = vec![];
                for a in args {
                    dims.push(ops.size(self, &a.value)?);
                }
                let n: usize = dims.iter().product();
                let x = if name == "zeros" { 0.0 } else { 1.0 };
                Shaped {
                    dims,
                    elems: vec![Expr::Const(x); n],
                }
            }
            "identity" => {
                arity(1)?;
                let n = ops.size(self, &args[0].value)?;
                Shaped {
                    dims: vec![n, n],
                    elems: (0..n * n)
                        .map(|k| Expr::Const(if k / n == k % n { 1.0 } else { 0.0 }))
                        .collect(),
                }
            }
            "transpose" => {
                arity(1)?;
                let x = ops.shaped(self, &args[0].value)?;
                transposed(x).map_err(|m| invalid(m, "here"))?
            }
            "cat" => {
                if args.len() < 2 {
                    arity(2)?;
                }
                let k = ops.size(self, &args[0].value)?;
                let mut parts = vec![];
                for a in &args[1..] {
                    parts.push(ops.shaped(self, &a.value)?);
                }
                concatenate(k, parts).map_err(|m| invalid(m, "cat"))?
            }
            "scalar" => {
                arity(1)?;
                let x = ops.shaped(self, &args[0].value)?;
                if x.elems.len() != 1 {
                    return Err(invalid(
                        format!("`scalar` of an array of size {}", dims_text(&x.dims)),
                        "not one element",
                    ));
                }
                Shaped::scalar(x.elems.into_iter().next().unwrap_or(Expr::Const(0.0)))
            }
            "vector" => {
                arity(1)?;
                let x = ops.shaped(self, &args[0].value)?;
                Shaped {
                    dims: vec![x.elems.len()],
                    elems: x.elems,
                }
            }
            _ => return Ok(None),
        }))
    }
}

/// `a op b` for arrays: element-wise `+`/`-` of equal shapes, products and quotients with a
/// scalar, and the matrix products.
pub(super) fn binary(op: BinaryOp, a: Shaped, b: Shaped) -> Result<Shaped, String> {
    let bin = |o: BinOp, x: Expr, y: Expr| Expr::Binary(o, Box::new(x), Box::new(y));
    let o = super::eval::map_op(op);
    if a.is_scalar() && b.is_scalar() {
        let (x, y) = (a.elems, b.elems);
        return Ok(Shaped::scalar(bin(o, x[0].clone(), y[0].clone())));
    }
    let sizes = || format!("{} and {}", dims_text(&a.dims), dims_text(&b.dims));
    match op {
        BinaryOp::Mul | BinaryOp::ElemMul if a.is_scalar() => {
            let k = a.elems[0].clone();
            Ok(b.map(|y| bin(BinOp::Mul, k.clone(), y)))
        }
        BinaryOp::ElemDiv | BinaryOp::ElemPow if a.is_scalar() => {
            let k = a.elems[0].clone();
            Ok(b.map(|y| bin(o, k.clone(), y)))
        }
        BinaryOp::Mul
        | BinaryOp::Div
        | BinaryOp::ElemMul
        | BinaryOp::ElemDiv
        | BinaryOp::ElemPow
            if b.is_scalar() =>
        {
            let k = b.elems[0].clone();
            Ok(a.map(|x| bin(o, x, k.clone())))
        }
        // element by element, on arrays of one size (`+` and `-` take no scalar operand)
        BinaryOp::Add
        | BinaryOp::Sub
        | BinaryOp::ElemMul
        | BinaryOp::ElemDiv
        | BinaryOp::ElemPow => {
            if a.dims != b.dims {
                return Err(format!(
                    "`{}` needs arrays of the same size, not {}",
                    op.text(),
                    sizes()
                ));
            }
            Ok(Shaped {
                dims: a.dims,
                elems: a
                    .elems
                    .into_iter()
                    .zip(b.elems)
                    .map(|(x, y)| bin(o, x, y))
                    .collect(),
            })
        }
        BinaryOp::Mul => {
            // (n) x (n): dot; (n, m) x (m): matrix-vector; (n) x (n, m); (n, m) x (m, p)
            let (rows, inner, lhs_mat) = match a.dims[..] {
                [n] => (1, n, false),
                [n, m] => (n, m, true),
                _ => return Err(format!("`*` is not defined for arrays of size {}", sizes())),
            };
            let (inner_b, cols, rhs_mat) = match b.dims[..] {
                [n] => (n, 1, false),
                [n, m] => (n, m, true),
                _ => return Err(format!("`*` is not defined for arrays of size {}", sizes())),
            };
            if inner != inner_b {
                return Err(format!(
                    "`*` of arrays of size {}: the inner dimensions differ",
                    sizes()
                ));
            }
            let mut elems = Vec::with_capacity(rows * cols);
            for i in 0..rows {
                for j in 0..cols {
                    let terms = (0..inner).map(|k| {
                        bin(
                            BinOp::Mul,
                            a.elems[i * inner + k].clone(),
                            b.elems[k * cols + j].clone(),
                        )
                    });
                    elems.push(add_all(terms, BinOp::Add, 0.0));
                }
            }
            let dims = match (lhs_mat, rhs_mat) {
                (false, false) => vec![],
                (true, false) => vec![rows],
                (false, true) => vec![cols],
                (true, true) => vec![rows, cols],
            };
            Ok(Shaped { dims, elems })
        }
        _ => Err(format!(
            "`{}` is not defined for arrays (sizes {})",
            op.text(),
            sizes()
        )),
    }
}

/// The transpose of a matrix.
pub(super) fn transposed(x: Shaped) -> Result<Shaped, String> {
    let [r, c] = x.dims[..] else {
        return Err(format!(
            "`transpose` needs a matrix, not an array of size {}",
            dims_text(&x.dims)
        ));
    };
    Ok(Shaped {
        dims: vec![c, r],
        elems: (0..r * c)
            .map(|k| x.elems[(k % r) * c + k / r].clone())
            .collect(),
    })
}

/// `cat(k, a, b, ...)`: the arrays joined along dimension `k` (1-based).
pub(super) fn concatenate(k: usize, parts: Vec<Shaped>) -> Result<Shaped, String> {
    let Some(first) = parts.first() else {
        return Err("`cat` needs at least one array".into());
    };
    let nd = first.dims.len();
    if k == 0 || k > nd {
        return Err(format!(
            "`cat` along dimension {k} of arrays with {nd} dimensions"
        ));
    }
    for p in &parts {
        let same = p.dims.len() == nd
            && p.dims
                .iter()
                .zip(&first.dims)
                .enumerate()
                .all(|(d, (x, y))| d == k - 1 || x == y);
        if !same {
            return Err(format!(
                "`cat` along dimension {k} of arrays of sizes {} and {}",
                dims_text(&first.dims),
                dims_text(&p.dims)
            ));
        }
    }
    // elements before dimension k form the outer blocks; each part contributes a slab
    let outer: usize = first.dims[..k - 1].iter().product();
    let mut dims = first.dims.clone();
    dims[k - 1] = parts.iter().map(|p| p.dims[k - 1]).sum();
    let mut elems = vec![];
    for o in 0..outer {
        for p in &parts {
            let slab: usize = p.dims[k - 1..].iter().product();
            elems.extend(p.elems[o * slab..(o + 1) * slab].iter().cloned());
        }
    }
    Ok(Shaped { dims, elems })
}
