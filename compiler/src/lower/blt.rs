//! Pass 7, BLT and tearing: the residuals sorted into blocks over the IDA unknowns. A scalar
//! block that can be solved symbolically becomes an assignment; in an algebraic loop the
//! equations with parameter coefficients are solved in turn (tearing) and the rest stays
//! with IDA. The blocks are written to the report.

use super::diagnostic::structural_diagnostic;
use super::roles::Roles;
use super::working::{WVar, WorkingDisplay};
use super::StructuralReport;
use crate::expr::{solve_for, Expr};
use crate::flat::{FlatModel, VarKind};
use crate::structure::{self, BipartiteGraph, BltBlock};
use hmcc_lang::Diagnostic;
use std::fmt::Write;

/// What the runtime computes how: explicit assignments, and the residuals and unknowns IDA
/// iterates on.
pub(super) struct Sorted {
    /// `var := expr` in evaluation order (working variables).
    pub assignments: Vec<(usize, Expr)>,
    /// The residuals (indices into `Roles::residuals`) IDA solves.
    pub ida_eqs: Vec<usize>,
    /// The working variables IDA solves for, a state standing for itself.
    pub ida_vars: Vec<usize>,
}

/// Sorts and tears the residuals of `roles`; records the blocks and the `reduced` and `ida`
/// stages.
pub(super) fn sort(
    flat: &FlatModel,
    wvars: &[WVar],
    roles: &Roles,
    report: &mut StructuralReport,
) -> Result<Sorted, Vec<Diagnostic>> {
    let unknowns = &roles.unknowns;
    let residuals = &roles.residuals;
    let is_state = |w: usize| roles.is_state(w);
    let blt_incidence = |e: &Expr| roles.blt_incidence(e);
    let g2 = BipartiteGraph::from_incidence(
        unknowns.len(),
        residuals.iter().map(|e| blt_incidence(&e.expr)).collect(),
    );
    let m2 = structure::maximum_matching(&g2, |_, _| true);
    if let Err(e) = structure::check_balance(&g2, &m2) {
        let map: Vec<usize> = unknowns.clone();
        return Err(vec![structural_diagnostic(&e, residuals, wvars, &map)]);
    }
    let blocks = structure::blt(&g2, &m2);
    let mut assignments: Vec<(usize, Expr)> = vec![];
    let mut ida_eqs: Vec<usize> = vec![];
    let mut ida_vars: Vec<usize> = vec![];
    // a state stands for its derivative in the blocks
    let block_name = |w: usize| {
        if is_state(w) {
            format!("der({})", wvars[w].name)
        } else {
            wvars[w].name.clone()
        }
    };
    let solved_line = |indent: &str, w: usize, x: &Expr, from: &str| {
        let value = WorkingDisplay {
            expr: x,
            wvars,
            tables: &flat.tables,
            functions: &flat.functions.base,
        };
        solved_text(indent, &wvars[w].name, value, from)
    };
    for b in &blocks {
        match b {
            BltBlock::Scalar { eq, var } => {
                let w = unknowns[*var];
                let solved = if is_state(w) {
                    None
                } else {
                    solve_for(&residuals[*eq].expr, &Expr::Var(w))
                };
                match solved {
                    Some(x) => {
                        report
                            .blocks
                            .push(solved_line("", w, &x, &residuals[*eq].text));
                        assignments.push((w, x));
                    }
                    None => {
                        report.blocks.push(format!(
                            "solve {} from {}",
                            block_name(w),
                            residuals[*eq].text
                        ));
                        ida_eqs.push(*eq);
                        ida_vars.push(w);
                    }
                }
            }
            BltBlock::AlgebraicLoop { eqs: es, vars } => {
                let shown: Vec<String> = vars.iter().map(|v| block_name(unknowns[*v])).collect();
                report.blocks.push(format!(
                    "loop of {} equations in {}",
                    es.len(),
                    shown.join(", ")
                ));
                // tearing: equations with constant or parameter coefficients are solved in
                // turn; the rest stays with IDA
                let solvable = |e: usize, v: usize| {
                    let w = unknowns[v];
                    !is_state(w) && parameter_coefficient(&residuals[e].expr, w, wvars)
                };
                let torn =
                    structure::tear(es, vars, |e| blt_incidence(&residuals[e].expr), solvable);
                for &(e, v) in &torn.inner {
                    let w = unknowns[v];
                    match solve_for(&residuals[e].expr, &Expr::Var(w)) {
                        Some(x) => {
                            report
                                .blocks
                                .push(solved_line("  ", w, &x, &residuals[e].text));
                            assignments.push((w, x));
                        }
                        None => {
                            ida_eqs.push(e);
                            ida_vars.push(w);
                        }
                    }
                }
                let iterated: Vec<String> = torn
                    .tearing
                    .iter()
                    .map(|v| block_name(unknowns[*v]))
                    .collect();
                report
                    .blocks
                    .push(format!("  iterated by IDA: {}", iterated.join(", ")));
                ida_eqs.extend(torn.residuals.iter().copied());
                ida_vars.extend(torn.tearing.iter().map(|v| unknowns[*v]));
            }
        }
    }
    report.stage(
        "reduced",
        ida_vars.len() + assignments.len(),
        residuals.len(),
    );
    report.stage("ida", ida_vars.len(), ida_eqs.len());
    Ok(Sorted {
        assignments,
        ida_eqs,
        ida_vars,
    })
}

/// The report line `name := value    // from equation` of a solved block, after `indent`.
fn solved_text(indent: &str, name: &str, value: WorkingDisplay<'_>, from: &str) -> String {
    let mut text = String::with_capacity(indent.len() + 2 * name.len() + from.len() + 16);
    // writing into a String cannot fail
    let _ = write!(text, "{indent}{name} := {value}    // from {from}");
    text
}

/// Whether `eq` is linear in variable `w` with a coefficient made of constants and
/// parameters only, which cannot vanish while the model runs (unless a parameter is zero).
fn parameter_coefficient(eq: &Expr, w: usize, wvars: &[WVar]) -> bool {
    let a = crate::expr::partial(eq, &Expr::Var(w));
    if a.as_const() == Some(0.0) {
        return false;
    }
    let mut ok = true;
    a.walk(&mut |n| match n {
        Expr::Var(v) => ok &= wvars.get(*v).is_some_and(|x| x.kind == VarKind::Parameter),
        Expr::Const(_) | Expr::Binary(..) | Expr::Neg(_) | Expr::Call(..) => {}
        _ => ok = false,
    });
    ok
}
