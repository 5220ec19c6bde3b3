//! Study description: the TOML file format (`studies/*.toml`, documented in `study/README.md`),
//! the same description filled in from command-line flags, and its validation.
//!
//! Contract: [`StudySpec`] is the raw, serde-readable description (what the file or the flags
//! say); [`Study::from_spec`] validates it into a [`Study`] whose factors are placed on the
//! array without confounding, whose levels fit the array and whose metrics are parsed. Error
//! messages name the offending field. Relative model paths in a file are resolved against the
//! file's folder by [`Study::from_file`].

use crate::arrays::{interaction_label, Design, OrthogonalArray};
use crate::error::StudyError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// Raw study description, as read from TOML or filled by the CLI from flags.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudySpec {
    /// Study name used in report titles (default: the file stem or `study`).
    #[serde(default)]
    pub name: Option<String>,
    /// Path of the `.hmc` model.
    pub model: String,
    /// Model class to simulate when the file holds several (optional).
    #[serde(default)]
    pub class: Option<String>,
    /// Orthogonal array name, e.g. `L16`.
    pub array: String,
    /// Factors, in order (`[[factor]]` tables).
    #[serde(default, rename = "factor")]
    pub factors: Vec<FactorSpec>,
    /// Two-factor interactions such as `A×B`, `AxB` or `A*B`.
    #[serde(default)]
    pub interactions: Vec<String>,
    /// Responses, most important first (`[[response]]` tables).
    #[serde(default, rename = "response")]
    pub responses: Vec<ResponseSpec>,
    /// Simulations per array row (default 1).
    #[serde(default)]
    pub repeats: Option<usize>,
    /// Simulation settings applied to every run.
    #[serde(default)]
    pub simulation: SimulationSpec,
    /// Analysis settings.
    #[serde(default)]
    pub analysis: AnalysisSpec,
    /// Shift-quality metric settings that override the model's `shiftQuality` annotation.
    #[serde(default)]
    pub shift_quality: ShiftQualitySettings,
}

/// Shift-quality settings of a study (`[shift_quality]`); `None` keeps the model's
/// annotation value. See docs/metrics.md.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShiftQualitySettings {
    /// Settle rule of the switching time: `first` or `stay`.
    #[serde(default)]
    pub settle: Option<String>,
    /// Speed the speed metrics read: `shaft` or `body`.
    #[serde(default)]
    pub signal: Option<String>,
    /// Cut-off of the jerk filter for `impact_strength`, Hz.
    #[serde(default)]
    pub filter_hz: Option<f64>,
    /// Cut-off of the second jerk filter for `impact_strength_low`, Hz.
    #[serde(default)]
    pub low_filter_hz: Option<f64>,
    /// Instant the switching time is counted from, s (`timeOrigin`), e.g. the earliest level
    /// of the study's command times, so that every run is timed from the same instant.
    #[serde(default)]
    pub time_origin: Option<f64>,
}

impl ShiftQualitySettings {
    /// Checks the keywords and that the cut-offs are positive.
    pub fn validate(&self) -> Result<(), StudyError> {
        if let Some(s) = self.settle.as_deref() {
            if s != "first" && s != "stay" {
                return Err(StudyError::Spec(format!(
                    "shift_quality.settle = '{s}' must be 'first' or 'stay'"
                )));
            }
        }
        if let Some(s) = self.signal.as_deref() {
            if s != "shaft" && s != "body" {
                return Err(StudyError::Spec(format!(
                    "shift_quality.signal = '{s}' must be 'shaft' or 'body'"
                )));
            }
        }
        for (k, v) in [
            ("filter_hz", self.filter_hz),
            ("low_filter_hz", self.low_filter_hz),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    return Err(StudyError::Spec(format!(
                        "shift_quality.{k} = {v} must be a positive number of Hz"
                    )));
                }
            }
        }
        if let Some(t) = self.time_origin {
            if !t.is_finite() {
                return Err(StudyError::Spec(format!(
                    "shift_quality.time_origin = {t} must be a finite time in s"
                )));
            }
        }
        Ok(())
    }
}

