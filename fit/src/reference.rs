//! Measured trajectories: the CSV file of a trajectory target.
//!
//! Contract: [`Reference::parse`] reads a CSV text whose header names `time` first and then
//! any columns (names may be quoted with `"`, as hmcc writes them); every other non-empty
//! line holds one number per column. Times must not decrease. Two rows with the same time
//! (an event instant, as hmcc writes it) are both dropped from the comparison: which side of
//! a jump the model is on at that instant depends on the exact event time, which a fit should
//! not hinge on. Errors name the file, line and column. [`interpolate`] evaluates a simulated
//! series at a reference time.

use crate::error::{FitError, Location};

/// The measured columns of one CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The file as shown in messages.
    pub file: String,
    /// Sample times, with event instants removed.
    pub time: Vec<f64>,
    /// Column names after `time`.
    pub names: Vec<String>,
    /// One series per name, on `time`.
    pub columns: Vec<Vec<f64>>,
}

impl Reference {
    /// Parses the CSV text of `file`.
    pub fn parse(text: &str, file: &str) -> Result<Reference, FitError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let at = |line: usize, column: usize| Location {
            file: file.to_string(),
            line,
            column,
        };
        let (_, header) = lines
            .next()
            .ok_or_else(|| FitError::at(at(1, 1), "the file is empty: it needs a header line"))?;
        let names: Vec<String> = header
            .trim_start_matches('\u{feff}')
            .split(',')
            .map(|h| h.trim().trim_matches('"').to_string())
            .collect();
        if names.first().map(String::as_str) != Some("time") {
            return Err(FitError::at(
                at(1, 1),
                format!(
                    "the first column must be `time`, not `{}`",
                    names.first().map_or("", String::as_str)
                ),
            ));
        }
        let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
        for (i, line) in lines {
            let mut row = Vec::with_capacity(names.len());
            let mut column = 1;
            for field in line.split(',') {
                let v = field.trim().parse::<f64>().ok().filter(|v| v.is_finite());
                match v {
                    Some(v) => row.push(v),
                    None => {
                        return Err(FitError::at(
                            at(i + 1, column),
                            format!("`{}` is not a finite number", field.trim()),
                        ))
                    }
                }
                column += field.chars().count() + 1;
            }
            if row.len() != names.len() {
                return Err(FitError::at(
                    at(i + 1, 1),
                    format!(
                        "{} values on this line, but the header names {} columns",
                        row.len(),
                        names.len()
                    ),
                ));
            }
            if let Some((_, prev)) = rows.last() {
                if row[0] < prev[0] {
                    return Err(FitError::at(
                        at(i + 1, 1),
                        format!("time {} is before the time {} of the line above: times must not decrease", row[0], prev[0]),
                    ));
                }
            }
            rows.push((i + 1, row));
        }
        let kept: Vec<&Vec<f64>> = (0..rows.len())
            .filter(|&k| {
                let t = rows[k].1[0];
                let same =
                    |j: Option<usize>| j.and_then(|j| rows.get(j)).is_some_and(|r| r.1[0] == t);
                !same(k.checked_sub(1)) && !same(Some(k + 1))
            })
            .map(|k| &rows[k].1)
            .collect();
        if kept.is_empty() {
            return Err(FitError::at(
                at(1, 1),
                "the file has no data rows (rows at an event instant do not count)",
            ));
        }
        let time = kept.iter().map(|r| r[0]).collect();
        let columns = (1..names.len())
            .map(|c| kept.iter().map(|r| r[c]).collect())
            .collect();
        Ok(Reference {
            file: file.to_string(),
            time,
            names: names[1..].to_vec(),
            columns,
        })
    }

    /// The series of column `name`, if the file has it.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| self.columns[i].as_slice())
    }
}

/// The value of the piecewise-linear series `(t, y)` at `x`, with the value after a jump at an
/// instant that appears twice; `None` outside `[t₀, t_last]`.
pub fn interpolate(t: &[f64], y: &[f64], x: f64) -> Option<f64> {
    let (&first, &last) = (t.first()?, t.last()?);
    if x < first || x > last || t.len() != y.len() {
        return None;
    }
    // the first sample after x; the one before it is the last sample at or before x
    let i = t.partition_point(|&s| s <= x);
    if i == t.len() {
        return y.last().copied();
    }
    let (t0, t1) = (t[i - 1], t[i]);
    let w = (x - t0) / (t1 - t0);
    Some(y[i - 1] + w * (y[i] - y[i - 1]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_header_and_event_rows() {
        let text = "\"time\",\"a\",\"b\"\n0,1,10\n0.5,2,20\n0.5,3,30\n1,4,40\n";
        let r = Reference::parse(text, "r.csv").expect("valid");
        assert_eq!(r.names, ["a", "b"]);
        assert_eq!(r.time, [0.0, 1.0]);
        assert_eq!(r.column("b"), Some(&[10.0, 40.0][..]));
        assert_eq!(r.column("c"), None);
    }

    #[test]
    fn errors_name_line_and_column() {
        let e = Reference::parse("t,a\n0,1\n", "r.csv").expect_err("no time");
        assert!(
            e.to_string()
                .starts_with("r.csv:1:1: the first column must be `time`"),
            "{e}"
        );
        let e = Reference::parse("time,a\n0,1\n1,x\n", "r.csv").expect_err("bad number");
        assert!(e.to_string().starts_with("r.csv:3:3: `x` is not"), "{e}");
        let e = Reference::parse("time,a\n0,1\n1\n", "r.csv").expect_err("short row");
        assert!(e.to_string().contains("r.csv:3:1: 1 values"), "{e}");
        let e = Reference::parse("time,a\n1,1\n0,1\n", "r.csv").expect_err("decreasing");
        assert!(e.to_string().contains("must not decrease"), "{e}");
        let e = Reference::parse("", "r.csv").expect_err("empty");
        assert!(e.to_string().contains("empty"), "{e}");
    }

    #[test]
    fn interpolation_takes_the_value_after_a_jump() {
        let t = [0.0, 1.0, 1.0, 2.0];
        let y = [0.0, 1.0, 5.0, 7.0];
        assert_eq!(interpolate(&t, &y, 0.5), Some(0.5));
        assert_eq!(interpolate(&t, &y, 1.0), Some(5.0));
        assert_eq!(interpolate(&t, &y, 1.5), Some(6.0));
        assert_eq!(interpolate(&t, &y, 2.0), Some(7.0));
        assert_eq!(interpolate(&t, &y, 2.5), None);
        assert_eq!(interpolate(&t, &y, -0.1), None);
    }
}
