//! The instance tree and the flattening driver.

use super::Override;
use crate::expr::{Expr, Table};
use crate::flat::{
    AnnotationValue, Causality, EquationOrigin, Experiment, FlatEquation, FlatModel, FlatVariable,
    ScalarType, StateSelect, VarKind,
};
use crate::resolve::{closest, codes, name_text, ClassId, ClassTable};
use hmcc_lang::ast::{self, ClassBody, ClassKind, ElementKind};
use hmcc_lang::{Diagnostic, Loc, SourceId};
use indexmap::IndexMap;
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet, FxHasher};
use std::hash::BuildHasherDefault;
use std::rc::Rc;

/// Where an expression is written: the instance whose names it sees and the class whose
/// lexical scope resolves class names and package constants.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Scope {
    pub node: usize,
    pub lexical: ClassId,
}

/// A modifier value written somewhere: an AST expression with the scope to evaluate it in.
/// Modifiers collected from a class body leave the scope's node open (`usize::MAX`): it is
/// the instance that holds the modified element, filled in by [`Bound::at`] where the value
/// is used, so that the class's template is shared by all its instances.
#[derive(Debug, Clone)]
pub(super) enum Bound {
    Ast(Rc<ast::Expr>, Scope),
    Value(f64),
}

impl Bound {
    /// This value as used in the instance `node`: an open scope node becomes `node`.
    pub fn at(&self, node: usize) -> Bound {
        match self {
            Bound::Ast(e, s) if s.node == usize::MAX => Bound::Ast(
                Rc::clone(e),
                Scope {
                    node,
                    lexical: s.lexical,
                },
            ),
            other => other.clone(),
        }
    }
}

/// Merged modification of one element.
#[derive(Debug, Clone, Default)]
pub(super) struct Modifier {
    pub binding: Option<Bound>,
    pub subs: FxIndexMap<String, Modifier>,
    pub loc: Option<Loc>,
    /// Written with `each`: applies whole to every element of an array of components.
    pub each: bool,
    /// `redeclare ...`: a new declaration of the element, or a class for a local class.
    pub redeclare: Option<Rc<super::redeclare::Redeclared>>,
}

impl Modifier {
    /// Where `a` and `b`, two arguments of one modification, both give a value to the same
    /// element or attribute: the locations of the two values.
    fn given_twice(a: &Modifier, b: &Modifier) -> Option<(Option<Loc>, Option<Loc>)> {
        if a.binding.is_some() && b.binding.is_some() {
            return Some((a.loc, b.loc));
        }
        b.subs
            .iter()
            .find_map(|(k, bv)| a.subs.get(k).and_then(|av| Modifier::given_twice(av, bv)))
    }

    /// `outer` applied on top of `self`.
    pub(super) fn merged(mut self, outer: &Modifier) -> Modifier {
        if outer.binding.is_some() {
            self.binding = outer.binding.clone();
        }
        self.each |= outer.each;
        if outer.redeclare.is_some() {
            self.redeclare = outer.redeclare.clone();
        }
        for (k, v) in &outer.subs {
            let inner = self.subs.shift_remove(k).unwrap_or_default();
            self.subs.insert(k.clone(), inner.merged(v));
        }
        if outer.loc.is_some() && self.loc.is_none() {
            self.loc = outer.loc;
        }
        self
    }
}

/// What a declared type gives a component: its kind, the variability and causality
/// prefixes of its short class definitions, and their modifiers for a composite.
pub(super) type ElementType = (
    ElemKind,
    Option<ast::Variability>,
    Option<ast::Causality>,
    Modifier,
);

/// The built-in scalar types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Base {
    Real,
    Integer,
    Boolean,
    String,
}

/// What an element of an instance is.
#[derive(Debug, Clone)]
pub(super) enum ElemKind {
    /// A scalar (or array of scalars) of a built-in type; `enumeration` is the enumeration
    /// type of an Integer that holds enumeration values.
    Scalar {
        base: Base,
        type_mods: Rc<Modifier>,
        enumeration: Option<ClassId>,
    },
    /// A component of a class (model, connector, record...).
    Composite { class: ClassId, node: Option<usize> },
    /// An array of components of a class: the instances of its elements in row-major order
    /// (named `J[1]`, `J[2]`, ... like the elements of an array of scalars).
    CompositeArray { dims: Vec<usize>, nodes: Vec<usize> },
    /// A conditional component whose condition is false.
    Removed,
    /// An `outer` component: it stands for the `inner` component of the same name in the
    /// nearest enclosing instance that declares one (see `outer.rs`); `declared` is the kind
    /// its own declaration gives, which the inner one must match.
    Outer { declared: Box<ElemKind> },
}

/// One element (component) of an instance.
#[derive(Debug, Clone)]
pub(super) struct Elem {
    /// The element's name (shared by the copies that instances make of the element).
    pub name: Rc<str>,
    /// The declared dimensions: those after the type, then those after the name.
    pub dims: Vec<ast::Subscript>,
    /// The condition of a conditional component.
    pub condition: Option<Rc<ast::Expr>>,
    /// The description string.
    pub description: Option<Rc<str>>,
    pub lexical: ClassId,
    pub modifier: Rc<Modifier>,
    /// For a composite whose type is a short class definition (`model B = A(k = 2)`), its
    /// modifiers: they apply under `modifier`, and a class redeclaration replaces them.
    pub type_modifier: Rc<Modifier>,
    pub kind: ElemKind,
    pub variability: Option<ast::Variability>,
    pub causality: Option<ast::Causality>,
    pub flow: bool,
    /// Declared in a `protected` section.
    pub protected: bool,
    /// Declared `inner`: `outer` components below its instance refer to it.
    pub inner: bool,
    /// For a replaceable element: the kind its `constrainedby` class (or else its declared
    /// type) gives, which a redeclaration must fit, and where the constraint is written.
    pub constraint: Option<Rc<(ElemKind, Loc)>>,
    /// For a replaceable element: the modifier of its `constrainedby` clause, which applies
    /// under the modifiers of the element and of every redeclaration of it.
    pub constraint_modifier: Option<Rc<Modifier>>,
    pub loc: Loc,
    /// The declared type when it is a single name (`Gear`), which a class redeclaration
    /// of the enclosing instance may replace.
    pub type_name: Option<Rc<str>>,
}

/// An equation to flatten: its place in the definition of the class it was written in.
#[derive(Debug, Clone)]
pub(super) struct PendingEq {
    pub def: Rc<ast::ClassDef>,
    pub section: usize,
    pub index: usize,
    pub lexical: ClassId,
    pub initial: bool,
    /// `section` is an algorithm section (then `index` is not used).
    pub algorithm: bool,
}

impl PendingEq {
    /// The equation's AST.
    fn equation(&self) -> Option<&ast::Equation> {
        if self.algorithm {
            return None;
        }
        match &self.def.body {
            ClassBody::Parts { equations, .. } => {
                equations.get(self.section)?.equations.get(self.index)
            }
            ClassBody::Short { .. } | ClassBody::Enumeration { .. } => None,
        }
    }

    /// The algorithm section, if this is one.
    fn algorithm(&self) -> Option<&ast::AlgorithmSection> {
        match &self.def.body {
            ClassBody::Parts { algorithms, .. } if self.algorithm => algorithms.get(self.section),
            _ => None,
        }
    }
}

/// The elements of an instance in declaration order. Elements and their modifiers are shared
/// with the class's collected template and copied only when an instance changes them; the
/// index by name is shared by every instance of the class.
#[derive(Debug, Clone, Default)]
pub(super) struct Elements {
    /// Position of each element by name.
    index: Rc<HashMap<String, usize>>,
    /// The elements.
    list: Vec<Rc<Elem>>,
}

impl Elements {
    /// Adds `elem`, or replaces the element of the same name in its place.
    fn insert(&mut self, elem: Rc<Elem>) {
        match self.index.get(&*elem.name) {
            Some(&k) => self.list[k] = elem,
            None => {
                Rc::make_mut(&mut self.index).insert(elem.name.to_string(), self.list.len());
                self.list.push(elem);
            }
        }
    }

    /// Position of the element called `name`.
    pub fn position(&self, name: &str) -> Option<usize> {
        self.index.get(name).copied()
    }

    /// The element at position `k`.
    pub fn at(&self, k: usize) -> &Rc<Elem> {
        &self.list[k]
    }

