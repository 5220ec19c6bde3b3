//! Embeds the standard library into the `hmcc` binary.
//!
//! Contract: every `stdlib/*.hmc` file becomes one entry `(stem, text)` of the generated
//! `$OUT_DIR/stdlib.rs`, which holds `pub static STDLIB: &[(&str, &str)]` sorted by name; the
//! file stem is the name of the top-level package the file defines. The build reruns when
//! anything under `stdlib/` changes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn main() {
    println!("cargo:rerun-if-changed=stdlib");
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let dir = manifest.join("stdlib");
    let mut entries: Vec<(String, PathBuf)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "hmc"))
        .filter_map(|p| Some((p.file_stem()?.to_str()?.to_string(), p)))
        .collect();
    entries.sort();
    let mut out = String::from(
        "/// The embedded standard library: (top-level package name, file text), sorted by name.\n",
    );
    out.push_str("pub static STDLIB: &[(&str, &str)] = &[\n");
    for (name, path) in &entries {
        println!("cargo:rerun-if-changed={}", path.display());
        writeln!(
            out,
            "    ({name:?}, include_str!({:?})),",
            path.display().to_string()
        )
        .expect("writing to a String");
    }
    out.push_str("];\n");
    let out_dir = std::env::var("OUT_DIR").expect("cargo sets OUT_DIR");
    std::fs::write(Path::new(&out_dir).join("stdlib.rs"), out).expect("cannot write stdlib.rs");
}