/// One factor: a model parameter and its value at each level.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FactorSpec {
    /// Short name used in labels (`A`).
    pub name: String,
    /// Model parameter set by this factor (`tC1`, or a dotted path).
    pub parameter: String,
    /// Parameter value at level 1, 2 (, 3).
    pub levels: Vec<f64>,
    /// 1-based array column (default: automatic assignment).
    #[serde(default)]
    pub column: Option<usize>,
    /// Unit shown in reports (optional).
    #[serde(default)]
    pub unit: Option<String>,
}

/// One response: a named metric of a simulation result and its goal.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResponseSpec {
    /// Name used in tables and CSV columns (`delta`).
    pub name: String,
    /// Metric, see [`Metric::parse`].
    pub metric: String,
    /// `smaller` or `larger` (is better); default `smaller`.
    #[serde(default)]
    pub goal: Option<String>,
    /// Weight in the comprehensive optimum (default 1).
    #[serde(default)]
    pub weight: Option<f64>,
    /// Unit shown in reports (optional).
    #[serde(default)]
    pub unit: Option<String>,
}

/// Simulation settings shared by all runs; `None` keeps the model's own experiment values.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// Start time in s.
    #[serde(default)]
    pub start_time: Option<f64>,
    /// Stop time in s.
    #[serde(default)]
    pub stop_time: Option<f64>,
    /// Output interval in s.
    #[serde(default)]
    pub output_interval: Option<f64>,
    /// Relative tolerance.
    #[serde(default)]
    pub rtol: Option<f64>,
    /// Absolute tolerance.
    #[serde(default)]
    pub atol: Option<f64>,
    /// Parameter values fixed for every run (not factors).
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
}

/// Analysis settings as written in the file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AnalysisSpec {
    /// `all` (default: empty columns plus repeats), `empty` (empty columns, on row means) or
    /// `pure` (repeats only).
    #[serde(default)]
    pub error: Option<String>,
    /// `none` (default), `auto` (pool effects whose MS is below the error MS) or a list of
    /// effect labels to pool.
    #[serde(default)]
    pub pool: Option<PoolSpec>,
}

/// Pooling as written in the file: a keyword or a list of effect labels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PoolSpec {
    /// `none` or `auto`.
    Keyword(String),
    /// Effect labels such as `["B", "A×B"]`.
    List(Vec<String>),
}

/// Whether smaller or larger values of a response are better.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Goal {
    /// Smaller is better.
    Smaller,
    /// Larger is better.
    Larger,
}

impl Goal {
    /// True when `a` is strictly better than `b`.
    pub fn better(self, a: f64, b: f64) -> bool {
        match self {
            Goal::Smaller => a < b,
            Goal::Larger => a > b,
        }
    }

    /// `smaller` or `larger`.
    pub fn as_str(self) -> &'static str {
        match self {
            Goal::Smaller => "smaller",
            Goal::Larger => "larger",
        }
    }
}

/// What is measured on a simulation result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Metric {
    /// Output-shaft velocity drop δ as a fraction (paper Eq. 10).
    VelocityDrop,
    /// Dynamic load coefficient γ (paper Eq. 11).
    DynamicLoadCoefficient,
    /// Impact strength (jerk) J in m/s³ (paper Eq. 12).
    ImpactStrength,
    /// Impact strength at the second, lower jerk-filter cut-off, m/s³.
    ImpactStrengthLow,
    /// Switching time in s.
    SwitchingTime,
    /// Maximum of a variable over the run.
    Max(String),
    /// Minimum of a variable over the run.
    Min(String),
    /// Final value of a variable.
    Final(String),
    /// Time average of a variable over `[t0, t1]`.
    Mean {
        /// Variable name.
        var: String,
        /// Window start in s.
        t0: f64,
        /// Window end in s.
        t1: f64,
    },
}

