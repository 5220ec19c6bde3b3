//! Simulation tests of the standard library (`stdlib/*.hmc`) and of the models in `models/`.
//!
//! Contract: each test runs `hmcc simulate` on one model of `tests/components/` (or `models/`)
//! as a child process, reads the CSV it writes into a fresh temporary directory, and compares
//! the trajectories with the closed-form result stated in the model's header comment, within
//! a tolerance stated next to each check. The expected values are computed here from the
//! analytic formulas, never copied from a simulation.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Trajectories read back from a result CSV.
struct Trace {
    /// Column names from the header (first column `time`).
    names: Vec<String>,
    /// Rows of values; rows with equal time appear at events (before, after).
    rows: Vec<Vec<f64>>,
}

impl Trace {
    /// Index of column `name`; panics with the list of columns if it is missing.
    fn col(&self, name: &str) -> usize {
        self.names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| {
                panic!(
                    "no column `{name}` in the result; columns: {:?}",
                    self.names
                )
            })
    }

    /// Value of `name` at time `t`, linearly interpolated between output points; at an event
    /// time the value after the event.
    fn at(&self, name: &str, t: f64) -> f64 {
        let c = self.col(name);
        let first = &self.rows[0];
        let last = &self.rows[self.rows.len() - 1];
        assert!(
            t >= first[0] - 1e-12 && t <= last[0] + 1e-12,
            "time {t} outside the result [{}, {}]",
            first[0],
            last[0]
        );
        let k = self.rows.partition_point(|r| r[0] <= t + 1e-12);
        if k == 0 {
            return first[c];
        }
        let before = &self.rows[k - 1];
        if (before[0] - t).abs() <= 1e-12 || k == self.rows.len() {
            return before[c];
        }
        let after = &self.rows[k];
        before[c] + (after[c] - before[c]) * (t - before[0]) / (after[0] - before[0])
    }

    /// Value of `name` at the end of the run.
    fn last(&self, name: &str) -> f64 {
        self.rows[self.rows.len() - 1][self.col(name)]
    }

    /// Time of the last output row.
    fn end_time(&self) -> f64 {
        self.rows[self.rows.len() - 1][0]
    }

    /// First time at which `pred` holds for the value of `name`.
    fn first_time(&self, name: &str, pred: impl Fn(f64) -> bool) -> Option<f64> {
        self.first_time_after(name, f64::NEG_INFINITY, pred)
    }

    /// First time later than `after` at which `pred` holds for the value of `name`.
    fn first_time_after(&self, name: &str, after: f64, pred: impl Fn(f64) -> bool) -> Option<f64> {
        let c = self.col(name);
        self.rows
            .iter()
            .find(|r| r[0] > after && pred(r[c]))
            .map(|r| r[0])
    }
}

/// Path of a file of this package.
fn package_file(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// A fresh temporary directory for one test.
fn scratch_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmcc-components-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create a temporary directory");
    dir
}

/// Runs `hmcc simulate` on `model` (relative to the package root) with the given `--set`
/// values and extra arguments, recording every column (`--vars '*'`), and reads the CSV
/// result.
fn simulate(model: &str, sets: &[(&str, f64)], extra: &[&str]) -> Trace {
    let tag: String = model
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let tag = format!(
        "{tag}{}",
        sets.iter()
            .map(|(n, v)| format!("_{n}{v}"))
            .collect::<String>()
    );
    let dir = scratch_dir(&tag);
    let csv = dir.join("result.csv");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hmcc"));
    cmd.arg("simulate")
        .arg(package_file(model))
        .args(["--vars", "*", "-o"])
        .arg(&csv);
    for (name, value) in sets {
        cmd.arg("--set").arg(format!("{name}={value}"));
    }
    cmd.args(extra);
    let out = cmd.output().expect("run hmcc");
    assert!(
        out.status.success(),
        "hmcc simulate {model} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&csv).expect("read the result CSV");
    let _ = std::fs::remove_dir_all(&dir);
    parse_csv(&text)
}

/// Parses the CSV written by `hmcc simulate` (quoted header, numeric rows).
fn parse_csv(text: &str) -> Trace {
    let mut lines = text.lines();
    let header = lines.next().expect("CSV header");
    // every name is quoted, and a name may hold a comma (`clutch.mu_pos[1,2]`)
    let names: Vec<String> = header
        .trim()
        .trim_matches('"')
        .split("\",\"")
        .map(str::to_string)
        .collect();
    let rows: Vec<Vec<f64>> = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|s| match s.trim() {
                    "true" => 1.0,
                    "false" => 0.0,
                    v => v
                        .parse::<f64>()
                        .unwrap_or_else(|_| panic!("not a number in the CSV: `{v}`")),
                })
                .collect()
        })
        .collect();
    assert_eq!(
        names.first().map(String::as_str),
        Some("time"),
        "first column must be time"
    );
    assert!(!rows.is_empty(), "the result has no rows");
    Trace { names, rows }
}

/// Asserts |actual - expected| <= tol.
#[track_caller]
fn assert_close(what: &str, actual: f64, expected: f64, tol: f64) {
    assert!(
        (actual - expected).abs() <= tol,
        "{what}: got {actual}, expected {expected} (tolerance {tol}, error {:e})",
        (actual - expected).abs()
    );
}

#[test]
fn inertia_accelerated_by_constant_torque() {
    let r = simulate("tests/components/inertia_torque.hmc", &[], &[]);
    for t in [0.5, 1.0, 2.0] {
        // w = 1 + 2t, phi = t + t^2 (tolerance: solver rtol 1e-8 on an exact polynomial)
        assert_close("inertia.w", r.at("inertia.w", t), 1.0 + 2.0 * t, 1e-6);
        assert_close("inertia.phi", r.at("inertia.phi", t), t + t * t, 1e-6);
        assert_close("inertia.a", r.at("inertia.a", t), 2.0, 1e-6);
    }
}

#[test]
fn spring_damper_free_oscillation() {
    let r = simulate("tests/components/spring_damper.hmc", &[], &[]);
    let wd = 99f64.sqrt();
    for t in [0.25f64, 0.5, 1.0, 1.7, 2.5] {
        let phi = 0.1 * (-t).exp() * ((wd * t).cos() + (wd * t).sin() / wd);
        let w = -0.1 * (-t).exp() * (100.0 / wd) * (wd * t).sin();
        // amplitude 0.1 rad and 1 rad/s; 1e-5 absolute is 1e-4 relative
        assert_close("inertia.phi", r.at("inertia.phi", t), phi, 1e-5);
        assert_close("inertia.w", r.at("inertia.w", t), w, 1e-4);
        assert_close(
            "springDamper.phi_rel",
            r.at("springDamper.phi_rel", t),
            phi,
            1e-5,
        );
    }
}

#[test]
fn ideal_gear_ratio_and_torques() {
    let r = simulate("tests/components/ideal_gear.hmc", &[], &[]);
    for t in [0.5, 1.0, 2.0] {
        assert_close("J1.w", r.at("J1.w", t), t, 1e-6);
        assert_close("J2.w", r.at("J2.w", t), t / 3.0, 1e-6);
        assert_close("speedSensor.w", r.at("speedSensor.w", t), t / 3.0, 1e-6);
        assert_close("torqueSensor.tau", r.at("torqueSensor.tau", t), 3.0, 1e-6);
        assert_close("powerSensor.power", r.at("powerSensor.power", t), t, 1e-6);
    }
}

#[test]
fn planetary_willis_equation_and_torque_split() {
    let r = simulate("tests/components/planetary.hmc", &[], &[]);
    for t in [0.0, 0.5, 1.0] {
        // (1 + 4) w_c = 100 + 4*0
        assert_close("carrier.w", r.at("carrier.w", t), 20.0, 1e-6);
        // sun torque = carrier torque/(1 + k)
        assert_close("sunTorque.tau", r.at("sunTorque.tau", t), 2.0, 1e-6);
        // ring reaction k*2 = 8 N.m taken by the housing
        assert_close(
            "ringFixed.flange.tau",
            r.at("ringFixed.flange.tau", t),
            -8.0,
            1e-6,
        );
    }
}

#[test]
fn clutch_locks_up_when_speeds_meet() {
    let r = simulate("tests/components/clutch_lockup.hmc", &[], &[]);
    assert_close("J1.w(0.5)", r.at("J1.w", 0.5), 7.5, 1e-6);
    assert_close("J2.w(0.5)", r.at("J2.w", 0.5), 2.5, 1e-6);
    assert_close("clutch.mode(0.5)", r.at("clutch.mode", 0.5), -1.0, 0.0);
    for t in [1.2, 2.0] {
        assert_close("J1.w", r.at("J1.w", t), 5.0, 1e-6);
        assert_close("J2.w", r.at("J2.w", t), 5.0, 1e-6);
        assert_close("clutch.mode", r.at("clutch.mode", t), 0.0, 0.0);
        assert_close("clutch.locked", r.at("clutch.locked", t), 1.0, 0.0);
        assert_close("clutch.tau", r.at("clutch.tau", t), 0.0, 1e-6);
    }
    // lock-up at t = 1 s (output every 1 ms)
    let t_lock = r
        .first_time("clutch.mode", |m| m == 0.0)
        .expect("the clutch locks");
    assert_close("lock-up time", t_lock, 1.0, 1.5e-3);
}

#[test]
fn clutch_passes_through_when_the_static_limit_is_exceeded() {
    let r = simulate("tests/components/clutch_pass_through.hmc", &[], &[]);
    let t0 = 10.0 / 22.0;
    let w0 = 85.0 / 11.0;
    for t in [0.2, 0.4] {
        assert_close("J1.w", r.at("J1.w", t), 17.0 * t, 1e-6);
        assert_close("J2.w", r.at("J2.w", t), 10.0 - 5.0 * t, 1e-6);
        assert_close("clutch.mode", r.at("clutch.mode", t), 1.0, 0.0);
    }
    for t in [0.6, 1.0] {
        assert_close("J1.w", r.at("J1.w", t), w0 + 7.0 * (t - t0), 1e-6);
        assert_close("J2.w", r.at("J2.w", t), w0 + 5.0 * (t - t0), 1e-6);
        assert_close("clutch.mode", r.at("clutch.mode", t), -1.0, 0.0);
        assert_close("clutch.tau", r.at("clutch.tau", t), -5.0, 1e-9);
    }
}

#[test]
fn brake_stops_inertia() {
    let r = simulate("tests/components/brake.hmc", &[], &[]);
    assert_close("w(1)", r.at("inertia.w", 1.0), 5.0, 1e-6);
    assert_close("brake.tau(1)", r.at("brake.tau", 1.0), 10.0, 1e-6);
    assert_close("w(2.5)", r.at("inertia.w", 2.5), 0.0, 1e-6);
    assert_close("phi(3)", r.at("inertia.phi", 3.0), 10.0, 1e-5);
    assert_close("brake.mode(3)", r.last("brake.mode"), 0.0, 0.0);
    let t_stop = r
        .first_time("brake.mode", |m| m == 0.0)
        .expect("the brake sticks");
    assert_close("stop time", t_stop, 2.0, 1.5e-3);
}

#[test]
fn one_way_clutch_drives_then_overruns() {
    let r = simulate("tests/components/one_way_clutch.hmc", &[], &[]);
    // locked while driving: w1 = w2 = t
    for t in [0.3, 0.9] {
        assert_close("J1.w", r.at("J1.w", t), t, 1e-6);
        assert_close("J2.w", r.at("J2.w", t), t, 1e-6);
    }
    // free wheeling after the torque reversal
    for t in [1.5, 2.0] {
        assert_close("J1.w", r.at("J1.w", t), 1.0 - 2.0 * (t - 1.0), 1e-5);
        assert_close("J2.w", r.at("J2.w", t), 1.0, 1e-5);
    }
}

#[test]
fn signal_sources_match_closed_forms() {
    let r = simulate("tests/components/signal_sources.hmc", &[], &[]);
    assert_close("step(0.25)", r.at("step.y", 0.25), 1.0, 1e-12);
    assert_close("step(1)", r.at("step.y", 1.0), 3.0, 1e-12);
    assert_close("ramp(0.1)", r.at("ramp.y", 0.1), 0.5, 1e-12);
    assert_close("ramp(0.5)", r.at("ramp.y", 0.5), 2.0, 1e-9);
    assert_close("ramp(1.5)", r.at("ramp.y", 1.5), 3.5, 1e-12);
    assert_close("sine(0.05)", r.at("sine.y", 0.05), 0.1, 1e-12);
    for t in [0.4, 1.0, 2.2] {
        let y = 0.1 + 2.0 * (2.0 * PI * 1.5 * (t - 0.1) + 0.3).sin();
        assert_close("sine", r.at("sine.y", t), y, 1e-9);
    }
    assert_close("table(0.2)", r.at("table.y", 0.2), -1.0, 1e-12);
    assert_close("table(1)", r.at("table.y", 1.0), 0.0, 1e-9);
    assert_close("table(2)", r.at("table.y", 2.0), 0.5, 1e-9);
    assert_close("table(3)", r.at("table.y", 3.0), -0.5, 1e-9);
    for (t, y) in [
        (0.05, 0.0),
        (0.15, 2.0),
        (0.25, 0.0),
        (0.55, 2.0),
        (0.65, 0.0),
        (2.95, 2.0),
    ] {
        assert_close(&format!("pulse({t})"), r.at("pulse.y", t), y, 1e-12);
    }
    assert_close("constant", r.last("constantSource.y"), 4.5, 0.0);
}

#[test]
fn motion_sources_match_closed_forms() {
    let r = simulate("tests/components/motion_sources.hmc", &[], &[]);
    for t in [0.3, 1.25, 2.0] {
        let s = 2.0 * PI * t;
        assert_close(
            "J1.phi",
            r.at("J1.phi", t),
            (1.0 - s.cos()) / (2.0 * PI),
            1e-6,
        );
        assert_close("J1.w", r.at("J1.w", t), s.sin(), 1e-6);
        assert_close("tau1.tau", r.at("tau1.tau", t), 4.0 * PI * s.cos(), 1e-5);
    }
    assert_close("J3.w(0.4)", r.at("J3.w", 0.4), 0.0, 1e-9);
    for t in [0.6, 0.7, 1.5] {
        let w = 3.0 * (1.0 - (-4.0 * PI * (t - 0.5)).exp());
        assert_close("J3.w", r.at("J3.w", t), w, 1e-5);
    }
    for t in [0.5, 1.0, 2.0] {
        assert_close("J2.w", r.at("J2.w", t), 10.0 / (1.0 + 10.0 * t), 1e-6);
    }
    for t in [0.5, 1.5] {
        assert_close("J4.phi", r.at("J4.phi", t), 0.5 * t * t, 1e-6);
        assert_close("tau4.tau", r.at("tau4.tau", t), 1.0, 1e-6);
    }
}

