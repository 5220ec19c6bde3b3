//! Reductions and array constructors with iterators: `sum(e for i in 1:n)`,
//! `product(...)`, `min(...)`, `max(...)` and `{e for i in r, j in s}`.
//!
//! Contract: the iterator ranges are evaluated at compile time (parameters only), the body
//! is expanded once per combination of iterator values (the first iterator varies slowest),
//! and the results are combined into one scalar (`sum` of none is 0, `product` 1; `min`/`max`
//! of none is an error) or stacked into an array whose first dimension runs over the
//! combinations. At most [`MAX_TERMS`] combinations are expanded.

use super::array::Shaped;
use super::eval::{EvalError, Val};
use super::tree::{Flattener, Scope};
use crate::expr::{Builtin, Expr};
use crate::resolve::codes;
use hmcc_lang::ast::{self, ForIterator};
use hmcc_lang::{Diagnostic, Loc};

/// Most combinations of iterator values one reduction expands.
pub const MAX_TERMS: usize = 1_000_000;

type Iters = Vec<(String, f64)>;

/// How the values of a reduction are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Combine {
    Sum,
    Product,
    Min,
    Max,
}

impl Combine {
    /// The reduction named `name`, if there is one.
    pub(super) fn from_name(name: &str) -> Option<Combine> {
        Some(match name {
            "sum" => Combine::Sum,
            "product" => Combine::Product,
            "min" => Combine::Min,
            "max" => Combine::Max,
            _ => return None,
        })
    }

    fn fold(self, xs: Vec<Expr>) -> Option<Expr> {
        let mut it = xs.into_iter();
        let first = match (it.next(), self) {
            (Some(x), _) => x,
            (None, Combine::Sum) => return Some(Expr::Const(0.0)),
            (None, Combine::Product) => return Some(Expr::Const(1.0)),
            (None, _) => return None,
        };
        Some(it.fold(first, |a, b| match self {
            Combine::Sum => Expr::add(a, b),
            Combine::Product => Expr::mul(a, b),
            Combine::Min => Expr::Call(Builtin::Min, vec![a, b]),
            Combine::Max => Expr::Call(Builtin::Max, vec![a, b]),
        }))
    }

    fn fold_num(self, xs: &[f64]) -> Option<f64> {
        match self {
            Combine::Sum => Some(xs.iter().sum()),
            Combine::Product => Some(xs.iter().product()),
            Combine::Min => xs.iter().copied().reduce(f64::min),
            Combine::Max => xs.iter().copied().reduce(f64::max),
        }
    }
}

impl Flattener<'_, '_> {
    /// Every combination of the iterators' values, each as the loop variables in scope.
    fn combinations(
        &mut self,
        iterators: &[ForIterator],
        scope: Scope,
        iters: &[(String, f64)],
        loc: Loc,
    ) -> Result<Vec<Iters>, EvalError> {
        let mut out: Vec<Iters> = vec![iters.to_vec()];
        for it in iterators {
            let mut next = vec![];
            for base in &out {
                let values = match self.eval(&it.range, scope, base)? {
                    Val::Arr(xs) => xs,
                    Val::Num(x) => vec![Val::Num(x)],
                };
                for v in values {
                    let Val::Num(x) = v else {
                        return Err(EvalError::Error(
                            Diagnostic::error(
                                codes::INVALID,
                                format!("the range of `{}` is not a vector", it.name.name),
                            )
                            .with_primary(loc, "reduction"),
                        ));
                    };
                    let mut b = base.clone();
                    b.push((it.name.name.clone(), x));
                    next.push(b);
                    if next.len() > MAX_TERMS {
                        return Err(EvalError::Error(
                            Diagnostic::error(
                                codes::INVALID,
                                format!("a reduction over more than {MAX_TERMS} values"),
                            )
                            .with_primary(loc, "reduction"),
                        ));
                    }
                }
            }
            out = next;
        }
        Ok(out)
    }

