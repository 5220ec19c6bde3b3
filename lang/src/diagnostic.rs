//! Diagnostics shared by every stage, and their plain-text rendering.
//!
//! A [`Diagnostic`] has a stable code (E01xx parse, E02xx resolve/flatten, E03xx structure,
//! E04xx runtime), a message, labelled locations (the first primary label gives the
//! `FILE:LINE:COL` header) and hints.

use crate::source::{Loc, SourceMap};

/// How serious a diagnostic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Stops compilation.
    Error,
    /// Reported, compilation goes on.
    Warning,
}

/// A labelled location inside a diagnostic.
#[derive(Debug, Clone)]
pub struct Label {
    /// Where.
    pub loc: Loc,
    /// What is said there (may be empty).
    pub message: String,
    /// The primary label marks the culprit; secondary ones give context.
    pub primary: bool,
}

/// One error or warning.
#[derive(Debug, Clone)]
pub struct Diagnostic {
    /// Error or warning.
    pub severity: Severity,
    /// Stable code such as `E0201`.
    pub code: &'static str,
    /// One-line message naming the thing that is wrong.
    pub message: String,
    /// Locations, primary first.
    pub labels: Vec<Label>,
    /// Hints such as "did you mean `flange_b`?".
    pub hints: Vec<String>,
}

impl Diagnostic {
    /// An error with a code and message.
    pub fn error(code: &'static str, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Error,
            code,
            message: message.into(),
            labels: vec![],
            hints: vec![],
        }
    }

    /// A warning with a code and message.
    pub fn warning(code: &'static str, message: impl Into<String>) -> Self {
        Diagnostic {
            severity: Severity::Warning,
            code,
            message: message.into(),
            labels: vec![],
            hints: vec![],
        }
    }

    /// Adds the primary label.
    pub fn with_primary(mut self, loc: Loc, message: impl Into<String>) -> Self {
        self.labels.push(Label {
            loc,
            message: message.into(),
            primary: true,
        });
        self
    }

    /// Adds a secondary label.
    pub fn with_secondary(mut self, loc: Loc, message: impl Into<String>) -> Self {
        self.labels.push(Label {
            loc,
            message: message.into(),
            primary: false,
        });
        self
    }

    /// Adds a hint.
    pub fn with_hint(mut self, hint: impl Into<String>) -> Self {
        self.hints.push(hint.into());
        self
    }
}

/// Renders diagnostics as text: a `FILE:LINE:COL: error[CODE]: message` header, then an
/// excerpt with a caret under every label, then the hints. No colour.
pub fn render(sources: &SourceMap, diagnostics: &[Diagnostic]) -> String {
    let mut out = String::new();
    for d in diagnostics {
        render_one(sources, d, &mut out);
    }
    out
}

fn render_one(sources: &SourceMap, d: &Diagnostic, out: &mut String) {
    use std::fmt::Write;
    let sev = match d.severity {
        Severity::Error => "error",
        Severity::Warning => "warning",
    };
    let primary = d.labels.iter().find(|l| l.primary).or(d.labels.first());
    match primary {
        Some(l) => {
            let _ = writeln!(
                out,
                "{}: {sev}[{}]: {}",
                sources.describe(l.loc),
                d.code,
                d.message
            );
        }
        None => {
            let _ = writeln!(out, "{sev}[{}]: {}", d.code, d.message);
        }
    }
    for l in &d.labels {
        let text = sources.text(l.loc.source);
        let (line, col) = sources.line_col(l.loc.source, l.loc.span.start);
        let line_text = text.lines().nth(line - 1).unwrap_or("");
        let gutter = line.to_string().len();
        if !l.primary {
            let _ = writeln!(out, "{:gutter$}--> {}", "", sources.describe(l.loc));
        }
        let _ = writeln!(out, "{:gutter$} |", "");
        let _ = writeln!(out, "{line} | {line_text}");
        let span_chars = sources
            .snippet(l.loc)
            .lines()
            .next()
            .map(|s| s.chars().count())
            .unwrap_or(0)
            .max(1);
        let avail = line_text.chars().count().saturating_sub(col - 1).max(1);
        let width = span_chars.min(avail);
        let mark = if l.primary { '^' } else { '-' };
        let marks: String = std::iter::repeat_n(mark, width).collect();
        let _ = writeln!(
            out,
            "{:gutter$} | {:pad$}{marks} {}",
            "",
            "",
            l.message,
            pad = col - 1
        );
    }
    for h in &d.hints {
        let _ = writeln!(out, "  = help: {h}");
    }
}
