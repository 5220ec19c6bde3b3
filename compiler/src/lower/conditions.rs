//! Event conditions: relations outside `noEvent` that depend on time-varying continuous
//! values are replaced by held conditions `Expr::Cond(k)`, each with a zero-crossing indicator.
//!
//! The discontinuous built-ins generate events too (as in Modelica, outside `noEvent`): the
//! piecewise-constant part of each is held between events as a value condition
//! ([`Condition::holds_value`]) whose indicator changes sign exactly where the value jumps:
//! `floor(x)`, `ceil(x)`, `integer(x)` and `div(a, b)` (`trunc(a/b)`) hold their value with
//! indicator `sin(π·x)` (zero at every integer, of alternating sign between them);
//! `mod(a, b) = a − floor(a/b)·b` and `rem(a, b) = a − div(a, b)·b` hold only the floor or
//! the quotient, so they stay continuous in `a` and `b` between events; `sign(x)` holds its
//! value with indicator `x`.

use crate::dae::{Condition, ConditionKind, DaeSystem, DaeVariable, VarRole};
use crate::expr::{solve_for, Builtin, Expr, ExprDisplay};
use crate::flat::WhenStatement;
use std::borrow::Cow;

/// The conditions found so far, with the variables and tables the expressions refer to.
struct Extractor<'a> {
    variables: &'a [DaeVariable],
    tables: &'a [crate::expr::Table],
    functions: &'a [crate::function::Function],
    conds: Vec<Condition>,
    /// The conditions by the text of their relation (names are unique, so equal texts mean
    /// equal relations, which is checked anyway), so that finding a repeated relation does
    /// not scan every condition: 100k distinct relations would make that quadratic.
    by_text: rustc_hash::FxHashMap<String, Vec<usize>>,
}

