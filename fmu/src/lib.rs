//! The FMI 2.0 binary of hmcc and the model data it runs.
//!
//! Built as a `cdylib`, this crate is the `binaries/linux64/<modelIdentifier>.so` of every FMU
//! that `hmcc fmu` writes: one library for all models. At `fmi2Instantiate` it reads the
//! model from `resources/model.bin` ([`data::FmuModel`]), compiles it with the runtime and runs
//! it with the runtime's IDA and event handling ([`hmcc_runtime::stepper::Stepper`]).
//! SUNDIALS and SuiteSparse are linked statically (`build.rs`), so the library needs only the
//! C library at run time. As an rlib it gives the exporter the same [`data`] types.

pub mod data;
mod fmi2;
mod instance;
