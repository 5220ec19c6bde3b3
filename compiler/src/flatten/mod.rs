//! Flattening: instantiates a model class into a [`FlatModel`].
//!
//! Input: a [`ClassTable`] and the model's [`ClassId`]. Output: every scalar variable with its
//! attributes and every equation with its origin. Steps: build the instance tree (extends and
//! modifiers merged, conditional components evaluated), declare the scalar variables, convert
//! equations and bindings to [`Expr`], expand connections, evaluate parameters.
//! Errors are collected; the result is returned only when there are none.

mod algorithm;
mod array;
mod connect;
mod eval;
mod expr;
mod function;
mod function_body;
mod outer;
mod redeclare;
mod reduction;
mod subtype;
mod tree;

use crate::flat::FlatModel;
use crate::resolve::{ClassId, ClassTable};
use hmcc_lang::Diagnostic;

/// A value given on the command line for a parameter (`--set J1.J=2`).
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// Dotted name.
    pub name: String,
    /// Value.
    pub value: f64,
}

/// Flattens the model class `model`, applying `overrides` as top-level modifiers.
pub fn flatten(
    table: &mut ClassTable<'_>,
    model: ClassId,
    overrides: &[Override],
) -> Result<FlatModel, Vec<Diagnostic>> {
    let mut f = tree::Flattener::new(table);
    let result = f.run(model, overrides);
    let mut diags = std::mem::take(&mut f.table.diagnostics);
    // a binding evaluated twice (for its value and for a size, say) reports its error once
    let mut seen = rustc_hash::FxHashSet::default();
    diags.extend(
        f.diagnostics
            .into_iter()
            .filter(|d| seen.insert((d.code, d.message.clone(), d.labels.first().map(|l| l.loc)))),
    );
    match result {
        Some(m)
            if diags
                .iter()
                .all(|d| d.severity != hmcc_lang::Severity::Error) =>
        {
            Ok(m)
        }
        _ => Err(diags),
    }
}
