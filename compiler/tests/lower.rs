//! Index reduction, state selection and alias elimination on models written in `.hmc`.

use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::lower::StructuralReport;
use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;

struct StdlibLoader;

impl SourceLoader for StdlibLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../stdlib")
            .join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (format!("<stdlib>/{name}.hmc"), t))
    }
}

fn compile(path: &str) -> Result<(DaeSystem, StructuralReport), String> {
    let full = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let text = std::fs::read_to_string(&full).map_err(|e| e.to_string())?;
    let input = CompileInput {
        file_name: path.to_string(),
        text,
        model: None,
        overrides: vec![],
    };
    let fl = flatten_file(&mut StdlibLoader, &input)
        .map_err(|f| hmcc_lang::render(&f.sources, &f.diagnostics))?;
    lower(&fl.flat).map_err(|d| hmcc_lang::render(&fl.sources, &d))
}

fn states(dae: &DaeSystem) -> Vec<String> {
    let mut s: Vec<String> = dae
        .variables
        .iter()
        .filter(|v| v.role == VarRole::State)
        .map(|v| v.name.clone())
        .collect();
    s.sort();
    s
}

#[test]
fn pendulum_reaches_index_one_with_a_position_and_its_velocity() {
    let (dae, rep) = compile("tests/data/structure/pendulum.hmc").unwrap();
    let st = states(&dae);
    assert!(st == ["vx", "x"] || st == ["vy", "y"], "states {st:?}");
    // the constraint is differentiated twice, and vx/vy equations once each
    assert!(
        rep.differentiated
            .iter()
            .filter(|d| d.contains("x ^ 2") || d.contains("x^2"))
            .count()
            >= 1,
        "{:?}",
        rep.differentiated
    );
    assert_eq!(rep.differentiated.len(), 4, "{:?}", rep.differentiated);
    assert_eq!(dae.unknowns.len(), dae.residuals.len());
    assert_eq!(dae.unknowns.iter().filter(|u| u.differential).count(), 2);
}

#[test]
fn ideal_gear_keeps_one_pair_of_states() {
    let (dae, _) = compile("tests/data/structure/gear.hmc").unwrap();
    assert_eq!(states(&dae), ["phi1", "w1"]);
    let (dae, _) = compile("tests/data/structure/gear_stdlib.hmc").unwrap();
    let st = states(&dae);
    assert_eq!(st.len(), 2, "{st:?}");
    assert!(
        st.iter().any(|s| s.ends_with(".phi")) && st.iter().any(|s| s.ends_with(".w")),
        "{st:?}"
    );
}

#[test]
fn planetary_with_three_inertias_keeps_two_pairs() {
    let (dae, _) = compile("tests/data/structure/planetary.hmc").unwrap();
    let st = states(&dae);
    assert_eq!(st.len(), 4, "{st:?}");
    let positions = st.iter().filter(|s| s.starts_with("phi")).count();
    assert_eq!(positions, 2, "{st:?}");
}

#[test]
fn state_select_prefer_is_honoured() {
    let (dae, _) = compile("tests/data/structure/prefer.hmc").unwrap();
    assert_eq!(states(&dae), ["phi2", "w2"]);
}

#[test]
fn alias_elimination_shrinks_the_inertia_model() {
    let (_, rep) = compile("../tests/components/inertia_torque.hmc").unwrap();
    let counts: Vec<(&str, usize, usize)> = rep
        .stages
        .iter()
        .map(|(s, u, e)| (s.as_str(), *u, *e))
        .collect();
    // 19 flat unknowns; 12 are connection aliases or constants; index reduction adds the two
    // derivative variables of the support; IDA carries phi and w only.
    assert_eq!(
        counts,
        [
            ("flat", 19, 19),
            ("alias", 7, 7),
            ("reduced", 9, 9),
            ("ida", 2, 2)
        ]
    );
    assert_eq!(rep.aliases, 12);
}
