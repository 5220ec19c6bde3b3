//! Shift-quality metrics against analytic signals: a Gaussian speed dip (δ), a Gaussian torque
//! peak (γ), a slow sine plus a fast ripple above the filter cut-off (J), a first-order approach
//! to a new speed (switching time), a torque step at an event (time-weighted mean), units and
//! the annotation record.

use hmcc_compiler::flat::AnnotationValue;
use hmcc_runtime::metrics::{shift_quality, SettleRule, ShiftQualitySpec, SpeedSignal, SpeedUnit};
use hmcc_runtime::result::{Column, ColumnKind, SimResult};
use indexmap::IndexMap;
use std::f64::consts::PI;

const TS: f64 = 5.0;
const DT: f64 = 1e-3;
const T_END: f64 = 10.0;

/// Samples `speed(t)` and `torque(t)` on a 1 ms grid over [0, 10] s.
fn result(
    speed: impl Fn(f64) -> f64,
    torque: impl Fn(f64) -> f64,
    unit: Option<&str>,
) -> SimResult {
    let n = (T_END / DT).round() as usize;
    let time: Vec<f64> = (0..=n).map(|k| k as f64 * DT).collect();
    let data = time.iter().map(|&t| vec![speed(t), torque(t)]).collect();
    SimResult {
        model: "Signals".to_string(),
        columns: vec![
            Column {
                name: "out.w".to_string(),
                unit: unit.map(str::to_string),
                description: None,
                kind: ColumnKind::Variable,
                repeats: None,
            },
            Column {
                name: "out.tau".to_string(),
                unit: Some("N.m".to_string()),
                description: None,
                kind: ColumnKind::Variable,
                repeats: None,
            },
        ],
        time,
        data,
        ..SimResult::default()
    }
}

fn spec() -> ShiftQualitySpec {
    ShiftQualitySpec::new("out.w", "out.tau", TS, 0.8, 20.0)
}

/// A speed held at `target - delta` until TS, then approaching `target` with time constant
/// `tau`.
fn first_order(target: f64, delta: f64, tau: f64) -> impl Fn(f64) -> f64 {
    move |t| {
        if t < TS {
            target - delta
        } else {
            target - delta * (-(t - TS) / tau).exp()
        }
    }
}

fn gauss(t: f64, centre: f64, width: f64) -> f64 {
    (-((t - centre) / width).powi(2)).exp()
}

#[test]
fn gaussian_dip_gives_its_depth_as_velocity_drop() {
    let (w0, a) = (100.0, 0.15);
    let r = result(
        |t| w0 * (1.0 - a * gauss(t, TS + 1.0, 0.2)),
        |_| 100.0,
        None,
    );
    let q = shift_quality(&r, &spec()).unwrap();
    assert!(
        (q.velocity_drop - a).abs() < 1e-3,
        "δ = {}",
        q.velocity_drop
    );
    assert!((q.mean_speed_before - w0).abs() < 1e-9);
    assert!((q.min_speed_after - w0 * (1.0 - a)).abs() < 1e-6);
}

#[test]
fn gaussian_torque_peak_gives_gamma() {
    let (t0, g) = (100.0, 2.5);
    let torque = |t: f64| t0 * (1.0 + (g - 1.0) * gauss(t, TS + 0.7, 0.1));
    let r = result(|_| 50.0, torque, None);
    let q = shift_quality(&r, &spec()).unwrap();
    assert!(
        (q.dynamic_load_coefficient - g).abs() < 1e-6,
        "γ = {}",
        q.dynamic_load_coefficient
    );
    assert!((q.reference_torque - t0).abs() < 1e-9);
    // With a nominal torque given, γ is relative to it.
    let mut s = spec();
    s.nominal_torque = Some(125.0);
    let q = shift_quality(&r, &s).unwrap();
    assert!((q.dynamic_load_coefficient - t0 * g / 125.0).abs() < 1e-6);
}

