//! Shift-quality metrics of a mode switch (Zhu et al., Appl. Sci. 2024, 14, 4914, Eqs. 10–12,
//! and the switching time of §3.1), computed from a [`SimResult`].
//!
//! Contract: [`shift_quality`] reads the output-shaft speed and torque columns named in a
//! [`ShiftQualitySpec`] and returns a [`ShiftQuality`]. Windows, with `t_s` the switch time and
//! `t_end` the last time of the run:
//! * pre-switch steady window `[t_s − pre_window, t_s]` (clipped to the run): time-weighted
//!   means n̄_o and T̄_o (piecewise-linear integral / window length);
//! * post-switch window `[t_s, t_end]`: n_o,min, T_o,max, max |d²ω/dt²|, settling;
//! * final steady window `[t_end − 1 s, t_end]`: the target speed of the new mode.
//!
//! Metrics: δ = (n̄_o − n_o,min)/n̄_o; γ = T_o,max/T̄_o (T̄_o = `nominal_torque` if given);
//! J = (r_q/i_r)·max|d²ω/dt²| with ω in rad/s after a zero-phase low-pass filter (uniform
//! resampling, 2nd-order Butterworth applied forward then backward, 3-point central second
//! difference), also at a second, lower cut-off (`impact_strength_low`); switching time = the
//! time, minus t_s, at which ω comes back to `settle_fraction`·ω_final after it first fell
//! short ([`SettleRule::First`], the paper's wording) or after which it stays there
//! ([`SettleRule::Stay`]), linearly interpolated between samples, counted from t_s or from an
//! earlier fixed origin (`time_origin`, a study's common window start). The speed metrics read the
//! output-shaft or the vehicle-body speed ([`SpeedSignal`]); the wheel radius and axle ratio
//! may name result columns (parameters). Bad input gives `Err`, never a panic. The full
//! description is in docs/metrics.md.

use crate::result::SimResult;
use hmcc_compiler::flat::AnnotationValue;
use indexmap::IndexMap;

/// Length of the window at the end of the run whose mean speed is the new mode's steady speed.
pub const FINAL_WINDOW: f64 = 1.0;

/// Largest number of samples of the uniform grid used for the impact-strength filter.
const MAX_RESAMPLE: usize = 5_000_000;

/// Unit of the speed column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedUnit {
    /// Radians per second.
    RadPerSec,
    /// Revolutions per minute.
    Rpm,
}

impl SpeedUnit {
    /// Factor converting a speed in this unit to rad/s.
    pub fn to_rad_per_sec(self) -> f64 {
        match self {
            SpeedUnit::RadPerSec => 1.0,
            SpeedUnit::Rpm => std::f64::consts::PI / 30.0,
        }
    }

    /// The unit named by an annotation or a column's `unit` attribute, if it is a speed unit.
    pub fn parse(s: &str) -> Option<SpeedUnit> {
        match s.trim() {
            "rad/s" => Some(SpeedUnit::RadPerSec),
            "rpm" | "r/min" | "1/min" | "rev/min" => Some(SpeedUnit::Rpm),
            _ => None,
        }
    }
}

/// When the switch counts as complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SettleRule {
    /// The speed first comes back to the threshold after it first fell short of it (the
    /// paper's "reaches 99 % of the target mode's stable speed").
    First,
    /// The speed stays at or above the threshold from then on.
    Stay,
}

impl SettleRule {
    /// `"first"` or `"stay"`.
    pub fn parse(s: &str) -> Option<SettleRule> {
        match s.trim() {
            "first" => Some(SettleRule::First),
            "stay" => Some(SettleRule::Stay),
            _ => None,
        }
    }

    /// The name used in annotations and study files.
    pub fn name(self) -> &'static str {
        match self {
            SettleRule::First => "first",
            SettleRule::Stay => "stay",
        }
    }
}

/// Which speed the velocity drop, the impact strength and the switching time read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedSignal {
    /// The output shaft (`speed`).
    Shaft,
    /// The vehicle body (`bodySpeed`, reflected to the output shaft).
    Body,
}

impl SpeedSignal {
    /// `"shaft"` or `"body"`.
    pub fn parse(s: &str) -> Option<SpeedSignal> {
        match s.trim() {
            "shaft" => Some(SpeedSignal::Shaft),
            "body" => Some(SpeedSignal::Body),
            _ => None,
        }
    }

