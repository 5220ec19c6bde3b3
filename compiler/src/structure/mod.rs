//! Structural analysis of DAEs on integer index graphs: matching, Dulmage–Mendelsohn balance
//! checks, Pantelides index reduction, dummy-derivative state selection and BLT ordering.
//!
//! Contract: nothing here knows about symbols. Equations and variables are dense indices into
//! a [`SystemStructure`] (incidence + `var_to_diff` + `eq_to_diff`); the symbolic side joins
//! only through [`StructuralHooks`] (differentiate an equation, create a derivative variable).
//! Results are separate artifacts ([`Matching`], [`StateSelection`], [`BltBlock`]s) and
//! failures are [`StructuralError`]s carrying indices, which the caller maps to names and spans.
//!
//! Typical pipeline for a flattened model:
//! 1. [`maximum_matching`] + [`check_balance`] on the original system (counts and DM parts);
//! 2. [`pantelides`] with the symbolic hooks (index reduction to the highest-order system);
//! 3. [`dummy_derivatives`] with the `stateSelect` priorities → states and dummy derivatives;
//! 4. [`index_one_matching`] for the final index-1 system, then [`blt`] on it;
//! 5. [`tear`] on each algebraic loop of the BLT, leaving few unknowns to the solver.
//!
//! All algorithms are iterative (explicit stacks), near-linear in the size of the graph for
//! the usual low-index systems, and deterministic.

mod blt;
mod dm;
mod dummy_derivatives;
mod errors;
mod graph;
mod hooks;
mod matching;
mod pantelides;
mod tearing;

pub use blt::{blt, BltBlock};
pub use dm::{check_balance, dulmage_mendelsohn, DmDecomposition};
pub use dummy_derivatives::{dummy_derivatives, index_one_matching, StateSelect, StateSelection};
pub use errors::StructuralError;
pub use graph::{BipartiteGraph, EqIdx, SystemStructure, VarIdx};
pub use hooks::{IncidenceHooks, StructuralHooks};
pub(crate) use matching::extend_to_maximum;
pub use matching::{maximum_matching, Matching};
pub use pantelides::{pantelides, DEFAULT_MAX_ITERS};
pub use tearing::{tear, TornLoop};