#[test]
fn continuous_and_math_blocks_step_responses() {
    let r = simulate("tests/components/continuous_blocks.hmc", &[], &[]);
    for name in ["firstOrder.y", "pi.y", "integrator.y"] {
        assert_close(name, r.at(name, 0.1), 0.0, 1e-12);
    }
    for t in [0.45f64, 0.7, 1.2, 2.0] {
        let s = t - 0.2;
        let fo = 2.0 * (1.0 - (-s / 0.5).exp());
        let pi_y = 2.0 + 4.0 * s;
        let int_y = 3.0 * s;
        assert_close("firstOrder.y", r.at("firstOrder.y", t), fo, 1e-6);
        assert_close("pi.y", r.at("pi.y", t), pi_y, 1e-6);
        assert_close("integrator.y", r.at("integrator.y", t), int_y, 1e-6);
        assert_close("gain.y", r.at("gain.y", t), -1.5, 1e-12);
        assert_close("add.y", r.at("add.y", t), 1.0 - 2.0 * fo, 1e-6);
        assert_close("feedback.y", r.at("feedback.y", t), 1.0 - int_y, 1e-6);
        assert_close("product.y", r.at("product.y", t), pi_y, 1e-6);
        assert_close("minimum.y", r.at("minimum.y", t), fo.min(int_y), 1e-6);
        assert_close("maximum.y", r.at("maximum.y", t), fo.max(int_y), 1e-6);
        assert_close(
            "limiter.y",
            r.at("limiter.y", t),
            pi_y.clamp(-1.0, 1.0),
            1e-6,
        );
    }
}

#[test]
fn tables_interpolate_and_extrapolate() {
    let r = simulate("tests/components/tables.hmc", &[], &[]);
    let col2 = |u: f64| if u <= 1.0 { 2.0 * u } else { 2.0 + (u - 1.0) };
    let col3 = |u: f64| if u <= 1.0 { 5.0 } else { 5.0 - 2.0 * (u - 1.0) };
    let f2 = |u1: f64| 1.5 * u1.min(2.0) + 5.0;
    for t in [0.5, 1.0, 2.0, 3.0, 3.5, 4.0] {
        assert_close("table1.y", r.at("table1.y", t), col2(t), 1e-9);
        assert_close("table3.y", r.at("table3.y", t), col3(t), 1e-9);
        assert_close("table2.y", r.at("table2.y", t), f2(t), 1e-9);
    }
}

#[test]
fn pump_and_motor_flow_and_torque_balance() {
    let r = simulate("tests/components/pump_motor.hmc", &[], &[]);
    let (vmax, vm, e, w_p, t_load, k) = (1e-4, 1e-4, 0.5, 100.0, 10.0, 1e-10);
    let dm = vm / (2.0 * PI);
    let dp = t_load / dm;
    let w_m = (e * vmax / (2.0 * PI) * w_p - k * dp) / dm;
    let tau_p = e * vmax / (2.0 * PI) * dp;
    // steady state after ~50 hydraulic time constants
    assert_close("line.p", r.last("line.p"), dp, 1e-6 * dp);
    assert_close("J.w", r.last("J.w"), w_m, 1e-6 * w_m);
    assert_close(
        "pumpTorque.tau",
        r.last("pumpTorque.tau"),
        tau_p,
        1e-6 * tau_p,
    );
    assert_close("motor.tau", r.last("motor.tau"), t_load, 1e-6 * t_load);
}

#[test]
fn volume_pressure_rise_and_relief_limit() {
    let r = simulate("tests/components/volume_relief.hmc", &[], &[]);
    let (q, c) = (1e-5, 1e-3 / 1e9);
    for t in [0.1, 0.3, 0.45] {
        assert_close("volume.p", r.at("volume.p", t), q / c * t, 1e-6 * q / c * t);
    }
    let p_end = 5e6 + q / 1e-10 + 1e5 / 2.0;
    assert_close("volume.p(end)", r.last("volume.p"), p_end, 1e-6 * p_end);
}

#[test]
fn engine_governor_holds_set_speed_under_load() {
    let r = simulate("tests/components/engine_steady.hmc", &[], &[]);
    // map point (alpha 0.4, 1000 r/min) = 189 N.m; integral action removes the speed error
    assert_close("engine.n", r.last("engine.n"), 1000.0, 0.01);
    assert_close("engine.tau_e", r.last("engine.tau_e"), 189.0, 0.01);
    assert_close("engine.alpha", r.last("engine.alpha"), 0.4, 1e-4);
    assert_close(
        "engine.power",
        r.last("engine.power"),
        189.0 * 1000.0 * PI / 30.0,
        10.0,
    );
}

#[test]
fn wet_clutch_fill_rise_and_dump_timing() {
    let r = simulate("tests/components/wet_clutch_fill.hmc", &[], &[]);
    let (a, s, q, f0, ks, p_main) = (0.0106f64, 1.2e-3f64, 5.0 / 60000.0, 1500.0, 1e5, 3.5e6f64);
    let (tau_fill, tau_p, tau_r, cgeo, mu_d, c_v) =
        (0.02f64, 0.10f64, 0.05f64, 6.0 * 0.073, 0.10, 0.02);
    let t_fill = a * s / q;
    let f_spring = f0 + ks * s;
    let p_touch = f_spring / a;
    let t1 = 0.5 + t_fill;
    let p1 = p_touch * (1.0 - (-t_fill / tau_fill).exp());
    let p_rise = |t: f64| p_main - (p_main - p1) * (-(t - t1) / tau_p).exp();
    // fill: pressure towards the touch pressure, no clamp force
    for t in [0.55, 0.6, 0.64] {
        assert_close(
            "clutch.p (fill)",
            r.at("clutch.p", t),
            p_touch * (1.0 - (-(t - 0.5) / tau_fill).exp()),
            1e-3 * p_touch,
        );
        assert_close("clutch.F_n (fill)", r.at("clutch.F_n", t), 0.0, 1e-9);
    }
    // rise after the fill
    for t in [0.7, 1.0, 1.45] {
        let p = p_rise(t);
        assert_close("clutch.p (rise)", r.at("clutch.p", t), p, 1e-4 * p_main);
        let f_n = p * a - f_spring;
        assert_close(
            "clutch.F_n (rise)",
            r.at("clutch.F_n", t),
            f_n,
            1e-4 * p_main * a,
        );
        let w_rel = r.at("clutch.w_rel", t);
        assert!(w_rel < 0.0, "the pack slides backward at t = {t}");
        let tau = -(mu_d * cgeo * f_n) + c_v * w_rel;
        assert_close(
            "clutch.tau (rise)",
            r.at("clutch.tau", t),
            tau,
            2e-4 * mu_d * cgeo * p_main * a,
        );
    }
    // clamp force appears at the end of the fill (output every 0.5 ms)
    let t_touch = r
        .first_time("clutch.F_n", |f| f > 0.0)
        .expect("the clutch engages");
    assert_close("end of fill", t_touch, t1, 1.5e-3);
    // dump after the command is removed at 1.5 s
    let p_off = p_rise(1.5);
    for t in [1.52, 1.6] {
        assert_close(
            "clutch.p (dump)",
            r.at("clutch.p", t),
            p_off * (-(t - 1.5) / tau_r).exp(),
            1e-4 * p_main,
        );
    }
    let t_open = 1.5 + tau_r * (p_off / p_touch).ln();
    assert_close(
        "clutch.mode before the command",
        r.at("clutch.mode", 0.3),
        2.0,
        0.0,
    );
    assert_close(
        "F_n after release",
        r.at("clutch.F_n", t_open + 0.01),
        0.0,
        1e-9,
    );
    assert!(
        r.at("clutch.F_n", t_open - 0.01) > 0.0,
        "clamp force remains until p falls below p_touch"
    );
}

#[test]
fn hydraulic_clutch_fill_is_flow_limited_then_the_pack_is_pressed() {
    let r = simulate("tests/components/hydraulic_clutch_fill.hmc", &[], &[]);
    let (a, s, q, f0, ks, k_pack, d, p_main, dp_c) = (
        0.0106f64,
        1.2e-3f64,
        5.0 / 60000.0,
        1500.0,
        1e5,
        5e7,
        3e4,
        3.5e6f64,
        0.2e6f64,
    );
    let (cgeo, mu_d) = (6.0 * 0.073, 0.10);
    // fill: the flow valve passes Q*dp/sqrt(dp^2 + dp_c^2) with dp = p_main - p, p below
    // 0.16 MPa, so the piston moves at v = q/A and the pressure only balances spring and seal
    let flow = |p: f64| q * (p_main - p) / ((p_main - p).powi(2) + dp_c * dp_c).sqrt();
    let v = flow(0.15e6) / a;
    // the released piston rests on its stop, pressed in by (F_0 - p*A)/(k_stop + k_s) (the closed
    // solenoid passage leaks oil in, the closed check valve lets it out: the cylinder settles
    // near p_main*G_closed/(G_closed + G_leak), 35 kPa, below the cracking pressure)
    let x0 = r.at("clutch.x", 0.5);
    let p0 = r.at("clutch.p", 0.4995);
    assert!(p0 > 0.0 && p0 < 0.05e6, "released cylinder pressure {p0}");
    assert_close(
        "clutch.x (released)",
        r.at("clutch.x", 0.4995),
        -(f0 - p0 * a) / (1e9 + ks),
        1e-10,
    );
    for t in [0.55, 0.6, 0.64] {
        let x = x0 + v * (t - 0.5);
        let p = (f0 + ks * x + d * v) / a;
        assert_close("clutch.x (fill)", r.at("clutch.x", t), x, 2e-3 * x);
        assert_close("clutch.p (fill)", r.at("clutch.p", t), p, 2e-3 * p);
        assert_close("clutch.F_n (fill)", r.at("clutch.F_n", t), 0.0, 1e-9);
    }
    // the clearance closes after t_fill = A*s/q (within the 0.2 % the flow valve loses)
    let t_touch = r
        .first_time("clutch.F_n", |f| f > 0.0)
        .expect("the clutch engages");
    assert_close("end of fill", t_touch, 0.5 + (s - x0) / v, 1e-3);
    assert_close("t_fill = A*s/Q", s / v, a * s / q, 3e-3 * a * s / q);
    // engaged: p = p_main, F_n = k_pack*(x_engaged - s) and the pack slides backward
    let x_eng = (p_main * a - f0 + k_pack * s) / (ks + k_pack);
    let f_n = k_pack * (x_eng - s);
    assert_close(
        "clutch.p (engaged)",
        r.at("clutch.p", 1.4),
        p_main,
        1e-4 * p_main,
    );
    assert_close(
        "clutch.x (engaged)",
        r.at("clutch.x", 1.4),
        x_eng,
        2e-5 * x_eng, // the closed dump passage leaks 1e-14*p_main: about 84 Pa less, 1.8e-8 m of stroke
    );
    assert_close(
        "clutch.F_n (engaged)",
        r.at("clutch.F_n", 1.4),
        f_n,
        1e-4 * f_n,
    );
    let w_rel = r.at("clutch.w_rel", 1.4);
    assert!(w_rel < 0.0, "the pack slides backward");
    assert_close(
        "clutch.tau (engaged)",
        r.at("clutch.tau", 1.4),
        -mu_d * cgeo * f_n + 0.02 * w_rel,
        1e-4 * mu_d * cgeo * f_n,
    );
    // release: the cylinder dumps, the clamp force goes and the piston returns
    // (the clutch is open before the command too, so look after the off command only)
    let t_open = r
        .first_time_after("clutch.F_n", 1.5, |f| f <= 0.0)
        .expect("the clutch opens again");
    assert!(
        t_open > 1.5 && t_open < 1.8,
        "released at {t_open} s, expected within 0.3 s of the command"
    );
    assert!(r.last("clutch.x") < s && r.last("clutch.F_n") == 0.0);
}

#[test]
fn smooth_clutch_follows_its_friction_law() {
    let r = simulate("tests/components/smooth_clutch.hmc", &[], &[]);
    let (cgeo, fn_, mu_d, mu_s, w_str, w_slip) =
        (0.5f64, 1000.0f64, 0.10f64, 0.13f64, 1.0f64, 0.01f64);
    for t in [0.5f64, 1.0, 1.9, 1.995, 2.0, 2.004, 2.5, 3.0, 3.9] {
        let w = -2.0 + t;
        let mu = (mu_d + (mu_s - mu_d) * (-(w / w_str) * (w / w_str)).exp()) * (w / w_slip).tanh();
        assert_close("clutch.w_rel", r.at("clutch.w_rel", t), w, 1e-6);
        assert_close("clutch.tau", r.at("clutch.tau", t), cgeo * fn_ * mu, 1e-3);
    }
    // the Stribeck peak: at 0.1 rad/s slip the coefficient is close to mu_s
    let tau = r.at("clutch.tau", 2.1);
    assert!(tau > cgeo * fn_ * 0.129, "peak friction {tau}");
}

#[test]
fn check_valve_orifice_and_flow_valve_laws() {
    let r = simulate("tests/components/hydraulic_valves.hmc", &[], &[]);
    let ramp = |x: f64, band: f64| {
        if x <= 0.0 {
            0.0
        } else if x < band {
            x * x / (2.0 * band)
        } else {
            x - band / 2.0
        }
    };
    // (points away from the check valve's opening at dp = 0.05..0.1 MPa: the output of an
    // algebraic unknown between two long solver steps is interpolated, not re-solved, and is
    // not accurate across that bend)
    for t in [0.0, 0.5, 2.5, 3.0, 4.0, 5.0] {
        let dp = -1e6 + 1e6 * t;
        let check = 1e-14 * dp + 1e-9 * ramp(dp - 0.05e6, 0.05e6);
        assert_close(
            "check.q",
            r.at("check.q", t),
            check,
            1e-9 + 1e-6 * check.abs(),
        );
        let k = 0.7 * 1.767e-6 * (2.0f64 / 850.0).sqrt();
        let orifice = k * dp / (dp * dp + 1e6).powf(0.25);
        assert_close(
            "orifice.q",
            r.at("orifice.q", t),
            orifice,
            1e-6 * orifice.abs(),
        );
        if dp.abs() > 7e3 {
            let turbulent = k * dp.abs().sqrt() * dp.signum();
            assert_close(
                "orifice vs turbulent law",
                orifice,
                turbulent,
                0.01 * turbulent.abs(),
            );
        }
        let q_max = 5.0 / 60000.0;
        let flow = q_max * dp / (dp * dp + 0.04e12).sqrt();
        assert_close("flowValve.q", r.at("flowValve.q", t), flow, 1e-6 * q_max);
        if dp > 3.2e6 {
            assert_close("flowValve.q limit", flow, q_max, 2e-3 * q_max);
        }
    }
}

#[test]
fn closed_loop_hst_relieves_both_ways_and_charges_the_low_line() {
    let r = simulate("tests/components/closed_loop_hst.hmc", &[], &[]);
    let q = 0.5 * 1e-4 * 100.0;
    let dp = 42e6 + q / 1e-9 + 0.5e6 / 2.0;
    assert_close("dp forward", r.at("hst.dp", 1.9), dp, 1e-4 * dp);
    assert_close("dp reverse", r.last("hst.dp"), -dp, 1e-4 * dp);
    let floor = 2e6 - 0.02e6 - 0.02e6 - q / 1e-8;
    let c_a = r.col("hst.lineA.p");
    let c_b = r.col("hst.lineB.p");
    let low = r
        .rows
        .iter()
        .map(|row| row[c_a].min(row[c_b]))
        .fold(f64::INFINITY, f64::min);
    assert!(low >= floor, "low line fell to {low} Pa, below {floor}");
}