    /// The name used in annotations and study files.
    pub fn name(self) -> &'static str {
        match self {
            SpeedSignal::Shaft => "shaft",
            SpeedSignal::Body => "body",
        }
    }
}

/// What to measure: columns, switch instant, vehicle constants and evaluation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ShiftQualitySpec {
    /// Output-shaft speed column.
    pub speed: String,
    /// Output-shaft torque column.
    pub torque: String,
    /// Time of the first clutch command of the switch, s.
    pub switch_time: f64,
    /// A result column (usually a parameter such as `tSwitch = min(tC1, tC2, ...)`) whose
    /// value at the start replaces `switch_time`, so the windows follow parameter changes.
    pub switch_time_from: Option<String>,
    /// Instant the switching time is counted from, s; `None`: the switch time t_s. The
    /// earlier of the two is used, so a command before the origin is still counted.
    pub time_origin: Option<f64>,
    /// A result column (a parameter) whose start value replaces `time_origin`.
    pub time_origin_from: Option<String>,
    /// Steady output torque T̄_o; `None`: the mean torque of the pre-switch window.
    pub nominal_torque: Option<f64>,
    /// Driving-wheel radius r_q, m.
    pub wheel_radius: f64,
    /// A result column (a parameter such as `r_q`) whose start value replaces `wheel_radius`.
    pub wheel_radius_from: Option<String>,
    /// Rear-axle ratio i_r.
    pub axle_ratio: f64,
    /// A result column (a parameter such as `i_r`) whose start value replaces `axle_ratio`.
    pub axle_ratio_from: Option<String>,
    /// Vehicle-body speed column, reflected to the output shaft (same unit as `speed`).
    pub body_speed: Option<String>,
    /// Which speed the speed metrics read (default: the shaft).
    pub signal: SpeedSignal,
    /// Length of the steady window before the switch, s (default 2).
    pub pre_window: f64,
    /// Cut-off of the low-pass filter applied before differentiating, Hz (default 25).
    pub filter_hz: f64,
    /// Second, lower cut-off for `impact_strength_low`, Hz (default 5).
    pub low_filter_hz: f64,
    /// Fraction of the new steady speed that ends the switch (default 0.99).
    pub settle_fraction: f64,
    /// When the switch counts as complete (default [`SettleRule::First`]).
    pub settle_rule: SettleRule,
    /// Unit of the speed column; `None`: from the column's unit (rad/s if it has none).
    pub speed_unit: Option<SpeedUnit>,
}

impl ShiftQualitySpec {
    /// Names of the result columns the metrics read: speed, torque and, if set, the body
    /// speed and the switch-time, wheel-radius and axle-ratio columns.
    pub fn columns(&self) -> Vec<&str> {
        let mut c = vec![self.speed.as_str(), self.torque.as_str()];
        c.extend(self.body_speed.as_deref());
        c.extend(self.switch_time_from.as_deref());
        c.extend(self.time_origin_from.as_deref());
        c.extend(self.wheel_radius_from.as_deref());
        c.extend(self.axle_ratio_from.as_deref());
        c
    }

    /// The column the speed metrics read: `speed`, or `bodySpeed` for [`SpeedSignal::Body`].
    pub fn speed_column(&self) -> Result<&str, String> {
        match self.signal {
            SpeedSignal::Shaft => Ok(&self.speed),
            SpeedSignal::Body => self.body_speed.as_deref().ok_or_else(|| {
                "shiftQuality: speedSignal = \"body\" needs a `bodySpeed` column".to_string()
            }),
        }
    }

    /// A spec with the default windows, filter and settle fraction.
    pub fn new(
        speed: &str,
        torque: &str,
        switch_time: f64,
        wheel_radius: f64,
        axle_ratio: f64,
    ) -> ShiftQualitySpec {
        ShiftQualitySpec {
            speed: speed.to_string(),
            torque: torque.to_string(),
            switch_time,
            switch_time_from: None,
            time_origin: None,
            time_origin_from: None,
            nominal_torque: None,
            wheel_radius,
            wheel_radius_from: None,
            axle_ratio,
            axle_ratio_from: None,
            body_speed: None,
            signal: SpeedSignal::Shaft,
            pre_window: 2.0,
            filter_hz: 25.0,
            low_filter_hz: 5.0,
            settle_fraction: 0.99,
            settle_rule: SettleRule::First,
            speed_unit: None,
        }
    }

