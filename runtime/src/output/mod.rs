//! Result files: CSV ([`csv`]) and the Dymola/OpenModelica MAT v4 trajectory format ([`mat`]).
//!
//! Contract: both writers take a [`SimResult`] and an optional list of glob patterns that pick
//! columns ([`select_columns`]); the `time` column is always written first. A file is written
//! to a temporary file in the destination directory and renamed into place, so the destination
//! either holds the complete result or is left as it was ([`write_atomic`]). Every row of the
//! result is written, including both rows (before and after) of an event instant.

pub mod csv;
pub mod mat;

use crate::result::{Column, SimResult};
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Indices of the columns named by any of the glob `patterns`, in the result's column order,
/// each index once.
///
/// A pattern supports `*` (any run of characters, dots included), `?` (one character) and
/// character classes `[abc]`, `[a-z]`, `[!abc]`. A bracket of digits and wildcards is also
/// read as an array subscript: `x[2]` selects the element `x[2]` (and, as a class, `x2`),
/// `J[*].w` every `J[k].w`. A pattern that matches exactly `time` is
/// accepted and selects nothing (time is always written). A pattern that matches no column is
/// an error whose message lists the closest column names.
pub fn select_columns(columns: &[Column], patterns: &[String]) -> Result<Vec<usize>, String> {
    let mut selected = vec![false; columns.len()];
    for raw in patterns {
        let pattern = raw.trim();
        if pattern.is_empty() {
            return Err("empty variable pattern".to_string());
        }
        // `J[1].w` names the array element `J[1].w` and, as a class, `J1.w`
        let globs = [Glob::parse(pattern, true)?, Glob::parse(pattern, false)?];
        let matches = |name: &str| name == pattern || globs.iter().any(|g| g.matches(name));
        let mut hit = matches("time");
        for (i, c) in columns.iter().enumerate() {
            if matches(&c.name) {
                selected[i] = true;
                hit = true;
            }
        }
        if !hit {
            return Err(no_match_message(columns, pattern));
        }
    }
    Ok(selected
        .iter()
        .enumerate()
        .filter_map(|(i, &s)| s.then_some(i))
        .collect())
}

/// The error text for a pattern that matched nothing: the pattern and up to five close names.
fn no_match_message(columns: &[Column], pattern: &str) -> String {
    let literal: String = pattern
        .chars()
        .filter(|c| !matches!(c, '*' | '?' | '[' | ']' | '!'))
        .collect();
    let mut ranked: Vec<(usize, &str)> = columns
        .iter()
        .map(|c| (edit_distance(&literal, &c.name), c.name.as_str()))
        .collect();
    ranked.sort();
    let close: Vec<&str> = ranked.iter().take(5).map(|&(_, n)| n).collect();
    if close.is_empty() {
        format!("no variable matches `{pattern}` (the result has no columns)")
    } else {
        format!(
            "no variable matches `{pattern}`; close names: {}",
            close.join(", ")
        )
    }
}

/// Levenshtein distance over characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = Vec::with_capacity(b.len() + 1);
        cur.push(i + 1);
        for (j, &cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != cb);
            cur.push(sub.min(prev[j + 1] + 1).min(cur[j] + 1));
        }
        prev = cur;
    }
    prev[b.len()]
}

/// One element of a parsed glob pattern.
#[derive(Debug, Clone, PartialEq)]
enum Token {
    /// A literal character.
    Char(char),
    /// `?`.
    Any,
    /// `*`.
    Star,
    /// `[...]`: ranges (single characters are ranges of length one) and negation.
    Class {
        negated: bool,
        ranges: Vec<(char, char)>,
    },
}

/// A parsed glob pattern.
#[derive(Debug, Clone, PartialEq)]
struct Glob {
    tokens: Vec<Token>,
}

