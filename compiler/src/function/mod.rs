//! User-defined functions: the algorithm IR, its interpreter and its derivatives.
//!
//! Contract: a [`Function`] is a flat list of scalar slots (inputs first, then outputs, then
//! protected and hidden locals) and a statement tree over them; its expressions are ordinary
//! [`Expr`]s in which `Var(k)` is slot `k`. Models refer to a function by a [`FuncRef`]
//! inside `Expr::Fn`: the function's index in the model's [`Functions`], the order of the
//! derivative (0 for the function itself) and which output is meant. The derivative of order
//! `k + 1` is the forward-mode derivative of the order-`k` function (`derive.rs`): its inputs
//! are the inputs of order `k` followed by one derivative per input, its outputs the
//! derivatives of the outputs. A `derivative` annotation replaces the first derivative by a
//! call of the named function (Modelica's convention: the inputs, then the derivatives of the
//! Real inputs). Derivative functions are generated on demand ([`Functions::ensure`]) and kept
//! in the table, so that evaluating never generates anything. Calls are evaluated by the
//! interpreter (`eval.rs`); they are never inlined.

mod derive;
mod eval;

use std::collections::BTreeMap;

use crate::expr::Expr;
use crate::flat::ScalarType;
use hmcc_lang::Loc;

pub use eval::{eval_expr, MAX_CALL_DEPTH, MAX_LOOP_ITERATIONS};

/// A function of the model's table (`id`), its derivative of order `order`, output `output`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct FuncRef {
    /// Index into [`Functions::base`].
    pub id: u32,
    /// 0: the function itself; k: its k-th derivative function.
    pub order: u8,
    /// Which output (0-based).
    pub output: u16,
}

impl FuncRef {
    /// The same output of the next derivative function, if the order can grow.
    pub fn derivative(self) -> Option<FuncRef> {
        Some(FuncRef {
            order: self.order.checked_add(1)?,
            ..self
        })
    }
}

/// One local of a function.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Slot {
    /// Name as written (`$`-names for hidden locals of loops and derivatives).
    pub name: String,
    /// Scalar type.
    pub ty: ScalarType,
}

/// A statement of a function body.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Stmt {
    /// `slot := expr`
    Assign(usize, Expr),
    /// `(a, b) := f(args)`: the outputs of one call into the slots (`None`: dropped). The
    /// `output` field of `func` is ignored.
    Call {
        /// One target per output of `func`, in order.
        targets: Vec<Option<usize>>,
        /// The called function.
        func: FuncRef,
        /// All its inputs.
        args: Vec<Expr>,
    },
    /// `if c1 then ... elseif c2 then ... else ... end if`
    If(Vec<(Expr, Vec<Stmt>)>, Vec<Stmt>),
    /// `for var in start:step:stop loop ... end for` (the range is evaluated once).
    For {
        /// The loop variable's slot.
        var: usize,
        /// First value.
        start: Expr,
        /// Increment (not zero).
        step: Expr,
        /// Last value (inclusive).
        stop: Expr,
        /// Body.
        body: Vec<Stmt>,
    },
    /// `while c loop ... end while`
    While(Expr, Vec<Stmt>),
    /// `break`: leaves the innermost loop.
    Break,
    /// `return`: leaves the function.
    Return,
    /// `assert(condition, "message")`: when the condition is false the call fails (every
    /// output NaN) and [`Functions::failed_assertion`] reports the message.
    Assert {
        /// Must hold.
        condition: Expr,
        /// Why it failed.
        message: String,
        /// The statement.
        loc: Loc,
    },
}

/// A function definition.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Function {
    /// Full class name (`Drag.force`), with `'` per derivative order.
    pub name: String,
    /// All locals: inputs are `0..n_inputs`.
    pub slots: Vec<Slot>,
    /// Number of inputs.
    pub n_inputs: usize,
    /// Slots of the outputs, in declaration order.
    pub outputs: Vec<usize>,
    /// The algorithm (output and protected bindings first).
    pub body: Vec<Stmt>,
    /// The function named by `annotation(derivative = ...)`, as an index into the table.
    pub derivative: Option<u32>,
    /// The declaration.
    pub loc: Loc,
}

