//! Lowering: alias elimination, index reduction and state selection, BLT sorting, and the
//! construction of the [`DaeSystem`] with its [`StructuralReport`].
//!
//! Input: a [`FlatModel`]. Output: an index-1 DAE whose `Expr::Var` indices point into its own
//! variable table, plus a report of what the structural stages did. The working table used
//! here holds every flat variable and, appended, the derivative variables `der(x)`.
//!
//! [`lower_model`] runs nine passes, one per file, each handing a typed value to the next:
//!
//! 1. [`attributes`]: the working variable table, start and nominal values (`Vec<WVar>`);
//! 2. [`equations`]: residuals and discrete equations, `der()` of expressions expanded
//!    ([`equations::Equations`]);
//! 3. [`balance`]: the structural balance check, naming the culprits;
//! 4. [`alias`]: alias elimination ([`alias::Aliased`]);
//! 5. [`index_reduction`]: structural indices, Pantelides and dummy derivatives
//!    ([`index_reduction::Structure`]);
//! 6. [`roles`]: states, derivatives and algebraic unknowns ([`roles::Roles`]);
//! 7. [`blt`]: BLT sorting and tearing ([`blt::Sorted`]);
//! 8. [`tables`]: the DAE's variable table and equations ([`DaeSystem`]);
//! 9. [`initial`]: the initial equations;
//!
//! and finally the event conditions are extracted ([`conditions`]) and the function table
//! is completed with the derivative functions the runtime needs ([`functions`]).

mod alias;
mod attributes;
mod balance;
mod blt;
mod conditions;
mod diagnostic;
mod equations;
mod functions;
mod index_reduction;
mod init_structure;
mod initial;
mod report;
mod roles;
mod tables;
mod working;

pub use report::StructuralReport;

use crate::dae::DaeSystem;
use crate::flat::FlatModel;
use hmcc_lang::Diagnostic;

/// Stable codes of the structural stage.
pub mod codes {
    /// Too many equations for some variables.
    pub const OVER_DETERMINED: &str = "E0301";
    /// Variables without equations.
    pub const UNDER_DETERMINED: &str = "E0302";
    /// Structurally singular.
    pub const SINGULAR: &str = "E0303";
    /// States cannot be selected statically.
    pub const DYNAMIC_STATE_SELECTION: &str = "E0304";
    /// Index reduction failed.
    pub const INDEX_REDUCTION: &str = "E0305";
    /// A discrete equation cannot be solved for its variable.
    pub const DISCRETE: &str = "E0306";
    /// An initial condition refers to a derivative that does not exist.
    pub const INITIAL: &str = "E0307";
    /// `reinit` of a variable that is not a state.
    pub const REINIT: &str = "E0308";
}

/// Lowers a flat model. See the module contract.
pub fn lower_model(flat: &FlatModel) -> Result<(DaeSystem, StructuralReport), Vec<Diagnostic>> {
    let mut report = StructuralReport::default();
    let mut wvars = attributes::working_table(flat);
    let equations = equations::collect(flat, &wvars, &mut report);
    // balance, with der(x) counted as x, before anything is eliminated: names the culprits
    balance::check(&equations.eqs, &wvars, flat).map_err(|d| vec![d])?;
    let mut aliased = alias::run(flat, &mut wvars, equations, &mut report)?;
    let structure = index_reduction::reduce(flat, &mut wvars, &mut aliased, &mut report)?;
    let mut roles = roles::assign(&wvars, structure, &mut report);
    let sorted = blt::sort(flat, &wvars, &roles, &mut report)?;
    let alias::Aliased {
        discrete, aliases, ..
    } = aliased;
    let (mut dae, new_id) = tables::build(flat, &wvars, &aliases, discrete, &mut roles, sorted)?;
    initial::initial_equations(
        flat,
        &wvars,
        &aliases,
        &roles,
        &new_id,
        &mut dae,
        &mut report,
    )?;
    conditions::extract(&mut dae);
    functions::close(flat, &mut dae).map_err(|d| vec![d])?;
    Ok((dae, report))
}

#[cfg(test)]
mod tests;
