//! Parser for `.hmc` text (interim: the full pest parser is being written).
//!
//! Contract: `parse` never panics; on failure it returns one [`ParseError`].

use crate::ast;
use crate::diagnostic::Diagnostic;
use crate::source::{Loc, SourceId, Span};

/// A syntax error with its location and the tokens that would have been accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    /// One-line message.
    pub message: String,
    /// Where the error is.
    pub span: Span,
    /// Readable names of what was expected (may be empty).
    pub expected: Vec<String>,
}

impl ParseError {
    /// Converts the error into a diagnostic for `source`.
    pub fn to_diagnostic(&self, source: SourceId) -> Diagnostic {
        Diagnostic::error("E0101", self.message.clone()).with_primary(Loc::new(source, self.span), "")
    }
}

/// Parses one `.hmc` text.
pub fn parse(_source: SourceId, text: &str) -> Result<ast::File, ParseError> {
    Err(ParseError {
        message: "the parser is not available yet".into(),
        span: Span::new(0, text.len().min(1)),
        expected: vec![],
    })
}
