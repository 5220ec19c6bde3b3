//! Front end of hmcc.
//!
//! Contract: `parse(SourceId, &str)` turns one `.hmc` text into an [`ast::File`] or a single
//! [`ParseError`]. The AST is pure data; every node carries a byte [`Span`] into its source.
//! This crate knows nothing about semantics and does no IO. A hand-written parser builds the
//! tree; the pest grammar, which defines the language, decides every input the hand-written
//! parser does not accept, so it produces every error.

pub mod ast;
pub mod diagnostic;
mod fast;
mod lexer;
mod nesting;
pub mod parser;
pub mod source;

pub use diagnostic::{render, Diagnostic, Label, Severity};
pub use parser::{parse, ParseError};
pub use source::{Loc, SourceId, SourceMap, Span};
