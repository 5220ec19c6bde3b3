//! Name lookup in the instance tree and compile-time evaluation of parameter expressions
//! (array sizes, `if` conditions, `for` ranges, conditional components, parameter values).

use super::tree::{Bound, ElemKind, Flattener, Scope};
use crate::expr::{Builtin, Expr};
use crate::flat::VarKind;
use crate::resolve::{closest, codes};
use hmcc_lang::ast::{self, BinaryOp, ExprKind, UnaryOp};
use hmcc_lang::{Diagnostic, Loc};

/// A compile-time value: a number or an array of values.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Val {
    Num(f64),
    Arr(Vec<Val>),
}

impl Val {
    pub fn shape(&self) -> Vec<usize> {
        match self {
            Val::Num(_) => vec![],
            Val::Arr(items) => {
                let mut s = vec![items.len()];
                if let Some(first) = items.first() {
                    s.extend(first.shape());
                }
                s
            }
        }
    }

    /// The element at a 1-based index tuple.
    pub fn index(&self, idx: &[usize]) -> Option<f64> {
        match (self, idx.split_first()) {
            (Val::Num(x), None) => Some(*x),
            (Val::Arr(items), Some((i, rest))) => items.get(i.checked_sub(1)?)?.index(rest),
            _ => None,
        }
    }

    /// Sets the element at a 1-based index tuple; false if there is none.
    pub fn set(&mut self, idx: &[usize], x: f64) -> bool {
        match (self, idx.split_first()) {
            (Val::Num(v), None) => {
                *v = x;
                true
            }
            (Val::Arr(items), Some((i, rest))) => {
                match i.checked_sub(1).and_then(|i| items.get_mut(i)) {
                    Some(item) => item.set(rest, x),
                    None => false,
                }
            }
            _ => false,
        }
    }

    /// Rows of a 2-D value (a 1-D value is one row).
    pub fn rows(&self) -> Option<Vec<Vec<f64>>> {
        match self {
            Val::Arr(items) => items
                .iter()
                .map(|r| match r {
                    Val::Arr(cols) => cols
                        .iter()
                        .map(|c| if let Val::Num(x) = c { Some(*x) } else { None })
                        .collect(),
                    Val::Num(x) => Some(vec![*x]),
                })
                .collect(),
            Val::Num(x) => Some(vec![vec![*x]]),
        }
    }
}

/// Why a compile-time evaluation failed.
pub(super) enum EvalError {
    /// The expression depends on a time-varying variable.
    NotConstant(String),
    /// A real error (already a diagnostic).
    Error(Diagnostic),
}

/// What a component reference denotes.
pub(super) enum Resolved {
    /// A scalar element (maybe an array): the node and the element's position in it.
    Scalar { node: usize, elem: usize },
    /// An instance of a class.
    Composite { node: usize },
    /// An array of components, not indexed: its dimensions.
    CompositeArray { dims: Vec<usize> },
    /// A removed conditional component.
    Removed,
    /// A value known at compile time (for-loop iterator, package constant).
    Value(Val),
    /// `time`.
    Time,
}

impl Flattener<'_, '_> {
    pub fn loc_in(&self, scope: Scope, span: hmcc_lang::Span) -> Loc {
        Loc::new(self.source_of(scope.lexical), span)
    }

    /// The flat variable of the scalar (dimensionless) element `elem` of node `node`.
    pub fn scalar_var(&self, node: usize, elem: usize) -> Option<usize> {
        self.nodes[node].scalar_vars[elem]
    }

    /// The dotted flat name of the element at position `elem` of node `node`.
    pub fn flat_name(&self, node: usize, elem: usize) -> String {
        super::tree::dotted(
            &self.nodes[node].path,
            &self.nodes[node].elements.at(elem).name,
        )
    }

