//! `replaceable` and `redeclare`: new declarations of components and local classes.
//!
//! Contract: a `redeclare` modifier argument (in an `extends` clause or a component's
//! modifier) is kept in the [`Modifier`] of the element it names. For a component, the new
//! declaration replaces the old one whole (type, dimensions, its own modifiers, evaluated
//! where the redeclaration is written); the other modifiers that reach the element still
//! apply on top. For a local class (`redeclare model Gear = Planetary`), every element of the
//! instance declared with that class name as its type gets the new class. A `redeclare`
//! element in the body of an extending class replaces the inherited element of the same name
//! (the element table keeps one element per name). A redeclaration must fit the constraint
//! of what it replaces (`subtype.rs`): the `constrainedby` class, or else the declared type
//! of a replaceable component or the class a replaceable local class is defined as; a
//! mismatch is E0210 at the redeclaration.

use std::rc::Rc;

use super::tree::{Elem, ElemKind, Flattener, Modifier, Scope};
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
                // `redeclare model L = A(k = 2)`: the short class itself replaces `L`, so
                // its modifiers apply to every component declared with `L`
                ClassBody::Short { subscripts, .. } if subscripts.is_empty() => {
                    let key = (def as *const ast::ClassDef as usize, scope.lexical);
                    let id = match self.redeclared_classes.get(&key) {
                        Some(id) => *id,
                        None => {
                            let id = self.table.add_local(Rc::new(def.clone()), scope.lexical);
                            self.redeclared_classes.insert(key, id);
                            id
                        }
                    };
                    Some(Rc::new(Redeclared::Class(id)))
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
                            "write `redeclare model Name = OtherClass` or `= OtherClass(modifiers)`, without array dimensions",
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
        if let (Some(Redeclared::Component { decl, .. }), false) =
            (redeclared.as_deref(), c.prefixes.replaceable)
        {
            // `c` is the declaration being replaced unless it is the new one itself
            if !std::ptr::eq(&**decl, c) {
                let at = outer.and_then(|o| o.loc).unwrap_or(loc);
                self.error(not_replaceable_error(&c.name.name, at));
            }
        }
        // the constraint of the declaration as written, which a redeclaration must fit
        let written = if c.prefixes.replaceable {
            self.constraint_of(c, scope.lexical)
        } else {
            None
        };
        // the modifier of the `constrainedby` clause applies to the declaration as written and
        // to every redeclaration of it, under the declaration's own modifiers (MLS 7.3.2)
        let constraint_mod = match (c.prefixes.replaceable, &c.constraint_modification) {
            (true, Some(m)) => Some(self.modifier_from_ast(m, scope)),
            _ => None,
        };
        let (decl, scope) = match redeclared.as_deref() {
            Some(Redeclared::Component { decl, scope }) => (&**decl, *scope),
            _ => (c, scope),
        };
        let decl_mod = decl
            .modification
            .as_ref()
            .map(|m| self.modifier_from_ast(m, scope))
            .unwrap_or_default();
        let decl_mod = match &constraint_mod {
            Some(m) => m.clone().merged(&decl_mod),
            None => decl_mod,
        };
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
        let (kind, var, caus, type_mods) = self.element_type(decl, scope.lexical, subst)?;
        if let (Some(_), Some((required, written_at))) = (&redeclared, &written) {
            if let Some(why) = self.kind_mismatch(&kind, required) {
                let at = outer.and_then(|o| o.loc).unwrap_or(loc);
                self.error(constraint_error(&decl.name.name, &why, at, *written_at));
            }
        }
        let constraint = match (&redeclared, decl.prefixes.replaceable) {
            (Some(_), true) => self.constraint_of(decl, scope.lexical),
            _ => written.clone(),
        };
        let kind = if decl.prefixes.outer {
            if decl.prefixes.inner {
                self.error(
                    Diagnostic::error(
                        codes::UNSUPPORTED,
                        format!("`inner outer` components are not supported (`{}`)", decl.name.name),
                    )
                    .with_primary(loc, "declared `inner outer`")
                    .with_hint("declare it `inner` here and pass what the enclosing model needs through a connector or parameters"),
                );
                return None;
            }
            ElemKind::Outer {
                declared: Box::new(kind),
            }
        } else {
            kind
        };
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
            type_modifier: Rc::new(type_mods),
            kind,
            variability: decl.prefixes.variability.or(var),
            causality: decl.prefixes.causality.or(caus),
            flow: decl.prefixes.flow,
            protected,
            inner: decl.prefixes.inner,
            constraint: constraint.map(Rc::new),
            constraint_modifier: constraint_mod.map(Rc::new),
            loc,
            type_name: single.map(Rc::from),
        })
    }

    /// The kind that the constraint of the replaceable declaration `c` gives: its
    /// `constrainedby` class, or else its own type; with the place it is written.
    fn constraint_of(&mut self, c: &ast::Component, lexical: ClassId) -> Option<(ElemKind, Loc)> {
        let name = c.constraint.as_ref().unwrap_or(&c.type_name);
        let mut probe = c.clone();
        probe.type_name = name.clone();
        probe.modification = None;
        let (kind, _, _, _) = self.element_type(&probe, lexical, None)?;
        let loc = self.table.get(lexical).loc(name.span);
        Some((kind, loc))
    }

    /// Makes the redeclared element `e` the successor of `old`, which it replaces: checks
    /// that it fits the constraint of `old` (E0210 at `at`, the redeclaration), keeps that
    /// constraint when `e` declares none of its own, and applies the modifier of the
    /// constraining clause of `old` under the modifiers of `e`.
    pub(super) fn replace_elem(&mut self, e: &mut Elem, old: &Elem, at: Loc) {
        self.check_constraint(e, old.constraint.as_deref(), at);
        if e.constraint.is_none() {
            e.constraint = old.constraint.clone();
        }
        if e.constraint_modifier.is_none() {
            if let Some(m) = &old.constraint_modifier {
                e.modifier = Rc::new((**m).clone().merged(&e.modifier));
                e.constraint_modifier = Some(Rc::clone(m));
            }
        }
    }

    /// Reports a redeclared element `e` that does not fit the constraint of the element it
    /// replaces (no constraint: that element is not replaceable); `at` is the redeclaration.
    pub(super) fn check_constraint(
        &mut self,
        e: &Elem,
        constraint: Option<&(ElemKind, Loc)>,
        at: Loc,
    ) {
        let Some((required, written)) = constraint else {
            self.error(not_replaceable_error(&e.name, at));
            return;
        };
        if let Some(why) = self.kind_mismatch(&e.kind, required) {
            self.error(constraint_error(&e.name, &why, at, *written));
        }
    }

    /// Reports the class redeclarations of the modifier `m` of an instance of `class` whose
    /// new class does not fit the replaced local class: its `constrainedby` class, or else
    /// the class it is defined as.
    pub(super) fn check_class_constraints(&mut self, class: ClassId, m: &Modifier) {
        for (name, sub) in &m.subs {
            let Some(Redeclared::Class(new)) = sub.redeclare.as_deref() else {
                continue;
            };
            let local = ast::Name {
                global: false,
                parts: vec![ast::Ident {
                    name: name.clone(),
                    span: hmcc_lang::Span::new(0, 0),
                }],
                span: hmcc_lang::Span::new(0, 0),
            };
            let Ok(old) = self.table.lookup_name(&local, Some(class), false) else {
                continue;
            };
            let entry = self.table.get(old).clone();
            if !entry.def.replaceable {
                let at = sub.loc.unwrap_or_else(|| entry.loc(entry.def.name.span));
                self.error(not_replaceable_error(name, at));
                continue;
            }
            let required = match (&entry.def.constraint, &entry.def.body) {
                (Some(c), _) => c.clone(),
                (None, ClassBody::Short { base, .. }) => base.clone(),
                _ => continue,
            };
            let from = entry.parent.unwrap_or(old);
            let Ok(req) = self.table.lookup_name(&required, Some(from), false) else {
                continue;
            };
            let given = ElemKind::Composite {
                class: *new,
                node: None,
            };
            let want = ElemKind::Composite {
                class: req,
                node: None,
            };
            if let Some(why) = self.kind_mismatch(&given, &want) {
                let at = sub.loc.unwrap_or_else(|| entry.loc(entry.def.name.span));
                self.error(
                    Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "the redeclaration of class `{name}` as `{}` does not fit its constraint `{}`: {why}",
                            self.table.get(*new).full_name,
                            self.table.get(req).full_name
                        ),
                    )
                    .with_primary(at, "redeclared here")
                    .with_secondary(entry.loc(required.span), "the constraining class")
                    .with_hint("redeclare it with the constraining class or a class that extends it"),
                );
            }
        }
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
                    global: false,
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
                constraint: None,
                constraint_modification: None,
            };
            if let Some((kind, _, _, type_mods)) = self.element_type(&decl, e.lexical, Some(class))
            {
                let e = Rc::make_mut(e);
                match &mut e.kind {
                    ElemKind::Outer { declared } => **declared = kind,
                    k => *k = kind,
                }
                // the modifiers of the new class (`= A(k = 2)`), not those of the old one
                e.type_modifier = Rc::new(type_mods);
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

/// The error for a redeclared component `name` that does not fit its constraint.
fn constraint_error(name: &str, why: &str, at: Loc, constraint: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        format!("the redeclaration of `{name}` does not fit its constraint: {why}"),
    )
    .with_primary(at, "redeclared here")
    .with_secondary(constraint, "the constraining type")
    .with_hint("redeclare it with the constraining class or a class that extends it")
}

/// The error for a redeclaration of the component or local class `name`, which is not
/// `replaceable`.
fn not_replaceable_error(name: &str, at: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        format!("`{name}` cannot be redeclared: it is not declared `replaceable`"),
    )
    .with_primary(at, "redeclared here")
    .with_hint(
        "declare it `replaceable` where it is declared, or change it with a modifier instead of `redeclare`",
    )
}