#[test]
fn droop_governor_settles_below_the_set_speed() {
    let r = simulate("tests/components/engine_droop.hmc", &[], &[]);
    // the engine map rows alpha = 0.4 and 0.6 at 800 and 1000 r/min (stdlib, hmcvt.md §4)
    let map = |alpha: f64, n: f64| {
        let f = (n - 800.0) / 200.0;
        let at = |lo: f64, hi: f64| lo + (hi - lo) * f;
        let (t4, t6) = (at(151.0, 189.0), at(257.0, 316.0));
        t4 + (t6 - t4) * (alpha - 0.4) / 0.2
    };
    let eps = 0.01f64;
    let alpha_of = |n: f64| {
        let u = 0.3 + 0.05 * (1000.0 - n) * PI / 30.0;
        let low = 0.5 * (u + (u * u + eps * eps).sqrt());
        1.0 - 0.5 * ((1.0 - low) + ((1.0 - low).powi(2) + eps * eps).sqrt())
    };
    // bisection for map(alpha(n), n) = 189 on 800..1000 r/min (torque falls as n rises)
    let (mut lo, mut hi) = (800.0f64, 1000.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if map(alpha_of(mid), mid) > 189.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let n = 0.5 * (lo + hi);
    assert!(
        n < 990.0,
        "a droop governor settles below its set speed ({n})"
    );
    assert_close("engine.n", r.last("engine.n"), n, 1e-3);
    assert_close("engine.alpha", r.last("engine.alpha"), alpha_of(n), 1e-6);
    assert_close("engine.tau_e", r.last("engine.tau_e"), 189.0, 1e-4);
}

#[test]
fn ideal_hst_drives_a_rigid_vehicle() {
    let r = simulate("tests/components/ideal_hst_rigid.hmc", &[], &[]);
    let (j, t_l, dm) = (1000.0 * 0.25 / 100.0, 20.0f64, 1e-4);
    for t in [0.2, 0.5, 0.9, 1.5, 1.9] {
        let (w, acc) = if t < 1.0 {
            (50.0 * t, 50.0)
        } else {
            (50.0, 0.0)
        };
        let tau = j * acc + t_l * (w / 0.5f64).tanh();
        assert_close("motor.w = e*w_P", r.at("motor.w", t), w, 1e-9 * 50.0);
        assert_close("vehicle.body.w", r.at("vehicle.body.w", t), w, 1e-9 * 50.0);
        assert_close(
            "vehicle.tau_shaft",
            r.at("vehicle.tau_shaft", t),
            tau,
            1e-6 * tau,
        );
        assert_close(
            "motor.dp = tau/Dm",
            r.at("motor.dp", t),
            tau / dm,
            1e-6 * tau / dm,
        );
    }
}

#[test]
fn vehicle_load_steady_torque_and_speed() {
    let r = simulate("tests/components/vehicle_load.hmc", &[], &[]);
    let t_shaft = 100.0 * (10.0f64 / 0.5).tanh();
    assert_close(
        "torqueSensor.tau",
        r.last("torqueSensor.tau"),
        t_shaft,
        1e-2,
    );
    assert_close(
        "vehicle.tau_shaft",
        r.last("vehicle.tau_shaft"),
        t_shaft,
        1e-2,
    );
    assert_close(
        "vehicle.shaft.phi_rel",
        r.last("vehicle.shaft.phi_rel"),
        -t_shaft / 1500.0,
        1e-5,
    );
    assert_close("vehicle.v", r.last("vehicle.v"), 10.0 * 0.85 / 29.0, 1e-6);
}

#[test]
fn coupled_clutches_matches_reference() {
    let r = simulate("models/coupled_clutches.hmc", &[], &[]);
    assert_close("end time", r.end_time(), 1.5, 1e-12);
    // SUMMARY.md §4, exact solution; the tools agree to 3e-5
    assert_close("J1.w(1.5)", r.last("J1.w"), 3.247058, 2e-4);
    for j in ["J2.w", "J3.w", "J4.w"] {
        assert_close(j, r.last(j), 2.463187, 2e-4);
    }
    assert_close("J1.w(0.4)", r.at("J1.w", 0.4), 6.166326, 2e-4);
    assert_close("J2.w(0.4)", r.at("J2.w", 0.4), 3.833674, 2e-4);
    assert_close("J2.w(0.9)", r.at("J2.w", 0.9), 3.540060, 2e-4);
    // mode sequence (clutch1, clutch2, clutch3) between the events
    let modes = [
        (0.2, [-1.0, 2.0, 2.0]),
        (0.5, [-1.0, -1.0, 2.0]),
        (0.75, [-1.0, 0.0, 2.0]),
        (0.81, [0.0, 0.0, 2.0]),
        (0.86, [-1.0, 0.0, 2.0]),
        (0.903, [-1.0, 0.0, -1.0]),
        (0.95, [0.0, 0.0, -1.0]),
        (1.07, [-1.0, 0.0, -1.0]),
        (1.2, [-1.0, 0.0, 0.0]),
        (1.4, [2.0, 0.0, 0.0]),
    ];
    for (t, m) in modes {
        for (i, expected) in m.iter().enumerate() {
            let name = format!("clutch{}.mode", i + 1);
            assert_close(&format!("{name}({t})"), r.at(&name, t), *expected, 0.0);
        }
    }
}

#[test]
fn h_mode_steady_ratio_follows_eq4() {
    for e in [0.025, 0.05, 0.1] {
        // start off the steady state (engine at 950 r/min, the rest at the 1000 r/min speeds)
        let r = simulate(
            "models/h_mode.hmc",
            &[("e", e), ("engine.n_idle", 950.0)],
            &["--stop-time", "30"],
        );
        // Eq. (4) with Table 1: n_o/n_e = e/(i5*i7) = 2.8 e
        let expected = e / (1.0 * 5.0 / 14.0);
        assert_close(
            &format!("ratio(e={e})"),
            r.last("ratio"),
            expected,
            1e-4 * expected,
        );
        assert_close("engine.n", r.last("engine.n"), 1000.0, 0.01);
    }
}

#[test]
fn hm1_mode_steady_ratio_follows_eq5() {
    for e in [0.1, 0.4, 1.0] {
        let r = simulate(
            "models/hm1_mode.hmc",
            &[("e", e), ("engine.n_idle", 950.0)],
            &["--stop-time", "30"],
        );
        // Eq. (5) with Table 1: (1 + k1) e/(i5 i6 + k1 e) = 3.5 e/(1 + 2.5 e)
        let expected = 3.5 * e / (1.0 + 2.5 * e);
        assert_close(
            &format!("ratio(e={e})"),
            r.last("ratio"),
            expected,
            1e-4 * expected,
        );
        assert_close("engine.n", r.last("engine.n"), 1000.0, 0.01);
    }
}

#[test]
fn h_and_hm1_ratios_meet_at_the_switch_point() {
    let h = simulate("models/h_mode.hmc", &[("e", 0.1)], &[]);
    let hm1 = simulate("models/hm1_mode.hmc", &[("e", 0.1)], &[]);
    assert_close("H ratio at e = 0.1", h.last("ratio"), 0.28, 1e-4 * 0.28);
    assert_close("HM1 ratio at e = 0.1", hm1.last("ratio"), 0.28, 1e-4 * 0.28);
}

#[test]
fn hm1_switch_goes_from_h_to_hm1() {
    let r = simulate("models/hm1_switch.hmc", &[], &[]);
    assert_close("end time", r.end_time(), 25.0, 1e-9);
    // H mode before the switch: C1, C5 locked, C2, C4 open, n_o/n_e = 2.8*0.1; the mean over
    // 19..19.9 s, as a slowly decaying drive-line oscillation (about 0.5 Hz) is still present
    let c = r.col("ratio");
    let window: Vec<f64> = r
        .rows
        .iter()
        .filter(|row| row[0] >= 19.0 && row[0] <= 19.9)
        .map(|row| row[c])
        .collect();
    let mean = window.iter().sum::<f64>() / window.len() as f64;
    // tolerance: the oscillation's amplitude at 19 s is about 2e-3 of the ratio
    assert_close("mean ratio(19..19.9)", mean, 0.28, 3e-3 * 0.28);
    // engaged clutches press their packs and (smooth friction) barely slip; open ones do not
    let engaged = |c: &str, t: f64| {
        let (f_n, slip) = (r.at(&format!("{c}.F_n"), t), r.at(&format!("{c}.w_rel"), t));
        f_n > 1e4 && slip.abs() < 0.05
    };
    let open = |c: &str, t: f64| r.at(&format!("{c}.F_n"), t) == 0.0;
    for c in ["C1", "C5"] {
        assert!(engaged(c, 19.0), "{c} engaged at 19 s");
    }
    for c in ["C2", "C4"] {
        assert!(open(c, 19.0), "{c} open at 19 s");
    }
    // steady HM1 mode at the end: C2, C4 locked, C1, C5 open, n_o/n_e = 3.5*0.1/(1 + 0.25)
    assert_close("ratio(25)", r.last("ratio"), 0.28, 5e-3 * 0.28);
    for c in ["C2", "C4"] {
        assert!(engaged(c, 25.0), "{c} engaged at 25 s");
    }
    for c in ["C1", "C5"] {
        assert!(open(c, 25.0), "{c} open at 25 s");
    }
}

/// Compares every trajectory of the array chain (`J[i].phi`, `J[i].w`) with the chain written
/// out element by element (`Ji.phi`, `Ji.w`), row by row.
fn assert_same_chain(array: &Trace, written: &Trace) {
    assert_eq!(array.rows.len(), written.rows.len());
    for i in 1..=4 {
        for v in ["phi", "w"] {
            let (a, b) = (
                array.col(&format!("J[{i}].{v}")),
                written.col(&format!("J{i}.{v}")),
            );
            for (ra, rb) in array.rows.iter().zip(&written.rows) {
                assert_eq!(ra[0], rb[0]);
                assert!(
                    (ra[a] - rb[b]).abs() <= 1e-9,
                    "J[{i}].{v} at t = {}: {} vs {}",
                    ra[0],
                    ra[a],
                    rb[b]
                );
            }
        }
    }
}

#[test]
fn inertia_array_chain_equals_the_chain_written_out() {
    let array = simulate("tests/components/inertia_array_chain.hmc", &[], &[]);
    let written = simulate("tests/data/arrays/chain_written_out.hmc", &[], &[]);
    assert_same_chain(&array, &written);
    // the displacement has travelled: the last inertia moves
    assert!(array.at("J[4].phi", 1.0).abs() > 1e-3);
    // J.w over the array of components: momentum conserved, max of the speeds
    for row in &array.rows {
        let w: Vec<f64> = (1..=4)
            .map(|i| row[array.col(&format!("J[{i}].w"))])
            .collect();
        let momentum = 0.1 * w[0] + 0.2 * w[1] + 0.3 * w[2] + 0.4 * w[3];
        assert!((row[array.col("L")] - momentum).abs() < 1e-9);
        assert!(
            row[array.col("L")].abs() < 1e-6,
            "L = {}",
            row[array.col("L")]
        );
        let hi = w.iter().cloned().fold(f64::MIN, f64::max);
        assert!((row[array.col("wmax")] - hi).abs() < 1e-9);
    }
}

#[test]
fn set_on_elements_of_an_array_of_components() {
    let array = simulate(
        "tests/components/inertia_array_chain.hmc",
        &[("J[2].J", 0.5), ("S[3].d", 3.0)],
        &[],
    );
    let written = simulate(
        "tests/data/arrays/chain_written_out.hmc",
        &[("J2.J", 0.5), ("S3.d", 3.0)],
        &[],
    );
    assert_same_chain(&array, &written);
}

#[test]
fn msl_si_types_and_constants() {
    let r = simulate("tests/components/si_units.hmc", &[], &[]);
    for t in [0.5, 1.0, 2.0] {
        let w = 2.0 * PI + 1.5 * t;
        let phi = 2.0 * PI * t + 0.75 * t * t;
        assert!((r.at("w", t) - w).abs() < 1e-6, "w({t})");
        assert!((r.at("phi", t) - phi).abs() < 1e-6, "phi({t})");
        assert!((r.at("n", t) - w * 30.0 / PI).abs() < 1e-5, "n({t})");
        assert!(
            (r.at("turns", t) - phi / (2.0 * PI)).abs() < 1e-6,
            "turns({t})"
        );
    }
}

#[test]
fn msl_component_paths_name_the_hmcc_packages() {
    // Modelica.Mechanics.Rotational.* and Modelica.Blocks.* mixed with Rotational.* and Blocks.*
    let r = simulate("tests/components/msl_paths.hmc", &[], &[]);
    for t in [0.25, 0.75, 1.0, 2.0] {
        let w = if t < 0.5 { 0.0 } else { 2.0 * (t - 0.5) };
        assert!((r.at("J2.w", t) - w).abs() < 1e-6, "J2.w({t})");
        assert!((r.at("readout.y", t) - w).abs() < 1e-6, "readout.y({t})");
    }
}

#[test]
fn vector_equation_der_x_equals_a_x_matches_the_matrix_exponential() {
    let r = simulate("tests/components/linear_system.hmc", &[], &[]);
    for t in [0.3f64, 1.0, 2.0] {
        // expm(A t) x0 in closed form: a damped rotation in (x1, x2), a decay in x3
        let (c, s, e) = ((2.0 * t).cos(), (2.0 * t).sin(), (-t).exp());
        let x = [
            e * (c + 2.0 * s),
            e * (-s + 2.0 * c),
            3.0 * (-t / 2.0).exp(),
        ];
        for (i, xi) in x.iter().enumerate() {
            let name = format!("x[{}]", i + 1);
            assert!((r.at(&name, t) - xi).abs() < 1e-6, "{name}({t})");
            let y = format!("y[{}]", i + 1);
            assert!((r.at(&y, t) - (2.0 * xi + 1.0)).abs() < 1e-6, "{y}({t})");
            let w = format!("w[{}]", i + 1);
            assert!((r.at(&w, t) - (xi + 0.5)).abs() < 1e-6, "{w}({t})");
            let ci = format!("c[{}]", i + 2);
            assert!((r.at(&ci, t) - xi).abs() < 1e-6, "{ci}({t})");
        }
        let sum = x[0] + x[1] + x[2];
        assert!((r.at("s", t) - sum).abs() < 1e-6);
        assert!((r.at("c[1]", t) - sum).abs() < 1e-6);
        assert!((r.at("z[1]", t) - (x[0] + x[2])).abs() < 1e-6);
        assert!((r.at("z[2]", t) - (x[1] + x[2])).abs() < 1e-6);
        assert!((r.at("hi", t) - x.iter().cloned().fold(f64::MIN, f64::max)).abs() < 1e-6);
        assert!((r.at("lo", t) - x.iter().cloned().fold(f64::MAX, f64::min)).abs() < 1e-6);
        assert!((r.at("p", t) - 6.0 * x[0]).abs() < 1e-5);
        let dot: f64 = x.iter().map(|v| v * v).sum();
        assert!((r.at("d", t) - dot).abs() < 1e-5);
    }
}

#[test]
fn enumeration_parameter_and_discrete_variable() {
    let r = simulate("tests/components/enumeration_gear.hmc", &[], &[]);
    for t in [0.5f64, 0.9, 1.5, 2.0] {
        let w = if t < 1.0 {
            3.0 * t
        } else {
            3.0 + 1.5 * (t - 1.0)
        };
        assert!((r.at("w", t) - w).abs() < 1e-6, "w({t})");
        let n = if t < 1.0 { 1.0 } else { 2.0 };
        assert_eq!(r.at("gear", t), n, "gear({t})");
        assert_eq!(r.at("n", t), n, "n({t})");
    }
    assert_eq!(r.last("startsHigh"), 0.0);
    // starting in reverse (literal 3): decelerates at 1 rad/s2 until the shift to high
    let rev = simulate(
        "tests/components/enumeration_gear.hmc",
        &[("startGear", 3.0)],
        &[],
    );
    assert!((rev.at("w", 0.5) + 0.5).abs() < 1e-6);
    assert!((rev.last("w") - (-1.0 + 1.5)).abs() < 1e-6);
    assert_eq!(rev.at("n", 0.5), 3.0);
    let high = simulate(
        "tests/components/enumeration_gear.hmc",
        &[("startGear", 2.0)],
        &[],
    );
    assert_eq!(high.last("startsHigh"), 1.0);
    assert!((high.last("w") - 3.0).abs() < 1e-6);
}

#[test]
fn functions_with_algorithms_match_their_closed_forms() {
    let r = simulate("tests/components/functions.hmc", &[], &[]);
    let k = 0.5 * 1.2 * 0.7;
    assert!((r.last("rootOf2") - 2f64.sqrt()).abs() < 1e-14);
    for t in [0.0f64, 0.25, 0.5, 1.0, 1.5, 2.0] {
        // quadratic drag: the function and the written-out law give the same run, and both
        // follow v0 / (1 + k v0 t / m)
        let v = 30.0 / (1.0 + k * 30.0 * t / 1200.0);
        assert!((r.at("v", t) - v).abs() < 1e-5 * v, "v({t})");
        assert!(
            (r.at("v", t) - r.at("vDirect", t)).abs() < 1e-9,
            "v({t}) against the written-out drag"
        );
        // while loop (Newton) and for loop (Horner), default and named inputs
        assert!(
            (r.at("root", t) - (1.0 + t).sqrt()).abs() < 1e-13,
            "root({t})"
        );
        assert!((r.at("e", t) - (t / 2.0).exp()).abs() < 1e-13, "e({t})");
        let h = t / 2.0;
        let e3 = 1.0 + h + h * h / 2.0 + h * h * h / 6.0;
        assert!((r.at("e3", t) - e3).abs() < 1e-13, "e3({t})");
        // two outputs of one call
        assert!((r.at("r", t) - 2.0).abs() < 1e-13, "r({t})");
        assert!((r.at("phi", t) - t).abs() < 1e-13, "phi({t})");
        // index reduction differentiated x = cube(time) (annotated derivative) and
        // x2 = poly3(time) (derivative of the loop)
        assert!((r.at("vx", t) - 3.0 * t * t).abs() < 1e-9, "vx({t})");
        assert!((r.at("vx2", t) - 3.0 * t * t).abs() < 1e-9, "vx2({t})");
        // an algebraic equation through a function, solved with its derivative
        assert!((r.at("z", t) - (2.0 + t).powi(2)).abs() < 1e-8, "z({t})");
    }
}

#[test]
fn reductions_with_iterators_match_their_closed_forms() {
    let r = simulate("tests/components/reductions.hmc", &[], &[]);
    assert_eq!(r.last("tri"), 25.0);
    for t in [0.0f64, 0.5, 1.0] {
        let e = (-t).exp();
        let close = |name: &str, want: f64| {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < 1e-4 * want.abs().max(1.0),
                "{name}({t}) = {got}, expected {want}"
            );
        };
        close("s", 6.0 * e);
        close("q", 14.0 * e);
        close("p", 6.0 * e.powi(3));
        close("hi", 3.0 * e);
        close("lo", 3.0 * e - 3.0);
        for (i, w) in [1.0, 3.0, 6.0].iter().enumerate() {
            let k = (i + 1) as f64;
            close(&format!("sq[{}]", i + 1), k * k * e * e);
            close(&format!("w[{}]", i + 1), w * e);
        }
    }
}

