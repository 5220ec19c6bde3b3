//! Each lowering pass run alone on the value the passes before it hand on.

use super::*;
use crate::pipeline::{flatten_file, CompileInput};
use crate::resolve::SourceLoader;

/// No library: the test models are self-contained.
struct NoLibrary;

impl SourceLoader for NoLibrary {
    fn load(&mut self, _: &str) -> Option<(String, String)> {
        None
    }
}

fn flat(text: &str) -> FlatModel {
    let input = CompileInput {
        file_name: "test.hmc".into(),
        text: text.into(),
        model: None,
        overrides: vec![],
    };
    match flatten_file(&mut NoLibrary, &input) {
        Ok(f) => f.flat,
        Err(f) => panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)),
    }
}

/// A pendulum in Cartesian coordinates (index 3), with an alias `v = vx` and a discrete
/// counter.
const PENDULUM: &str = "model P
  parameter Real L = 1;
  Real x(start = 1, fixed = true);
  Real y;
  Real vx;
  Real vy;
  Real lambda;
  Real v;
  discrete Integer n;
equation
  der(x) = vx;
  der(y) = vy;
  der(vx) = -lambda * x;
  der(vy) = -lambda * y - 9.81;
  x^2 + y^2 = L^2;
  v = vx;
  n = 2;
end P;";

#[test]
fn equations_pass_separates_discrete_equations() {
    let flat = flat(PENDULUM);
    let wvars = attributes::working_table(&flat);
    assert_eq!(wvars.len(), flat.variables.len());
    assert_eq!(wvars[flat.var_id("x").unwrap()].start, Some(1.0));
    let mut report = StructuralReport::default();
    let eqs = equations::collect(&flat, &wvars, &mut report);
    assert_eq!(eqs.eqs.len(), 6);
    assert_eq!(eqs.discrete.len(), 1);
    assert_eq!(eqs.discrete[0].0, flat.var_id("n").unwrap());
    assert!(eqs.diags.is_empty());
    assert_eq!(report.stages, vec![("flat".to_string(), 6, 6)]);
}

#[test]
fn balance_pass_names_the_free_variable() {
    let flat = flat("model U\n  Real a;\n  Real b;\nequation\n  a = 1;\nend U;");
    let wvars = attributes::working_table(&flat);
    let eqs = equations::collect(&flat, &wvars, &mut StructuralReport::default());
    let d = balance::check(&eqs.eqs, &wvars, &flat).unwrap_err();
    assert_eq!(d.code, codes::UNDER_DETERMINED);
    assert!(d.message.contains("`b`"), "{}", d.message);
}

#[test]
fn alias_pass_removes_the_alias_and_structure_pass_reduces_the_index() {
    let flat = flat(PENDULUM);
    let mut report = StructuralReport::default();
    let mut wvars = attributes::working_table(&flat);
    let eqs = equations::collect(&flat, &wvars, &mut report);
    let mut aliased = alias::run(&flat, &mut wvars, eqs, &mut report).unwrap();
    assert_eq!(aliased.eqs.len(), 5);
    let v = flat.var_id("v").unwrap();
    assert_eq!(aliased.aliases[&v].var, flat.var_id("vx"));
    let structure = index_reduction::reduce(&flat, &mut wvars, &mut aliased, &mut report).unwrap();
    // the constraint is differentiated twice, the two velocity equations once each
    assert_eq!(
        report.differentiated.len(),
        4,
        "{:?}",
        report.differentiated
    );
    assert_eq!(structure.eqs.len(), 9);
    let roles = roles::assign(&wvars, structure, &mut report);
    assert_eq!(report.states.len(), 2, "{:?}", report.states);
    let sorted = blt::sort(&flat, &wvars, &roles, &mut report).unwrap();
    // every residual is either solved or left to IDA
    assert_eq!(
        sorted.assignments.len() + sorted.ida_eqs.len(),
        roles.residuals.len()
    );
    assert_eq!(sorted.ida_vars.len(), sorted.ida_eqs.len());
}

#[test]
fn initialization_pass_adds_fixed_starts() {
    let flat = flat(PENDULUM);
    let (dae, report) = lower_model(&flat).unwrap();
    assert!(dae
        .initial_equations
        .iter()
        .any(|r| r.text == "x = 1 (fixed start)"));
    let n_states = dae.unknowns.iter().filter(|u| u.differential).count();
    assert!(dae.initial_equations.len() >= n_states);
    assert!(report.defaulted_starts.len() <= n_states);
}
