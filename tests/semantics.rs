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
        .arg("-o")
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
    let header: Vec<&str> = lines
        .next()
        .unwrap()
        .split(',')
        .map(|s| s.trim_matches('"'))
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
