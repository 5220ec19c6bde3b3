//! Events through the whole pipeline, from `.hmc` text: discontinuous built-ins against closed
//! forms, `when`/`elsewhen`, `edge`, `change`, `terminate`, failing assertions, too many events
//! and an event iteration that cannot settle (issue 14).

mod common;

use common::*;
use hmcc_runtime::error::SimErrorKind;
use hmcc_runtime::result::SimResult;
use hmcc_runtime::simulate::SimOptions;

fn simulate(
    text: &str,
    stop: f64,
    interval: f64,
) -> Result<SimResult, hmcc_runtime::error::SimError> {
    let m = compile_text("events.hmc", text.to_string(), None);
    let mut o = SimOptions::from_experiment(m.dae());
    o.stop_time = stop;
    o.interval = interval;
    o.tolerance = 1e-8;
    m.simulate(&o)
}

fn ok(text: &str, stop: f64, interval: f64) -> SimResult {
    simulate(text, stop, interval).unwrap_or_else(|e| panic!("{e}"))
}

fn last(r: &SimResult, name: &str) -> f64 {
    *r.series(name).expect("column").last().expect("rows")
}

fn has_event(r: &SimResult, t: f64) -> bool {
    r.event_times.iter().any(|&e| (e - t).abs() < 1e-7)
}

#[test]
fn floor_of_time_is_a_staircase_with_events_at_its_steps() {
    // der(x) = floor(4t): x(t) = (n(n-1)/2)/4 + n (t - n/4), n = floor(4t)
    let r = ok(
        "model F Real x(start = 0, fixed = true); Real k; \
         equation k = floor(time * 4); der(x) = k; end F;",
        1.1,
        0.01,
    );
    for t in [0.25, 0.5, 0.75, 1.0] {
        assert!(has_event(&r, t), "no event at {t}: {:?}", r.event_times);
    }
    let exact = |t: f64| {
        let n = (4.0 * t).floor();
        n * (n - 1.0) / 8.0 + n * (t - n / 4.0)
    };
    for t in [0.1, 0.3, 0.62, 0.99, 1.1] {
        let x = at(&r, "x", t);
        assert!(
            (x - exact(t)).abs() < 1e-7,
            "x({t}) = {x}, exact {}",
            exact(t)
        );
    }
    // k is piecewise constant on the grid: never a value between the steps
    assert!(r.series("k").unwrap().iter().all(|k| k.fract() == 0.0));
}

#[test]
fn a_mod_sawtooth_integrates_to_its_closed_form() {
    // der(z) = mod(t, 0.3): each full tooth adds 0.3²/2, the rest r²/2
    let r = ok(
        "model S Real z(start = 0, fixed = true); Real y; \
         equation y = mod(time, 0.3); der(z) = y; end S;",
        1.0,
        0.01,
    );
    for t in [0.3, 0.6, 0.9] {
        assert!(has_event(&r, t), "no event at {t}: {:?}", r.event_times);
    }
    let exact = |t: f64| {
        let n = (t / 0.3 + 1e-12).floor();
        let rest = t - 0.3 * n;
        n * 0.045 + rest * rest / 2.0
    };
    for t in [0.2, 0.45, 0.8, 1.0] {
        let z = at(&r, "z", t);
        assert!(
            (z - exact(t)).abs() < 1e-7,
            "z({t}) = {z}, exact {}",
            exact(t)
        );
    }
    // the sawtooth itself never leaves [0, 0.3)
    assert!(r
        .series("y")
        .unwrap()
        .iter()
        .all(|&y| (-1e-9..0.3 + 1e-9).contains(&y)));
}

#[test]
fn sign_and_ceil_of_a_state_switch_at_their_crossings() {
    // s = t - 0.6 (a state); der(q) = sign(s) → q(0.6) = -0.6, q(1) = -0.2;
    // der(p) = ceil(2 s): -1 on (0, 0.1), 0 on (0.1, 0.6], 1 after → p(1) = -0.1 + 0.4
    let r = ok(
        "model G Real s(start = -0.6, fixed = true); Real q(start = 0, fixed = true); \
         Real p(start = 0, fixed = true); \
         equation der(s) = 1; der(q) = sign(s); der(p) = ceil(2 * s); end G;",
        1.0,
        0.01,
    );
    assert!(
        has_event(&r, 0.1) && has_event(&r, 0.6),
        "{:?}",
        r.event_times
    );
    assert!((at(&r, "q", 0.6) + 0.6).abs() < 1e-7);
    assert!((last(&r, "q") + 0.2).abs() < 1e-7, "{}", last(&r, "q"));
    assert!((last(&r, "p") - 0.3).abs() < 1e-7, "{}", last(&r, "p"));
}

