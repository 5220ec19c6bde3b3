//! The fit file: its TOML format (documented in `docs/fit.md`) and its validation.
//!
//! Contract: [`FitSpec::parse`] reads the text of a fit file and returns a validated
//! [`FitSpec`] or a [`FitError`] located at the offending key or value (file, line, column from
//! the TOML parser's spans). Relative paths (`model`, a trajectory target's `file`) are resolved
//! against the folder the caller names (the fit file's folder). Nothing here reads other files
//! or knows the model: whether the named parameters and columns exist is checked by the caller
//! against the compiled model, with the [`Location`]s kept in the spec.

use crate::error::{FitError, Location};
use hmcc_study::Metric;
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Evaluations when `[optimizer] max_evaluations` is not given.
pub const DEFAULT_MAX_EVALUATIONS: usize = 600;
/// Seed when `[optimizer] seed` is not given.
pub const DEFAULT_SEED: u64 = 1;
/// Initial step in the normalized parameter space when `[optimizer] step` is not given.
pub const DEFAULT_STEP: f64 = 0.2;
/// Convergence tolerance on the objective when `[optimizer] tolerance` is not given.
pub const DEFAULT_TOLERANCE: f64 = 1e-12;

/// How a parameter is mapped onto the optimizer's normalized interval [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// `x = min + u (max − min)`.
    Linear,
    /// `ln x = ln min + u (ln max − ln min)`; needs `0 < min`.
    Log,
}

impl Scale {
    /// The normalized coordinate of `x` in `[min, max]` (not clamped).
    pub fn to_unit(self, x: f64, min: f64, max: f64) -> f64 {
        match self {
            Scale::Linear => (x - min) / (max - min),
            Scale::Log => (x / min).ln() / (max / min).ln(),
        }
    }

    /// The parameter value at normalized coordinate `u`.
    pub fn from_unit(self, u: f64, min: f64, max: f64) -> f64 {
        match self {
            Scale::Linear => min + u * (max - min),
            Scale::Log => min * (max / min).powf(u),
        }
    }
}

impl fmt::Display for Scale {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Scale::Linear => "linear",
            Scale::Log => "log",
        })
    }
}

/// One fitted parameter (`[[parameter]]`).
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterSpec {
    /// Dotted model parameter name.
    pub name: String,
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
    /// Starting value, inside the bounds.
    pub start: f64,
    /// Mapping to the optimizer's space.
    pub scale: Scale,
    /// Where `name` is written.
    pub location: Location,
}

impl ParameterSpec {
    /// The normalized coordinate of `x` (not clamped).
    pub fn to_unit(&self, x: f64) -> f64 {
        self.scale.to_unit(x, self.min, self.max)
    }

    /// The value at normalized coordinate `u` (clamped to the bounds).
    pub fn from_unit(&self, u: f64) -> f64 {
        self.scale
            .from_unit(u.clamp(0.0, 1.0), self.min, self.max)
            .clamp(self.min, self.max)
    }
}

/// What a target compares.
#[derive(Debug, Clone, PartialEq)]
pub enum TargetKind {
    /// Measured trajectories: a CSV with `time` first and the named columns.
    Trajectory {
        /// The CSV file (resolved against the fit file's folder).
        file: PathBuf,
        /// The columns compared, each a result variable of the model and a CSV column.
        columns: Vec<String>,
        /// Where `columns` is written.
        columns_location: Location,
    },
    /// A scalar metric of one run (the `--metrics-json` keys, or `max(var)`, `min(var)`,
    /// `final(var)`, `mean(var, t0, t1)` as in a study).
    Metric {
        /// What is measured.
        metric: Metric,
        /// The wanted value.
        value: f64,
    },
}

/// One target (`[[target]]`): a comparison between a run of the model and wanted values.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetSpec {
    /// What is compared.
    pub kind: TargetKind,
    /// Parameter values of this target's run (besides the fitted ones), sorted by name.
    pub set: Vec<(String, f64)>,
    /// Weight of the target in the objective.
    pub weight: f64,
    /// Where the target's table starts.
    pub location: Location,
}