    /// Resolves a component reference written in `scope`. Subscripts on a part that names an
    /// array of components choose its element (`J[i].w`).
    pub fn resolve_ref(
        &mut self,
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<Resolved, EvalError> {
        let first = &r.parts[0].ident.name;
        if r.parts.len() == 1 {
            if let Some((_, v)) = iters.iter().rev().find(|(n, _)| n == first) {
                return Ok(Resolved::Value(Val::Num(*v)));
            }
            if first == "time" {
                return Ok(Resolved::Time);
            }
        }
        if scope.node != usize::MAX && self.nodes[scope.node].elements.position(first).is_some() {
            let mut node = scope.node;
            for (i, part) in r.parts.iter().enumerate() {
                let Some(k) = self.nodes[node].elements.position(&part.ident.name) else {
                    let owner = self.nodes[node].path.clone();
                    let names: Vec<String> = self.nodes[node]
                        .elements
                        .names()
                        .map(str::to_string)
                        .collect();
                    let mut d = Diagnostic::error(
                        codes::UNKNOWN_VARIABLE,
                        format!("`{owner}` has no element `{}`", part.ident.name),
                    )
                    .with_primary(self.loc_in(scope, part.ident.span), "unknown name");
                    if let Some(s) = closest(&part.ident.name, names.iter().map(String::as_str)) {
                        d = d.with_hint(format!("did you mean `{s}`?"));
                    }
                    return Err(EvalError::Error(d));
                };
                let last = i + 1 == r.parts.len();
                // an `outer` element stands for the enclosing `inner` one
                let k = match &self.nodes[node].elements.at(k).kind {
                    ElemKind::Outer { .. } => match self.find_inner(node, &part.ident.name) {
                        Some((n, at)) => {
                            node = n;
                            at
                        }
                        // reported by `check_outers`
                        None => return Err(EvalError::NotConstant(part.ident.name.clone())),
                    },
                    _ => k,
                };
                match &self.nodes[node].elements.at(k).kind {
                    ElemKind::Removed | ElemKind::Outer { .. } => return Ok(Resolved::Removed),
                    ElemKind::Scalar { .. } => {
                        if !last {
                            let d = Diagnostic::error(
                                codes::UNKNOWN_VARIABLE,
                                format!(
                                    "`{}` is a scalar and has no element `{}`",
                                    part.ident.name,
                                    r.parts[i + 1].ident.name
                                ),
                            )
                            .with_primary(
                                self.loc_in(scope, r.parts[i + 1].ident.span),
                                "unknown name",
                            );
                            return Err(EvalError::Error(d));
                        }
                        return Ok(Resolved::Scalar { node, elem: k });
                    }
                    ElemKind::Composite {
                        node: Some(child), ..
                    } => {
                        if !part.subscripts.is_empty() {
                            let d = Diagnostic::error(
                                codes::UNSUPPORTED,
                                "subscripts on components are not supported",
                            )
                            .with_primary(self.loc_in(scope, part.ident.span), "here");
                            return Err(EvalError::Error(d));
                        }
                        if last {
                            return Ok(Resolved::Composite { node: *child });
                        }
                        node = *child;
                    }
                    ElemKind::Composite { node: None, .. } => {
                        return Err(EvalError::NotConstant(part.ident.name.clone()));
                    }
                    ElemKind::CompositeArray { dims, .. } => {
                        if part.subscripts.is_empty() {
                            if last {
                                return Ok(Resolved::CompositeArray { dims: dims.clone() });
                            }
                            self.array_hit = true;
                            let d = Diagnostic::error(
                                codes::UNSUPPORTED,
                                format!(
                                    "`{}` is an array of components; access to all its elements at once (`{}.{}`) is not supported here",
                                    part.ident.name, part.ident.name, r.parts[i + 1].ident.name
                                ),
                            )
                            .with_primary(self.loc_in(scope, part.ident.span), "array of components")
                            .with_hint(format!("index it, e.g. `{}[1].{}`, or use a `for` loop", part.ident.name, r.parts[i + 1].ident.name));
                            return Err(EvalError::Error(d));
                        }
                        let dims = dims.clone();
                        let pos = self.element_position(part, &dims, scope, iters)?;
                        let ElemKind::CompositeArray { nodes, .. } =
                            &self.nodes[node].elements.at(k).kind
                        else {
                            return Err(EvalError::NotConstant(part.ident.name.clone()));
                        };
                        let child = nodes[pos];
                        if last {
                            return Ok(Resolved::Composite { node: child });
                        }
                        node = child;
                    }
                }
            }
        }
        // package constants and enumeration literals through the lexical scope
        if let Some(v) = self.lexical_constant(r, scope) {
            return Ok(Resolved::Value(v));
        }
        let mut names: Vec<String> = if scope.node != usize::MAX {
            self.nodes[scope.node]
                .elements
                .names()
                .map(str::to_string)
                .collect()
        } else {
            vec![]
        };
        names.extend(iters.iter().map(|(n, _)| n.clone()));
        names.push("time".into());
        let shown: Vec<&str> = r.parts.iter().map(|p| p.ident.name.as_str()).collect();
        let mut d = Diagnostic::error(
            codes::UNKNOWN_VARIABLE,
            format!("unknown variable `{}`", shown.join(".")),
        )
        .with_primary(
            self.loc_in(scope, r.parts[0].ident.span),
            "not declared here",
        );
        if let Some(s) = closest(first, names.iter().map(String::as_str)) {
            d = d.with_hint(format!("did you mean `{s}`?"));
        }
        Err(EvalError::Error(d))
    }

    /// The position, in row-major order, of the element that the subscripts of `part` choose
    /// in an array of components with dimensions `dims`.
    fn element_position(
        &mut self,
        part: &ast::RefPart,
        dims: &[usize],
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<usize, EvalError> {
        let here = self.loc_in(scope, part.ident.span);
        if part.subscripts.len() != dims.len() {
            let d = Diagnostic::error(
                codes::INVALID,
                format!(
                    "`{}` has {} dimensions but {} subscripts are given",
                    part.ident.name,
                    dims.len(),
                    part.subscripts.len()
                ),
            )
            .with_primary(here, "here");
            return Err(EvalError::Error(d));
        }
        let mut pos = 0;
        for (s, &n) in part.subscripts.iter().zip(dims) {
            let i = match s {
                ast::Subscript::Expr(x) => {
                    match self.eval(x, scope, iters) {
                        Ok(Val::Num(v)) => v,
                        Err(EvalError::Error(d)) => return Err(EvalError::Error(d)),
                        Ok(Val::Arr(_)) => {
                            let d = Diagnostic::error(
                            codes::UNSUPPORTED,
                            "slices of arrays of components are not supported",
                        )
                        .with_primary(self.loc_in(scope, x.span), "a range of elements")
                        .with_hint("index the elements one by one (`J[1].w`) or use `J.w` for all of them");
                            return Err(EvalError::Error(d));
                        }
                        Err(EvalError::NotConstant(_)) => {
                            let d = Diagnostic::error(
                            codes::NOT_CONSTANT,
                            "subscripts of an array of components must be known at compile time",
                        )
                        .with_primary(self.loc_in(scope, x.span), "not a parameter expression");
                            return Err(EvalError::Error(d));
                        }
                    }
                }
                ast::Subscript::Colon(span) => {
                    let d = Diagnostic::error(
                        codes::UNSUPPORTED,
                        "slices of arrays of components are not supported",
                    )
                    .with_primary(self.loc_in(scope, *span), "slice")
                    .with_hint("index the elements one by one in a `for` loop");
                    return Err(EvalError::Error(d));
                }
            };
            if i.fract() != 0.0 || i < 1.0 || i > n as f64 {
                let d = Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "index {i} is out of range for `{}` (1..{n})",
                        part.ident.name
                    ),
                )
                .with_primary(here, "index out of range");
                return Err(EvalError::Error(d));
            }
            pos = pos * n + (i as usize - 1);
        }
        Ok(pos)
    }