    /// The element at position `k`, to change it.
    fn at_mut(&mut self, k: usize) -> &mut Rc<Elem> {
        &mut self.list[k]
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// The elements in declaration order.
    pub fn iter(&self) -> std::slice::Iter<'_, Rc<Elem>> {
        self.list.iter()
    }

    /// The element names in declaration order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.list.iter().map(|e| &*e.name)
    }
}

/// An insertion-ordered map with the Fx hash (keys are short internal names).
pub(super) type FxIndexMap<K, V> = IndexMap<K, V, BuildHasherDefault<FxHasher>>;

/// One instance of a class.
#[derive(Debug, Clone)]
pub(super) struct Node {
    pub path: String,
    /// The instance that contains this one (`None` for the model).
    pub parent: Option<usize>,
    pub elements: Elements,
    pub equations: Rc<Vec<PendingEq>>,
    pub is_connector: bool,
    /// The flat variable of each scalar element without dimensions, by element position
    /// (set when the variables are declared).
    pub scalar_vars: Vec<Option<usize>>,
}

/// The flattener's state.
pub(super) struct Flattener<'t, 'l> {
    pub table: &'t mut ClassTable<'l>,
    pub nodes: Vec<Node>,
    pub diagnostics: Vec<Diagnostic>,
    pub model: FlatModel,
    /// Values of parameters evaluated so far (by flat name), and those being evaluated.
    pub param_values: HashMap<String, super::eval::Val>,
    pub evaluating: Vec<String>,
    pub table_ids: HashMap<String, usize>,
    pub connections: Vec<super::connect::Connection>,
    pub assigned_in_when: HashSet<usize>,
    pub pending_bindings: Vec<(usize, Bound)>,
    /// Attribute values (start, nominal, min, max as 0..3) converted once all variables exist.
    pub pending_attrs: Vec<(usize, usize, Bound)>,
    /// The elements and equations of each class with its bases, as collected once.
    collected: HashMap<ClassId, (Elements, Rc<Vec<PendingEq>>)>,
    /// Each array of variables by flat name: its first variable (the others follow in
    /// row-major order) and its dimensions.
    pub array_vars: HashMap<String, (usize, Vec<usize>)>,
    /// Set by the scalar converter when it meets an array (see `array.rs`).
    pub array_hit: bool,
    /// Bindings of arrays of variables (`Real y[3] = A*x`): first variable, dimensions,
    /// value, flat name and declaration.
    pending_array_bindings: Vec<(usize, Vec<usize>, Bound, String, Loc)>,
    /// Bindings of record components (`Gear g = makeGear(2)`): the component's path, its
    /// record class and the binding.
    pending_record_bindings: Vec<(String, ClassId, Bound)>,
    /// The classes of the instances being built, from the model down to the current one.
    instantiating: Vec<ClassId>,
    /// Index in `model.functions` of each function class per combination of input sizes,
    /// or the error of its translation.
    pub function_ids: HashMap<super::function::FunctionKey, Result<u32, Diagnostic>>,
    /// The call signature of each translated function.
    pub function_sigs: HashMap<u32, super::function::Signature>,
    /// The class registered for each class redeclaration with modifiers, by the address of
    /// its definition and the class it is written in.
    pub redeclared_classes: HashMap<(usize, ClassId), ClassId>,
}

fn builtin_base(name: &ast::Name) -> Option<Base> {
    if name.parts.len() != 1 {
        return None;
    }
    Some(match name.parts[0].name.as_str() {
        "Real" => Base::Real,
        "Integer" => Base::Integer,
        "Boolean" => Base::Boolean,
        "String" => Base::String,
        // the built-in enumeration, represented by its literal's position (never = 1 ... always = 5)
        "StateSelect" => Base::Integer,
        _ => return None,
    })
}

const MAX_DEPTH: usize = 64;

/// The most instances one model may have (conditional components of their own class could
/// otherwise double the tree at every level).
const MAX_INSTANCES: usize = 1_000_000;

impl<'t, 'l> Flattener<'t, 'l> {
    pub fn new(table: &'t mut ClassTable<'l>) -> Self {
        Flattener {
            table,
            nodes: vec![],
            diagnostics: vec![],
            model: FlatModel::default(),
            param_values: HashMap::default(),
            evaluating: vec![],
            table_ids: HashMap::default(),
            connections: vec![],
            assigned_in_when: HashSet::default(),
            pending_bindings: vec![],
            pending_attrs: vec![],
            collected: HashMap::default(),
            array_vars: HashMap::default(),
            array_hit: false,
            pending_array_bindings: vec![],
            pending_record_bindings: vec![],
            instantiating: vec![],
            function_ids: HashMap::default(),
            function_sigs: HashMap::default(),
            redeclared_classes: HashMap::default(),
        }
    }

    /// Records an error; one that was recorded already (same code, message and place, as
    /// a failed function gives at each of its calls) is dropped.
    pub fn error(&mut self, d: Diagnostic) {
        let place = |x: &Diagnostic| x.labels.first().map(|l| l.loc);
        let seen = self
            .diagnostics
            .iter()
            .any(|x| x.code == d.code && x.message == d.message && place(x) == place(&d));
        if !seen {
            self.diagnostics.push(d);
        }
    }

    pub fn source_of(&self, class: ClassId) -> SourceId {
        self.table.get(class).source
    }

    /// Runs all steps.
    pub fn run(&mut self, model: ClassId, overrides: &[Override]) -> Option<FlatModel> {
        let entry = self.table.get(model).clone();
        self.model.name = entry.full_name.clone();
        let mut top_mod = Modifier::default();
        for o in overrides {
            let mut m = &mut top_mod;
            for part in o.name.split('.') {
                m = m.subs.entry(part.to_string()).or_default();
            }
            m.binding = Some(Bound::Value(o.value));
        }
        let root = self.instantiate(model, String::new(), None, top_mod, 0, &mut vec![])?;
        self.check_outers();
        if !self.diagnostics.is_empty() {
            return None;
        }
        self.declare(root);
        if !self.diagnostics.is_empty() {
            return None;
        }
        for o in overrides {
            if let Err(why) = self.settable(root, &o.name, o.value) {
                self.error(
                    Diagnostic::error(codes::INVALID, format!("--set {}={}: {why}", o.name, o.value))
                        .with_hint("--set takes a public, non-constant parameter of the model and a value of its type"),
                );
            }
        }
        if !self.diagnostics.is_empty() {
            return None;
        }
        self.convert_bindings();
        let written: usize = self.nodes.iter().map(|n| n.equations.len()).sum();
        self.model.equations.reserve(written);
        self.convert_equations(root);
        self.expand_connections();
        self.finish_discrete();
        self.read_annotation(model);
        if !self.diagnostics.is_empty() {
            return None;
        }
        Some(std::mem::take(&mut self.model))
    }

    /// Whether `--set name=value` may set the element `name` (dotted, from the model's
    /// instance `root`): a public parameter, through public components, with a value of its
    /// type. The reason why not otherwise.
    fn settable(&self, root: usize, name: &str, value: f64) -> Result<(), String> {
        let mut node = root;
        let parts: Vec<&str> = name.split('.').collect();
        for (k, part) in parts.iter().enumerate() {
            let n = &self.nodes[node];
            // an unknown name is reported where the modifier is applied
            let Some(pos) = n.elements.position(part) else {
                return Ok(());
            };
            let elem = n.elements.at(pos);
            let shown = parts[..=k].join(".");
            if elem.protected {
                return Err(format!(
                    "`{shown}` is protected and cannot be set from outside"
                ));
            }
            match (&elem.kind, k + 1 == parts.len()) {
                (ElemKind::Composite { node: Some(c), .. }, false) => node = *c,
                (ElemKind::Composite { .. }, true) => {
                    return Err(format!("`{shown}` is a component, not a parameter; set one of its parameters (`{shown}.NAME=VALUE`)"));
                }
                (ElemKind::Removed, _) | (ElemKind::CompositeArray { .. }, false) => return Ok(()),
                (ElemKind::Outer { .. }, _) => {
                    return Err(format!(
                        "`{shown}` is an `outer` component; set the `inner` component it refers to"
                    ));
                }
                (ElemKind::CompositeArray { .. }, true) => {
                    return Err(format!("`{shown}` is an array of components, not a parameter; set a parameter of one element (`{shown}[1].NAME=VALUE`)"));
                }
                (ElemKind::Scalar { .. }, false)
                | (ElemKind::Composite { node: None, .. }, false) => {
                    return Err(format!("`{shown}` has no element `{}`", parts[k + 1]));
                }
                (ElemKind::Scalar { base, .. }, true) => {
                    let var = self.model.variables.get(name);
                    let kind = var.map(|v| v.kind).or(match elem.variability {
                        Some(ast::Variability::Constant) => Some(VarKind::Constant),
                        Some(ast::Variability::Parameter) => Some(VarKind::Parameter),
                        _ => None,
                    });
                    match kind {
                        Some(VarKind::Parameter) => {}
                        Some(VarKind::Constant) => {
                            return Err(format!(
                                "`{name}` is a constant; only parameters can be set"
                            ))
                        }
                        _ if !elem.dims.is_empty() && var.is_none() => {}
                        _ => {
                            return Err(format!(
                            "`{name}` is a variable, not a parameter; only parameters can be set"
                        ))
                        }
                    }
                    match base {
                        Base::Boolean if value != 0.0 && value != 1.0 => {
                            return Err(format!(
                                "`{name}` is a Boolean: give true or false (or 1 or 0)"
                            ));
                        }
                        Base::Integer if value.fract() != 0.0 => {
                            return Err(format!("`{name}` is an Integer: give a whole number"));
                        }
                        _ => {}
                    }
                }
            }
        }
        Ok(())
    }