#[test]
fn slow_sine_gives_its_jerk_and_fast_ripple_is_filtered() {
    let (w0, amp, f) = (100.0, 10.0, 0.5);
    let analytic = 0.8 / 20.0 * amp * (2.0 * PI * f).powi(2);
    let r = result(|t| w0 + amp * (2.0 * PI * f * t).sin(), |_| 100.0, None);
    let q = shift_quality(&r, &spec()).unwrap();
    let rel = (q.impact_strength - analytic).abs() / analytic;
    assert!(rel < 1e-3, "J = {} vs {analytic}", q.impact_strength);

    // A 200 Hz ripple whose unfiltered second derivative is 16 times the sine's: after the
    // 25 Hz zero-phase filter (gain (1 + (200/25)^4)^-1 ≈ 2.4e-4) it changes J by < 1 %.
    let ripple = 0.001;
    let ripple_jerk = ripple * (2.0 * PI * 200.0).powi(2);
    assert!(ripple_jerk > 15.0 * amp * (2.0 * PI * f).powi(2));
    let r = result(
        |t| w0 + amp * (2.0 * PI * f * t).sin() + ripple * (2.0 * PI * 200.0 * t).sin(),
        |_| 100.0,
        None,
    );
    let q = shift_quality(&r, &spec()).unwrap();
    let rel = (q.impact_strength - analytic).abs() / analytic;
    assert!(rel < 1e-2, "J = {} vs {analytic}", q.impact_strength);

    // The same speed in rpm, declared by the column unit or by speedUnit, gives the same J.
    let to_rpm = 30.0 / PI;
    let rpm = |t: f64| to_rpm * (w0 + amp * (2.0 * PI * f * t).sin());
    let by_unit = shift_quality(&result(rpm, |_| 100.0, Some("rpm")), &spec()).unwrap();
    let mut s = spec();
    s.speed_unit = Some(SpeedUnit::Rpm);
    let by_spec = shift_quality(&result(rpm, |_| 100.0, None), &s).unwrap();
    let base = shift_quality(&result(|t| rpm(t) / to_rpm, |_| 100.0, None), &spec()).unwrap();
    for q in [by_unit, by_spec] {
        assert!((q.impact_strength - base.impact_strength).abs() < 1e-9 * base.impact_strength);
        assert!((q.velocity_drop - base.velocity_drop).abs() < 1e-12);
    }
}

#[test]
fn first_order_approach_gives_the_analytic_switching_time() {
    let (target, delta, tau) = (100.0, 20.0, 0.3);
    let speed = first_order(target, delta, tau);
    let r = result(speed, |_| 100.0, None);
    let q = shift_quality(&r, &spec()).unwrap();
    let analytic = tau * (delta / ((1.0 - 0.99) * target)).ln();
    assert!(
        (q.switching_time - analytic).abs() < 1e-4,
        "switching time {} vs {analytic}",
        q.switching_time
    );
    // Mean over the last second [9, 10] of the exponential approach.
    let final_mean =
        target - delta * tau * ((-(9.0 - TS) / tau).exp() - (-(T_END - TS) / tau).exp());
    assert!(
        (q.final_speed - final_mean).abs() < 1e-9,
        "{}",
        q.final_speed
    );
    assert!(q.velocity_drop.abs() < 1e-12);
    // A looser settle fraction gives the correspondingly shorter analytic time.
    let mut s = spec();
    s.settle_fraction = 0.95;
    let q = shift_quality(&r, &s).unwrap();
    let analytic = tau * (delta / (0.05 * target)).ln();
    assert!((q.switching_time - analytic).abs() < 1e-4);
}