#[test]
fn no_event_keeps_a_built_in_continuous_in_time() {
    let r = ok(
        "model N Real x(start = 0, fixed = true); \
         equation der(x) = noEvent(floor(time * 4)); end N;",
        1.0,
        0.01,
    );
    assert!(r.event_times.is_empty(), "{:?}", r.event_times);
}

#[test]
fn when_elsewhen_edge_and_change_fire_at_their_instants() {
    let r = ok(
        "model W Real x(start = 0, fixed = true); Integer k(start = 0, fixed = true); \
         Boolean b; Integer rises(start = 0, fixed = true); Integer changes(start = 0, fixed = true); \
         equation der(x) = 1; b = x > 0.25 and x < 0.75; \
         when x > 0.4 then k = 1; elsewhen x > 0.2 then k = 2; elsewhen x > 0.6 then k = 3; end when; \
         when edge(b) then rises = pre(rises) + 1; end when; \
         when change(b) then changes = pre(changes) + 1; end when; end W;",
        1.0,
        0.01,
    );
    // a branch fires when its own condition rises and no earlier branch's does (Modelica:
    // `if edge(c1) then … elseif edge(c2) then …`): x > 0.2 at 0.2, x > 0.4 at 0.4, and x > 0.6
    // at 0.6 although x > 0.4 is still true
    assert_eq!(at(&r, "k", 0.1), 0.0);
    assert_eq!(at(&r, "k", 0.3), 2.0);
    assert_eq!(at(&r, "k", 0.5), 1.0);
    assert_eq!(last(&r, "k"), 3.0);
    // b is true on (0.25, 0.75): one rising edge, two changes
    assert_eq!(at(&r, "rises", 0.2), 0.0);
    assert_eq!(last(&r, "rises"), 1.0);
    assert_eq!(at(&r, "changes", 0.5), 1.0);
    assert_eq!(last(&r, "changes"), 2.0);
}

#[test]
fn terminate_ends_the_run_at_its_event() {
    let r = ok(
        "model T Real x(start = 0, fixed = true); \
         equation der(x) = 2; when x > 0.7 then terminate(\"x passed 0.7\"); end when; end T;",
        1.0,
        0.01,
    );
    let t_end = *r.time.last().unwrap();
    assert!((t_end - 0.35).abs() < 1e-7, "the run ends at {t_end}");
    assert!((last(&r, "x") - 0.7).abs() < 1e-6);
    let (t, message) = r
        .terminated
        .clone()
        .expect("the result says it was terminated");
    assert_eq!(t, t_end);
    assert_eq!(message, "x passed 0.7");
    let full = ok(
        "model F Real x(start = 0, fixed = true); equation der(x) = 2; end F;",
        1.0,
        0.01,
    );
    assert_eq!(full.terminated, None);
}

#[test]
fn a_failing_assert_is_e0408_with_its_message_and_location() {
    let e = simulate(
        "model A Real x(start = 0, fixed = true); \
         equation der(x) = 1; assert(x < 0.5, \"x must stay below 0.5\"); end A;",
        1.0,
        0.01,
    )
    .unwrap_err();
    assert_eq!(e.kind, SimErrorKind::Assertion);
    assert_eq!(e.code(), "E0408");
    assert!(e.message.contains("x must stay below 0.5"), "{e}");
    // the instant of the violation, not the end of the step that found it
    let t = e.time.unwrap();
    assert!((t - 0.5).abs() < 1e-6, "{t}");
    assert!(
        !e.equations.is_empty() && e.equations[0].loc.span.start > 0,
        "{e:?}"
    );
}