    /// Builds the instance of `class` at `path` with the outer modifier `m`.
    fn instantiate(
        &mut self,
        class: ClassId,
        path: String,
        parent: Option<usize>,
        m: Modifier,
        depth: usize,
        stack: &mut Vec<ClassId>,
    ) -> Option<usize> {
        if depth > MAX_DEPTH {
            let e = self.table.get(class);
            let loc = e.loc(e.def.name.span);
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!("component nesting deeper than {MAX_DEPTH} levels at `{path}`"),
                )
                .with_primary(loc, "instantiated here")
                .with_hint("a class probably contains a component of its own type"),
            );
            return None;
        }
        let (mut elements, equations) = self.collected_of(class, stack);
        let is_connector = matches!(self.table.get(class).def.kind, ClassKind::Connector);
        let id = self.nodes.len();
        if id >= MAX_INSTANCES {
            let e = self.table.get(class);
            let loc = e.loc(e.def.name.span);
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "the model has more than {MAX_INSTANCES} component instances (at `{path}`)"
                    ),
                )
                .with_primary(loc, "instantiated here")
                .with_hint("a class probably contains components of its own type"),
            );
            return None;
        }
        // apply the outer modifier: redeclarations first replace classes and components
        self.check_class_constraints(class, &m);
        self.redeclare_classes(&mut elements.list, &m);
        for (name, sub) in &m.subs {
            match (elements.position(name), sub.redeclare.as_deref()) {
                (_, Some(super::redeclare::Redeclared::Class(_))) => {}
                (Some(k), Some(super::redeclare::Redeclared::Component { decl, scope })) => {
                    let old = Rc::clone(elements.at(k));
                    if let Some(mut e) =
                        self.declared_elem(decl, *scope, old.loc, old.protected, Some(sub), &m)
                    {
                        let at = sub.loc.unwrap_or(old.loc);
                        self.replace_elem(&mut e, &old, at);
                        *elements.at_mut(k) = Rc::new(e);
                    }
                }
                (Some(k), None) => {
                    let e = Rc::make_mut(elements.at_mut(k));
                    let inner = Rc::unwrap_or_clone(std::mem::take(&mut e.modifier));
                    e.modifier = Rc::new(inner.merged(sub));
                }
                (None, _)
                    if element_key(name).is_some_and(|(b, _)| elements.position(b).is_some()) =>
                {
                    // `J[2].J = 3` or `ratios[2] = 1.9` (from `--set`): kept under the key
                    // `[2]` of the array's modifier, for its element 2
                    if let Some((base, key)) = element_key(name) {
                        if let Some(k) = elements.position(base) {
                            let e = Rc::make_mut(elements.at_mut(k));
                            let mut inner = Rc::unwrap_or_clone(std::mem::take(&mut e.modifier));
                            let prev = inner.subs.shift_remove(&key).unwrap_or_default();
                            inner.subs.insert(key, prev.merged(sub));
                            e.modifier = Rc::new(inner);
                        }
                    }
                }
                (None, _) => {
                    let loc = sub.loc.unwrap_or_else(|| {
                        self.table
                            .get(class)
                            .loc(self.table.get(class).def.name.span)
                    });
                    let cname = self.table.get(class).full_name.clone();
                    let mut d = Diagnostic::error(
                        codes::UNKNOWN_MODIFIER,
                        format!("`{cname}` has no element `{name}` to modify"),
                    )
                    .with_primary(loc, "unknown modifier");
                    if let Some(s) = closest(name, elements.names()) {
                        d = d.with_hint(format!("did you mean `{s}`?"));
                    }
                    self.error(d);
                }
            }
        }
        self.nodes.push(Node {
            path,
            parent,
            scalar_vars: vec![None; elements.len()],
            elements,
            equations,
            is_connector,
        });
        // resolve element types and expand children
        self.instantiating.push(class);
        for k in 0..self.nodes[id].elements.len() {
            self.expand_element(id, k, depth, stack);
        }
        self.instantiating.pop();
        Some(id)
    }

    /// The elements and equations of `class` with its bases, collected on the first call.
    pub(super) fn collected_of(
        &mut self,
        class: ClassId,
        stack: &mut Vec<ClassId>,
    ) -> (Elements, Rc<Vec<PendingEq>>) {
        if let Some(c) = self.collected.get(&class) {
            return c.clone();
        }
        let mut elements = Elements::default();
        let mut equations = vec![];
        self.collect(
            class,
            &Modifier::default(),
            &mut elements,
            &mut equations,
            stack,
        );
        let equations = Rc::new(equations);
        self.collected
            .insert(class, (elements.clone(), equations.clone()));
        (elements, equations)
    }

    /// Resolves the type of the `k`-th element of node `id` and instantiates composites.
    fn expand_element(&mut self, id: usize, k: usize, depth: usize, stack: &mut Vec<ClassId>) {
        let elem = Rc::clone(self.nodes[id].elements.at(k));
        let name = &*elem.name;
        let scope = Scope {
            node: id,
            lexical: elem.lexical,
        };
        if let Some(cond) = &elem.condition {
            match self.eval_bool(cond, scope) {
                Some(true) => {}
                Some(false) => {
                    Rc::make_mut(self.nodes[id].elements.at_mut(k)).kind = ElemKind::Removed;
                    return;
                }
                None => return,
            }
        }
        match &elem.kind {
            ElemKind::Composite { class, .. } => {
                let class = *class;
                let child_path = dotted(&self.nodes[id].path, name);
                if elem.condition.is_none() && self.instantiating.contains(&class) {
                    let cname = self.table.get(class).full_name.clone();
                    self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "component `{child_path}` is of class `{cname}`, which contains it: \
                                 the model would be infinite"
                            ),
                        )
                        .with_primary(elem.loc, "a component of an enclosing class")
                        .with_hint("a class cannot contain a component of its own type"),
                    );
                    return;
                }
                let mut outer = Modifier::clone(&elem.type_modifier).merged(&elem.modifier);
                Self::fix_scopes(&mut outer, id);
                if let (Some(b), true, true) = (
                    &outer.binding,
                    elem.dims.is_empty(),
                    matches!(self.table.get(class).def.kind, ast::ClassKind::Record),
                ) {
                    self.pending_record_bindings
                        .push((child_path.clone(), class, b.clone()));
                }
                if !elem.dims.is_empty() {
                    self.expand_array(id, k, class, &child_path, &outer, depth, stack);
                    return;
                }
                if let Some(child) =
                    self.instantiate(class, child_path, Some(id), outer, depth + 1, stack)
                {
                    Rc::make_mut(self.nodes[id].elements.at_mut(k)).kind = ElemKind::Composite {
                        class,
                        node: Some(child),
                    };
                }
            }
            ElemKind::Scalar { .. } => {
                // attribute modifiers are checked when declaring
            }
            ElemKind::CompositeArray { .. } | ElemKind::Removed | ElemKind::Outer { .. } => {}
        }
    }

    /// Instantiates the elements of the array of components at position `k` of node `id`,
    /// each with its part of the modifier `outer` (see [`Flattener::element_modifier`]).
    #[allow(clippy::too_many_arguments)]
    fn expand_array(
        &mut self,
        id: usize,
        k: usize,
        class: ClassId,
        path: &str,
        outer: &Modifier,
        depth: usize,
        stack: &mut Vec<ClassId>,
    ) {
        let elem = Rc::clone(self.nodes[id].elements.at(k));
        let scope = Scope {
            node: id,
            lexical: elem.lexical,
        };
        let Some(dims) = self.dims(&elem, scope, None) else {
            return;
        };
        if !self.check_element_keys(outer, &dims, &elem) {
            return;
        }
        let indices = expand_indices(&dims);
        let mut nodes = Vec::with_capacity(indices.len());
        for idx in &indices {
            let Some(m) = self.element_modifier(outer, idx, &dims, &elem) else {
                return;
            };
            let child_path = format!("{path}[{}]", index_text(idx));
            match self.instantiate(class, child_path, Some(id), m, depth + 1, stack) {
                Some(child) => nodes.push(child),
                None => return,
            }
        }
        Rc::make_mut(self.nodes[id].elements.at_mut(k)).kind =
            ElemKind::CompositeArray { dims, nodes };
    }

    /// Whether every value given to a single element (key `[i]` of `m`) names an element of
    /// an array with dimensions `dims`; reports those that do not.
    fn check_element_keys(&mut self, m: &Modifier, dims: &[usize], elem: &Elem) -> bool {
        let mut ok = true;
        for (key, sub) in &m.subs {
            let Some(inner) = key.strip_prefix('[').and_then(|k| k.strip_suffix(']')) else {
                continue;
            };
            let idx: Vec<usize> = inner.split(',').filter_map(|i| i.parse().ok()).collect();
            let inside = idx.len() == dims.len() && idx.iter().zip(dims).all(|(i, n)| i <= n);
            if !inside {
                ok = false;
                self.error(
                    Diagnostic::error(
                        codes::UNKNOWN_MODIFIER,
                        format!(
                            "`{}` has no element {key}: its size is [{}]",
                            elem.name,
                            index_text(dims)
                        ),
                    )
                    .with_primary(sub.loc.unwrap_or(elem.loc), "no such element")
                    .with_hint("give an index within the array's size"),
                );
            }
        }
        ok
    }

    /// The part of the modifier `m` of an array of components that applies to its element
    /// `idx`: a value written with `each` applies whole; an array value (a literal `{...}` or
    /// an array parameter) gives its element `idx`; a scalar value applies to every element.
    /// `None` after an error (an array value of the wrong size).
    /// A modifier kept under the key `[i]` (see [`element_key`]) is merged on top for element `i`.
    fn element_modifier(
        &mut self,
        m: &Modifier,
        idx: &[usize],
        dims: &[usize],
        elem: &Elem,
    ) -> Option<Modifier> {
        if m.binding.is_none() && m.subs.is_empty() {
            return Some(m.clone());
        }
        let binding = match &m.binding {
            Some(b) if !m.each => {
                Some(self.element_bound(b, idx, dims, m.loc.unwrap_or(elem.loc), elem)?)
            }
            other => other.clone(),
        };
        let mut subs = FxIndexMap::default();
        for (name, sub) in &m.subs {
            if name.starts_with('[') {
                continue;
            }
            let sub = if m.each {
                sub.clone()
            } else {
                self.element_modifier(sub, idx, dims, elem)?
            };
            subs.insert(name.clone(), sub);
        }
        let out = Modifier {
            binding,
            subs,
            loc: m.loc,
            each: false,
            redeclare: m.redeclare.clone(),
        };
        Some(match element_sub(m, idx) {
            Some(at) => out.merged(at),
            None => out,
        })
    }

    /// The element `idx` of the modifier value `b` of an array of components (see
    /// [`Flattener::element_modifier`]).
    pub(super) fn element_bound(
        &mut self,
        b: &Bound,
        idx: &[usize],
        dims: &[usize],
        loc: Loc,
        elem: &Elem,
    ) -> Option<Bound> {
        let Bound::Ast(e, scope) = b else {
            return Some(b.clone());
        };
        let literal_len = match &e.kind {
            ast::ExprKind::Array(items) => Some(items.len()),
            ast::ExprKind::Matrix(rows) => Some(rows.len()),
            _ => None,
        };
        if literal_len.is_some_and(|n| Some(&n) != dims.first()) {
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "this modifier value has {} elements, but `{}` has {}",
                        literal_len.unwrap_or(0),
                        elem.name,
                        dims.first().copied().unwrap_or(0)
                    ),
                )
                .with_primary(loc, "array value of the wrong size")
                .with_hint("give one value per element of the array, or write `each` for one value for all"),
            );
            return None;
        }
        if let Some(x) = literal_element(e, idx) {
            return Some(Bound::Ast(Rc::new(x), *scope));
        }
        if !matches!(
            e.kind,
            ast::ExprKind::Ref(_)
                | ast::ExprKind::Call { .. }
                | ast::ExprKind::Reduction { func: None, .. }
        ) {
            return Some(b.clone());
        }
        match self.eval_bound(b) {
            Some(v @ super::eval::Val::Arr(_)) => match v.index(idx) {
                Some(x) => Some(Bound::Value(x)),
                None => {
                    self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "this modifier value has size {:?}, but `{}` has no element [{}] in it",
                                v.shape(),
                                elem.name,
                                index_text(idx)
                            ),
                        )
                        .with_primary(loc, "array value of the wrong size")
                        .with_hint("give one value per element of the array, or write `each` for one value for all"),
                    );
                    None
                }
            },
            _ => Some(b.clone()),
        }
    }

    /// Gathers the elements and equations of `class` and its bases into `elements`/`equations`.
    fn collect(
        &mut self,
        class: ClassId,
        ext_mod: &Modifier,
        elements: &mut Elements,
        equations: &mut Vec<PendingEq>,
        stack: &mut Vec<ClassId>,
    ) {
        if stack.contains(&class) {
            let e = self.table.get(class);
            let loc = e.loc(e.def.name.span);
            let cycle: Vec<String> = stack
                .iter()
                .skip_while(|c| **c != class)
                .map(|c| self.table.get(*c).full_name.clone())
                .chain(std::iter::once(e.full_name.clone()))
                .collect();
            self.error(
                Diagnostic::error(
                    codes::RECURSIVE_EXTENDS,
                    format!("recursive extends: {}", cycle.join(" extends ")),
                )
                .with_primary(loc, "this class extends itself")
                .with_hint("remove one `extends` of the cycle"),
            );
            return;
        }
        stack.push(class);
        let entry = self.table.get(class).clone();
        let def = entry.def.clone();
        match &def.body {
            ClassBody::Parts {
                elements: elems,
                equations: eqs,
                algorithms,
                ..
            } => {
                for el in elems {
                    match &el.kind {
                        ElementKind::Extends(x) => {
                            let base = (&x.base, x.modification.as_ref());
                            self.collect_base(class, base, ext_mod, elements, equations, stack);
                        }
                        ElementKind::Component(c) => {
                            let loc = entry.loc(el.span);
                            let outer = ext_mod.subs.get(&c.name.name);
                            let protected = el.visibility == ast::Visibility::Protected;
                            let own = Scope {
                                node: usize::MAX,
                                lexical: class,
                            };
                            if let Some(mut e) =
                                self.declared_elem(c, own, loc, protected, outer, ext_mod)
                            {
                                // an element of the body that redeclares an inherited one
                                let old = c
                                    .prefixes
                                    .redeclare
                                    .then(|| elements.position(&c.name.name))
                                    .flatten()
                                    .map(|k| Rc::clone(elements.at(k)));
                                if let Some(old) = old {
                                    self.replace_elem(&mut e, &old, loc);
                                }
                                elements.insert(Rc::new(e));
                            }
                        }
                        ElementKind::Class(_) | ElementKind::Import(_) => {}
                    }
                }
                for (section, sec) in eqs.iter().enumerate() {
                    for index in 0..sec.equations.len() {
                        equations.push(PendingEq {
                            def: Rc::clone(&def),
                            section,
                            index,
                            lexical: class,
                            initial: sec.initial,
                            algorithm: false,
                        });
                    }
                }
                for (section, sec) in algorithms.iter().enumerate() {
                    equations.push(PendingEq {
                        def: Rc::clone(&def),
                        section,
                        index: 0,
                        lexical: class,
                        initial: sec.initial,
                        algorithm: true,
                    });
                }
            }
            ClassBody::Short { base, .. } if builtin_base(base).is_some() => {}
            // `model B = A(mods)` is collected as `extends A(mods)`: its modifiers (and class
            // redeclarations) apply under the ones from outside
            ClassBody::Short {
                base, modification, ..
            } => {
                let base = (base, modification.as_ref());
                self.collect_base(class, base, ext_mod, elements, equations, stack);
            }
            ClassBody::Enumeration { .. } => {}
        }
        stack.pop();
    }

    /// Collects the base class `name(modification)` that `class` extends (or defines itself
    /// as), with the modifier written there under `ext_mod`, the one from outside.
    fn collect_base(
        &mut self,
        class: ClassId,
        (name, modification): (&ast::Name, Option<&ast::Modification>),
        ext_mod: &Modifier,
        elements: &mut Elements,
        equations: &mut Vec<PendingEq>,
        stack: &mut Vec<ClassId>,
    ) {
        match self.table.lookup_name(name, Some(class), true) {
            Ok(b) => {
                let scope = Scope {
                    node: usize::MAX,
                    lexical: class,
                };
                let m = modification
                    .map(|m| self.modifier_from_ast(m, scope))
                    .unwrap_or_default()
                    .merged(ext_mod);
                self.collect(b, &m, elements, equations, stack);
            }
            Err(d) => self.error(d),
        }
    }

    /// The kind of a declared component, the prefixes its type contributes and, for a
    /// composite reached through short class definitions (`model B = A(k = 2)`), their
    /// modifiers (to apply under the component's own). `subst` is the class that replaces
    /// the declared type (a class redeclaration).
    pub(super) fn element_type(
        &mut self,
        c: &ast::Component,
        lexical: ClassId,
        subst: Option<ClassId>,
    ) -> Option<ElementType> {
        if let (Some(b), None) = (builtin_base(&c.type_name), subst) {
            return Some((
                ElemKind::Scalar {
                    base: b,
                    type_mods: Rc::default(),
                    enumeration: None,
                },
                None,
                None,
                Modifier::default(),
            ));
        }
        let found = match subst {
            Some(x) => Ok(x),
            None => self.table.lookup_name(&c.type_name, Some(lexical), false),
        };
        let mut class = match found {
            Ok(x) => x,
            Err(d) => {
                self.error(d);
                return None;
            }
        };
        // follow short class definitions down to a built-in type or a full class
        let mut mods = Modifier::default();
        let mut var = None;
        let mut caus = None;
        let mut chain: Vec<ClassId> = vec![];
        loop {
            if chain.contains(&class) || chain.len() > MAX_DEPTH {
                let names: Vec<String> = chain
                    .iter()
                    .skip_while(|c| **c != class)
                    .chain(std::iter::once(&class))
                    .map(|c| self.table.get(*c).full_name.clone())
                    .collect();
                let e = self.table.get(class);
                let loc = e.loc(e.def.name.span);
                self.error(
                    Diagnostic::error(
                        codes::RECURSIVE_EXTENDS,
                        format!(
                            "the type of `{}` is defined by itself: {}",
                            c.name.name,
                            names.join(" = ")
                        ),
                    )
                    .with_primary(loc, "this definition refers back to itself")
                    .with_secondary(self.table.get(lexical).loc(c.type_name.span), "used here")
                    .with_hint("define the type from a built-in type such as `Real`"),
                );
                return None;
            }
            chain.push(class);
            let entry = self.table.get(class).clone();
            match &entry.def.body {
                ClassBody::Short {
                    prefixes,
                    base,
                    modification,
                    ..
                } => {
                    var = var.or(prefixes.variability);
                    caus = caus.or(prefixes.causality);
                    let m = modification
                        .as_ref()
                        .map(|m| {
                            self.modifier_from_ast(
                                m,
                                Scope {
                                    node: usize::MAX,
                                    lexical: class,
                                },
                            )
                        })
                        .unwrap_or_default();
                    mods = m.merged(&mods);
                    if let Some(b) = builtin_base(base) {
                        return Some((
                            ElemKind::Scalar {
                                base: b,
                                type_mods: Rc::new(mods),
                                enumeration: None,
                            },
                            var,
                            caus,
                            Modifier::default(),
                        ));
                    }
                    match self.table.lookup_name(base, Some(class), true) {
                        Ok(b) => class = b,
                        Err(d) => {
                            self.error(d);
                            return None;
                        }
                    }
                }
                ClassBody::Parts { .. } => {
                    if matches!(entry.def.kind, ClassKind::Type) {
                        return Some((
                            ElemKind::Scalar {
                                base: Base::Real,
                                type_mods: Rc::new(mods),
                                enumeration: None,
                            },
                            var,
                            caus,
                            Modifier::default(),
                        ));
                    }
                    return Some((ElemKind::Composite { class, node: None }, var, caus, mods));
                }
                // an enumeration value is the Integer position of its literal (1, 2, ...)
                ClassBody::Enumeration { .. } => {
                    return Some((
                        ElemKind::Scalar {
                            base: Base::Integer,
                            type_mods: Rc::new(mods),
                            enumeration: Some(class),
                        },
                        var,
                        caus,
                        Modifier::default(),
                    ));
                }
            }
        }
    }

    /// The description of a variable of `elem`: its description string, and for an
    /// enumeration the names of the values (`Gear: 1 = low, 2 = high`), which the results
    /// carry because the values are stored as Integers.
    fn described(&self, elem: &Elem, enumeration: Option<ClassId>) -> Option<String> {
        let own = elem.description.as_deref().map(str::to_string);
        let Some(e) = enumeration else {
            return own;
        };
        let entry = self.table.get(e);
        let ClassBody::Enumeration { literals, .. } = &entry.def.body else {
            return own;
        };
        let names: Vec<String> = literals
            .iter()
            .enumerate()
            .map(|(k, (l, _))| format!("{} = {}", k + 1, l.name))
            .collect();
        let values = format!("{}: {}", entry.def.name.name, names.join(", "));
        Some(match own {
            Some(d) if !d.is_empty() => format!("{d} ({values})"),
            _ => values,
        })
    }

    /// Converts an AST modification into a [`Modifier`] whose expressions are evaluated in `scope`.
    pub fn modifier_from_ast(&mut self, m: &ast::Modification, scope: Scope) -> Modifier {
        let source = self.source_of(scope.lexical);
        let mut out = Modifier {
            binding: None,
            subs: FxIndexMap::default(),
            loc: Some(Loc::new(source, m.span)),
            each: false,
            redeclare: None,
        };
        if let Some(b) = &m.binding {
            out.binding = Some(Bound::Ast(Rc::new(b.clone()), scope));
        }
        // the first value given twice in this modification: (first, second)
        let mut duplicate: Option<(Option<Loc>, Option<Loc>, String)> = None;
        for a in &m.args {
            let mut sub = a
                .modification
                .as_ref()
                .map(|mm| self.modifier_from_ast(mm, scope))
                .unwrap_or_default();
            sub.loc = Some(Loc::new(source, a.span));
            sub.each = a.each;
            if let Some(r) = &a.redeclare {
                sub.redeclare = self.redeclared(r, scope, Loc::new(source, a.span));
            }
            // dotted names `w.start = 1` nest
            let parts: Vec<&str> = a.name.parts.iter().map(|p| p.name.as_str()).collect();
            let mut target = &mut out;
            for p in &parts[..parts.len() - 1] {
                target = target.subs.entry(p.to_string()).or_default();
            }
            let last = parts[parts.len() - 1].to_string();
            let prev = target.subs.shift_remove(&last).unwrap_or_default();
            if duplicate.is_none() {
                if let Some((first, second)) = Modifier::given_twice(&prev, &sub) {
                    duplicate = Some((first, second, name_text(&a.name)));
                }
            }
            target.subs.insert(last, prev.merged(&sub));
        }
        if let Some((first, second, name)) = duplicate {
            let at = second.unwrap_or(Loc::new(source, m.span));
            // a class modified in several instances converts this modification once for each
            let message = format!("`{name}` is modified twice in the same modification");
            let seen = self
                .diagnostics
                .iter()
                .any(|d| d.message == message && d.labels.first().is_some_and(|l| l.loc == at));
            if !seen {
                let mut d = Diagnostic::error(codes::INVALID, message)
                .with_primary(at, "given again here")
                .with_hint("give each element or attribute one value per modification; remove the repeated one");
                if let Some(f) = first {
                    d = d.with_secondary(f, "first given here");
                }
                self.diagnostics.push(d);
            }
        }
        out
    }

    /// Gives modifiers collected from a class body (scope node not yet known) the node of the
    /// instance they were written in, before they are passed down to a component's instance.
    /// Outer modifiers arrive with their scope already set.
    fn fix_scopes(m: &mut Modifier, node: usize) {
        if let Some(Bound::Ast(_, s)) = &mut m.binding {
            if s.node == usize::MAX {
                s.node = node;
            }
        }
        if let Some(r) = &mut m.redeclare {
            if let super::redeclare::Redeclared::Component { scope, .. } = &**r {
                if scope.node == usize::MAX {
                    if let super::redeclare::Redeclared::Component { scope, .. } = Rc::make_mut(r) {
                        scope.node = node;
                    }
                }
            }
        }
        for v in m.subs.values_mut() {
            Self::fix_scopes(v, node);
        }
    }

    /// Declares the scalar variables of the tree below `root`.
    /// The variable table is sized for the scalar elements first (each declares at least one
    /// variable unless removed), so that it is not copied as it grows.
    fn declare(&mut self, root: usize) {
        let scalars: usize = self
            .nodes
            .iter()
            .map(|n| {
                n.elements
                    .iter()
                    .filter(|e| matches!(e.kind, ElemKind::Scalar { .. }))
                    .count()
            })
            .sum();
        self.model.variables.reserve(scalars);
        self.declare_node(root);
    }

    fn declare_node(&mut self, id: usize) {
        for k in 0..self.nodes[id].elements.len() {
            let elem = Rc::clone(self.nodes[id].elements.at(k));
            match &elem.kind {
                ElemKind::Composite {
                    node: Some(child), ..
                } => self.declare_node(*child),
                ElemKind::CompositeArray { nodes, .. } => {
                    for &child in nodes {
                        self.declare_node(child);
                    }
                }
                ElemKind::Scalar {
                    base,
                    type_mods,
                    enumeration,
                } => self.declare_scalar(id, k, &elem, *base, type_mods, *enumeration),
                _ => {}
            }
        }
    }

    /// Declares the variables of the scalar element `elem` (position `pos`) of node `node`.
    fn declare_scalar(
        &mut self,
        node: usize,
        pos: usize,
        elem: &Elem,
        base: Base,
        type_mods: &Modifier,
        enumeration: Option<ClassId>,
    ) {
        let scope = Scope {
            node,
            lexical: elem.lexical,
        };
        let description = self.described(elem, enumeration);
        let path = &self.nodes[node].path;
        let mut full = dotted(path, &elem.name);
        // the type's modifier with the declaration's on top; most declarations change nothing
        // of their type's attributes, or their type has none, and then one side is the result
        let is_empty = |m: &Modifier| m.binding.is_none() && m.subs.is_empty();
        let merged;
        let m: &Modifier = if is_empty(&elem.modifier) {
            type_mods
        } else if is_empty(type_mods) {
            &elem.modifier
        } else {
            merged = Modifier::clone(type_mods).merged(&elem.modifier);
            &merged
        };
        // attributes
        const ATTRS: [&str; 9] = [
            "start",
            "fixed",
            "nominal",
            "min",
            "max",
            "unit",
            "displayUnit",
            "stateSelect",
            "quantity",
        ];
        for (k, v) in &m.subs {
            if !ATTRS.contains(&k.as_str()) && !k.starts_with('[') {
                let loc = v.loc.unwrap_or(elem.loc);
                let mut d = Diagnostic::error(
                    codes::UNKNOWN_MODIFIER,
                    format!("`{full}` is a scalar and has no attribute `{k}`"),
                )
                .with_primary(loc, "unknown modifier");
                if let Some(s) = closest(k, ATTRS.iter().copied()) {
                    d = d.with_hint(format!("did you mean `{s}`?"));
                }
                self.error(d);
            }
        }
        let binding = m.binding.as_ref().map(|b| b.at(node));
        let dims = self.dims(elem, scope, binding.as_ref());
        let Some(dims) = dims else { return };
        if base == Base::String {
            return;
        }
        let kind = match (elem.variability, base) {
            (Some(ast::Variability::Constant), _) => VarKind::Constant,
            (Some(ast::Variability::Parameter), _) => VarKind::Parameter,
            (Some(ast::Variability::Discrete), _) => VarKind::Discrete,
            (None, Base::Integer | Base::Boolean) => VarKind::Discrete,
            _ => VarKind::Continuous,
        };
        let ty = match base {
            Base::Real => ScalarType::Real,
            Base::Integer => ScalarType::Integer,
            _ => ScalarType::Boolean,
        };
        let causality = if node == 0 {
            elem.causality.map(|c| match c {
                ast::Causality::Input => Causality::Input,
                ast::Causality::Output => Causality::Output,
            })
        } else {
            None
        };
        let unit = m.subs.get("unit").and_then(|u| self.string_attr(u));
        let state_select = m
            .subs
            .get("stateSelect")
            .and_then(|s| self.state_select(s, node))
            .unwrap_or_default();
        let fixed = m
            .subs
            .get("fixed")
            .and_then(|f| f.binding.as_ref())
            .and_then(|b| self.eval_bound_bool(&b.at(node)));
        // `parameter Real p(fixed = false)`: computed by the initial equations, constant
        // afterwards; it becomes an unknown with der(p) = 0 and its start value as the guess
        let free_parameter =
            kind == VarKind::Parameter && ty == ScalarType::Real && fixed == Some(false);
        let kind = if free_parameter {
            if binding.is_some() {
                let at = m.loc.unwrap_or(elem.loc);
                self.error(
                    Diagnostic::error(
                        codes::UNSUPPORTED,
                        format!("`{full}` has `fixed = false` and a binding"),
                    )
                    .with_primary(at, "binding of a parameter computed at initialization")
                    .with_hint("give its value by an `initial equation` and its guess by `start`"),
                );
                return;
            }
            VarKind::Continuous
        } else {
            kind
        };
        if !self.check_element_keys(m, &dims, elem) {
            return;
        }
        let indices = expand_indices(&dims);
        let array_value =
            if dims.is_empty() || !matches!(kind, VarKind::Parameter | VarKind::Constant) {
                None
            } else {
                binding.as_ref().map(|b| self.eval_bound(b))
            };
        // an attribute value of the wrong size is reported once, not for every element
        let mut bad_attr = [false; 4];
        for idx in indices {
            let name = if idx.is_empty() {
                // the only index tuple of a scalar: its name is the element's
                std::mem::take(&mut full)
            } else {
                format!("{full}[{}]", index_text(&idx))
            };
            let v = FlatVariable {
                name,
                kind,
                ty,
                causality,
                flow: elem.flow,
                start: None,
                fixed,
                nominal: None,
                min: None,
                max: None,
                unit: unit.clone(),
                state_select,
                binding: None,
                value: None,
                structural: !dims.is_empty(),
                description: description.clone(),
                loc: elem.loc,
            };
            let id = self.model.variables.len();
            if node != 0 && elem.causality == Some(ast::Causality::Input) {
                let top = v.name.split(['.', '[']).next().unwrap_or_default();
                let decl = self.nodes[0]
                    .elements
                    .position(top)
                    .map_or(elem.loc, |k| self.nodes[0].elements.at(k).loc);
                self.model.component_inputs.push((id, decl));
            }
            self.model.variables.insert(v.name.clone(), v);
            if free_parameter {
                self.model.equations.push(FlatEquation {
                    lhs: Expr::Der(Box::new(Expr::Var(id))),
                    rhs: Expr::Const(0.0),
                    origin: EquationOrigin::Binding(self.model.var(id).name.clone()),
                    loc: elem.loc,
                });
            }
            if idx.is_empty() {
                self.nodes[node].scalar_vars[pos] = Some(id);
            } else if idx.iter().all(|i| *i == 1) {
                self.array_vars
                    .insert(self.flat_name(node, pos), (id, dims.clone()));
            }
            for (k, key) in ["start", "nominal", "min", "max"].iter().enumerate() {
                if let Some(a) = m.subs.get(*key).filter(|_| !bad_attr[k]) {
                    if let Some(b) = &a.binding {
                        let b = b.at(node);
                        // an array's attribute: its element `idx` (`start = {1, 2, 3}`)
                        let b = if idx.is_empty() || a.each {
                            Some(b)
                        } else {
                            self.element_bound(&b, &idx, &dims, a.loc.unwrap_or(elem.loc), elem)
                        };
                        match b {
                            Some(b) => self.pending_attrs.push((id, k, b)),
                            None => bad_attr[k] = true,
                        }
                    }
                }
            }
            let element_value = if idx.is_empty() {
                None
            } else {
                element_sub(m, &idx).and_then(|o| o.binding.as_ref())
            };
            if let Some(b) = element_value {
                // a value for this element alone (`--set 'ratios[2]=1.9'`)
                self.pending_bindings.push((id, b.at(node)));
            } else if let Some(b) = &binding {
                if idx.is_empty() {
                    self.pending_bindings.push((id, b.clone()));
                } else if let Some(Some(val)) = &array_value {
                    if let Some(x) = val.index(&idx) {
                        self.model.variables[id].binding = Some(Expr::Const(x));
                        self.model.variables[id].value = Some(x);
                    }
                } else if (!matches!(kind, VarKind::Parameter | VarKind::Constant)
                    || matches!(array_value, Some(None)))
                    && idx.iter().all(|i| *i == 1)
                {
                    // `Real y[3] = A*x`: equations for all elements, once all variables exist;
                    // a parameter array without a compile-time value (`p = f({1, 2})`): a
                    // binding per element
                    self.pending_array_bindings.push((
                        id,
                        dims.clone(),
                        b.clone(),
                        full.clone(),
                        elem.loc,
                    ));
                }
            }
        }
    }

    fn dims(&mut self, elem: &Elem, scope: Scope, binding: Option<&Bound>) -> Option<Vec<usize>> {
        let subs = &elem.dims;
        if subs.is_empty() {
            return Some(vec![]);
        }
        let reported = self.diagnostics.len();
        let bval = if subs.iter().any(|s| matches!(s, ast::Subscript::Colon(_))) {
            binding.and_then(|b| self.eval_bound(b))
        } else {
            None
        };
        if bval.is_none() && self.diagnostics.len() > reported {
            // the binding's own error says why its size is unknown
            return None;
        }
        let shape = bval.as_ref().map(|v| v.shape()).unwrap_or_default();
        let mut dims = vec![];
        for (k, s) in subs.iter().enumerate() {
            match s {
                ast::Subscript::Colon(span) => match shape.get(k) {
                    Some(n) => dims.push(*n),
                    None => {
                        let loc = Loc::new(self.source_of(elem.lexical), *span);
                        self.error(
                            Diagnostic::error(
                                codes::NOT_CONSTANT,
                                format!("the size of `{}` cannot be inferred", elem.name),
                            )
                            .with_primary(
                                loc,
                                "`:` needs a binding whose size is known at compile time",
                            ),
                        );
                        return None;
                    }
                },
                ast::Subscript::Expr(e) => {
                    let n = self.eval_num(e, scope)?;
                    if n < 0.0 || n.fract() != 0.0 || n > 1e6 {
                        let loc = Loc::new(self.source_of(elem.lexical), e.span);
                        self.error(
                            Diagnostic::error(
                                codes::INVALID,
                                format!("array size {n} is not a valid size"),
                            )
                            .with_primary(loc, "here"),
                        );
                        return None;
                    }
                    dims.push(n as usize);
                }
            }
        }
        Some(dims)
    }

    fn string_attr(&mut self, m: &Modifier) -> Option<String> {
        match &m.binding {
            Some(Bound::Ast(e, _)) => match &e.kind {
                ast::ExprKind::String(s) => Some(s.clone()),
                _ => None,
            },
            _ => None,
        }
    }

    /// The `stateSelect` attribute `m` of a variable of the instance `node`.
    fn state_select(&mut self, m: &Modifier, node: usize) -> Option<StateSelect> {
        let Some(Bound::Ast(e, scope)) = m.binding.as_ref().map(|b| b.at(node)) else {
            return None;
        };
        let literal = matches!(&e.kind, ast::ExprKind::Ref(r) if r.parts.len() == 2 && r.parts[0].ident.name == "StateSelect");
        if !literal {
            // a parameter of type StateSelect
            let v = self.eval_bound(&Bound::Ast(e.clone(), scope))?;
            return match v {
                super::eval::Val::Num(x) => [
                    StateSelect::Never,
                    StateSelect::Avoid,
                    StateSelect::Default,
                    StateSelect::Prefer,
                    StateSelect::Always,
                ]
                .get((x as usize).wrapping_sub(1))
                .copied(),
                _ => None,
            };
        }
        if let ast::ExprKind::Ref(r) = &e.kind {
            let last = r.parts.last()?.ident.name.as_str();
            return Some(match last {
                "never" => StateSelect::Never,
                "avoid" => StateSelect::Avoid,
                "default" => StateSelect::Default,
                "prefer" => StateSelect::Prefer,
                "always" => StateSelect::Always,
                _ => {
                    let loc = Loc::new(self.source_of(scope.lexical), e.span);
                    self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            format!("`{last}` is not a StateSelect value"),
                        )
                        .with_primary(loc, "here")
                        .with_hint("use StateSelect.never, avoid, default, prefer or always"),
                    );
                    return None;
                }
            });
        }
        None
    }

    /// Converts the bindings of declared variables (after all variables exist).
    fn convert_bindings(&mut self) {
        for (id, k, b) in std::mem::take(&mut self.pending_attrs) {
            let e = Some(self.bound_expr(&b));
            let v = &mut self.model.variables[id];
            match k {
                0 => v.start = e,
                1 => v.nominal = e,
                2 => v.min = e,
                _ => v.max = e,
            }
        }
        let pending = std::mem::take(&mut self.pending_bindings);
        for (id, b) in pending {
            let e = self.bound_expr(&b);
            let var = &self.model.variables[id];
            if matches!(var.kind, VarKind::Parameter | VarKind::Constant) {
                if let Some(what) = self.time_varying_part(&e) {
                    let loc = match &b {
                        Bound::Ast(x, s) => Loc::new(self.source_of(s.lexical), x.span),
                        Bound::Value(_) => var.loc,
                    };
                    let (kind, name) = (var.kind, var.name.clone());
                    let kind = if kind == VarKind::Constant {
                        "constant"
                    } else {
                        "parameter"
                    };
                    self.error(
                        Diagnostic::error(
                            codes::INVALID,
                            format!("the binding of {kind} `{name}` uses {what}, which changes in time"),
                        )
                        .with_primary(loc, "not a parameter expression")
                        .with_hint(format!(
                            "bind a {kind} to constants and parameters only, or declare `{name}` without `{kind}`"
                        )),
                    );
                    continue;
                }
                // evaluated through the instance tree, which reports cycles and missing values
                if let Some(super::eval::Val::Num(x)) = self.eval_bound(&b) {
                    self.model.variables[id].value = Some(x);
                }
                self.model.variables[id].binding = Some(e);
            } else {
                let name = var.name.clone();
                let loc = match &b {
                    Bound::Ast(x, s) => Loc::new(self.source_of(s.lexical), x.span),
                    Bound::Value(_) => var.loc,
                };
                self.model.equations.push(FlatEquation {
                    lhs: Expr::Var(id),
                    rhs: e,
                    origin: EquationOrigin::Binding(name),
                    loc,
                });
            }
        }
        for (first, dims, b, name, decl) in std::mem::take(&mut self.pending_array_bindings) {
            let eqs = match &b {
                Bound::Ast(x, s) => {
                    let loc = Loc::new(self.source_of(s.lexical), x.span);
                    self.array_binding((first, &dims), (x, *s), EquationOrigin::Binding(name), loc)
                }
                Bound::Value(v) => Ok((0..dims.iter().product::<usize>())
                    .map(|k| FlatEquation {
                        lhs: Expr::Var(first + k),
                        rhs: Expr::Const(*v),
                        origin: EquationOrigin::Binding(name.clone()),
                        loc: decl,
                    })
                    .collect()),
            };
            match eqs {
                Ok(eqs)
                    if matches!(
                        self.model.variables[first].kind,
                        VarKind::Parameter | VarKind::Constant
                    ) =>
                {
                    for (k, eq) in eqs.into_iter().enumerate() {
                        self.model.variables[first + k].binding = Some(eq.rhs);
                    }
                }
                Ok(eqs) => self.model.equations.extend(eqs),
                Err(d) => self.error(d),
            }
        }
        for (path, class, b) in std::mem::take(&mut self.pending_record_bindings) {
            self.record_binding(&path, class, &b);
        }
        // parameter values
        for id in 0..self.model.variables.len() {
            let v = &self.model.variables[id];
            if matches!(v.kind, VarKind::Parameter | VarKind::Constant) && v.value.is_none() {
                let name = v.name.clone();
                if let Some(x) = self.param_value(&name) {
                    self.model.variables[id].value = Some(x);
                }
            }
        }
        // Integer values are computed in f64: one outside the Integer range has overflowed
        let (lo, hi) = (crate::dae::INTEGER_MIN, crate::dae::INTEGER_MAX);
        let overflowed: Vec<(String, f64, Loc)> = self
            .model
            .variables
            .values()
            .filter(|v| v.ty == ScalarType::Integer)
            .filter_map(|v| v.value.map(|x| (v, x)))
            .filter(|(_, x)| !(lo..=hi).contains(x))
            .map(|(v, x)| (v.name.clone(), x, v.loc))
            .collect();
        for (name, x, loc) in overflowed {
            self.error(
                Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "the Integer `{name}` evaluates to {x}, outside the Integer range {lo}..{hi} (the arithmetic overflows)"
                    ),
                )
                .with_primary(loc, "Integer out of range")
                .with_hint("declare it Real if it must hold values this large"),
            );
        }
    }

    /// What makes `e` vary in time, if anything does: `der`, `pre`, `time`, an event operator
    /// or a continuous or discrete variable.
    fn time_varying_part(&self, e: &Expr) -> Option<String> {
        let mut found = None;
        e.walk(&mut |n| {
            if found.is_some() {
                return;
            }
            found = match n {
                Expr::Der(_) => Some("`der(...)`".to_string()),
                Expr::Pre(_) => Some("`pre(...)`".to_string()),
                Expr::Time => Some("`time`".to_string()),
                Expr::Initial | Expr::Terminal | Expr::Sample(..) => {
                    Some("an event operator".to_string())
                }
                Expr::Var(v) => {
                    let var = &self.model.variables[*v];
                    matches!(var.kind, VarKind::Continuous | VarKind::Discrete)
                        .then(|| format!("the variable `{}`", var.name))
                }
                _ => None,
            };
        });
        found
    }

    fn convert_equations(&mut self, id: usize) {
        let eqs = Rc::clone(&self.nodes[id].equations);
        let path = self.nodes[id].path.clone();
        for pe in eqs.iter() {
            let scope = Scope {
                node: id,
                lexical: pe.lexical,
            };
            if let Some(eq) = pe.equation() {
                self.flatten_equation(eq, scope, pe.initial, &path, &mut vec![]);
            } else if let Some(sec) = pe.algorithm() {
                self.flatten_algorithm(sec, scope, &path);
            }
        }
        for k in 0..self.nodes[id].elements.len() {
            match &self.nodes[id].elements.at(k).kind {
                ElemKind::Composite {
                    node: Some(child), ..
                } => {
                    let child = *child;
                    self.convert_equations(child);
                }
                ElemKind::CompositeArray { nodes, .. } => {
                    for child in nodes.clone() {
                        self.convert_equations(child);
                    }
                }
                _ => {}
            }
        }
    }

    fn finish_discrete(&mut self) {
        for id in self.assigned_in_when.clone() {
            let v = &mut self.model.variables[id];
            if v.kind == VarKind::Continuous {
                v.kind = VarKind::Discrete;
            }
        }
    }

    /// A table for the interpolation built-ins from an array parameter's value.
    pub fn table_for(&mut self, name: &str, rows: Vec<Vec<f64>>) -> usize {
        if let Some(id) = self.table_ids.get(name) {
            return *id;
        }
        let id = self.model.tables.len();
        self.model.tables.push(Table {
            name: name.to_string(),
            rows,
        });
        self.table_ids.insert(name.to_string(), id);
        id
    }

    fn read_annotation(&mut self, model: ClassId) {
        let def = self.table.get(model).def.clone();
        let ClassBody::Parts {
            annotation: Some(a),
            ..
        } = &def.body
        else {
            return;
        };
        for arg in &a.modification.args {
            let key = name_text(&arg.name);
            let Some(m) = &arg.modification else { continue };
            match key.as_str() {
                "experiment" => {
                    let mut ex = Experiment::default();
                    for a in &m.args {
                        let v = a
                            .modification
                            .as_ref()
                            .and_then(|mm| mm.binding.as_ref())
                            .and_then(literal_number);
                        match name_text(&a.name).as_str() {
                            "StartTime" => ex.start_time = v,
                            "StopTime" => ex.stop_time = v,
                            "Tolerance" => ex.tolerance = v,
                            "Interval" => ex.interval = v,
                            _ => {}
                        }
                    }
                    self.model.experiment = ex;
                }
                "__hmc" => {
                    self.model.vendor_annotation = annotation_record(m);
                }
                _ => {}
            }
        }
    }
}

