//! The stepper an FMU drives runs the same event loop as `simulate` (issue 14): a Zeno point,
//! an event storm, a failing assertion and events that change nothing are handled alike,
//! and stepping on a grid gives `simulate`'s events and values.

mod common;

use common::*;
use hmcc_runtime::simulate::SimOptions;
use hmcc_runtime::stepper::Stepper;

const BALL: &str = "model Ball Real h(start = 1, fixed = true); Real v(start = 0, fixed = true); \
    equation der(h) = v; der(v) = -9.81; \
    when h < 0 then reinit(v, -0.8 * pre(v)); end when; end Ball;";

fn options(m: &hmcc_runtime::simulate::CompiledModel, stop: f64) -> SimOptions {
    let mut o = SimOptions::from_experiment(m.dae());
    o.stop_time = stop;
    o.interval = 0.01;
    o.tolerance = 1e-8;
    o
}

#[test]
fn a_stepped_bouncing_ball_stops_at_its_zeno_point() {
    let m = compile_text("ball.hmc", BALL.to_string(), None);
    let mut s = Stepper::new(&m, &options(&m, 5.0)).unwrap();
    let err = (1..=500)
        .find_map(|k| s.advance(k as f64 * 0.01).err())
        .expect("the stepper stops at the Zeno point");
    assert_eq!(err.code(), "E0407", "{err}");
    assert!(err.message.contains("Zeno point"), "{err}");
    // the ball never went through the floor
    let h = m.dae().var_id("h").unwrap();
    assert!(s.value(h) > -1e-6, "h = {}", s.value(h));
}

#[test]
fn stepping_on_a_grid_gives_the_events_and_values_of_simulate() {
    // x > 0.5 flips at t = 0.5 and 1.5 but changes nothing (k stays); k rising at 0.8 and
    // the reinit of x at 1 are the events
    let text = "model Saw Real x(start = 0, fixed = true); Integer k; \
        equation der(x) = 1; k = if x > 0.5 and x < 0.2 or x > 0.8 then 1 else 0; \
        when time > 1 then reinit(x, 0); end when; end Saw;";
    let m = compile_text("saw.hmc", text.to_string(), None);
    let o = options(&m, 1.6);
    let r = m.simulate(&o).unwrap();
    let mut s = Stepper::new(&m, &o).unwrap();
    for k in 1..=160 {
        s.advance(k as f64 * 0.01).unwrap();
    }
    assert_eq!(r.event_times.len(), 2, "{:?}", r.event_times);
    assert_eq!(s.events(), r.event_times.len() as u64);
    let x = m.dae().var_id("x").unwrap();
    assert!((s.value(x) - 0.6).abs() < 1e-6, "x = {}", s.value(x));
    assert!((s.value(x) - r.series("x").unwrap().last().unwrap()).abs() < 1e-9);
}

#[test]
fn a_stepped_assertion_fails_at_the_instant_it_is_first_violated() {
    let text = "model A Real x(start = 0, fixed = true); \
        equation der(x) = 1; assert(x < 0.3333, \"x too large\"); end A;";
    let m = compile_text("assert.hmc", text.to_string(), None);
    let mut s = Stepper::new(&m, &options(&m, 1.0)).unwrap();
    let err = s.advance(1.0).unwrap_err();
    assert_eq!(err.code(), "E0408", "{err}");
    let t = err.time.unwrap();
    assert!((t - 0.3333).abs() < 1e-9, "failed at {t}");
}
