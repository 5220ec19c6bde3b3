//! The rendered diagnostic of every error fixture, as `hmcc check` prints it.
//!
//! Each `tests/data/errors/*.hmc` file holds one kind of mistake (its first line names the
//! expected code). The binary must exit with code 1, print nothing on stdout, and render that
//! code; the whole stderr text is snapshotted (`error@<stem>`). The 20,000-deep parenthesis
//! fixture is generated here rather than stored.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn errors_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/errors")
}

/// Runs `hmcc check FILE` in `dir`, so that the file name in the diagnostics is `FILE`.
fn check_in(dir: &Path, file: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(dir)
        .args(["check", file])
        .env_remove("HMC_PATH")
        .output()
        .expect("run hmcc")
}

/// Asserts the contract of a model error and returns the rendered diagnostics.
fn model_error(out: &Output, what: &str) -> String {
    let stderr = String::from_utf8(out.stderr.clone()).expect("UTF-8 stderr");
    assert_eq!(
        out.status.code(),
        Some(1),
        "{what}: exit code; stderr:\n{stderr}"
    );
    assert!(out.stdout.is_empty(), "{what}: stdout should be empty");
    stderr
}

#[test]
fn every_error_fixture() {
    let mut files: Vec<String> = std::fs::read_dir(errors_dir())
        .expect("list tests/data/errors")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".hmc"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 13,
        "expected one fixture per error kind, found {files:?}"
    );
    for file in files {
        let text = std::fs::read_to_string(errors_dir().join(&file)).expect("read fixture");
        let code = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("// "))
            .and_then(|l| l.split(':').next())
            .unwrap_or_else(|| panic!("{file}: the first line must be `// EXXXX: ...`"))
            .to_string();
        let stderr = model_error(&check_in(&errors_dir(), &file), &file);
        assert!(
            stderr.contains(&format!("error[{code}]")),
            "{file}: expected {code}, got:\n{stderr}"
        );
        assert!(
            stderr.starts_with(&format!("{file}:")),
            "{file}: the diagnostic should start with FILE:LINE:COL:\n{stderr}"
        );
        let stem = file.trim_end_matches(".hmc");
        insta::assert_snapshot!(format!("error@{stem}"), stderr);
    }
}

#[test]
fn twenty_thousand_nested_parentheses() {
    const DEPTH: usize = 20_000;
    const PER_LINE: usize = 100;
    let dir = std::env::temp_dir().join(format!("hmcc-deep-parens-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    // the parentheses are spread over lines so that the excerpt stays short
    let open: Vec<String> = (0..DEPTH / PER_LINE)
        .map(|_| "(".repeat(PER_LINE))
        .collect();
    let close: Vec<String> = (0..DEPTH / PER_LINE)
        .map(|_| ")".repeat(PER_LINE))
        .collect();
    let text = format!(
        "model DeepParens\n  Real x;\nequation\n  x =\n{}\n1\n{};\nend DeepParens;\n",
        open.join("\n"),
        close.join("\n")
    );
    std::fs::write(dir.join("deep_parens.hmc"), text).expect("write fixture");
    let out = check_in(&dir, "deep_parens.hmc");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = model_error(&out, "deep_parens.hmc");
    assert!(stderr.starts_with("deep_parens.hmc:"), "{stderr}");
    insta::assert_snapshot!("error@deep_parens", stderr);
}
