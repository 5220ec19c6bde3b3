//! The fast hand-written parser against the pest grammar (`parse_fast` vs `parse_with_pest`)
//! on every `.hmc` file of the repository: parser fixtures (ok and err), the standard
//! library, the shipped models and the test models of the other crates. Where pest accepts,
//! the fast parser must build the identical tree (spans included); where pest rejects, the
//! fast parser must reject too; and `parse` must return exactly what pest returns, errors
//! included.

use hmcc_lang::parser::{parse_fast, parse_with_pest};
use hmcc_lang::{parse, SourceId};
use std::path::{Path, PathBuf};

/// All `.hmc` files below `dir`, recursively, sorted.
fn hmc_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    for p in paths {
        if p.is_dir() {
            hmc_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "hmc") {
            out.push(p);
        }
    }
}

/// Checks one text; returns whether pest accepted it.
fn check(label: &str, text: &str) -> bool {
    let pest = parse_with_pest(SourceId(0), text);
    let fast = parse_fast(text);
    assert_eq!(
        parse(SourceId(0), text),
        pest,
        "{label}: parse differs from the pest path"
    );
    match (&pest, fast) {
        (Ok(reference), Some(tree)) => {
            assert!(
                tree == *reference,
                "{label}: the fast parser builds a different tree"
            );
            true
        }
        (Ok(_), None) => panic!("{label}: the fast parser gives up on a valid file"),
        (Err(_), None) => false,
        (Err(e), Some(_)) => panic!("{label}: the fast parser accepts what pest rejects: {e:?}"),
    }
}

#[test]
fn every_repository_file_parses_identically() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut files = Vec::new();
    for dir in [
        "lang/tests/data",
        "stdlib",
        "models",
        "tests",
        "compiler/tests",
    ] {
        hmc_files(&root.join(dir), &mut files);
    }
    let (mut accepted, mut rejected) = (0, 0);
    for p in &files {
        let text = std::fs::read_to_string(p).expect("readable");
        let label = p.display().to_string();
        let ok = check(&label, &text);
        let in_err_dir = label.contains("/parse/err/");
        if label.contains("/parse/") {
            assert_eq!(ok, !in_err_dir, "{label}: fixture outcome");
        }
        match ok {
            true => accepted += 1,
            false => rejected += 1,
        }
    }
    assert!(accepted >= 40, "only {accepted} accepted files");
    assert!(rejected >= 25, "only {rejected} rejected files");
}

#[test]
fn every_prefix_of_a_fixture_agrees() {
    // Truncations stop the input everywhere: inside tokens, strings, comments and blocks.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/parse/ok");
    let mut files = Vec::new();
    hmc_files(&path, &mut files);
    for p in files.iter().step_by(3) {
        let text = std::fs::read_to_string(p).expect("readable");
        for (cut, _) in text.char_indices().step_by(7) {
            check(&format!("{}[..{cut}]", p.display()), &text[..cut]);
        }
    }
}

fn model_with_rhs(rhs: &str) -> String {
    format!("model M\n  Real x;\nequation\n  x = {rhs};\nend M;\n")
}

#[test]
fn deep_nesting_is_left_to_pest() {
    // Within pest's limits but beyond the fast parser's: same result through the fallback.
    for n in [20, 30, 60] {
        let text = model_with_rhs(&format!("{}1{}", "(".repeat(n), ")".repeat(n)));
        let pest = parse_with_pest(SourceId(0), &text);
        assert!(pest.is_ok(), "{n} levels");
        assert_eq!(parse(SourceId(0), &text), pest);
        assert_eq!(parse_fast(&text).is_some(), n < 24, "{n} levels");
    }
}

#[test]
fn builder_checks_are_kept() {
    // Accepted by the grammar, rejected by the tree builder: the fast parser must not accept.
    for rhs in [
        "a < b < c",
        "a * -b",
        "a < not b",
        "99999999999999999999",
        "1e999",
        "\"\\q\"",
    ] {
        let text = model_with_rhs(rhs);
        assert!(parse_fast(&text).is_none(), "{rhs}");
        assert!(parse_with_pest(SourceId(0), &text).is_err(), "{rhs}");
    }
    // ... but only where the builder looks: an import's comment is never decoded.
    let text = "package P\n  import A.B \"\\q\";\nend P;\n";
    check("import comment", text);
    assert!(parse_fast(text).is_some());
    // A backtracked alternative does not leave its failed check behind: `x = "\q"` inside
    // an import's annotation is parsed but never built.
    let text = "package P\n  import A.B annotation(x = 1 < 2 < 3);\nend P;\n";
    check("import annotation", text);
}

#[test]
fn small_stacks_never_crash_the_fast_parser() {
    // Every nesting depth the fast parser handles, on stacks from tiny to ample: it parses
    // the same tree as pest on a big stack, or leaves the input to pest (E0102 there).
    for kib in [96, 128, 192, 512] {
        for n in (1..30).step_by(4) {
            let text = model_with_rhs(&format!("f({}1{})", "a[".repeat(n), "]".repeat(n)));
            let reference = parse_with_pest(SourceId(0), &text).expect("fits a test thread");
            let result = std::thread::Builder::new()
                .stack_size(kib << 10)
                .spawn(move || (parse_fast(&text), parse(SourceId(0), &text)))
                .expect("spawn")
                .join()
                .expect("no crash");
            if let (Some(tree), _) | (None, Ok(tree)) = &result {
                assert!(*tree == reference, "{n} levels on {kib} KiB");
            }
            if let (_, Err(e)) = &result {
                assert_eq!(e.code, "E0102", "{n} levels on {kib} KiB");
            }
        }
    }
}
