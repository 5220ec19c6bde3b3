//! `SimResult`: the trajectories of one simulation, as written to result files.

/// Whether a column varies in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColumnKind {
    /// A parameter or constant: the same in every row.
    Parameter,
    /// A time-varying variable (including aliases and discrete variables).
    #[default]
    Variable,
}

/// A column whose values are those of an earlier column, or their negation (an alias that
/// alias elimination merged with `a = b` or `a = -b`). Result files may store such a column
/// once (MAT v4 `dataInfo` with a negative index for a negated alias).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Repeat {
    /// Index of the column repeated, always smaller than the repeating column's own.
    pub of: usize,
    /// Whether the values are negated.
    pub negated: bool,
}

/// One result column.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Column {
    /// Dotted Modelica name.
    pub name: String,
    /// Unit of the column's own declaration, if declared.
    pub unit: Option<String>,
    /// Description string of the column's own declaration, if any.
    pub description: Option<String>,
    /// Parameter or variable.
    pub kind: ColumnKind,
    /// Set when the values repeat an earlier column up to sign.
    pub repeats: Option<Repeat>,
}

impl Column {
    /// The column's label for axes and file headers: `name [unit]`, or `name` without a unit.
    pub fn label(&self) -> String {
        match self.unit.as_deref().filter(|u| !u.is_empty()) {
            Some(u) => format!("{} [{u}]", self.name),
            None => self.name.clone(),
        }
    }

    /// The MAT `description` text (Dymola's convention): `description [unit]`, either part
    /// left out when it is unknown.
    pub fn described(&self) -> String {
        let d = self.description.as_deref().unwrap_or("").trim();
        match self.unit.as_deref().filter(|u| !u.is_empty()) {
            Some(u) if d.is_empty() => format!("[{u}]"),
            Some(u) => format!("{d} [{u}]"),
            None => d.to_string(),
        }
    }
}

/// Solver statistics of one run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimStats {
    /// Internal IDA steps.
    pub steps: u64,
    /// Residual evaluations (IDA's count plus the runtime's own).
    pub residual_evals: u64,
    /// Jacobian evaluations.
    pub jacobian_evals: u64,
    /// Events handled (time and state).
    pub events: u64,
    /// IDA's corrector (Newton) iterations that failed to converge, each retried with a
    /// smaller step.
    pub corrector_failures: u64,
    /// IDA's steps rejected by the local error test.
    pub error_test_failures: u64,
    /// Wall time of initialization, seconds.
    pub init_seconds: f64,
    /// Wall time of integration, seconds.
    pub integration_seconds: f64,
}

/// A variable found outside its `min`/`max` attribute (or an Integer outside the Integer
/// range) during a run: a warning, given once per variable at the first time seen.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundViolation {
    /// The variable.
    pub name: String,
    /// When its value was first seen outside.
    pub time: f64,
    /// That value.
    pub value: f64,
    /// Below `min` (else above `max`).
    pub below: bool,
    /// The bound it crossed.
    pub limit: f64,
    /// Its declaration.
    pub loc: hmcc_lang::Loc,
}

impl std::fmt::Display for BoundViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (side, attr) = if self.below {
            ("below", "min")
        } else {
            ("above", "max")
        };
        write!(
            f,
            "`{}` = {} at time {} is {side} its {attr} = {} (reported once per variable)",
            self.name, self.value, self.time, self.limit
        )
    }
}

/// Trajectories on the output grid, with two rows (before, after) at each event instant.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimResult {
    /// Model name.
    pub model: String,
    /// Columns (time excluded).
    pub columns: Vec<Column>,
    /// Time of each row, non-decreasing (event instants appear twice).
    pub time: Vec<f64>,
    /// `data[row][column]`.
    pub data: Vec<Vec<f64>>,
    /// Event instants.
    pub event_times: Vec<f64>,
    /// Statistics.
    pub stats: SimStats,
    /// Variables seen outside their `min`/`max` (warnings).
    pub bound_violations: Vec<BoundViolation>,
    /// Set when a `terminate(message)` ended the run: the time and the message.
    pub terminated: Option<(f64, String)>,
}

impl SimResult {
    /// Index of a column by name.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c.name == name)
    }

    /// The trajectory of one column.
    pub fn series(&self, name: &str) -> Option<Vec<f64>> {
        let c = self.column(name)?;
        Some(self.data.iter().map(|r| r[c]).collect())
    }
}
