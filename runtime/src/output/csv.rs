//! CSV result files in the layout of the Dymola/OpenModelica reference files.
//!
//! Contract: the first line is the header, every name in double quotes (`"time","J1.w",...`,
//! a `"` inside a name doubled), names only, so that pandas, OMPlot and the reference-file
//! comparison tools find a column by its Modelica name; units and descriptions are in the MAT
//! file and in `hmcc flatten`. Columns follow the result's (declaration) order. Then one line
//! per result row, so an event instant gives two lines with equal time (before, after).
//! Values are the shortest decimal text that reads back to the same `f64` (zmij's Schubfach
//! formatting: `10.0`, `0.0005`, `1e-7`; non-finite values as `NaN`, `inf`, `-inf`). Lines
//! end with `\n`. The file is written atomically.

use super::{check_shape, resolve_columns, write_atomic};
use crate::result::{ColumnKind, SimResult};
use std::io::{self, Write};
use std::path::Path;

/// Bytes gathered before they are handed to the file.
const CHUNK: usize = 1 << 20;

/// Writes `result` as CSV to `path`: `time` and the columns matched by the glob patterns in
/// `vars`, or, with `None`, every time-varying column (parameters left out).
pub fn write_csv(result: &SimResult, vars: Option<&[String]>, path: &Path) -> io::Result<()> {
    check_shape(result)?;
    let cols = resolve_columns(result, vars, |i| {
        result.columns[i].kind == ColumnKind::Variable
    })?;
    write_atomic(path, |w| {
        let mut buf: Vec<u8> = Vec::with_capacity(CHUNK + 64 * (cols.len() + 1));
        buf.extend_from_slice(b"\"time\"");
        for &c in &cols {
            buf.extend_from_slice(b",\"");
            buf.extend_from_slice(result.columns[c].name.replace('"', "\"\"").as_bytes());
            buf.push(b'"');
        }
        buf.push(b'\n');
        let mut number = zmij::Buffer::new();
        for (t, row) in result.time.iter().zip(&result.data) {
            buf.extend_from_slice(number.format(*t).as_bytes());
            for &c in &cols {
                buf.push(b',');
                buf.extend_from_slice(number.format(row[c]).as_bytes());
            }
            buf.push(b'\n');
            if buf.len() >= CHUNK {
                w.write_all(&buf)?;
                buf.clear();
            }
        }
        w.write_all(&buf)
    })
}

#[cfg(test)]
mod tests {
    /// The formatting reads back bit for bit, and prints the forms the docs promise.
    #[test]
    fn numbers_round_trip() {
        let mut b = zmij::Buffer::new();
        for x in [
            0.0,
            -0.0,
            10.0,
            0.0005,
            1e-7,
            0.1 + 0.2,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            -123456.789,
        ] {
            let s = b.format(x).to_string();
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
        }
        assert_eq!(b.format(10.0), "10.0");
        assert_eq!(b.format(f64::NAN), "NaN");
        assert_eq!(b.format(f64::NEG_INFINITY), "-inf");
    }
}
