//! The statements and expressions of function bodies, translated into the function IR.
//!
//! Contract: every value is an array of scalar IR expressions ([`Shaped`]) over the slots of
//! the body; arrays are expanded element by element at translation, so the IR stays scalar.
//! Covered: assignments to scalars, whole arrays (`y := A * x`, evaluated completely before
//! any element is written), elements and slices with constant subscripts, and elements with
//! subscripts known only when the function runs (`y[i] := ...` in a loop; such an access
//! tests the index against each element); `(a, b) := f(x)` with array outputs; `if`, `for`
//! over `a:b` and `a:step:b`, `while`, `break`, `return`, `assert`; in expressions the array
//! operations of equations (`+`, `-`, scalar multiples, matrix products, array literals and
//! matrices, ranges with constant bounds, `size`, `sum`, `product`, `min`, `max`, `fill`,
//! `zeros`, `ones`, `identity`, `transpose`, `cat`, `scalar`, `vector`, element-wise
//! built-ins) and calls of other functions with array arguments and results; `end` in
//! subscripts. `for` loops over short ranges known at translation and over the elements of
//! arrays are unrolled. Reductions with iterators and subscripts that choose several
//! elements at run time are refused with a located E0212.

use super::array::{binary, dims_text, ArrayOperands, Shaped};
use super::eval::Val;
use super::function::{too_many_targets, unknown_function, Body, Fields, Local};
use super::tree::{expand_indices, Flattener, Scope};
use crate::expr::{BinOp, Builtin, Expr};
use crate::flat::ScalarType;
use crate::function::{FuncRef, Stmt};
use crate::resolve::codes;
use hmcc_lang::ast::{self, ExprKind, StatementKind, UnaryOp};
use hmcc_lang::{Diagnostic, Loc, Span};

/// The elements that a subscripted reference denotes.
enum Choice {
    /// Slots known at translation, with the dimensions that stay.
    Slots(Vec<usize>, Vec<usize>),
    /// One element of `local` whose 0-based row-major index `lin` is known only at run
    /// time: one of `candidates` (those that the constant subscripts allow).
    Dynamic {
        local: Local,
        lin: Expr,
        candidates: Vec<usize>,
    },
}

/// Most iterations of a `for` loop over a range that translation unrolls.
const MAX_UNROLLED: usize = 64;

/// Most copies of a loop body that unrolling nested loops over ranges may make.
const MAX_UNROLLED_COPIES: usize = 4096;

/// True when a `break` occurs in `list` (then its loop is not unrolled).
fn has_break(list: &[ast::Statement]) -> bool {
    list.iter().any(|s| match &s.kind {
        StatementKind::Break => true,
        StatementKind::If {
            branches,
            else_branch,
        } => branches.iter().any(|(_, b)| has_break(b)) || has_break(else_branch),
        StatementKind::For { body, .. } | StatementKind::While { body, .. } => has_break(body),
        _ => false,
    })
}

/// The name of a local that `r` denotes: its parts joined by dots (`g.ratio`), when only
/// the last part has subscripts.
fn dotted(r: &ast::ComponentRef) -> Option<String> {
    let (last, front) = r.parts.split_last()?;
    if front.iter().any(|p| !p.subscripts.is_empty()) {
        return None;
    }
    let mut name = String::new();
    for p in front {
        name.push_str(&p.ident.name);
        name.push('.');
    }
    name.push_str(&last.ident.name);
    Some(name)
}

fn int_const(x: &Expr) -> Option<f64> {
    crate::expr::simplify(x.clone()).as_const()
}

impl Flattener<'_, '_> {
    /// Translates the statements `list` onto the end of `out`.
    pub(super) fn statements_into(
        &mut self,
        list: &[ast::Statement],
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        for s in list {
            self.statement(s, b, out)?;
        }
        Ok(())
    }

    fn statements(
        &mut self,
        list: &[ast::Statement],
        b: &mut Body,
    ) -> Result<Vec<Stmt>, Diagnostic> {
        let mut out = vec![];
        self.statements_into(list, b, &mut out)?;
        Ok(out)
    }

