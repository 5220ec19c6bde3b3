//! Units and descriptions through alias elimination: a column takes the unit and description
//! of its own declaration even when alias elimination merged it with a variable of another
//! unit through a scale (rad/s vs 1/min, m vs km), in the result, in the MAT `description`
//! and in the shift-quality metrics, which read the speed column's own unit.

use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
use hmcc_compiler::resolve::SourceLoader;
use hmcc_runtime::metrics::{shift_quality, ShiftQualitySpec};
use hmcc_runtime::output::mat::write_mat;
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::{CompiledModel, SimOptions};

/// No library: the model is self-contained.
struct NoLibrary;

impl SourceLoader for NoLibrary {
    fn load(&mut self, _: &str) -> Option<(String, String)> {
        None
    }
}

/// A shaft whose speed is declared in rad/s and, as an alias, in 1/min; a position in m and
/// km; a speed dip after t = 1 so the shift-quality metrics have something to measure.
const MODEL: &str = r#"
model UnitAliases "Aliases that differ from their representative by a unit scale"
  parameter Real tau(unit = "s") = 0.2 "Time constant";
  Real w(unit = "rad/s", start = 30, fixed = true) "Shaft speed";
  Real n(unit = "1/min") "Shaft speed in revolutions per minute";
  Real x(unit = "m", start = 0, fixed = true) "Distance";
  Real x_km(unit = "km") "Distance in kilometres";
  Real torque(unit = "N.m") "Load torque";
equation
  tau * der(w) = (if time < 1 then 0 else -5 * (time - 1) * exp(-(time - 1) / 0.1));
  n = w * 30 / 3.141592653589793;
  der(x) = 0.5 * w;
  x_km = x / 1000;
  torque = 100 + der(w);
  annotation(experiment(StopTime = 3, Interval = 0.001));
end UnitAliases;
"#;

fn simulate() -> SimResult {
    let input = CompileInput {
        file_name: "UnitAliases.hmc".to_string(),
        text: MODEL.to_string(),
        model: None,
        overrides: vec![],
    };
    let flat = flatten_file(&mut NoLibrary, &input)
        .unwrap_or_else(|f| panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)));
    let (dae, _) =
        lower(&flat.flat).unwrap_or_else(|d| panic!("{}", hmcc_lang::render(&flat.sources, &d)));
    // the scaled pairs really were merged, so the test exercises alias columns
    let aliases: Vec<&str> = dae.aliases.iter().map(|a| a.name.as_str()).collect();
    assert!(
        aliases.contains(&"n") || aliases.contains(&"w"),
        "{aliases:?}"
    );
    assert!(
        aliases.contains(&"x_km") || aliases.contains(&"x"),
        "{aliases:?}"
    );
    let model = CompiledModel::new(&dae).unwrap();
    model.simulate(&SimOptions::from_experiment(&dae)).unwrap()
}

#[test]
fn every_column_has_its_own_unit_and_description() {
    let r = simulate();
    let unit = |n: &str| r.columns[r.column(n).unwrap()].unit.clone();
    assert_eq!(unit("w").as_deref(), Some("rad/s"));
    assert_eq!(unit("n").as_deref(), Some("1/min"));
    assert_eq!(unit("x").as_deref(), Some("m"));
    assert_eq!(unit("x_km").as_deref(), Some("km"));
    let col = |n: &str| &r.columns[r.column(n).unwrap()];
    assert_eq!(col("n").label(), "n [1/min]");
    assert_eq!(
        col("n").described(),
        "Shaft speed in revolutions per minute [1/min]"
    );
    assert_eq!(col("x_km").described(), "Distance in kilometres [km]");
    assert_eq!(col("tau").described(), "Time constant [s]");
    // the values follow the scale
    let (w, n) = (r.series("w").unwrap(), r.series("n").unwrap());
    let (x, km) = (r.series("x").unwrap(), r.series("x_km").unwrap());
    for i in 0..r.time.len() {
        assert!((n[i] - w[i] * 30.0 / std::f64::consts::PI).abs() <= 1e-12 * n[i].abs());
        assert!((km[i] - x[i] / 1000.0).abs() <= 1e-15 * (1.0 + x[i].abs()));
    }
    // columns in declaration order
    let names: Vec<&str> = r.columns.iter().map(|c| c.name.as_str()).collect();
    let pos = |n| names.iter().position(|&m| m == n).unwrap();
    assert!(pos("tau") < pos("w") && pos("w") < pos("n") && pos("n") < pos("x"));
    assert!(pos("x") < pos("x_km") && pos("x_km") < pos("torque"));
}

#[test]
fn mat_descriptions_carry_the_columns_own_units() {
    let r = simulate();
    let dir = std::env::temp_dir().join(format!("hmcc-units-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("units.mat");
    write_mat(&r, None, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    for d in [
        "Shaft speed [rad/s]",
        "Shaft speed in revolutions per minute [1/min]",
        "Distance [m]",
        "Distance in kilometres [km]",
    ] {
        assert!(text.contains(d), "no `{d}` in the MAT file");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn metrics_read_the_speed_columns_own_unit() {
    let r = simulate();
    let spec = |speed: &str| {
        let mut s = ShiftQualitySpec::new(speed, "torque", 1.0, 0.85, 29.0);
        s.pre_window = 0.5;
        s
    };
    let in_rad_s = shift_quality(&r, &spec("w")).unwrap();
    let in_rpm = shift_quality(&r, &spec("n")).unwrap();
    assert!(in_rad_s.impact_strength > 0.0);
    // the same physical speed gives the same metrics whatever unit the column is in
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
    assert!(
        same(in_rad_s.impact_strength, in_rpm.impact_strength),
        "J {} vs {}",
        in_rad_s.impact_strength,
        in_rpm.impact_strength
    );
    assert!(same(in_rad_s.velocity_drop, in_rpm.velocity_drop));
    assert!(same(in_rad_s.mean_speed_before, in_rpm.mean_speed_before));
    assert!(same(in_rad_s.mean_speed_before, 30.0));
}
