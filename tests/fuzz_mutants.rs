//! A deterministic mutation test: mutants of the shipped models, fixtures and standard
//! library are run through `hmcc check` and, when they pass, a short `hmcc simulate`. Every
//! run must end within a time limit, by exit code 0, 1 or 2, never by a signal or a panic;
//! an error must say where it is (a `FILE:LINE:COL` location or at least the file name).
//!
//! The mutations work on tokens of the source: deletion, duplication, swaps of two tokens,
//! truncation, numbers replaced by 0, −1, 1e308, −1e308, NaN-like and overflowing literals,
//! Unicode and control characters inserted, deep nesting (parentheses, `if` expressions,
//! `if` equations), long lines and long names, a modifier given twice, and a Boolean where a
//! number was. The generator is seeded, so a failure reproduces with the same seed and index.
//!
//! Knobs (environment variables):
//! - `HMCC_FUZZ_MUTANTS`: number of mutants (default [`DEFAULT_MUTANTS`], chosen so that the
//!   test takes a few minutes in the debug build CI uses);
//! - `HMCC_FUZZ_SEED`: the seed (default 11);
//! - `HMCC_FUZZ_KEEP`: a directory where every failing mutant is kept;
//! - `HMCC_FUZZ_BIN`: the `hmcc` binary to run (default: the one cargo built with this test),
//!   for a long campaign on a copy that later builds do not replace.
//!
//! A 10,000-mutant campaign on the release binary:
//! `HMCC_FUZZ_MUTANTS=10000 cargo test --release --test fuzz_mutants -- --nocapture`.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Mutants run by default: about a minute in the debug build on two cores (most mutants fail
/// to compile within milliseconds; those that compile are also simulated).
const DEFAULT_MUTANTS: usize = 500;

/// Time limit of one run of `hmcc` (debug build, loaded machine).
const RUN_LIMIT: Duration = Duration::from_secs(60);

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `.hmc` files the mutants are made from, in a fixed order.
fn seeds() -> Vec<(String, String)> {
    let mut files = vec![];
    for dir in [
        "models",
        "stdlib",
        "tests/components",
        "tests/data/errors",
        "tests/data/selfcontained",
        "compiler/tests/data/constructs",
        "compiler/tests/data/structure",
    ] {
        let Ok(rd) = std::fs::read_dir(root().join(dir)) else {
            continue;
        };
        let mut names: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
            .collect();
        names.sort();
        for p in names {
            let text = std::fs::read_to_string(&p).expect("read seed");
            let name = p.file_name().expect("name").to_string_lossy().into_owned();
            files.push((name, text));
        }
    }
    assert!(files.len() >= 20, "expected the shipped models as seeds");
    files
}

/// One token of a source text: its byte range.
#[derive(Debug, Clone, Copy)]
struct Token {
    start: usize,
    end: usize,
    number: bool,
}

/// Splits a text into tokens: identifiers, numbers, strings and single punctuation
/// characters (blanks and comments between them are kept as they are).
fn tokens(text: &str) -> Vec<Token> {
    let b = text.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        let start = i;
        let mut number = false;
        if c.is_ascii_whitespace() {
            i += 1;
            continue;
        } else if c.is_ascii_alphabetic() || c == b'_' {
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_') {
                i += 1;
            }
        } else if c.is_ascii_digit() {
            number = true;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'.') {
                i += 1;
            }
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i = (i + 1).min(b.len());
        } else {
            i += text[i..].chars().next().map_or(1, char::len_utf8);
        }
        out.push(Token {
            start,
            end: i,
            number,
        });
    }
    out
}

/// The mutation kinds.
const KINDS: usize = 14;

/// Replacement numbers.
const NUMBERS: [&str; 9] = [
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-308",
    "1e400",
    "0.0",
    "2147483648",
    "9999999999999999999",
];

/// Inserted characters and words.
const ODD: [&str; 10] = [
    "é", "中", "🙂", "\u{0}", "\u{feff}", "\u{202e}", "\r", "\\", "'", "`",
];

