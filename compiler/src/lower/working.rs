//! The working system shared by the lowering passes: the variable table (the flat model's
//! variables, then the derivative variables `der(x)` appended by the structure pass), the
//! residual equations, and the index maps and display helpers the passes have in common.

use crate::expr::{Expr, ExprDisplay, VarId};
use crate::flat::{FlatModel, ScalarType, StateSelect, VarKind};
use hmcc_lang::Loc;
use std::borrow::Cow;
use std::fmt::Write;

/// A variable of the working table.
#[derive(Debug, Clone)]
pub(crate) struct WVar {
    pub name: String,
    pub kind: VarKind,
    pub ty: ScalarType,
    pub start: Option<f64>,
    pub fixed: bool,
    pub nominal: f64,
    pub unit: Option<String>,
    pub state_select: StateSelect,
    pub value: Option<f64>,
    pub structural: bool,
    pub flow: bool,
    pub loc: Loc,
}

impl WVar {
    /// The working variable `der(self)`: the same type, unit and nominal, without a start
    /// value, not fixed, and with the default state selection.
    pub(super) fn derivative(&self) -> WVar {
        WVar {
            name: format!("der({})", self.name),
            start: None,
            fixed: false,
            unit: self.unit.clone(),
            state_select: StateSelect::Default,
            ..*self
        }
    }
}

/// A residual equation of the working system.
#[derive(Debug, Clone)]
pub(crate) struct WEq {
    pub expr: Expr,
    /// Display text. For equations of the flat model it is written only once alias elimination
    /// has removed the trivial ones (most of them): until then it is empty and
    /// [`WEq::display`] renders it from the flat equation.
    pub text: String,
    pub loc: Loc,
    /// The flat equation this one is, or was differentiated from.
    pub flat: Option<usize>,
}

impl WEq {
    /// The display text, rendered from the flat equation while `text` is not written yet.
    pub(super) fn display<'a>(&'a self, flat: &FlatModel) -> Cow<'a, str> {
        match self.flat {
            Some(i) if self.text.is_empty() => Cow::Owned(flat_text(flat, &flat.equations[i])),
            _ => Cow::Borrowed(&self.text),
        }
    }
}

/// The text `lhs = rhs` of a flat equation, with flat variable names.
pub(super) fn flat_text(flat: &FlatModel, e: &crate::flat::FlatEquation) -> String {
    let f = |v: usize| flat_name(flat, v);
    let show = |e| ExprDisplay {
        expr: e,
        names: &f,
        tables: &flat.tables,
        functions: &flat.functions.base,
    };
    let mut text = String::with_capacity(64);
    // writing into a String cannot fail
    let _ = write!(text, "{} = {}", show(&e.lhs), show(&e.rhs));
    text
}

/// The name of flat variable `v` (`v7` for an index out of range).
pub(super) fn flat_name(flat: &FlatModel, v: VarId) -> Cow<'_, str> {
    flat.variables.get_index(v).map_or_else(
        || Cow::Owned(format!("v{v}")),
        |(k, _)| Cow::Borrowed(k.as_str()),
    )
}

/// An expression displayed with the names of the working table (`v7` for an index out of range).
pub(super) struct WorkingDisplay<'a> {
    pub expr: &'a Expr,
    pub wvars: &'a [WVar],
    pub tables: &'a [crate::expr::Table],
    pub functions: &'a [crate::function::Function],
}

impl std::fmt::Display for WorkingDisplay<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names = |v: usize| {
            self.wvars.get(v).map_or_else(
                || Cow::Owned(format!("v{v}")),
                |w| Cow::Borrowed(w.name.as_str()),
            )
        };
        let shown = ExprDisplay {
            expr: self.expr,
            names: &names,
            tables: self.tables,
            functions: self.functions,
        };
        std::fmt::Display::fmt(&shown, f)
    }
}

/// A map from working-variable indices to the indices of another table (structural indices,
/// IDA unknowns, DAE variables), stored by position: working indices are dense.
#[derive(Debug, Clone, Default)]
pub(super) struct DenseIndex(Vec<Option<usize>>);

impl DenseIndex {
    /// The index of working variable `w`, if it has one.
    pub(super) fn get(&self, w: usize) -> Option<usize> {
        self.0.get(w).copied().flatten()
    }

    /// The (working variable, index) pairs, by increasing working variable.
    pub(super) fn entries(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.0
            .iter()
            .enumerate()
            .filter_map(|(w, i)| i.map(|i| (w, i)))
    }

    /// Gives working variable `w` the index `i`.
    pub(super) fn insert(&mut self, w: usize, i: usize) {
        if self.0.len() <= w {
            self.0.resize(w + 1, None);
        }
        self.0[w] = Some(i);
    }
}

impl std::ops::Index<usize> for DenseIndex {
    type Output = usize;

    /// The index of `w`, which must have one (as for a map's index).
    fn index(&self, w: usize) -> &usize {
        match &self.0[w] {
            Some(i) => i,
            None => panic!("working variable {w} has no index"),
        }
    }
}

/// Maps working variables to structural indices in place, dropping those without one.
pub(super) fn to_structural(vars: &mut Vec<usize>, w_to_s: &DenseIndex) {
    vars.retain_mut(|v| match w_to_s.get(*v) {
        Some(s) => {
            *v = s;
            true
        }
        None => false,
    });
}
