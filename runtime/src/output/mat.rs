//! The Modelica trajectory result format (`*_res.mat`): MATLAB level-4 matrices in the
//! "binTrans" layout written by Dymola and OpenModelica, read by OMPlot, DyMat, ModelicaRes and
//! `scipy.io.loadmat`.
//!
//! Contract. A MAT v4 file is a sequence of matrices; each is a header of five little-endian
//! `i32` (`type`, `mrows`, `ncols`, `imagf` = 0, `namelen` = name bytes + 1 for the NUL), the
//! NUL-terminated name, then `mrows·ncols` elements in column-major order. `type` is the MOPT
//! code `M·1000 + O·100 + P·10 + T` with M = 0 (little-endian), so: `0` = double matrix,
//! `20` = int32 matrix, `51` = text stored as `u8`. The file holds, in this order:
//!
//! | matrix | type | rows × cols | content |
//! |---|---|---|---|
//! | `Aclass` | 51 | 4 × 11 | rows `Atrajectory`, `1.1`, (empty), `binTrans`, NUL-padded |
//! | `name` | 51 | L × n | column j = name j (`time` first), NUL-padded; L = longest + 1 |
//! | `description` | 51 | L × n | column j = `description [unit]` (Dymola's convention) |
//! | `dataInfo` | 20 | 4 × n | column j = [block, index, 0, -1] |
//! | `data_1` | 0 | (1 + p) × 2 | column 1 at start time, column 2 at stop time; row 1 = time |
//! | `data_2` | 0 | (1 + v) × rows | one column per result row; row 1 = time |
//!
//! `block` is 1 for parameters (`data_1`), 2 for time-varying columns (`data_2`) and 0 for
//! time; `index` is the 1-based row in that block (time: 1). A column that repeats another
//! written column up to sign ([`crate::result::Repeat`], an alias) gets no row of its own: its
//! `dataInfo` points at the other column's row, with a negative index for a negated alias, as
//! in the files of Dymola and OpenModelica. Both rows of an event instant are written as two
//! `data_2` columns with equal time, as Dymola does.

use super::{check_shape, resolve_columns, write_atomic};
use crate::result::{ColumnKind, SimResult};
use std::io::{self, Write};
use std::path::Path;

/// MOPT type code of a little-endian double matrix.
const TYPE_DOUBLE: i32 = 0;
/// MOPT type code of a little-endian int32 matrix.
const TYPE_INT32: i32 = 20;
/// MOPT type code of a little-endian text matrix stored as `u8`.
const TYPE_TEXT: i32 = 51;

