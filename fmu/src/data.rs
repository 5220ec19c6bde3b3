//! What an FMU carries besides its binary: the compiled model as data, and the table of its
//! FMI variables.
//!
//! Contract: [`FmuModel::new`] numbers the variables once, for the exporter (which writes
//! `modelDescription.xml` from [`FmuModel::variables`]) and for the shared library (which
//! reads `resources/model.bin` back with [`FmuModel::from_bytes`]): both see the same value
//! references. Value reference `k` is entry `k` of `variables`; an FMI alias is a second
//! name on the same reference ([`FmuVariable::aliases`]). A variable that is `a·x + b` of
//! another one with `a ≠ 1` or `b ≠ 0` (FMI 2.0 has no negated alias) gets a reference of its
//! own whose value is computed from its source.

use hmcc_compiler::dae::{ConditionKind, DaeSystem, VarRole};
use hmcc_compiler::expr::VarId;
use hmcc_compiler::flat::{Causality, FlatModel, ScalarType};
use serde::{Deserialize, Serialize};

/// Where the value of one FMI variable comes from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Source {
    /// A variable of the DAE.
    Var(VarId),
    /// `scale · var + offset` of a DAE variable (a negated or shifted alias).
    Affine {
        /// The DAE variable.
        var: VarId,
        /// Factor.
        scale: f64,
        /// Offset.
        offset: f64,
    },
    /// A constant.
    Constant(f64),
    /// The time derivative of IDA's unknown `i` (a continuous state).
    Derivative(usize),
}

/// The FMI causality of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FmiCausality {
    /// `parameter`: set before initialization.
    Parameter,
    /// `calculatedParameter`: a parameter bound to other parameters.
    CalculatedParameter,
    /// `input`: set by the master at any communication point.
    Input,
    /// `output`.
    Output,
    /// `local`.
    Local,
}

/// The FMI variability of a variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FmiVariability {
    /// `constant`.
    Constant,
    /// `fixed`: changes only before initialization.
    Fixed,
    /// `tunable`: a parameter that may also change at an event (model exchange) or between
    /// steps (co-simulation); the parameters computed from it follow.
    Tunable,
    /// `discrete`: changes only at events.
    Discrete,
    /// `continuous`.
    Continuous,
}

/// One FMI scalar variable (one value reference).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FmuVariable {
    /// Name.
    pub name: String,
    /// Further names of the same value (FMI aliases).
    pub aliases: Vec<String>,
    /// Real, Integer or Boolean.
    pub ty: ScalarType,
    /// Causality.
    pub causality: FmiCausality,
    /// Variability.
    pub variability: FmiVariability,
    /// Start value, for the variables FMI gives one (parameters, inputs, constants).
    pub start: Option<f64>,
    /// Unit.
    pub unit: Option<String>,
    /// Description (of the first name).
    pub description: Option<String>,
    /// Where the value comes from.
    pub source: Source,
    /// For a state derivative: the value reference of its state.
    pub derivative_of: Option<usize>,
    /// True for a continuous state of the model-exchange form.
    pub is_state: bool,
}

impl FmuVariable {
    /// True if the master may set it (parameters and inputs).
    pub fn settable(&self) -> bool {
        matches!(
            self.causality,
            FmiCausality::Parameter | FmiCausality::Input
        )
    }
}

/// The model data of an FMU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FmuModel {
    /// The model identifier (a C identifier; the binary's file stem).
    pub identifier: String,
    /// The GUID written to `modelDescription.xml`, checked at instantiation.
    pub guid: String,
    /// The lowered system the binary compiles and runs.
    pub dae: DaeSystem,
    /// The variables, by value reference.
    pub variables: Vec<FmuVariable>,
    /// Value references of the continuous states, in state order.
    pub states: Vec<usize>,
    /// Number of event indicators.
    pub event_indicators: usize,
}

/// A model name as a C identifier (`Pkg.Model` → `Pkg_Model`).
pub fn identifier(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        s.insert(0, '_');
    }
    s
}

