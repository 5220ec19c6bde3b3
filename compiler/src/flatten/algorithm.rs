//! `algorithm` sections of models, turned into equations at compile time.
//!
//! Contract: an algorithm section is one block that defines the variables it assigns. Its
//! statements are run symbolically, in order: each variable holds an expression of the
//! values read so far, `if` statements merge the values of their branches into
//! `if`-expressions, `for` loops (with ranges known at compile time) are unrolled. At the end
//! each variable assigned outside `when` gets one equation `v = value` (origin
//! `algorithm of PATH`), so structural analysis sees one equation per assigned variable,
//! depending on what the algorithm reads. A read of an assigned variable before its first
//! assignment is its start value (0 without one), as in Modelica. A `when` statement becomes
//! a when-clause whose assignments make their variables discrete; inside it a read of such a
//! variable before its assignment in the branch is `pre(v)`, elsewhere its current value. `assert` outside `when` is checked like an `assert`
//! equation; `reinit`, `assert` and `terminate` inside `when` act at the event. `while`,
//! `break`, `return`, array assignments and calls of functions as statements give E0212;
//! so does an expansion larger than [`MAX_NODES`] (move such code into a function).

use super::array::Shaped;
use super::eval::{EvalError, Val};
use super::expr::ref_text;
use super::tree::{Flattener, FxIndexMap, Scope};
use crate::expr::Expr;
use crate::flat::{EquationOrigin, FlatEquation, VarKind, WhenBranch, WhenClause, WhenStatement};
use crate::resolve::codes;
use hmcc_lang::ast::{self, ExprKind, StatementKind};
use hmcc_lang::{Diagnostic, Loc};
use rustc_hash::FxHashSet as HashSet;

type Iters = Vec<(String, f64)>;

/// The most expression nodes the values of one algorithm section may have.
const MAX_NODES: usize = 200_000;

/// The value of each variable assigned so far, in order of first assignment, with the place
/// of that assignment. A variable that was not assigned stands for itself (`Var(v)`), which
/// the end of the section replaces by its start value or `pre(v)`.
#[derive(Debug, Clone, Default)]
struct Values {
    map: FxIndexMap<usize, (Expr, Loc)>,
    /// Every assignment in order (a branch's assignments are those after its start).
    log: Vec<usize>,
}

impl Values {
    /// `e` with the current values of the assigned variables in place of the variables.
    fn current(&self, e: Expr) -> Expr {
        if self.map.is_empty() {
            return e;
        }
        e.map(&mut |x| match x {
            Expr::Var(v) => match self.map.get(&v) {
                Some((value, _)) => value.clone(),
                None => Expr::Var(v),
            },
            other => other,
        })
    }

    /// The value of `v` now (`Var(v)` when not assigned).
    fn get(&self, v: usize) -> Expr {
        self.map.get(&v).map_or(Expr::Var(v), |(x, _)| x.clone())
    }

    /// Sets the value of `v`, keeping the place of its first assignment.
    fn assign(&mut self, v: usize, e: Expr, loc: Loc) {
        let at = self.map.get(&v).map_or(loc, |(_, l)| *l);
        self.map.insert(v, (e, at));
        self.log.push(v);
    }

    /// Merges the branches of an `if` statement run from `self`: each variable assigned in
    /// one of them gets the value of the first branch whose condition holds, else that of
    /// `other` (the `else` branch, or the value before).
    fn merge(&mut self, conds: &[Expr], results: &[Values], other: &Values) {
        let from = self.log.len();
        let mut assigned: Vec<(usize, Loc)> = vec![];
        for r in results.iter().chain(std::iter::once(other)) {
            for v in &r.log[from..] {
                if !assigned.iter().any(|(w, _)| w == v) {
                    assigned.push((*v, r.map[v].1));
                }
            }
        }
        for (v, at) in assigned {
            let mut acc = other.get(v);
            for (c, r) in conds.iter().zip(results).rev() {
                acc = Expr::If(Box::new(c.clone()), Box::new(r.get(v)), Box::new(acc));
            }
            self.assign(v, acc, at);
        }
    }
}