#[test]
fn redeclared_components_and_classes_run_like_the_model_written_directly() {
    let r = simulate("tests/components/replaceable.hmc", &[], &[]);
    // every variable of the redeclared drives against the written-out soft drive, and of the
    // template as it is against its written-out defaults
    let pairs = [
        ("derived.", ""),
        ("modified.", ""),
        ("body.", ""),
        ("base.torque.", "stiffTorqueRef."),
        ("base.motor.", "stiffMotorRef."),
        ("base.shaft.", "stiffShaftRef."),
        ("base.load.", "stiffLoadRef."),
    ];
    let mut compared = 0;
    for (prefix, direct) in pairs {
        for name in r.names.iter().filter(|n| n.starts_with(prefix)) {
            let rest = &name[prefix.len()..];
            let other = format!("{direct}{rest}");
            if !r.names.contains(&other) {
                continue;
            }
            let (a, b) = (r.col(name), r.col(&other));
            for row in &r.rows {
                assert!(
                    (row[a] - row[b]).abs() <= 1e-9 * (1.0 + row[b].abs()),
                    "{name} = {} but {other} = {} at t = {}",
                    row[a],
                    row[b],
                    row[0]
                );
            }
            compared += 1;
        }
    }
    assert!(compared > 60, "only {compared} columns compared");
    // and the redeclarations changed something: the soft drive is not the stiff one
    assert_eq!(r.last("modified.load.J"), 4.0);
    assert_eq!(r.last("derived.shaft.c"), 100.0);
    assert_eq!(r.last("base.shaft.c"), 1e4);
    assert!((r.last("base.load.w") - r.last("load.w")).abs() > 1.0);
    // the mean acceleration is the torque over the total inertia: 10 / 5 and 10 / 3
    assert!((r.last("load.w") - 4.0).abs() < 0.1);
    assert!((r.last("base.load.w") - 20.0 / 3.0).abs() < 0.1);
}

#[test]
fn functions_over_arrays_match_closed_forms() {
    let r = simulate("tests/components/array_functions.hmc", &[], &[]);
    // parameters bound by calls
    assert_eq!(r.last("nrm"), 5.0);
    assert_eq!(r.last("rot[1]"), 2.0);
    assert_eq!(r.last("rot[2]"), -1.0);
    // the rotation through matVec equals the model written element by element, and cos/sin
    let (x1, x2, e1, e2) = (r.col("x[1]"), r.col("x[2]"), r.col("xe[1]"), r.col("xe[2]"));
    for row in &r.rows {
        assert!(
            (row[x1] - row[e1]).abs() < 1e-9,
            "x[1] {} xe[1] {}",
            row[x1],
            row[e1]
        );
        assert!(
            (row[x2] - row[e2]).abs() < 1e-9,
            "x[2] {} xe[2] {}",
            row[x2],
            row[e2]
        );
    }
    for t in [0.0f64, 0.7, 1.3, 2.0] {
        let close = |name: &str, want: f64, tol: f64| {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() <= tol,
                "{name}({t}) = {got}, expected {want}"
            );
        };
        close("x[1]", t.cos(), 1e-4);
        close("x[2]", -t.sin(), 1e-4);
        close("n", 5.0 * t, 1e-9);
        // (t, 1) [1, 2; 3, 4] (t, 1)' = t^2 + 5 t + 4
        close("qf", t * t + 5.0 * t + 4.0, 1e-9);
        close("s", 3.0 * t + 3.0, 1e-9);
        close("m", 2.0 * t, 1e-9);
        for (i, k) in [1.0, 4.0, 9.0].iter().enumerate() {
            close(&format!("sq[{}]", i + 1), k * t * t, 1e-9);
        }
        close("q[1]", t, 1e-9);
        close("q[2]", 2.0 * t * t, 1e-9);
        close("vq[1]", 1.0, 1e-6);
        close("vq[2]", 4.0 * t, 1e-6);
        close("w", t * t + 1.0, 1e-9);
        close("dw", 2.0 * t, 1e-6);
        for (i, k) in [1.0, 3.0, 6.0].iter().enumerate() {
            close(&format!("cs[{}]", i + 1), k * t, 1e-9);
        }
        close("fs", 6.0 * t, 1e-9);
        close("dsp", 3.0 * t, 1e-9);
        close("msp", 7.0 * t / 3.0, 1e-9);
        close("tr", 5.0 * t, 1e-9);
        close("col", 6.0 * t, 1e-9);
        close("Dg[1,1]", t, 1e-9);
        close("Dg[1,2]", 0.0, 1e-12);
        close("Dg[2,1]", 0.0, 1e-12);
        close("Dg[2,2]", 2.0 * t, 1e-9);
        close("r2[1]", -t, 1e-9);
        close("r2[2]", -1.0, 1e-9);
    }
}

#[test]
fn functions_over_records_match_closed_forms() {
    let r = simulate("tests/components/record_functions.hmc", &[], &[]);
    for t in [0.0f64, 0.6, 1.1, 2.0] {
        let close = |name: &str, want: f64, tol: f64| {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() <= tol,
                "{name}({t}) = {got}, expected {want}"
            );
        };
        close("g2.ratio", 2.0, 1e-12);
        close("g2.eff", 0.98, 1e-12);
        close("g12.ratio", 6.0, 1e-12);
        close("g12.eff", 0.97 * 0.98, 1e-12);
        close("st.x", (2.0 * t).cos(), 1e-9);
        close("st.v", -2.0 * (2.0 * t).sin(), 1e-9);
        close("e", 2.0, 1e-9);
        close("vx", -2.0 * (2.0 * t).sin(), 1e-6);
        close("tauOut", 10.0 * t * 3.0 * 0.97, 1e-9);
        close("tauMade", 10.0 * 4.0 * 0.96, 1e-9);
        close("tauCtor", t, 1e-9);
        close("e2", 2.0, 1e-9);
        close("g3.ratio", 5.0, 1e-12);
        close("g3.eff", 0.95, 1e-12);
        close("g4.ratio", 1.5, 1e-12);
        close("g4.eff", 0.9, 1e-12);
        close("st2.x", (2.0 * t).cos(), 1e-9);
        close("st2.v", -2.0 * (2.0 * t).sin(), 1e-9);
    }
}

#[test]
fn constrainedby_modifiers_apply_to_declarations_and_redeclarations() {
    let r = simulate("tests/components/constrainedby_modifier.hmc", &[], &[]);
    // J from the clause, from the declaration over the clause, from the redeclaration
    for (load, j) in [
        ("base.load", 4.0),
        ("base.own", 3.0),
        ("swapped.load", 2.0),
        ("swapped.own", 3.0),
    ] {
        assert_eq!(r.last(&format!("{load}.J")), j, "{load}.J");
        for t in [0.0, 0.5, 1.0] {
            // from rest (the clause's start values) under a torque of 10: w = 10 t / J
            let w = r.at(&format!("{load}.w"), t);
            assert!((w - 10.0 * t / j).abs() < 1e-6, "{load}.w({t}) = {w}");
            let phi = r.at(&format!("{load}.phi"), t);
            assert!(
                (phi - 5.0 * t * t / j).abs() < 1e-6,
                "{load}.phi({t}) = {phi}"
            );
        }
    }
}

#[test]
fn outer_components_use_the_nearest_inner_one() {
    let r = simulate("tests/components/inner_outer.hmc", &[], &[]);
    // only the inner components are variables of the model
    for absent in ["b1.env.T_amb", "b1.T0", "o1.housing.flange.phi", "f.env.g"] {
        assert!(
            !r.names.iter().any(|n| n == absent),
            "{absent} is in the result"
        );
    }
    for t in [0.0f64, 0.3, 1.0, 1.7, 2.0] {
        let close = |name: &str, want: f64, tol: f64| {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < tol,
                "{name}({t}) = {got}, expected {want}"
            );
        };
        // cooling towards the nearest enclosing environment: T_amb + (T0 - T_amb) e^(-G t / C)
        close("b1.T", 300.0 + 100.0 * (-0.25 * t).exp(), 1e-4);
        close("b2.T", 300.0 + 100.0 * (-0.125 * t).exp(), 1e-4);
        close("bodies[1].T", 300.0 + 100.0 * (-0.125 * t).exp(), 1e-4);
        close("bodies[2].T", 300.0 + 100.0 * (-0.5 * t).exp(), 1e-4);
        close("room.b.T", 280.0 + 120.0 * (-0.25 * t).exp(), 1e-4);
        // the common gravity g = 3
        close("f.h", 10.0 - 1.5 * t * t, 1e-6);
        // oscillators on the shared housing, which takes both spring torques
        close("o1.J.phi", (2.0 * t).cos(), 1e-4);
        close("o2.J.phi", 0.5 * (3.0 * t).cos(), 1e-4);
        close(
            "housing.flange.tau",
            4.0 * (2.0 * t).cos() + 4.5 * (3.0 * t).cos(),
            1e-3,
        );
    }
    // setting the inner component reaches every outer one; an outer one cannot be set
    let warm = simulate(
        "tests/components/inner_outer.hmc",
        &[("env.T_amb", 310.0)],
        &[],
    );
    let want = 310.0 + 90.0 * (-0.25f64).exp();
    assert!((warm.at("b1.T", 1.0) - want).abs() < 1e-4);
    assert!((warm.at("room.b.T", 1.0) - r.at("room.b.T", 1.0)).abs() < 1e-9);
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(package_file("tests/components/inner_outer.hmc"))
        .args(["--set", "b1.env.T_amb=310"])
        .output()
        .expect("run hmcc");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("`b1.env` is an `outer` component"), "{err}");
}

#[test]
fn algorithm_sections_in_models_match_their_closed_forms() {
    let r = simulate("tests/components/algorithm_section.hmc", &[], &[]);
    for t in [0.0f64, 0.1, 0.5, 0.9, 1.3, 2.0] {
        let x = (-t).exp();
        let close = |name: &str, want: f64, tol: f64| {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < tol,
                "{name}({t}) = {got}, expected {want}"
            );
        };
        close("x", x, 1e-6);
        close("y", 2.0 * x + 1.0, 1e-6);
        close("s", 10.0 * x, 1e-5);
        for i in 1..=4 {
            close(&format!("p[{i}]"), x.powi(i), 1e-6);
        }
        close("clipped", x.min(0.5), 1e-6);
        close("u", 5.0, 1e-12);
        close("w", 3.0, 1e-12);
        close("a", 2.0, 1e-9);
        close("b", 1.0, 1e-9);
        close("q", 3.0 * x, 1e-5);
    }
    // when statements: the times at which they fired, and the values they assigned
    let fired = |name: &str, want: f64| {
        let at = r.first_time(name, |v| v != r.at(name, 0.0)).expect(name);
        assert!(
            (at - want).abs() < 1e-4,
            "{name} changed at {at}, expected {want}"
        );
    };
    fired("count", 2f64.ln());
    fired("stage", 1.25f64.ln());
    assert_eq!(r.last("count"), 1.0);
    assert!((r.last("tLast") - 2f64.ln()).abs() < 1e-4);
    assert_eq!(r.last("level"), 10.0);
    assert_eq!(r.at("stage", 1.0), 1.0);
    assert_eq!(r.last("stage"), 2.0);
    let two = r.first_time("stage", |v| v == 2.0).expect("stage 2");
    assert!((two - (1.0f64 / 0.3).ln()).abs() < 1e-4, "stage 2 at {two}");
}

#[test]
fn an_assert_in_a_function_passes_or_stops_the_run_at_its_place() {
    let r = simulate("tests/components/function_assert.hmc", &[], &[]);
    for t in [0.0f64, 0.2, 0.4, 0.5] {
        let want = 2.0 / 3.0 * (1.0 - (1.0 - t).powf(1.5));
        assert!((r.at("z", t) - want).abs() < 1e-6, "z({t})");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(package_file("tests/components"))
        .args(["simulate", "function_assert.hmc", "--set", "c=0.25", "-o"])
        .arg(scratch_dir("function_assert_fails").join("r.csv"))
        .output()
        .expect("run hmcc");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("safeSqrt needs a non-negative argument"),
        "{err}"
    );
    assert!(
        err.contains("function_assert.hmc:10:5"),
        "the assert's place:\n{err}"
    );
    assert!(err.contains("this assertion failed"), "{err}");
    let t: f64 = err
        .split("(at time ")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .and_then(|s| s.parse().ok())
        .expect("the time of the failure");
    assert!((t - 0.25).abs() < 1e-6, "failed at {t}");
}