    /// A constant declared in an enclosing class or a package: `pi`, `Constants.g`, `StateSelect.prefer`.
    pub(super) fn lexical_constant(&mut self, r: &ast::ComponentRef, scope: Scope) -> Option<Val> {
        if r.parts.len() == 2 && r.parts[0].ident.name == "StateSelect" {
            let v = match r.parts[1].ident.name.as_str() {
                "never" => 1.0,
                "avoid" => 2.0,
                "default" => 3.0,
                "prefer" => 4.0,
                "always" => 5.0,
                _ => return None,
            };
            return Some(Val::Num(v));
        }
        let (class, comp) = if r.parts.len() == 1 {
            // a constant of an enclosing class
            let name = &r.parts[0].ident.name;
            let mut cur = Some(scope.lexical);
            let mut found = None;
            while let Some(c) = cur {
                if let Some(decl) = self.class_constant(c, name) {
                    found = Some((c, decl));
                    break;
                }
                cur = self.table.get(c).parent;
            }
            found?
        } else {
            let n = ast::Name {
                global: false,
                parts: r.parts[..r.parts.len() - 1]
                    .iter()
                    .map(|p| p.ident.clone())
                    .collect(),
                span: r.span,
            };
            let c = self
                .table
                .lookup_name(&n, Some(scope.lexical), false)
                .ok()?;
            // `E.a`: the position of literal `a` of the enumeration `E`
            if let ast::ClassBody::Enumeration { literals, .. } = &self.table.get(c).def.body {
                let last = &r.parts.last()?.ident.name;
                let k = literals.iter().position(|(l, _)| l.name == *last)?;
                return Some(Val::Num((k + 1) as f64));
            }
            let decl = self.class_constant(c, &r.parts.last()?.ident.name)?;
            (c, decl)
        };
        let m = comp.modification.as_ref()?;
        let b = m.binding.as_ref()?;
        let s = Scope {
            node: usize::MAX,
            lexical: class,
        };
        self.eval(b, s, &[]).ok()
    }