#[test]
fn event_rows_weight_the_pre_switch_mean_by_time() {
    // Torque steps from 80 to 120 at an event at t = 4.5 (two rows with equal time). The
    // time-weighted mean over [3, 5] is (80·1.5 + 120·0.5)/2 = 90; a plain row average would
    // count the duplicated instant and the grid, not the time.
    let mut r = result(|_| 50.0, |t| if t < 4.5 { 80.0 } else { 120.0 }, None);
    let k = r
        .time
        .iter()
        .position(|&t| (t - 4.5).abs() < 1e-12)
        .unwrap();
    r.time.insert(k, r.time[k]);
    r.data.insert(k, vec![50.0, 80.0]);
    r.event_times.push(4.5);
    let q = shift_quality(&r, &spec()).unwrap();
    assert!(
        (q.reference_torque - 90.0).abs() < 1e-9,
        "T̄ = {}",
        q.reference_torque
    );
    assert!((q.dynamic_load_coefficient - 120.0 / 90.0).abs() < 1e-9);
}

#[test]
fn errors_instead_of_panics() {
    let r = result(|_| 50.0, |_| 100.0, None);
    let mut s = spec();
    s.speed = "nope".to_string();
    assert!(shift_quality(&r, &s).unwrap_err().contains("nope"));
    let mut s = spec();
    s.switch_time = 20.0;
    assert!(shift_quality(&r, &s).is_err());
    // Never settles: falling through the last second, so the last sample is below 99 % of
    // the last second's mean.
    let ramp = result(
        |t| {
            if t < 9.0 {
                100.0
            } else {
                100.0 - 20.0 * (t - 9.0)
            }
        },
        |_| 100.0,
        None,
    );
    assert!(shift_quality(&ramp, &spec()).is_err());
    let zero = result(|_| 0.0, |_| 100.0, None);
    assert!(shift_quality(&zero, &spec()).is_err());
    assert!(shift_quality(&SimResult::default(), &spec()).is_err());
    let mut bad = r.clone();
    bad.data[10][0] = f64::NAN;
    assert!(shift_quality(&bad, &spec()).is_err());
}

#[test]
fn json_has_exactly_the_four_keys_and_table_lists_them() {
    let r = result(
        |t| 100.0 * (1.0 - 0.1 * gauss(t, 6.0, 0.2)),
        |t| 100.0 + 50.0 * gauss(t, 6.0, 0.1),
        None,
    );
    let q = shift_quality(&r, &spec()).unwrap();
    let v: serde_json::Value = serde_json::from_str(&q.to_json()).unwrap();
    let obj = v.as_object().unwrap();
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "dynamic_load_coefficient",
            "impact_strength",
            "impact_strength_low",
            "switching_time",
            "velocity_drop"
        ]
    );
    assert_eq!(obj["velocity_drop"].as_f64().unwrap(), q.velocity_drop);
    assert_eq!(obj["switching_time"].as_f64().unwrap(), q.switching_time);
    let table = q.table();
    for name in [
        "velocity drop",
        "dynamic load coefficient",
        "impact strength",
        "switching time",
    ] {
        assert!(table.contains(name), "{table}");
    }
    assert!(table.starts_with("| metric | value | unit |\n|---|---|---|\n"));
}

