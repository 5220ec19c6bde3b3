//! A brake locking at the end of a swing, where the brake's relative speed is `der(phi)` of an
//! angle state while the speed itself is another state (issue 14: it chattered with E0407 at
//! tolerances 1e-4, 1e-6 and 1e-7 and failed with E0406 at 1e-5).
//!
//! `tests/data/brake_spring.hmc`: inertia J = 2 on a spring c = 1 to the housing, started at
//! phi = 0, w = w0 = 8, braked by a sliding torque T = 5 N·m (static limit 5.5 N·m). With
//! ω = sqrt(c/J) the forward swing is phi = −T/c + A₀·cos(ωt + θ), amplitude
//! A₀ = sqrt((T/c)² + (w0/ω)²); it stops at t₁ = atan(w0/(ω·T/c))/ω at phi₁ = A₀ − T/c. The
//! spring torque there (c·phi₁ = 7.37) exceeds the static limit, so the brake slides backward,
//! about phi = +T/c, for half a period π/ω, and stops at phi₂ = 2T/c − phi₁ (2.63), where the
//! spring torque is below the static limit: it locks for good at t₂ = t₁ + π/ω.

mod common;

use common::*;
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::SimOptions;

struct ClosedForm {
    t1: f64,
    t2: f64,
    phi2: f64,
}

fn closed_form() -> ClosedForm {
    let (j, c, t, w0) = (2.0f64, 1.0f64, 5.0f64, 8.0f64);
    let omega = (c / j).sqrt();
    let a0 = ((t / c).powi(2) + (w0 / omega).powi(2)).sqrt();
    let t1 = (w0 / (omega * t / c)).atan() / omega;
    let phi1 = a0 - t / c;
    assert!(c * phi1 > 5.5, "the first stop must break away");
    let phi2 = 2.0 * t / c - phi1;
    assert!((c * phi2).abs() < 5.5, "the second stop must hold");
    ClosedForm {
        t1,
        t2: t1 + std::f64::consts::PI / omega,
        phi2,
    }
}

fn run(tolerance: f64) -> SimResult {
    let m = compile_file("runtime/tests/data/brake_spring.hmc", Some("BrakeSpring"));
    let mut o = SimOptions::from_experiment(m.dae());
    o.tolerance = tolerance;
    o.outputs = Some(vec!["J.phi".into(), "J.w".into(), "brake.mode".into()]);
    m.simulate(&o)
        .unwrap_or_else(|e| panic!("tolerance {tolerance}: {e}"))
}

/// Times at which `brake.mode` takes a new value (from the event rows).
fn mode_changes(r: &SimResult) -> Vec<(f64, f64)> {
    let mode = r.series("brake.mode").expect("mode column");
    (1..r.time.len())
        .filter(|&i| mode[i] != mode[i - 1])
        .map(|i| (r.time[i], mode[i]))
        .collect()
}

#[test]
fn a_brake_locks_without_chattering_at_every_tolerance() {
    let cf = closed_form();
    for tolerance in [1e-4, 1e-5, 1e-6, 1e-7, 1e-8] {
        let r = run(tolerance);
        let changes = mode_changes(&r);
        // forward → stuck and through to backward at t1 (one event), backward → stuck at t2
        let modes: Vec<f64> = changes.iter().map(|c| c.1).collect();
        assert_eq!(
            modes,
            vec![-1.0, 0.0],
            "tolerance {tolerance}: mode changes {changes:?}"
        );
        let slack = 1e-3 + 100.0 * tolerance;
        assert!(
            (changes[0].0 - cf.t1).abs() < slack,
            "tolerance {tolerance}: reversal at {} against {}",
            changes[0].0,
            cf.t1
        );
        assert!(
            (changes[1].0 - cf.t2).abs() < slack,
            "tolerance {tolerance}: lock-up at {} against {}",
            changes[1].0,
            cf.t2
        );
        assert!(
            r.stats.events <= 4,
            "tolerance {tolerance}: {} events",
            r.stats.events
        );
        let phi = *r.series("J.phi").unwrap().last().unwrap();
        let w = *r.series("J.w").unwrap().last().unwrap();
        assert!(
            (phi - cf.phi2).abs() < slack,
            "tolerance {tolerance}: held at {phi} against {}",
            cf.phi2
        );
        assert!(w.abs() < 1e-9, "tolerance {tolerance}: still moving at {w}");
    }
}