impl Glob {
    /// Parses a pattern; an unterminated `[` is an error. With `subscripts`, a bracket of
    /// digits and wildcards is an array subscript, else a character class.
    fn parse(pattern: &str, subscripts: bool) -> Result<Glob, String> {
        let mut tokens = Vec::new();
        let mut chars = pattern.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '*' => tokens.push(Token::Star),
                '?' => tokens.push(Token::Any),
                // `[2]`, `[*]`, `[1?]`: with `subscripts`, an array subscript matched as
                // written (`*` and `?` inside it are wildcards)
                '[' if subscripts && {
                    let inner: String = chars.clone().take_while(|&c| c != ']').collect();
                    !inner.is_empty()
                        && chars.clone().any(|c| c == ']')
                        && inner
                            .chars()
                            .all(|c| c.is_ascii_digit() || matches!(c, '*' | '?'))
                } =>
                {
                    tokens.push(Token::Char('['));
                    for c in chars.by_ref().take_while(|&c| c != ']') {
                        tokens.push(match c {
                            '*' => Token::Star,
                            '?' => Token::Any,
                            c => Token::Char(c),
                        });
                    }
                    tokens.push(Token::Char(']'));
                }
                '[' => {
                    let negated = chars.next_if(|&c| c == '!' || c == '^').is_some();
                    let mut ranges = Vec::new();
                    let mut closed = false;
                    let mut first = true;
                    while let Some(c) = chars.next() {
                        if c == ']' && !first {
                            closed = true;
                            break;
                        }
                        first = false;
                        let hi = if chars.peek() == Some(&'-') {
                            let mut look = chars.clone();
                            look.next();
                            match look.peek() {
                                Some(&h) if h != ']' => {
                                    chars.next();
                                    chars.next();
                                    h
                                }
                                _ => c,
                            }
                        } else {
                            c
                        };
                        ranges.push((c, hi));
                    }
                    if !closed {
                        return Err(format!("unterminated `[` in variable pattern `{pattern}`"));
                    }
                    tokens.push(Token::Class { negated, ranges });
                }
                c => tokens.push(Token::Char(c)),
            }
        }
        Ok(Glob { tokens })
    }

    /// Whether the whole of `name` matches.
    fn matches(&self, name: &str) -> bool {
        let name: Vec<char> = name.chars().collect();
        // Iterative matcher with single-star backtracking (linear memory, no recursion).
        let (mut p, mut n) = (0usize, 0usize);
        let mut star: Option<(usize, usize)> = None;
        while n < name.len() {
            match self.tokens.get(p) {
                Some(Token::Star) => {
                    star = Some((p, n));
                    p += 1;
                    continue;
                }
                Some(t) if t.matches_char(name[n]) => {
                    p += 1;
                    n += 1;
                    continue;
                }
                _ => {}
            }
            match star {
                Some((sp, sn)) => {
                    p = sp + 1;
                    n = sn + 1;
                    star = Some((sp, sn + 1));
                }
                None => return false,
            }
        }
        self.tokens[p..].iter().all(|t| *t == Token::Star)
    }
}

impl Token {
    /// Whether this non-star token matches one character.
    fn matches_char(&self, c: char) -> bool {
        match self {
            Token::Char(l) => *l == c,
            Token::Any => true,
            Token::Star => false,
            Token::Class { negated, ranges } => {
                ranges.iter().any(|&(lo, hi)| lo <= c && c <= hi) != *negated
            }
        }
    }
}

/// Column indices to write: the matches of `vars`, or every column accepted by `default`.
pub(crate) fn resolve_columns(
    result: &SimResult,
    vars: Option<&[String]>,
    default: impl Fn(usize) -> bool,
) -> io::Result<Vec<usize>> {
    match vars {
        Some(patterns) => select_columns(&result.columns, patterns)
            .map_err(|m| io::Error::new(io::ErrorKind::InvalidInput, m)),
        None => Ok((0..result.columns.len()).filter(|&i| default(i)).collect()),
    }
}