#[test]
fn annotation_record_is_parsed_and_checked() {
    let mut rec: IndexMap<String, AnnotationValue> = IndexMap::new();
    let s = |x: &str| AnnotationValue::String(x.to_string());
    let n = AnnotationValue::Number;
    rec.insert("speed".into(), s("out.w"));
    rec.insert("torque".into(), s("out.tau"));
    rec.insert("switchTime".into(), n(19.5));
    rec.insert("wheelRadius".into(), n(0.8));
    rec.insert("axleRatio".into(), n(18.0));
    let spec = ShiftQualitySpec::from_annotation(&rec).unwrap();
    assert_eq!(
        spec,
        ShiftQualitySpec::new("out.w", "out.tau", 19.5, 0.8, 18.0)
    );
    assert_eq!(spec.pre_window, 2.0);
    assert_eq!(
        (spec.filter_hz, spec.settle_fraction, spec.nominal_torque),
        (25.0, 0.99, None)
    );

    rec.insert("nominalTorque".into(), n(100.0));
    rec.insert("preWindow".into(), n(1.5));
    rec.insert("filterHz".into(), n(30.0));
    rec.insert("settleFraction".into(), n(0.98));
    rec.insert("speedUnit".into(), s("rpm"));
    let spec = ShiftQualitySpec::from_annotation(&rec).unwrap();
    assert_eq!(spec.nominal_torque, Some(100.0));
    assert_eq!(
        (spec.pre_window, spec.filter_hz, spec.settle_fraction),
        (1.5, 30.0, 0.98)
    );
    assert_eq!(spec.speed_unit, Some(SpeedUnit::Rpm));

    let with = |k: &str, v: AnnotationValue| {
        let mut r = rec.clone();
        r.insert(k.into(), v);
        ShiftQualitySpec::from_annotation(&r)
    };
    assert!(with("speedUnit", s("deg/s")).is_err());
    assert!(with("settleFraction", n(1.5)).is_err());
    assert!(with("wheelRadius", n(-1.0)).is_err());
    // a string names a column (checked when the metrics are computed); a Boolean is wrong
    assert!(with("switchTime", s("tSwitch")).is_ok());
    assert!(with("switchTime", AnnotationValue::Bool(true)).is_err());
    // the settle rule, the speed signal and the second jerk cut-off
    let spec = with("settleRule", s("stay")).unwrap();
    assert_eq!(spec.settle_rule, SettleRule::Stay);
    assert!(with("settleRule", s("last")).is_err());
    assert!(
        with("speedSignal", s("body")).is_err(),
        "body needs bodySpeed"
    );
    let mut body = rec.clone();
    body.insert("bodySpeed".into(), s("veh.w"));
    body.insert("speedSignal".into(), s("body"));
    body.insert("lowFilterHz".into(), n(4.0));
    body.insert("wheelRadius".into(), s("r_q"));
    let spec = ShiftQualitySpec::from_annotation(&body).unwrap();
    assert_eq!(
        (
            spec.signal,
            spec.low_filter_hz,
            spec.wheel_radius_from.as_deref()
        ),
        (SpeedSignal::Body, 4.0, Some("r_q"))
    );
    assert_eq!(spec.speed_column(), Ok("veh.w"));
    assert!(with("lowFilterHz", n(0.0)).is_err());
    assert!(with("switchtime", n(20.0))
        .unwrap_err()
        .contains("switchtime"));
    let mut missing = rec.clone();
    missing.shift_remove("torque");
    assert!(ShiftQualitySpec::from_annotation(&missing)
        .unwrap_err()
        .contains("torque"));
}

#[test]
fn switch_time_can_come_from_a_parameter_column() {
    // the dip sits 1 s after a switch at 3 s, given by the parameter column `tSwitch`
    let (w0, a, ts) = (100.0, 0.15, 3.0);
    let mut r = result(
        |t| w0 * (1.0 - a * gauss(t, ts + 1.0, 0.2)),
        |_| 100.0,
        None,
    );
    r.columns.push(Column {
        name: "tSwitch".to_string(),
        unit: Some("s".to_string()),
        description: None,
        kind: ColumnKind::Parameter,
        repeats: None,
    });
    for row in &mut r.data {
        row.push(ts);
    }
    let mut rec = IndexMap::new();
    rec.insert("speed".to_string(), AnnotationValue::String("out.w".into()));
    rec.insert(
        "torque".to_string(),
        AnnotationValue::String("out.tau".into()),
    );
    rec.insert(
        "switchTime".to_string(),
        AnnotationValue::String("tSwitch".into()),
    );
    rec.insert("wheelRadius".to_string(), AnnotationValue::Number(0.8));
    rec.insert("axleRatio".to_string(), AnnotationValue::Number(20.0));
    let spec = ShiftQualitySpec::from_annotation(&rec).unwrap();
    let q = shift_quality(&r, &spec).unwrap();
    assert!(
        (q.velocity_drop - a).abs() < 1e-3,
        "δ = {}",
        q.velocity_drop
    );
    // a name that is not a column is an error, not a panic
    rec.insert(
        "switchTime".to_string(),
        AnnotationValue::String("nope".into()),
    );
    let spec = ShiftQualitySpec::from_annotation(&rec).unwrap();
    assert!(shift_quality(&r, &spec).is_err());
}

