//! Links SUNDIALS and SuiteSparse statically into the FMU's shared library.
//!
//! Contract: `sundials-sys` and `hmcc-runtime` ask for `-lsundials_*` and `-lklu`. For the
//! cdylib only, this script adds a search directory holding nothing but the static archives
//! (links to Debian's `.a` files), which the linker searches before the system directories, so
//! those names resolve to the archives; the archives' own dependencies (AMD, COLAMD, BTF,
//! SuiteSparse_config) follow. The `hmcc` binary and the rlib are not affected.

use std::path::{Path, PathBuf};

/// The archives the FMU links, by library name.
const STATIC_LIBS: &[&str] = &[
    "sundials_ida",
    "sundials_nvecserial",
    "sundials_sunlinsolband",
    "sundials_sunlinsoldense",
    "sundials_sunlinsolpcg",
    "sundials_sunlinsolspbcgs",
    "sundials_sunlinsolspfgmr",
    "sundials_sunlinsolspgmr",
    "sundials_sunlinsolsptfqmr",
    "sundials_sunmatrixband",
    "sundials_sunmatrixdense",
    "sundials_sunmatrixsparse",
    "sundials_sunnonlinsolfixedpoint",
    "sundials_sunnonlinsolnewton",
    "sundials_sunlinsolklu",
    "klu",
    "amd",
    "colamd",
    "btf",
    "suitesparseconfig",
];

/// Libraries the archives need that nothing else names, in link order.
const TRAILING: &[&str] = &["klu", "amd", "colamd", "btf", "suitesparseconfig", "m"];

fn find_archive(name: &str, dirs: &[PathBuf]) -> Option<PathBuf> {
    dirs.iter()
        .map(|d| d.join(format!("lib{name}.a")))
        .find(|p| p.is_file())
}

fn main() {
    println!("cargo:rerun-if-env-changed=HMCC_STATIC_LIB_DIR");
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Ok(d) = std::env::var("HMCC_STATIC_LIB_DIR") {
        dirs.push(PathBuf::from(d));
    }
    dirs.push(PathBuf::from("/usr/lib/x86_64-linux-gnu"));
    dirs.push(PathBuf::from("/usr/lib64"));
    dirs.push(PathBuf::from("/usr/lib"));
    dirs.push(PathBuf::from("/usr/local/lib"));
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("static");
    std::fs::create_dir_all(&out).expect("cannot create the static library directory");
    for name in STATIC_LIBS {
        let Some(src) = find_archive(name, &dirs) else {
            panic!(
                "lib{name}.a not found in {dirs:?}: the FMU links SUNDIALS and SuiteSparse \
                 statically; install libsundials-dev and libsuitesparse-dev, or set \
                 HMCC_STATIC_LIB_DIR"
            );
        };
        println!("cargo:rerun-if-changed={}", src.display());
        let dst = out.join(format!("lib{name}.a"));
        link_or_copy(&src, &dst);
    }
    println!("cargo:rustc-cdylib-link-arg=-L{}", out.display());
    // The shipped library carries symbols but no debug information (it is copied into
    // every FMU).
    println!("cargo:rustc-cdylib-link-arg=-Wl,--strip-debug");
    for name in TRAILING {
        println!("cargo:rustc-cdylib-link-arg=-l{name}");
    }
}

fn link_or_copy(src: &Path, dst: &Path) {
    let _ = std::fs::remove_file(dst);
    if std::os::unix::fs::symlink(src, dst).is_err() {
        std::fs::copy(src, dst).expect("cannot copy a static library");
    }
}