    fn class_constant(&mut self, class: ClassId, name: &str) -> Option<ast::Component> {
        let def = self.table.get(class).def.clone();
        if let ast::ClassBody::Parts { elements, .. } = &def.body {
            for e in elements {
                if let ast::ElementKind::Component(c) = &e.kind {
                    if c.name.name == name
                        && c.prefixes.variability == Some(ast::Variability::Constant)
                    {
                        return Some((**c).clone());
                    }
                }
            }
            for e in elements {
                if let ast::ElementKind::Extends(x) = &e.kind {
                    if let Ok(b) = self.table.lookup_name(&x.base, Some(class), true) {
                        if b != class {
                            if let Some(c) = self.class_constant(b, name) {
                                return Some(c);
                            }
                        }
                    }
                }
            }
        }
        None
    }

    /// The value of a parameter or constant by flat name (evaluating its binding).
    pub fn param_value(&mut self, flat: &str) -> Option<f64> {
        let id = self.model.var_id(flat)?;
        let var = self.model.var(id);
        if let Some(v) = var.value {
            return Some(v);
        }
        let Some(b) = var.binding.clone() else {
            return var.start.clone().and_then(|s| self.const_expr(&s));
        };
        self.const_expr(&b)
    }

    /// Evaluates an already converted expression whose variables are all parameters.
    pub fn const_expr(&mut self, e: &Expr) -> Option<f64> {
        let e = e.clone().map(&mut |n| n);
        let mut ok = true;
        let mut vals = vec![];
        for v in e.vars() {
            let var = self.model.var(v).clone();
            if !matches!(var.kind, VarKind::Parameter | VarKind::Constant) {
                ok = false;
                break;
            }
            if self.evaluating.contains(&var.name) {
                return None;
            }
            self.evaluating.push(var.name.clone());
            let x = self.param_value(&var.name);
            self.evaluating.pop();
            vals.push((v, x?));
        }
        if !ok {
            return None;
        }
        let sub = e.map(&mut |n| match n {
            Expr::Var(v) => Expr::Const(
                vals.iter()
                    .find(|(i, _)| *i == v)
                    .map(|(_, x)| *x)
                    .unwrap_or(f64::NAN),
            ),
            o => o,
        });
        let sub = crate::expr::simplify(sub);
        match sub.as_const() {
            Some(x) => Some(x),
            // a call of a user-defined function with constant arguments
            None if !self.model.functions.is_empty() && sub.vars().is_empty() => {
                let x = crate::function::eval_expr(&sub, &[], &self.model.functions, 0);
                x.is_finite().then_some(x)
            }
            None => None,
        }
    }

    /// Evaluates a modifier value.
    pub fn eval_bound(&mut self, b: &Bound) -> Option<Val> {
        match b {
            Bound::Value(v) => Some(Val::Num(*v)),
            Bound::Ast(e, s) => match self.eval(e, *s, &[]) {
                Ok(v) => Some(v),
                Err(EvalError::Error(d)) => {
                    self.error(d);
                    None
                }
                Err(EvalError::NotConstant(_)) => None,
            },
        }
    }

    /// Evaluates a Boolean modifier value (`fixed = true`).
    pub fn eval_bound_bool(&mut self, b: &Bound) -> Option<bool> {
        match self.eval_bound(b)? {
            Val::Num(x) => Some(x != 0.0),
            Val::Arr(_) => None,
        }
    }

    /// Evaluates a structural expression that must be a number.
    pub fn eval_num(&mut self, e: &ast::Expr, scope: Scope) -> Option<f64> {
        self.eval_num_in(e, scope, &[])
    }