/// Per variable of `dae`: true if an event time is computed from it when the run starts (a
/// time or `sample` condition reads it, directly or through the parameters computed from
/// it). Such a parameter stays `fixed`: changing it later would not move the scheduled event.
/// Every other parameter is `tunable`.
pub fn schedules_events(dae: &DaeSystem) -> Vec<bool> {
    let mut schedule: Vec<bool> = vec![false; dae.variables.len()];
    for c in &dae.conditions {
        let exprs: Vec<&hmcc_compiler::expr::Expr> = match &c.kind {
            ConditionKind::State => continue,
            ConditionKind::Time(e) => vec![e],
            ConditionKind::Sample { start, interval } => vec![start, interval],
        };
        for e in exprs {
            for w in e.vars() {
                schedule[w] = true;
            }
        }
    }
    // the bindings are in evaluation order: walking them backwards reaches every parameter
    // an event time is computed from
    for a in dae.parameter_bindings.iter().rev() {
        if schedule[a.var] {
            for w in a.expr.vars() {
                schedule[w] = true;
            }
        }
    }
    schedule
}

fn kind_variability(ty: ScalarType) -> FmiVariability {
    match ty {
        ScalarType::Real => FmiVariability::Continuous,
        _ => FmiVariability::Discrete,
    }
}

impl FmuModel {
    /// Numbers the FMI variables of `dae`, taking causalities and descriptions from `flat`
    /// (the model it was lowered from). Top-level inputs must already be parameters of `dae`
    /// (they are listed in `inputs`).
    pub fn new(dae: DaeSystem, flat: &FlatModel, inputs: &[String]) -> FmuModel {
        let describe = |name: &str| flat.variables.get(name).and_then(|v| v.description.clone());
        let is_output = |name: &str| {
            flat.variables
                .get(name)
                .is_some_and(|v| v.causality == Some(Causality::Output))
        };
        let bound: Vec<bool> = {
            let mut b = vec![false; dae.variables.len()];
            for a in &dae.parameter_bindings {
                b[a.var] = true;
            }
            b
        };
        let schedule = schedules_events(&dae);
        let mut variables: Vec<FmuVariable> = Vec::new();
        let mut vr_of_var: Vec<Option<usize>> = vec![None; dae.variables.len()];
        for (i, v) in dae.variables.iter().enumerate() {
            if v.name.starts_with('$') {
                continue;
            }
            let (causality, variability, start) = match v.role {
                VarRole::Parameter if inputs.contains(&v.name) => {
                    (FmiCausality::Input, kind_variability(v.ty), Some(v.start))
                }
                VarRole::Parameter if bound[i] => (
                    FmiCausality::CalculatedParameter,
                    if schedule[i] {
                        FmiVariability::Fixed
                    } else {
                        FmiVariability::Tunable
                    },
                    None,
                ),
                VarRole::Parameter => (
                    FmiCausality::Parameter,
                    if schedule[i] {
                        FmiVariability::Fixed
                    } else {
                        FmiVariability::Tunable
                    },
                    Some(v.start),
                ),
                VarRole::Discrete => (
                    if is_output(&v.name) {
                        FmiCausality::Output
                    } else {
                        FmiCausality::Local
                    },
                    FmiVariability::Discrete,
                    None,
                ),
                _ => (
                    if is_output(&v.name) {
                        FmiCausality::Output
                    } else {
                        FmiCausality::Local
                    },
                    kind_variability(v.ty),
                    None,
                ),
            };
            vr_of_var[i] = Some(variables.len());
            variables.push(FmuVariable {
                name: fmi_name(&v.name),
                aliases: Vec::new(),
                ty: v.ty,
                causality,
                variability,
                start,
                unit: v.unit.clone(),
                description: describe(&v.name),
                source: Source::Var(i),
                derivative_of: None,
                is_state: false,
            });
        }
        for a in &dae.aliases {
            let rep = a.var.and_then(|v| vr_of_var[v]);
            let plain = a.scale == 1.0 && a.offset == 0.0;
            match rep {
                Some(vr) if plain && !is_output(&a.name) => {
                    variables[vr].aliases.push(fmi_name(&a.name));
                }
                _ => {
                    let (ty, unit, rep_var) = match a.var {
                        Some(v) => (
                            dae.variables[v].ty,
                            dae.variables[v].unit.clone(),
                            Some(&dae.variables[v]),
                        ),
                        None => (ScalarType::Real, None, None),
                    };
                    let output = is_output(&a.name);
                    let (variability, start) = match rep_var {
                        None if !output => (FmiVariability::Constant, Some(a.offset)),
                        Some(r) if r.role == VarRole::Parameter && !output => {
                            let rep = a.var.and_then(|v| vr_of_var[v]);
                            match rep.map(|vr| variables[vr].variability) {
                                Some(FmiVariability::Tunable) => (FmiVariability::Tunable, None),
                                _ => (FmiVariability::Fixed, None),
                            }
                        }
                        Some(r) if r.role == VarRole::Discrete => (FmiVariability::Discrete, None),
                        _ => (kind_variability(ty), None),
                    };
                    let source = match a.var {
                        Some(var) if plain => Source::Var(var),
                        Some(var) => Source::Affine {
                            var,
                            scale: a.scale,
                            offset: a.offset,
                        },
                        None => Source::Constant(a.offset),
                    };
                    variables.push(FmuVariable {
                        name: fmi_name(&a.name),
                        aliases: Vec::new(),
                        ty,
                        causality: if output {
                            FmiCausality::Output
                        } else {
                            FmiCausality::Local
                        },
                        variability,
                        start,
                        unit,
                        description: describe(&a.name),
                        source,
                        derivative_of: None,
                        is_state: false,
                    });
                }
            }
        }
        let mut states = Vec::new();
        for (i, u) in dae.unknowns.iter().enumerate() {
            let Some(vr) = vr_of_var[u.var].filter(|_| u.differential) else {
                continue;
            };
            variables[vr].is_state = true;
            states.push(vr);
            let name = &dae.variables[u.var].name;
            let unit = dae.variables[u.var].unit.as_ref().map(|u| format!("{u}/s"));
            variables.push(FmuVariable {
                name: derivative_name(name),
                aliases: Vec::new(),
                ty: ScalarType::Real,
                causality: FmiCausality::Local,
                variability: FmiVariability::Continuous,
                start: None,
                unit,
                description: None,
                source: Source::Derivative(i),
                derivative_of: Some(vr),
                is_state: false,
            });
        }
        let identifier = identifier(&dae.name);
        // One indicator per state-event condition: the runtime's root functions.
        let event_indicators = dae
            .conditions
            .iter()
            .filter(|c| matches!(c.kind, ConditionKind::State))
            .count();
        let mut m = FmuModel {
            identifier,
            guid: String::new(),
            dae,
            variables,
            states,
            event_indicators,
        };
        m.guid = guid(&m.to_bytes());
        m
    }