#[test]
fn enumeration_names_are_in_the_mat_description() {
    let dir = scratch_dir("enumeration_mat");
    let mat = dir.join("result.mat");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(package_file("tests/components/enumeration_gear.hmc"))
        .args(["--vars", "*", "-o"])
        .arg(&mat)
        .output()
        .expect("run hmcc");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&mat).expect("read the MAT file");
    // `description` is a column-wise character matrix: each column is one string
    let descriptions = mat_text_columns(&bytes, "description");
    let names = mat_text_columns(&bytes, "name");
    let at = |n: &str| names.iter().position(|x| x == n).expect(n);
    for var in ["gear", "startGear"] {
        assert!(
            descriptions[at(var)].contains("Gear: 1 = low, 2 = high, 3 = reverse"),
            "{var}: {:?}",
            descriptions[at(var)]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The strings of the MAT v4 text matrix `name` (one per column, blanks trimmed).
fn mat_text_columns(bytes: &[u8], name: &str) -> Vec<String> {
    let mut at = 0;
    while at + 20 <= bytes.len() {
        let word = |k: usize| {
            i32::from_le_bytes(
                bytes[at + 4 * k..at + 4 * k + 4]
                    .try_into()
                    .expect("4 bytes"),
            )
        };
        let (ty, rows, cols, namelen) = (word(0), word(1) as usize, word(2) as usize, word(4));
        let start = at + 20;
        let matrix_name = String::from_utf8_lossy(&bytes[start..start + namelen as usize - 1]);
        let data = start + namelen as usize;
        // the P digit of the type MOPT: 0 double, 1 single, 2 int32, 3 int16, 4 uint16, 5 uint8
        let width = match ty % 100 / 10 {
            1 | 2 => 4,
            3 | 4 => 2,
            5 => 1,
            _ => 8,
        };
        if matrix_name == name {
            return (0..cols)
                .map(|j| {
                    let col = &bytes[data + j * rows * width..data + (j + 1) * rows * width];
                    let chars: String = col.chunks(width).map(|c| c[0] as char).collect();
                    chars.trim_end_matches(['\0', ' ']).to_string()
                })
                .collect();
        }
        at = data + rows * cols * width;
    }
    panic!("no matrix `{name}`");
}

#[test]
fn msl_signal_blocks_match_closed_forms() {
    let r = simulate("tests/components/msl_blocks.hmc", &[], &[]);
    let pi = std::f64::consts::PI;
    let trapezoid = |t: f64| {
        if !(0.1..2.1).contains(&t) {
            return 0.5;
        }
        let s = (t - 0.1) % 1.0;
        0.5 + if s < 0.2 {
            2.0 * s / 0.2
        } else if s < 0.5 {
            2.0
        } else if s < 0.6 {
            2.0 * (0.6 - s) / 0.1
        } else {
            0.0
        }
    };
    let exp_sine = |t: f64| {
        -1.0 + if t < 0.2 {
            0.0
        } else {
            3.0 * (-1.5 * (t - 0.2)).exp() * (4.0 * pi * (t - 0.2) + 0.4).sin()
        }
    };
    let exponentials = |t: f64| {
        let s = t - 0.3;
        if s < 0.0 {
            0.0
        } else if s < 0.6 {
            2.0 * (1.0 - (-s / 0.2).exp())
        } else {
            2.0 * (1.0 - (-3.0f64).exp()) * (-(s - 0.6) / 0.5).exp()
        }
    };
    let ramp = |t: f64| 2.0 * t + 1.0;
    let wd = 10.0 * 0.91f64.sqrt();
    for t in [
        0.05, 0.2, 0.37, 0.42, 0.65, 0.75, 0.95, 1.2, 1.45, 1.63, 2.05, 2.3, 2.9,
    ] {
        assert_close(
            &format!("trapezoid.y({t})"),
            r.at("trapezoid.y", t),
            trapezoid(t),
            1e-7,
        );
        assert_close(
            &format!("expSine.y({t})"),
            r.at("expSine.y", t),
            exp_sine(t),
            1e-7,
        );
        assert_close(
            &format!("exponentials.y({t})"),
            r.at("exponentials.y", t),
            exponentials(t),
            1e-7,
        );
        assert_close(&format!("ramp.y({t})"), r.at("ramp.y", t), ramp(t), 1e-7);
        let second = 2.0
            * (1.0 - (-3.0 * t).exp() * ((wd * t).cos() + 0.3 / 0.91f64.sqrt() * (wd * t).sin()));
        assert_close(
            &format!("secondOrder.y({t})"),
            r.at("secondOrder.y", t),
            second,
            1e-5,
        );
        let pid = 2.0 * (1.0 + 2.0 * t + 10.0 * (-100.0 * t).exp());
        assert_close(&format!("pid.y({t})"), r.at("pid.y", t), pid, 1e-5);
        let derivative = 6.0 + 54.0 * (-20.0 * t).exp();
        assert_close(
            &format!("derivative.y({t})"),
            r.at("derivative.y", t),
            derivative,
            1e-5,
        );
        let (u, e, tr) = (ramp(t), exp_sine(t), trapezoid(t));
        assert_close(
            &format!("sum.y({t})"),
            r.at("sum.y", t),
            u - 2.0 * e + 0.5 * tr,
            1e-7,
        );
        assert_close(
            &format!("add3.y({t})"),
            r.at("add3.y", t),
            u + 2.0 * exponentials(t) - 1.0,
            1e-7,
        );
        assert_close(
            &format!("division.y({t})"),
            r.at("division.y", t),
            u / tr,
            1e-7,
        );
        assert_close(
            &format!("absolute.y({t})"),
            r.at("absolute.y", t),
            e.abs(),
            1e-7,
        );
        assert_close(
            &format!("sign1.y({t})"),
            r.at("sign1.y", t),
            e.signum(),
            0.0,
        );
        assert_close(&format!("root.y({t})"), r.at("root.y", t), u.sqrt(), 1e-7);
        assert_close(
            &format!("limiter.y({t})"),
            r.at("limiter.y", t),
            e.clamp(-0.5, 1.5),
            1e-7,
        );
        let dead = if e > 0.5 {
            e - 0.5
        } else if e < -1.0 {
            e + 1.0
        } else {
            0.0
        };
        assert_close(
            &format!("deadZone.y({t})"),
            r.at("deadZone.y", t),
            dead,
            1e-7,
        );
        assert_close(
            &format!("oldLimiter.y({t})"),
            r.at("oldLimiter.y", t),
            e.clamp(-0.8, 0.8),
            1e-7,
        );
    }
}

#[test]
fn msl_rotational_sources_match_closed_forms() {
    let r = simulate("tests/components/msl_rotational_sources.hmc", &[], &[]);
    for t in [0.3, 0.9, 1.5, 2.4, 3.0] {
        // J dw/dt = tau_nominal*w/w_nominal: -0.4 w on J = 2; -0.5 |w| on J = 1
        assert_close(
            &format!("J1.w({t})"),
            r.at("J1.w", t),
            10.0 * (-0.2 * t).exp(),
            1e-6,
        );
        assert_close(
            &format!("J3.w({t})"),
            r.at("J3.w", t),
            4.0 * (-0.5 * t).exp(),
            1e-6,
        );
        // -1 N.m on J = 0.5 until 1 s, then +2 N.m
        let w2 = if t < 1.0 {
            -2.0 * t
        } else {
            -2.0 + 4.0 * (t - 1.0)
        };
        assert_close(&format!("J2.w({t})"), r.at("J2.w", t), w2, 1e-6);
        // 5 rad/s against a 0.7 N.m.s/rad damper
        assert_close(
            &format!("drive.phi({t})"),
            r.at("drive.phi", t),
            5.0 * t,
            1e-6,
        );
        assert_close(&format!("drive.tau({t})"), r.at("drive.tau", t), 3.5, 1e-9);
    }
}

#[test]
fn connectors_with_array_members_and_arrays_of_signal_connectors_connect_element_by_element() {
    let r = simulate("tests/components/connector_arrays.hmc", &[], &[]);
    // potentials {1, 2} through 2 + 3 ohms in series to ground
    assert_close("r1.p.i[1]", r.at("r1.p.i[1]", 0.1), 0.2, 1e-9);
    assert_close("r1.p.i[2]", r.at("r1.p.i[2]", 0.1), 0.4, 1e-9);
    assert_close("r1.n.v[2]", r.at("r1.n.v[2]", 0.1), 2.0 - 2.0 * 0.4, 1e-9);
    assert_close("r2.n.i[1]", r.at("r2.n.i[1]", 0.1), -0.2, 1e-9);
    // sum.u[1] and sum.u[2] connected to one constant 3, sum2.u connected to sum.u whole
    assert_close("sum.y", r.at("sum.y", 0.1), 6.0, 1e-12);
    assert_close("sum2.y", r.at("sum2.y", 0.1), 9.0, 1e-12);
}

#[test]
fn modelica_math_functions_are_the_built_ins() {
    let r = simulate("tests/components/msl_math.hmc", &[], &[]);
    for t in [0.0, 0.4, 1.3, 2.5f64] {
        let a = t.sin() + (2.0 * t).cos() + (0.5 * t).tan();
        let b = (t / 6.0).asin() + 0.2f64.acos() + t.atan() + (-1.0f64).atan2(-t - 1.0);
        let c = (0.3 * t).sinh() + (0.2 * t).cosh() + t.tanh();
        let d = (-t).exp() + (1.0 + t).ln() + (10.0 + t).log10();
        assert_close(&format!("a({t})"), r.at("a", t), a, 1e-12);
        assert_close(&format!("b({t})"), r.at("b", t), b, 1e-12);
        assert_close(&format!("c({t})"), r.at("c", t), c, 1e-12);
        assert_close(&format!("d({t})"), r.at("d", t), d, 1e-12);
        assert_close(&format!("x({t})"), r.at("x", t), t.sin(), 1e-6);
        assert_close(&format!("q({t})"), r.at("q", t), (-t).exp(), 1e-12);
        assert_close(&format!("v({t})"), r.at("v", t), -(-t).exp(), 1e-9);
    }
}

#[test]
fn msl_unit_conversions_and_attributes_of_function_variables() {
    let r = simulate("tests/components/msl_conversions.hmc", &[], &[]);
    let pi = std::f64::consts::PI;
    for t in [0.5, 1.0] {
        assert_close("w", r.at("w", t), 3000.0 * t * pi / 30.0, 1e-9);
        assert_close("n", r.at("n", t), 100.0 * t * 30.0 / pi, 1e-9);
        assert_close("deg", r.at("deg", t), 30.0 * t, 1e-9);
        assert_close("bar", r.at("bar", t), 2.0 * t, 1e-12);
        assert_close("degC", r.at("degC", t), 20.0 + t, 1e-9);
        assert_close("kmh", r.at("kmh", t), 36.0 * t, 1e-9);
        assert_close("hour", r.at("hour", t), t, 1e-12);
        assert_close("litre", r.at("litre", t), 5.0 * t, 1e-12);
        let w = 3000.0 * t * pi / 30.0;
        assert_close("E", r.at("E", t), 0.5 * 2.0 * w * w, 1e-6);
    }
}

#[test]
fn continuous_blocks_follow_their_init_type() {
    let r = simulate("tests/components/init_types.hmc", &[], &[]);
    let wd = 10.0 * 0.91f64.sqrt();
    for t in [0.0, 0.1, 0.35, 1.0f64] {
        // k/(T s + 1) with k = 2, T = 0.5, u = 1: steady 2; from 0.5; from the guess 1
        assert_close(&format!("steady.y({t})"), r.at("steady.y", t), 2.0, 1e-7);
        let from = |y0: f64| 2.0 - (2.0 - y0) * (-t / 0.5).exp();
        assert_close(
            &format!("state.y({t})"),
            r.at("state.y", t),
            from(0.5),
            1e-6,
        );
        assert_close(
            &format!("guess.y({t})"),
            r.at("guess.y", t),
            from(1.0),
            1e-6,
        );
        assert_close(
            &format!("integrator.y({t})"),
            r.at("integrator.y", t),
            3.0 + 3.0 * t,
            1e-6,
        );
        // y = k (x + u) = 4 at t = 0, so x(0) = 1 and x = 1 + t/T
        assert_close(&format!("pi.y({t})"), r.at("pi.y", t), 4.0 + 4.0 * t, 1e-6);
        assert_close(&format!("second.y({t})"), r.at("second.y", t), 2.0, 1e-7);
        // from y = 1 with der(y) = 0
        let s = 2.0 - (-3.0 * t).exp() * ((wd * t).cos() + 0.3 / 0.91f64.sqrt() * (wd * t).sin());
        assert_close(
            &format!("secondOut.y({t})"),
            r.at("secondOut.y", t),
            s,
            1e-6,
        );
        // y = 5 with the derivative filter in steady state: xi(0) = 5/2 - 1, xi' = 1/Ti
        assert_close(
            &format!("pid.y({t})"),
            r.at("pid.y", t),
            5.0 + 4.0 * t,
            1e-6,
        );
        // x(0) = u(0) = 1, then y = (k/T)(u - x) = 2 k (1 - exp(-t/T))
        let d = 6.0 * (1.0 - (-20.0 * t).exp());
        assert_close(
            &format!("derivative.y({t})"),
            r.at("derivative.y", t),
            d,
            1e-6,
        );
    }
}

#[test]
fn msl_translational_components_match_closed_forms() {
    let r = simulate("tests/components/msl_translational.hmc", &[], &[]);
    let wd = 20.0 * 0.96f64.sqrt();
    let c = 0.5 * (5.0f64 / 3.0).ln(); // coth(c) = 4
    for t in [0.1, 0.45, 1.0, 2.0f64] {
        // x'' = -400 x - 8 x' about the rest position 1 m, from 0.1 m at rest
        let x = 0.1 * (-4.0 * t).exp() * ((wd * t).cos() + 4.0 / wd * (wd * t).sin());
        assert_close(&format!("body.s({t})"), r.at("body.s", t), 1.0 + x, 1e-6);
        assert_close(
            &format!("bodyPosition.s({t})"),
            r.at("bodyPosition.s", t),
            1.0 + x,
            1e-6,
        );
        // 2 v' = 2 - 2 v^2 from v = 4: v = coth(t + c)
        let v = 1.0 / (t + c).tanh();
        assert_close(&format!("sled.v({t})"), r.at("sled.v", t), v, 1e-6);
        assert_close(
            &format!("sledSpeed.v({t})"),
            r.at("sledSpeed.v", t),
            v,
            1e-6,
        );
        assert_close(
            &format!("dragForce.f({t})"),
            r.at("dragForce.f", t),
            2.0 * v * v,
            1e-5,
        );
        // 30 N.m on J + m r^2 = 0.5 + 100*0.25
        let w = 30.0 / 25.5 * t;
        assert_close(&format!("axle.w({t})"), r.at("axle.w", t), w, 1e-6);
        assert_close(
            &format!("vehicle.v({t})"),
            r.at("vehicle.v", t),
            0.5 * w,
            1e-6,
        );
        assert_close(
            &format!("vehicle.s({t})"),
            r.at("vehicle.s", t),
            0.25 * w * t,
            1e-6,
        );
        // 0.1 m/s through 50 rad/m
        assert_close(
            &format!("pinionSpeed.w({t})"),
            r.at("pinionSpeed.w", t),
            5.0,
            1e-9,
        );
        assert_close(&format!("feed.f({t})"), r.at("feed.f", t), 0.0, 1e-9);
    }
}

#[test]
fn elasto_backlash_bounces_elastically_and_its_damper_never_pulls() {
    let r = simulate("tests/components/elasto_backlash.hmc", &[], &[]);
    // undamped: coast 0.1 rad at 1 rad/s, half an oscillation at 100 rad/s on the spring,
    // coast back 0.2 rad at -1 rad/s, half an oscillation, coast forward again
    let half = std::f64::consts::PI / 100.0;
    let (t1, t2) = (0.1 + half, 0.3 + half);
    let t3 = t2 + half;
    let exact = |t: f64| -> (f64, f64) {
        if t < 0.1 {
            (t, 1.0)
        } else if t < t1 {
            (
                0.1 + (100.0 * (t - 0.1)).sin() / 100.0,
                (100.0 * (t - 0.1)).cos(),
            )
        } else if t < t2 {
            (0.1 - (t - t1), -1.0)
        } else if t < t3 {
            (
                -0.1 - (100.0 * (t - t2)).sin() / 100.0,
                -(100.0 * (t - t2)).cos(),
            )
        } else {
            (-0.1 + (t - t3), 1.0)
        }
    };
    for t in [0.05, 0.112, 0.125, 0.2, 0.34, 0.345, 0.4, 0.5] {
        let (phi, w) = exact(t);
        assert_close(&format!("J.phi({t})"), r.at("J.phi", t), phi, 1e-6);
        assert_close(&format!("J.w({t})"), r.at("J.w", t), w, 1e-4);
    }
    // damped: the torque has the sign of the deflection in contact and is zero in the gap
    let (pd, tau) = (r.col("gapDamped.phi_diff"), r.col("gapDamped.tau"));
    for row in &r.rows {
        let (x, m) = (row[pd], row[tau]);
        if x > 0.1 + 1e-9 {
            assert!(
                m >= -1e-9,
                "pulling torque {m} at deflection {x} (t = {})",
                row[0]
            );
        } else if x < -0.1 - 1e-9 {
            assert!(
                m <= 1e-9,
                "pulling torque {m} at deflection {x} (t = {})",
                row[0]
            );
        } else if x.abs() < 0.1 - 1e-9 {
            assert_close(&format!("torque in the gap at t = {}", row[0]), m, 0.0, 0.0);
        }
    }
    // and it leaves the first contact slower than it came
    let w_back = r.at("Jd.w", 0.2);
    assert!(
        w_back < -0.2 && w_back > -0.9,
        "speed after the damped contact: {w_back}"
    );
}

#[test]
fn msl_logical_blocks_follow_their_inputs() {
    let r = simulate("tests/components/msl_logical.hmc", &[], &[]);
    let b = |x: bool| if x { 1.0 } else { 0.0 };
    for t in [0.05, 0.2, 0.35, 0.5, 0.7, 0.9, 1.2, 1.5, 1.7, 1.95f64] {
        let sine = 2.0 * (2.0 * std::f64::consts::PI * t).sin();
        let step = t >= 0.3;
        // on above 1, off below -1: on over (1/12, 7/12) and (13/12, 19/12)
        let on = (1.0 / 12.0..7.0 / 12.0).contains(&t) || (13.0 / 12.0..19.0 / 12.0).contains(&t);
        let want = [
            ("step.y", b(step)),
            ("yes.y", 1.0),
            ("late.y", b(t > 0.8)),
            ("positive.y", b(sine > 0.5)),
            ("low.y", b(sine <= -1.0)),
            ("hysteresis.y", b(on)),
            ("both.y", b(sine > 0.5 && step)),
            ("either.y", b(sine <= -1.0 || t > 0.8)),
            ("notStep.y", b(!step)),
            ("switch1.y", if on { 10.0 } else { sine }),
            ("toReal.y", 3.0),
            ("toBoolean.y", b(sine >= 1.5)),
            ("greater.y", 0.0),
        ];
        for (name, value) in want {
            assert_close(&format!("{name}({t})"), r.at(name, t), value, 1e-7);
        }
    }
}

#[test]
fn combi_time_table_columns_offsets_and_extrapolation() {
    let r = simulate("tests/components/combi_time_table.hmc", &[], &[]);
    // table rows (t, col2, col3): (0, 0, 1), (1, 2, 3), (2, 2, 0); linear, extended by the
    // first or last segment
    let col = |k: usize, t: f64| -> f64 {
        let (p0, p1, p2) = if k == 2 {
            (0.0, 2.0, 2.0)
        } else {
            (1.0, 3.0, 0.0)
        };
        if t < 1.0 {
            p0 + (p1 - p0) * t
        } else {
            p1 + (p2 - p1) * (t - 1.0)
        }
    };
    for t in [0.25, 0.75, 1.25, 1.75, 2.25, 2.75f64] {
        let started = t >= 0.5;
        let two = |k: usize| 1.0 + if started { col(k, t) } else { 0.0 };
        assert_close(
            &format!("twoPoints.y[1]({t})"),
            r.at("twoPoints.y[1]", t),
            two(3),
            1e-9,
        );
        assert_close(
            &format!("twoPoints.y[2]({t})"),
            r.at("twoPoints.y[2]", t),
            two(2),
            1e-9,
        );
        let held = 0.5 + col(3, t.clamp(0.0, 2.0));
        assert_close(&format!("hold.y[1]({t})"), r.at("hold.y[1]", t), held, 1e-9);
        let tau = (t / 0.5) % 2.0;
        assert_close(
            &format!("periodic.y[1]({t})"),
            r.at("periodic.y[1]", t),
            col(2, tau),
            1e-9,
        );
        assert_close(
            &format!("periodic.y[2]({t})"),
            r.at("periodic.y[2]", t),
            col(3, tau),
            1e-9,
        );
        assert_close(
            &format!("plain.y[2]({t})"),
            r.at("plain.y[2]", t),
            col(3, t),
            1e-9,
        );
        assert_close(
            &format!("sum.y({t})"),
            r.at("sum.y", t),
            col(2, t) + two(2),
            1e-9,
        );
    }
}

#[test]
fn transfer_function_step_responses_match_partial_fractions() {
    let r = simulate("tests/components/transfer_function.hmc", &[], &[]);
    for t in [0.1, 0.5, 1.2, 2.9f64] {
        let s = t - 0.2;
        let (second, lag, lead) = if s < 0.0 {
            (0.0, 0.0, 0.0)
        } else {
            (
                // (2s + 1)/((s + 1)(s + 2)) / s = 1/2/s + 1/(s + 1) - 3/2/(s + 2)
                0.5 + (-s).exp() - 1.5 * (-2.0 * s).exp(),
                1.0 - (-s / 0.5).exp(),
                // (s + 2)/(0.25 s + 1): 4 at the step, then to 2
                2.0 + 2.0 * (-s / 0.25).exp(),
            )
        };
        assert_close(&format!("second.y({t})"), r.at("second.y", t), second, 1e-6);
        assert_close(&format!("lag.y({t})"), r.at("lag.y", t), lag, 1e-6);
        assert_close(&format!("lead.y({t})"), r.at("lead.y", t), lead, 1e-6);
        // steady state from the start: b(0)/a(0) = 1/2
        assert_close(&format!("steady.y({t})"), r.at("steady.y", t), 0.5, 1e-7);
    }
}

#[test]
fn elementwise_operators_act_element_by_element() {
    let r = simulate("tests/components/elementwise_ops.hmc", &[], &[]);
    let want = [
        ("p[1]", 3.0),
        ("p[2]", 8.0),
        ("q[1]", 2.0),
        ("q[2]", 2.0),
        ("y[1]", 4.0 + 0.25),
        ("y[2]", 16.0 + 0.25),
        ("z[1]", 0.5),
        ("z[2]", 0.25),
        ("m[1,1]", 1.0),
        ("m[1,2]", 0.0),
        ("m[2,1]", 0.0),
        ("m[2,2]", 4.0),
        ("e[1]", 4.0),
        ("e[2]", 9.0),
        ("g[1]", 2.0),
        ("g[2]", 8.0),
        ("h[1]", 8.0),
        ("h[2]", 9.0),
    ];
    for (name, value) in want {
        assert_close(name, r.at(name, 1.0), value, 1e-12);
    }
}

#[test]
fn array_built_ins_have_compile_time_values() {
    let r = simulate("tests/components/compile_time_arrays.hmc", &[], &[]);
    for (k, v) in [0.0, 1.0, 3.0, 2.0].iter().enumerate() {
        assert_close(
            &format!("padded[{}]", k + 1),
            r.at(&format!("padded[{}]", k + 1), 0.0),
            *v,
            0.0,
        );
    }
    assert_close("n", r.at("n", 0.0), 6.0, 0.0);
    assert_close("p", r.at("p", 0.0), 10.0, 1e-12);
    for t in [0.0, 0.5, 1.0f64] {
        let x = 0.5 * (-t).exp();
        assert_close(&format!("x[2]({t})"), r.at("x[2]", t), x, 1e-6);
        assert_close(&format!("y({t})"), r.at("y", t), 5.0 * x, 1e-6);
        assert_close(&format!("z[6]({t})"), r.at("z[6]", t), 3.0, 1e-12);
    }
}

#[test]
fn end_and_size_of_variable_arrays_in_equations() {
    let r = simulate("tests/components/subscript_end.hmc", &[], &[]);
    for t in [0.0, 0.5, 1.0f64] {
        let x = [(-t).exp(), (-2.0 * t).exp(), (-3.0 * t).exp()];
        assert_close(&format!("last({t})"), r.at("last", t), x[2], 1e-6);
        assert_close(&format!("before({t})"), r.at("before", t), x[1] + 4.0, 1e-6);
        assert_close(&format!("tail({t})"), r.at("tail", t), x[1] + x[2], 1e-6);
        assert_close(&format!("corner({t})"), r.at("corner", t), 7.0 * t, 1e-9);
        assert_close(
            &format!("mean({t})"),
            r.at("mean", t),
            x.iter().sum::<f64>() / 3.0,
            1e-6,
        );
    }
}

#[test]
fn vector_when_conditions_and_parameters_computed_at_initialization() {
    let r = simulate("tests/components/vector_when_free_parameter.hmc", &[], &[]);
    for t in [0.0, 0.3, 0.7, 1.1, 1.4, 1.7, 2.4, 2.9f64] {
        // k = target/2 = 1 from the initial equation (its start 5 is only a guess): x = 1 + t
        assert_close(&format!("k({t})"), r.at("k", t), 1.0, 1e-12);
        assert_close(&format!("x({t})"), r.at("x", t), 1.0 + t, 1e-6);
        // x > 1.5 at 0.5 s, x > 2.5 at 1.5 s, time > 2.25
        let count = [0.5, 1.5, 2.25].iter().filter(|&&s| t > s).count() as f64;
        assert_close(&format!("count({t})"), r.at("count", t), count, 0.0);
        let count2 = 10.0 * [0.2, 1.2].iter().filter(|&&s| t > s).count() as f64;
        assert_close(&format!("count2({t})"), r.at("count2", t), count2, 0.0);
        assert_close(
            &format!("hit({t})"),
            r.at("hit", t),
            if t > 1.0 { 1.0 } else { 0.0 },
            0.0,
        );
    }
}

#[test]
fn msl3_siunits_names_are_the_units_packages() {
    let r = simulate("tests/components/msl3_siunits.hmc", &[], &[]);
    for t in [0.0, 0.5, 1.0f64] {
        // -4 N.m on 2 kg.m2 from 3000 r/min
        let w = 3000.0 * std::f64::consts::PI / 30.0 - 2.0 * t;
        assert_close(&format!("w({t})"), r.at("w", t), w, 1e-9);
        assert_close(
            &format!("n({t})"),
            r.at("n", t),
            w * 30.0 / std::f64::consts::PI,
            1e-8,
        );
    }
}

#[test]
fn lim_pid_limits_its_output_and_winds_up_no_further() {
    let r = simulate("tests/components/lim_pid.hmc", &[], &[]);
    for t in [0.1, 0.2, 0.3, 0.5, 1.0, 1.5f64] {
        // PI, k = 2, Ti = 0.5, error 1: y = 2 (1 + 2 t) up to yMax = 3 at t = 0.25; then
        // der(xi) = (1 + (3 - 2 (1 + xi))/(2*0.9))/0.5, so xi -> 1.4 with tau = 0.45 s
        let (y, xi) = if t < 0.25 {
            (2.0 * (1.0 + 2.0 * t), 2.0 * t)
        } else {
            (3.0, 1.4 - 0.9 * (-(t - 0.25) / 0.45).exp())
        };
        assert_close(&format!("pi.y({t})"), r.at("pi.y", t), y, 1e-6);
        assert_close(&format!("pi.xi({t})"), r.at("pi.xi", t), xi, 1e-6);
        // PID with wp = 0.5, wd = 1: 2 (0.5 + 2 t + (Td/T_D) e^(-t/T_D)), T_D = Td/Nd = 0.01
        let pid = 2.0 * (0.5 + 2.0 * t + 10.0 * (-100.0 * t).exp());
        assert_close(&format!("pid.y({t})"), r.at("pid.y", t), pid, 1e-6);
        // P, k = 4, error -1: -4 limited to yMin = -2
        assert_close(&format!("p.y({t})"), r.at("p.y", t), -2.0, 1e-12);
    }
}

#[test]
fn a_sample_at_the_start_time_fires_at_every_later_instant() {
    let r = simulate("tests/components/sample_from_start.hmc", &[], &[]);
    for t in [0.05, 0.12, 0.3, 0.4, 0.62, 0.8, 0.95f64] {
        let k = (t / 0.25).floor();
        assert_close(&format!("n({t})"), r.at("n", t), k, 0.0);
    }
}

#[test]
fn msl_discrete_and_routing_blocks() {
    let r = simulate("tests/components/msl_discrete_routing.hmc", &[], &[]);
    for t in [0.05, 0.2, 0.3, 0.6, 0.9, 1.1, 1.4, 1.9f64] {
        let u = |s: f64| s.min(2.0);
        let sampled = u(0.25 * (t / 0.25).floor());
        let held = if t < 0.1 {
            -1.0
        } else {
            u(0.1 + 0.25 * ((t - 0.1) / 0.25).floor())
        };
        let delayed = if t < 0.25 {
            5.0
        } else {
            u(0.25 * ((t / 0.25).floor() - 1.0))
        };
        let want = [
            ("sampler.y", sampled),
            ("hold.y", held),
            ("delay.y", delayed),
            ("pass.y", u(t)),
            ("copies.y[2]", u(t)),
            ("mux.y[1]", u(t)),
            ("mux.y[3]", sampled),
            ("demux.y1[1]", u(t)),
            ("demux.y2[2]", sampled),
            ("pick.y", if t < 1.0 { u(t) } else { sampled }),
        ];
        for (name, value) in want {
            assert_close(&format!("{name}({t})"), r.at(name, t), value, 1e-9);
        }
    }
}

#[test]
fn semi_linear_has_one_slope_each_side_of_zero() {
    let r = simulate("tests/components/semi_linear.hmc", &[], &[]);
    for t in [0.1, 0.3, 0.6, 0.9f64] {
        let x = (2.0 * std::f64::consts::PI * t).sin();
        let y = if x >= 0.0 { 2.0 * x } else { 0.5 * x };
        assert_close(&format!("y({t})"), r.at("y", t), y, 1e-9);
    }
    // 2/pi over the positive half period, -0.5/pi over the negative one
    assert_close("e(1)", r.at("e", 1.0), 1.5 / std::f64::consts::PI, 1e-6);
}

#[test]
fn msl_rotational_sensors_and_sources_match_closed_forms() {
    let r = simulate("tests/components/msl_rotational_more.hmc", &[], &[]);
    for t in [0.5, 1.0, 2.0, 3.0f64] {
        // 4 N.m on 2 kg.m2 from rest
        assert_close("acc1.a", r.at("acc1.a", t), 2.0, 1e-6);
        assert_close("angleDisc.phi", r.at("angleDisc.phi", t), t * t + 0.5, 1e-6);
        // Accelerate, a_ref = 1, through the MultiSensor into 3 kg.m2
        assert_close("J2.phi", r.at("J2.phi", t), 0.5 * t * t, 1e-6);
        assert_close("multi.w", r.at("multi.w", t), t, 1e-6);
        assert_close("multi.tau", r.at("multi.tau", t), 3.0, 1e-6);
        assert_close("multi.power", r.at("multi.power", t), 3.0 * t, 1e-6);
        // from J1 (t^2) to J2 (t^2/2)
        assert_close(
            "relAngle.phi_rel",
            r.at("relAngle.phi_rel", t),
            -0.5 * t * t,
            1e-6,
        );
        assert_close("relAcc.a_rel", r.at("relAcc.a_rel", t), -1.0, 1e-6);
        // eddy current brake: ln x + x^2/2 falls at 20/11 per second, x = w/11
        let x = r.at("J5.w", t) / 11.0;
        let x0 = 20.0f64 / 11.0;
        assert_close(
            "eddy invariant",
            x.ln() + 0.5 * x * x,
            x0.ln() + 0.5 * x0 * x0 - 20.0 / 11.0 * t,
            1e-5,
        );
        assert_close("eddy.w_normalized", r.at("eddy.w_normalized", t), x, 1e-9);
        assert_close(
            "eddy.tau",
            r.at("eddy.tau", t),
            20.0 * x / (1.0 + x * x),
            1e-6,
        );
        assert_close("J9.w", r.at("J9.w", t), 11.0 * x, 1e-6);
    }
    // SignTorque: constant -2 N.m down to |w| = w0, then the linear (or exponential) part
    for t in [0.5, 1.0, 2.0, 2.4f64] {
        assert_close("J4.w", r.at("J4.w", t), 5.0 - 2.0 * t, 1e-6);
        assert_close("J6.w", r.at("J6.w", t), 5.0 - 2.0 * t, 1e-6);
        assert_close("J7.w", r.at("J7.w", t), 5.0 - 2.0 * t, 1e-6);
        assert_close("J8.w", r.at("J8.w", t), 5.0 - 2.0 * t, 1e-6);
    }
    let k = 5.0 * PI;
    for t in [2.5, 2.6, 3.0f64] {
        let w = 0.1 * (-20.0 * (t - 2.45)).exp();
        assert_close("J4.w", r.at("J4.w", t), w, 1e-6 + 1e-4 * w);
        let w7 = 2.0 / k * (-2.0 * k * (t - 2.45)).exp().atan();
        assert_close("J7.w", r.at("J7.w", t), w7, 1e-6 + 1e-4 * w7);
        let w8 = 2.0 / k * (1.0 / (1.0 + 2.0 * k * (t - 2.45))).atan();
        assert_close("J8.w", r.at("J8.w", t), w8, 1e-6);
        // the exponential regularization holds the speed within a few 1e-4 of zero
        assert!(
            r.at("J6.w", t).abs() < 2e-4,
            "J6.w({t}) = {}",
            r.at("J6.w", t)
        );
    }
}

#[test]
fn bearing_friction_stops_holds_and_breaks_loose() {
    let r = simulate("tests/components/bearing_friction.hmc", &[], &[]);
    let t_stop = 10.0 * 1.5f64.ln();
    for t in [1.0, 3.0, 4.0f64] {
        let w = 30.0 * (-0.1 * t).exp() - 20.0;
        assert_close("inertia.w", r.at("inertia.w", t), w, 1e-6);
        assert_close("bearing.tau", r.at("bearing.tau", t), 4.0 + 0.2 * w, 1e-6);
    }
    let stuck = r
        .first_time("bearing.mode", |m| m == 0.0)
        .expect("the bearing sticks");
    assert_close("stop time", stuck, t_stop, 1.5e-3);
    // held against 0 N.m, then against 3 N.m (below the breakaway torque 4.8 N.m)
    for t in [5.0, 6.5, 7.9f64] {
        assert_close("inertia.w", r.at("inertia.w", t), 0.0, 1e-9);
        assert_close("bearing.mode", r.at("bearing.mode", t), 0.0, 0.0);
    }
    assert_close("bearing.tau(7)", r.at("bearing.tau", 7.0), 3.0, 1e-6);
    // 5 N.m from t = 8 s breaks it loose
    for t in [8.5, 10.0, 12.0f64] {
        let w = 5.0 * (1.0 - (-0.1 * (t - 8.0)).exp());
        assert_close("inertia.w", r.at("inertia.w", t), w, 1e-6);
        assert_close("bearing.mode", r.at("bearing.mode", t), 1.0, 0.0);
    }
}

#[test]
fn msl_translational_sensors_and_sources_match_closed_forms() {
    let r = simulate("tests/components/msl_translational_more.hmc", &[], &[]);
    // the Position filter: s'' + 2 sigma s' + wn^2 s = wn^2 s_ref, underdamped
    let wc = 4.0 * PI;
    let (af, bf) = (1.3617, 0.618);
    let sigma = 0.5 * af * wc / bf;
    let wn2 = wc * wc / bf;
    let wd = (wn2 - sigma * sigma).sqrt();
    for t in [0.25, 0.5, 0.6, 0.7, 1.0, 2.0f64] {
        // 4 N on 2 kg from rest
        assert_close("acc1.a", r.at("acc1.a", t), 2.0, 1e-6);
        assert_close("m1.s", r.at("m1.s", t), t * t, 1e-6);
        // Accelerate, a_ref = 1, through the power and multi sensors into 3 kg
        assert_close("m2.s", r.at("m2.s", t), 0.5 * t * t, 1e-6);
        assert_close("multi.v", r.at("multi.v", t), t, 1e-6);
        assert_close("multi.f", r.at("multi.f", t), 3.0, 1e-6);
        assert_close("multi.power", r.at("multi.power", t), 3.0 * t, 1e-6);
        assert_close("power.power", r.at("power.power", t), 3.0 * t, 1e-6);
        // from m1 (t^2) to m2 (t^2/2)
        assert_close(
            "relPosition.s_rel",
            r.at("relPosition.s_rel", t),
            -0.5 * t * t,
            1e-6,
        );
        assert_close("relSpeed.v_rel", r.at("relSpeed.v_rel", t), -t, 1e-6);
        assert_close("relAcc.a_rel", r.at("relAcc.a_rel", t), -1.0, 1e-6);
        // Speed(exact = true) with a sine reference on 2 kg
        let w = 2.0 * PI;
        assert_close("m3.s", r.at("m3.s", t), (1.0 - (w * t).cos()) / w, 1e-6);
        assert_close(
            "force3.f",
            r.at("force3.f", t),
            2.0 * w * (w * t).cos(),
            1e-5,
        );
        // Speed(f_crit = 2) step response
        let v5 = if t < 0.5 {
            0.0
        } else {
            3.0 * (1.0 - (-wc * (t - 0.5)).exp())
        };
        assert_close("m5.v", r.at("m5.v", t), v5, 1e-6);
        // Position(exact = true), s_ref = t^2/2 on 1 kg
        assert_close("force4.f", r.at("force4.f", t), 1.0, 1e-6);
        // Position(f_crit = 2) step response
        let tau = t - 0.5;
        let s6 = if tau < 0.0 {
            0.0
        } else {
            1.0 - (-sigma * tau).exp() * ((wd * tau).cos() + sigma / wd * (wd * tau).sin())
        };
        assert_close("m6.s", r.at("m6.s", t), s6, 1e-6);
    }
}

#[test]
fn translational_brake_and_support_friction_stop_hold_and_release() {
    let r = simulate("tests/components/translational_friction.hmc", &[], &[]);
    for t in [0.5, 1.0, 1.9f64] {
        // 20 N on 10 kg, both directions
        assert_close("mass.v", r.at("mass.v", t), 4.0 - 2.0 * t, 1e-6);
        assert_close("brake.f", r.at("brake.f", t), 20.0, 1e-6);
        assert_close("mass2.v", r.at("mass2.v", t), -4.0 + 2.0 * t, 1e-6);
        assert_close("brake2.f", r.at("brake2.f", t), -20.0, 1e-6);
        assert_close("mass4.v", r.at("mass4.v", t), 4.0 - 2.0 * t, 1e-6);
        assert_close("housingForce.f", r.at("housingForce.f", t), -20.0, 1e-6);
    }
    let stuck = r
        .first_time("brake.mode", |m| m == 0.0)
        .expect("the brake sticks");
    assert_close("brake stop time", stuck, 2.0, 1.5e-3);
    let stuck2 = r
        .first_time("brake2.mode", |m| m == 0.0)
        .expect("brake2 sticks");
    assert_close("brake2 stop time", stuck2, 2.0, 1.5e-3);
    // held against 15 N (below 20 N) from t = 3 s
    for t in [2.5, 4.0, 4.9f64] {
        assert_close("mass.s", r.at("mass.s", t), 4.0, 1e-6);
        assert_close("mass.v", r.at("mass.v", t), 0.0, 1e-9);
        assert_close("mass2.s", r.at("mass2.s", t), -4.0, 1e-6);
    }
    assert_close("brake.f(4)", r.at("brake.f", 4.0), 15.0, 1e-6);
    // half the normal force from t = 5 s: 15 N against 10 N
    for t in [5.5, 6.0, 7.0f64] {
        assert_close("mass.v", r.at("mass.v", t), 0.5 * (t - 5.0), 1e-6);
        assert_close("brake.f", r.at("brake.f", t), 10.0, 1e-6);
        assert_close("brake.mode", r.at("brake.mode", t), 1.0, 0.0);
        assert_close("mass2.v", r.at("mass2.v", t), 0.0, 1e-9);
    }
    // SupportFriction with f = 2 + 0.2 v on 1 kg
    for t in [0.5, 1.0, 1.3f64] {
        let v = 13.0 * (-0.2 * t).exp() - 10.0;
        assert_close("mass3.v", r.at("mass3.v", t), v, 1e-6);
        assert_close("friction.f", r.at("friction.f", t), 2.0 + 0.2 * v, 1e-6);
    }
    let stuck3 = r
        .first_time("friction.mode", |m| m == 0.0)
        .expect("the support friction sticks");
    assert_close("friction stop time", stuck3, 5.0 * 1.3f64.ln(), 1.5e-3);
    assert_close("mass3.v(7)", r.last("mass3.v"), 0.0, 1e-9);
}

#[test]
fn move_sources_follow_their_signals() {
    let r = simulate("tests/components/move_sources.hmc", &[], &[]);
    for t in [0.25, 0.5, 1.0, 1.5, 2.0f64] {
        let (s, c) = (PI * t).sin_cos();
        assert_close("J.phi", r.at("J.phi", t), s, 1e-6);
        assert_close("J.w", r.at("J.w", t), PI * c, 1e-6);
        // the torque needs the second derivative: u[3], through the derivative annotations
        assert_close(
            "torque.tau",
            r.at("torque.tau", t),
            -2.0 * PI * PI * s,
            1e-6,
        );
        assert_close("m.s", r.at("m.s", t), 1.0 + 0.5 * t * t, 1e-6);
        assert_close("m.v", r.at("m.v", t), t, 1e-6);
        assert_close("force.f", r.at("force.f", t), 3.0, 1e-6);
    }
}

#[test]
fn rotational_adaptors_match_closed_forms() {
    let r = simulate("tests/components/rotational_adaptors.hmc", &[], &[]);
    for t in [0.25, 0.5, 1.0, 1.5, 2.0f64] {
        // tau = 4 N.m into the adaptor's flange, -4 N.m on the 2 kg.m2 inertia
        assert_close("toAngle.phi", r.at("toAngle.phi", t), t - t * t, 1e-6);
        assert_close("toAngle.w", r.at("toAngle.w", t), 1.0 - 2.0 * t, 1e-6);
        assert_close("toAngle.a", r.at("toAngle.a", t), -2.0, 1e-6);
        assert_close("J3.w", r.at("J3.w", t), 1.0 - 2.0 * t, 1e-6);
        // phi = sin(pi t) on 3 kg.m2, three ways
        let s = (PI * t).sin();
        for a in ["toTorque", "toTorque4", "toTorque5"] {
            let tau = format!("{a}.tau");
            assert_close(&tau, r.at(&tau, t), -3.0 * PI * PI * s, 1e-6);
        }
        assert_close("J2.phi", r.at("J2.phi", t), s, 1e-6);
        assert_close("J5.phi", r.at("J5.phi", t), s, 1e-6);
    }
}

#[test]
fn mass_with_stop_and_friction_hits_its_stops_and_sticks() {
    let r = simulate("tests/components/mass_stop_friction.hmc", &[], &[]);
    let t1 = (2.0f64 / 3.0).sqrt();
    let t2 = 2.0 + (4.0f64 / 3.0).sqrt();
    for t in [0.3, 0.6, 0.8f64] {
        assert_close("mass.s", r.at("mass.s", t), 1.5 * t * t, 1e-6);
        assert_close("mass.f", r.at("mass.f", t), 2.0, 1e-9);
    }
    let hit = r
        .first_time("mass.stopped", |x| x == 1.0)
        .expect("reaches the right stop");
    assert_close("right stop time", hit, t1, 1.5e-3);
    for t in [1.0, 1.5, 1.99f64] {
        // held at the stop with v = 0 against the 5 N push (the stop takes it, friction 5 N)
        assert_close("mass.s", r.at("mass.s", t), 1.0, 1e-9);
        assert_close("mass.v", r.at("mass.v", t), 0.0, 1e-9);
        assert_close("mass.mode", r.at("mass.mode", t), 0.0, 0.0);
    }
    for t in [2.5, 3.0, 3.15f64] {
        let s = 1.0 - 1.5 * (t - 2.0) * (t - 2.0);
        assert_close("mass.s", r.at("mass.s", t), s, 1e-6);
        assert_close("mass.v", r.at("mass.v", t), -3.0 * (t - 2.0), 1e-6);
    }
    let hit = r
        .first_time("mass.stopped", |x| x == -1.0)
        .expect("reaches the left stop");
    assert_close("left stop time", hit, t2, 1.5e-3);
    assert_close("mass.s(4)", r.last("mass.s"), -1.0, 1e-9);
    assert_close("mass.v(4)", r.last("mass.v"), 0.0, 1e-9);

    // Stribeck friction: v' = -(v + 1 + 2 exp(-2 v)), RK4 with h = 1e-4 until v < 0
    let accel = |v: f64| -(v + 1.0 + 2.0 * (-2.0 * v).exp());
    let h = 1e-4;
    let (mut t, mut s, mut v) = (0.0f64, 0.0f64, 3.0f64);
    let mut checked = 0;
    while v > 0.0 {
        for check in [0.2, 0.5, 1.0] {
            if (t - check).abs() < 0.5 * h {
                assert_close("slider.v", r.at("slider.v", t), v, 1e-5);
                assert_close("slider.s", r.at("slider.s", t), s, 1e-5);
                checked += 1;
            }
        }
        let (k1s, k1v) = (v, accel(v));
        let (k2s, k2v) = (v + 0.5 * h * k1v, accel(v + 0.5 * h * k1v));
        let (k3s, k3v) = (v + 0.5 * h * k2v, accel(v + 0.5 * h * k2v));
        let (k4s, k4v) = (v + h * k3v, accel(v + h * k3v));
        s += h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
        v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        t += h;
    }
    assert_eq!(checked, 3, "the reference passed every check time");
    let stuck = r
        .first_time("slider.mode", |m| m == 0.0)
        .expect("the slider sticks");
    assert_close("slider stop time", stuck, t, 2e-3);
    assert_close("slider.s at rest", r.last("slider.s"), s, 1e-4);
    assert_close("slider.v(4)", r.last("slider.v"), 0.0, 1e-9);
}

#[test]
fn lossy_gear_modes_match_closed_forms() {
    let r = simulate("tests/components/lossy_gear.hmc", &[], &[]);
    for t in [0.5, 2.0, 4.0f64] {
        // mesh efficiency 0.8 with flange_a driving, both directions
        assert_close("J1.a", r.at("J1.a", t), 40.0 / 9.0, 1e-6);
        assert_close("J2.a", r.at("J2.a", t), 20.0 / 9.0, 1e-6);
        assert_close(
            "gear1.tauLoss",
            r.at("gear1.tauLoss", t),
            0.2 * 10.0 / 9.0 * 5.0,
            1e-6,
        );
        assert_close("J11.a", r.at("J11.a", t), -40.0 / 9.0, 1e-6);
        assert_close("J13.a", r.at("J13.a", t), 40.0 / 9.0, 1e-6);
        assert_close(
            "housingTorque.tau",
            r.at("housingTorque.tau", t),
            10.0 / 3.0,
            1e-6,
        );
        assert_close("gear6.mode", r.at("gear6.mode", t), -1.0, 0.0);
        // efficiency 0.5 with flange_b driving
        assert_close("J3.a", r.at("J3.a", t), 5.0 / 3.0, 1e-6);
        assert_close("J4.a", r.at("J4.a", t), 5.0 / 6.0, 1e-6);
        assert_close("gear2.tauLoss", r.at("gear2.tauLoss", t), 5.0 / 3.0, 1e-6);
        // no losses
        assert_close("J7.a", r.at("J7.a", t), 5.0, 1e-6);
        assert_close("gear4.mode", r.at("gear4.mode", t), 2.0, 0.0);
    }
    // bearing friction 2 N.m: stuck under 1 N.m, rolling under 3 N.m
    for t in [0.3, 0.9f64] {
        assert_close("J5.w", r.at("J5.w", t), 0.0, 1e-9);
        assert_close("gear3.mode", r.at("gear3.mode", t), 0.0, 0.0);
    }
    for t in [1.5, 3.0, 5.0f64] {
        assert_close("J5.w", r.at("J5.w", t), 0.5 * (t - 1.0), 1e-6);
        assert_close("gear3.tauLoss", r.at("gear3.tauLoss", t), 2.0, 1e-6);
    }
    // a spinning input shaft drives the load until it sticks at t = 3.6 s
    for t in [0.5, 2.0, 3.5f64] {
        assert_close("J9.w", r.at("J9.w", t), 2.0 - t / 1.8, 1e-6);
    }
    let stuck = r
        .first_time("gear5.mode", |m| m == 0.0)
        .expect("gear5 sticks");
    assert_close("gear5 stop time", stuck, 3.6, 1.5e-3);
    assert_close("J9.w(5)", r.last("J9.w"), 0.0, 1e-9);
    assert_close("J10.w(5)", r.last("J10.w"), 0.0, 1e-9);
}

#[test]
fn translational_adaptors_match_closed_forms() {
    let r = simulate("tests/components/translational_adaptors.hmc", &[], &[]);
    for t in [0.25, 0.5, 1.0, 1.5, 2.0f64] {
        // f = 4 N into the adaptor's flange, -4 N on the 2 kg mass
        assert_close("toPosition.s", r.at("toPosition.s", t), t - t * t, 1e-6);
        assert_close("toPosition.v", r.at("toPosition.v", t), 1.0 - 2.0 * t, 1e-6);
        assert_close("toPosition.a", r.at("toPosition.a", t), -2.0, 1e-6);
        assert_close("m3.v", r.at("m3.v", t), 1.0 - 2.0 * t, 1e-6);
        // s = sin(pi t) on 3 kg, three ways
        let s = (PI * t).sin();
        for a in ["toForce", "toForce4", "toForce5"] {
            let f = format!("{a}.f");
            assert_close(&f, r.at(&f, t), -3.0 * PI * PI * s, 1e-6);
        }
        assert_close("m2.s", r.at("m2.s", t), s, 1e-6);
        assert_close("m5.s", r.at("m5.s", t), s, 1e-6);
    }
}

#[test]
fn mass_with_stop_and_friction_rejects_a_start_beyond_a_stop() {
    // the model of mass_stop_friction.hmc, with the mass starting at s = 1.5 > smax = 1
    let text = std::fs::read_to_string(package_file("tests/components/mass_stop_friction.hmc"))
        .expect("read the model");
    let bad = text.replace(
        "F_Stribeck = 0, s(fixed = true)",
        "F_Stribeck = 0, s(start = 1.5, fixed = true)",
    );
    assert_ne!(bad, text, "the start value was replaced");
    let dir = scratch_dir("mass_stop_beyond");
    let model = dir.join("beyond.hmc");
    std::fs::write(&model, bad).expect("write the model");
    let out = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(&model)
        .arg("-o")
        .arg(dir.join("result.csv"))
        .output()
        .expect("run hmcc");
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code; stderr:\n{stderr}");
    assert!(
        stderr.contains("starts beyond its right stop"),
        "the message names the stop:\n{stderr}"
    );
}

#[test]
fn lossy_gear_coulomb_oscillation_decays_linearly_and_sticks() {
    let r = simulate("tests/components/lossy_gear_oscillation.hmc", &[], &[]);
    let half = PI * (2.0f64 / 25.0).sqrt();
    // between turning points: phi_a = F/k*s + (A - F/k*s) cos(w (t - t_k)) about the shifted
    // rest point +-F/k (s = the sign of the Coulomb torque's push), w = sqrt(k/J)
    let w = (25.0f64 / 2.0).sqrt();
    let shift = 2.0 / 25.0;
    let mut amplitude = 1.0f64;
    for k in 0..6 {
        let t_k = k as f64 * half;
        // moving backward from a positive turning point, the friction pushes forward
        let centre = if amplitude > 0.0 { shift } else { -shift };
        for frac in [0.25, 0.5, 0.75] {
            let t = t_k + frac * half;
            let phi = centre + (amplitude - centre) * (w * (t - t_k)).cos();
            assert_close(&format!("Ja.phi({t:.3})"), r.at("Ja.phi", t), phi, 1e-5);
        }
        amplitude = -(amplitude - 2.0 * centre);
    }
    assert_close("final amplitude", amplitude, 0.04, 1e-12);
    // (mode is 0 in the first row, before the start event picks the backward swing)
    let stuck = r
        .first_time_after("gear.mode", 0.1, |m| m == 0.0)
        .expect("the gear sticks");
    assert_close("stick time", stuck, 6.0 * half, 1.5e-3);
    assert_close("Ja.phi(8)", r.last("Ja.phi"), 0.04, 1e-5);
    assert_close("Ja.w(8)", r.last("Ja.w"), 0.0, 1e-9);
}

#[test]
fn two_flange_sources_force_step_sign_force_and_rod_match_closed_forms() {
    let r = simulate("tests/components/msl_two_flange_sources.hmc", &[], &[]);
    for t in [0.5, 1.0, 2.0, 3.0f64] {
        // +-6 between 2 and 3 (kg.m2 or kg)
        assert_close("J1.a", r.at("J1.a", t), -3.0, 1e-6);
        assert_close("J2.a", r.at("J2.a", t), 2.0, 1e-6);
        assert_close("m1.a", r.at("m1.a", t), -3.0, 1e-6);
        assert_close("m2.a", r.at("m2.a", t), 2.0, 1e-6);
        // 1 N, then 3 N, on 4 kg through the rod
        let v = if t < 1.0 {
            t / 4.0
        } else {
            0.25 + 0.75 * (t - 1.0)
        };
        assert_close("m3.v", r.at("m3.v", t), v, 1e-6);
        assert_close("m4.v", r.at("m4.v", t), v, 1e-6);
        assert_close("rod length", r.at("m4.s", t) - r.at("m3.s", t), 0.5, 1e-9);
        // sign force -1 N with a linear zone below 0.1 m/s
        let v5 = if t < 1.9 {
            2.0 - t
        } else {
            0.1 * (-10.0 * (t - 1.9)).exp()
        };
        assert_close("m5.v", r.at("m5.v", t), v5, 1e-6);
    }
}

#[test]
fn short_classes_and_class_redeclarations_keep_their_modifiers() {
    let r = simulate("tests/components/short_classes.hmc", &[], &[]);
    let linear = |w0: f64, d: f64, j: f64, t: f64| w0 * (-d * t / j).exp();
    let quadratic = |w0: f64, k: f64, j: f64, t: f64| w0 / (1.0 + w0 * k * t / j);
    for t in [0.25, 0.5, 1.0] {
        let cases = [
            ("plain.J.w", linear(10.0, 3.0, 2.0, t)),
            ("heavy.J.w", linear(10.0, 3.0, 4.0, t)),
            ("heavier.J.w", linear(10.0, 3.0, 8.0, t)),
            ("pair[1].J.w", linear(5.0, 3.0, 4.0, t)),
            ("pair[2].J.w", linear(5.0, 3.0, 4.0, t)),
            ("dragged.J.w", quadratic(10.0, 0.2, 2.0, t)),
            ("extended.J.w", quadratic(10.0, 0.4, 2.0, t)),
            ("modified.J.w", quadratic(10.0, 0.3, 2.0, t)),
        ];
        for (name, want) in cases {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < 1e-4 * want,
                "{name} at t = {t}: {got}, closed form {want}"
            );
        }
    }
}

#[test]
fn arrays_inside_homotopy_smooth_and_no_event_are_taken_element_by_element() {
    let r = simulate("tests/components/arrays_in_wrappers.hmc", &[], &[]);
    for t in [0.5_f64, 1.0] {
        let (x1, x2) = ((-t).exp(), (-2.0 * t).exp());
        for (name, want) in [
            ("x[1]", x1),
            ("x[2]", x2),
            ("y", 14.0 * x1),
            ("s", 6.0 * x2),
        ] {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < 1e-4 * want,
                "{name} at t = {t}: {got}, closed form {want}"
            );
        }
    }
}

