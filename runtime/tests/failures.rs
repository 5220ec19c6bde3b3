//! Failures that explain themselves (issue 14): a value that is not finite names the equation,
//! its location and the operation with the values at the failure.

mod common;

use common::*;
use hmcc_runtime::error::SimError;
use hmcc_runtime::simulate::SimOptions;

fn fail(text: &str) -> SimError {
    let m = compile_text("failures.hmc", text.to_string(), None);
    let o = SimOptions::from_experiment(m.dae());
    match m.simulate(&o) {
        Ok(_) => panic!("the run succeeded"),
        Err(e) => e,
    }
}

#[test]
fn sqrt_of_a_negative_number_names_the_operation_and_the_equation() {
    // h falls at 0.2 + sqrt(h - 0.5) and reaches 0.5 before t = 1
    let text = "model Tank Real h(start = 1, fixed = true); Real q;\n\
         equation q = sqrt(h - 0.5);\n  der(h) = -q - 0.2; end Tank;";
    let e = fail(text);
    assert_eq!(e.code(), "E0405", "{e}");
    assert!(e.message.contains("sqrt of the negative number"), "{e}");
    assert!(e.message.contains("`sqrt(h - 0.5)`"), "{e}");
    assert_eq!(e.equations[0].text, "der(h) = -q - 0.2");
    assert!(e.equations[0].value.is_nan());
    // the equation's location in the text
    let at = text.find("der(h) = -q - 0.2").unwrap();
    assert_eq!(e.equations[0].loc.span.start as usize, at);
    let t = e.time.unwrap();
    assert!(t > 0.5 && t < 1.0, "{t}");
}

#[test]
fn log_of_a_state_that_reaches_zero() {
    let e = fail(
        "model L Real x(start = 1, fixed = true); Real z(start = 0, fixed = true); \
         equation der(x) = -2; der(z) = log(x); end L;",
    );
    assert_eq!(e.code(), "E0405", "{e}");
    assert!(
        e.message.contains("logarithm of") && e.message.contains("`log(x)`"),
        "{e}"
    );
    assert!((e.time.unwrap() - 0.5).abs() < 1e-6, "{e}");
}

#[test]
fn a_non_finite_start_names_the_operation_at_initialization() {
    let e = fail(
        "model I Real x(start = 1, fixed = true); Real p; Real w(start = -2, fixed = true); \
         equation der(x) = -x * p; p * p + p = log(w + x * 0); der(w) = 1; end I;",
    );
    assert_eq!(e.code(), "E0403", "{e}");
    assert!(e.message.contains("logarithm of -2"), "{e}");
}

#[test]
fn division_and_mod_by_zero_are_named() {
    let e = fail(
        "model D Real x(start = 1, fixed = true); Real k(start = 0, fixed = true); \
         equation der(k) = 0; der(x) = 1 / k; end D;",
    );
    assert!(
        e.message.contains("division by zero") && e.message.contains("`k` = 0"),
        "{e}"
    );
    let e = fail(
        "model M Real x(start = 1, fixed = true); Real k(start = 0, fixed = true); \
         equation der(k) = 0; der(x) = noEvent(mod(x, k)); end M;",
    );
    assert!(e.message.contains("mod by zero"), "{e}");
}
