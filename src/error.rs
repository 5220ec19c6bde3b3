//! The CLI's error type and its mapping to exit codes.
//!
//! Contract: every subcommand returns `Result<(), CliError>`. [`CliError::Usage`] (bad flag
//! values, missing or unreadable input files) exits with 2, the same code clap uses for its own
//! argument errors; [`CliError::Model`] (diagnostics of the model, simulation failures, result
//! files that cannot be written) exits with 1. The text is printed to stderr as it is, so model
//! errors carry the already rendered diagnostics.

use std::fmt;

/// Why a subcommand failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CliError {
    /// The command line or its input files are wrong (exit code 2).
    Usage(String),
    /// The model, the simulation or an output failed (exit code 1).
    Model(String),
}

impl CliError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Usage(_) => 2,
            CliError::Model(_) => 1,
        }
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Usage(m) | CliError::Model(m) => f.write_str(m),
        }
    }
}
