//! The back end of hmcc: runs a [`hmcc_compiler::dae::DaeSystem`] with SUNDIALS IDA.
//!
//! Only the `ida` module touches FFI. The runtime sees the `DaeSystem` and the expression IR,
//! nothing of the compiler's stages.

mod bounds;
pub mod domain;
pub mod error;
pub mod eval;
pub mod events;
pub mod ida;
pub mod init;
mod integration;
pub mod jacobian;
pub mod metrics;
pub mod model;
pub mod newton;
pub mod output;
pub mod plot;
pub mod result;
pub mod simulate;
pub mod stepper;