impl TargetSpec {
    /// A short label: `trajectory ref.csv` or `metric velocity_drop (tC1=19.5)`.
    pub fn label(&self) -> String {
        let set = if self.set.is_empty() {
            String::new()
        } else {
            let s: Vec<String> = self.set.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!(" ({})", s.join(", "))
        };
        match &self.kind {
            TargetKind::Trajectory { file, .. } => format!(
                "trajectory {}{set}",
                file.file_name().map_or_else(
                    || file.display().to_string(),
                    |f| f.to_string_lossy().into()
                )
            ),
            TargetKind::Metric { metric, .. } => format!("metric {metric}{set}"),
        }
    }
}

/// The search method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Method {
    /// CMA-ES (the `cmaes` crate): a generation of candidates at a time, evaluated in parallel.
    #[serde(rename = "cmaes")]
    Cmaes,
    /// The Nelder–Mead simplex (the `argmin` crate): one or two candidates at a time.
    #[serde(rename = "nelder-mead")]
    NelderMead,
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Method::Cmaes => "cmaes",
            Method::NelderMead => "nelder-mead",
        })
    }
}

/// Optimizer settings (`[optimizer]`).
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerSpec {
    /// Search method.
    pub method: Method,
    /// Largest number of objective evaluations (candidates; each may be several runs).
    pub max_evaluations: usize,
    /// Seed of the random numbers (CMA-ES).
    pub seed: u64,
    /// Initial step in the normalized space: CMA-ES's σ₀, the Nelder–Mead simplex edge.
    pub step: f64,
    /// Candidates per CMA-ES generation (default: 4 + ⌊3 ln n⌋).
    pub population: Option<usize>,
    /// Stop when the objective varies less than this within a generation (or simplex).
    pub tolerance: f64,
}

/// Simulation settings for every run (`[simulation]`, the names a study file uses).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimulationSpec {
    /// Start time in s (default: the model's experiment annotation).
    pub start_time: Option<f64>,
    /// Stop time in s (default: the experiment annotation).
    pub stop_time: Option<f64>,
    /// Output interval in s (default: the experiment annotation).
    pub output_interval: Option<f64>,
    /// Relative tolerance (default: the experiment annotation).
    pub rtol: Option<f64>,
    /// Parameter values fixed for every run, sorted by name.
    pub parameters: Vec<(String, f64)>,
    /// Where `parameters` is written.
    pub parameters_location: Option<Location>,
}

