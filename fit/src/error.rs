//! The one error type of the fit crate.
//!
//! Contract: every fallible public function returns [`FitError`]. Its text is a complete
//! sentence for the user; when the problem sits in a file (the fit file, a reference CSV) the
//! error carries the file, the 1-based line and the 1-based column, and `Display` prints them
//! first as `file:line:column: message`.

use std::fmt;

/// A position in a text file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// File name as it should be shown.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (in characters).
    pub column: usize,
}

impl Location {
    /// The line and column of byte `offset` in `text`, shown as in `file`.
    pub fn at(file: &str, text: &str, offset: usize) -> Location {
        let offset = offset.min(text.len());
        let before = text.get(..offset).unwrap_or(text);
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Location {
            file: file.to_string(),
            line,
            column,
        }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.column)
    }
}

/// What went wrong, and where if it is tied to a place in a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FitError {
    /// Where the problem is, if it is in a file.
    pub location: Option<Location>,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl FitError {
    /// An error at `location`.
    pub fn at(location: Location, message: impl Into<String>) -> FitError {
        FitError {
            location: Some(location),
            message: message.into(),
        }
    }

    /// An error not tied to a file position.
    pub fn new(message: impl Into<String>) -> FitError {
        FitError {
            location: None,
            message: message.into(),
        }
    }
}

impl fmt::Display for FitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.location {
            Some(l) => write!(f, "{l}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for FitError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_become_lines_and_columns() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(Location::at("f", text, 0).to_string(), "f:1:1");
        // the `=` on line 2 is after two characters (é is two bytes)
        let eq = text.rfind('=').expect("=");
        let l = Location::at("f", text, eq);
        assert_eq!((l.line, l.column), (2, 4));
        assert_eq!(Location::at("f", text, 1000).line, 3);
    }
}
