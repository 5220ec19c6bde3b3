//! `FlatModel`: the output of flattening. Every variable is a scalar with a dotted Modelica
//! name; every equation is scalar and carries its origin and source location.
//!
//! Invariants: variable names are unique; every `Expr::Var` index is in range; parameters
//! have a `value` once flattening succeeded; `for` loops are unrolled and connections expanded.

use crate::expr::{Expr, Table, VarId};
use hmcc_lang::Loc;
use indexmap::IndexMap;
use rustc_hash::FxHasher;
use std::hash::BuildHasherDefault;

/// The variable table of a flat model: variables by dotted name, in declaration order (hashed
/// with the Fx hash: the names are many and short).
pub type VariableTable = IndexMap<String, FlatVariable, BuildHasherDefault<FxHasher>>;

/// Whether a variable varies continuously, at events only, or not at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum VarKind {
    /// A continuous-time Real unknown.
    Continuous,
    /// A discrete-time unknown: Integer or Boolean, `discrete` Real, or assigned in `when`.
    Discrete,
    /// A parameter: fixed during a simulation, may be changed with `--set`.
    Parameter,
    /// A constant.
    Constant,
}

/// The scalar type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum ScalarType {
    /// `Real`
    Real,
    /// `Integer`
    Integer,
    /// `Boolean`
    Boolean,
}

/// `input`/`output` of the top-level model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Causality {
    /// A top-level input (without a binding it is an error at simulation).
    Input,
    /// A top-level output.
    Output,
}

/// Modelica's `StateSelect`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum StateSelect {
    /// Never a state.
    Never,
    /// Avoid as a state.
    Avoid,
    /// Tool's choice.
    #[default]
    Default,
    /// Prefer as a state.
    Prefer,
    /// Always a state.
    Always,
}

impl StateSelect {
    /// The Modelica spelling (`never`, `avoid`, ...).
    pub fn name(self) -> &'static str {
        match self {
            StateSelect::Never => "never",
            StateSelect::Avoid => "avoid",
            StateSelect::Default => "default",
            StateSelect::Prefer => "prefer",
            StateSelect::Always => "always",
        }
    }
}

/// One scalar variable of the flat model.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatVariable {
    /// Dotted name such as `J1.flange_a.phi` or `table[2,1]`.
    pub name: String,
    /// Variability.
    pub kind: VarKind,
    /// Scalar type.
    pub ty: ScalarType,
    /// Top-level causality, if any.
    pub causality: Option<Causality>,
    /// Declared `flow`.
    pub flow: bool,
    /// `start` attribute.
    pub start: Option<Expr>,
    /// `fixed` attribute (`None`: the default, true for parameters, false otherwise).
    pub fixed: Option<bool>,
    /// `nominal` attribute.
    pub nominal: Option<Expr>,
    /// `min` attribute.
    pub min: Option<Expr>,
    /// `max` attribute.
    pub max: Option<Expr>,
    /// `unit` attribute.
    pub unit: Option<String>,
    /// `stateSelect` attribute.
    pub state_select: StateSelect,
    /// Binding equation (for parameters: the value expression).
    pub binding: Option<Expr>,
    /// Evaluated value of a parameter or constant.
    pub value: Option<f64>,
    /// True for parameters that decide structure (array sizes, `if` conditions, `for` ranges).
    pub structural: bool,
    /// Description string.
    pub description: Option<String>,
    /// Where it was declared.
    pub loc: Loc,
}

/// Where a flat equation came from.
#[derive(Debug, Clone, PartialEq)]
pub enum EquationOrigin {
    /// Written in the equation section of the component at this dotted path (`""` for the top level).
    Component(String),
    /// The binding of a non-parameter variable (`Real y = 2*x;`).
    Binding(String),
    /// Defines a variable assigned in an algorithm section of the component at this path.
    Algorithm(String),
    /// Equality of potentials between two connectors.
    Connection(String, String),
    /// Sum of flows of one connection set is zero (lists the flow variables).
    FlowSum(Vec<String>),
    /// An unconnected flow variable is zero.
    UnconnectedFlow(String),
}

impl std::fmt::Display for EquationOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EquationOrigin::Component(p) if p.is_empty() => write!(f, "equation"),
            EquationOrigin::Component(p) => write!(f, "equation of {p}"),
            EquationOrigin::Binding(v) => write!(f, "binding of {v}"),
            EquationOrigin::Algorithm(p) if p.is_empty() => write!(f, "algorithm"),
            EquationOrigin::Algorithm(p) => write!(f, "algorithm of {p}"),
            EquationOrigin::Connection(a, b) => write!(f, "connect({a}, {b})"),
            EquationOrigin::FlowSum(vs) => write!(f, "flow sum of {}", vs.join(", ")),
            EquationOrigin::UnconnectedFlow(v) => write!(f, "unconnected flow {v}"),
        }
    }
}