impl Metric {
    /// Parses `velocity_drop`, `dynamic_load_coefficient`, `impact_strength`,
    /// `impact_strength_low`, `switching_time`, `max(var)`, `min(var)`, `final(var)` or `mean(var, t0, t1)`.
    pub fn parse(text: &str) -> Result<Metric, StudyError> {
        let t = text.trim();
        match t {
            "velocity_drop" => return Ok(Metric::VelocityDrop),
            "dynamic_load_coefficient" => return Ok(Metric::DynamicLoadCoefficient),
            "impact_strength" => return Ok(Metric::ImpactStrength),
            "impact_strength_low" => return Ok(Metric::ImpactStrengthLow),
            "switching_time" => return Ok(Metric::SwitchingTime),
            _ => {}
        }
        let bad = |why: &str| {
            StudyError::Spec(format!(
                "metric '{t}': {why}; expected velocity_drop, dynamic_load_coefficient, impact_strength, impact_strength_low, switching_time, max(var), min(var), final(var) or mean(var, t0, t1)"
            ))
        };
        let open = t.find('(').ok_or_else(|| bad("unknown metric"))?;
        if !t.ends_with(')') {
            return Err(bad("missing ')'"));
        }
        let func = t[..open].trim();
        let args: Vec<&str> = t[open + 1..t.len() - 1].split(',').map(str::trim).collect();
        let var = args.first().copied().unwrap_or("");
        if var.is_empty() {
            return Err(bad("missing variable name"));
        }
        let one = |m: Metric| {
            if args.len() == 1 {
                Ok(m)
            } else {
                Err(bad("takes exactly one argument"))
            }
        };
        match func {
            "max" => one(Metric::Max(var.to_string())),
            "min" => one(Metric::Min(var.to_string())),
            "final" => one(Metric::Final(var.to_string())),
            "mean" => {
                if args.len() != 3 {
                    return Err(bad("mean takes a variable and two times"));
                }
                let num = |s: &str| {
                    s.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| bad(&format!("'{s}' is not a number")))
                };
                let (t0, t1) = (num(args[1])?, num(args[2])?);
                if t1 <= t0 {
                    return Err(bad("the window end must be after its start"));
                }
                Ok(Metric::Mean {
                    var: var.to_string(),
                    t0,
                    t1,
                })
            }
            _ => Err(bad("unknown function")),
        }
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Metric::VelocityDrop => write!(f, "velocity_drop"),
            Metric::DynamicLoadCoefficient => write!(f, "dynamic_load_coefficient"),
            Metric::ImpactStrength => write!(f, "impact_strength"),
            Metric::ImpactStrengthLow => write!(f, "impact_strength_low"),
            Metric::SwitchingTime => write!(f, "switching_time"),
            Metric::Max(v) => write!(f, "max({v})"),
            Metric::Min(v) => write!(f, "min({v})"),
            Metric::Final(v) => write!(f, "final({v})"),
            Metric::Mean { var, t0, t1 } => write!(f, "mean({var}, {t0}, {t1})"),
        }
    }
}

/// A validated factor.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Factor {
    /// Short name (`A`).
    pub name: String,
    /// Model parameter.
    pub parameter: String,
    /// Value per level (index 0 = level 1).
    pub levels: Vec<f64>,
    /// 1-based array column.
    pub column: usize,
    /// Unit for reports.
    pub unit: Option<String>,
}

/// A validated response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Response {
    /// Name (`delta`).
    pub name: String,
    /// Metric.
    pub metric: Metric,
    /// Goal.
    pub goal: Goal,
    /// Weight in the comprehensive optimum.
    pub weight: f64,
    /// Unit for reports.
    pub unit: Option<String>,
}

/// A validated study.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// Name for report titles.
    pub name: String,
    /// Model path (resolved against the study file's folder when read from a file).
    pub model: PathBuf,
    /// Model class, when given.
    pub class: Option<String>,
    /// Array with factors and interactions placed.
    pub design: Design,
    /// Factors in declaration order (same order as the design's).
    pub factors: Vec<Factor>,
    /// Responses, most important first.
    pub responses: Vec<Response>,
    /// Simulations per row.
    pub repeats: usize,
    /// Simulation settings for every run.
    pub simulation: SimulationSpec,
    /// ANOVA error term.
    pub error_term: crate::anova::ErrorTerm,
    /// ANOVA pooling.
    pub pooling: crate::anova::Pooling,
    /// Shift-quality settings that override the model's annotation.
    pub shift_quality: ShiftQualitySettings,
}

/// One simulation to perform: an array row, a repeat and the parameter values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunPlan {
    /// 0-based index over rows × repeats (row-major: all repeats of row 1 first).
    pub index: usize,
    /// 1-based array row.
    pub row: usize,
    /// 1-based repeat.
    pub repeat: usize,
    /// Levels (1-based) of the factors in declaration order.
    pub levels: Vec<u8>,
    /// Parameter name → value: factors first, then the fixed simulation parameters.
    pub params: Vec<(String, f64)>,
}