    /// The local that `r` names (a variable of the function that is not an input), with
    /// the subscripts of its last part.
    fn assigned_local<'r>(
        &mut self,
        r: &'r ast::ComponentRef,
        b: &Body,
    ) -> Result<(Local, &'r [ast::Subscript]), Diagnostic> {
        let local = dotted(r).and_then(|n| b.names.get(&n).cloned());
        let subs = r
            .parts
            .last()
            .map(|p| p.subscripts.as_slice())
            .unwrap_or_default();
        match local {
            Some(l) if l.first >= b.n_inputs => Ok((l, subs)),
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

    /// The elements of `local` that the subscripts `subs` choose.
    fn choose(
        &mut self,
        local: &Local,
        subs: &[ast::Subscript],
        span: Span,
        b: &mut Body,
    ) -> Result<Choice, Diagnostic> {
        let dims = &local.dims;
        if subs.len() > dims.len() {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "{} subscripts for an array with {} dimensions",
                    subs.len(),
                    dims.len()
                ),
            )
            .with_primary(b.loc(span), "too many subscripts"));
        }
        // per dimension: the chosen 1-based indices and whether the dimension stays, or an
        // index known only at run time
        let mut fixed: Vec<(Vec<usize>, bool)> = vec![];
        let mut dynamic: Vec<Option<Expr>> = vec![];
        for (k, &n) in dims.iter().enumerate() {
            let x = match subs.get(k) {
                None | Some(ast::Subscript::Colon(_)) => {
                    fixed.push(((1..=n).collect(), true));
                    dynamic.push(None);
                    continue;
                }
                Some(ast::Subscript::Expr(x)) => x,
            };
            let outer_end = b.end.replace(n);
            let v = self.function_shaped(x, b);
            b.end = outer_end;
            let v = v?;
            let consts: Option<Vec<f64>> = v.elems.iter().map(int_const).collect();
            match consts {
                Some(list) => {
                    let mut idx = vec![];
                    for i in list {
                        if i.fract() != 0.0 || i < 1.0 || i > n as f64 {
                            return Err(Diagnostic::error(
                                codes::INVALID,
                                format!("index {i} is out of range 1..{n}"),
                            )
                            .with_primary(b.loc(x.span), "index out of range"));
                        }
                        idx.push(i as usize);
                    }
                    fixed.push((idx, !v.is_scalar()));
                    dynamic.push(None);
                }
                None if v.is_scalar() => {
                    fixed.push((vec![1], false));
                    dynamic.push(v.elems.into_iter().next());
                }
                None => {
                    return Err(b.unsupported(x.span, "arrays of subscripts known only at run time"))
                }
            }
        }
        if dynamic.iter().any(Option::is_some) {
            if fixed.iter().any(|(_, keep)| *keep) {
                return Err(b.unsupported(
                    span,
                    "slices (`:` or missing subscripts) together with an index known only at run time",
                ));
            }
            // 0-based row-major index
            let mut lin = Expr::Const(0.0);
            for (k, &n) in dims.iter().enumerate() {
                let i = match &dynamic[k] {
                    Some(e) => Expr::sub(e.clone(), Expr::Const(1.0)),
                    None => Expr::Const((fixed[k].0[0] - 1) as f64),
                };
                lin = Expr::add(Expr::mul(lin, Expr::Const(n as f64)), i);
            }
            let sizes: Vec<usize> = dims
                .iter()
                .zip(&dynamic)
                .map(|(&n, d)| if d.is_some() { n } else { 1 })
                .collect();
            let candidates = expand_indices(&sizes)
                .into_iter()
                .map(|pick| {
                    pick.iter().enumerate().fold(0, |lin, (k, &p)| {
                        let i = if dynamic[k].is_some() {
                            p
                        } else {
                            fixed[k].0[0]
                        };
                        lin * dims[k] + i - 1
                    })
                })
                .collect();
            return Ok(Choice::Dynamic {
                local: local.clone(),
                lin: crate::expr::simplify(lin),
                candidates,
            });
        }
        let out_dims: Vec<usize> = fixed
            .iter()
            .filter(|(_, keep)| *keep)
            .map(|(l, _)| l.len())
            .collect();
        let sizes: Vec<usize> = fixed.iter().map(|(l, _)| l.len()).collect();
        let mut slots = vec![];
        for pick in expand_indices(&sizes) {
            let mut lin = 0;
            for (k, p) in pick.iter().enumerate() {
                lin = lin * dims[k] + (fixed[k].0[p - 1] - 1);
            }
            slots.push(local.first + lin);
        }
        Ok(Choice::Slots(out_dims, slots))
    }

    /// Assigns the value `v` to the slots `slots` of dimensions `dims`: through hidden
    /// temporaries when the value reads one of them (`x := A * x`).
    fn assign_slots(
        &mut self,
        (dims, slots): (&[usize], &[usize]),
        v: Shaped,
        loc: Loc,
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        if v.dims != dims {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "this assignment has a value of size {} for a target of size {}",
                    dims_text(&v.dims),
                    dims_text(dims)
                ),
            )
            .with_primary(loc, "sizes differ"));
        }
        let reads_target = slots.len() > 1
            && v.elems
                .iter()
                .any(|e| e.vars().iter().any(|k| slots.contains(k)));
        if reads_target {
            let mut temps = vec![];
            for (&k, e) in slots.iter().zip(v.elems) {
                let t = b.hidden("tmp", b.slots[k].ty);
                out.push(Stmt::Assign(t, e));
                temps.push(t);
            }
            for (&k, t) in slots.iter().zip(temps) {
                out.push(Stmt::Assign(k, Expr::Var(t)));
            }
        } else {
            for (&k, e) in slots.iter().zip(v.elems) {
                out.push(Stmt::Assign(k, e));
            }
        }
        Ok(())
    }

    /// `local := v` for the whole variable.
    pub(super) fn assign_all(
        &mut self,
        local: &Local,
        v: Shaped,
        loc: Loc,
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        let slots: Vec<usize> = (local.first..local.first + local.len()).collect();
        self.assign_slots((&local.dims, &slots), v, loc, b, out)
    }

    /// The record variable that `r` names: its class, its slots and its fields.
    fn record_local(
        &self,
        r: &ast::ComponentRef,
        b: &Body,
    ) -> Option<(crate::resolve::ClassId, Local, Fields)> {
        let name = dotted(r).filter(|_| r.parts.last().is_some_and(|p| p.subscripts.is_empty()))?;
        let (rc, local) = b.records.get(&name)?.clone();
        let prefix = format!("{name}.");
        let fields = (local.first..local.first + local.len())
            .map(|k| {
                let slot = &b.slots[k];
                (
                    slot.name
                        .strip_prefix(&prefix)
                        .unwrap_or(&slot.name)
                        .to_string(),
                    slot.ty,
                )
            })
            .collect();
        Some((rc, local, fields))
    }

    /// True when `target := value` assigns a whole array or record variable (of more than
    /// one element) from a call of a user function.
    fn whole_call(&mut self, target: &ast::ComponentRef, value: &ast::Expr, b: &Body) -> bool {
        let ExprKind::Call { func, .. } = &value.kind else {
            return false;
        };
        let Some(name) = dotted(target) else {
            return false;
        };
        let whole = target.parts.last().is_some_and(|p| p.subscripts.is_empty());
        let len = match (b.records.get(&name), b.names.get(&name)) {
            (Some((_, l)), _) | (None, Some(l)) => l.len(),
            _ => 0,
        };
        whole && len > 1 && self.user_function(func, b.class).is_some()
    }

    /// The slots that `r` as an assignment target denotes, when they are known at
    /// translation (a scalar, a whole array, or constant subscripts), with their dimensions.
    fn target_slots(
        &mut self,
        r: &ast::ComponentRef,
        b: &mut Body,
    ) -> Result<(Vec<usize>, Vec<usize>), Diagnostic> {
        if let Some((_, local, _)) = self.record_local(r, b) {
            if local.first < b.n_inputs {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!("input `{}` cannot be assigned", super::expr::ref_text(r)),
                )
                .with_primary(b.loc(r.span), "an input of the function"));
            }
            return Ok((
                local.dims.clone(),
                (local.first..local.first + local.len()).collect(),
            ));
        }
        let (local, subs) = self.assigned_local(r, b)?;
        match self.choose(&local, subs, r.span, b)? {
            Choice::Slots(dims, slots) => Ok((dims, slots)),
            Choice::Dynamic { .. } => Err(b.unsupported(
                r.span,
                "targets of `(a, b) := f(x)` with subscripts known only at run time",
            )),
        }
    }

    fn statement(
        &mut self,
        s: &ast::Statement,
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        let stmt = match &s.kind {
            StatementKind::Assign { target, value } if self.whole_call(target, value, b) => {
                // `y := f(x)` for a whole array or record: one call fills every element
                let ExprKind::Call { func, args } = &value.kind else {
                    unreachable!()
                };
                let class = self
                    .user_function(func, b.class)
                    .unwrap_or_else(|| unreachable!());
                let (dims, slots) = self.target_slots(target, b)?;
                let (id, args) = self.call_inputs(
                    class,
                    func,
                    args,
                    (b.loc(value.span), b.class),
                    &mut |me, a| me.function_shaped(a, b),
                )?;
                let sig = &self.function_sigs[&id];
                let record = self.record_local(target, b).map(|(rc, _, _)| rc);
                match sig.outputs.first() {
                    Some((_, d))
                        if *d == dims
                            && sig.record_outputs[0].as_ref().map(|(rc, _)| *rc) == record => {}
                    _ => {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "the first output of `{}` does not fit `{}` (size {})",
                                super::expr::ref_text(func),
                                super::expr::ref_text(target),
                                dims_text(&dims)
                            ),
                        )
                        .with_primary(b.loc(s.span), "sizes or types differ"))
                    }
                }
                let rest: usize = sig.outputs[1..]
                    .iter()
                    .map(|(_, d)| d.iter().product::<usize>())
                    .sum();
                let mut targets: Vec<Option<usize>> = slots.into_iter().map(Some).collect();
                targets.extend(std::iter::repeat_n(None, rest));
                Stmt::Call {
                    targets,
                    func: FuncRef {
                        id,
                        order: 0,
                        output: 0,
                    },
                    args,
                }
            }
            StatementKind::Assign { target, value } if self.record_local(target, b).is_some() => {
                let (rc, _, fields) = self
                    .record_local(target, b)
                    .unwrap_or_else(|| unreachable!());
                let (dims, slots) = self.target_slots(target, b)?;
                let loc = b.loc(s.span);
                let lexical = b.class;
                let elems = self.record_arg(
                    value,
                    (rc, &fields),
                    (b.loc(value.span), lexical),
                    &mut |me, a| me.function_shaped(a, b),
                )?;
                return self.assign_slots(
                    (&dims, &slots),
                    Shaped {
                        dims: dims.clone(),
                        elems,
                    },
                    loc,
                    b,
                    out,
                );
            }
            StatementKind::Assign { target, value } => {
                let (local, subs) = self.assigned_local(target, b)?;
                let v = self.function_shaped(value, b)?;
                let loc = b.loc(s.span);
                match self.choose(&local, subs, target.span, b)? {
                    Choice::Slots(dims, slots) => {
                        return self.assign_slots((&dims, &slots), v, loc, b, out)
                    }
                    Choice::Dynamic {
                        local,
                        lin,
                        candidates,
                    } => {
                        let e = self.scalar_of(v, value.span, b)?;
                        let branches = candidates
                            .into_iter()
                            .map(|k| {
                                (
                                    Expr::Binary(
                                        BinOp::Eq,
                                        Box::new(lin.clone()),
                                        Box::new(Expr::Const(k as f64)),
                                    ),
                                    vec![Stmt::Assign(local.first + k, e.clone())],
                                )
                            })
                            .collect();
                        Stmt::If(
                            branches,
                            vec![Stmt::Assert {
                                condition: Expr::Const(0.0),
                                message: format!(
                                    "index out of range in an assignment to `{}` (size {})",
                                    super::expr::ref_text(target),
                                    dims_text(&local.dims)
                                ),
                                loc,
                            }],
                        )
                    }
                }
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
                let (id, args) = self.call_inputs(
                    class,
                    func,
                    args,
                    (b.loc(value.span), b.class),
                    &mut |me, a| me.function_shaped(a, b),
                )?;
                let outputs = self.function_sigs[&id].outputs.clone();
                let records = self.function_sigs[&id].record_outputs.clone();
                if targets.len() > outputs.len() {
                    return Err(too_many_targets(
                        func,
                        targets.len(),
                        outputs.len(),
                        b.loc(s.span),
                    ));
                }
                let mut slots = vec![];
                for (k, (_, dims)) in outputs.iter().enumerate() {
                    let n: usize = dims.iter().product();
                    match targets.get(k).and_then(|t| t.as_ref()) {
                        Some(r) => {
                            let (tdims, ts) = self.target_slots(r, b)?;
                            let target_record = self.record_local(r, b).map(|(rc, _, _)| rc);
                            if &tdims != dims
                                || target_record != records[k].as_ref().map(|(rc, _)| *rc)
                            {
                                return Err(Diagnostic::error(
                                    codes::INVALID,
                                    format!(
                                        "output {} of `{}` has size {}, but the target `{}` has size {}",
                                        k + 1,
                                        super::expr::ref_text(func),
                                        dims_text(dims),
                                        super::expr::ref_text(r),
                                        dims_text(&tdims)
                                    ),
                                )
                                .with_primary(b.loc(r.span), "sizes differ"));
                            }
                            slots.extend(ts.into_iter().map(Some));
                        }
                        None => slots.extend(std::iter::repeat_n(None, n)),
                    }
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
                let (id, args) =
                    self.call_inputs(class, name, args, (b.loc(s.span), b.class), &mut |me, a| {
                        me.function_shaped(a, b)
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
            StatementKind::For { iterators, body } => {
                return self.for_statement(iterators, body, b, out)
            }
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
        };
        out.push(stmt);
        Ok(())
    }

    /// `for i in a:b, j in c:d loop ... end for` as nested loops over fresh Integer slots,
    /// onto the end of `out`.
    fn for_statement(
        &mut self,
        iterators: &[ast::ForIterator],
        body: &[ast::Statement],
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        let Some((it, rest)) = iterators.split_first() else {
            return Err(b.unsupported(Span::new(0, 0), "empty `for` loops"));
        };
        // a short loop over a range known at translation, and a loop over the elements of
        // an array, is unrolled, so that subscripts by its variable are known at translation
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
                let v = self.function_shaped(&it.range, b)?;
                if v.dims.len() != 1 {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "a `for` loop runs over a range or a vector, not an array of size {}",
                            dims_text(&v.dims)
                        ),
                    )
                    .with_primary(b.loc(it.range.span), "not a vector"));
                }
                if has_break(body) {
                    return Err(b.unsupported(
                        it.range.span,
                        "`break` in `for` loops over the elements of an array",
                    ));
                }
                return self.unrolled(it, v.elems, (rest, body), b, out);
            }
        };
        if step.as_const() == Some(0.0) {
            return Err(
                Diagnostic::error(codes::INVALID, "the step of a `for` range is 0")
                    .with_primary(b.loc(it.range.span), "here"),
            );
        }
        if let (Some(a), Some(h), Some(z)) = (int_const(&start), int_const(&step), int_const(&stop))
        {
            let n = ((z - a) / h + 1e-9).floor() + 1.0;
            let copies = n * b.unrolled_copies as f64;
            if n <= MAX_UNROLLED as f64 && copies <= MAX_UNROLLED_COPIES as f64 && !has_break(body)
            {
                let values = (0..n.max(0.0) as usize)
                    .map(|k| Expr::Const(a + k as f64 * h))
                    .collect();
                return self.unrolled(it, values, (rest, body), b, out);
            }
        }
        let shadowed_value = b.unrolled.remove(&it.name.name);
        let var = b.slots.len();
        b.slots.push(crate::function::Slot {
            name: it.name.name.clone(),
            ty: ScalarType::Integer,
        });
        let shadowed = b.names.insert(
            it.name.name.clone(),
            Local {
                first: var,
                dims: vec![],
            },
        );
        b.loops += 1;
        let mut inner = vec![];
        let done = if rest.is_empty() {
            self.statements_into(body, b, &mut inner)
        } else {
            self.for_statement(rest, body, b, &mut inner)
        };
        b.loops -= 1;
        match shadowed {
            Some(k) => b.names.insert(it.name.name.clone(), k),
            None => b.names.remove(&it.name.name),
        };
        if let Some(v) = shadowed_value {
            b.unrolled.insert(it.name.name.clone(), v);
        }
        done?;
        out.push(Stmt::For {
            var,
            start,
            step,
            stop,
            body: inner,
        });
        Ok(())
    }

    /// The loop `for it in values` (with the inner iterators `rest`) unrolled onto `out`:
    /// the body once per value, with the loop variable standing for that value.
    fn unrolled(
        &mut self,
        it: &ast::ForIterator,
        values: Vec<Expr>,
        (rest, body): (&[ast::ForIterator], &[ast::Statement]),
        b: &mut Body,
        out: &mut Vec<Stmt>,
    ) -> Result<(), Diagnostic> {
        let shadowed = b.names.remove(&it.name.name);
        let mut result = Ok(());
        let outer_copies = b.unrolled_copies;
        b.unrolled_copies = outer_copies.saturating_mul(values.len().max(1));
        for v in values {
            let old = b.unrolled.insert(it.name.name.clone(), v);
            result = if rest.is_empty() {
                self.statements_into(body, b, out)
            } else {
                self.for_statement(rest, body, b, out)
            };
            match old {
                Some(v) => b.unrolled.insert(it.name.name.clone(), v),
                None => b.unrolled.remove(&it.name.name),
            };
            if result.is_err() {
                break;
            }
        }
        b.unrolled_copies = outer_copies;
        if let Some(l) = shadowed {
            b.names.insert(it.name.name.clone(), l);
        }
        result
    }

    /// The scalar that `v` must be.
    fn scalar_of(&self, v: Shaped, span: Span, b: &Body) -> Result<Expr, Diagnostic> {
        if !v.is_scalar() {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "expected a scalar, found an array of size {}",
                    dims_text(&v.dims)
                ),
            )
            .with_primary(b.loc(span), "array value"));
        }
        Ok(v.elems.into_iter().next().unwrap_or(Expr::Const(0.0)))
    }

    /// A scalar expression of a function body.
    pub(super) fn function_expr(
        &mut self,
        e: &ast::Expr,
        b: &mut Body,
    ) -> Result<Expr, Diagnostic> {
        let v = self.function_shaped(e, b)?;
        self.scalar_of(v, e.span, b)
    }

    /// An expression of a function body, scalar or array.
    pub(super) fn function_shaped(
        &mut self,
        e: &ast::Expr,
        b: &mut Body,
    ) -> Result<Shaped, Diagnostic> {
        let scalar = |x: Expr| Ok(Shaped::scalar(x));
        match &e.kind {
            ExprKind::Integer(i) => scalar(Expr::Const(*i as f64)),
            ExprKind::Real(r) => scalar(Expr::Const(*r)),
            ExprKind::Bool(v) => scalar(Expr::Const(if *v { 1.0 } else { 0.0 })),
            ExprKind::String(_) => Err(b.unsupported(e.span, "strings")),
            ExprKind::Ref(r) => self.function_ref(e, r, b),
            ExprKind::Unary { op, operand } => {
                let x = self.function_shaped(operand, b)?;
                Ok(match op {
                    UnaryOp::Neg => x.map(Expr::neg),
                    UnaryOp::Plus => x,
                    UnaryOp::Not => x.map(|a| Expr::Not(Box::new(a))),
                })
            }
            ExprKind::Binary { op, lhs, rhs } => {
                let x = self.function_shaped(lhs, b)?;
                let y = self.function_shaped(rhs, b)?;
                binary(*op, x, y).map_err(|m| {
                    Diagnostic::error(codes::INVALID, m)
                        .with_primary(b.loc(e.span), format!("`{}` of these operands", op.text()))
                })
            }
            ExprKind::If {
                branches,
                else_value,
            } => {
                let mut out = self.function_shaped(else_value, b)?;
                for (c, v) in branches.iter().rev() {
                    let c = self.function_expr(c, b)?;
                    let v = self.function_shaped(v, b)?;
                    if v.dims != out.dims {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "the branches of this `if` have different sizes: {} and {}",
                                dims_text(&v.dims),
                                dims_text(&out.dims)
                            ),
                        )
                        .with_primary(b.loc(e.span), "sizes differ"));
                    }
                    out.elems = v
                        .elems
                        .into_iter()
                        .zip(out.elems)
                        .map(|(x, y)| Expr::If(Box::new(c.clone()), Box::new(x), Box::new(y)))
                        .collect();
                }
                Ok(out)
            }
            ExprKind::Array(items) => {
                let mut parts = vec![];
                for i in items {
                    parts.push(self.function_shaped(i, b)?);
                }
                self.stack(parts, b.loc(e.span))
            }
            ExprKind::Matrix(rows) => {
                let mut out = vec![];
                for row in rows {
                    let mut parts = vec![];
                    for x in row {
                        parts.push(self.function_shaped(x, b)?);
                    }
                    if parts.iter().any(|p| !p.is_scalar()) {
                        return Err(
                            b.unsupported(e.span, "matrix literals of arrays (block matrices)")
                        );
                    }
                    out.push(self.stack(parts, b.loc(e.span))?);
                }
                if out.windows(2).any(|w| w[0].dims != w[1].dims) {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "the rows of this matrix have different lengths",
                    )
                    .with_primary(b.loc(e.span), "ragged matrix"));
                }
                self.stack(out, b.loc(e.span))
            }
            ExprKind::Range { start, step, stop } => {
                let mut bound = |me: &mut Self, x: &ast::Expr| -> Result<f64, Diagnostic> {
                    let v = me.function_expr(x, b)?;
                    int_const(&v).ok_or_else(|| {
                        b.unsupported(
                            x.span,
                            "ranges with bounds known only at run time outside `for`",
                        )
                    })
                };
                let a = bound(self, start)?;
                let h = match step {
                    Some(s) => bound(self, s)?,
                    None => 1.0,
                };
                let z = bound(self, stop)?;
                if h == 0.0 {
                    return Err(
                        Diagnostic::error(codes::INVALID, "the step of a range is 0")
                            .with_primary(b.loc(e.span), "here"),
                    );
                }
                let n = ((z - a) / h + 1e-9).floor().max(-1.0) + 1.0;
                if n > 1e6 {
                    return Err(Diagnostic::error(codes::INVALID, "this range is too long")
                        .with_primary(b.loc(e.span), "here"));
                }
                let elems: Vec<Expr> = (0..n as usize)
                    .map(|k| Expr::Const(a + k as f64 * h))
                    .collect();
                Ok(Shaped {
                    dims: vec![elems.len()],
                    elems,
                })
            }
            ExprKind::Call { func, args } => self.function_call(e, func, args, b),
            ExprKind::End => match b.end {
                Some(n) => scalar(Expr::Const(n as f64)),
                None => Err(
                    Diagnostic::error(codes::INVALID, "`end` outside a subscript")
                        .with_primary(b.loc(e.span), "here"),
                ),
            },
            ExprKind::Reduction { .. } => Err(b.unsupported(
                e.span,
                "reductions and array constructors with iterators (`sum(f(i) for i in 1:n)`)",
            )),
        }
    }

    /// A reference in a function body: a local (maybe subscripted) or a constant.
    fn function_ref(
        &mut self,
        e: &ast::Expr,
        r: &ast::ComponentRef,
        b: &mut Body,
    ) -> Result<Shaped, Diagnostic> {
        if let [p] = r.parts.as_slice() {
            if let Some(v) = b.unrolled.get(&p.ident.name).cloned() {
                if !p.subscripts.is_empty() {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!("the loop variable `{}` is not an array", p.ident.name),
                    )
                    .with_primary(b.loc(e.span), "subscripted"));
                }
                return Ok(Shaped::scalar(v));
            }
        }
        if let (Some(name), Some(p)) = (dotted(r), r.parts.last()) {
            if b.records.contains_key(&name) && p.subscripts.is_empty() {
                return Err(b.unsupported(
                    e.span,
                    &format!("whole records (`{name}`) as values, other than as call arguments and in assignments,"),
                ));
            }
            if let Some(local) = b.names.get(&name).cloned() {
                return self.local_value(e, &local, &p.subscripts, b);
            }
        }
        if let [p] = r.parts.as_slice() {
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
            Some(Val::Num(x)) => Ok(Shaped::scalar(Expr::Const(x))),
            Some(v @ Val::Arr(_)) => Ok(Shaped::from_val(&v)),
            None => Err(Diagnostic::error(
                codes::UNKNOWN_VARIABLE,
                format!(
                    "`{}` is neither a variable of function `{}` nor a constant",
                    super::expr::ref_text(r),
                    b.name
                ),
            )
            .with_primary(b.loc(r.span), "unknown in this function")
            .with_hint(
                "a function sees only its inputs, outputs, protected variables and constants",
            )),
        }
    }

    /// The value of the local `local` under the subscripts `subs`.
    fn local_value(
        &mut self,
        e: &ast::Expr,
        local: &Local,
        subs: &[ast::Subscript],
        b: &mut Body,
    ) -> Result<Shaped, Diagnostic> {
        Ok(match self.choose(local, subs, e.span, b)? {
            Choice::Slots(dims, slots) => Shaped {
                dims,
                elems: slots.into_iter().map(Expr::Var).collect(),
            },
            Choice::Dynamic {
                local,
                lin,
                candidates,
            } => {
                // the element whose index equals `lin`, NaN out of range
                let mut x = Expr::Const(f64::NAN);
                for &k in candidates.iter().rev() {
                    let hit = Expr::Binary(
                        BinOp::Eq,
                        Box::new(lin.clone()),
                        Box::new(Expr::Const(k as f64)),
                    );
                    x = Expr::If(
                        Box::new(hit),
                        Box::new(Expr::Var(local.first + k)),
                        Box::new(x),
                    );
                }
                Shaped::scalar(x)
            }
        })
    }

    /// A call in a function body.
    fn function_call(
        &mut self,
        e: &ast::Expr,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        b: &mut Body,
    ) -> Result<Shaped, Diagnostic> {
        let name = super::expr::ref_text(func);
        let loc = b.loc(e.span);
        let arity = |n: usize| super::expr::check_arity(&name, args.len(), n, loc);
        let here = |m: String| Diagnostic::error(codes::INVALID, m).with_primary(loc, "here");
        if let Some(x) = self.array_builtin(&name, args, loc, b)? {
            return Ok(x);
        }
        Ok(match name.as_str() {
            "noEvent" | "Integer" | "homotopy" if !args.is_empty() => {
                self.function_shaped(&args[0].value, b)?
            }
            "smooth" if args.len() == 2 => self.function_shaped(&args[1].value, b)?,
            "der" | "pre" | "edge" | "change" | "sample" | "initial" | "terminal" | "reinit"
            | "delay" | "interpolate1D" | "interpolate2D" => {
                return Err(b.unsupported(func.span, &format!("`{name}` calls")))
            }
            "size" => {
                if args.is_empty() || args.len() > 2 {
                    arity(2)?;
                }
                let x = self.function_shaped(&args[0].value, b)?;
                if args.len() == 1 {
                    let elems: Vec<Expr> = x.dims.iter().map(|&n| Expr::Const(n as f64)).collect();
                    return Ok(Shaped {
                        dims: vec![elems.len()],
                        elems,
                    });
                }
                let k = self.function_size(&args[1].value, b)?;
                match x.dims.get(k.wrapping_sub(1)) {
                    Some(&n) => Shaped::scalar(Expr::Const(n as f64)),
                    None => {
                        return Err(here(format!(
                            "`size(x, {k})` of an array of size {}",
                            dims_text(&x.dims)
                        )))
                    }
                }
            }
            _ => match Builtin::from_name(&name) {
                Some(f) => {
                    super::expr::check_arity(&name, args.len(), f.arity(), loc)?;
                    let mut xs = vec![];
                    for a in args {
                        xs.push(self.function_shaped(&a.value, b)?);
                    }
                    match xs.as_slice() {
                        // element-wise built-in functions of one argument
                        [x] if !x.is_scalar() => xs.remove(0).map(|a| Expr::Call(f, vec![a])),
                        _ => {
                            let mut scalars = vec![];
                            for (x, a) in xs.into_iter().zip(args) {
                                scalars.push(self.scalar_of(x, a.value.span, b)?);
                            }
                            Shaped::scalar(Expr::Call(f, scalars))
                        }
                    }
                }
                None => {
                    let Some(class) = self.user_function(func, b.class) else {
                        return Err(unknown_function(func, b.loc(func.span)));
                    };
                    let lexical = b.class;
                    self.function_value(class, func, args, (loc, lexical), &mut |me, a| {
                        me.function_shaped(a, b)
                    })?
                }
            },
        })
    }
}

impl ArrayOperands for Body {
    fn shaped(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<Shaped, Diagnostic> {
        f.function_shaped(e, self)
    }

    fn size(&mut self, f: &mut Flattener, e: &ast::Expr) -> Result<usize, Diagnostic> {
        f.function_size(e, self)
    }
}