#[test]
fn more_blocks_follow_their_closed_forms() {
    let r = simulate("tests/components/more_blocks.hmc", &[], &[]);
    let pi = std::f64::consts::PI;
    let on = |t: f64, t0: f64, v: f64| if t < t0 { 0.0 } else { v };
    for t in [0.05_f64, 0.35, 0.65, 0.95, 1.3] {
        let ramp = 0.5 + t;
        let clock = 5.0 + on(t, 0.2, t - 0.2);
        let saw = if !(0.2..1.2).contains(&t) {
            0.0
        } else {
            2.0 * ((t - 0.2) % 0.5) / 0.5
        };
        let wave = 3.0 * (2.0 * pi * 0.25 * t).sin();
        let slew = (2.0 * (t - 0.1)).clamp(0.0, 1.0);
        let wd = 2.0 * pi * on(t, 0.1, t - 0.1);
        let cases = [
            (
                "cosine.y",
                1.0 + on(t, 0.1, 2.0 * (pi * (t - 0.1) + 0.3).cos()),
            ),
            ("clock.y", clock),
            ("saw.y", saw),
            ("sin1.y", ramp.sin()),
            ("cos1.y", ramp.cos()),
            ("tan1.y", ramp.tan()),
            ("atan1.y", ramp.atan()),
            ("atan21.y", ramp.atan2(-1.0)),
            ("exp1.y", ramp.exp()),
            ("log1.y", ramp.ln()),
            ("log101.y", ramp.log10()),
            ("msum.y", ramp + 2.0 * clock - 3.0),
            ("mprod.y", -ramp * clock),
            ("toReal.y", if t < 0.5 { 1.0 } else { 4.0 }),
            ("toInt.y", wave.round()),
            ("slew.y", slew),
            ("slewStrict.y", slew),
            ("vlim.y", ramp.clamp(0.8, 1.5)),
            ("damp.y", 1.0 - (-wd).exp() * (1.0 + wd)),
        ];
        for (name, want) in cases {
            let got = r.at(name, t);
            // the slew rate limiter is within Rising*Td = 0.002 of its input near the top
            let tol = if name.starts_with("slew") { 3e-3 } else { 1e-4 };
            assert!(
                (got - want).abs() <= tol * (1.0 + want.abs()),
                "{name} at t = {t}: {got}, closed form {want}"
            );
        }
    }
}