/// A mutant of `text`, drawn with `rng`.
fn mutate(text: &str, rng: &mut fastrand::Rng) -> String {
    let toks = tokens(text);
    if toks.is_empty() {
        return text.to_string();
    }
    let pick = |rng: &mut fastrand::Rng| toks[rng.usize(..toks.len())];
    let splice = |t: Token, with: &str| format!("{}{with}{}", &text[..t.start], &text[t.end..]);
    let insert_at = |at: usize, what: &str| format!("{}{what}{}", &text[..at], &text[at..]);
    match rng.usize(..KINDS) {
        0 => splice(pick(rng), ""),
        1 => {
            let t = pick(rng);
            splice(t, &format!("{0} {0}", &text[t.start..t.end]))
        }
        2 => {
            let (mut a, mut b) = (pick(rng), pick(rng));
            if a.start > b.start {
                std::mem::swap(&mut a, &mut b);
            }
            if a.end > b.start {
                return splice(a, "");
            }
            format!(
                "{}{}{}{}{}",
                &text[..a.start],
                &text[b.start..b.end],
                &text[a.end..b.start],
                &text[a.start..a.end],
                &text[b.end..]
            )
        }
        3 => {
            let t = pick(rng);
            text[..t.start].to_string()
        }
        4 | 5 => {
            let nums: Vec<Token> = toks.iter().copied().filter(|t| t.number).collect();
            let t = if nums.is_empty() {
                pick(rng)
            } else {
                nums[rng.usize(..nums.len())]
            };
            splice(t, NUMBERS[rng.usize(..NUMBERS.len())])
        }
        6 => insert_at(pick(rng).start, ODD[rng.usize(..ODD.len())]),
        7 => {
            let t = pick(rng);
            let depth = [50, 500, 5_000, 30_000][rng.usize(..4)];
            let inner = &text[t.start..t.end];
            splice(
                t,
                &format!("{}{inner}{}", "(".repeat(depth), ")".repeat(depth)),
            )
        }
        8 => {
            let t = pick(rng);
            let depth = [10, 300, 3_000][rng.usize(..3)];
            let inner = &text[t.start..t.end];
            splice(
                t,
                &format!(
                    "{}{inner}{}",
                    "if time < 1 then ".repeat(depth),
                    " else 0".repeat(depth)
                ),
            )
        }
        9 => {
            // a long line: blanks (the next token lands far to the right) or a long name
            let t = pick(rng);
            if rng.bool() {
                insert_at(t.start, &" ".repeat(70_000))
            } else {
                splice(t, &"x".repeat(rng.usize(1_000..100_000)))
            }
        }
        10 => {
            // nested if-equations around the first equation section
            let Some(at) = text.find("equation") else {
                return splice(pick(rng), "");
            };
            let depth = [10, 1_000][rng.usize(..2)];
            let at = at + "equation".len();
            format!(
                "{}\n{}x = 1;\n{}{}",
                &text[..at],
                "if time < 1 then\n".repeat(depth),
                "else x = 2; end if;\n".repeat(depth),
                &text[at..]
            )
        }
        12 => {
            // a modifier given twice: `(k = v` becomes `(k = 0, k = v`
            let at: Vec<(usize, &str)> = toks
                .windows(3)
                .filter(|w| {
                    &text[w[0].start..w[0].end] == "("
                        && text[w[1].start..w[1].end].starts_with(|c: char| c.is_ascii_alphabetic())
                        && &text[w[2].start..w[2].end] == "="
                        && !text[w[2].end..].starts_with('=')
                })
                .map(|w| (w[1].start, &text[w[1].start..w[1].end]))
                .collect();
            if at.is_empty() {
                return splice(pick(rng), "");
            }
            let (pos, name) = at[rng.usize(..at.len())];
            insert_at(pos, &format!("{name} = 0, "))
        }
        13 => {
            // a Boolean where a number was
            let nums: Vec<Token> = toks.iter().copied().filter(|t| t.number).collect();
            let t = if nums.is_empty() {
                pick(rng)
            } else {
                nums[rng.usize(..nums.len())]
            };
            splice(
                t,
                ["true", "false", "(time > 0.5)", "not true"][rng.usize(..4)],
            )
        }
        _ => {
            // a token replaced by another token of the file
            let (a, b) = (pick(rng), pick(rng));
            splice(a, &text[b.start..b.end])
        }
    }
}

/// The binary under test: `HMCC_FUZZ_BIN`, else the one cargo built.
fn binary() -> PathBuf {
    std::env::var_os("HMCC_FUZZ_BIN")
        .map_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_hmcc")), PathBuf::from)
}

/// What went wrong with one run, if anything.
fn judge(args: &[&str], dir: &Path, file: &str) -> Result<Option<i32>, String> {
    let mut child = Command::new(binary())
        .current_dir(dir)
        .args(args)
        .env_remove("HMC_PATH")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot run hmcc: {e}"))?;
    let mut err = child.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        s
    });
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().map_err(|e| e.to_string())? {
            break s;
        }
        if started.elapsed() > RUN_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!("{args:?}: still running after {RUN_LIMIT:?}"));
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let stderr = String::from_utf8_lossy(&reader.join().unwrap_or_default()).into_owned();
    let head: String = stderr.chars().take(600).collect();
    let Some(code) = status.code() else {
        return Err(format!(
            "{args:?}: killed by a signal ({status}); stderr: {head}"
        ));
    };
    if stderr.contains("panicked") || stderr.contains("internal compiler error") {
        return Err(format!("{args:?}: panic: {head}"));
    }
    match code {
        0 => Ok(Some(0)),
        1 | 2 => {
            // a compile error names a location; a run error at least names something
            let located = stderr.lines().any(|l| {
                let mut it = l.split(':');
                let f = it.next().unwrap_or("");
                let line = it.next().is_some_and(|x| x.parse::<u32>().is_ok());
                let col = it.next().is_some_and(|x| x.parse::<u32>().is_ok());
                f.ends_with(".hmc") && line && col
            });
            let simulating = args[0] == "simulate";
            if !stderr.contains("error") || !(located || stderr.contains(file) || simulating) {
                return Err(format!(
                    "{args:?}: exit {code} without a located message: {head}"
                ));
            }
            Ok(Some(code))
        }
        other => Err(format!("{args:?}: exit code {other}; stderr: {head}")),
    }
}