    /// Reads a `shiftQuality(...)` annotation record. Required keys: `speed`, `torque`
    /// (strings), `switchTime`, `wheelRadius`, `axleRatio` (numbers, or strings naming a
    /// column); optional: `nominalTorque`, `preWindow`, `filterHz`, `lowFilterHz`,
    /// `settleFraction` (numbers), `speedUnit` (`"rad/s"` or `"rpm"`), `bodySpeed` (a column),
    /// `speedSignal` (`"shaft"` or `"body"`), `settleRule` (`"first"` or `"stay"`),
    /// `timeOrigin` (a number or a column).
    /// Unknown keys, wrong value types and out-of-range values are errors.
    pub fn from_annotation(
        record: &IndexMap<String, AnnotationValue>,
    ) -> Result<ShiftQualitySpec, String> {
        const KEYS: [&str; 15] = [
            "speed",
            "torque",
            "switchTime",
            "timeOrigin",
            "nominalTorque",
            "wheelRadius",
            "axleRatio",
            "preWindow",
            "filterHz",
            "lowFilterHz",
            "settleFraction",
            "settleRule",
            "speedUnit",
            "bodySpeed",
            "speedSignal",
        ];
        if let Some(k) = record.keys().find(|k| !KEYS.contains(&k.as_str())) {
            return Err(format!(
                "shiftQuality: unknown key `{k}` (expected one of {})",
                KEYS.join(", ")
            ));
        }
        let string = |k: &str| match record.get(k) {
            Some(AnnotationValue::String(s)) => Ok(Some(s.clone())),
            Some(_) => Err(format!("shiftQuality: `{k}` must be a string")),
            None => Ok(None),
        };
        let number = |k: &str| match record.get(k) {
            Some(AnnotationValue::Number(x)) => Ok(Some(*x)),
            Some(_) => Err(format!("shiftQuality: `{k}` must be a number")),
            None => Ok(None),
        };
        let required = |k: &str| format!("shiftQuality: `{k}` is required");
        let speed = string("speed")?.ok_or_else(|| required("speed"))?;
        let torque = string("torque")?.ok_or_else(|| required("torque"))?;
        // `switchTime`, `wheelRadius` and `axleRatio` are numbers, or the name of a result
        // column (a parameter) that holds the value; a named column is read at the start
        let number_or_column = |k: &str| match record.get(k) {
            Some(AnnotationValue::String(s)) => Ok((1.0, Some(s.clone()))),
            _ => Ok::<_, String>((number(k)?.ok_or_else(|| required(k))?, None)),
        };
        let (switch_time, switch_time_from) = number_or_column("switchTime")?;
        let (wheel_radius, wheel_radius_from) = number_or_column("wheelRadius")?;
        let (axle_ratio, axle_ratio_from) = number_or_column("axleRatio")?;
        let mut spec =
            ShiftQualitySpec::new(&speed, &torque, switch_time, wheel_radius, axle_ratio);
        spec.switch_time_from = switch_time_from;
        match record.get("timeOrigin") {
            Some(AnnotationValue::String(s)) => spec.time_origin_from = Some(s.clone()),
            _ => spec.time_origin = number("timeOrigin")?,
        }
        spec.wheel_radius_from = wheel_radius_from;
        spec.axle_ratio_from = axle_ratio_from;
        spec.body_speed = string("bodySpeed")?;
        if let Some(x) = number("lowFilterHz")? {
            spec.low_filter_hz = x;
        }
        if let Some(r) = string("settleRule")? {
            spec.settle_rule = SettleRule::parse(&r).ok_or_else(|| {
                format!("shiftQuality: `settleRule` must be \"first\" or \"stay\", not \"{r}\"")
            })?;
        }
        if let Some(g) = string("speedSignal")? {
            spec.signal = SpeedSignal::parse(&g).ok_or_else(|| {
                format!("shiftQuality: `speedSignal` must be \"shaft\" or \"body\", not \"{g}\"")
            })?;
        }
        spec.nominal_torque = number("nominalTorque")?;
        if let Some(x) = number("preWindow")? {
            spec.pre_window = x;
        }
        if let Some(x) = number("filterHz")? {
            spec.filter_hz = x;
        }
        if let Some(x) = number("settleFraction")? {
            spec.settle_fraction = x;
        }
        if let Some(u) = string("speedUnit")? {
            spec.speed_unit = Some(SpeedUnit::parse(&u).ok_or_else(|| {
                format!("shiftQuality: `speedUnit` must be \"rad/s\" or \"rpm\", not \"{u}\"")
            })?);
        }
        spec.validate()?;
        Ok(spec)
    }

