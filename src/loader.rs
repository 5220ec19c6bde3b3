//! Where library classes come from: the `SourceLoader` of the CLI.
//!
//! Contract: a top-level name `N` is looked up, in order, in the `--lib` roots (in the order
//! given), the directories of `HMC_PATH` (colon-separated, empty entries skipped), the directory
//! of the model file, and finally the standard library embedded at build time. In a directory,
//! `N` is the file `N.hmc` or `N/package.hmc` (the first that exists). The first hit wins. The
//! display name of a file is its path as found; embedded files are shown as `<stdlib>/N.hmc`.
//! An unreadable file is skipped like a missing one, and the reason is kept in
//! [`LibraryLoader::problems`] so that the caller can report it.

use hmcc_compiler::resolve::SourceLoader;
use std::path::{Path, PathBuf};

mod embedded {
    include!(concat!(env!("OUT_DIR"), "/stdlib.rs"));
}

/// The standard library compiled into the binary: `(package name, text)`.
pub fn stdlib() -> &'static [(&'static str, &'static str)] {
    embedded::STDLIB
}

/// Looks up top-level classes in library directories and the embedded standard library.
#[derive(Debug, Clone, Default)]
pub struct LibraryLoader {
    roots: Vec<PathBuf>,
    problems: Vec<String>,
}

impl LibraryLoader {
    /// A loader searching `libs`, then `hmc_path` (the value of `HMC_PATH`), then `model_dir`,
    /// then the embedded standard library.
    pub fn new(libs: &[PathBuf], hmc_path: Option<&str>, model_dir: Option<&Path>) -> Self {
        let mut roots: Vec<PathBuf> = libs.to_vec();
        if let Some(p) = hmc_path {
            roots.extend(p.split(':').filter(|s| !s.is_empty()).map(PathBuf::from));
        }
        if let Some(d) = model_dir {
            roots.push(if d.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                d.to_path_buf()
            });
        }
        LibraryLoader {
            roots,
            problems: vec![],
        }
    }

    /// Library files that exist but could not be read, with the reason.
    pub fn problems(&self) -> &[String] {
        &self.problems
    }
}

impl SourceLoader for LibraryLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        if name.is_empty() || name.contains(['/', '\\', '.']) {
            return None;
        }
        for root in &self.roots {
            for candidate in [
                root.join(format!("{name}.hmc")),
                root.join(name).join("package.hmc"),
            ] {
                if !candidate.is_file() {
                    continue;
                }
                match std::fs::read_to_string(&candidate) {
                    Ok(text) => return Some((candidate.display().to_string(), text)),
                    Err(e) => self
                        .problems
                        .push(format!("cannot read {}: {e}", candidate.display())),
                }
            }
        }
        stdlib()
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| (format!("<stdlib>/{n}.hmc"), text.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hmcc-loader-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    #[test]
    fn embedded_stdlib_has_every_file() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("stdlib");
        let mut on_disk: Vec<String> = std::fs::read_dir(dir)
            .expect("stdlib dir")
            .filter_map(|e| e.ok()?.path().file_stem()?.to_str().map(String::from))
            .collect();
        on_disk.sort();
        let embedded: Vec<String> = stdlib().iter().map(|(n, _)| n.to_string()).collect();
        assert_eq!(on_disk, embedded);
        let mut l = LibraryLoader::new(&[], None, None);
        let (display, text) = l.load("Rotational").expect("Rotational is embedded");
        assert_eq!(display, "<stdlib>/Rotational.hmc");
        assert!(text.contains("package Rotational"));
    }

    #[test]
    fn search_order_and_package_dirs() {
        let a = scratch("a");
        let b = scratch("b");
        std::fs::write(a.join("Lib.hmc"), "package Lib end Lib;").expect("write");
        std::fs::write(b.join("Lib.hmc"), "package Lib \"b\" end Lib;").expect("write");
        std::fs::create_dir_all(b.join("Pkg")).expect("mkdir");
        std::fs::write(b.join("Pkg").join("package.hmc"), "package Pkg end Pkg;").expect("write");
        std::fs::write(
            b.join("Rotational.hmc"),
            "package Rotational end Rotational;",
        )
        .expect("write");
        let mut l = LibraryLoader::new(
            std::slice::from_ref(&a),
            Some(&format!(":{}", b.display())),
            None,
        );
        assert_eq!(
            l.load("Lib").map(|x| x.0),
            Some(a.join("Lib.hmc").display().to_string())
        );
        assert_eq!(
            l.load("Pkg").map(|x| x.0),
            Some(b.join("Pkg/package.hmc").display().to_string())
        );
        // a library root shadows the embedded standard library
        assert_eq!(
            l.load("Rotational").map(|x| x.0),
            Some(b.join("Rotational.hmc").display().to_string())
        );
        assert_eq!(l.load("Nothing"), None);
        assert_eq!(l.load("../Lib"), None);
        let mut m = LibraryLoader::new(&[], None, Some(&b));
        assert_eq!(
            m.load("Lib").map(|x| x.1),
            Some("package Lib \"b\" end Lib;".to_string())
        );
        let _ = std::fs::remove_dir_all(a);
        let _ = std::fs::remove_dir_all(b);
    }
}
