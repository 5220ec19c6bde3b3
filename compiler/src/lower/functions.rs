//! Last pass: the function table of the [`DaeSystem`], closed under one more derivative.
//!
//! Contract: afterwards every `Expr::Fn` of the DAE refers to a function of
//! `dae.functions`, and so does the next derivative of each (the runtime differentiates the
//! residuals and assignments once more for its Jacobians, and must not generate anything).
//! A function that cannot be differentiated gives E0305 at its declaration.

use super::codes;
use crate::dae::DaeSystem;
use crate::flat::FlatModel;
use hmcc_lang::Diagnostic;

/// Copies the model's functions into `dae` and generates the derivative functions it needs.
pub(super) fn close(flat: &FlatModel, dae: &mut DaeSystem) -> Result<(), Diagnostic> {
    if flat.functions.is_empty() {
        return Ok(());
    }
    let mut functions = flat.functions.clone();
    let exprs = dae
        .residuals
        .iter()
        .chain(&dae.initial_equations)
        .map(|r| &r.expr)
        .chain(
            dae.assignments
                .iter()
                .chain(&dae.discrete_equations)
                .chain(&dae.parameter_bindings)
                .map(|a| &a.expr),
        )
        .chain(
            dae.conditions
                .iter()
                .flat_map(|c| [&c.relation, &c.indicator]),
        );
    functions.close(exprs).map_err(|(id, why)| {
        let loc = functions.base.get(id as usize).map(|f| f.loc);
        let mut d = Diagnostic::error(
            codes::INDEX_REDUCTION,
            format!("a function cannot be differentiated: {why}"),
        );
        if let Some(loc) = loc {
            d = d.with_primary(loc, "differentiated for the Jacobian or index reduction");
        }
        d.with_hint("give the function a `derivative` annotation")
    })?;
    dae.functions = functions;
    Ok(())
}