    /// Checks that the numbers are finite and in range.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("wheelRadius", self.wheel_radius),
            ("axleRatio", self.axle_ratio),
            ("preWindow", self.pre_window),
            ("filterHz", self.filter_hz),
            ("lowFilterHz", self.low_filter_hz),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("shiftQuality: `{k}` must be positive, got {v}"));
            }
        }
        if self.signal == SpeedSignal::Body && self.body_speed.is_none() {
            return Err("shiftQuality: speedSignal = \"body\" needs a `bodySpeed` column".into());
        }
        if !self.switch_time.is_finite() {
            return Err("shiftQuality: `switchTime` must be finite".to_string());
        }
        if self.time_origin.is_some_and(|t| !t.is_finite()) {
            return Err("shiftQuality: `timeOrigin` must be finite".to_string());
        }
        if !(self.settle_fraction > 0.0 && self.settle_fraction <= 1.0) {
            return Err(format!(
                "shiftQuality: `settleFraction` must be in (0, 1], got {}",
                self.settle_fraction
            ));
        }
        if let Some(t) = self.nominal_torque {
            if !(t.is_finite() && t != 0.0) {
                return Err(format!(
                    "shiftQuality: `nominalTorque` must be finite and non-zero, got {t}"
                ));
            }
        }
        Ok(())
    }
}

/// The four shift-quality metrics and the intermediate values they come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShiftQuality {
    /// δ = (n̄_o − n_o,min)/n̄_o, a fraction.
    pub velocity_drop: f64,
    /// γ = T_o,max/T̄_o.
    pub dynamic_load_coefficient: f64,
    /// J = (r_q/i_r)·max|d²ω/dt²|, m/s³, filtered at `filter_hz`.
    pub impact_strength: f64,
    /// The same at the lower cut-off `low_filter_hz`, m/s³.
    pub impact_strength_low: f64,
    /// Time from the switch (or the earlier time origin) until the speed reaches
    /// settle_fraction of its new steady value by the settle rule, s.
    pub switching_time: f64,
    /// Instant the switching time is counted from (t_s or the earlier `time_origin`), s.
    pub time_origin: f64,
    /// Cut-off of `impact_strength`, Hz.
    pub filter_hz: f64,
    /// Cut-off of `impact_strength_low`, Hz.
    pub low_filter_hz: f64,
    /// n̄_o: mean speed of the pre-switch window, rad/s.
    pub mean_speed_before: f64,
    /// n_o,min: lowest speed after the switch, rad/s.
    pub min_speed_after: f64,
    /// Steady speed of the new mode (mean of the last [`FINAL_WINDOW`]), rad/s.
    pub final_speed: f64,
    /// T̄_o used for γ, N·m.
    pub reference_torque: f64,
    /// T_o,max after the switch, N·m.
    pub max_torque_after: f64,
}

impl ShiftQuality {
    /// The metrics as a JSON object with the keys `velocity_drop`,
    /// `dynamic_load_coefficient`, `impact_strength`, `switching_time` and
    /// `impact_strength_low` (J at the lower cut-off).
    pub fn to_json(&self) -> String {
        serde_json::json!({
            "velocity_drop": self.velocity_drop,
            "dynamic_load_coefficient": self.dynamic_load_coefficient,
            "impact_strength": self.impact_strength,
            "switching_time": self.switching_time,
            "impact_strength_low": self.impact_strength_low,
        })
        .to_string()
    }

