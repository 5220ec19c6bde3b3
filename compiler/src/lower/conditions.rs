//! Event conditions: relations outside `noEvent` that depend on time-varying continuous
//! values are replaced by held conditions `Expr::Cond(k)`, each with a zero-crossing indicator.

use crate::dae::{Condition, ConditionKind, DaeSystem, VarRole};
use crate::expr::{solve_for, Expr, ExprDisplay};
use crate::flat::WhenStatement;

struct Extractor<'a> {
    roles: Vec<VarRole>,
    names: Vec<String>,
    tables: &'a [crate::expr::Table],
    conds: Vec<Condition>,
}

impl Extractor<'_> {
    fn continuous(&self, e: &Expr) -> (bool, bool) {
        let mut cont = false;
        let mut time = false;
        e.walk(&mut |n| match n {
            Expr::Var(v) => {
                cont |= matches!(
                    self.roles[*v],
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
            Expr::Var(v) => fixed &= self.roles[*v] == VarRole::Parameter,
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
        let f = |v: usize| self.names.get(v).cloned().unwrap_or_default();
        ExprDisplay {
            expr: e,
            names: &f,
            tables: self.tables,
        }
        .to_string()
    }

    fn cond(&mut self, relation: Expr, kind: ConditionKind, indicator: Expr) -> Expr {
        if let Some(k) = self.conds.iter().position(|c| c.relation == relation) {
            return Expr::Cond(k);
        }
        let text = self.text(&relation);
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
            Expr::Binary(op, a, b) => {
                Expr::Binary(op, Box::new(self.rewrite(*a)), Box::new(self.rewrite(*b)))
            }
            Expr::Neg(a) => Expr::Neg(Box::new(self.rewrite(*a))),
            Expr::Not(a) => Expr::Not(Box::new(self.rewrite(*a))),
            Expr::If(c, a, b) => Expr::If(
                Box::new(self.rewrite(*c)),
                Box::new(self.rewrite(*a)),
                Box::new(self.rewrite(*b)),
            ),
            Expr::Call(f, args) => {
                Expr::Call(f, args.into_iter().map(|x| self.rewrite(x)).collect())
            }
            Expr::Smooth(n, a) => Expr::Smooth(n, Box::new(self.rewrite(*a))),
            Expr::Interp1 {
                table,
                column,
                x,
                deriv,
            } => Expr::Interp1 {
                table,
                column,
                x: Box::new(self.rewrite(*x)),
                deriv,
            },
            Expr::Interp2 {
                table,
                u1,
                u2,
                deriv,
            } => Expr::Interp2 {
                table,
                u1: Box::new(self.rewrite(*u1)),
                u2: Box::new(self.rewrite(*u2)),
                deriv,
            },
            other => other,
        }
    }
}

/// Fills `dae.conditions` and rewrites every expression to use them.
pub(crate) fn extract(dae: &mut DaeSystem) {
    let mut x = Extractor {
        roles: dae.variables.iter().map(|v| v.role).collect(),
        names: dae.variables.iter().map(|v| v.name.clone()).collect(),
        tables: &dae.tables,
        conds: vec![],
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
