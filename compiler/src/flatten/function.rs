//! `function` classes translated into the function IR ([`crate::function`]), and their calls.
//!
//! Contract: a function class is translated once, on its first call, into an entry of
//! `FlatModel::functions`; a call becomes `Expr::Fn` with every input given (positional,
//! named, or the input's default, which may use earlier inputs). Inputs, outputs and
//! protected locals must be scalars of `Real`, `Integer`, `Boolean`, an enumeration or a
//! type derived from them; bindings of outputs and locals are assignments before the
//! algorithm. Inside a body names are the function's own locals, constants of enclosing
//! classes (`Modelica.Constants.pi`) and other functions; `time`, `der`, `pre`, events,
//! tables and arrays are refused with a located E0212. `annotation(derivative = g)` names
//! the first derivative function (see [`crate::function`] for its inputs).

use std::collections::HashMap;

use super::tree::{Flattener, Scope};
use crate::expr::{Builtin, Expr};
use crate::flat::ScalarType;
use crate::function::{FuncRef, Function, Slot, Stmt};
use crate::resolve::{codes, ClassId};
use hmcc_lang::ast::{self, ClassBody, ExprKind, StatementKind, UnaryOp};
use hmcc_lang::{Diagnostic, Loc, SourceId};

/// What a call needs to know about a translated function.
#[derive(Debug, Clone)]
pub(super) struct Signature {
    /// Input names in order.
    inputs: Vec<String>,
    /// Default value of each input, over the input slots.
    defaults: Vec<Option<Expr>>,
    /// Number of outputs.
    outputs: usize,
}

/// The translation state of one function body.
struct Body {
    class: ClassId,
    source: SourceId,
    name: String,
    /// Visible locals by name (loop variables shadow while their loop is read).
    names: HashMap<String, usize>,
    slots: Vec<Slot>,
    n_inputs: usize,
    loops: usize,
}

impl Body {
    fn loc(&self, span: hmcc_lang::Span) -> Loc {
        Loc::new(self.source, span)
    }

    fn unsupported(&self, span: hmcc_lang::Span, what: &str) -> Diagnostic {
        Diagnostic::error(
            codes::UNSUPPORTED,
            format!("{what} in functions are not supported (in `{}`)", self.name),
        )
        .with_primary(self.loc(span), "not supported in a function")
    }
}

impl Flattener<'_, '_> {
    /// The `function` class that `func` names from `lexical`, if it names one.
    pub(super) fn user_function(
        &mut self,
        func: &ast::ComponentRef,
        lexical: ClassId,
    ) -> Option<ClassId> {
        let name = ast::Name {
            parts: func.parts.iter().map(|p| p.ident.clone()).collect(),
            span: func.span,
        };
        match self.table.lookup_name(&name, Some(lexical), false) {
            Ok(c) if matches!(self.table.get(c).def.kind, ast::ClassKind::Function) => Some(c),
            _ => None,
        }
    }

    /// The table index of function `class`, translating it on first use. Errors are
    /// reported once; `None` then.
    pub(super) fn function_id(&mut self, class: ClassId) -> Option<u32> {
        if let Some(r) = self.function_ids.get(&class) {
            return *r;
        }
        let id = self.model.functions.base.len() as u32;
        self.function_ids.insert(class, Some(id));
        let entry = self.table.get(class).clone();
        let loc = Loc::new(entry.source, entry.def.name.span);
        self.model.functions.base.push(Function {
            name: entry.full_name.clone(),
            slots: vec![],
            n_inputs: 0,
            outputs: vec![],
            body: vec![],
            derivative: None,
            loc,
        });
        match self.translate_function(class, id) {
            Ok(f) => {
                self.model.functions.base[id as usize] = f;
                Some(id)
            }
            Err(d) => {
                self.error(d);
                self.function_ids.insert(class, None);
                None
            }
        }
    }

