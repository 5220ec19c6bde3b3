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
        let span_chars = sources
            .snippet(l.loc)
            .lines()
            .next()
            .map(|s| s.chars().take(2 * EXCERPT_CONTEXT).count())
            .unwrap_or(0)
            .max(1);
        let excerpt = Excerpt::around(line_text, col - 1, span_chars);
        let _ = writeln!(out, "{line} | {}", excerpt.text);
        let mark = if l.primary { '^' } else { '-' };
        let marks: String = std::iter::repeat_n(mark, excerpt.marks).collect();
        let pad = " ".repeat(excerpt.pad);
        let _ = writeln!(out, "{:gutter$} | {pad}{marks} {}", "", l.message);
    }
    for h in &d.hints {
        let _ = writeln!(out, "  = help: {h}");
    }
}

/// How many characters of the source line an excerpt shows on either side of the column.
const EXCERPT_CONTEXT: usize = 60;

/// The part of a source line shown under a diagnostic header: a long line is cut to a window
/// around the labelled column (with `…` where text is left out), so that a 50 MB line gives a
/// short excerpt and the caret stays under the right character.
struct Excerpt {
    /// The shown text.
    text: String,
    /// Characters before the first caret.
    pad: usize,
    /// Number of carets.
    marks: usize,
}

impl Excerpt {
    /// The window of `line` around the character column `col0` (0-based) for a label that is
    /// `span_chars` characters wide.
    fn around(line: &str, col0: usize, span_chars: usize) -> Excerpt {
        let start = col0.saturating_sub(EXCERPT_CONTEXT);
        let take = col0 - start + span_chars.min(EXCERPT_CONTEXT) + EXCERPT_CONTEXT;
        let mut chars = line.chars().skip(start);
        let mut text = String::new();
        if start > 0 {
            text.push('…');
        }
        let mut shown = 0usize;
        for c in chars.by_ref().take(take) {
            text.push(c);
            shown += 1;
        }
        if chars.next().is_some() {
            text.push('…');
        }
        let pad = col0 - start + usize::from(start > 0);
        let avail = shown.saturating_sub(col0 - start).max(1);
        Excerpt {
            text,
            pad,
            marks: span_chars.min(avail),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::SourceMap;
    use crate::Span;

    #[test]
    fn an_error_far_out_on_a_long_line_renders_a_short_excerpt() {
        let col = 100_000;
        let text = format!("model M\n  Real x = {}y;\nend M;\n", " ".repeat(col));
        let mut sources = SourceMap::default();
        let at = text.find('y').unwrap();
        let sid = sources.add("long.hmc".to_string(), text);
        let d = Diagnostic::error("E0204", "unknown variable `y`")
            .with_primary(Loc::new(sid, Span::new(at, at + 1)), "not found");
        let out = render(&sources, &[d]);
        assert!(out.starts_with("long.hmc:2:"), "{out}");
        assert!(out.len() < 1_000, "excerpt too long: {} bytes", out.len());
        let lines: Vec<&str> = out.lines().collect();
        let src = lines.iter().find(|l| l.starts_with("2 | ")).unwrap();
        let caret = lines.iter().find(|l| l.contains('^')).unwrap();
        let y = src.chars().position(|c| c == 'y').unwrap();
        assert_eq!(caret.chars().position(|c| c == '^'), Some(y), "{out}");
    }

    #[test]
    fn a_short_line_is_shown_whole() {
        let e = Excerpt::around("  x = y + 1;", 6, 1);
        assert_eq!(e.text, "  x = y + 1;");
        assert_eq!((e.pad, e.marks), (6, 1));
    }
}
