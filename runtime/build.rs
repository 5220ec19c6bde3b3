//! Links SUNDIALS' KLU linear solver (Debian `libsundials-dev` + `libsuitesparse-dev`), whose
//! constructor `runtime/src/ida/ffi_klu.rs` declares by hand.

fn main() {
    println!("cargo:rustc-link-lib=sundials_sunlinsolklu");
    println!("cargo:rustc-link-lib=klu");
}
