//! Stick/slip against stiff and rigid connections: results that must not depend on how stiff a
//! shaft is or how hard a closed clutch is pressed (issue 14).
//!
//! - `Lockup` (`tests/data/lockup.hmc`): a clutch pulls a shaft and a vehicle up to the speed of
//!   a driven inertia until it locks. Closed form (shaft rigid, constant sliding friction
//!   `μ·cgeo·fn_max = 150 N·m` after the 0.2 s ramp of the normal force from 0.05 s):
//!   `w1 − w23 = 100 + 20t − 150·(1 + J1/J23)·F(t)`, `F(t) = t − 0.15` after the ramp, so
//!   lock-up at `t = (0.15 + 100k)/(1 − 20k)`, `k = J23/(150·(J1 + J23))`; afterwards all
//!   speeds equal `(100 + 20t)/(J1 + J23)` by conservation of momentum. A critically damped
//!   shaft of any stiffness only adds transients that have decayed long before.
//! - `Launch` (`tests/data/launch.hmc`): engine, wet launch clutch, two-speed box whose dog
//!   clutch stays locked; its normal force from 2e4 to 1e7 N must change nothing.
//! - `hm1_switch` with its default rigid driveline against compliant ones (the shipped k_out,
//!   then 5e3 to 1e7 N·m/rad) and a rigid coupling written out by hand.

mod common;

use common::*;
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::{CompiledModel, SimOptions};

fn run(m: &CompiledModel, parameters: &[(&str, f64)], outputs: &[&str]) -> SimResult {
    let mut o = SimOptions::from_experiment(m.dae());
    o.parameters = parameters
        .iter()
        .map(|(n, v)| (n.to_string(), *v))
        .collect();
    o.outputs = Some(outputs.iter().map(|s| s.to_string()).collect());
    m.simulate(&o)
        .unwrap_or_else(|e| panic!("{parameters:?}: {e}"))
}

/// Time of the first row at which `mode` is 0 (stuck), at or after `after`.
fn lock_time(r: &SimResult, mode: &str, after: f64) -> f64 {
    let m = r.series(mode).expect("mode column");
    let i = (0..r.time.len())
        .find(|&i| r.time[i] >= after && m[i] == 0.0)
        .unwrap_or_else(|| panic!("{mode} never locks"));
    r.time[i]
}

fn last(r: &SimResult, name: &str) -> f64 {
    *r.series(name).expect("column").last().expect("rows")
}

fn assert_close(what: &str, a: f64, b: f64, rel: f64) {
    assert!(
        close(a, b, rel),
        "{what}: {a} vs {b} (more than {rel} apart)"
    );
}

#[test]
fn clutch_lockup_onto_a_shaft_from_1e3_to_rigid_matches_the_closed_form() {
    let (j1, j23) = (1.0, 4.5);
    let k = j23 / (150.0 * (j1 + j23));
    let t_lock = (0.15 + 100.0 * k) / (1.0 - 20.0 * k);
    let w_end = (100.0 + 20.0 * 1.5) / (j1 + j23);
    let outputs = ["J1.w", "J2.w", "J3.w", "clutch.mode"];
    let stiff = compile_file("runtime/tests/data/lockup.hmc", Some("Lockup"));
    let mut runs = vec![];
    for c in [1e3, 1e5, 1e7, 1e9] {
        runs.push((format!("c = {c:e}"), run(&stiff, &[("c", c)], &outputs)));
    }
    let rigid = compile_file("runtime/tests/data/lockup.hmc", Some("LockupRigid"));
    runs.push(("rigid".into(), run(&rigid, &[], &outputs)));
    for (what, r) in &runs {
        assert_close(
            &format!("{what}: lock-up time"),
            lock_time(r, "clutch.mode", 0.1),
            t_lock,
            5e-3,
        );
        for w in ["J1.w", "J2.w", "J3.w"] {
            assert_close(&format!("{what}: final {w}"), last(r, w), w_end, 5e-3);
        }
    }
}