#[test]
fn mutants_of_the_shipped_models_never_crash_or_hang() {
    let count: usize = std::env::var("HMCC_FUZZ_MUTANTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_MUTANTS);
    let seed: u64 = std::env::var("HMCC_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(11);
    let keep = std::env::var_os("HMCC_FUZZ_KEEP").map(PathBuf::from);
    let seeds = seeds();
    let base = std::env::temp_dir().join(format!("hmcc-fuzz-{}", std::process::id()));
    let next = AtomicUsize::new(0);
    let failures = Mutex::new(Vec::<String>::new());
    let tally = Mutex::new([0usize; 3]);
    // runs of hmcc: a check per mutant, and a simulate per mutant that passed it
    let runs = AtomicUsize::new(0);
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(4);
    let started = Instant::now();
    std::thread::scope(|s| {
        for w in 0..workers {
            let (seeds, base, next, failures, tally, keep, runs) =
                (&seeds, &base, &next, &failures, &tally, &keep, &runs);
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= count {
                        break;
                    }
                    // a directory of its own: a mutated library file must not be found by
                    // the next mutant
                    let dir = base.join(format!("w{w}-{i}"));
                    std::fs::create_dir_all(&dir).expect("scratch dir");
                    let mut rng = fastrand::Rng::with_seed(seed.wrapping_mul(1_000_003) ^ i as u64);
                    let (name, text) = &seeds[rng.usize(..seeds.len())];
                    let mut mutant = mutate(text, &mut rng);
                    if rng.usize(..4) == 0 {
                        // a second mutation on top of the first
                        mutant = mutate(&mutant, &mut rng);
                    }
                    let bytes_mutant = rng.usize(..40) == 0;
                    let path = dir.join(name);
                    if bytes_mutant {
                        // invalid UTF-8 or random bytes
                        let mut b = mutant.into_bytes();
                        let at = rng.usize(..=b.len());
                        b.splice(at..at, [0xff, 0xfe, 0x80, rng.u8(..)]);
                        std::fs::write(&path, &b).expect("write mutant");
                    } else {
                        std::fs::write(&path, &mutant).expect("write mutant");
                    }
                    let mut outcome = judge(&["check", name], &dir, name);
                    runs.fetch_add(1, Ordering::Relaxed);
                    if let Ok(Some(0)) = outcome {
                        runs.fetch_add(1, Ordering::Relaxed);
                        outcome = judge(
                            &[
                                "simulate",
                                name,
                                "--stop-time",
                                "0.05",
                                "--interval",
                                "0.01",
                                "-o",
                                "out.csv",
                            ],
                            &dir,
                            name,
                        );
                    }
                    match outcome {
                        Ok(Some(c)) => tally.lock().expect("tally")[c as usize] += 1,
                        Ok(None) => {}
                        Err(e) => {
                            let mut msg = format!("mutant {i} (seed {seed}) of {name}: {e}");
                            if let Some(k) = keep {
                                let _ = std::fs::create_dir_all(k);
                                let kept = k.join(format!("mutant_{seed}_{i}_{name}"));
                                let _ = std::fs::copy(&path, &kept);
                                msg.push_str(&format!(" (kept as {})", kept.display()));
                            }
                            failures.lock().expect("failures").push(msg);
                        }
                    }
                    let _ = std::fs::remove_dir_all(&dir);
                }
            });
        }
    });
    let _ = std::fs::remove_dir_all(&base);
    let t = tally.into_inner().expect("tally");
    let failures = failures.into_inner().expect("failures");
    eprintln!(
        "{count} mutants (seed {seed}), {} runs, in {:.1} s: {} ok, {} model errors, {} usage errors, {} failures",
        runs.load(Ordering::Relaxed),
        started.elapsed().as_secs_f64(),
        t[0],
        t[1],
        t[2],
        failures.len()
    );
    assert!(
        failures.is_empty(),
        "{} of {count} mutants failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
