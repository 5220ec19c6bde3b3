//! The hooks through which the symbolic side takes part in index reduction.
//!
//! Contract between [`pantelides`](super::pantelides::pantelides) and a [`StructuralHooks`]
//! implementation:
//! 1. When a set of equations must be differentiated, Pantelides first asks
//!    [`StructuralHooks::var_derivative`] for the derivative of every highest-order variable of
//!    those equations. The hook creates the symbol `der(v)` and registers it with
//!    [`SystemStructure::add_derivative`], which appends variable `n_vars` and records it in
//!    `var_to_diff`; if `der(v)` already exists it returns that index unchanged.
//! 2. Pantelides then calls [`StructuralHooks::differentiate_equation`] for each of the
//!    equations, in increasing index order. At that point every variable of the equation
//!    already has a derivative variable (`s.var_to_diff[v]` is `Some`), so the hook only looks
//!    derivatives up; it must not add variables or equations. It returns the incidence of the
//!    time derivative of the equation. Pantelides appends that equation, whose index is
//!    `s.n_eqs()` at the time of the call, and records `eq_to_diff[eq]`.
//! 3. An `Err(message)` from the hook aborts with
//!    [`StructuralError::DifferentiationFailed`](super::errors::StructuralError).
//!
//! [`IncidenceHooks`] is the purely structural implementation (each variable `v` of an
//! equation contributes `v` and `der(v)` to its derivative), for tests and for analyses that
//! have no symbols.

use super::graph::{EqIdx, SystemStructure, VarIdx};

/// The symbolic side of index reduction.
pub trait StructuralHooks {
    /// Differentiates equation `eq` with respect to time and returns the variables of the new
    /// equation. Must not change the number of variables or equations of `s`.
    fn differentiate_equation(
        &mut self,
        s: &mut SystemStructure,
        eq: EqIdx,
    ) -> Result<Vec<VarIdx>, String>;

    /// Creates (or returns the existing) derivative variable of `v`, keeping `var_to_diff` and
    /// `graph.n_vars` consistent, normally through [`SystemStructure::add_derivative`].
    fn var_derivative(&mut self, s: &mut SystemStructure, v: VarIdx) -> VarIdx;
}

/// Structural differentiation without symbols: the derivative of an equation contains every
/// variable `v` of the equation and its derivative `der(v)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct IncidenceHooks;

impl StructuralHooks for IncidenceHooks {
    fn differentiate_equation(
        &mut self,
        s: &mut SystemStructure,
        eq: EqIdx,
    ) -> Result<Vec<VarIdx>, String> {
        let Some(vars) = s.graph.eq_vars.get(eq).cloned() else {
            return Err(format!("equation {eq} does not exist"));
        };
        let mut out = Vec::with_capacity(2 * vars.len());
        for v in vars {
            out.push(v);
            out.push(self.var_derivative(s, v));
        }
        Ok(out)
    }

    fn var_derivative(&mut self, s: &mut SystemStructure, v: VarIdx) -> VarIdx {
        s.add_derivative(v)
    }
}