#[test]
fn jerk_series_is_the_scaled_second_derivative_of_the_speed() {
    // ω = A sin(2π f t), well below the filter: jerk = (r/i)·(−A (2πf)² sin(2π f t))
    let (amp, f) = (2.0, 0.5);
    let r = result(|t| amp * (2.0 * PI * f * t).sin(), |_| 100.0, None);
    let s = spec();
    let j = hmcc_runtime::metrics::jerk_series(&r, &s).unwrap();
    let k = s.wheel_radius / s.axle_ratio;
    for (i, &t) in r.time.iter().enumerate() {
        if t > 1.0 && t < T_END - 1.0 {
            let exact = -k * amp * (2.0 * PI * f).powi(2) * (2.0 * PI * f * t).sin();
            assert!(
                (j[i] - exact).abs() < 1e-3 * k * amp * (2.0 * PI * f).powi(2),
                "t = {t}: {} vs {exact}",
                j[i]
            );
        }
    }
}

#[test]
fn settle_rules_first_and_stay_differ_on_a_second_dip() {
    // Two Gaussian dips below 99 % of the final speed: the first (10 %) ends the switch by the
    // paper's wording ("first reaches 99 %"), the second (5 %) by the "stays" rule. With
    // a·exp(-((t - c)/w)^2) = 0.01 the speed crosses 99 % at t = c + w·sqrt(ln(a/0.01)).
    let (w0, w) = (100.0, 0.1);
    let (c1, a1, c2, a2) = (TS + 0.5, 0.10, TS + 3.0, 0.05);
    let r = result(
        |t| w0 * (1.0 - a1 * gauss(t, c1, w) - a2 * gauss(t, c2, w)),
        |_| 100.0,
        None,
    );
    let mut s = spec();
    assert_eq!(s.settle_rule, SettleRule::First);
    let first = shift_quality(&r, &s).unwrap().switching_time;
    let want_first = c1 + w * (a1 / 0.01f64).ln().sqrt() - TS;
    assert!((first - want_first).abs() < 2e-4, "{first} vs {want_first}");
    s.settle_rule = SettleRule::Stay;
    let stay = shift_quality(&r, &s).unwrap().switching_time;
    let want_stay = c2 + w * (a2 / 0.01f64).ln().sqrt() - TS;
    assert!((stay - want_stay).abs() < 2e-4, "{stay} vs {want_stay}");
}

#[test]
fn body_signal_and_low_filter_read_their_own_inputs() {
    // Shaft: a slow sine plus a 10 Hz mode; body: the slow sine only. J of a sine
    // A sin(2π f t) is (r_q/i_r)·A(2πf)²·(filter gain); the 5 Hz filter removes most of the
    // 10 Hz mode (gain 1/(1 + 2^4)), the body signal has none of it.
    let (w0, a, f, b, fm) = (100.0, 0.5, 0.5, 0.02, 10.0);
    let slow = move |t: f64| w0 + a * (2.0 * PI * f * t).sin();
    let mut r = result(
        move |t| slow(t) + b * (2.0 * PI * fm * t).sin(),
        |_| 100.0,
        None,
    );
    r.columns.push(Column {
        name: "body.w".to_string(),
        unit: None,
        description: None,
        kind: ColumnKind::Variable,
        repeats: None,
    });
    for (row, &t) in r.data.iter_mut().zip(&r.time) {
        row.push(slow(t));
    }
    let k = 0.8 / 20.0;
    let j_slow = k * a * (2.0 * PI * f).powi(2);
    let j_mode = |fc: f64| k * b * (2.0 * PI * fm).powi(2) / (1.0 + (fm / fc).powi(4));
    let mut s = spec();
    s.body_speed = Some("body.w".to_string());
    let q = shift_quality(&r, &s).unwrap();
    // at 25 Hz the mode passes almost whole and dominates; at 5 Hz it is cut to 1/17
    assert!(
        q.impact_strength > 0.9 * j_mode(25.0),
        "{}",
        q.impact_strength
    );
    assert!(
        q.impact_strength_low < j_slow + 1.01 * j_mode(5.0),
        "{}",
        q.impact_strength_low
    );
    assert!(q.impact_strength_low > j_slow, "{}", q.impact_strength_low);
    s.signal = SpeedSignal::Body;
    let body = shift_quality(&r, &s).unwrap();
    assert!(
        (body.impact_strength - j_slow).abs() < 1e-3 * j_slow,
        "{}",
        body.impact_strength
    );
    // a body signal without a bodySpeed column is refused
    s.body_speed = None;
    assert!(shift_quality(&r, &s).is_err());
}