/// A validated fit file.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSpec {
    /// Name of the fit (default output folder `<name>_fit/`).
    pub name: String,
    /// The model file (resolved against the fit file's folder).
    pub model: PathBuf,
    /// Dotted model class, like `--model`.
    pub model_name: Option<String>,
    /// Fitted parameters, in file order.
    pub parameters: Vec<ParameterSpec>,
    /// Targets, in file order.
    pub targets: Vec<TargetSpec>,
    /// Optimizer settings.
    pub optimizer: OptimizerSpec,
    /// Simulation settings.
    pub simulation: SimulationSpec,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFit {
    name: Spanned<String>,
    model: Spanned<String>,
    #[serde(default)]
    model_name: Option<Spanned<String>>,
    #[serde(default, rename = "parameter")]
    parameters: Vec<Spanned<RawParameter>>,
    #[serde(default, rename = "target")]
    targets: Vec<Spanned<RawTarget>>,
    #[serde(default)]
    optimizer: Option<RawOptimizer>,
    #[serde(default)]
    simulation: Option<RawSimulation>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawParameter {
    name: Spanned<String>,
    min: Spanned<f64>,
    max: Spanned<f64>,
    start: Spanned<f64>,
    #[serde(default)]
    scale: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    kind: Spanned<String>,
    #[serde(default)]
    file: Option<Spanned<String>>,
    #[serde(default)]
    columns: Option<Spanned<Vec<String>>>,
    #[serde(default)]
    metric: Option<Spanned<String>>,
    #[serde(default)]
    value: Option<Spanned<f64>>,
    #[serde(default)]
    set: Option<Spanned<toml::Table>>,
    #[serde(default)]
    weight: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOptimizer {
    #[serde(default)]
    method: Option<Spanned<String>>,
    #[serde(default)]
    max_evaluations: Option<Spanned<i64>>,
    #[serde(default)]
    seed: Option<Spanned<i64>>,
    #[serde(default)]
    step: Option<Spanned<f64>>,
    #[serde(default)]
    population: Option<Spanned<i64>>,
    #[serde(default)]
    tolerance: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSimulation {
    #[serde(default)]
    start_time: Option<Spanned<f64>>,
    #[serde(default)]
    stop_time: Option<Spanned<f64>>,
    #[serde(default)]
    output_interval: Option<Spanned<f64>>,
    #[serde(default)]
    rtol: Option<Spanned<f64>>,
    #[serde(default)]
    parameters: Option<Spanned<toml::Table>>,
}

/// Locates spans of one text.
struct Locator<'a> {
    file: &'a str,
    text: &'a str,
}

impl Locator<'_> {
    fn at<T>(&self, s: &Spanned<T>) -> Location {
        Location::at(self.file, self.text, s.span().start)
    }

    fn err<T>(&self, s: &Spanned<T>, message: impl Into<String>) -> FitError {
        FitError::at(self.at(s), message)
    }

    /// A finite number.
    fn finite(&self, s: &Spanned<f64>, what: &str) -> Result<f64, FitError> {
        let v = *s.get_ref();
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.err(s, format!("{what} must be a finite number, not {v}")))
        }
    }

    /// A table of `name = number or boolean` as pairs sorted by name; a dotted key (`sd.c`)
    /// gives a dotted name.
    fn values(&self, table: &Spanned<toml::Table>) -> Result<Vec<(String, f64)>, FitError> {
        let at = self.at(table);
        let mut out = Vec::new();
        for (k, v) in table.get_ref() {
            crate::params::flatten(k, v, &at, &mut out)?;
        }
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }
}