/// The functions of a model, with the derivative functions generated so far.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Functions {
    /// The functions declared in the source, indexed by [`FuncRef::id`].
    pub base: Vec<Function>,
    /// Generated derivative functions by (id, order ≥ 1).
    pub derived: BTreeMap<(u32, u8), Function>,
}

impl Functions {
    /// The function `r` refers to (its output is not looked at), if it exists.
    pub fn get(&self, r: FuncRef) -> Option<&Function> {
        if r.order == 0 {
            self.base.get(r.id as usize)
        } else {
            self.derived.get(&(r.id, r.order))
        }
    }

    /// True when the model calls no function.
    pub fn is_empty(&self) -> bool {
        self.base.is_empty()
    }

    /// Generates the derivative functions `r` needs (its order and every function its body
    /// calls, transitively). An error names the function and the construct that cannot be
    /// differentiated.
    pub fn ensure(&mut self, r: FuncRef) -> Result<(), (u32, String)> {
        let mut todo = vec![(r.id, r.order)];
        while let Some((id, order)) = todo.pop() {
            if id as usize >= self.base.len() {
                return Err((r.id, format!("no function number {id}")));
            }
            if order == 0 || self.derived.contains_key(&(id, order)) {
                continue;
            }
            let lower = FuncRef {
                id,
                order: order - 1,
                output: 0,
            };
            let Some(f) = self.get(lower) else {
                todo.push((id, order));
                todo.push((id, order - 1));
                continue;
            };
            let d = derive::derivative(f, lower, self).map_err(|why| (id, why))?;
            let mut calls = vec![];
            d.each_call(&mut |r| calls.push((r.id, r.order)));
            self.derived.insert((id, order), d);
            todo.extend(calls);
        }
        Ok(())
    }

    /// Generates, for every function reference in `exprs` and every function already in
    /// the table, the function itself and its next derivative (the runtime differentiates
    /// the model's expressions once more for its Jacobians).
    pub fn close<'e>(
        &mut self,
        exprs: impl Iterator<Item = &'e Expr>,
    ) -> Result<(), (u32, String)> {
        let mut refs = vec![];
        for e in exprs {
            e.walk(&mut |n| {
                if let Expr::Fn(r, _) = n {
                    refs.push(*r);
                }
            });
        }
        refs.sort();
        refs.dedup();
        for r in refs {
            self.ensure(r)?;
            if let Some(d) = r.derivative() {
                self.ensure(d)?;
            }
        }
        Ok(())
    }
}