    /// The serialized form (`resources/model.bin`).
    pub fn to_bytes(&self) -> Vec<u8> {
        postcard::to_stdvec(self).expect("serializing to memory cannot fail")
    }

    /// Reads the serialized form back.
    pub fn from_bytes(bytes: &[u8]) -> Result<FmuModel, String> {
        postcard::from_bytes(bytes).map_err(|e| format!("the model data is corrupt: {e}"))
    }
}

/// `name` with its nested derivatives `der(der(x))` written `der(x,2)`, as FMI's structured
/// naming convention spells them; `(x, k)` for `der` of order `k` of `x`.
fn split_derivative(name: &str) -> (&str, u32) {
    let mut inner = name;
    let mut order = 0;
    while let Some(x) = inner.strip_prefix("der(").and_then(|r| r.strip_suffix(')')) {
        inner = x;
        order += 1;
    }
    (inner, order)
}

/// The FMI name of a DAE variable (nested `der` as `der(x,k)`).
pub fn fmi_name(name: &str) -> String {
    match split_derivative(name) {
        (x, 0) => x.to_string(),
        (x, 1) => format!("der({x})"),
        (x, k) => format!("der({x},{k})"),
    }
}

/// The FMI name of the time derivative of the DAE variable `name`.
pub fn derivative_name(name: &str) -> String {
    match split_derivative(name) {
        (x, 0) => format!("der({x})"),
        (x, k) => format!("der({x},{})", k + 1),
    }
}

/// A GUID derived from the model data (two 64-bit FNV-1a hashes).
fn guid(bytes: &[u8]) -> String {
    let fnv = |seed: u64| {
        bytes.iter().fold(seed, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
        })
    };
    let (a, b) = (fnv(0xcbf2_9ce4_8422_2325), fnv(0x8422_2325_cbf2_9ce4));
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        a >> 32,
        (a >> 16) & 0xffff,
        a & 0xffff,
        b >> 48,
        b & 0xffff_ffff_ffff
    )
}
