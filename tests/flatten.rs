//! Snapshot tests of `hmcc flatten`: the canonical flat text of every shipped model
//! (`models/*.hmc`) and every component test model (`tests/components/*.hmc`), and the reduced
//! system (`--stage reduced`) of every shipped model. One snapshot per file, named after it
//! (`flat@<stem>`, `reduced@<stem>`). Each file must also flatten with exit code 0 and nothing
//! on stderr, and the flat text must end with the model's `end` line.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `.hmc` files of a directory of the repository, sorted by name.
fn hmc_files(dir: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
        .unwrap_or_else(|e| panic!("cannot list {dir}: {e}"))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "{dir} holds no .hmc file");
    files
}

/// Runs `hmcc flatten` on a file given relative to the repository root; returns stdout.
fn flatten(file: &Path, extra: &[&str]) -> String {
    let rel = file
        .strip_prefix(root())
        .expect("file inside the repository");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(root())
        .arg("flatten")
        .arg(rel)
        .args(extra)
        .env_remove("HMC_PATH")
        .output()
        .expect("run hmcc");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "hmcc flatten {} {extra:?} failed:\n{stderr}",
        rel.display()
    );
    assert!(
        stderr.is_empty(),
        "hmcc flatten {} wrote to stderr:\n{stderr}",
        rel.display()
    );
    String::from_utf8(out.stdout).expect("UTF-8 output")
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .and_then(|s| s.to_str())
        .expect("file name")
        .to_string()
}

fn snapshot_flat(dir: &str) {
    for file in hmc_files(dir) {
        let text = flatten(&file, &[]);
        // the functions the model calls come before its `model` line
        let first = text
            .lines()
            .find(|l| l.starts_with("model "))
            .unwrap_or_default();
        let name = first
            .strip_prefix("model ")
            .unwrap_or_else(|| panic!("{}: no `model` header", file.display()));
        assert_eq!(
            text.lines().last(),
            Some(format!("end {name};").as_str()),
            "{}",
            file.display()
        );
        insta::assert_snapshot!(format!("flat@{}", stem(&file)), text);
    }
}

#[test]
fn flat_text_of_shipped_models() {
    snapshot_flat("models");
}

#[test]
fn flat_text_of_component_test_models() {
    snapshot_flat("tests/components");
}

#[test]
fn reduced_system_of_shipped_models() {
    for file in hmc_files("models") {
        let text = flatten(&file, &["--stage", "reduced"]);
        insta::assert_snapshot!(format!("reduced@{}", stem(&file)), text);
    }
}