/// Checks that every row has one value per column, so writers can index without panicking.
pub(crate) fn check_shape(result: &SimResult) -> io::Result<()> {
    if result.time.len() != result.data.len() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "result has {} time values but {} data rows",
                result.time.len(),
                result.data.len()
            ),
        ));
    }
    let n = result.columns.len();
    if let Some(r) = result.data.iter().position(|row| row.len() != n) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "result row {r} has {} values for {n} columns",
                result.data[r].len()
            ),
        ));
    }
    Ok(())
}

/// Capacity of the buffer in front of a result file.
const BUFFER: usize = 1 << 20;

/// Writes a file through `write`, completely or not at all: the bytes go to a temporary file
/// next to `path` (same directory, so the rename stays on one file system), which is flushed
/// and renamed over `path`. On any error the temporary file is removed and `path` is
/// untouched.
///
/// The temporary file is `.<name>.<random>.tmp`, created with create-new semantics
/// (`O_CREAT | O_EXCL`, through the `tempfile` crate): a name planted in advance, a symlink
/// included, makes creation retry another name and is never followed or overwritten. While
/// it exists it is listed for [`remove_pending_files`], which an interrupt handler calls.
///
/// Durability: the file is not synced (`fsync` cost 10 ms and more per file, a fifth of a
/// small run). Readers, and a crash or kill of hmcc, therefore see either the old file or
/// the complete new one; after a power failure or an operating-system crash in the seconds
/// after the run, the new file may be missing or empty (the file system writes it back
/// later). Run `sync` after hmcc when results must survive that.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> io::Result<()>,
) -> io::Result<()> {
    let name = path.file_name().ok_or_else(|| {
        io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("`{}` is not a file path", path.display()),
        )
    })?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut prefix = std::ffi::OsString::from(".");
    prefix.push(name);
    prefix.push(".");
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp").rand_bytes(12);
    // the mode `File::create` gives (0666 less the umask), not the private 0600 of temp files
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let (file, tmp) = builder.tempfile_in(dir)?.into_parts();
    let tmp_path = tmp.to_path_buf();
    pending().push(tmp_path.clone());
    let outcome = (|| {
        let mut w = BufWriter::with_capacity(BUFFER, file);
        write(&mut w)?;
        w.flush()?;
        drop(w);
        // on failure the returned `TempPath` is dropped, which removes the file
        tmp.persist(path).map_err(|e| e.error)
    })();
    pending().retain(|p| *p != tmp_path);
    outcome
}

/// The temporary files being written now (see [`write_atomic`]).
fn pending() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());
    // a writer that panicked leaves a valid list behind
    PENDING.lock().unwrap_or_else(|e| e.into_inner())
}

