//! `inner` and `outer` components: one component shared by the components below it.
//!
//! Contract: an element declared `outer` is not instantiated. A reference through it
//! (`world.g`, `connect(ambient.port, ...)`) goes to the element of the same name declared
//! `inner` in the nearest enclosing instance, searched from the instance that holds the
//! `outer` element outward to the model. [`Flattener::check_outers`] runs once the instance
//! tree is built and reports, at the `outer` declaration, a missing `inner` element (E0204;
//! hmcc does not create a default one as some tools do), an `inner` element that does not
//! fit the `outer` declaration (E0210, see `subtype.rs`), a removed conditional `inner`
//! element and modifiers on an `outer` element (E0210; they belong on the `inner` one).

use super::tree::{Elem, ElemKind, Flattener};
use crate::resolve::codes;
use hmcc_lang::Diagnostic;

impl Flattener<'_, '_> {
    /// The `inner` element (node and position) that the element called `name` of the node
    /// `node`, declared `outer`, stands for.
    pub(super) fn find_inner(&self, node: usize, name: &str) -> Option<(usize, usize)> {
        let mut at = self.nodes[node].parent;
        while let Some(n) = at {
            if let Some(k) = self.nodes[n].elements.position(name) {
                if self.nodes[n].elements.at(k).inner {
                    return Some((n, k));
                }
            }
            at = self.nodes[n].parent;
        }
        None
    }

    /// Reports every `outer` element of the instance tree without a fitting `inner` one.
    /// An `outer` declaration used by many instances (an array of components) is reported once.
    pub(super) fn check_outers(&mut self) {
        let mut reported = std::collections::HashSet::new();
        for id in 0..self.nodes.len() {
            for k in 0..self.nodes[id].elements.len() {
                if !matches!(self.nodes[id].elements.at(k).kind, ElemKind::Outer { .. }) {
                    continue;
                }
                let elem = std::rc::Rc::clone(self.nodes[id].elements.at(k));
                let ElemKind::Outer { declared } = &elem.kind else {
                    continue;
                };
                let before = self.diagnostics.len();
                self.check_outer(id, &elem, declared);
                if self.diagnostics.len() > before && !reported.insert(elem.loc) {
                    self.diagnostics.truncate(before);
                }
            }
        }
    }

    /// Reports what is wrong with the `outer` element `elem` of node `id`.
    fn check_outer(&mut self, id: usize, elem: &Elem, declared: &ElemKind) {
        let full = super::tree::dotted(&self.nodes[id].path, &elem.name);
        // a modifier without a place comes from `--set`, which reports it itself
        let modified = elem.modifier.binding.is_some() || !elem.modifier.subs.is_empty();
        if let (true, Some(at)) = (modified, elem.modifier.loc) {
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!("the `outer` component `{full}` cannot be modified"),
                )
                .with_primary(at, "modifier of an outer component")
                .with_secondary(elem.loc, "declared `outer` here")
                .with_hint("modify the `inner` component it refers to instead"),
            );
            return;
        }
        let Some((n, i)) = self.find_inner(id, &elem.name) else {
            self.error(
                Diagnostic::error(
                    codes::UNKNOWN_VARIABLE,
                    format!(
                        "no `inner` component `{}` encloses the `outer` component `{full}`",
                        elem.name
                    ),
                )
                .with_primary(elem.loc, "declared `outer` here")
                .with_hint(format!(
                    "declare `inner {} {};` in the model or in a component that contains `{full}`",
                    elem.type_name.as_deref().unwrap_or("TYPE"),
                    elem.name
                )),
            );
            return;
        };
        let inner = std::rc::Rc::clone(self.nodes[n].elements.at(i));
        let inner_name = super::tree::dotted(&self.nodes[n].path, &inner.name);
        let why = if matches!(inner.kind, ElemKind::Removed) {
            Some("it is a conditional component that is removed".to_string())
        } else if inner.dims.len() != elem.dims.len() {
            Some(format!(
                "it has {} dimensions where {} are declared",
                inner.dims.len(),
                elem.dims.len()
            ))
        } else {
            self.kind_mismatch(&inner.kind, declared)
        };
        if let Some(why) = why {
            self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "the `inner` component `{inner_name}` does not fit the `outer` component `{full}`: {why}"
                            ),
                        )
                        .with_primary(elem.loc, "declared `outer` here")
                        .with_secondary(inner.loc, "the `inner` component")
                        .with_hint("declare the inner component with the class of the outer one, or a class that extends it"),
                    );
        }
    }
}