/// Writes `result` as a MAT v4 trajectory file to `path` (atomically): `time` and the columns
/// matched by the glob patterns in `vars`, or, with `None`, every column. Parameter columns go
/// to `data_1` (values of the first and last row), all others to `data_2`. A result without
/// rows is an error (the format needs a start and a stop time).
pub fn write_mat(result: &SimResult, vars: Option<&[String]>, path: &Path) -> io::Result<()> {
    check_shape(result)?;
    let (Some(&t0), Some(&t1)) = (result.time.first(), result.time.last()) else {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "cannot write a MAT result without rows",
        ));
    };
    let cols = resolve_columns(result, vars, |_| true)?;
    let mut names = vec!["time".to_string()];
    let mut descriptions = vec!["Time [s]".to_string()];
    let mut info: Vec<[i32; 4]> = vec![[0, 1, 0, -1]];
    // The written columns that get a row of their own, per block.
    let (mut params, mut vars) = (Vec::new(), Vec::new());
    // (block, row) of each result column given its own row, for the repeats that follow.
    let mut row_of: Vec<Option<(i32, i32)>> = vec![None; result.columns.len()];
    for &c in &cols {
        let col = &result.columns[c];
        names.push(col.name.clone());
        descriptions.push(col.described());
        let repeated = col.repeats.and_then(|r| {
            row_of
                .get(r.of)
                .copied()
                .flatten()
                .map(|at| (at, r.negated))
        });
        let (block, index) = match repeated {
            Some(((block, index), negated)) => (block, if negated { -index } else { index }),
            None => {
                let (block, rows) = match col.kind {
                    ColumnKind::Parameter => (1, &mut params),
                    ColumnKind::Variable => (2, &mut vars),
                };
                rows.push(c);
                // row 1 of each block is time
                let index = to_i32(rows.len() + 1)?;
                row_of[c] = Some((block, index));
                (block, index)
            }
        };
        info.push([block, index, 0, -1]);
    }

    let first = &result.data[0];
    let last = &result.data[result.data.len() - 1];
    let mut data_1 = Vec::with_capacity(2 * (params.len() + 1));
    data_1.push(t0);
    data_1.extend(params.iter().map(|&c| first[c]));
    data_1.push(t1);
    data_1.extend(params.iter().map(|&c| last[c]));

    write_atomic(path, |w| {
        write_text(w, "Aclass", &["Atrajectory", "1.1", "", "binTrans"], false)?;
        write_text(w, "name", &names, true)?;
        write_text(w, "description", &descriptions, true)?;
        write_header(w, "dataInfo", TYPE_INT32, 4, info.len())?;
        let info_bytes: Vec<u8> = info
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        w.write_all(&info_bytes)?;
        write_header(w, "data_1", TYPE_DOUBLE, params.len() + 1, 2)?;
        let bytes: Vec<u8> = data_1.iter().flat_map(|v| v.to_le_bytes()).collect();
        w.write_all(&bytes)?;
        write_header(w, "data_2", TYPE_DOUBLE, vars.len() + 1, result.time.len())?;
        let mut row_bytes = Vec::with_capacity(8 * (vars.len() + 1));
        for (t, row) in result.time.iter().zip(&result.data) {
            row_bytes.clear();
            row_bytes.extend_from_slice(&t.to_le_bytes());
            for &c in &vars {
                row_bytes.extend_from_slice(&row[c].to_le_bytes());
            }
            w.write_all(&row_bytes)?;
        }
        Ok(())
    })
}

/// A size as the format's `i32`, or an error if it does not fit.
fn to_i32(n: usize) -> io::Result<i32> {
    i32::try_from(n).map_err(|_| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{n} does not fit a MAT v4 dimension"),
        )
    })
}

/// Writes one matrix header and the NUL-terminated name.
fn write_header(
    w: &mut impl Write,
    name: &str,
    ty: i32,
    mrows: usize,
    ncols: usize,
) -> io::Result<()> {
    let namelen = name.len() + 1;
    for v in [ty, to_i32(mrows)?, to_i32(ncols)?, 0, to_i32(namelen)?] {
        w.write_all(&v.to_le_bytes())?;
    }
    w.write_all(name.as_bytes())?;
    w.write_all(&[0])
}

/// Writes a text matrix of the strings `items`, NUL-padded to the longest. With `transposed`
/// each string is one column (rows = longest + 1, as `name`/`description`); otherwise each
/// string is one row (rows = number of strings, as `Aclass`). The storage is column-major.
fn write_text(
    w: &mut impl Write,
    name: &str,
    items: &[impl AsRef<str>],
    transposed: bool,
) -> io::Result<()> {
    let longest = items.iter().map(|s| s.as_ref().len()).max().unwrap_or(0);
    let width = if transposed { longest + 1 } else { longest };
    let mut cells = vec![vec![0u8; width]; items.len()];
    for (cell, s) in cells.iter_mut().zip(items) {
        cell[..s.as_ref().len()].copy_from_slice(s.as_ref().as_bytes());
    }
    if transposed {
        write_header(w, name, TYPE_TEXT, width, items.len())?;
        for cell in &cells {
            w.write_all(cell)?;
        }
    } else {
        write_header(w, name, TYPE_TEXT, items.len(), width)?;
        for j in 0..width {
            for cell in &cells {
                w.write_all(&[cell[j]])?;
            }
        }
    }
    Ok(())
}