/// Removes the temporary files of the writes still in progress. It is meant for an interrupt
/// (SIGINT/SIGTERM) handler that then ends the process, so that an interrupted run leaves
/// neither a partial result nor its temporary file behind.
pub fn remove_pending_files() {
    for p in pending().drain(..) {
        // the file may have been renamed or removed a moment ago
        let _ = fs::remove_file(p);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Serializes the tests that write files: one of them removes every pending file.
    static WRITERS: Mutex<()> = Mutex::new(());

    /// A fresh directory for one test.
    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hmcc-atomic-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).expect("scratch dir");
        d
    }

    #[cfg(unix)]
    #[test]
    fn planted_symlinks_are_never_followed() {
        let _serial = WRITERS.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("symlink");
        let victim = dir.join("victim.txt");
        fs::write(&victim, "keep me").expect("victim");
        // every name of the old scheme (`.name.tmp-<pid>-<n>`) and a few guesses of the new
        // one point at the victim
        let pid = std::process::id();
        for n in 0..200 {
            let _ =
                std::os::unix::fs::symlink(&victim, dir.join(format!(".res.csv.tmp-{pid}-{n}")));
        }
        let _ = std::os::unix::fs::symlink(&victim, dir.join(".res.csv..tmp"));
        let target = dir.join("res.csv");
        for _ in 0..3 {
            write_atomic(&target, |w| w.write_all(b"time\n0\n")).expect("write");
        }
        assert_eq!(fs::read_to_string(&victim).expect("victim"), "keep me");
        assert_eq!(fs::read_to_string(&target).expect("result"), "time\n0\n");
        assert!(!pending().iter().any(|p| p.starts_with(&dir)));
        let _ = fs::remove_dir_all(dir);
    }

    #[test]
    fn temporary_names_are_unpredictable_and_removed_on_failure() {
        let _serial = WRITERS.lock().unwrap_or_else(|e| e.into_inner());
        let dir = scratch("names");
        let target = dir.join("r.csv");
        let mut seen = vec![];
        for _ in 0..2 {
            let _ = write_atomic(&target, |w| {
                let tmp: Vec<PathBuf> = pending().clone();
                seen.extend(tmp.into_iter().filter(|p| p.starts_with(&dir)));
                w.write_all(b"partial")?;
                Err(io::Error::other("stop"))
            });
        }
        assert_eq!(seen.len(), 2);
        assert_ne!(seen[0], seen[1]);
        for p in &seen {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            assert!(
                name.starts_with(".r.csv.") && name.ends_with(".tmp"),
                "{name}"
            );
            assert!(name.len() >= ".r.csv.".len() + 12 + ".tmp".len(), "{name}");
            assert!(!p.exists(), "{name} left behind");
        }
        assert!(!target.exists());
        // an interrupt handler removes a file still being written
        write_atomic(&target, |w| {
            w.write_all(b"x")?;
            w.flush()?;
            let tmp = pending().clone();
            assert!(tmp.iter().all(|p| p.exists()));
            remove_pending_files();
            assert!(tmp.iter().all(|p| !p.exists()));
            Ok(())
        })
        .expect_err("the file was removed under the writer");
        let _ = fs::remove_dir_all(dir);
    }

    fn g(p: &str, n: &str) -> bool {
        Glob::parse(p, false).unwrap().matches(n)
    }

    #[test]
    fn a_subscript_selects_the_array_element() {
        let columns: Vec<Column> = ["x[1]", "x[2]", "x2", "J[1].w", "J[10].w", "J1.w"]
            .iter()
            .map(|n| Column {
                name: n.to_string(),
                ..Column::default()
            })
            .collect();
        let sel = |p: &str| select_columns(&columns, &[p.to_string()]);
        // the element, and `x2` through the character class of the old reading
        assert_eq!(sel("x[2]"), Ok(vec![1, 2]));
        assert_eq!(sel("J[*].w"), Ok(vec![3, 4]));
        // `J[10].w`, and `J1.w` through the class `[1?]`
        assert_eq!(sel("J[1?].w"), Ok(vec![4, 5]));
        assert_eq!(sel("J[1].w"), Ok(vec![3, 5]));
        let e = sel("x[3]").unwrap_err();
        assert!(e.contains("no variable matches `x[3]`"), "{e}");
    }

    #[test]
    fn glob_basics() {
        assert!(g("J*.w", "J1.w"));
        assert!(g("J*.w", "J12.w"));
        assert!(!g("J*.w", "J1.phi"));
        assert!(g("clutch?.mode", "clutch3.mode"));
        assert!(!g("clutch?.mode", "clutch12.mode"));
        assert!(g("*", "a.b.c"));
        assert!(g("a*b*c", "axxbyyc"));
        assert!(!g("a*b*c", "axxbyy"));
        assert!(g("J[12].w", "J2.w"));
        assert!(!g("J[12].w", "J3.w"));
        assert!(g("J[!12].w", "J3.w"));
        assert!(g("J[1-3].w", "J3.w"));
        assert!(!g("J[1-3].w", "J4.w"));
        assert!(g("[]]", "]"));
        assert!(g("a[-]b", "a-b"));
        assert!(Glob::parse("J[1", true).is_err());
    }

    #[test]
    fn distance() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("J1.w", "J1.w"), 0);
    }
}
