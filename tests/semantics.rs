//! Modelica semantics at the edges, through the `hmcc` binary: a model with no continuous
//! unknowns, and `when` clauses whose condition is already true at the start.

use std::process::Command;

fn run(name: &str, model: &str) -> (String, String) {
    let dir = std::env::temp_dir().join(format!("hmcc-sem-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{name}.hmc"));
    std::fs::write(&file, model).unwrap();
    let out = dir.join("out.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(&file)
        .args(["--vars", "*", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    (
        std::fs::read_to_string(&out).unwrap(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn column(csv: &str, name: &str) -> Vec<f64> {
    let mut lines = csv.lines();
    // every name is quoted, and a name may hold a comma (`t[1,2]`)
    let header: Vec<&str> = lines
        .next()
        .unwrap()
        .trim()
        .trim_matches('"')
        .split("\",\"")
        .collect();
    let c = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no {name} in {header:?}"));
    lines
        .map(|l| l.split(',').nth(c).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn a_model_without_unknowns_simulates() {
    let (csv, _) = run(
        "noUnknowns",
        "model NoUnknowns\n  Blocks.Sources.Constant c(k = 5);\nend NoUnknowns;\n",
    );
    let y = column(&csv, "c.y");
    assert!(y.len() > 100 && y.iter().all(|v| *v == 5.0));
    // the internal dummy state IDA needs is not a result column
    assert!(!csv.lines().next().unwrap().contains('$'));
}

#[test]
fn when_does_not_fire_at_the_start_unless_through_initial() {
    let model = "model W\n  Boolean on;\n  discrete Real d(start = -1, fixed = true);\n  discrete Real k(start = 0, fixed = true);\n  discrete Real n(start = 0, fixed = true);\nequation\n  on = time < 0.5;\n  when on then\n    d = time + 5;\n  end when;\n  when initial() then\n    k = 7;\n  end when;\n  when not on then\n    n = time;\n  end when;\nend W;\n";
    let (csv, _) = run("w", model);
    // `on` is true from the start: its when-clause never fires
    assert!(column(&csv, "d").iter().all(|v| *v == -1.0));
    // initial() fires once, at the start
    assert!(column(&csv, "k").iter().all(|v| *v == 7.0));
    // `not on` rises at t = 0.5 (a time event): n takes that time exactly
    let n = column(&csv, "n");
    assert_eq!(*n.last().unwrap(), 0.5);
}

#[test]
fn a_non_finite_observed_variable_stops_the_run_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("hmcc-sem-{}-nan", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("nan.hmc");
    let model = "model Nan\n  Real x(start = 0, fixed = true);\n  Real y;\nequation\n  der(x) = 1;\n  y = sqrt(0.5 - x);\nend Nan;\n";
    std::fs::write(&file, model).unwrap();
    let out = dir.join("nan.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(&file)
        .arg("-o")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("`y` is NaN"), "{err}");
    assert!(!out.exists());
}

/// θ'' = −(g/L) sin θ by classical RK4 with a small step: an independent reference for the
/// index-3 Cartesian pendulum (θ from the downward vertical, x = L sin θ, y = −L cos θ).
fn pendulum_reference(theta0: f64, t_end: f64, g: f64, l: f64) -> (f64, f64) {
    let f = |th: f64| -(g / l) * th.sin();
    let (mut th, mut om) = (theta0, 0.0);
    let n = 200_000;
    let h = t_end / n as f64;
    for _ in 0..n {
        let (k1t, k1o) = (om, f(th));
        let (k2t, k2o) = (om + 0.5 * h * k1o, f(th + 0.5 * h * k1t));
        let (k3t, k3o) = (om + 0.5 * h * k2o, f(th + 0.5 * h * k2t));
        let (k4t, k4o) = (om + h * k3o, f(th + h * k3t));
        th += h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
        om += h / 6.0 * (k1o + 2.0 * k2o + 2.0 * k3o + k4o);
    }
    (l * th.sin(), -l * th.cos())
}

#[test]
fn cartesian_pendulum_index_three_matches_the_angle_formulation() {
    let model = "model P\n  parameter Real L = 1;\n  parameter Real g = 9.81;\n  Real x(start = 0.6, fixed = true);\n  Real y(start = -0.8);\n  Real vx(start = 0, fixed = true);\n  Real vy;\n  Real lambda;\n  Real drift = x ^ 2 + y ^ 2 - L ^ 2;\nequation\n  der(x) = vx;\n  der(y) = vy;\n  der(vx) = -lambda * x;\n  der(vy) = -lambda * y - g;\n  x ^ 2 + y ^ 2 = L ^ 2;\n  annotation(experiment(StopTime = 3, Interval = 0.01, Tolerance = 1e-8));\nend P;\n";
    let (csv, _) = run("pendulum", model);
    let (x, y, drift) = (column(&csv, "x"), column(&csv, "y"), column(&csv, "drift"));
    let (xr, yr) = pendulum_reference(0.6f64.asin(), 3.0, 9.81, 1.0);
    let (xe, ye) = (*x.last().unwrap(), *y.last().unwrap());
    assert!(
        (xe - xr).abs() < 1e-5 && (ye - yr).abs() < 1e-5,
        "({xe}, {ye}) vs ({xr}, {yr})"
    );
    // the position constraint stays at the solver's tolerance level and does not grow: the
    // constraint itself is one of the equations after index reduction
    let worst = drift.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    assert!(worst < 1e-6, "constraint drift {worst}");
    let half = drift.len() / 2;
    let early = drift[..half].iter().fold(0.0f64, |m, d| m.max(d.abs()));
    let late = drift[half..].iter().fold(0.0f64, |m, d| m.max(d.abs()));
    assert!(
        late <= 10.0 * early.max(1e-10),
        "drift grows: {late} late, {early} early"
    );
}

#[test]
fn doe_confirm_plots_baseline_and_optimum() {
    let dir = std::env::temp_dir().join(format!("hmcc-sem-{}-fig", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // a speed dip of depth a and a torque peak of height b, one second after the switch at 2 s
    let model = "model Dip\n  parameter Real a = 1;\n  parameter Real b = 10;\n  Real w = 10 - a * exp(-((time - 3) / 0.2) ^ 2);\n  Real tau = 100 + b * exp(-((time - 3) / 0.2) ^ 2);\n  annotation(experiment(StopTime = 5, Interval = 0.001),\n    __hmc(shiftQuality(speed = \"w\", torque = \"tau\", switchTime = 2, wheelRadius = 1, axleRatio = 1)));\nend Dip;\n";
    std::fs::write(dir.join("dip.hmc"), model).unwrap();
    let study = "model = \"dip.hmc\"\narray = \"L4\"\n[[factor]]\nname = \"A\"\nparameter = \"a\"\nlevels = [0.5, 1.0]\n[[factor]]\nname = \"B\"\nparameter = \"b\"\nlevels = [10.0, 20.0]\n[[response]]\nname = \"delta\"\nmetric = \"velocity_drop\"\ngoal = \"smaller\"\n[[response]]\nname = \"gamma\"\nmetric = \"dynamic_load_coefficient\"\ngoal = \"smaller\"\n";
    std::fs::write(dir.join("dip.toml"), study).unwrap();
    let fig = dir.join("fig19.svg");
    let o = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .args(["doe", "--confirm", "--plot"])
        .arg(&fig)
        .arg(dir.join("dip.toml"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report = String::from_utf8_lossy(&o.stdout);
    // the optimum is the smaller dip and peak: a = 0.5 (δ = 0.05), b = 10 (γ = 1.1); the
    // baseline is the model as written (a = 1, b = 10: δ = 0.1)
    assert!(
        report.contains("| delta | 0.100000 | 0.050000 | -50.0 % |"),
        "{report}"
    );
    let svg = std::fs::read_to_string(&fig).unwrap();
    // baseline and optimum overlaid in one panel per quantity: three panels, six legend lines
    assert!(
        svg.contains("w (baseline)") && svg.contains("w (A1B1)"),
        "{svg}"
    );
    assert!(svg.contains("jerk (filtered) (baseline)") && svg.contains("jerk (filtered) (A1B1)"));
    assert!(svg.contains(&format!("height=\"{}\"", 40 + 3 * 260)));
}