/// The most repeats of each array row a study may ask for (the runs of a study are planned,
/// listed and held in memory at once).
pub const MAX_REPEATS: usize = 1_000;

/// Checks that a study name can name the report directory `<name>_results` beside the study
/// file: letters, digits, `_`, `-`, `.` and spaces, not starting with `.` or a space, at most
/// 100 characters. A name with a path separator or `..` would put the report elsewhere.
fn check_study_name(name: &str) -> Result<(), String> {
    let ok_char = |c: char| c.is_alphanumeric() || matches!(c, '_' | '-' | '.' | ' ');
    if name.is_empty()
        || name.chars().count() > 100
        || name.starts_with(['.', ' '])
        || !name.chars().all(ok_char)
    {
        return Err(format!(
            "'name' = {name:?} must be 1 to 100 letters, digits, '_', '-', '.' or spaces, not \
             starting with '.' or a space (it names the report directory <name>_results, so it \
             cannot hold a path)"
        ));
    }
    Ok(())
}

impl Study {
    /// Reads and validates a study file; a relative `model` path is taken relative to the
    /// file's folder, and the default name is the file stem.
    pub fn from_file(path: &Path) -> Result<Study, StudyError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| StudyError::Io(format!("cannot read {}: {e}", path.display())))?;
        let mut spec = StudySpec::from_toml(&text)?;
        if spec.name.is_none() {
            spec.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        let mut study = Study::from_spec(&spec)?;
        if study.model.is_relative() {
            if let Some(dir) = path.parent() {
                study.model = dir.join(&study.model);
            }
        }
        Ok(study)
    }

    /// Validates a raw description (from a file or from flags).
    pub fn from_spec(spec: &StudySpec) -> Result<Study, StudyError> {
        let spec_err = |m: String| StudyError::Spec(m);
        if spec.model.trim().is_empty() {
            return Err(spec_err("'model' must name the .hmc model file".into()));
        }
        let array = OrthogonalArray::by_name(&spec.array)?;
        if spec.factors.is_empty() {
            return Err(spec_err("at least one [[factor]] is needed".into()));
        }
        let levels = array.levels() as usize;
        for f in &spec.factors {
            if !valid_name(&f.name) {
                return Err(spec_err(format!(
                    "factor name '{}' must be letters, digits or '_' (starting with a letter)",
                    f.name
                )));
            }
            if f.parameter.trim().is_empty() {
                return Err(spec_err(format!(
                    "factor '{}' has an empty 'parameter'",
                    f.name
                )));
            }
            if f.levels.len() != levels {
                return Err(spec_err(format!(
                    "factor '{}' has {} level values, but {} is a {levels}-level array",
                    f.name,
                    f.levels.len(),
                    array.long_name()
                )));
            }
            if f.levels.iter().any(|v| !v.is_finite()) {
                return Err(spec_err(format!(
                    "factor '{}' has a non-finite level value",
                    f.name
                )));
            }
        }
        let names: Vec<String> = spec.factors.iter().map(|f| f.name.clone()).collect();
        for (i, f) in spec.factors.iter().enumerate() {
            if spec.factors[..i].iter().any(|g| g.parameter == f.parameter) {
                return Err(spec_err(format!(
                    "parameter '{}' is set by two factors",
                    f.parameter
                )));
            }
        }
        let mut pairs = Vec::new();
        for text in &spec.interactions {
            let (a, b) = parse_interaction(text, &names)?;
            if pairs.contains(&(a, b)) || pairs.contains(&(b, a)) {
                return Err(spec_err(format!("interaction '{text}' is listed twice")));
            }
            pairs.push((a, b));
        }
        let placement: Vec<(String, Option<usize>)> = spec
            .factors
            .iter()
            .map(|f| (f.name.clone(), f.column))
            .collect();
        let design = Design::new(array, &placement, &pairs)?;
        let factors: Vec<Factor> = spec
            .factors
            .iter()
            .zip(design.factor_columns())
            .map(|(f, &column)| Factor {
                name: f.name.clone(),
                parameter: f.parameter.clone(),
                levels: f.levels.clone(),
                column,
                unit: f.unit.clone(),
            })
            .collect();
        if spec.responses.is_empty() {
            return Err(spec_err("at least one [[response]] is needed".into()));
        }
        let mut responses = Vec::new();
        for r in &spec.responses {
            if !valid_name(&r.name) {
                return Err(spec_err(format!(
                    "response name '{}' must be letters, digits or '_' (starting with a letter)",
                    r.name
                )));
            }
            if responses.iter().any(|x: &Response| x.name == r.name) || r.name == "run" {
                return Err(spec_err(format!(
                    "response name '{}' is used twice or reserved",
                    r.name
                )));
            }
            let goal = match r.goal.as_deref().map(str::trim) {
                None | Some("smaller") => Goal::Smaller,
                Some("larger") => Goal::Larger,
                Some(other) => {
                    return Err(spec_err(format!(
                        "response '{}': goal '{other}' must be 'smaller' or 'larger'",
                        r.name
                    )))
                }
            };
            let weight = r.weight.unwrap_or(1.0);
            if !(weight.is_finite() && weight > 0.0) {
                return Err(spec_err(format!(
                    "response '{}': weight must be a positive number",
                    r.name
                )));
            }
            let metric = Metric::parse(&r.metric)
                .map_err(|e| spec_err(format!("response '{}': {e}", r.name)))?;
            responses.push(Response {
                name: r.name.clone(),
                metric,
                goal,
                weight,
                unit: r.unit.clone(),
            });
        }
        spec.shift_quality.validate()?;
        let repeats = spec.repeats.unwrap_or(1);
        if repeats == 0 {
            return Err(spec_err("'repeats' must be at least 1".into()));
        }
        if repeats > MAX_REPEATS {
            return Err(spec_err(format!(
                "'repeats' = {repeats} is more than the {MAX_REPEATS} repeats a study may have"
            )));
        }
        if let Some(name) = &spec.name {
            check_study_name(name).map_err(spec_err)?;
        }
        let sim = &spec.simulation;
        for (what, v) in [
            ("start_time", sim.start_time),
            ("stop_time", sim.stop_time),
            ("output_interval", sim.output_interval),
            ("rtol", sim.rtol),
            ("atol", sim.atol),
        ] {
            if let Some(v) = v {
                let positive_needed = what != "start_time";
                if !v.is_finite() || (positive_needed && v <= 0.0) {
                    return Err(spec_err(format!("simulation.{what} = {v} is not valid")));
                }
            }
        }
        if let (Some(a), Some(b)) = (sim.start_time, sim.stop_time) {
            if b <= a {
                return Err(spec_err(
                    "simulation.stop_time must exceed start_time".into(),
                ));
            }
        }
        for p in sim.parameters.keys() {
            if factors.iter().any(|f| &f.parameter == p) {
                return Err(spec_err(format!(
                    "parameter '{p}' is both a factor and fixed in [simulation.parameters]"
                )));
            }
        }
        let error_term = match spec.analysis.error.as_deref() {
            None | Some("all") => crate::anova::ErrorTerm::All,
            Some("empty") => crate::anova::ErrorTerm::Empty,
            Some("pure") => crate::anova::ErrorTerm::Pure,
            Some(other) => {
                return Err(spec_err(format!(
                    "analysis.error = '{other}' must be 'all', 'empty' or 'pure'"
                )))
            }
        };
        let pooling = match &spec.analysis.pool {
            None => crate::anova::Pooling::None,
            Some(PoolSpec::Keyword(k)) if k == "none" => crate::anova::Pooling::None,
            Some(PoolSpec::Keyword(k)) if k == "auto" => crate::anova::Pooling::Auto,
            Some(PoolSpec::Keyword(k)) => {
                return Err(spec_err(format!(
                    "analysis.pool = '{k}' must be 'none', 'auto' or a list of effects"
                )))
            }
            Some(PoolSpec::List(list)) => {
                let mut labels = Vec::new();
                for item in list {
                    let label = if let Some(i) = names.iter().position(|n| n == item.trim()) {
                        names[i].clone()
                    } else {
                        let (a, b) = parse_interaction(item, &names)?;
                        let found = design.effects().iter().find(|e| {
                            e.label == interaction_label(&names[a], &names[b])
                                || e.label == interaction_label(&names[b], &names[a])
                        });
                        match found {
                            Some(e) => e.label.clone(),
                            None => {
                                return Err(spec_err(format!(
                                    "analysis.pool: '{item}' is not an interaction of the study"
                                )))
                            }
                        }
                    };
                    labels.push(label);
                }
                crate::anova::Pooling::List(labels)
            }
        };
        Ok(Study {
            name: spec.name.clone().unwrap_or_else(|| "study".to_string()),
            model: PathBuf::from(&spec.model),
            class: spec.class.clone(),
            design,
            factors,
            responses,
            repeats,
            simulation: spec.simulation.clone(),
            error_term,
            pooling,
            shift_quality: spec.shift_quality.clone(),
        })
    }

    /// Number of array rows.
    pub fn rows(&self) -> usize {
        self.design.array().runs()
    }

    /// Factor levels (1-based) of 0-based `row`.
    pub fn row_levels(&self, row: usize) -> Vec<u8> {
        (0..self.factors.len())
            .map(|f| self.design.factor_level(row, f).unwrap_or(1))
            .collect()
    }

    /// Parameter values of 0-based `row`: the factors, then the fixed parameters.
    pub fn row_params(&self, row: usize) -> Vec<(String, f64)> {
        let mut params: Vec<(String, f64)> = self
            .factors
            .iter()
            .zip(self.row_levels(row))
            .map(|(f, l)| {
                (
                    f.parameter.clone(),
                    f.levels[(l as usize).saturating_sub(1)],
                )
            })
            .collect();
        params.extend(
            self.simulation
                .parameters
                .iter()
                .map(|(k, v)| (k.clone(), *v)),
        );
        params
    }

    /// Every simulation of the study, rows × repeats.
    pub fn runs(&self) -> Vec<RunPlan> {
        let mut plans = Vec::with_capacity(self.rows() * self.repeats);
        for row in 0..self.rows() {
            for repeat in 0..self.repeats {
                plans.push(RunPlan {
                    index: plans.len(),
                    row: row + 1,
                    repeat: repeat + 1,
                    levels: self.row_levels(row),
                    params: self.row_params(row),
                });
            }
        }
        plans
    }

    /// Code such as `A1D1C1B2` for factor levels given in declaration order, listing the
    /// factors in `order` (indices) or in declaration order when `order` is empty.
    pub fn level_code(&self, levels: &[usize], order: &[usize]) -> String {
        let idx: Vec<usize> = if order.is_empty() {
            (0..self.factors.len()).collect()
        } else {
            order.to_vec()
        };
        idx.iter()
            .filter_map(|&i| Some(format!("{}{}", self.factors.get(i)?.name, levels.get(i)?)))
            .collect()
    }
}

