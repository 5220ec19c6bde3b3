//! CSV result files in the layout of the Dymola/OpenModelica reference files.
//!
//! Contract: the first line is the header, every name in double quotes (`"time","J1.w",...`,
//! a `"` inside a name doubled); then one line per result row, so an event instant gives two
//! lines with equal time (before, after). Values are printed as the shortest decimal text that
//! reads back to the same `f64` (Rust's `{:?}`: `10.0`, `0.0005`, `1e-7`; non-finite values as
//! `NaN`, `inf`, `-inf`). Lines end with `\n`. The file is written atomically.

use super::{check_shape, resolve_columns, write_atomic};
use crate::result::{ColumnKind, SimResult};
use std::io::{self, Write};
use std::path::Path;

/// Writes `result` as CSV to `path`: `time` and the columns matched by the glob patterns in
/// `vars`, or, with `None`, every time-varying column (parameters left out).
pub fn write_csv(result: &SimResult, vars: Option<&[String]>, path: &Path) -> io::Result<()> {
    check_shape(result)?;
    let cols = resolve_columns(result, vars, |i| {
        result.columns[i].kind == ColumnKind::Variable
    })?;
    write_atomic(path, |w| {
        write!(w, "\"time\"")?;
        for &c in &cols {
            write!(w, ",\"{}\"", result.columns[c].name.replace('"', "\"\""))?;
        }
        writeln!(w)?;
        for (t, row) in result.time.iter().zip(&result.data) {
            write!(w, "{t:?}")?;
            for &c in &cols {
                write!(w, ",{:?}", row[c])?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
}