#[test]
fn launch_with_a_closed_dog_clutch_does_not_depend_on_its_normal_force() {
    let m = compile_file("runtime/tests/data/launch.hmc", None);
    let outputs = [
        "engine.w",
        "shaft.w",
        "vehicle.w",
        "launch.mode",
        "dog1.mode",
    ];
    let base = run(&m, &[("fn_dog", 2e4)], &outputs);
    let t0 = lock_time(&base, "launch.mode", 0.3);
    assert!(t0 > 0.3 && t0 < 2.0, "the launch clutch locks at {t0}");
    // the dog clutch stays locked throughout
    assert!(base.series("dog1.mode").unwrap().iter().all(|&x| x == 0.0));
    for f in [1e5, 1e6, 1e7] {
        let r = run(&m, &[("fn_dog", f)], &outputs);
        let what = format!("fn_dog = {f:e}");
        assert_close(
            &format!("{what}: lock-up"),
            lock_time(&r, "launch.mode", 0.3),
            t0,
            5e-3,
        );
        for w in ["engine.w", "shaft.w", "vehicle.w"] {
            assert_close(
                &format!("{what}: final {w}"),
                last(&r, w),
                last(&base, w),
                5e-3,
            );
        }
    }
}

/// `models/hm1_switch.hmc` with the vehicle's spring-damper replaced by a rigid connection.
fn hm1_switch_rigid() -> String {
    let text = std::fs::read_to_string(repo().join("models/hm1_switch.hmc")).expect("model");
    let rigid = r#"model RigidVehicle "Vehicle inertia and load, rigidly on the output shaft"
  parameter Real m(unit = "kg") = 7000;
  parameter Real r_q(unit = "m") = 0.85;
  parameter Real i_r = 29;
  parameter Real T_L(unit = "N.m") = 100;
  parameter Real w_eps(unit = "rad/s") = 0.5;
  parameter Real k_out = 0 "unused";
  parameter Real d_out = 0 "unused";
  parameter Boolean rigid = true "unused (the model's own switch to a rigid driveline)";
  Rotational.Interfaces.Flange_a flange_a;
  Rotational.Components.Inertia body(J = m * r_q ^ 2 / i_r ^ 2);
  Rotational.Sources.Torque loadTorque;
equation
  loadTorque.tau = -T_L * tanh(body.w / w_eps);
  connect(flange_a, body.flange_a);
  connect(loadTorque.flange, body.flange_b);
end RigidVehicle;

"#;
    let text = text.replace("Powertrain.VehicleLoad vehicle(", "RigidVehicle vehicle(");
    let at = text.find("model HM1Switch").expect("model HM1Switch");
    format!("{}{rigid}{}", &text[..at], &text[at..])
}

#[test]
fn hm1_switch_from_a_compliant_to_a_rigid_vehicle_driveline() {
    // the shipped default is the rigid driveline (`rigidDriveline = true`, the paper's)
    let m = compile_file("models/hm1_switch.hmc", None);
    let speed = |r: &SimResult, t: f64| at(r, "J_O.w", t);
    let base = run(&m, &[], &["J_O.w"]);
    let before = speed(&base, 19.5);
    let after = speed(&base, 25.0);
    let text = std::fs::read_to_string(repo().join("models/hm1_switch.hmc")).expect("model");
    let rigid_default = "parameter Boolean rigidDriveline = true";
    assert!(text.contains(rigid_default), "the model's driveline switch");
    let compliant = compile_text(
        "hm1_switch_compliant.hmc",
        text.replace(rigid_default, "parameter Boolean rigidDriveline = false"),
        Some("HM1Switch"),
    );
    let mut runs = vec![(
        "k_out default".to_string(),
        run(&compliant, &[], &["J_O.w"]),
    )];
    for (k, d) in [(5e3, 8.0), (1e5, 300.0), (1e7, 8.0)] {
        let r = run(&compliant, &[("k_out", k), ("d_out", d)], &["J_O.w"]);
        runs.push((format!("k_out = {k:e}"), r));
    }
    let rigid = compile_text(
        "hm1_switch_rigid.hmc",
        hm1_switch_rigid(),
        Some("HM1Switch"),
    );
    runs.push(("rigid".into(), run(&rigid, &[], &["J_O.w"])));
    for (what, r) in &runs {
        assert_close(
            &format!("{what}: speed before the switch"),
            speed(r, 19.5),
            before,
            5e-3,
        );
        assert_close(&format!("{what}: final speed"), speed(r, 25.0), after, 5e-3);
    }
}