    /// [`Self::eval_num`] inside `for` loops: the iterators `iters` have their values.
    pub fn eval_num_in(
        &mut self,
        e: &ast::Expr,
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Option<f64> {
        match self.eval(e, scope, iters) {
            Ok(Val::Num(x)) => Some(x),
            Ok(Val::Arr(_)) => {
                let d = Diagnostic::error(codes::INVALID, "expected a scalar, found an array")
                    .with_primary(self.loc_in(scope, e.span), "here");
                self.error(d);
                None
            }
            Err(EvalError::Error(d)) => {
                self.error(d);
                None
            }
            Err(EvalError::NotConstant(v)) => {
                let d = Diagnostic::error(codes::NOT_CONSTANT, format!("this must be known at compile time, but `{v}` is not a parameter"))
                    .with_primary(self.loc_in(scope, e.span), "not a parameter expression")
                    .with_hint("array sizes, `for` ranges and conditions of conditional components use parameters and constants only");
                self.error(d);
                None
            }
        }
    }

    /// Evaluates a structural Boolean.
    pub fn eval_bool(&mut self, e: &ast::Expr, scope: Scope) -> Option<bool> {
        self.eval_num(e, scope).map(|x| x != 0.0)
    }

    /// Evaluates an expression at compile time.
    pub fn eval(
        &mut self,
        e: &ast::Expr,
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<Val, EvalError> {
        let num = |v: Val| -> Result<f64, EvalError> {
            match v {
                Val::Num(x) => Ok(x),
                Val::Arr(_) => Err(EvalError::NotConstant("an array".into())),
            }
        };
        Ok(match &e.kind {
            ExprKind::Integer(i) => Val::Num(*i as f64),
            ExprKind::Real(r) => Val::Num(*r),
            ExprKind::Bool(b) => Val::Num(if *b { 1.0 } else { 0.0 }),
            ExprKind::String(_) => return Err(EvalError::NotConstant("a string".into())),
            // `end` in a subscript: the size of the dimension it indexes (see `with_end`)
            ExprKind::End => match iters.iter().rev().find(|(n, _)| n == END) {
                Some((_, n)) => Val::Num(*n),
                None => return Err(EvalError::NotConstant("end".into())),
            },
            ExprKind::Reduction {
                func,
                body,
                iterators,
            } => self.reduction_value(e, func.as_ref(), body, iterators, scope, iters)?,
            ExprKind::Ref(r) => {
                let v = self.ref_value(r, scope, iters)?;
                let subs = &r
                    .parts
                    .last()
                    .map(|p| p.subscripts.clone())
                    .unwrap_or_default();
                if subs.is_empty() {
                    v
                } else {
                    let mut idx = vec![];
                    let shape = v.shape();
                    for (k, s) in subs.iter().enumerate() {
                        match s {
                            ast::Subscript::Expr(x) => {
                                let inner = with_end(iters, shape.get(k).copied().unwrap_or(0));
                                idx.push(num(self.eval(x, scope, &inner)?)? as usize)
                            }
                            ast::Subscript::Colon(_) => {
                                return Err(EvalError::NotConstant("a slice".into()))
                            }
                        }
                    }
                    match v.index(&idx) {
                        Some(x) => Val::Num(x),
                        None => {
                            let d = Diagnostic::error(
                                codes::INVALID,
                                format!("index {idx:?} is out of bounds (size {:?})", v.shape()),
                            )
                            .with_primary(self.loc_in(scope, e.span), "here");
                            return Err(EvalError::Error(d));
                        }
                    }
                }
            }
            ExprKind::Unary { op, operand } => {
                let x = num(self.eval(operand, scope, iters)?)?;
                Val::Num(match op {
                    UnaryOp::Neg => -x,
                    UnaryOp::Plus => x,
                    UnaryOp::Not => f64::from(x == 0.0),
                })
            }
            ExprKind::Binary { op, lhs, rhs } => {
                if let Some(d) = boolean_arithmetic(*op, lhs, rhs, |_| false)
                    .map(|side| boolean_operand_error(*op, self.loc_in(scope, side.span)))
                {
                    return Err(EvalError::Error(d));
                }
                let a = self.eval(lhs, scope, iters)?;
                let b = self.eval(rhs, scope, iters)?;
                match (a, b) {
                    (Val::Num(a), Val::Num(b)) => {
                        Val::Num(crate::expr::eval_binary(map_op(*op), a, b))
                    }
                    _ => return Err(EvalError::NotConstant("array arithmetic".into())),
                }
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                for (c, v) in branches {
                    if num(self.eval(c, scope, iters)?)? != 0.0 {
                        return self.eval(v, scope, iters);
                    }
                }
                self.eval(else_value, scope, iters)?
            }
            ExprKind::Array(items) => {
                let vals: Vec<Val> = items
                    .iter()
                    .map(|i| self.eval(i, scope, iters))
                    .collect::<Result<_, _>>()?;
                if let Some(k) = vals.iter().position(|v| v.shape() != vals[0].shape()) {
                    let d = Diagnostic::error(
                        codes::INVALID,
                        "the elements of this array have different sizes",
                    )
                    .with_primary(self.loc_in(scope, items[k].span), "a different size")
                    .with_secondary(self.loc_in(scope, items[0].span), "the first element")
                    .with_hint("give every element of `{...}` the same size");
                    return Err(EvalError::Error(d));
                }
                Val::Arr(vals)
            }
            ExprKind::Matrix(rows) => {
                let mut out = vec![];
                let mut width = None;
                for row in rows {
                    let vals: Vec<Val> = row
                        .iter()
                        .map(|i| self.eval(i, scope, iters))
                        .collect::<Result<_, _>>()?;
                    // [a, b; c, d]: each row concatenates scalars (or row vectors)
                    let mut flat = vec![];
                    for v in vals {
                        match v {
                            Val::Num(_) => flat.push(v),
                            Val::Arr(items) => flat.extend(items),
                        }
                    }
                    if width.is_some_and(|w| w != flat.len()) {
                        let d = Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "the rows of this matrix have different lengths ({} and {})",
                                width.unwrap_or(0),
                                flat.len()
                            ),
                        )
                        .with_primary(self.loc_in(scope, e.span), "ragged matrix")
                        .with_hint("give every row of `[...; ...]` the same number of elements");
                        return Err(EvalError::Error(d));
                    }
                    width = Some(flat.len());
                    out.push(Val::Arr(flat));
                }
                Val::Arr(out)
            }
            ExprKind::Range { start, step, stop } => {
                let a = num(self.eval(start, scope, iters)?)?;
                let s = match step {
                    Some(s) => num(self.eval(s, scope, iters)?)?,
                    None => 1.0,
                };
                let b = num(self.eval(stop, scope, iters)?)?;
                if s == 0.0 || ((b - a) / s) > 1e6 {
                    let d = Diagnostic::error(codes::INVALID, "range is empty-stepped or too long")
                        .with_primary(self.loc_in(scope, e.span), "here");
                    return Err(EvalError::Error(d));
                }
                let n = ((b - a) / s + 1e-9).floor();
                Val::Arr(
                    (0..=(n.max(-1.0) as i64))
                        .map(|k| Val::Num(a + k as f64 * s))
                        .filter(|_| n >= 0.0)
                        .collect(),
                )
            }
            ExprKind::Call { func, args } => {
                let fname = func
                    .parts
                    .iter()
                    .map(|p| p.ident.name.as_str())
                    .collect::<Vec<_>>()
                    .join(".");
                if fname == "size" {
                    let Some(first) = args.first() else {
                        return Err(EvalError::NotConstant("size()".into()));
                    };
                    let shape = match &first.value.kind {
                        ExprKind::Ref(r) => match self.resolve_ref(r, scope, iters)? {
                            Resolved::CompositeArray { dims } => dims,
                            // an array of variables: its declared size
                            Resolved::Scalar { node, elem }
                                if r.parts.last().is_some_and(|p| p.subscripts.is_empty()) =>
                            {
                                match self.array_vars.get(&self.flat_name(node, elem)) {
                                    Some((_, dims)) => dims.clone(),
                                    None => self.eval(&first.value, scope, iters)?.shape(),
                                }
                            }
                            _ => self.eval(&first.value, scope, iters)?.shape(),
                        },
                        _ => self.eval(&first.value, scope, iters)?.shape(),
                    };
                    return Ok(match args.get(1) {
                        Some(k) => {
                            let at = self.loc_in(scope, k.value.span);
                            let k = num(self.eval(&k.value, scope, iters)?)?;
                            let ok = k.fract() == 0.0 && k >= 1.0 && k <= shape.len() as f64;
                            if !ok {
                                let d = Diagnostic::error(
                                    codes::INVALID,
                                    format!(
                                        "size(A, {k}): {} has {} dimension{}",
                                        match &first.value.kind {
                                            ExprKind::Ref(r) =>
                                                format!("`{}`", super::expr::ref_text(r)),
                                            _ => "the array".to_string(),
                                        },
                                        shape.len(),
                                        if shape.len() == 1 { "" } else { "s" }
                                    ),
                                )
                                .with_primary(at, "dimension out of range")
                                .with_hint(format!(
                                    "the dimension of `size` is an integer from 1 to {}",
                                    shape.len()
                                ));
                                return Err(EvalError::Error(d));
                            }
                            Val::Num(shape[k as usize - 1] as f64)
                        }
                        None => Val::Arr(shape.iter().map(|n| Val::Num(*n as f64)).collect()),
                    });
                }
                if fname == "Integer" && args.len() == 1 {
                    // an enumeration value is the position of its literal already
                    return self.eval(&args[0].value, scope, iters);
                }
                if let Some(v) = self.eval_array_call(&fname, args, scope, iters)? {
                    return Ok(v);
                }
                let Some(b) = Builtin::from_name(&fname) else {
                    return Err(EvalError::NotConstant(format!("{fname}()")));
                };
                let mut xs = vec![];
                for a in args {
                    xs.push(num(self.eval(&a.value, scope, iters)?)?);
                }
                if xs.len() != b.arity() {
                    return Err(EvalError::NotConstant(fname));
                }
                Val::Num(crate::expr::eval_builtin(b, &xs).unwrap_or(f64::NAN))
            }
        })
    }