impl Extractor<'_> {
    fn continuous(&self, e: &Expr) -> (bool, bool) {
        let mut cont = false;
        let mut time = false;
        e.walk(&mut |n| match n {
            Expr::Var(v) => {
                cont |= matches!(
                    self.variables[*v].role,
                    VarRole::State | VarRole::Algebraic | VarRole::Observed
                )
            }
            Expr::Der(_) => cont = true,
            Expr::Time => time = true,
            _ => {}
        });
        (cont, time)
    }

    fn fixed_by_parameters(&self, e: &Expr) -> bool {
        let mut fixed = true;
        e.walk(&mut |n| match n {
            Expr::Var(v) => fixed &= self.variables[*v].role == VarRole::Parameter,
            Expr::Pre(_)
            | Expr::Der(_)
            | Expr::Time
            | Expr::Sample(..)
            | Expr::Cond(_)
            | Expr::Initial
            | Expr::Terminal => fixed = false,
            _ => {}
        });
        fixed
    }

    fn text(&self, e: &Expr) -> String {
        let f = |v: usize| Cow::Borrowed(self.variables.get(v).map_or("", |x| x.name.as_str()));
        ExprDisplay {
            expr: e,
            names: &f,
            tables: self.tables,
            functions: self.functions,
        }
        .to_string()
    }

    fn cond(&mut self, relation: Expr, kind: ConditionKind, indicator: Expr) -> Expr {
        let text = self.text(&relation);
        let same = self.by_text.get(&text).and_then(|ks| {
            ks.iter()
                .copied()
                .find(|&k| self.conds[k].relation == relation)
        });
        if let Some(k) = same {
            return Expr::Cond(k);
        }
        self.by_text
            .entry(text.clone())
            .or_default()
            .push(self.conds.len());
        self.conds.push(Condition {
            relation,
            indicator,
            kind,
            text,
        });
        Expr::Cond(self.conds.len() - 1)
    }

    fn rewrite(&mut self, e: Expr) -> Expr {
        match e {
            Expr::NoEvent(_) => e,
            Expr::Sample(a, b) => {
                let rel = Expr::Sample(a.clone(), b.clone());
                self.cond(
                    rel,
                    ConditionKind::Sample {
                        start: *a,
                        interval: *b,
                    },
                    Expr::Time,
                )
            }
            Expr::Binary(op, a, b) if op.is_relation() => {
                let rel = Expr::Binary(op, a.clone(), b.clone());
                let (cont, time) = self.continuous(&rel);
                if !cont && !time {
                    return rel;
                }
                let indicator = crate::expr::simplify(Expr::sub(*a, *b));
                let kind = if !cont {
                    // a time event only if its instant is fixed by parameters (an instant that
                    // moves with a discrete variable is found as a root instead)
                    match solve_for(&indicator, &Expr::Time) {
                        Some(t) if self.fixed_by_parameters(&t) => ConditionKind::Time(t),
                        _ => ConditionKind::State,
                    }
                } else {
                    ConditionKind::State
                };
                self.cond(rel, kind, indicator)
            }
            Expr::Binary(op, mut a, mut b) => {
                self.rewrite_boxed(&mut a);
                self.rewrite_boxed(&mut b);
                Expr::Binary(op, a, b)
            }
            Expr::Neg(mut a) => {
                self.rewrite_boxed(&mut a);
                Expr::Neg(a)
            }
            Expr::Not(mut a) => {
                self.rewrite_boxed(&mut a);
                Expr::Not(a)
            }
            Expr::If(mut c, mut a, mut b) => {
                self.rewrite_boxed(&mut c);
                self.rewrite_boxed(&mut a);
                self.rewrite_boxed(&mut b);
                Expr::If(c, a, b)
            }
            Expr::Call(f, args) if f.is_discontinuous() => {
                let args: Vec<Expr> = args.into_iter().map(|x| self.rewrite(x)).collect();
                self.discontinuous(f, args)
            }
            Expr::Call(f, args) => {
                Expr::Call(f, args.into_iter().map(|x| self.rewrite(x)).collect())
            }
            Expr::Smooth(n, mut a) => {
                self.rewrite_boxed(&mut a);
                Expr::Smooth(n, a)
            }
            Expr::Interp1 {
                table,
                column,
                mut x,
                deriv,
            } => {
                self.rewrite_boxed(&mut x);
                Expr::Interp1 {
                    table,
                    column,
                    x,
                    deriv,
                }
            }
            Expr::Interp2 {
                table,
                mut u1,
                mut u2,
                deriv,
            } => {
                self.rewrite_boxed(&mut u1);
                self.rewrite_boxed(&mut u2);
                Expr::Interp2 {
                    table,
                    u1,
                    u2,
                    deriv,
                }
            }
            other => other,
        }
    }

    /// A call of a discontinuous built-in on rewritten arguments, its piecewise-constant part
    /// held between events (see the module documentation); unchanged when the arguments do
    /// not vary with time.
    fn discontinuous(&mut self, f: Builtin, args: Vec<Expr>) -> Expr {
        let call = Expr::Call(f, args);
        let (cont, time) = self.continuous(&call);
        let Expr::Call(f, args) = call else {
            unreachable!("built just above")
        };
        if (!cont && !time) || args.is_empty() {
            return Expr::Call(f, args);
        }
        let sin_pi = |x: Expr| {
            crate::expr::simplify(Expr::Call(
                Builtin::Sin,
                vec![Expr::mul(Expr::Const(std::f64::consts::PI), x)],
            ))
        };
        let quotient = |args: &[Expr]| match args {
            [a, b] => Some(Expr::div(a.clone(), b.clone())),
            _ => None,
        };
        match f {
            Builtin::Sign => {
                let x = args[0].clone();
                self.cond(Expr::Call(f, args), ConditionKind::State, x)
            }
            Builtin::Floor | Builtin::Ceil | Builtin::Integer => {
                let ind = sin_pi(args[0].clone());
                self.cond(Expr::Call(f, args), ConditionKind::State, ind)
            }
            Builtin::Div => match quotient(&args) {
                Some(q) => self.cond(Expr::Call(f, args), ConditionKind::State, sin_pi(q)),
                None => Expr::Call(f, args),
            },
            Builtin::Mod | Builtin::Rem => match (quotient(&args), &args[..]) {
                (Some(q), [a, b]) => {
                    let (a, b) = (a.clone(), b.clone());
                    let held = if f == Builtin::Mod {
                        Expr::Call(Builtin::Floor, vec![q.clone()])
                    } else {
                        Expr::Call(Builtin::Div, args)
                    };
                    let k = self.cond(held, ConditionKind::State, sin_pi(q));
                    Expr::sub(a, Expr::mul(k, b))
                }
                _ => Expr::Call(f, args),
            },
            _ => Expr::Call(f, args),
        }
    }

    /// [`Extractor::rewrite`] of a boxed operand, reusing its box.
    fn rewrite_boxed(&mut self, e: &mut Box<Expr>) {
        let x = std::mem::replace(&mut **e, Expr::Const(0.0));
        **e = self.rewrite(x);
    }
}

/// Fills `dae.conditions` and rewrites every expression to use them.
pub(crate) fn extract(dae: &mut DaeSystem) {
    let mut x = Extractor {
        variables: &dae.variables,
        tables: &dae.tables,
        functions: &dae.functions.base,
        conds: vec![],
        by_text: Default::default(),
    };
    let take = |e: &mut Expr| std::mem::replace(e, Expr::Const(0.0));
    for r in &mut dae.residuals {
        r.expr = x.rewrite(take(&mut r.expr));
    }
    for a in &mut dae.assignments {
        a.expr = x.rewrite(take(&mut a.expr));
    }
    for a in &mut dae.discrete_equations {
        a.expr = x.rewrite(take(&mut a.expr));
    }
    for w in &mut dae.when_clauses {
        for b in &mut w.branches {
            b.condition = x.rewrite(take(&mut b.condition));
            for s in &mut b.statements {
                if let WhenStatement::Assign { value, .. } | WhenStatement::Reinit { value, .. } = s
                {
                    *value = x.rewrite(take(value));
                }
            }
        }
    }
    let conds = x.conds;
    dae.conditions = conds;
}
