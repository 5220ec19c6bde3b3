//! The MSL CoupledClutches benchmark through the whole pipeline (stdlib + `models/`), checked
//! against the independent closed-form solution of the MSL setup (event times and final
//! speeds; the published tool results are in `tests/data/reference/coupled_clutches/`).

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use hmcc_runtime::simulate::{CompiledModel, SimOptions};

struct DirLoader(std::path::PathBuf);

impl SourceLoader for DirLoader {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = self.0.join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (p.display().to_string(), t))
    }
}

#[test]
fn coupled_clutches_events_and_final_speeds() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("models/coupled_clutches.hmc");
    let text = std::fs::read_to_string(&path).expect("model file");
    let mut loader = DirLoader(root.join("stdlib"));
    let input = CompileInput {
        file_name: path.display().to_string(),
        text,
        model: None,
        overrides: vec![],
    };
    let flat = flatten_file(&mut loader, &input)
        .unwrap_or_else(|f| panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)));
    let (dae, _) =
        lower(&flat.flat).unwrap_or_else(|d| panic!("{}", hmcc_lang::render(&flat.sources, &d)));
    let model = CompiledModel::new(&dae).unwrap();
    let mut o = SimOptions::from_experiment(&dae);
    o.stop_time = 1.5;
    o.tolerance = 1e-8;
    let r = model.simulate(&o).unwrap_or_else(|e| panic!("{e}"));
    // Exact event times of the lock and breakaway events (phase = pi/2 variant).
    for t in [
        0.4,
        0.709621475,
        0.791662359,
        0.831108506,
        0.9,
        0.906850193,
        1.000295860,
        1.143967492,
        1.25,
    ] {
        assert!(
            r.event_times.iter().any(|&e| (e - t).abs() < 1e-6),
            "no event near {t}: {:?}",
            r.event_times
        );
    }
    // Each crossing is reported once (no duplicates from round-off after the re-solve).
    assert!(r.event_times.len() <= 20, "{:?}", r.event_times);
    let last = |n: &str| *r.series(n).expect(n).last().expect("rows");
    assert!(
        (last("J1.w") - 3.247058).abs() < 1e-5,
        "J1.w = {}",
        last("J1.w")
    );
    for n in ["J2.w", "J3.w", "J4.w"] {
        assert!((last(n) - 2.463187).abs() < 1e-5, "{n} = {}", last(n));
    }
    assert_eq!(last("clutch1.mode"), 2.0);
    assert_eq!(last("clutch2.mode"), 0.0);
    assert_eq!(last("clutch3.mode"), 0.0);
}
