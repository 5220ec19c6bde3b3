//! Design of experiments for hmcc (`hmcc doe`): orthogonal arrays, study files, range analysis,
//! analysis of variance and reports.
//!
//! Contract: this crate is pure: it never simulates. A study ([`Study`]) names factors (model
//! parameters with one value per level), the array they are assigned to and the responses to
//! measure. The CLI runs the simulations through the [`Runner`] callback ([`execute`]), or reads
//! results from CSV ([`analyze_csv`]); [`analyze`] then produces an [`Analysis`] (range analysis
//! and ANOVA per response plus a comprehensive optimum) that [`report`] turns into Markdown, CSV,
//! JSON and SVG. For a study run as cluster tasks, [`rows`] holds one run's outcome as a row
//! file ([`RowRecord`]) and [`merge`]s the row files back into the same results. No function
//! here panics on bad input: problems come back as [`StudyError`] or a message.

#![warn(missing_docs)]

pub mod anova;
pub mod arrays;
pub mod error;
pub mod exec;
pub mod range;
pub mod report;
pub mod rows;
pub mod study;

pub use anova::{AnovaOptions, AnovaTable, ErrorTerm, Pooling};
pub use arrays::{Design, Effect, EffectKind, OrthogonalArray};
pub use error::StudyError;
pub use exec::{
    analyze, analyze_csv, execute, run_one, Analysis, ResponseAnalysis, RunPlan, RunResult, Runner,
    StudyResults,
};
pub use range::{ComprehensiveOptimum, RangeAnalysis};
pub use rows::{merge, Collected, RowRecord, SolverCounts, TaskSplit};
pub use study::{Goal, Metric, Study, StudySpec};
