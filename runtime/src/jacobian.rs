//! Analytic Jacobians from symbolic partial derivatives, compiled into register programs.
//!
//! Contract: for residuals `F_i(t, y, y', a)` with observed variables `a_k = f_k(t, y, y', a_<k)`
//! (the `assignments`), the programs built here compute `dF_i/dy_j + cj·dF_i/dy'_j` including
//! the chain rule through the observed variables: the total derivative row of each `a_k` is
//! `∂f_k/∂y + cj ∂f_k/∂y' + Σ_m ∂f_k/∂a_m · (row of a_m)`, accumulated sparsely. Rows are
//! maps `column → register`; the sparsity pattern is fixed when the programs are built.
//! A Jacobian program must run after the program that computed the values it differentiates
//! (it continues that program's CSE scope and reads its temporaries).

use std::collections::BTreeMap;

use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::expr::{partial, Expr};

use crate::eval::{CompileError, Program, Reg, TapeBuilder, CJ};
use crate::ida::CscPattern;

/// One sparse row: unknown column → register holding the derivative.
pub type Row = BTreeMap<usize, Reg>;

/// Total derivative rows of the observed variables, indexed by variable (None: not observed).
pub struct ObservedRows(Vec<Option<Row>>);

/// The sparse total derivative of `e` with respect to the unknowns (columns), with `cj`.
pub fn derivative_row(
    dae: &DaeSystem,
    e: &Expr,
    tb: &mut TapeBuilder,
    prog: &mut Program,
    observed: &ObservedRows,
) -> Result<Row, CompileError> {
    let mut row = Row::new();
    let mut push = |tb: &mut TapeBuilder, prog: &mut Program, col: usize, term: Reg| {
        let v = match row.get(&col) {
            Some(&old) => tb.add(prog, old, term),
            None => term,
        };
        row.insert(col, v);
    };
    for v in e.vars() {
        let Some(var) = dae.variables.get(v) else {
            continue;
        };
        match (tb.layout.unknown_of[v], var.role) {
            (Some(col), _) => {
                let coef = tb.compile(&partial(e, &Expr::Var(v)), prog)?;
                push(tb, prog, col, coef);
            }
            (None, VarRole::Observed) => {
                let Some(Some(drow)) = observed.0.get(v) else {
                    continue;
                };
                let coef_e = partial(e, &Expr::Var(v));
                if coef_e.as_const() == Some(0.0) {
                    continue;
                }
                let coef = tb.compile(&coef_e, prog)?;
                for (&col, &d) in drow {
                    let term = tb.mul(prog, coef, d);
                    push(tb, prog, col, term);
                }
            }
            _ => {}
        }
    }
    for v in e.der_vars() {
        if let Some(col) = tb.layout.unknown_of.get(v).copied().flatten() {
            let coef = tb.compile(&partial(e, &Expr::der_var(v)), prog)?;
            let term = tb.mul(prog, coef, CJ);
            push(tb, prog, col, term);
        }
    }
    Ok(row)
}

/// Builds the total derivative rows of every observed variable, in assignment order.
pub fn observed_rows(
    dae: &DaeSystem,
    tb: &mut TapeBuilder,
    prog: &mut Program,
) -> Result<ObservedRows, CompileError> {
    let mut rows = ObservedRows(vec![None; dae.variables.len()]);
    for a in &dae.assignments {
        let row = derivative_row(dae, &a.expr, tb, prog, &rows)?;
        if let Some(slot) = rows.0.get_mut(a.var) {
            *slot = Some(row);
        }
    }
    Ok(rows)
}

/// The CSC pattern of square rows (`n` columns) and the register of each entry, in pattern order.
pub fn csc_pattern(rows: &[Row], n: usize) -> (CscPattern, Vec<Reg>) {
    let mut cols: Vec<Vec<(usize, Reg)>> = vec![Vec::new(); n];
    for (i, row) in rows.iter().enumerate() {
        for (&c, &r) in row {
            if c < n {
                cols[c].push((i, r));
            }
        }
    }
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::new();
    let mut regs = Vec::new();
    col_ptr.push(0);
    for col in cols {
        for (i, r) in col {
            row_idx.push(i);
            regs.push(r);
        }
        col_ptr.push(row_idx.len());
    }
    (
        CscPattern {
            n,
            col_ptr,
            row_idx,
        },
        regs,
    )
}