fn literal_number(e: &ast::Expr) -> Option<f64> {
    match &e.kind {
        ast::ExprKind::Integer(i) => Some(*i as f64),
        ast::ExprKind::Real(r) => Some(*r),
        ast::ExprKind::Unary {
            op: ast::UnaryOp::Neg,
            operand,
        } => literal_number(operand).map(|x| -x),
        _ => None,
    }
}

fn annotation_record(m: &ast::Modification) -> IndexMap<String, AnnotationValue> {
    let mut out = IndexMap::new();
    for a in &m.args {
        let key = name_text(&a.name);
        let Some(mm) = &a.modification else { continue };
        let v = if !mm.args.is_empty() {
            AnnotationValue::Record(annotation_record(mm))
        } else if let Some(b) = &mm.binding {
            match &b.kind {
                ast::ExprKind::String(s) => AnnotationValue::String(s.clone()),
                ast::ExprKind::Bool(x) => AnnotationValue::Bool(*x),
                _ => match literal_number(b) {
                    Some(x) => AnnotationValue::Number(x),
                    None => continue,
                },
            }
        } else {
            continue;
        };
        out.insert(key, v);
    }
    out
}

/// `path.name`, or `name` at the top level (`path` empty).
pub(super) fn dotted(path: &str, name: &str) -> String {
    if path.is_empty() {
        return name.to_string();
    }
    let mut s = String::with_capacity(path.len() + 1 + name.len());
    s.push_str(path);
    s.push('.');
    s.push_str(name);
    s
}

