//! Parameter files: what `hmcc simulate --params FILE` reads and what `hmcc fit` writes as
//! `fitted.toml`.
//!
//! Contract: a parameter file is a TOML table of `name = value`. A dotted name is written
//! quoted (`"sd.c" = 1e4`) or as nested tables (`[sd]` then `c = 1e4`); both give `sd.c`.
//! Values are finite numbers (integers are read as reals) or booleans (`true` = 1,
//! `false` = 0), exactly what `--set` accepts. [`parse_params`] returns the pairs
//! sorted by name, or an error located at the offending value; [`params_toml`] writes pairs that
//! [`parse_params`] reads back bit for bit.

use crate::error::{FitError, Location};
use std::fmt::Write as _;

/// Reads a parameter file's text (shown as `file`) into `(name, value)` pairs, sorted by name.
pub fn parse_params(text: &str, file: &str) -> Result<Vec<(String, f64)>, FitError> {
    let doc = toml_edit::ImDocument::parse(text).map_err(|e| {
        let message = e.message().trim_end().to_string();
        match e.span() {
            Some(span) => FitError::at(Location::at(file, text, span.start), message),
            None => FitError::new(format!("{file}: {message}")),
        }
    })?;
    let mut out = Vec::new();
    let start = Location::at(file, text, 0);
    for (k, item) in doc.as_table().iter() {
        edit_item(k, item, text, file, &start, &mut out)?;
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// One item of a parsed document, located by its own span (or the enclosing one, `outer`).
fn edit_item(
    name: &str,
    item: &toml_edit::Item,
    text: &str,
    file: &str,
    outer: &Location,
    out: &mut Vec<(String, f64)>,
) -> Result<(), FitError> {
    use toml_edit::{Item, Value};
    let here = |span: Option<std::ops::Range<usize>>| {
        span.map_or_else(|| outer.clone(), |s| Location::at(file, text, s.start))
    };
    match item {
        Item::None => Ok(()),
        Item::Table(t) => {
            let at = here(t.span());
            for (k, i) in t.iter() {
                edit_item(&format!("{name}.{k}"), i, text, file, &at, out)?;
            }
            Ok(())
        }
        Item::ArrayOfTables(a) => Err(FitError::at(
            here(a.span()),
            format!("`{name}` is an array of tables; a parameter file holds `name = value` only"),
        )),
        Item::Value(v) => {
            let at = here(v.span());
            match v {
                Value::InlineTable(t) => {
                    for (k, x) in t.iter() {
                        edit_item(
                            &format!("{name}.{k}"),
                            &Item::Value(x.clone()),
                            text,
                            file,
                            &at,
                            out,
                        )?;
                    }
                    Ok(())
                }
                Value::Float(x) if x.value().is_finite() => {
                    out.push((name.to_string(), *x.value()));
                    Ok(())
                }
                Value::Integer(i) => {
                    out.push((name.to_string(), *i.value() as f64));
                    Ok(())
                }
                Value::Boolean(b) => {
                    out.push((name.to_string(), f64::from(u8::from(*b.value()))));
                    Ok(())
                }
                other => Err(FitError::at(
                    at,
                    format!(
                        "`{name}` must be a finite number, `true` or `false`, not {}",
                        other.to_string().trim()
                    ),
                )),
            }
        }
    }
}

/// Appends the values of `value` under `name` (nested tables joined with `.`) to `out`;
/// errors are located at `at`.
pub(crate) fn flatten(
    name: &str,
    value: &toml::Value,
    at: &Location,
    out: &mut Vec<(String, f64)>,
) -> Result<(), FitError> {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                flatten(&format!("{name}.{k}"), v, at, out)?;
            }
        }
        toml::Value::Float(x) if x.is_finite() => out.push((name.to_string(), *x)),
        toml::Value::Integer(i) => out.push((name.to_string(), *i as f64)),
        toml::Value::Boolean(b) => out.push((name.to_string(), f64::from(u8::from(*b)))),
        other => {
            return Err(FitError::at(
                at.clone(),
                format!("`{name}` must be a finite number, `true` or `false`, not {other}"),
            ))
        }
    }
    Ok(())
}

/// A parameter file of `pairs`, one quoted name per line, values in shortest round-trip form.
pub fn params_toml(pairs: &[(String, f64)], comment: &str) -> String {
    let mut s = String::new();
    for line in comment.lines() {
        let _ = writeln!(s, "# {line}");
    }
    for (name, value) in pairs {
        let key = toml::Value::String(name.clone()).to_string();
        let _ = writeln!(s, "{key} = {}", float(*value));
    }
    s
}

/// A TOML float: Rust's shortest round-trip form, which TOML reads back exactly.
fn float(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains(['.', 'e', 'E']) || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dotted_names_quoted_or_nested_and_booleans() {
        let text = "\"sd.c\" = 1e4\nn = 3\non = true\n[J2]\nJ = 2.5\n";
        let p = parse_params(text, "p.toml").expect("valid");
        let dotted = parse_params("sd.c = 1e4\n", "p.toml").expect("dotted key");
        assert_eq!(dotted, vec![("sd.c".to_string(), 1e4)]);
        assert_eq!(
            p,
            vec![
                ("J2.J".to_string(), 2.5),
                ("n".to_string(), 3.0),
                ("on".to_string(), 1.0),
                ("sd.c".to_string(), 1e4),
            ]
        );
    }

    #[test]
    fn written_files_read_back_exactly() {
        let pairs = vec![
            ("sd.c".to_string(), 12345.678901234567),
            ("d".to_string(), 1e-300),
            ("k".to_string(), 3.0),
            ("neg".to_string(), -2.5e20),
        ];
        let text = params_toml(&pairs, "fitted by hmcc fit\nsecond line");
        assert!(
            text.starts_with("# fitted by hmcc fit\n# second line\n"),
            "{text}"
        );
        let mut back = parse_params(&text, "f").expect("reads back");
        back.sort_by(|a, b| a.0.cmp(&b.0));
        let mut want = pairs.clone();
        want.sort_by(|a, b| a.0.cmp(&b.0));
        assert_eq!(back, want);
    }

    #[test]
    fn bad_values_are_located() {
        let e = parse_params("a = 1\nb = \"x\"\n", "p.toml").expect_err("string");
        assert_eq!(
            e.location.as_ref().map(|l| (l.line, l.column)),
            Some((2, 5))
        );
        assert!(e.message.contains("`b` must be a finite number"), "{e}");
        let e = parse_params("a = 1\nb = \n", "p.toml").expect_err("syntax");
        assert_eq!(e.location.as_ref().map(|l| l.line), Some(2));
        let e = parse_params("a = nan\n", "p.toml").expect_err("nan");
        assert!(e.message.contains("finite"), "{e}");
        let e = parse_params("a = [1, 2]\n", "p.toml").expect_err("array");
        assert!(e.message.contains("`a`"), "{e}");
    }
}
