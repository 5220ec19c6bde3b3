//! `DaeSystem`: the lean, index-1 system handed to the runtime.
//!
//! Contract with the runtime:
//! - `variables` is the one variable table; every `Expr::Var(i)` / `Expr::Pre(i)` indexes it.
//!   `Expr::Der(Var(i))` occurs only for `i` whose role is `State`.
//! - IDA carries `unknowns` (y, with y' for the differential ones); `residuals` has the same length.
//! - `assignments` compute `Observed` variables explicitly, in order, from t, y, y', parameters,
//!   discrete values and held conditions; they are evaluated before the residuals.
//! - `Expr::Cond(k)` is the held truth value of `conditions[k]`. It changes only at events.
//! - `discrete_equations` define Boolean, Integer and discrete Real variables outside `when`,
//!   sorted so each uses only values computed before it (or `pre` values).
//! - No matching, BLT or graph data lives here; that goes in the structural report.
//! - Variables whose name starts with `$` are internal (the dummy state of a model without
//!   unknowns, which IDA needs) and are not written to results.

use crate::expr::{Expr, Table, VarId};
use crate::flat::{AnnotationValue, Assertion, Experiment, ScalarType, WhenClause};
use hmcc_lang::Loc;
use indexmap::IndexMap;

/// What the runtime does with a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum VarRole {
    /// In IDA's y, with its derivative in y' (id 1).
    State,
    /// In IDA's y without a derivative (id 0), solved with the residuals.
    Algebraic,
    /// Computed by an assignment.
    Observed,
    /// Changes only at events (Boolean, Integer, discrete Real).
    Discrete,
    /// Fixed during a run; its value is `start`.
    Parameter,
}

/// One variable of the DAE.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DaeVariable {
    /// Dotted name (`der(x)` for dummy derivatives).
    pub name: String,
    /// Role.
    pub role: VarRole,
    /// Scalar type.
    pub ty: ScalarType,
    /// Start value (a parameter's value).
    pub start: f64,
    /// Nominal magnitude, for tolerances and scaling.
    pub nominal: f64,
    /// Unit, if declared.
    pub unit: Option<String>,
    /// Description string of the declaration, if any.
    pub description: Option<String>,
    /// Position of the declaration in the flat model (derivative variables come after every
    /// declared one); result columns are listed in this order.
    pub declared: usize,
}

/// One entry of IDA's unknown vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Unknown {
    /// The variable.
    pub var: VarId,
    /// True if its derivative appears (IDA id 1).
    pub differential: bool,
}

/// A residual `expr = 0` with where it came from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Residual {
    /// Must be zero.
    pub expr: Expr,
    /// Human-readable equation, for error messages (`J1.J * der(J1.w) = ...`).
    pub text: String,
    /// Source location.
    pub loc: Loc,
}

/// `var := expr`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Assignment {
    /// Target.
    pub var: VarId,
    /// Value.
    pub expr: Expr,
}

/// How a condition's changes are found.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum ConditionKind {
    /// A state event: the indicator crosses zero.
    State,
    /// A time event at the time given by the expression (parameters only).
    Time(Expr),
    /// `sample(start, interval)`: true at each instant `start + k*interval`.
    Sample {
        /// First instant.
        start: Expr,
        /// Period.
        interval: Expr,
    },
}

/// A relation outside `noEvent`, held constant between events.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Condition {
    /// The relation, evaluated with current values at events (no `Cond` inside).
    pub relation: Expr,
    /// Zero-crossing function: changes sign exactly where the relation flips.
    pub indicator: Expr,
    /// State or time event.
    pub kind: ConditionKind,
    /// Text of the relation for messages (`clutch1.w_rel > 0`).
    pub text: String,
}

impl Condition {
    /// True for a value condition: its relation is a call of a discontinuous built-in
    /// (`floor(x)`, `sign(x)`, ...) whose value, not its truth, is held between events.
    pub fn holds_value(&self) -> bool {
        matches!(&self.relation, Expr::Call(f, _) if f.is_discontinuous())
    }
}

/// `name = scale * var + offset` for an eliminated variable (`var = None`: a constant, such as
/// a structural parameter folded into the equations). The unit and description are the
/// eliminated variable's own: they differ from the representative's when a scale converts
/// between units (`n = 30/pi * w`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Alias {
    /// Dotted name of the eliminated variable.
    pub name: String,
    /// The representative it follows.
    pub var: Option<VarId>,
    /// Factor (1 or -1 for aliases).
    pub scale: f64,
    /// Offset (the constant for `a = const`).
    pub offset: f64,
    /// Unit of the eliminated variable, if declared.
    pub unit: Option<String>,
    /// Description string of the eliminated variable, if any.
    pub description: Option<String>,
    /// Position of the declaration in the flat model.
    pub declared: usize,
}

/// Smallest value of an Integer (a 32-bit two's complement integer, as in Modelica tools).
pub const INTEGER_MIN: f64 = -2_147_483_648.0;
/// Largest value of an Integer.
pub const INTEGER_MAX: f64 = 2_147_483_647.0;

/// The `min` and `max` attributes of one variable, which a run checks after each step (a
/// violation is a warning, once per variable). An Integer without them has the Integer range.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VarBounds {
    /// The declared variable (an alias too).
    pub name: String,
    /// Its value in terms of the system's variables.
    pub value: Expr,
    /// Lower bound, if any.
    pub min: Option<Expr>,
    /// Upper bound, if any.
    pub max: Option<Expr>,
    /// The declaration.
    pub loc: Loc,
}

/// The lowered system.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct DaeSystem {
    /// Model name.
    pub name: String,
    /// Variable table.
    pub variables: Vec<DaeVariable>,
    /// Bindings of dependent parameters (`parameter Real tau0 = mu*fn;`), in evaluation order;
    /// evaluated once before each run from the free parameters' values.
    pub parameter_bindings: Vec<Assignment>,
    /// IDA's unknowns.
    pub unknowns: Vec<Unknown>,
    /// Residuals, one per unknown.
    pub residuals: Vec<Residual>,
    /// Explicit assignments of observed variables, in evaluation order.
    pub assignments: Vec<Assignment>,
    /// Event conditions.
    pub conditions: Vec<Condition>,
    /// Definitions of discrete variables outside `when`, in evaluation order.
    pub discrete_equations: Vec<Assignment>,
    /// `when` clauses (variable indices into `variables`).
    pub when_clauses: Vec<WhenClause>,
    /// Extra equations of the initial system (`initial equation`s and fixed start values),
    /// residual form; with `residuals` they determine y and y' at the start.
    pub initial_equations: Vec<Residual>,
    /// Assertions checked after each step.
    pub assertions: Vec<Assertion>,
    /// `min`/`max` attributes (and the Integer range) to watch during a run.
    pub bounds: Vec<VarBounds>,
    /// Eliminated variables, for output.
    pub aliases: Vec<Alias>,
    /// Interpolation tables.
    pub tables: Vec<Table>,
    /// User-defined functions and the derivative functions the runtime needs: every
    /// `Expr::Fn` refers to one, and so does its next derivative.
    pub functions: crate::function::Functions,
    /// Simulation defaults.
    pub experiment: Experiment,
    /// The `__hmc(...)` vendor annotation of the model.
    pub vendor_annotation: IndexMap<String, AnnotationValue>,
}

/// Name of the internal state added to a model that has no unknowns for IDA to carry.
pub const DUMMY_STATE: &str = "$dummy";

impl DaeSystem {
    /// Index of a variable by name.
    pub fn var_id(&self, name: &str) -> Option<VarId> {
        self.variables.iter().position(|v| v.name == name)
    }
}
