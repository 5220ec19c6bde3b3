//! `SimError`: why a simulation stopped, with the time, the last step size and the equations
//! with the largest residuals; convertible to an E04xx [`Diagnostic`].
//!
//! Codes: E0401 model cannot be prepared, E0402 bad parameter override, E0403 initialization
//! failed, E0404 integration failed, E0405 non-finite residual (domain error), E0406 event
//! iteration did not converge, E0407 chattering, E0408 assertion failed, E0409 too many events.

use hmcc_lang::{Diagnostic, Loc};

/// What went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimErrorKind {
    /// The `DaeSystem` could not be compiled into programs.
    Compile,
    /// A parameter override names no parameter, or parameters are inconsistent.
    Parameter,
    /// No consistent initial values were found.
    Initialization,
    /// IDA failed.
    Integration,
    /// A residual became NaN or infinite and IDA could not recover.
    DomainError,
    /// The event iteration did not reach a fixed point.
    EventIteration,
    /// Events followed each other without time advancing.
    Chattering,
    /// An `assert` failed.
    Assertion,
    /// More events than `SimOptions::max_events`.
    TooManyEvents,
}

/// An equation and its residual at the failure.
#[derive(Debug, Clone, PartialEq)]
pub struct EquationResidual {
    /// Equation text.
    pub text: String,
    /// Source location.
    pub loc: Loc,
    /// Residual value.
    pub value: f64,
}

/// A failed simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct SimError {
    /// Category.
    pub kind: SimErrorKind,
    /// Human-readable message.
    pub message: String,
    /// Simulation time of the failure, if it happened during the run.
    pub time: Option<f64>,
    /// IDA's last step size, if IDA had started.
    pub last_step: Option<f64>,
    /// Equations with the largest residuals, largest first.
    pub equations: Vec<EquationResidual>,
    /// The `assert` statement of a function that failed, when that made a value non-finite.
    pub assertion: Option<Loc>,
}

impl SimError {
    /// An error without time or equations.
    pub fn new(kind: SimErrorKind, message: impl Into<String>) -> SimError {
        SimError {
            kind,
            message: message.into(),
            time: None,
            last_step: None,
            equations: Vec::new(),
            assertion: None,
        }
    }

    /// Sets the time.
    pub fn at(mut self, t: f64) -> SimError {
        self.time = Some(t);
        self
    }

    /// The stable diagnostic code.
    pub fn code(&self) -> &'static str {
        match self.kind {
            SimErrorKind::Compile => "E0401",
            SimErrorKind::Parameter => "E0402",
            SimErrorKind::Initialization => "E0403",
            SimErrorKind::Integration => "E0404",
            SimErrorKind::DomainError => "E0405",
            SimErrorKind::EventIteration => "E0406",
            SimErrorKind::Chattering => "E0407",
            SimErrorKind::Assertion => "E0408",
            SimErrorKind::TooManyEvents => "E0409",
        }
    }

    /// The error as a diagnostic: the worst equation is the primary label, the others secondary.
    pub fn to_diagnostic(&self) -> Diagnostic {
        let mut msg = self.message.clone();
        if let Some(t) = self.time {
            msg.push_str(&format!(" (at time {t})"));
        }
        let mut d = Diagnostic::error(self.code(), msg);
        for (i, e) in self.equations.iter().enumerate() {
            let label = format!("`{}` has residual {:e}", e.text, e.value);
            d = if i == 0 {
                d.with_primary(e.loc, label)
            } else {
                d.with_secondary(e.loc, label)
            };
        }
        if let Some(at) = self.assertion {
            d = d.with_secondary(at, "this assertion failed");
        }
        if let Some(h) = self.last_step {
            d = d.with_hint(format!("last step size {h:e}"));
        }
        d
    }
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.message)?;
        if let Some(t) = self.time {
            write!(f, " (at time {t})")?;
        }
        for e in &self.equations {
            write!(f, "\n  `{}`: residual {:e}", e.text, e.value)?;
        }
        Ok(())
    }
}

impl std::error::Error for SimError {}