/// One scalar equation `lhs = rhs`.
#[derive(Debug, Clone, PartialEq)]
pub struct FlatEquation {
    /// Left side.
    pub lhs: Expr,
    /// Right side.
    pub rhs: Expr,
    /// What produced it.
    pub origin: EquationOrigin,
    /// Its source location (the `connect` for connection equations).
    pub loc: Loc,
}

/// One statement inside a `when` branch.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum WhenStatement {
    /// `v = expr` assigned at the event.
    Assign {
        /// The discrete variable.
        var: VarId,
        /// New value.
        value: Expr,
        /// Source.
        loc: Loc,
    },
    /// `reinit(x, expr)`.
    Reinit {
        /// The state.
        var: VarId,
        /// New value.
        value: Expr,
        /// Source.
        loc: Loc,
    },
    /// `terminate("message")`.
    Terminate {
        /// Message.
        message: String,
        /// Source.
        loc: Loc,
    },
    /// `assert(cond, "message")` inside a when.
    Assert(Assertion),
}

/// One branch `when cond then ...` (or `elsewhen`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WhenBranch {
    /// The triggering condition (fires when it becomes true).
    pub condition: Expr,
    /// What happens.
    pub statements: Vec<WhenStatement>,
}

/// A `when ... elsewhen ... end when` clause.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WhenClause {
    /// Branches in priority order.
    pub branches: Vec<WhenBranch>,
    /// Source of the clause.
    pub loc: Loc,
}

/// `assert(condition, message)` checked during simulation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Assertion {
    /// Must hold.
    pub condition: Expr,
    /// Message when it fails.
    pub message: String,
    /// Source.
    pub loc: Loc,
}

/// A literal value inside a vendor annotation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum AnnotationValue {
    /// A number.
    Number(f64),
    /// A string.
    String(String),
    /// A Boolean.
    Bool(bool),
    /// A nested record such as `shiftQuality(...)`.
    Record(IndexMap<String, AnnotationValue>),
}

/// The `experiment(...)` annotation.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Experiment {
    /// StartTime.
    pub start_time: Option<f64>,
    /// StopTime.
    pub stop_time: Option<f64>,
    /// Tolerance.
    pub tolerance: Option<f64>,
    /// Interval.
    pub interval: Option<f64>,
}

/// The flattened model.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlatModel {
    /// Dotted name of the model class.
    pub name: String,
    /// All scalar variables, parameters and constants, in declaration order.
    pub variables: VariableTable,
    /// Continuous and discrete equations (not `when`).
    pub equations: Vec<FlatEquation>,
    /// `initial equation` sections.
    pub initial_equations: Vec<FlatEquation>,
    /// `when` clauses.
    pub when_clauses: Vec<WhenClause>,
    /// `assert`s outside `when`.
    pub assertions: Vec<Assertion>,
    /// Interpolation tables referred to by `Expr::Interp1`/`Interp2`.
    pub tables: Vec<Table>,
    /// User-defined functions referred to by `Expr::Fn`.
    pub functions: crate::function::Functions,
    /// Simulation defaults.
    pub experiment: Experiment,
    /// The `__hmc(...)` vendor annotation of the model class, if any.
    pub vendor_annotation: IndexMap<String, AnnotationValue>,
    /// The inputs of components below the top level, each with the declaration of the
    /// top-level component that holds it: an unconnected one is named when the model lacks
    /// equations.
    pub component_inputs: Vec<(VarId, Loc)>,
}

impl FlatModel {
    /// The variable with this index.
    pub fn var(&self, id: VarId) -> &FlatVariable {
        &self.variables[id]
    }

    /// Index of the variable with this name.
    pub fn var_id(&self, name: &str) -> Option<VarId> {
        self.variables.get_index_of(name)
    }

    /// Counts: (unknowns, equations) of the continuous and discrete part, as used by the
    /// balance check (parameters and constants excluded; `when` assignments count).
    pub fn balance(&self) -> (usize, usize) {
        let unknowns = self
            .variables
            .values()
            .filter(|v| matches!(v.kind, VarKind::Continuous | VarKind::Discrete))
            .count();
        let mut assigned = std::collections::HashSet::new();
        for w in &self.when_clauses {
            for b in &w.branches {
                for s in &b.statements {
                    if let WhenStatement::Assign { var, .. } = s {
                        assigned.insert(*var);
                    }
                }
            }
        }
        (unknowns, self.equations.len() + assigned.len())
    }
}