#[test]
fn time_origin_counts_the_switching_time_from_an_earlier_common_instant() {
    // first-order approach after the switch at TS; the origin 0.5 s earlier adds 0.5 s, an
    // origin after TS is ignored (the earlier of the two counts), the other metrics stay
    let (target, delta, tau) = (100.0, 20.0, 0.3);
    let speed = first_order(target, delta, tau);
    let mut r = result(speed, |_| 100.0, None);
    let analytic = tau * (delta / ((1.0 - 0.99) * target)).ln();
    let plain = shift_quality(&r, &spec()).unwrap();
    let mut s = spec();
    s.time_origin = Some(TS - 0.5);
    let q = shift_quality(&r, &s).unwrap();
    assert!(
        (q.switching_time - (analytic + 0.5)).abs() < 1e-4,
        "switching time {} vs {}",
        q.switching_time,
        analytic + 0.5
    );
    assert_eq!(q.time_origin, TS - 0.5);
    assert!(q.table().contains("from t = 4.5 s"), "{}", q.table());
    assert_eq!(q.velocity_drop, plain.velocity_drop);
    assert_eq!(q.impact_strength, plain.impact_strength);
    s.time_origin = Some(TS + 1.0);
    let late = shift_quality(&r, &s).unwrap();
    assert_eq!(late.switching_time, plain.switching_time);
    // from the annotation, as a number or as a parameter column
    r.columns.push(Column {
        name: "tOrigin".to_string(),
        unit: Some("s".to_string()),
        description: None,
        kind: ColumnKind::Parameter,
        repeats: None,
    });
    for row in &mut r.data {
        row.push(TS - 0.25);
    }
    let mut rec = IndexMap::new();
    rec.insert("speed".to_string(), AnnotationValue::String("out.w".into()));
    rec.insert(
        "torque".to_string(),
        AnnotationValue::String("out.tau".into()),
    );
    rec.insert("switchTime".to_string(), AnnotationValue::Number(TS));
    rec.insert("wheelRadius".to_string(), AnnotationValue::Number(0.8));
    rec.insert("axleRatio".to_string(), AnnotationValue::Number(20.0));
    rec.insert(
        "timeOrigin".to_string(),
        AnnotationValue::String("tOrigin".into()),
    );
    let spec_col = ShiftQualitySpec::from_annotation(&rec).unwrap();
    let q = shift_quality(&r, &spec_col).unwrap();
    assert!((q.switching_time - (analytic + 0.25)).abs() < 1e-4);
    rec.insert("timeOrigin".to_string(), AnnotationValue::Number(TS - 1.0));
    let q = shift_quality(&r, &ShiftQualitySpec::from_annotation(&rec).unwrap()).unwrap();
    assert!((q.switching_time - (analytic + 1.0)).abs() < 1e-4);
    rec.insert("timeOrigin".to_string(), AnnotationValue::Bool(true));
    assert!(ShiftQualitySpec::from_annotation(&rec)
        .unwrap_err()
        .contains("timeOrigin"));
}