/// `("J", "[2]")` for a modifier name `J[2]` that gives a value to one element of an array
/// (from `--set`), the subscripts without blanks; `None` for other names.
fn element_key(name: &str) -> Option<(&str, String)> {
    let (base, rest) = name.split_once('[')?;
    let inner = rest.strip_suffix(']')?;
    let idx: Option<Vec<usize>> = inner
        .split(',')
        .map(|i| i.trim().parse::<usize>().ok().filter(|i| *i > 0))
        .collect();
    Some((base, format!("[{}]", index_text(&idx?))))
}

/// The subscripts of an array element as written in its name: `2` or `1,3`.
pub(super) fn index_text(idx: &[usize]) -> String {
    use std::fmt::Write;
    let mut text = String::with_capacity(4 * idx.len());
    for (k, i) in idx.iter().enumerate() {
        if k > 0 {
            text.push(',');
        }
        // writing into a String cannot fail
        let _ = write!(text, "{i}");
    }
    text
}

/// The modifier that `m` keeps under the key `[idx]` for one element of an array (see
/// [`element_key`]); most modifiers have no such key, and then no key text is made.
fn element_sub<'m>(m: &'m Modifier, idx: &[usize]) -> Option<&'m Modifier> {
    if !m.subs.keys().any(|k| k.starts_with('[')) {
        return None;
    }
    m.subs.get(&format!("[{}]", index_text(idx)))
}

/// The element `idx` (1-based) of an array literal `{...}` or matrix `[...]`, if `e` is one
/// with that element (an empty `idx` is `e` itself).
fn literal_element(e: &ast::Expr, idx: &[usize]) -> Option<ast::Expr> {
    let Some((&i, rest)) = idx.split_first() else {
        return Some(e.clone());
    };
    match &e.kind {
        ast::ExprKind::Array(items) => literal_element(items.get(i.checked_sub(1)?)?, rest),
        ast::ExprKind::Matrix(rows) => {
            let row = rows.get(i.checked_sub(1)?)?;
            match rest {
                [j] => Some(row.get(j.checked_sub(1)?)?.clone()),
                _ => None,
            }
        }
        _ => None,
    }
}

/// All index tuples of an array with these dimensions, in row-major order (1-based).
pub(super) fn expand_indices(dims: &[usize]) -> Vec<Vec<usize>> {
    let mut out = vec![vec![]];
    for &d in dims {
        let mut next = vec![];
        for prefix in &out {
            for i in 1..=d {
                let mut p = prefix.clone();
                p.push(i);
                next.push(p);
            }
        }
        out = next;
    }
    out
}