    /// The array built-ins a compile-time value may use (`zeros(n)`, `ones(n, m)`,
    /// `fill(v, n)`, `cat(1, a, b)`, `sum`, `product`, and `min`/`max` of one array), or
    /// `None` for any other function.
    fn eval_array_call(
        &mut self,
        fname: &str,
        args: &[ast::FunctionArg],
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<Option<Val>, EvalError> {
        fn filled(x: f64, dims: &[usize]) -> Val {
            match dims.split_first() {
                None => Val::Num(x),
                Some((n, rest)) => Val::Arr((0..*n).map(|_| filled(x, rest)).collect()),
            }
        }
        fn leaves(v: &Val, out: &mut Vec<f64>) {
            match v {
                Val::Num(x) => out.push(*x),
                Val::Arr(items) => items.iter().for_each(|i| leaves(i, out)),
            }
        }
        let mut values = vec![];
        match fname {
            "zeros" | "ones" | "fill" | "cat" | "sum" | "product" => {}
            "min" | "max" if args.len() == 1 => {}
            _ => return Ok(None),
        }
        for a in args {
            values.push(self.eval(&a.value, scope, iters)?);
        }
        let sizes = |vals: &[Val]| -> Result<Vec<usize>, EvalError> {
            vals.iter()
                .map(|v| match v {
                    Val::Num(n) if n.fract() == 0.0 && *n >= 0.0 => Ok(*n as usize),
                    _ => Err(EvalError::NotConstant(format!("{fname}()"))),
                })
                .collect()
        };
        Ok(Some(match fname {
            "zeros" => filled(0.0, &sizes(&values)?),
            "ones" => filled(1.0, &sizes(&values)?),
            "fill" => match values.split_first() {
                Some((Val::Num(x), rest)) => filled(*x, &sizes(rest)?),
                _ => return Err(EvalError::NotConstant("fill()".into())),
            },
            "cat" => match values.split_first() {
                // along the first dimension: the parts' elements one after the other
                Some((Val::Num(k), rest)) if *k == 1.0 => {
                    let mut items = vec![];
                    for part in rest {
                        match part {
                            Val::Arr(xs) => items.extend(xs.iter().cloned()),
                            Val::Num(_) => return Err(EvalError::NotConstant("cat()".into())),
                        }
                    }
                    Val::Arr(items)
                }
                _ => return Err(EvalError::NotConstant("cat()".into())),
            },
            _ => {
                let mut xs = vec![];
                values.iter().for_each(|v| leaves(v, &mut xs));
                Val::Num(match fname {
                    "sum" => xs.iter().sum(),
                    "product" => xs.iter().product(),
                    "min" => xs.iter().copied().fold(f64::INFINITY, f64::min),
                    _ => xs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                })
            }
        }))
    }

    fn ref_value(
        &mut self,
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<Val, EvalError> {
        match self.resolve_ref(r, scope, iters)? {
            Resolved::Value(v) => Ok(v),
            Resolved::Time => Err(EvalError::NotConstant("time".into())),
            Resolved::Removed | Resolved::Composite { .. } | Resolved::CompositeArray { .. } => {
                Err(EvalError::NotConstant(r.parts[0].ident.name.clone()))
            }
            Resolved::Scalar { node, elem } => {
                let flat = self.flat_name(node, elem);
                if let Some(v) = self.param_values.get(&flat) {
                    return Ok(v.clone());
                }
                let el = std::rc::Rc::clone(self.nodes[node].elements.at(elem));
                if !matches!(
                    el.variability,
                    Some(ast::Variability::Parameter | ast::Variability::Constant)
                ) {
                    return Err(EvalError::NotConstant(flat));
                }
                if self.evaluating.contains(&flat) {
                    let start = self.evaluating.iter().position(|n| *n == flat).unwrap_or(0);
                    let mut cycle: Vec<String> = self.evaluating[start..].to_vec();
                    cycle.push(flat.clone());
                    let d = Diagnostic::error(
                        codes::CYCLIC_PARAMETER,
                        format!("cyclic parameter bindings: {}", cycle.join(" -> ")),
                    )
                    .with_primary(el.loc, format!("`{flat}` depends on itself"))
                    .with_hint("give one of these parameters a literal value");
                    return Err(EvalError::Error(d));
                }
                let ElemKind::Scalar { type_mods, .. } = &el.kind else {
                    return Err(EvalError::NotConstant(flat));
                };
                let m = std::rc::Rc::clone(type_mods);
                let binding = el
                    .modifier
                    .binding
                    .clone()
                    .or(m.binding.clone())
                    .or_else(|| {
                        el.modifier
                            .subs
                            .get("start")
                            .and_then(|s| s.binding.clone())
                            .or(m.subs.get("start").and_then(|s| s.binding.clone()))
                    });
                let Some(b) = binding else {
                    let d = Diagnostic::error(
                        codes::NOT_CONSTANT,
                        format!("parameter `{flat}` has no value"),
                    )
                    .with_primary(el.loc, "declared without a binding")
                    .with_hint(format!(
                        "give it a value, e.g. `{}(... = value)` or `--set {flat}=VALUE`",
                        el.name
                    ));
                    return Err(EvalError::Error(d));
                };
                self.evaluating.push(flat.clone());
                let v = match &b.at(node) {
                    Bound::Value(x) => Ok(Val::Num(*x)),
                    Bound::Ast(x, s) => self.eval(&x.clone(), *s, &[]),
                };
                self.evaluating.pop();
                let mut v = v?;
                // values given to single elements (`--set 'ratios[2]=1.9'`)
                for (key, sub) in &el.modifier.subs {
                    let Some(inner) = key.strip_prefix('[').and_then(|k| k.strip_suffix(']'))
                    else {
                        continue;
                    };
                    let idx: Vec<usize> = inner.split(',').filter_map(|i| i.parse().ok()).collect();
                    let x = match sub.binding.as_ref().map(|b| b.at(node)) {
                        Some(Bound::Value(x)) => x,
                        Some(Bound::Ast(x, s)) => match self.eval(&x, s, &[])? {
                            Val::Num(x) => x,
                            Val::Arr(_) => continue,
                        },
                        None => continue,
                    };
                    if !v.set(&idx, x) {
                        let d = Diagnostic::error(
                            codes::INVALID,
                            format!("`{flat}` has no element {key} (size {:?})", v.shape()),
                        )
                        .with_primary(el.loc, "declared here")
                        .with_hint("give an index within the array's size");
                        return Err(EvalError::Error(d));
                    }
                }
                self.param_values.insert(flat, v.clone());
                Ok(v)
            }
        }
    }
}

use crate::resolve::ClassId;

/// The name under which `end` finds its value among the iterators (not an identifier).
const END: &str = "end";

/// `iters` with `end` standing for `n`, for the subscript of a dimension of size `n`.
pub(super) fn with_end(iters: &[(String, f64)], n: usize) -> Vec<(String, f64)> {
    let mut inner = iters.to_vec();
    inner.push((END.to_string(), n as f64));
    inner
}

/// The IR operator for an AST operator.
/// Whether `e` is written as a Boolean: a literal, a relation or a logical operation.
pub(super) fn boolean_syntax(e: &ast::Expr) -> bool {
    match &e.kind {
        ExprKind::Bool(_) => true,
        ExprKind::Unary { op, .. } => *op == UnaryOp::Not,
        ExprKind::Binary { op, .. } => !is_arithmetic(*op),
        _ => false,
    }
}

/// Whether `op` is an arithmetic operator (numbers in, a number out).
fn is_arithmetic(op: BinaryOp) -> bool {
    matches!(
        op,
        BinaryOp::Add
            | BinaryOp::Sub
            | BinaryOp::Mul
            | BinaryOp::Div
            | BinaryOp::ElemMul
            | BinaryOp::ElemDiv
            | BinaryOp::Pow
            | BinaryOp::ElemPow
    )
}

/// The operand of the arithmetic `op` that is a Boolean (by its syntax, or by `typed`, which
/// knows the operand's type), if any.
pub(super) fn boolean_arithmetic<'e>(
    op: BinaryOp,
    lhs: &'e ast::Expr,
    rhs: &'e ast::Expr,
    typed: impl Fn(&ast::Expr) -> bool,
) -> Option<&'e ast::Expr> {
    if !is_arithmetic(op) {
        return None;
    }
    [lhs, rhs]
        .into_iter()
        .find(|x| boolean_syntax(x) || typed(x))
}

/// The error for a Boolean operand of the arithmetic `op`, located at the operand.
pub(super) fn boolean_operand_error(op: BinaryOp, at: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        format!(
            "`{}` needs numbers, but this operand is a Boolean",
            op.text()
        ),
    )
    .with_primary(at, "a Boolean")
    .with_hint("Booleans are not numbers in Modelica: write `if b then 1 else 0`")
}

pub(super) fn map_op(op: BinaryOp) -> crate::expr::BinOp {
    use crate::expr::BinOp as B;
    match op {
        BinaryOp::Add => B::Add,
        BinaryOp::Sub => B::Sub,
        BinaryOp::Mul | BinaryOp::ElemMul => B::Mul,
        BinaryOp::Div | BinaryOp::ElemDiv => B::Div,
        BinaryOp::Pow | BinaryOp::ElemPow => B::Pow,
        BinaryOp::And => B::And,
        BinaryOp::Or => B::Or,
        BinaryOp::Lt => B::Lt,
        BinaryOp::Le => B::Le,
        BinaryOp::Gt => B::Gt,
        BinaryOp::Ge => B::Ge,
        BinaryOp::Eq => B::Eq,
        BinaryOp::Ne => B::Ne,
    }
}
