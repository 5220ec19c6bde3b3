//! Whether one declaration may stand where another is declared: the check behind `outer`
//! components (the `inner` one must fit the `outer` declaration) and `constrainedby`
//! (a redeclaration must fit the constraint).
//!
//! Contract: the check is structural, as Modelica's type compatibility: every public element
//! of the required class must exist in the given class with the same name, the same kind
//! (a scalar of the same built-in type, or a component whose class passes the same check),
//! the same number of dimensions, and the same `flow` and `input`/`output` prefixes. The
//! given class may have more elements. Classes are compared through their collected
//! elements (bases merged), to a bounded depth; two uses of one class always fit.

use super::tree::{Base, Elem, ElemKind, Flattener};
use crate::resolve::ClassId;

/// How deep the check follows components of components.
const MAX_DEPTH: usize = 16;

impl Flattener<'_, '_> {
    /// Why a component of kind `given` cannot stand where one of kind `required` is
    /// declared, or `None` when it can. The reason names the first element that differs.
    pub(super) fn kind_mismatch(
        &mut self,
        given: &ElemKind,
        required: &ElemKind,
    ) -> Option<String> {
        self.kind_mismatch_at(given, required, 0)
    }

    fn kind_mismatch_at(
        &mut self,
        given: &ElemKind,
        required: &ElemKind,
        depth: usize,
    ) -> Option<String> {
        let given = declared_kind(given);
        let required = declared_kind(required);
        match (given, required) {
            (ElemKind::Scalar { base: a, .. }, ElemKind::Scalar { base: b, .. }) => {
                (a != b).then(|| {
                    format!(
                        "it is {} where {} is required",
                        base_name(*a),
                        base_name(*b)
                    )
                })
            }
            (ElemKind::Composite { class: a, .. }, ElemKind::Composite { class: b, .. }) => {
                self.class_mismatch(*a, *b, depth)
            }
            (ElemKind::Scalar { base, .. }, ElemKind::Composite { class, .. }) => Some(format!(
                "it is a {} where a component of class `{}` is required",
                base_name(*base),
                self.table.get(*class).full_name
            )),
            (ElemKind::Composite { class, .. }, ElemKind::Scalar { base, .. }) => Some(format!(
                "it is a component of class `{}` where a {} is required",
                self.table.get(*class).full_name,
                base_name(*base)
            )),
            _ => None,
        }
    }

    /// Why class `given` is not a subtype of class `required`, or `None` when it is.
    fn class_mismatch(
        &mut self,
        given: ClassId,
        required: ClassId,
        depth: usize,
    ) -> Option<String> {
        if given == required || depth > MAX_DEPTH {
            return None;
        }
        let (want, _) = self.collected_of(required, &mut vec![]);
        let (have, _) = self.collected_of(given, &mut vec![]);
        let given_name = self.table.get(given).full_name.clone();
        let required_name = self.table.get(required).full_name.clone();
        for w in want.iter().filter(|e| !e.protected) {
            let Some(k) = have.position(&w.name) else {
                return Some(format!(
                    "`{given_name}` has no element `{}`, which `{required_name}` declares",
                    w.name
                ));
            };
            let h = have.at(k);
            if let Some(why) = element_mismatch(h, w) {
                return Some(format!("element `{}` of `{given_name}`: {why}", w.name));
            }
            if let Some(why) = self.kind_mismatch_at(&h.kind, &w.kind, depth + 1) {
                return Some(format!("element `{}` of `{given_name}`: {why}", w.name));
            }
        }
        None
    }
}

/// The prefixes and dimensions in which element `h` differs from the required `w`.
fn element_mismatch(h: &Elem, w: &Elem) -> Option<String> {
    if h.protected {
        return Some("it is protected".into());
    }
    if h.flow != w.flow {
        let (a, b) = if h.flow {
            ("a flow", "not a flow")
        } else {
            ("not a flow", "a flow")
        };
        return Some(format!("it is {a} variable where {b} variable is required"));
    }
    if h.causality != w.causality {
        return Some("its `input`/`output` prefix differs".into());
    }
    if h.dims.len() != w.dims.len() {
        return Some(format!(
            "it has {} dimensions where {} are required",
            h.dims.len(),
            w.dims.len()
        ));
    }
    None
}

/// The kind a declaration gives, seen through `outer`.
fn declared_kind(k: &ElemKind) -> &ElemKind {
    match k {
        ElemKind::Outer { declared } => declared,
        other => other,
    }
}

/// The Modelica name of a built-in type.
fn base_name(b: Base) -> &'static str {
    match b {
        Base::Real => "Real",
        Base::Integer => "Integer",
        Base::Boolean => "Boolean",
        Base::String => "String",
    }
}
