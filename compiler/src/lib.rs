//! The middle of hmcc: from parsed files to an index-1 [`dae::DaeSystem`].
//!
//! Stages, each a module with one input and one output type:
//! `resolve` (files → class table) → `flatten` (→ [`flat::FlatModel`]) → `alias`
//! (→ reduced `FlatModel` + aliases) → `structure` (matching, Pantelides, dummy derivatives,
//! BLT on index graphs) → `lower` (→ [`dae::DaeSystem`] + `StructuralReport`).

pub mod dae;
pub mod expr;
pub mod flat;
pub mod flatten;
pub mod function;
pub mod lower;
pub mod pipeline;
pub mod pretty;
pub mod resolve;
pub mod structure;
