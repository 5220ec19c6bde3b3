//! The one error type of the study crate.
//!
//! Contract: every fallible public function returns [`StudyError`]; its `Display` text is a
//! complete sentence meant for the user (it names the file field, factor or column concerned).

use std::fmt;

/// Everything that can go wrong while building, running or analysing a study.
#[derive(Debug, Clone, PartialEq)]
pub enum StudyError {
    /// The array name is not one of the generated arrays.
    UnknownArray(String),
    /// Two effects share a column of the array (they could not be told apart).
    Confounded {
        /// Array name, e.g. `L8`.
        array: String,
        /// 1-based column number.
        column: usize,
        /// Label of the effect already on the column.
        first: String,
        /// Label of the effect that would land on it too.
        second: String,
    },
    /// A factor could not be placed, or was placed outside the array.
    Assignment(String),
    /// The study description (TOML file or flags) is invalid.
    Spec(String),
    /// The TOML text could not be parsed.
    Toml(String),
    /// A CSV results text is malformed.
    Csv {
        /// 1-based line number in the CSV text (0 when the problem is not tied to a line).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The data do not allow the requested analysis.
    Analysis(String),
    /// A file could not be read or written.
    Io(String),
}

impl fmt::Display for StudyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StudyError::UnknownArray(name) => write!(
                f,
                "unknown orthogonal array '{name}': expected one of L4, L8, L16, L32 (two-level) or L9, L27 (three-level)"
            ),
            StudyError::Confounded {
                array,
                column,
                first,
                second,
            } => write!(
                f,
                "{second} would share column {column} of {array} with {first}: the two effects would be confounded; choose a larger array or other columns"
            ),
            StudyError::Assignment(msg) => write!(f, "factor assignment: {msg}"),
            StudyError::Spec(msg) => write!(f, "invalid study: {msg}"),
            StudyError::Toml(msg) => write!(f, "study file is not valid TOML: {msg}"),
            StudyError::Csv { line, message } => {
                if *line == 0 {
                    write!(f, "results CSV: {message}")
                } else {
                    write!(f, "results CSV line {line}: {message}")
                }
            }
            StudyError::Analysis(msg) => write!(f, "analysis: {msg}"),
            StudyError::Io(msg) => write!(f, "{msg}"),
        }
    }
}

impl std::error::Error for StudyError {}