impl FitSpec {
    /// Parses and validates the text of a fit file shown as `file`; relative paths are taken
    /// against `dir`.
    pub fn parse(text: &str, file: &str, dir: &Path) -> Result<FitSpec, FitError> {
        let raw: RawFit = toml::from_str(text).map_err(|e| {
            let message = e.message().trim_end().to_string();
            match e.span() {
                Some(span) => FitError::at(Location::at(file, text, span.start), message),
                None => FitError::new(format!("{file}: {message}")),
            }
        })?;
        let loc = Locator { file, text };
        let name = raw.name.get_ref().trim().to_string();
        if name.is_empty() || name.contains(['/', '\\']) {
            return Err(loc.err(
                &raw.name,
                "`name` must be a non-empty name without `/` (it names the output folder)",
            ));
        }
        if raw.model.get_ref().trim().is_empty() {
            return Err(loc.err(&raw.model, "`model` must name a .hmc file"));
        }
        let model = dir.join(raw.model.get_ref().trim());
        let model_name = raw.model_name.map(|m| m.into_inner());

        let mut parameters: Vec<ParameterSpec> = Vec::new();
        for p in &raw.parameters {
            let p = p.get_ref();
            let pname = p.name.get_ref().trim().to_string();
            if pname.is_empty() {
                return Err(loc.err(&p.name, "the parameter name is empty"));
            }
            if let Some(first) = parameters.iter().find(|q| q.name == pname) {
                return Err(loc.err(
                    &p.name,
                    format!(
                        "parameter `{pname}` is fitted twice (first at line {})",
                        first.location.line
                    ),
                ));
            }
            let min = loc.finite(&p.min, "`min`")?;
            let max = loc.finite(&p.max, "`max`")?;
            let start = loc.finite(&p.start, "`start`")?;
            if min >= max {
                return Err(loc.err(
                    &p.max,
                    format!("`max` ({max}) must be larger than `min` ({min})"),
                ));
            }
            if !(min..=max).contains(&start) {
                return Err(loc.err(
                    &p.start,
                    format!("`start` ({start}) must lie within [min, max] = [{min}, {max}]"),
                ));
            }
            let scale = match p.scale.as_ref() {
                None => Scale::Linear,
                Some(s) => match s.get_ref().as_str() {
                    "linear" => Scale::Linear,
                    "log" => Scale::Log,
                    other => {
                        return Err(loc.err(
                            s,
                            format!("unknown scale \"{other}\": use \"log\" or \"linear\""),
                        ))
                    }
                },
            };
            if scale == Scale::Log && min <= 0.0 {
                return Err(loc.err(
                    &p.min,
                    format!("a log-scaled parameter needs `min` > 0, not {min}"),
                ));
            }
            parameters.push(ParameterSpec {
                name: pname,
                min,
                max,
                start,
                scale,
                location: loc.at(&p.name),
            });
        }
        if parameters.is_empty() {
            return Err(FitError::at(
                Location::at(file, text, text.len()),
                "the fit file has no [[parameter]] table: name at least one parameter to fit",
            ));
        }

        let mut targets = Vec::new();
        for t in &raw.targets {
            targets.push(target(&loc, t, dir, &parameters)?);
        }
        if targets.is_empty() {
            return Err(FitError::at(
                Location::at(file, text, text.len()),
                "the fit file has no [[target]] table: give a trajectory or a metric to fit to",
            ));
        }

        let optimizer = optimizer(&loc, raw.optimizer.as_ref(), parameters.len())?;
        let simulation = match &raw.simulation {
            None => SimulationSpec::default(),
            Some(s) => {
                let opt = |v: &Option<Spanned<f64>>, what: &str| {
                    v.as_ref().map(|x| loc.finite(x, what)).transpose()
                };
                let fixed = match &s.parameters {
                    Some(t) => loc.values(t)?,
                    None => vec![],
                };
                for (k, _) in &fixed {
                    if let Some(p) = parameters.iter().find(|p| &p.name == k) {
                        return Err(FitError::at(
                            p.location.clone(),
                            format!("`{k}` is fitted and also fixed in [simulation] parameters: remove one"),
                        ));
                    }
                }
                SimulationSpec {
                    start_time: opt(&s.start_time, "`start_time`")?,
                    stop_time: opt(&s.stop_time, "`stop_time`")?,
                    output_interval: opt(&s.output_interval, "`output_interval`")?,
                    rtol: opt(&s.rtol, "`rtol`")?,
                    parameters: fixed,
                    parameters_location: s.parameters.as_ref().map(|t| loc.at(t)),
                }
            }
        };
        Ok(FitSpec {
            name,
            model,
            model_name,
            parameters,
            targets,
            optimizer,
            simulation,
        })
    }
}