    fn combinations_or_report(
        &mut self,
        iterators: &[ForIterator],
        scope: Scope,
        iters: &[(String, f64)],
        loc: Loc,
    ) -> Result<Vec<Iters>, Diagnostic> {
        self.combinations(iterators, scope, iters, loc)
            .map_err(|e| match e {
                EvalError::Error(d) => d,
                EvalError::NotConstant(v) => Diagnostic::error(
                    codes::NOT_CONSTANT,
                    format!("the range of a reduction must be known at compile time, but `{v}` is not a parameter"),
                )
                .with_primary(loc, "reduction"),
            })
    }

    /// The scalar value of `sum(body for ...)` and its kin.
    pub(super) fn reduction_expr(
        &mut self,
        e: &ast::Expr,
        func: Option<&ast::ComponentRef>,
        body: &ast::Expr,
        iterators: &[ForIterator],
        scope: Scope,
        iters: &Iters,
    ) -> Result<Expr, Diagnostic> {
        let loc = self.loc_in(scope, e.span);
        let Some(func) = func else {
            self.array_hit = true;
            return Err(Diagnostic::error(
                codes::INVALID,
                "an array constructor cannot be used here",
            )
            .with_primary(loc, "array"));
        };
        let name = super::expr::ref_text(func);
        let Some(how) = Combine::from_name(&name) else {
            return Err(Diagnostic::error(
                codes::UNSUPPORTED,
                format!("`{name}` with iterators is not supported; the reductions are `sum`, `product`, `min` and `max`"),
            )
            .with_primary(loc, "reduction"));
        };
        let mut terms = vec![];
        for combo in self.combinations_or_report(iterators, scope, iters, loc)? {
            terms.push(self.convert(body, scope, &combo)?);
        }
        how.fold(terms).ok_or_else(|| {
            Diagnostic::error(codes::INVALID, format!("`{name}` over no values"))
                .with_primary(loc, "the ranges are empty")
        })
    }

    /// The array `{body for ...}`.
    pub(super) fn comprehension_shaped(
        &mut self,
        e: &ast::Expr,
        body: &ast::Expr,
        iterators: &[ForIterator],
        scope: Scope,
        iters: &Iters,
    ) -> Result<Shaped, Diagnostic> {
        let loc = self.loc_in(scope, e.span);
        let mut parts = vec![];
        for combo in self.combinations_or_report(iterators, scope, iters, loc)? {
            parts.push(self.shaped(body, scope, &combo)?);
        }
        self.stack(parts, loc)
    }

    /// Compile-time value of a reduction or comprehension.
    pub(super) fn reduction_value(
        &mut self,
        e: &ast::Expr,
        func: Option<&ast::ComponentRef>,
        body: &ast::Expr,
        iterators: &[ForIterator],
        scope: Scope,
        iters: &[(String, f64)],
    ) -> Result<Val, EvalError> {
        let loc = self.loc_in(scope, e.span);
        let mut vals = vec![];
        for combo in self.combinations(iterators, scope, iters, loc)? {
            vals.push(self.eval(body, scope, &combo)?);
        }
        let Some(func) = func else {
            return Ok(Val::Arr(vals));
        };
        let name = super::expr::ref_text(func);
        let how = Combine::from_name(&name).ok_or_else(|| EvalError::NotConstant(name.clone()))?;
        let mut xs = vec![];
        for v in vals {
            match v {
                Val::Num(x) => xs.push(x),
                Val::Arr(_) => return Err(EvalError::NotConstant(format!("{name} of arrays"))),
            }
        }
        how.fold_num(&xs)
            .map(Val::Num)
            .ok_or_else(|| EvalError::NotConstant(format!("{name} over no values")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_follow_the_reduction() {
        let c = Expr::Const;
        assert_eq!(Combine::Sum.fold(vec![]), Some(c(0.0)));
        assert_eq!(Combine::Product.fold(vec![]), Some(c(1.0)));
        assert_eq!(Combine::Min.fold(vec![]), None);
        assert_eq!(
            Combine::Sum.fold(vec![c(1.0), c(2.0)]),
            Some(Expr::add(c(1.0), c(2.0)))
        );
        assert_eq!(Combine::Max.fold_num(&[1.0, 3.0, 2.0]), Some(3.0));
        assert_eq!(Combine::Product.fold_num(&[2.0, 3.0]), Some(6.0));
    }
}