impl StudySpec {
    /// Parses the TOML text of a study file (no validation beyond the field types).
    pub fn from_toml(text: &str) -> Result<StudySpec, StudyError> {
        toml::from_str(text).map_err(|e| StudyError::Toml(e.to_string()))
    }

    /// The description as study-file TOML (e.g. to save a study built from flags).
    pub fn to_toml(&self) -> Result<String, StudyError> {
        toml::to_string(self).map_err(|e| StudyError::Toml(e.to_string()))
    }
}

fn valid_name(name: &str) -> bool {
    let mut chars = name.chars();
    matches!(chars.next(), Some(c) if c.is_alphabetic())
        && chars.all(|c| c.is_alphanumeric() || c == '_')
}

/// Splits an interaction such as `A×B`, `A x B`, `AxB` or `A*B` into two indices of `names`.
pub fn parse_interaction(text: &str, names: &[String]) -> Result<(usize, usize), StudyError> {
    let t = text.trim();
    let find = |s: &str| names.iter().position(|n| n == s.trim());
    let mut candidates: Vec<(usize, usize)> = Vec::new();
    for (pos, ch) in t.char_indices() {
        if matches!(ch, '×' | '*' | 'x' | 'X') {
            let (left, right) = (&t[..pos], &t[pos + ch.len_utf8()..]);
            if let (Some(a), Some(b)) = (find(left), find(right)) {
                candidates.push((a, b));
            }
        }
    }
    match candidates.as_slice() {
        [(a, b)] if a != b => Ok((*a, *b)),
        [(a, _)] => Err(StudyError::Spec(format!(
            "interaction '{t}': factor '{}' cannot interact with itself",
            names[*a]
        ))),
        [] => Err(StudyError::Spec(format!(
            "interaction '{t}' must be two factor names joined by '×', 'x' or '*' (factors: {})",
            names.join(", ")
        ))),
        _ => Err(StudyError::Spec(format!(
            "interaction '{t}' is ambiguous: write it with '×' or '*'"
        ))),
    }
}