    /// A Markdown table of the metrics and the values they come from.
    pub fn table(&self) -> String {
        let j_high = format!("impact strength J ({} Hz filter)", self.filter_hz);
        let j_low = format!("impact strength J ({} Hz filter)", self.low_filter_hz);
        let switching = format!("switching time (from t = {} s)", self.time_origin);
        let rows = [
            (
                "velocity drop δ",
                format!(
                    "{:.4} ({:.3} %)",
                    self.velocity_drop,
                    100.0 * self.velocity_drop
                ),
                "–",
            ),
            (
                "dynamic load coefficient γ",
                format!("{:.4}", self.dynamic_load_coefficient),
                "–",
            ),
            (
                j_high.as_str(),
                format!("{:.4}", self.impact_strength),
                "m/s³",
            ),
            (
                j_low.as_str(),
                format!("{:.4}", self.impact_strength_low),
                "m/s³",
            ),
            (
                switching.as_str(),
                format!("{:.4}", self.switching_time),
                "s",
            ),
            (
                "mean speed before switch n̄_o",
                format!("{:.4}", self.mean_speed_before),
                "rad/s",
            ),
            (
                "min speed after switch n_o,min",
                format!("{:.4}", self.min_speed_after),
                "rad/s",
            ),
            (
                "final steady speed",
                format!("{:.4}", self.final_speed),
                "rad/s",
            ),
            (
                "reference torque T̄_o",
                format!("{:.4}", self.reference_torque),
                "N·m",
            ),
            (
                "max torque after switch T_o,max",
                format!("{:.4}", self.max_torque_after),
                "N·m",
            ),
        ];
        let mut s = String::from("| metric | value | unit |\n|---|---|---|\n");
        for (name, value, unit) in rows {
            s.push_str(&format!("| {name} | {value} | {unit} |\n"));
        }
        s
    }
}