#[test]
fn too_many_events_is_e0409() {
    let m = compile_text(
        "events.hmc",
        "model M Real x(start = 0, fixed = true); discrete Real n(start = 0, fixed = true); \
         equation der(x) = 1; when sample(0, 0.01) then n = pre(n) + 1; end when; end M;"
            .to_string(),
        None,
    );
    let mut o = SimOptions::from_experiment(m.dae());
    o.max_events = 20;
    let e = m.simulate(&o).unwrap_err();
    assert_eq!(e.code(), "E0409", "{e}");
    assert!(e.message.contains("more than 20 events"), "{e}");
    // with room for them all, the counter counts every sample instant after the start,
    // 0.01 … 1.00 (the one at the start time falls in the initialization, where a `when` is
    // not active; the one at the stop time is handled before the run ends)
    o.max_events = 1000;
    let r = m.simulate(&o).unwrap();
    assert_eq!(last(&r, "n"), 100.0);
}

#[test]
fn an_event_iteration_without_a_fixed_point_is_e0406_naming_the_variable() {
    // once x > 0.5, k = 1 - pre(k) flips at every pass of the event iteration
    let e = simulate(
        "model E Real x(start = 0, fixed = true); Integer k(start = 0, fixed = true); \
         equation der(x) = 1; k = if x > 0.5 then 1 - pre(k) else 0; end E;",
        1.0,
        0.01,
    )
    .unwrap_err();
    assert_eq!(e.code(), "E0406", "{e}");
    assert!(e.message.contains("k"), "{e}");
    assert!((e.time.unwrap() - 0.5).abs() < 1e-6, "{e}");
}

#[test]
fn a_relation_that_changes_nothing_is_no_event_and_writes_no_rows() {
    // x > 0.5 flips at t = 0.5, but k stays 0 (x < 0.2 is false by then); x > 0.8 flips k
    let r = ok(
        "model Q Real x(start = 0, fixed = true); Integer k; \
         equation der(x) = 1; k = if x > 0.5 and x < 0.2 or x > 0.8 then 1 else 0; end Q;",
        1.0,
        0.1,
    );
    assert_eq!(r.event_times.len(), 1, "{:?}", r.event_times);
    assert!((r.event_times[0] - 0.8).abs() < 1e-7);
    assert_eq!(r.stats.events, 1);
    // one row per grid point, the one at 0.8 replaced by the two rows of the event
    assert_eq!(r.time.len(), 12, "{:?}", r.time);
}

#[test]
fn discrete_values_that_never_settle_at_the_start_are_e0403() {
    let e = simulate(
        "model I Real x(start = 0, fixed = true); Integer k(start = 0, fixed = true); \
         equation der(x) = 1; k = 1 - pre(k); end I;",
        1.0,
        0.1,
    )
    .unwrap_err();
    assert_eq!(e.code(), "E0403", "{e}");
    assert!(
        e.message.contains("did not settle") && e.message.contains('k'),
        "{e}"
    );
}

#[test]
fn a_bouncing_ball_stops_at_its_zeno_point_instead_of_falling_through_the_floor() {
    // h(0) = 1, e = 0.8: the bounces accumulate at t1 + 2·e·v1/(g·(1 − e)), t1 = √(2/g), v1 = g·t1
    let (g, e_r) = (9.81f64, 0.8);
    let t1 = (2.0 / g).sqrt();
    let t_zeno = t1 + 2.0 * e_r * g * t1 / (g * (1.0 - e_r));
    let err = simulate(
        "model Ball Real h(start = 1, fixed = true); Real v(start = 0, fixed = true); \
         equation der(h) = v; der(v) = -9.81; \
         when h < 0 then reinit(v, -0.8 * pre(v)); end when; end Ball;",
        5.0,
        0.01,
    )
    .unwrap_err();
    assert_eq!(err.code(), "E0407", "{err}");
    assert!(
        err.message.contains("Zeno point") && err.message.contains("`v`"),
        "{err}"
    );
    let at = err.message.split("accumulate at t ≈ ").nth(1).unwrap();
    let t: f64 = at.split(';').next().unwrap().parse().unwrap();
    assert!((t - t_zeno).abs() < 1e-4, "{t} vs {t_zeno}");
    assert!(err.time.unwrap() < t_zeno);
}
