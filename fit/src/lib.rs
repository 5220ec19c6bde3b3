//! Calibration for hmcc (`hmcc fit`): fit model parameters to measured trajectories and to
//! shift-quality metrics.
//!
//! Contract: this crate never simulates and never reads files; the caller passes texts and a
//! [`Simulator`] (or a whole [`Executor`]). The flow is:
//!
//! 1. [`FitSpec::parse`]: the fit file (format in `docs/fit.md`), with located errors;
//! 2. [`Problem::new`]: the targets grouped into runs, the reference CSVs
//!    ([`Reference::parse`]) loaded through the caller;
//! 3. [`optimize`]: CMA-ES (`cmaes` crate) or Nelder–Mead (`argmin` crate) in the normalized
//!    parameter space; each generation is a list of candidates that an [`Executor`] evaluates
//!    ([`LocalExecutor`]: in parallel on the rayon pool; a batch system can plug in instead);
//! 4. [`sensitivity`]: finite-difference sensitivities and correlations at the optimum;
//! 5. [`FitReport::files`]: `fit.json`, `report.md` and `fitted.toml`.
//!
//! [`parse_params`] reads the parameter files that `hmcc simulate --params` takes.

#![warn(missing_docs)]

pub mod error;
pub mod executor;
pub mod optimize;
pub mod params;
pub mod problem;
pub mod reference;
pub mod report;
pub mod sensitivity;
pub mod spec;

pub use error::{FitError, Location};
pub use executor::{Executor, LocalExecutor, Simulator};
pub use optimize::{optimize, FitOutcome, Progress};
pub use params::{params_toml, parse_params};
pub use problem::{Evaluation, Problem, RunOutput, RunSpec};
pub use reference::Reference;
pub use report::FitReport;
pub use sensitivity::{sensitivity, Sensitivity};
pub use spec::{FitSpec, Method, Scale};