/// Computes the shift-quality metrics of `result` as described in the module documentation.
pub fn shift_quality(result: &SimResult, spec: &ShiftQualitySpec) -> Result<ShiftQuality, String> {
    spec.validate()?;
    let t = &result.time;
    if t.len() < 3 {
        return Err("shift quality: the result needs at least three rows".to_string());
    }
    if t.iter().any(|x| !x.is_finite()) || t.windows(2).any(|w| w[1] < w[0]) {
        return Err("shift quality: time must be finite and non-decreasing".to_string());
    }
    let w = speed_rad_per_sec(result, spec)?;
    let torque = column(result, &spec.torque)?;

    let (t0, t_end) = (t[0], t[t.len() - 1]);
    let start_value = |from: &Option<String>, value: f64| -> Result<f64, String> {
        match from {
            Some(c) => Ok(column(result, c)?.first().copied().unwrap_or(f64::NAN)),
            None => Ok(value),
        }
    };
    let ts = start_value(&spec.switch_time_from, spec.switch_time)?;
    let origin = match (&spec.time_origin_from, spec.time_origin) {
        (None, None) => ts,
        (from, value) => start_value(from, value.unwrap_or(f64::NAN))?.min(ts),
    };
    if !origin.is_finite() {
        return Err("shift quality: the switching time's origin `timeOrigin` is not finite".into());
    }
    let wheel_radius = start_value(&spec.wheel_radius_from, spec.wheel_radius)?;
    let axle_ratio = start_value(&spec.axle_ratio_from, spec.axle_ratio)?;
    if !(wheel_radius.is_finite()
        && wheel_radius > 0.0
        && axle_ratio.is_finite()
        && axle_ratio > 0.0)
    {
        return Err(format!(
            "shift quality: wheel radius {wheel_radius} and axle ratio {axle_ratio} must be positive"
        ));
    }
    if !(ts > t0 && ts < t_end) {
        return Err(format!(
            "shift quality: switch time {ts} is not inside the run ({t0}, {t_end})"
        ));
    }
    let pre_start = (ts - spec.pre_window).max(t0);
    let mean_speed_before = time_mean(t, &w, pre_start, ts);
    if mean_speed_before == 0.0 {
        return Err("shift quality: mean speed before the switch is zero".to_string());
    }
    let after: Vec<usize> = (0..t.len()).filter(|&i| t[i] >= ts).collect();
    let min_speed_after = after.iter().map(|&i| w[i]).fold(f64::INFINITY, f64::min);
    let velocity_drop = (mean_speed_before - min_speed_after) / mean_speed_before;

    let reference_torque = match spec.nominal_torque {
        Some(x) => x,
        None => time_mean(t, &torque, pre_start, ts),
    };
    if reference_torque == 0.0 {
        return Err("shift quality: mean torque before the switch is zero".to_string());
    }
    let max_torque_after = after
        .iter()
        .map(|&i| torque[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let dynamic_load_coefficient = max_torque_after / reference_torque;

    let jerk = max_abs_second_derivative(t, &w, spec.filter_hz, ts)?;
    let impact_strength = wheel_radius / axle_ratio * jerk;
    let jerk_low = max_abs_second_derivative(t, &w, spec.low_filter_hz, ts)?;
    let impact_strength_low = wheel_radius / axle_ratio * jerk_low;

    let final_speed = time_mean(t, &w, (t_end - FINAL_WINDOW).max(t0), t_end);
    let threshold = spec.settle_fraction * final_speed;
    let switching_time = match spec.settle_rule {
        SettleRule::Stay => settle_time(t, &w, ts, threshold)?,
        SettleRule::First => first_reach_time(t, &w, ts, threshold)?,
    } - origin;

    Ok(ShiftQuality {
        velocity_drop,
        dynamic_load_coefficient,
        impact_strength,
        impact_strength_low,
        switching_time,
        time_origin: origin,
        filter_hz: spec.filter_hz,
        low_filter_hz: spec.low_filter_hz,
        mean_speed_before,
        min_speed_after,
        final_speed,
        reference_torque,
        max_torque_after,
    })
}

/// A column's values, which must all be finite.
fn column(result: &SimResult, name: &str) -> Result<Vec<f64>, String> {
    let c = result
        .column(name)
        .ok_or_else(|| format!("shift quality: no column `{name}`"))?;
    let mut v = Vec::with_capacity(result.data.len());
    for (r, row) in result.data.iter().enumerate() {
        match row.get(c) {
            Some(x) if x.is_finite() => v.push(*x),
            Some(x) => return Err(format!("shift quality: `{name}` is {x} in row {r}")),
            None => return Err(format!("shift quality: row {r} has no column `{name}`")),
        }
    }
    if v.len() != result.time.len() {
        return Err("shift quality: time and data have different lengths".to_string());
    }
    Ok(v)
}

/// Value at `x` of the piecewise-linear interpolant through (t, y); at a repeated time (an
/// event) the later row wins. Outside the data the end values are held.
fn interpolate(t: &[f64], y: &[f64], x: f64) -> f64 {
    let k = t.partition_point(|&ti| ti <= x);
    if k == 0 {
        return y[0];
    }
    if k == t.len() {
        return y[t.len() - 1];
    }
    let (ta, tb) = (t[k - 1], t[k]);
    y[k - 1] + (y[k] - y[k - 1]) * (x - ta) / (tb - ta)
}

/// Mean over [a, b] of the piecewise-linear interpolant (exact trapezoidal integral; rows of
/// an event instant contribute zero width). With a = b the value at a.
fn time_mean(t: &[f64], y: &[f64], a: f64, b: f64) -> f64 {
    if b <= a {
        return interpolate(t, y, a);
    }
    let mut xs = vec![a];
    xs.extend(t.iter().copied().filter(|&ti| ti > a && ti < b));
    xs.push(b);
    let mut integral = 0.0;
    for pair in xs.windows(2) {
        let (x0, x1) = (pair[0], pair[1]);
        if x1 > x0 {
            // Evaluate just inside the interval so an event jump at an end is attributed right.
            let y0 = interpolate(t, y, x0);
            let y1 = left_limit(t, y, x1);
            integral += 0.5 * (y0 + y1) * (x1 - x0);
        }
    }
    integral / (b - a)
}

/// Limit from the left at x: like [`interpolate`], but at a repeated time the earlier row wins.
fn left_limit(t: &[f64], y: &[f64], x: f64) -> f64 {
    let k = t.partition_point(|&ti| ti < x);
    if k == 0 {
        return y[0];
    }
    if k == t.len() {
        return y[t.len() - 1];
    }
    let (ta, tb) = (t[k - 1], t[k]);
    y[k - 1] + (y[k] - y[k - 1]) * (x - ta) / (tb - ta)
}

/// max |d²y/dt²| over t ≥ `from`, after resampling y on a uniform grid and low-pass filtering
/// it with a zero-phase 2nd-order Butterworth filter of cut-off `fc` Hz.
///
/// Grid step: the median positive step of the result, but at most 1/(20·fc), so the cut-off
/// stays well below the Nyquist frequency.
fn max_abs_second_derivative(t: &[f64], y: &[f64], fc: f64, from: f64) -> Result<f64, String> {
    let (grid, d2) = filtered_second_derivative(t, y, fc)?;
    Ok(grid
        .iter()
        .zip(&d2)
        .filter(|(g, _)| **g >= from)
        .fold(0.0f64, |m, (_, d)| m.max(d.abs())))
}

/// d²y/dt² on the uniform grid described at [`max_abs_second_derivative`] (interior points).
fn filtered_second_derivative(
    t: &[f64],
    y: &[f64],
    fc: f64,
) -> Result<(Vec<f64>, Vec<f64>), String> {
    let (t0, t_end) = (t[0], t[t.len() - 1]);
    let mut steps: Vec<f64> = t
        .windows(2)
        .map(|p| p[1] - p[0])
        .filter(|&d| d > 0.0)
        .collect();
    steps.sort_by(f64::total_cmp);
    let median = *steps
        .get(steps.len() / 2)
        .ok_or("shift quality: the run has zero length")?;
    let mut dt = median.min(1.0 / (20.0 * fc));
    let span = t_end - t0;
    let mut n = (span / dt).ceil() as usize + 1;
    if n > MAX_RESAMPLE {
        n = MAX_RESAMPLE;
        dt = span / (n - 1) as f64;
        if fc * dt >= 0.25 {
            return Err(format!(
                "shift quality: run too long to resolve a {fc} Hz filter; lower filterHz"
            ));
        }
    } else {
        dt = span / (n - 1) as f64;
    }
    if n < 5 {
        return Err("shift quality: too few samples for the impact strength".to_string());
    }
    let grid: Vec<f64> = (0..n).map(|i| t0 + i as f64 * dt).collect();
    let samples: Vec<f64> = grid.iter().map(|&x| interpolate(t, y, x)).collect();
    let smooth = filtfilt_butter2(&samples, fc * dt);
    let d2 = (1..n - 1)
        .map(|i| (smooth[i + 1] - 2.0 * smooth[i] + smooth[i - 1]) / (dt * dt))
        .collect();
    Ok((grid[1..n - 1].to_vec(), d2))
}

/// The speed column the metrics read (shaft or body) in rad/s (its unit from `speedUnit`,
/// else the column's own unit).
fn speed_rad_per_sec(result: &SimResult, spec: &ShiftQualitySpec) -> Result<Vec<f64>, String> {
    let name = spec.speed_column()?;
    let speed_col = result
        .column(name)
        .ok_or_else(|| format!("shift quality: no column `{name}`"))?;
    let unit = match spec.speed_unit {
        Some(u) => u,
        None => match result.columns[speed_col].unit.as_deref() {
            None | Some("") => SpeedUnit::RadPerSec,
            Some(u) => SpeedUnit::parse(u).ok_or_else(|| {
                format!("shift quality: unit `{u}` of `{name}` is not a speed unit; set speedUnit")
            })?,
        },
    };
    Ok(column(result, name)?
        .into_iter()
        .map(|x| x * unit.to_rad_per_sec())
        .collect())
}

/// The jerk (r_q/i_r)·d²ω/dt² in m/s³ at each row time of `result`, from the filtered speed as
/// the impact strength uses it (for plots such as the paper's Figure 19).
pub fn jerk_series(result: &SimResult, spec: &ShiftQualitySpec) -> Result<Vec<f64>, String> {
    let w = speed_rad_per_sec(result, spec)?;
    if result.time.len() < 5 {
        return Err("shift quality: too few samples for the jerk".to_string());
    }
    let (grid, d2) = filtered_second_derivative(&result.time, &w, spec.filter_hz)?;
    let constant = |from: &Option<String>, value: f64| match from {
        Some(c) => column(result, c).map(|v| v.first().copied().unwrap_or(f64::NAN)),
        None => Ok(value),
    };
    let k = constant(&spec.wheel_radius_from, spec.wheel_radius)?
        / constant(&spec.axle_ratio_from, spec.axle_ratio)?;
    Ok(result
        .time
        .iter()
        .map(|&t| k * interpolate(&grid, &d2, t))
        .collect())
}

/// Zero-phase low-pass: a 2nd-order Butterworth section (bilinear transform with pre-warped
/// cut-off; `f` = cut-off / sampling frequency, < 0.5) run forward, then backward. Both ends are
/// extended by odd reflection and each pass starts in the steady state of its first input, so
/// a smooth signal shows no start-up transient.
fn filtfilt_butter2(x: &[f64], f: f64) -> Vec<f64> {
    let k = (std::f64::consts::PI * f).tan();
    let norm = 1.0 / (1.0 + std::f64::consts::SQRT_2 * k + k * k);
    let b0 = k * k * norm;
    let b = [b0, 2.0 * b0, b0];
    let a1 = 2.0 * (k * k - 1.0) * norm;
    let a2 = (1.0 - std::f64::consts::SQRT_2 * k + k * k) * norm;
    // Padding of several filter time constants (1/(2π f) samples each), limited by the data.
    let pad = ((4.0 / f).ceil() as usize).min(x.len() - 1);
    let n = x.len();
    let mut ext = Vec::with_capacity(n + 2 * pad);
    ext.extend((1..=pad).rev().map(|i| 2.0 * x[0] - x[i]));
    ext.extend_from_slice(x);
    ext.extend((1..=pad).map(|i| 2.0 * x[n - 1] - x[n - 1 - i]));
    let pass = |input: &mut Vec<f64>| {
        let c = input[0];
        // Transposed direct form II state for constant input c with output c.
        let (mut z1, mut z2) = (c * (1.0 - b[0]), c * (b[2] - a2));
        for v in input.iter_mut() {
            let xin = *v;
            let yout = b[0] * xin + z1;
            z1 = b[1] * xin - a1 * yout + z2;
            z2 = b[2] * xin - a2 * yout;
            *v = yout;
        }
    };
    pass(&mut ext);
    ext.reverse();
    pass(&mut ext);
    ext.reverse();
    ext[pad..pad + n].to_vec()
}

/// The first time after `ts` from which y stays ≥ `threshold` (≤ if the threshold is
/// negative, i.e. for a negative speed), linearly interpolated at the last crossing; `ts`
/// itself if y never falls short after `ts`. An error if y ends short of the threshold.
fn settle_time(t: &[f64], y: &[f64], ts: f64, threshold: f64) -> Result<f64, String> {
    let sign = if threshold < 0.0 { -1.0 } else { 1.0 };
    let short = |i: usize| sign * y[i] < sign * threshold;
    let last = t.len() - 1;
    if short(last) {
        return Err(
            "shift quality: the speed does not settle at its final value before the end of the run"
                .to_string(),
        );
    }
    let first_after = t.partition_point(|&x| x < ts);
    let Some(k) = (first_after..last).rev().find(|&i| short(i)) else {
        return Ok(ts);
    };
    let (ya, yb) = (y[k], y[k + 1]);
    let (ta, tb) = (t[k], t[k + 1]);
    let cross = if yb != ya {
        ta + (threshold - ya) / (yb - ya) * (tb - ta)
    } else {
        tb
    };
    Ok(cross.max(ts))
}

/// The first time after `ts` at which y, having fallen short of `threshold` (above it for a
/// negative threshold), comes back to it, linearly interpolated; `ts` itself if y never falls
/// short after `ts`. An error if y falls short and never comes back before the end.
fn first_reach_time(t: &[f64], y: &[f64], ts: f64, threshold: f64) -> Result<f64, String> {
    let sign = if threshold < 0.0 { -1.0 } else { 1.0 };
    let short = |i: usize| sign * y[i] < sign * threshold;
    let first_after = t.partition_point(|&x| x < ts);
    let Some(dip) = (first_after..t.len()).find(|&i| short(i)) else {
        return Ok(ts);
    };
    let Some(k) = (dip..t.len()).find(|&i| !short(i)) else {
        return Err(
            "shift quality: the speed does not come back to its final value before the end of the run"
                .to_string(),
        );
    };
    let (ya, yb) = (y[k - 1], y[k]);
    let (ta, tb) = (t[k - 1], t[k]);
    let cross = if yb != ya {
        ta + (threshold - ya) / (yb - ya) * (tb - ta)
    } else {
        tb
    };
    Ok(cross.max(ts))
}