fn target(
    loc: &Locator<'_>,
    spanned: &Spanned<RawTarget>,
    dir: &Path,
    parameters: &[ParameterSpec],
) -> Result<TargetSpec, FitError> {
    let t = spanned.get_ref();
    let set = match &t.set {
        Some(table) => loc.values(table)?,
        None => vec![],
    };
    if let Some((k, _)) = set
        .iter()
        .find(|(k, _)| parameters.iter().any(|p| &p.name == k))
    {
        return Err(loc.err(
            spanned,
            format!(
                "the target sets `{k}`, which is fitted: a target may only set other parameters"
            ),
        ));
    }
    let weight = match &t.weight {
        None => 1.0,
        Some(w) => {
            let v = loc.finite(w, "`weight`")?;
            if v <= 0.0 {
                return Err(loc.err(w, format!("`weight` must be positive, not {v}")));
            }
            v
        }
    };
    let misplaced = |present: bool, key: &str, kind: &str| -> Result<(), FitError> {
        if present {
            Err(loc.err(
                spanned,
                format!("`{key}` does not belong to a {kind} target"),
            ))
        } else {
            Ok(())
        }
    };
    let kind = match t.kind.get_ref().as_str() {
        "trajectory" => {
            misplaced(t.metric.is_some(), "metric", "trajectory")?;
            misplaced(t.value.is_some(), "value", "trajectory")?;
            let file = t
                .file
                .as_ref()
                .ok_or_else(|| loc.err(spanned, "a trajectory target needs `file` (a CSV)"))?;
            if file.get_ref().trim().is_empty() {
                return Err(loc.err(file, "`file` is empty"));
            }
            let columns = t.columns.as_ref().ok_or_else(|| {
                loc.err(
                    spanned,
                    "a trajectory target needs `columns`, the variables to compare",
                )
            })?;
            if columns.get_ref().is_empty() {
                return Err(loc.err(columns, "`columns` is empty: name at least one variable"));
            }
            let mut seen: Vec<&str> = vec![];
            for c in columns.get_ref() {
                if c == "time" {
                    return Err(loc.err(columns, "`time` is the abscissa, not a column to fit"));
                }
                if seen.contains(&c.as_str()) {
                    return Err(loc.err(columns, format!("column `{c}` is listed twice")));
                }
                seen.push(c);
            }
            TargetKind::Trajectory {
                file: dir.join(file.get_ref().trim()),
                columns: columns.get_ref().clone(),
                columns_location: loc.at(columns),
            }
        }
        "metric" => {
            misplaced(t.file.is_some(), "file", "metric")?;
            misplaced(t.columns.is_some(), "columns", "metric")?;
            let m = t.metric.as_ref().ok_or_else(|| {
                loc.err(
                    spanned,
                    "a metric target needs `metric` (e.g. \"velocity_drop\")",
                )
            })?;
            let metric = Metric::parse(m.get_ref()).map_err(|e| {
                let text = e.to_string();
                loc.err(m, text.trim_start_matches("invalid study: ").to_string())
            })?;
            let v = t.value.as_ref().ok_or_else(|| {
                loc.err(spanned, "a metric target needs `value`, the wanted value")
            })?;
            TargetKind::Metric {
                metric,
                value: loc.finite(v, "`value`")?,
            }
        }
        other => {
            return Err(loc.err(
                &t.kind,
                format!("unknown target kind \"{other}\": use \"trajectory\" or \"metric\""),
            ))
        }
    };
    Ok(TargetSpec {
        kind,
        set,
        weight,
        location: loc.at(spanned),
    })
}

