//! The back end of hmcc: runs a [`hmcc_compiler::dae::DaeSystem`] with SUNDIALS IDA.
//!
//! Only the `ida` module touches FFI. The runtime sees the `DaeSystem` and the expression IR,
//! nothing of the compiler's stages.

pub mod result;
pub mod metrics;
pub mod output;
pub mod plot;