/// Parses a factor flag `NAME=PARAMETER:V1,V2[,V3][@COLUMN]`, e.g. `A=tC1:19.5,20@1`.
pub fn parse_factor_flag(text: &str) -> Result<FactorSpec, StudyError> {
    let bad = |why: &str| {
        StudyError::Spec(format!(
            "factor flag '{text}': {why} (expected NAME=PARAMETER:V1,V2[@COLUMN])"
        ))
    };
    let (name, rest) = text.split_once('=').ok_or_else(|| bad("missing '='"))?;
    let (parameter, values) = rest.rsplit_once(':').ok_or_else(|| bad("missing ':'"))?;
    let (values, column) = match values.split_once('@') {
        Some((v, c)) => (
            v,
            Some(
                c.trim()
                    .parse::<usize>()
                    .map_err(|_| bad("column must be a positive integer"))?,
            ),
        ),
        None => (values, None),
    };
    let levels = values
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| bad(&format!("'{v}' is not a number")))
        })
        .collect::<Result<Vec<f64>, StudyError>>()?;
    Ok(FactorSpec {
        name: name.trim().to_string(),
        parameter: parameter.trim().to_string(),
        levels,
        column,
        unit: None,
    })
}

/// Parses a response flag `NAME=METRIC[:smaller|:larger]`, e.g. `delta=velocity_drop:smaller`.
pub fn parse_response_flag(text: &str) -> Result<ResponseSpec, StudyError> {
    let (name, rest) = text.split_once('=').ok_or_else(|| {
        StudyError::Spec(format!(
            "response flag '{text}': missing '=' (expected NAME=METRIC[:smaller|:larger])"
        ))
    })?;
    let (metric, goal) = match rest.rsplit_once(':') {
        Some((m, g)) if matches!(g.trim(), "smaller" | "larger") => (m, Some(g.trim().to_string())),
        _ => (rest, None),
    };
    Ok(ResponseSpec {
        name: name.trim().to_string(),
        metric: metric.trim().to_string(),
        goal,
        weight: None,
        unit: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_parse_and_print_back() {
        for text in [
            "velocity_drop",
            "dynamic_load_coefficient",
            "impact_strength",
            "switching_time",
            "max(shaft.w)",
            "min(w)",
            "final(x)",
            "mean(w, 19, 25.5)",
        ] {
            let m = Metric::parse(text).expect(text);
            assert_eq!(Metric::parse(&m.to_string()), Ok(m));
        }
        for bad in [
            "speed",
            "max()",
            "max(a, b)",
            "mean(w, 3, 1)",
            "mean(w, x, 2)",
            "max(w",
        ] {
            assert!(Metric::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn interactions_accept_three_spellings() {
        let names: Vec<String> = ["A", "B", "x1"].iter().map(|s| s.to_string()).collect();
        assert_eq!(parse_interaction("A×B", &names), Ok((0, 1)));
        assert_eq!(parse_interaction("AxB", &names), Ok((0, 1)));
        assert_eq!(parse_interaction("B * A", &names), Ok((1, 0)));
        assert_eq!(parse_interaction("Axx1", &names), Ok((0, 2)));
        assert!(parse_interaction("A×A", &names).is_err());
        assert!(parse_interaction("A+B", &names).is_err());
    }

    #[test]
    fn flags_parse() {
        let f = parse_factor_flag("A=tC1:19.5,20@1").expect("factor");
        assert_eq!((f.name.as_str(), f.parameter.as_str()), ("A", "tC1"));
        assert_eq!((f.levels, f.column), (vec![19.5, 20.0], Some(1)));
        let r = parse_response_flag("J=mean(a.b, 1, 2):larger").expect("response");
        assert_eq!(
            (r.metric.as_str(), r.goal.as_deref()),
            ("mean(a.b, 1, 2)", Some("larger"))
        );
        assert!(parse_factor_flag("A:1,2").is_err());
    }
}
