//! `replaceable` and `redeclare`: new declarations of components and local classes.
//!
//! Contract: a `redeclare` modifier argument (in an `extends` clause or a component's
//! modifier) is kept in the [`Modifier`] of the element it names. For a component, the new
//! declaration replaces the old one whole (type, dimensions, its own modifiers, evaluated
//! where the redeclaration is written); the other modifiers that reach the element still
//! apply on top. For a local class (`redeclare model Gear = Planetary`), every element of the
//! instance declared with that class name as its type gets the new class. A `redeclare`
//! element in the body of an extending class replaces the inherited element of the same name
//! (the element table keeps one element per name). `replaceable` is accepted on any element
//! and `constrainedby` is parsed, but the constraint is not checked: any class may replace
//! any other, and a mismatch shows as an unknown modifier or a connection error.

use std::rc::Rc;

use super::tree::{Elem, Flattener, Modifier, Scope};
use crate::resolve::{codes, ClassId};
use hmcc_lang::ast::{self, ClassBody};
use hmcc_lang::{Diagnostic, Loc};

/// A redeclaration carried by a modifier.
#[derive(Debug, Clone)]
pub(super) enum Redeclared {
    /// The new declaration of a component, with the scope it was written in.
    Component {
        decl: Rc<ast::Component>,
        scope: Scope,
    },
    /// The class that replaces a local class of the instance.
    Class(ClassId),
}

impl Flattener<'_, '_> {
    /// The redeclaration of a modifier argument, resolved in `scope`.
    pub(super) fn redeclared(
        &mut self,
        r: &ast::Redeclaration,
        scope: Scope,
        loc: Loc,
    ) -> Option<Rc<Redeclared>> {
        match r {
            ast::Redeclaration::Component(c) => Some(Rc::new(Redeclared::Component {
                decl: Rc::new(c.clone()),
                scope,
            })),
            ast::Redeclaration::Class(def) => match &def.body {
                ClassBody::Short {
                    base,
                    modification: None,
                    subscripts,
                    ..
                } if subscripts.is_empty() => {
                    match self.table.lookup_name(base, Some(scope.lexical), false) {
                        Ok(c) => Some(Rc::new(Redeclared::Class(c))),
                        Err(d) => {
                            self.error(d);
                            None
                        }
                    }
                }
                _ => {
                    self.error(
                        Diagnostic::error(
                            codes::UNSUPPORTED,
                            format!(
                                "this redeclaration of class `{}` is not supported",
                                def.name.name
                            ),
                        )
                        .with_primary(loc, "redeclaration")
                        .with_hint(
                            "write `redeclare model Name = OtherClass` (without modifiers) and modify the components instead",
                        ),
                    );
                    None
                }
            },
        }
    }

    /// The element declared by `c` in `scope`, or by the component redeclaration that the
    /// outer modifier `outer` carries (then `c` and `scope` are not used); `context` holds
    /// the class redeclarations in force.
    pub(super) fn declared_elem(
        &mut self,
        c: &ast::Component,
        scope: Scope,
        loc: Loc,
        protected: bool,
        outer: Option<&Modifier>,
        context: &Modifier,
    ) -> Option<Elem> {
        let redeclared = outer.and_then(|o| o.redeclare.clone());
        let (decl, scope) = match redeclared.as_deref() {
            Some(Redeclared::Component { decl, scope }) => (&**decl, *scope),
            _ => (c, scope),
        };
        let decl_mod = decl
            .modification
            .as_ref()
            .map(|m| self.modifier_from_ast(m, scope))
            .unwrap_or_default();
        let modifier = match outer {
            Some(o) if o.redeclare.is_some() => {
                let mut o = o.clone();
                o.redeclare = None;
                decl_mod.merged(&o)
            }
            Some(o) => decl_mod.merged(o),
            None => decl_mod,
        };
        let single = match decl.type_name.parts.as_slice() {
            [p] => Some(p.name.as_str()),
            _ => None,
        };
        let subst = single.and_then(|n| class_redeclaration(context, n));
        let (kind, var, caus) = self.element_type(decl, scope.lexical, subst)?;
        Some(Elem {
            name: decl.name.name.as_str().into(),
            dims: decl
                .type_subscripts
                .iter()
                .chain(&decl.subscripts)
                .cloned()
                .collect(),
            condition: decl.condition.clone().map(Rc::new),
            description: decl.description.as_ref().map(|d| d.value.as_str().into()),
            lexical: scope.lexical,
            modifier: Rc::new(modifier),
            kind,
            variability: decl.prefixes.variability.or(var),
            causality: decl.prefixes.causality.or(caus),
            flow: decl.prefixes.flow,
            protected,
            loc,
            type_name: single.map(Rc::from),
        })
    }

    /// Applies the class redeclarations of the outer modifier `m` to the elements declared
    /// with those classes as their types.
    pub(super) fn redeclare_classes(&mut self, elements: &mut [Rc<Elem>], m: &Modifier) {
        if !m
            .subs
            .values()
            .any(|s| matches!(s.redeclare.as_deref(), Some(Redeclared::Class(_))))
        {
            return;
        }
        for e in elements.iter_mut() {
            let Some(t) = e.type_name.clone() else {
                continue;
            };
            let Some(class) = class_redeclaration(m, &t) else {
                continue;
            };
            let decl = ast::Component {
                prefixes: ast::Prefixes::default(),
                type_name: ast::Name {
                    parts: vec![ast::Ident {
                        name: t.to_string(),
                        span: e.loc.span,
                    }],
                    span: e.loc.span,
                },
                type_subscripts: vec![],
                name: ast::Ident {
                    name: e.name.to_string(),
                    span: e.loc.span,
                },
                subscripts: vec![],
                modification: None,
                condition: None,
                description: None,
                annotation: None,
            };
            if let Some((kind, _, _)) = self.element_type(&decl, e.lexical, Some(class)) {
                Rc::make_mut(e).kind = kind;
            }
        }
    }
}

/// The class that `m` redeclares the local class `name` to, if it does.
fn class_redeclaration(m: &Modifier, name: &str) -> Option<ClassId> {
    match m.subs.get(name)?.redeclare.as_deref()? {
        Redeclared::Class(c) => Some(*c),
        Redeclared::Component { .. } => None,
    }
}