#[test]
fn kinematic_ptp_moves_follow_their_closed_forms() {
    let r = simulate("tests/components/kinematic_ptp.hmc", &[], &[]);
    // a trapezoidal speed profile from 0: accelerate at a to ta, cruise to tv, brake to te
    let trapezoid = |t: f64, a: f64, ta: f64, tv: f64, te: f64| -> (f64, f64) {
        if t <= 0.0 {
            (0.0, 0.0)
        } else if t < ta {
            (a * t, a * t * t / 2.0)
        } else if t < tv {
            (a * ta, a * ta * ta / 2.0 + a * ta * (t - ta))
        } else {
            let u = (t.min(te)) - tv;
            let v_top = a * ta;
            (
                v_top - a * u,
                a * ta * ta / 2.0 + v_top * (tv - ta) + v_top * u - a * u * u / 2.0,
            )
        }
    };
    let half_pi = std::f64::consts::FRAC_PI_2;
    for t in [0.3_f64, 1.0, 1.8, 2.5, 3.5, 4.0] {
        let one = trapezoid(t - 0.5, 1.0, 1.0, half_pi, half_pi + 1.0);
        // the second axis (2 rad) sets the pace: path rates 1/2, both arrive at 3 s
        let a2 = trapezoid(t, 1.0, 1.0, 2.0, 3.0);
        let a1 = (a2.0 / 2.0, a2.1 / 2.0);
        // 0.25 with rate limits 1: no cruise, accelerate 0.5 s at 1, brake 0.5 s
        let short = trapezoid(t, 1.0, 0.5, 0.5, 1.0);
        for (name, want) in [
            ("v1", one.0),
            ("q1", one.1),
            ("v2[1]", a1.0),
            ("q2[1]", a1.1),
            ("v2[2]", a2.0),
            ("q2[2]", a2.1),
            ("vs", short.0),
            ("qs", short.1),
        ] {
            let got = r.at(name, t);
            assert!(
                (got - want).abs() < 1e-6,
                "{name} at t = {t}: {got}, closed form {want}"
            );
        }
    }
}
