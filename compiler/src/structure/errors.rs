//! `StructuralError`: why structural analysis failed, as index data only.
//!
//! Contract: every variant names equations and variables by [`EqIdx`] / [`VarIdx`] of the
//! structure that was analysed (lists sorted, without repeats). The caller maps indices to names
//! and spans and renders the diagnostic; `Display` here is a plain fallback that gives counts.
//! Codes are stable and in the structure stage's range `E03xx`.

use super::graph::{EqIdx, VarIdx};
use std::fmt;

/// A structural failure of a DAE.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StructuralError {
    /// The over-determined part of the Dulmage–Mendelsohn decomposition: `eqs` contain only the
    /// variables `vars` and there are more of them (`eqs.len() - vars.len()` too many).
    OverDetermined {
        /// Equations of the over-determined part.
        eqs: Vec<EqIdx>,
        /// The variables they contain.
        vars: Vec<VarIdx>,
    },
    /// The under-determined part: `vars` are not all fixed by `eqs`, the only equations they
    /// occur in (`vars.len() - eqs.len()` equations are missing).
    UnderDetermined {
        /// Equations of the under-determined part.
        eqs: Vec<EqIdx>,
        /// Variables of the under-determined part, including every unmatched one.
        vars: Vec<VarIdx>,
    },
    /// Over- and under-determined parts at once (typically a square system without a perfect
    /// matching): `eqs` and `vars` are the union of both parts.
    Singular {
        /// Equations outside the well-determined part.
        eqs: Vec<EqIdx>,
        /// Variables outside the well-determined part.
        vars: Vec<VarIdx>,
    },
    /// The requested states cannot be chosen statically: the variables `vars`, all with
    /// `stateSelect = always`, are tied by the constraint equations `eqs` (the original,
    /// undifferentiated ones), so not all of them can be states at once.
    NeedsDynamicStateSelection {
        /// Original equations that constrain the variables.
        eqs: Vec<EqIdx>,
        /// Variables with `always` that compete for fewer state slots.
        vars: Vec<VarIdx>,
    },
    /// Pantelides' algorithm differentiated equation `eq` `max_iters` times without finding an
    /// assignment.
    IndexTooHigh {
        /// The equation (original index) being processed.
        eq: EqIdx,
        /// The iteration bound that was reached.
        max_iters: usize,
    },
    /// The symbolic side could not differentiate equation `eq`, or broke the hook contract.
    DifferentiationFailed {
        /// The equation to differentiate.
        eq: EqIdx,
        /// The symbolic side's explanation.
        message: String,
    },
    /// An equation lists a variable index that does not exist.
    InvalidIncidence {
        /// The equation.
        eq: EqIdx,
        /// The missing variable index.
        var: VarIdx,
    },
    /// The structure or a matching is inconsistent (sizes, chains, matching symmetry).
    InvalidStructure {
        /// What is wrong.
        what: &'static str,
        /// The first index concerned.
        index: usize,
    },
}

impl StructuralError {
    /// Stable diagnostic code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::OverDetermined { .. } => "E0301",
            Self::UnderDetermined { .. } => "E0302",
            Self::Singular { .. } => "E0303",
            Self::NeedsDynamicStateSelection { .. } => "E0304",
            Self::IndexTooHigh { .. } => "E0305",
            Self::DifferentiationFailed { .. } => "E0306",
            Self::InvalidIncidence { .. } => "E0307",
            Self::InvalidStructure { .. } => "E0308",
        }
    }

    /// The same error with equation and variable indices replaced through the given maps
    /// (used to report a compact subsystem in the indices of the whole system). Lists are
    /// re-sorted.
    pub(crate) fn remap(self, eq_map: &[EqIdx], var_map: &[VarIdx]) -> Self {
        let map_all = |list: Vec<usize>, map: &[usize]| {
            let mut out: Vec<usize> = list.into_iter().map(|i| map[i]).collect();
            out.sort_unstable();
            out.dedup();
            out
        };
        match self {
            Self::OverDetermined { eqs, vars } => Self::OverDetermined {
                eqs: map_all(eqs, eq_map),
                vars: map_all(vars, var_map),
            },
            Self::UnderDetermined { eqs, vars } => Self::UnderDetermined {
                eqs: map_all(eqs, eq_map),
                vars: map_all(vars, var_map),
            },
            Self::Singular { eqs, vars } => Self::Singular {
                eqs: map_all(eqs, eq_map),
                vars: map_all(vars, var_map),
            },
            other => other,
        }
    }
}

impl fmt::Display for StructuralError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::OverDetermined { eqs, vars } => write!(
                f,
                "{} equations over-determine {} variables",
                eqs.len(),
                vars.len()
            ),
            Self::UnderDetermined { eqs, vars } => write!(
                f,
                "{} variables are determined by only {} equations",
                vars.len(),
                eqs.len()
            ),
            Self::Singular { eqs, vars } => write!(
                f,
                "structurally singular: {} equations and {} variables have no one-to-one assignment",
                eqs.len(),
                vars.len()
            ),
            Self::NeedsDynamicStateSelection { eqs, vars } => write!(
                f,
                "{} variables with stateSelect = always are constrained by {} equations and cannot all be states",
                vars.len(),
                eqs.len()
            ),
            Self::IndexTooHigh { eq, max_iters } => write!(
                f,
                "equation {eq} still unassigned after {max_iters} differentiations"
            ),
            Self::DifferentiationFailed { eq, message } => {
                write!(f, "cannot differentiate equation {eq}: {message}")
            }
            Self::InvalidIncidence { eq, var } => {
                write!(f, "equation {eq} names missing variable {var}")
            }
            Self::InvalidStructure { what, index } => write!(f, "{what} (index {index})"),
        }
    }
}

impl std::error::Error for StructuralError {}
