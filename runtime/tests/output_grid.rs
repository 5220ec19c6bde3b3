//! The output grid from one interpolating polynomial per IDA step: on the CoupledClutches
//! benchmark (events, torn loops, columns that read y'), every recorded value equals the
//! value of the per-point `IDAGetDky` path to round-off, on the same rows.

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use hmcc_runtime::simulate::{CompiledModel, Interpolation, SimOptions};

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
fn step_polynomial_matches_per_point_interpolation() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("models/coupled_clutches.hmc");
    let text = std::fs::read_to_string(&path).expect("model file");
    let input = CompileInput {
        file_name: path.display().to_string(),
        text,
        model: None,
        overrides: vec![],
    };
    let flat = flatten_file(&mut DirLoader(root.join("stdlib")), &input)
        .unwrap_or_else(|f| panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)));
    let (dae, _) =
        lower(&flat.flat).unwrap_or_else(|d| panic!("{}", hmcc_lang::render(&flat.sources, &d)));
    let model = CompiledModel::new(&dae).unwrap();
    let mut o = SimOptions::from_experiment(&dae);
    o.stop_time = 1.5;
    o.interval = 1e-3;
    let fast = model.simulate(&o).unwrap();
    o.interpolation = Interpolation::PerPoint;
    let reference = model.simulate(&o).unwrap();

    assert_eq!(fast.columns, reference.columns);
    assert_eq!(fast.time, reference.time, "the rows differ");
    assert_eq!(fast.event_times, reference.event_times);
    assert!(fast.time.len() > 1500, "{} rows", fast.time.len());
    // some recorded columns read y' (accelerations), so both interpolants are exercised
    assert!(fast.columns.iter().any(|c| c.name.ends_with(".a")));
    let mut worst: (f64, &str) = (0.0, "");
    for (c, col) in fast.columns.iter().enumerate() {
        let scale = reference
            .data
            .iter()
            .map(|r| r[c].abs())
            .fold(0.0, f64::max)
            .max(1e-300);
        for (a, b) in fast.data.iter().zip(&reference.data) {
            let d = (a[c] - b[c]).abs() / scale;
            if d > worst.0 {
                worst = (d, &col.name);
            }
        }
    }
    // Horner on the Taylor coefficients and IDA's Newton form agree to round-off
    assert!(
        worst.0 < 1e-9,
        "largest relative difference {:e} in {}",
        worst.0,
        worst.1
    );
}

/// A run that records a few columns interpolates only the unknowns those columns read: its
/// values are those of the same columns in a run that records every column, bit for bit, on
/// the same rows (an unknown left out of the interpolation would leave a stale value).
#[test]
fn recording_a_subset_gives_the_same_values_as_recording_everything() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let path = root.join("models/coupled_clutches.hmc");
    let text = std::fs::read_to_string(&path).expect("model file");
    let input = CompileInput {
        file_name: path.display().to_string(),
        text,
        model: None,
        overrides: vec![],
    };
    let flat = flatten_file(&mut DirLoader(root.join("stdlib")), &input)
        .unwrap_or_else(|f| panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)));
    let (dae, _) =
        lower(&flat.flat).unwrap_or_else(|d| panic!("{}", hmcc_lang::render(&flat.sources, &d)));
    let model = CompiledModel::new(&dae).unwrap();
    let mut o = SimOptions::from_experiment(&dae);
    o.stop_time = 1.5;
    o.interval = 1e-3;
    let all = model.simulate(&o).unwrap();
    // a state, an acceleration (read from y') and a torque of a torn loop
    let picked = ["J2.w", "J3.a", "J4.flange_a.tau"];
    o.outputs = Some(picked.iter().map(|s| s.to_string()).collect());
    let some = model.simulate(&o).unwrap();
    assert_eq!(some.time, all.time, "the rows differ");
    let names: Vec<&str> = some.columns.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, picked);
    for (k, name) in picked.iter().enumerate() {
        let c = all.column(name).unwrap();
        let varies = all.data.iter().any(|r| r[c] != all.data[0][c]);
        assert!(varies, "{name} is constant: it tests nothing");
        for (row, (a, b)) in some.data.iter().zip(&all.data).enumerate() {
            assert_eq!(a[k].to_bits(), b[c].to_bits(), "{name} at row {row}");
        }
    }
}