    fn translate_function(&mut self, class: ClassId, id: u32) -> Result<Function, Diagnostic> {
        let entry = self.table.get(class).clone();
        let def = &entry.def;
        let mut b = Body {
            class,
            source: entry.source,
            name: entry.full_name.clone(),
            names: HashMap::new(),
            slots: vec![],
            n_inputs: 0,
            loops: 0,
        };
        let ClassBody::Parts {
            elements,
            equations,
            algorithms,
            annotation,
            ..
        } = &def.body
        else {
            return Err(b.unsupported(def.name.span, "short function definitions"));
        };
        if let Some(eq) = equations.first() {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!("function `{}` has an equation section", b.name),
            )
            .with_primary(b.loc(eq.span), "equations are not allowed in a function")
            .with_hint("compute the outputs in an `algorithm` section with `:=`"));
        }
        // slots: inputs first, then outputs, then protected locals, each in declaration order
        let mut comps = vec![];
        for e in elements {
            match &e.kind {
                ast::ElementKind::Component(c) => comps.push((**c).clone()),
                ast::ElementKind::Extends(x) => {
                    return Err(b.unsupported(x.base.span, "`extends` clauses"))
                }
                _ => {}
            }
        }
        let rank = |c: &ast::Component| match c.prefixes.causality {
            Some(ast::Causality::Input) => 0,
            Some(ast::Causality::Output) => 1,
            None => 2,
        };
        comps.sort_by_key(rank);
        let mut bindings = vec![];
        for c in &comps {
            if !c.subscripts.is_empty() || !c.type_subscripts.is_empty() {
                return Err(b.unsupported(c.name.span, "array variables"));
            }
            let ty = self.slot_type(&c.type_name, class, &b)?;
            let k = b.slots.len();
            if b.names.insert(c.name.name.clone(), k).is_some() {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "`{}` is declared twice in function `{}`",
                        c.name.name, b.name
                    ),
                )
                .with_primary(b.loc(c.name.span), "second declaration"));
            }
            b.slots.push(Slot {
                name: c.name.name.clone(),
                ty,
            });
            if rank(c) == 0 {
                b.n_inputs += 1;
            }
            if let Some(m) = &c.modification {
                if let Some(a) = m.args.first() {
                    return Err(b.unsupported(a.span, "modifiers of function variables"));
                }
                if let Some(e) = &m.binding {
                    bindings.push((k, e.clone(), rank(c) == 0));
                }
            }
        }
        let outputs: Vec<usize> = comps
            .iter()
            .enumerate()
            .filter(|(_, c)| rank(c) == 1)
            .map(|(k, _)| k)
            .collect();
        // defaults of inputs are expressions over the earlier inputs, substituted at calls
        let mut defaults = vec![None; b.n_inputs];
        let mut body = vec![];
        for (k, e, input) in bindings {
            let x = self.function_expr(&e, &mut b)?;
            if input {
                if x.vars().iter().any(|&v| v >= k) {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "the default of input `{}` uses a later input or a local",
                            b.slots[k].name
                        ),
                    )
                    .with_primary(b.loc(e.span), "default value"));
                }
                defaults[k] = Some(x);
            } else {
                body.push(Stmt::Assign(k, x));
            }
        }
        self.function_sigs.insert(
            id,
            Signature {
                inputs: b.slots[..b.n_inputs]
                    .iter()
                    .map(|s| s.name.clone())
                    .collect(),
                defaults,
                outputs: outputs.len(),
            },
        );
        for section in algorithms {
            if section.initial {
                return Err(b.unsupported(section.span, "`initial algorithm` sections"));
            }
            body.extend(self.statements(&section.statements, &mut b)?);
        }
        let derivative = match annotation.as_ref().and_then(derivative_name) {
            Some(name) => {
                let d = self
                    .table
                    .lookup_name(&name, Some(class), false)
                    .ok()
                    .filter(|&c| matches!(self.table.get(c).def.kind, ast::ClassKind::Function))
                    .ok_or_else(|| {
                        Diagnostic::error(
                            codes::UNKNOWN_FUNCTION,
                            format!("the derivative of `{}` names no function", entry.full_name),
                        )
                        .with_primary(b.loc(name.span), "not a function")
                    })?;
                match self.function_id(d) {
                    Some(did) => {
                        let reals = b.slots[..b.n_inputs]
                            .iter()
                            .filter(|s| s.ty == ScalarType::Real)
                            .count();
                        let target = &self.model.functions.base[did as usize];
                        // the derivative may still be being translated (it calls this one)
                        if !target.slots.is_empty()
                            && (target.n_inputs != b.n_inputs + reals
                                || target.outputs.len() != outputs.len())
                        {
                            return Err(Diagnostic::error(
                                codes::INVALID,
                                format!(
                                    "the derivative `{}` of `{}` must have {} inputs (the {} inputs, then the derivatives of the {} Real inputs) and {} output(s); it has {} and {}",
                                    target.name, entry.full_name, b.n_inputs + reals, b.n_inputs, reals,
                                    outputs.len(), target.n_inputs, target.outputs.len()
                                ),
                            )
                            .with_primary(b.loc(name.span), "derivative function"));
                        }
                        Some(did)
                    }
                    None => None,
                }
            }
            None => None,
        };
        Ok(Function {
            name: entry.full_name.clone(),
            slots: b.slots,
            n_inputs: b.n_inputs,
            outputs,
            body,
            derivative,
            loc: Loc::new(entry.source, def.name.span),
        })
    }

    /// The scalar type of a function variable declared with type `name`.
    fn slot_type(
        &mut self,
        name: &ast::Name,
        from: ClassId,
        b: &Body,
    ) -> Result<ScalarType, Diagnostic> {
        let mut name = name.clone();
        let mut from = from;
        for _ in 0..32 {
            if name.parts.len() == 1 {
                match name.parts[0].name.as_str() {
                    "Real" => return Ok(ScalarType::Real),
                    "Integer" => return Ok(ScalarType::Integer),
                    "Boolean" => return Ok(ScalarType::Boolean),
                    "String" => return Err(b.unsupported(name.span, "String variables")),
                    _ => {}
                }
            }
            let c = self.table.lookup_name(&name, Some(from), false)?;
            match &self.table.get(c).def.body {
                ClassBody::Enumeration { .. } => return Ok(ScalarType::Integer),
                ClassBody::Short {
                    base, subscripts, ..
                } if subscripts.is_empty() => {
                    name = base.clone();
                    from = self.table.get(c).parent.unwrap_or(c);
                }
                _ => {
                    return Err(
                        b.unsupported(name.span, "variables of records, models and array types")
                    )
                }
            }
        }
        Err(b.unsupported(name.span, "deeply nested type definitions"))
    }

    fn statements(
        &mut self,
        list: &[ast::Statement],
        b: &mut Body,
    ) -> Result<Vec<Stmt>, Diagnostic> {
        let mut out = vec![];
        for s in list {
            out.push(self.statement(s, b)?);
        }
        Ok(out)
    }

    /// The slot a statement assigns (a local that is not an input).
    fn target(&mut self, r: &ast::ComponentRef, b: &Body) -> Result<usize, Diagnostic> {
        let k = match r.parts.as_slice() {
            [p] if p.subscripts.is_empty() => b.names.get(&p.ident.name).copied(),
            _ => None,
        };
        match k {
            Some(k) if k >= b.n_inputs => Ok(k),
            Some(_) => Err(Diagnostic::error(
                codes::INVALID,
                format!("input `{}` cannot be assigned", super::expr::ref_text(r)),
            )
            .with_primary(b.loc(r.span), "an input of the function")
            .with_hint("assign a protected variable initialised from the input instead")),
            None => Err(Diagnostic::error(
                codes::UNKNOWN_VARIABLE,
                format!(
                    "`{}` is not a variable of function `{}`",
                    super::expr::ref_text(r),
                    b.name
                ),
            )
            .with_primary(b.loc(r.span), "not declared in the function")),
        }
    }

    fn statement(&mut self, s: &ast::Statement, b: &mut Body) -> Result<Stmt, Diagnostic> {
        Ok(match &s.kind {
            StatementKind::Assign { target, value } => {
                let k = self.target(target, b)?;
                Stmt::Assign(k, self.function_expr(value, b)?)
            }
            StatementKind::TupleAssign { targets, value } => {
                let ExprKind::Call { func, args } = &value.kind else {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "the right side of `(a, b) := ...` must be a function call",
                    )
                    .with_primary(b.loc(value.span), "not a call"));
                };
                let Some(class) = self.user_function(func, b.class) else {
                    return Err(unknown_function(func, b.loc(func.span)));
                };
                let Some(id) = self.function_id(class) else {
                    return Ok(Stmt::Return);
                };
                let args = self.call_inputs(id, func, args, b.loc(value.span), &mut |me, a| {
                    me.function_expr(a, b)
                })?;
                let n = self.function_sigs.get(&id).map_or(0, |s| s.outputs);
                if targets.len() > n {
                    return Err(too_many_targets(func, targets.len(), n, b.loc(s.span)));
                }
                let mut slots = vec![];
                for t in targets {
                    slots.push(match t {
                        Some(r) => Some(self.target(r, b)?),
                        None => None,
                    });
                }
                Stmt::Call {
                    targets: slots,
                    func: FuncRef {
                        id,
                        order: 0,
                        output: 0,
                    },
                    args,
                }
            }
            StatementKind::Call { name, args }
                if super::expr::ref_text(name) == "assert"
                    && self.user_function(name, b.class).is_none() =>
            {
                let (Some(c), Some(ExprKind::String(message)), None) = (
                    args.first().filter(|a| a.name.is_none()),
                    args.get(1).map(|a| &a.value.kind),
                    args.get(2),
                ) else {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "`assert` in a function takes a condition and a message string",
                    )
                    .with_primary(b.loc(s.span), "here")
                    .with_hint("write `assert(condition, \"message\")`"));
                };
                Stmt::Assert {
                    condition: self.function_expr(&c.value, b)?,
                    message: message.clone(),
                    loc: b.loc(s.span),
                }
            }
            StatementKind::Call { name, args } => {
                let Some(class) = self.user_function(name, b.class) else {
                    return Err(b.unsupported(
                        name.span,
                        "call statements other than user functions and `assert` (`terminate`, ...)",
                    ));
                };
                let Some(id) = self.function_id(class) else {
                    return Ok(Stmt::Return);
                };
                let args = self.call_inputs(id, name, args, b.loc(s.span), &mut |me, a| {
                    me.function_expr(a, b)
                })?;
                Stmt::Call {
                    targets: vec![],
                    func: FuncRef {
                        id,
                        order: 0,
                        output: 0,
                    },
                    args,
                }
            }
            StatementKind::If {
                branches,
                else_branch,
            } => {
                let mut bs = vec![];
                for (c, body) in branches {
                    bs.push((self.function_expr(c, b)?, self.statements(body, b)?));
                }
                Stmt::If(bs, self.statements(else_branch, b)?)
            }
            StatementKind::For { iterators, body } => self.for_statement(iterators, body, b)?,
            StatementKind::While { condition, body } => {
                let c = self.function_expr(condition, b)?;
                b.loops += 1;
                let body = self.statements(body, b);
                b.loops -= 1;
                Stmt::While(c, body?)
            }
            StatementKind::When { .. } => return Err(b.unsupported(s.span, "`when` statements")),
            StatementKind::Return => Stmt::Return,
            StatementKind::Break if b.loops == 0 => {
                return Err(Diagnostic::error(codes::INVALID, "`break` outside a loop")
                    .with_primary(b.loc(s.span), "not inside `for` or `while`"))
            }
            StatementKind::Break => Stmt::Break,
        })
    }

    /// `for i in a:b, j in c:d loop ... end for` as nested loops over fresh Integer slots.
    fn for_statement(
        &mut self,
        iterators: &[ast::ForIterator],
        body: &[ast::Statement],
        b: &mut Body,
    ) -> Result<Stmt, Diagnostic> {
        let Some((it, rest)) = iterators.split_first() else {
            return Err(b.unsupported(hmcc_lang::Span::new(0, 0), "empty `for` loops"));
        };
        let (start, step, stop) = match &it.range.kind {
            ExprKind::Range { start, step, stop } => (
                self.function_expr(start, b)?,
                match step {
                    Some(s) => self.function_expr(s, b)?,
                    None => Expr::Const(1.0),
                },
                self.function_expr(stop, b)?,
            ),
            _ => {
                return Err(b.unsupported(
                    it.range.span,
                    "`for` ranges other than `a:b` and `a:step:b`",
                ))
            }
        };
        if step.as_const() == Some(0.0) {
            return Err(
                Diagnostic::error(codes::INVALID, "the step of a `for` range is 0")
                    .with_primary(b.loc(it.range.span), "here"),
            );
        }
        let var = b.slots.len();
        b.slots.push(Slot {
            name: it.name.name.clone(),
            ty: ScalarType::Integer,
        });
        let shadowed = b.names.insert(it.name.name.clone(), var);
        b.loops += 1;
        let inner = if rest.is_empty() {
            self.statements(body, b)
        } else {
            self.for_statement(rest, body, b).map(|s| vec![s])
        };
        b.loops -= 1;
        match shadowed {
            Some(k) => b.names.insert(it.name.name.clone(), k),
            None => b.names.remove(&it.name.name),
        };
        Ok(Stmt::For {
            var,
            start,
            step,
            stop,
            body: inner?,
        })
    }

    /// An expression of a function body.
    fn function_expr(&mut self, e: &ast::Expr, b: &mut Body) -> Result<Expr, Diagnostic> {
        Ok(match &e.kind {
            ExprKind::Integer(i) => Expr::Const(*i as f64),
            ExprKind::Real(r) => Expr::Const(*r),
            ExprKind::Bool(v) => Expr::Const(if *v { 1.0 } else { 0.0 }),
            ExprKind::String(_) => return Err(b.unsupported(e.span, "strings")),
            ExprKind::Ref(r) => {
                if let [p] = r.parts.as_slice() {
                    if let Some(&k) = b.names.get(&p.ident.name) {
                        if !p.subscripts.is_empty() {
                            return Err(b.unsupported(e.span, "subscripts"));
                        }
                        return Ok(Expr::Var(k));
                    }
                    if p.ident.name == "time" {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!("function `{}` uses `time`", b.name),
                        )
                        .with_primary(b.loc(e.span), "not visible in a function")
                        .with_hint("pass `time` as an input"));
                    }
                }
                let scope = Scope {
                    node: usize::MAX,
                    lexical: b.class,
                };
                match self.lexical_constant(r, scope) {
                    Some(super::eval::Val::Num(x)) => Expr::Const(x),
                    _ => {
                        return Err(Diagnostic::error(
                            codes::UNKNOWN_VARIABLE,
                            format!(
                                "`{}` is neither a variable of function `{}` nor a constant",
                                super::expr::ref_text(r),
                                b.name
                            ),
                        )
                        .with_primary(b.loc(r.span), "unknown in this function")
                        .with_hint("a function sees only its inputs, outputs, protected variables and constants"))
                    }
                }
            }
            ExprKind::Unary { op, operand } => {
                let x = self.function_expr(operand, b)?;
                match op {
                    UnaryOp::Neg => Expr::neg(x),
                    UnaryOp::Plus => x,
                    UnaryOp::Not => Expr::Not(Box::new(x)),
                }
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let x = self.function_expr(lhs, b)?;
                let y = self.function_expr(rhs, b)?;
                Expr::Binary(super::eval::map_op(*op), Box::new(x), Box::new(y))
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                let mut out = self.function_expr(else_value, b)?;
                for (c, v) in branches.iter().rev() {
                    let c = self.function_expr(c, b)?;
                    let v = self.function_expr(v, b)?;
                    out = Expr::If(Box::new(c), Box::new(v), Box::new(out));
                }
                out
            }
            ExprKind::Call { func, args } => {
                let name = super::expr::ref_text(func);
                let loc = b.loc(e.span);
                match name.as_str() {
                    "noEvent" | "Integer" | "homotopy" if !args.is_empty() => {
                        self.function_expr(&args[0].value, b)?
                    }
                    "smooth" if args.len() == 2 => self.function_expr(&args[1].value, b)?,
                    "der" | "pre" | "edge" | "change" | "sample" | "initial" | "terminal"
                    | "reinit" | "delay" | "interpolate1D" | "interpolate2D" => {
                        return Err(b.unsupported(func.span, &format!("`{name}` calls")))
                    }
                    _ => match Builtin::from_name(&name) {
                        Some(f) => {
                            super::expr::check_arity(&name, args.len(), f.arity(), loc)?;
                            let mut xs = vec![];
                            for a in args {
                                xs.push(self.function_expr(&a.value, b)?);
                            }
                            Expr::Call(f, xs)
                        }
                        None => {
                            let Some(class) = self.user_function(func, b.class) else {
                                return Err(unknown_function(func, b.loc(func.span)));
                            };
                            let Some(id) = self.function_id(class) else {
                                return Ok(Expr::Const(0.0));
                            };
                            let xs = self.call_inputs(id, func, args, loc, &mut |me, a| {
                                me.function_expr(a, b)
                            })?;
                            self.function_value(id, func, xs, loc)?
                        }
                    },
                }
            }
            ExprKind::Array(_)
            | ExprKind::Matrix(_)
            | ExprKind::Range { .. }
            | ExprKind::End
            | ExprKind::Reduction { .. } => return Err(b.unsupported(e.span, "array expressions")),
        })
    }

    /// The first output of function `id` called with `args`.
    pub(super) fn function_value(
        &mut self,
        id: u32,
        func: &ast::ComponentRef,
        args: Vec<Expr>,
        loc: Loc,
    ) -> Result<Expr, Diagnostic> {
        if self.function_sigs.get(&id).map_or(0, |s| s.outputs) == 0 {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "function `{}` has no output, so its call has no value",
                    super::expr::ref_text(func)
                ),
            )
            .with_primary(loc, "used as a value"));
        }
        Ok(Expr::Fn(
            FuncRef {
                id,
                order: 0,
                output: 0,
            },
            args,
        ))
    }

    /// The outputs of `(a, b) = f(x)` in an equation: one value per target.
    pub(super) fn function_outputs(
        &mut self,
        rhs: &ast::Expr,
        targets: usize,
        loc: Loc,
        lexical: ClassId,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Expr, Diagnostic>,
    ) -> Result<Vec<Expr>, Diagnostic> {
        let ExprKind::Call { func, args } = &rhs.kind else {
            return Err(Diagnostic::error(
                codes::INVALID,
                "the right side of `(a, b) = ...` must be a function call",
            )
            .with_primary(loc, "not a call"));
        };
        let Some(class) = self.user_function(func, lexical) else {
            return Err(unknown_function(func, Loc::new(loc.source, func.span)));
        };
        let Some(id) = self.function_id(class) else {
            return Ok(vec![Expr::Const(0.0); targets]);
        };
        let args = self.call_inputs(id, func, args, loc, convert)?;
        let n = self.function_sigs.get(&id).map_or(0, |s| s.outputs);
        if targets > n {
            return Err(too_many_targets(func, targets, n, loc));
        }
        Ok((0..targets)
            .map(|k| {
                Expr::Fn(
                    FuncRef {
                        id,
                        order: 0,
                        output: k as u16,
                    },
                    args.clone(),
                )
            })
            .collect())
    }

    /// Every input of a call of function `id`: the positional arguments, then the named
    /// ones, then the defaults.
    pub(super) fn call_inputs(
        &mut self,
        id: u32,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        loc: Loc,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Expr, Diagnostic>,
    ) -> Result<Vec<Expr>, Diagnostic> {
        let name = super::expr::ref_text(func);
        let Some(sig) = self.function_sigs.get(&id).cloned() else {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!("function `{name}` is called in its own input defaults"),
            )
            .with_primary(loc, "here"));
        };
        let n = sig.inputs.len();
        let mut given: Vec<Option<Expr>> = vec![None; n];
        let mut positional = 0;
        for a in args {
            let k = match &a.name {
                None => {
                    positional += 1;
                    if positional > n {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!("`{name}` takes {n} input(s), but {} are given", args.len()),
                        )
                        .with_primary(Loc::new(loc.source, a.value.span), "extra argument"));
                    }
                    positional - 1
                }
                Some(id) => match sig.inputs.iter().position(|i| *i == id.name) {
                    Some(k) => k,
                    None => {
                        let mut d = Diagnostic::error(
                            codes::INVALID,
                            format!("`{name}` has no input `{}`", id.name),
                        )
                        .with_primary(Loc::new(loc.source, id.span), "unknown input");
                        if let Some(s) =
                            crate::resolve::closest(&id.name, sig.inputs.iter().map(|s| s.as_str()))
                        {
                            d = d.with_hint(format!("did you mean `{s}`?"));
                        }
                        return Err(d);
                    }
                },
            };
            if given[k].is_some() {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!("input `{}` of `{name}` is given twice", sig.inputs[k]),
                )
                .with_primary(Loc::new(loc.source, a.value.span), "second value"));
            }
            given[k] = Some(convert(self, &a.value)?);
        }
        let mut out: Vec<Expr> = Vec::with_capacity(n);
        for (k, g) in given.iter_mut().enumerate() {
            let x = match g.take() {
                Some(x) => x,
                None => match &sig.defaults[k] {
                    Some(d) => d.clone().map(&mut |x| match x {
                        Expr::Var(j) => out.get(j).cloned().unwrap_or(Expr::Const(f64::NAN)),
                        o => o,
                    }),
                    None => {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!("input `{}` of `{name}` has no value", sig.inputs[k]),
                        )
                        .with_primary(loc, "in this call")
                        .with_hint(format!(
                            "pass it, by position or as `{} = ...`",
                            sig.inputs[k]
                        )))
                    }
                },
            };
            out.push(x);
        }
        Ok(out)
    }
}

fn unknown_function(func: &ast::ComponentRef, loc: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::UNKNOWN_FUNCTION,
        format!("unknown function `{}`", super::expr::ref_text(func)),
    )
    .with_primary(loc, "not a built-in or user-defined function")
}

fn too_many_targets(func: &ast::ComponentRef, got: usize, n: usize, loc: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        format!(
            "{got} targets for `{}`, which has {n} output(s)",
            super::expr::ref_text(func)
        ),
    )
    .with_primary(loc, "too many targets")
}

/// The function named by `annotation(derivative = f_der)`.
fn derivative_name(a: &ast::Annotation) -> Option<ast::Name> {
    let arg = a
        .modification
        .args
        .iter()
        .find(|m| m.name.parts.len() == 1 && m.name.parts[0].name == "derivative")?;
    match &arg.modification.as_ref()?.binding.as_ref()?.kind {
        ExprKind::Ref(r) => Some(ast::Name {
            parts: r.parts.iter().map(|p| p.ident.clone()).collect(),
            span: r.span,
        }),
        _ => None,
    }
}