fn optimizer(
    loc: &Locator<'_>,
    raw: Option<&RawOptimizer>,
    dimension: usize,
) -> Result<OptimizerSpec, FitError> {
    let Some(o) = raw else {
        return Ok(OptimizerSpec {
            method: Method::Cmaes,
            max_evaluations: DEFAULT_MAX_EVALUATIONS,
            seed: DEFAULT_SEED,
            step: DEFAULT_STEP,
            population: None,
            tolerance: DEFAULT_TOLERANCE,
        });
    };
    let method = match o.method.as_ref() {
        None => Method::Cmaes,
        Some(m) => match m.get_ref().as_str() {
            "cmaes" => Method::Cmaes,
            "nelder-mead" => Method::NelderMead,
            other => {
                return Err(loc.err(
                    m,
                    format!("unknown method \"{other}\": use \"cmaes\" or \"nelder-mead\""),
                ))
            }
        },
    };
    // the smallest budget that lets either method take a step after its start
    let least = 2 * (dimension + 1);
    let max_evaluations = match &o.max_evaluations {
        None => DEFAULT_MAX_EVALUATIONS,
        Some(m) => {
            let v = *m.get_ref();
            if v < least as i64 {
                return Err(loc.err(
                    m,
                    format!("`max_evaluations` must be at least {least} for {dimension} parameter(s), not {v}"),
                ));
            }
            v as usize
        }
    };
    let seed = match &o.seed {
        None => DEFAULT_SEED,
        Some(s) => u64::try_from(*s.get_ref())
            .map_err(|_| loc.err(s, "`seed` must be a non-negative integer"))?,
    };
    let step = match &o.step {
        None => DEFAULT_STEP,
        Some(s) => {
            let v = loc.finite(s, "`step`")?;
            if !(v > 0.0 && v <= 1.0) {
                return Err(loc.err(
                    s,
                    format!("`step` is a fraction of the normalized range and must lie in (0, 1], not {v}"),
                ));
            }
            v
        }
    };
    let population = match &o.population {
        None => None,
        Some(p) => {
            let v = *p.get_ref();
            if v < 2 {
                return Err(loc.err(p, format!("`population` must be at least 2, not {v}")));
            }
            if method != Method::Cmaes {
                return Err(loc.err(p, "`population` applies to method \"cmaes\" only"));
            }
            Some(v as usize)
        }
    };
    let tolerance = match &o.tolerance {
        None => DEFAULT_TOLERANCE,
        Some(t) => {
            let v = loc.finite(t, "`tolerance`")?;
            if v < 0.0 {
                return Err(loc.err(t, format!("`tolerance` must not be negative, not {v}")));
            }
            v
        }
    };
    Ok(OptimizerSpec {
        method,
        max_evaluations,
        seed,
        step,
        population,
        tolerance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
name = "two_inertia_fit"
model = "Mech.hmc"
model_name = "Mech.TwoInertia"
[[parameter]]
name = "sd.c"
min = 1e3
max = 1e5
start = 3e3
scale = "log"
[[parameter]]
name = "J2.J"
min = 0.1
max = 10
start = 1
[[target]]
kind = "trajectory"
file = "ref.csv"
columns = ["J1.w", "J2.w"]
weight = 1
[[target]]
kind = "metric"
metric = "velocity_drop"
value = 0.17647
set = { tC1 = 19.5, tC4 = 19.5, on = true }
weight = 2
[optimizer]
method = "cmaes"
max_evaluations = 600
seed = 7
"#;

    fn parse(text: &str) -> Result<FitSpec, FitError> {
        FitSpec::parse(text, "f.toml", Path::new("dir"))
    }

    #[test]
    fn the_format_of_the_issue_parses() {
        let s = parse(GOOD).expect("valid");
        assert_eq!(s.name, "two_inertia_fit");
        assert_eq!(s.model, Path::new("dir/Mech.hmc"));
        assert_eq!(s.model_name.as_deref(), Some("Mech.TwoInertia"));
        assert_eq!(s.parameters.len(), 2);
        assert_eq!(s.parameters[0].scale, Scale::Log);
        assert_eq!(s.parameters[1].scale, Scale::Linear);
        assert_eq!(s.parameters[0].location.line, 6);
        assert_eq!(s.targets.len(), 2);
        match &s.targets[0].kind {
            TargetKind::Trajectory { file, columns, .. } => {
                assert_eq!(file, Path::new("dir/ref.csv"));
                assert_eq!(columns, &["J1.w", "J2.w"]);
            }
            k => panic!("{k:?}"),
        }
        assert_eq!(
            s.targets[1].set,
            vec![
                ("on".to_string(), 1.0),
                ("tC1".to_string(), 19.5),
                ("tC4".to_string(), 19.5)
            ]
        );
        assert_eq!(s.targets[1].weight, 2.0);
        assert_eq!(s.optimizer.method, Method::Cmaes);
        assert_eq!(s.optimizer.max_evaluations, 600);
        assert_eq!(s.optimizer.seed, 7);
    }

    #[test]
    fn scales_map_the_bounds_onto_the_unit_interval() {
        for scale in [Scale::Linear, Scale::Log] {
            for x in [1e3, 3e3, 1e5] {
                let u = scale.to_unit(x, 1e3, 1e5);
                assert!((scale.from_unit(u, 1e3, 1e5) / x - 1.0).abs() < 1e-12);
            }
            assert_eq!(scale.to_unit(1e3, 1e3, 1e5), 0.0);
            assert!((scale.to_unit(1e5, 1e3, 1e5) - 1.0).abs() < 1e-15);
        }
        // the geometric mean is the middle of a log scale
        assert!((Scale::Log.to_unit(1e4, 1e3, 1e5) - 0.5).abs() < 1e-12);
    }

    /// The error of `text` with `from` replaced by `to`, as `line:column: message`.
    fn error_of(from: &str, to: &str) -> String {
        assert!(GOOD.contains(from), "{from}");
        let e = parse(&GOOD.replacen(from, to, 1)).expect_err("invalid");
        let l = e.location.expect("located");
        assert_eq!(l.file, "f.toml");
        format!("{}:{}: {}", l.line, l.column, e.message)
    }

    #[test]
    fn bad_files_give_located_errors() {
        let e = error_of("max = 1e5", "max = 1e2");
        assert!(e.starts_with("8:7: `max` (100)"), "{e}");
        let e = error_of("start = 3e3", "start = 3e6");
        assert!(e.starts_with("9:9: `start` (3000000)"), "{e}");
        let e = error_of("scale = \"log\"", "scale = \"ln\"");
        assert!(e.starts_with("10:9: unknown scale"), "{e}");
        let e = error_of("min = 1e3", "min = -1");
        assert!(e.starts_with("7:7: a log-scaled parameter"), "{e}");
        let e = error_of("kind = \"metric\"", "kind = \"metrics\"");
        assert!(e.starts_with("22:8: unknown target kind"), "{e}");
        let e = error_of("metric = \"velocity_drop\"", "metric = \"velocity\"");
        assert!(e.starts_with("23:10: metric 'velocity'"), "{e}");
        let e = error_of("method = \"cmaes\"", "method = \"bfgs\"");
        assert!(e.contains("unknown method \"bfgs\""), "{e}");
        let e = error_of("max_evaluations = 600", "max_evaluations = 3");
        assert!(e.contains("at least 6 for 2 parameter(s)"), "{e}");
        let e = error_of("tC4 = 19.5", "tC4 = \"late\"");
        assert!(e.starts_with("25:7: `tC4` must be a finite number"), "{e}");
        let e = error_of("tC4 = 19.5", "sd.c = 1");
        assert!(e.contains("sets `sd.c`, which is fitted"), "{e}");
        let e = error_of("weight = 2", "weight = 0");
        assert!(e.starts_with("26:10: `weight` must be positive"), "{e}");
        // the TOML parser's own errors and unknown keys are located too
        let e = error_of("seed = 7", "seed = ");
        assert!(e.starts_with("30:8:"), "{e}");
        let e = error_of("seed = 7", "sead = 7");
        assert!(e.starts_with("30:1:") && e.contains("sead"), "{e}");
        let e = error_of(
            "columns = [\"J1.w\", \"J2.w\"]",
            "columns = [\"J1.w\", \"J1.w\"]",
        );
        assert!(e.contains("listed twice"), "{e}");
        let e = error_of("file = \"ref.csv\"\n", "");
        assert!(e.contains("needs `file`"), "{e}");
        let e = error_of("name = \"J2.J\"", "name = \"sd.c\"");
        assert!(e.contains("fitted twice (first at line 6)"), "{e}");
    }

    #[test]
    fn missing_sections_are_errors() {
        let e = parse("name = \"x\"\nmodel = \"m.hmc\"\n").expect_err("no parameters");
        assert!(e.message.contains("no [[parameter]]"), "{e}");
        let e = parse("model = \"m.hmc\"\n").expect_err("no name");
        assert!(e.message.contains("name"), "{e}");
    }
}