/// What one algorithm section produces besides the values.
#[derive(Default)]
struct Produced {
    when_clauses: Vec<WhenClause>,
    /// Variables assigned inside `when` statements.
    discrete: HashSet<usize>,
    assertions: Vec<crate::flat::Assertion>,
}

impl Flattener<'_, '_> {
    /// Flattens the algorithm section `sec` written in `scope` (the component at `path`).
    pub(super) fn flatten_algorithm(
        &mut self,
        sec: &ast::AlgorithmSection,
        scope: Scope,
        path: &str,
    ) {
        let mut values = Values::default();
        let mut out = Produced::default();
        let mut iters = vec![];
        let loc = self.loc_in(scope, sec.span);
        if let Err(d) = self.alg_statements(
            &sec.statements,
            scope,
            &mut iters,
            &mut values,
            &mut out,
            sec.initial,
        ) {
            self.error(d);
            return;
        }
        if let Some((&v, (_, at))) = values.map.iter().find(|(v, _)| out.discrete.contains(v)) {
            let name = self.model.var(v).name.clone();
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "`{name}` is assigned both inside and outside `when` in this algorithm"
                    ),
                )
                .with_primary(*at, "assigned outside `when`")
                .with_hint("assign a discrete variable only inside `when` statements"),
            );
            return;
        }
        // reads before the first assignment: the start value
        let continuous: HashSet<usize> = values.map.keys().copied().collect();
        let start = |me: &Self, v: usize| me.model.var(v).start.clone().unwrap_or(Expr::Const(0.0));
        let initial = |me: &Self, e: Expr| -> Expr {
            e.map(&mut |x| match x {
                Expr::Var(v) if continuous.contains(&v) => start(me, v),
                other => other,
            })
        };
        let mut size = 0;
        let mut equations = vec![];
        for (v, (value, at)) in std::mem::take(&mut values.map) {
            let rhs = initial(self, value);
            rhs.walk(&mut |_| size += 1);
            equations.push(FlatEquation {
                lhs: Expr::Var(v),
                rhs,
                origin: EquationOrigin::Algorithm(path.to_string()),
                loc: at,
            });
        }
        let mut clauses = std::mem::take(&mut out.when_clauses);
        for c in &mut clauses {
            for b in &mut c.branches {
                b.condition = initial(self, std::mem::replace(&mut b.condition, Expr::Const(0.0)));
                for s in &mut b.statements {
                    match s {
                        WhenStatement::Assign { value, .. }
                        | WhenStatement::Reinit { value, .. } => {
                            *value = initial(self, std::mem::replace(value, Expr::Const(0.0)));
                            value.walk(&mut |_| size += 1);
                        }
                        WhenStatement::Assert(a) => {
                            a.condition = initial(
                                self,
                                std::mem::replace(&mut a.condition, Expr::Const(0.0)),
                            );
                        }
                        WhenStatement::Terminate { .. } => {}
                    }
                }
            }
        }
        if size > MAX_NODES {
            self.error(
                Diagnostic::error(
                    codes::UNSUPPORTED,
                    format!("this algorithm section expands to more than {MAX_NODES} expression nodes"),
                )
                .with_primary(loc, "algorithm section")
                .with_hint("move the statements into a `function` (evaluated, not expanded) and call it from an equation"),
            );
            return;
        }
        for mut a in std::mem::take(&mut out.assertions) {
            a.condition = initial(self, a.condition);
            self.model.assertions.push(a);
        }
        for v in &out.discrete {
            self.assigned_in_when.insert(*v);
        }
        if sec.initial {
            self.model.initial_equations.extend(equations);
        } else {
            self.model.equations.extend(equations);
        }
        self.model.when_clauses.extend(clauses);
    }

    /// Runs `list` on `values`.
    fn alg_statements(
        &mut self,
        list: &[ast::Statement],
        scope: Scope,
        iters: &mut Iters,
        values: &mut Values,
        out: &mut Produced,
        initial: bool,
    ) -> Result<(), Diagnostic> {
        for s in list {
            self.alg_statement(s, scope, iters, values, out, initial)?;
        }
        Ok(())
    }

    fn alg_statement(
        &mut self,
        s: &ast::Statement,
        scope: Scope,
        iters: &mut Iters,
        values: &mut Values,
        out: &mut Produced,
        initial: bool,
    ) -> Result<(), Diagnostic> {
        let loc = self.loc_in(scope, s.span);
        match &s.kind {
            StatementKind::Assign { target, value } => {
                let v = self.alg_target(target, scope, iters)?;
                let e = self.alg_expr(value, scope, iters)?;
                let e = values.current(e);
                values.assign(v, e, loc);
            }
            StatementKind::TupleAssign { targets, value } => {
                let results = self.function_outputs(
                    value,
                    targets.len(),
                    loc,
                    scope.lexical,
                    &mut |me, a| me.alg_expr(a, scope, iters).map(Shaped::scalar),
                )?;
                let mut scalars = vec![];
                for (r, _) in results {
                    if !r.is_scalar() {
                        return Err(Diagnostic::error(
                            codes::UNSUPPORTED,
                            "array and record outputs of `(a, b) := f(x)` in a model's algorithm are not supported",
                        )
                        .with_primary(loc, "array output")
                        .with_hint("call the function in an equation: `(a, b) = f(x)`"));
                    }
                    scalars.extend(r.elems);
                }
                let results: Vec<Expr> = scalars.into_iter().map(|e| values.current(e)).collect();
                for (t, e) in targets.iter().zip(results) {
                    if let Some(t) = t {
                        let v = self.alg_target(t, scope, iters)?;
                        values.assign(v, e, loc);
                    }
                }
            }
            StatementKind::If {
                branches,
                else_branch,
            } => {
                let mut conds = vec![];
                let mut results = vec![];
                for (c, body) in branches {
                    let c = values.current(self.alg_expr(c, scope, iters)?);
                    let mut inner = values.clone();
                    self.alg_statements(body, scope, iters, &mut inner, out, initial)?;
                    conds.push(c);
                    results.push(inner);
                }
                let mut other = values.clone();
                self.alg_statements(else_branch, scope, iters, &mut other, out, initial)?;
                values.merge(&conds, &results, &other);
            }
            StatementKind::For { iterators, body } => {
                self.alg_for(iterators, 0, body, scope, iters, values, out, initial)?;
            }
            StatementKind::When { branches } => {
                if initial {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        "`when` is not allowed in an initial algorithm section",
                    )
                    .with_primary(loc, "here"));
                }
                let mut clause = WhenClause {
                    branches: vec![],
                    loc,
                };
                for (c, body) in branches {
                    let mut conditions = vec![];
                    for c in super::expr::when_conditions(c) {
                        conditions.push(values.current(self.alg_expr(c, scope, iters)?));
                    }
                    let mut local = Values::default();
                    let mut statements = vec![];
                    for st in body {
                        self.when_body_statement(st, scope, iters, &mut local, &mut statements)?;
                    }
                    let assigned: HashSet<usize> = local.map.keys().copied().collect();
                    for (v, (value, at)) in local.map {
                        out.discrete.insert(v);
                        statements.push(WhenStatement::Assign {
                            var: v,
                            value,
                            loc: at,
                        });
                    }
                    // a read before the assignment in the branch is the value before the
                    // event; the values of the section so far stand for their variables
                    let at_event = |e: Expr| {
                        values.current(e.map(&mut |x| match x {
                            Expr::Var(v) if assigned.contains(&v) => Expr::Pre(v),
                            other => other,
                        }))
                    };
                    for st in &mut statements {
                        match st {
                            WhenStatement::Assign { value, .. }
                            | WhenStatement::Reinit { value, .. } => {
                                *value = at_event(std::mem::replace(value, Expr::Const(0.0)));
                            }
                            WhenStatement::Assert(a) => {
                                a.condition =
                                    at_event(std::mem::replace(&mut a.condition, Expr::Const(0.0)));
                            }
                            WhenStatement::Terminate { .. } => {}
                        }
                    }
                    for condition in conditions {
                        clause.branches.push(WhenBranch {
                            condition,
                            statements: statements.clone(),
                        });
                    }
                }
                out.when_clauses.push(clause);
            }
            StatementKind::Call { name, args } if ref_text(name) == "assert" => {
                if let Some(mut a) = self.assertion(args, scope, iters, loc) {
                    a.condition = values.current(a.condition);
                    out.assertions.push(a);
                }
            }
            StatementKind::Call { name, .. } => {
                return Err(unsupported(
                    loc,
                    &format!("the call statement `{}(...)`", ref_text(name)),
                    "only `assert` may be called as a statement outside `when`; call functions in assignments",
                ))
            }
            StatementKind::While { .. } => {
                return Err(unsupported(
                    loc,
                    "`while` loops",
                    "the number of iterations must be known at compile time: use a `for` loop, or move the loop into a `function`",
                ))
            }
            StatementKind::Break | StatementKind::Return => {
                return Err(unsupported(
                    loc,
                    "`break` and `return`",
                    "use `if` statements, or move the statements into a `function`",
                ))
            }
        }
        Ok(())
    }

    /// A statement inside a `when` statement: assignments (into `values`, the discrete
    /// values of the branch), `if`, `for`, `reinit`, `assert` and `terminate` (into `out`).
    fn when_body_statement(
        &mut self,
        s: &ast::Statement,
        scope: Scope,
        iters: &mut Iters,
        values: &mut Values,
        out: &mut Vec<WhenStatement>,
    ) -> Result<(), Diagnostic> {
        let loc = self.loc_in(scope, s.span);
        match &s.kind {
            StatementKind::Assign { target, value } => {
                let v = self.alg_target(target, scope, iters)?;
                let e = values.current(self.alg_expr(value, scope, iters)?);
                values.assign(v, e, loc);
            }
            StatementKind::If {
                branches,
                else_branch,
            } => {
                let mut conds = vec![];
                let mut results = vec![];
                for (c, body) in branches {
                    conds.push(values.current(self.alg_expr(c, scope, iters)?));
                    let mut inner = values.clone();
                    for st in body {
                        self.when_body_statement(st, scope, iters, &mut inner, out)?;
                    }
                    results.push(inner);
                }
                let mut other = values.clone();
                for st in else_branch {
                    self.when_body_statement(st, scope, iters, &mut other, out)?;
                }
                values.merge(&conds, &results, &other);
            }
            StatementKind::For { iterators, body } => {
                let it = &iterators[0];
                for x in self.alg_range(it, scope, iters)? {
                    iters.push((it.name.name.clone(), x));
                    let inner = if iterators.len() > 1 {
                        vec![ast::Statement {
                            kind: StatementKind::For {
                                iterators: iterators[1..].to_vec(),
                                body: body.clone(),
                            },
                            description: None,
                            span: s.span,
                        }]
                    } else {
                        body.clone()
                    };
                    for st in &inner {
                        let r = self.when_body_statement(st, scope, iters, values, out);
                        if r.is_err() {
                            iters.pop();
                            return r;
                        }
                    }
                    iters.pop();
                }
            }
            StatementKind::Call { name, args } => match ref_text(name).as_str() {
                "reinit" if args.len() == 2 => {
                    let var = self.alg_expr(&args[0].value, scope, iters)?;
                    let value = values.current(self.alg_expr(&args[1].value, scope, iters)?);
                    let Expr::Var(var) = var else {
                        return Err(super::expr::reinit_target_error(loc));
                    };
                    out.push(WhenStatement::Reinit { var, value, loc });
                }
                "terminate" => out.push(WhenStatement::Terminate {
                    message: super::expr::terminate_message(args),
                    loc,
                }),
                "assert" => {
                    if let Some(mut a) = self.assertion(args, scope, iters, loc) {
                        a.condition = values.current(a.condition);
                        out.push(WhenStatement::Assert(a));
                    }
                }
                other => {
                    return Err(unsupported(
                        loc,
                        &format!("the call statement `{other}(...)` inside `when`"),
                        "inside `when` only `reinit`, `assert` and `terminate` may be called as statements",
                    ))
                }
            },
            StatementKind::When { .. } => {
                return Err(Diagnostic::error(codes::INVALID, "`when` statements cannot be nested")
                    .with_primary(loc, "nested `when`")
                    .with_hint("use `elsewhen`, or `if` inside the `when`"))
            }
            StatementKind::TupleAssign { .. } => {
                return Err(unsupported(
                    loc,
                    "`(a, b) := f(x)` inside `when`",
                    "assign the outputs to continuous variables outside the `when` and copy them",
                ))
            }
            StatementKind::While { .. } | StatementKind::Break | StatementKind::Return => {
                return Err(unsupported(
                    loc,
                    "`while`, `break` and `return`",
                    "use `for` and `if`, or move the statements into a `function`",
                ))
            }
        }
        Ok(())
    }

    /// Unrolls a `for` statement over its `k`-th and later iterators.
    #[allow(clippy::too_many_arguments)]
    fn alg_for(
        &mut self,
        its: &[ast::ForIterator],
        k: usize,
        body: &[ast::Statement],
        scope: Scope,
        iters: &mut Iters,
        values: &mut Values,
        out: &mut Produced,
        initial: bool,
    ) -> Result<(), Diagnostic> {
        if k == its.len() {
            return self.alg_statements(body, scope, iters, values, out, initial);
        }
        for x in self.alg_range(&its[k], scope, iters)? {
            iters.push((its[k].name.name.clone(), x));
            let r = self.alg_for(its, k + 1, body, scope, iters, values, out, initial);
            iters.pop();
            r?;
        }
        Ok(())
    }

    /// The values of a `for` iterator, which must be known at compile time.
    fn alg_range(
        &mut self,
        it: &ast::ForIterator,
        scope: Scope,
        iters: &Iters,
    ) -> Result<Vec<f64>, Diagnostic> {
        match self.eval(&it.range, scope, iters) {
            Ok(Val::Arr(items)) => Ok(items
                .into_iter()
                .filter_map(|v| if let Val::Num(x) = v { Some(x) } else { None })
                .collect()),
            Ok(Val::Num(x)) => Ok(vec![x]),
            Err(EvalError::Error(d)) => Err(d),
            Err(EvalError::NotConstant(v)) => Err(Diagnostic::error(
                codes::NOT_CONSTANT,
                format!("a `for` range must be known at compile time (depends on `{v}`)"),
            )
            .with_primary(self.loc_in(scope, it.range.span), "range")),
        }
    }

    /// A scalar expression of an algorithm.
    fn alg_expr(&mut self, e: &ast::Expr, scope: Scope, iters: &Iters) -> Result<Expr, Diagnostic> {
        self.array_hit = false;
        self.convert(e, scope, iters).map_err(|d| {
            if self.array_hit {
                unsupported(
                    self.loc_in(scope, e.span),
                    "array values",
                    "assign the elements one by one in a `for` loop",
                )
            } else {
                d
            }
        })
    }

    /// The variable an assignment writes: a scalar that is not a parameter or constant.
    fn alg_target(
        &mut self,
        r: &ast::ComponentRef,
        scope: Scope,
        iters: &Iters,
    ) -> Result<usize, Diagnostic> {
        let e = ast::Expr {
            kind: ExprKind::Ref(r.clone()),
            span: r.span,
        };
        let at = self.loc_in(scope, r.span);
        match self.alg_expr(&e, scope, iters)? {
            Expr::Var(v) => {
                let var = self.model.var(v);
                if matches!(var.kind, VarKind::Parameter | VarKind::Constant) {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!("`{}` is a parameter and cannot be assigned", var.name),
                    )
                    .with_primary(at, "assigned here")
                    .with_secondary(var.loc, "declared here")
                    .with_hint("assign variables only; parameters get their values from bindings and modifiers"));
                }
                Ok(v)
            }
            _ => Err(Diagnostic::error(
                codes::INVALID,
                format!("`{}` is not a variable that can be assigned", ref_text(r)),
            )
            .with_primary(at, "not a variable")),
        }
    }
}

/// The error for a statement that algorithm sections of models do not support.
fn unsupported(loc: Loc, what: &str, hint: &str) -> Diagnostic {
    Diagnostic::error(
        codes::UNSUPPORTED,
        format!("{what} are not supported in algorithm sections of models"),
    )
    .with_primary(loc, "here")
    .with_hint(hint)
}