impl Function {
    /// Calls `f` on the reference of every call in the body.
    pub fn each_call(&self, f: &mut impl FnMut(FuncRef)) {
        fn stmts(body: &[Stmt], f: &mut dyn FnMut(FuncRef)) {
            let expr = |e: &Expr, f: &mut dyn FnMut(FuncRef)| {
                e.walk(&mut |n| {
                    if let Expr::Fn(r, _) = n {
                        f(*r)
                    }
                })
            };
            for s in body {
                match s {
                    Stmt::Assign(_, e) | Stmt::While(e, _) => expr(e, f),
                    Stmt::Call { func, args, .. } => {
                        f(*func);
                        args.iter().for_each(|a| expr(a, f));
                    }
                    Stmt::If(branches, _) => branches.iter().for_each(|(c, _)| expr(c, f)),
                    Stmt::For {
                        start, step, stop, ..
                    } => {
                        expr(start, f);
                        expr(step, f);
                        expr(stop, f);
                    }
                    Stmt::Assert { condition, .. } => expr(condition, f),
                    Stmt::Break | Stmt::Return => {}
                }
                match s {
                    Stmt::If(branches, other) => {
                        branches.iter().for_each(|(_, b)| stmts(b, f));
                        stmts(other, f);
                    }
                    Stmt::For { body, .. } | Stmt::While(_, body) => stmts(body, f),
                    _ => {}
                }
            }
        }
        stmts(&self.body, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::BinOp;

    fn slot(name: &str, ty: ScalarType) -> Slot {
        Slot {
            name: name.into(),
            ty,
        }
    }

    /// `pow_n(x, n)`: y := 1; for k in 1:n loop y := y*x; end for.
    fn pow_n() -> Function {
        Function {
            name: "pow_n".into(),
            slots: vec![
                slot("x", ScalarType::Real),
                slot("n", ScalarType::Integer),
                slot("y", ScalarType::Real),
                slot("k", ScalarType::Integer),
            ],
            n_inputs: 2,
            outputs: vec![2],
            body: vec![
                Stmt::Assign(2, Expr::Const(1.0)),
                Stmt::For {
                    var: 3,
                    start: Expr::Const(1.0),
                    step: Expr::Const(1.0),
                    stop: Expr::Var(1),
                    body: vec![Stmt::Assign(2, Expr::mul(Expr::Var(2), Expr::Var(0)))],
                },
            ],
            derivative: None,
            loc: here(),
        }
    }

    fn here() -> Loc {
        Loc::new(hmcc_lang::SourceId(0), hmcc_lang::Span::new(0, 0))
    }

    fn r(id: u32, order: u8) -> FuncRef {
        FuncRef {
            id,
            order,
            output: 0,
        }
    }

    #[test]
    fn derivatives_of_a_loop_match_the_closed_form() {
        let mut fs = Functions {
            base: vec![pow_n()],
            ..Default::default()
        };
        assert!((fs.call(r(0, 0), &[1.3, 4.0]) - 1.3f64.powi(4)).abs() < 1e-14);
        fs.ensure(r(0, 2)).unwrap();
        // first derivative along dx = 1: 4 x^3; the Integer input's direction is ignored
        let d1 = fs.call(r(0, 1), &[1.3, 4.0, 1.0, 7.0]);
        assert!((d1 - 4.0 * 1.3f64.powi(3)).abs() < 1e-12, "{d1}");
        // second derivative: inputs (x, n, dx, dn) and their directions; x'' = 0, x' = 1
        let d2 = fs.call(r(0, 2), &[1.3, 4.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        assert!((d2 - 12.0 * 1.3f64.powi(2)).abs() < 1e-12, "{d2}");
    }

    #[test]
    fn a_derivative_annotation_is_called_instead_of_differentiating() {
        let mut f = pow_n();
        f.derivative = Some(1);
        // a deliberately different "derivative" shows which one is used
        let fake = Function {
            name: "fake".into(),
            slots: vec![
                slot("x", ScalarType::Real),
                slot("n", ScalarType::Integer),
                slot("dx", ScalarType::Real),
                slot("dy", ScalarType::Real),
            ],
            n_inputs: 3,
            outputs: vec![3],
            body: vec![Stmt::Assign(
                3,
                Expr::Binary(
                    BinOp::Add,
                    Box::new(Expr::Const(100.0)),
                    Box::new(Expr::Var(2)),
                ),
            )],
            derivative: None,
            loc: here(),
        };
        let mut fs = Functions {
            base: vec![f, fake],
            ..Default::default()
        };
        fs.ensure(r(0, 1)).unwrap();
        assert_eq!(fs.call(r(0, 1), &[1.3, 4.0, 2.0, 0.0]), 102.0);
    }

    #[test]
    fn runaway_loops_and_recursion_give_nan() {
        let forever = Function {
            name: "forever".into(),
            slots: vec![slot("x", ScalarType::Real), slot("y", ScalarType::Real)],
            n_inputs: 1,
            outputs: vec![1],
            body: vec![Stmt::While(Expr::Const(1.0), vec![])],
            derivative: None,
            loc: here(),
        };
        let recursive = Function {
            name: "recursive".into(),
            slots: vec![slot("x", ScalarType::Real), slot("y", ScalarType::Real)],
            n_inputs: 1,
            outputs: vec![1],
            body: vec![Stmt::Assign(1, Expr::Fn(r(1, 0), vec![Expr::Var(0)]))],
            derivative: None,
            loc: here(),
        };
        let fs = Functions {
            base: vec![forever, recursive],
            ..Default::default()
        };
        assert!(fs.call(r(0, 0), &[1.0]).is_nan());
        assert!(fs.call(r(1, 0), &[1.0]).is_nan());
        // a wrong number of arguments
        assert!(fs.call(r(0, 0), &[1.0, 2.0]).is_nan());
    }
}
