//! `function` classes translated into the function IR ([`crate::function`]), and their calls.
//!
//! Contract: a function class is translated on its first call with each combination of input
//! sizes, into an entry of `FlatModel::functions` (an input declared `x[:]` takes the size
//! of the argument; every other size must be known from the input sizes and constants, e.g.
//! `output Real y[size(x, 1)]`). Arrays are laid out element by element in row-major order:
//! an array input, output or protected variable is one scalar slot per element, and a call
//! passes and returns its arrays element by element, so that the IR, its interpreter and its
//! derivatives stay scalar. A call becomes `Expr::Fn` (one per scalar output) with every
//! input given (positional, named, or the default of a scalar input, which may use earlier
//! inputs). Element types are `Real`, `Integer`, `Boolean`, an enumeration or a type derived
//! from them; bindings of outputs and locals are assignments before the algorithm. Inside a
//! body names are the function's own locals, constants of enclosing classes
//! (`Modelica.Constants.pi`) and other functions; `time`, `der`, `pre`, events and tables
//! are refused with a located E0212 (`function_body.rs` translates the statements).
//! `annotation(derivative = g)` names the first derivative function (see
//! [`crate::function`] for its inputs); for array inputs it is translated with the sizes of
//! the inputs followed by those of the Real inputs.

use std::collections::HashMap;

use super::array::{dims_text, Shaped};
use super::tree::Flattener;
use crate::expr::Expr;
use crate::flat::{EquationOrigin, FlatEquation, ScalarType, VarKind};
use crate::function::{FuncRef, Function, Slot};
use crate::resolve::{codes, ClassId};
use hmcc_lang::ast::{self, ClassBody, ExprKind};
use hmcc_lang::{Diagnostic, Loc, SourceId};

/// What a call needs to know about a translated function.
#[derive(Debug, Clone)]
pub(super) struct Signature {
    /// Input names in order.
    inputs: Vec<String>,
    /// Default value of each input (scalar inputs only), over the input slots.
    defaults: Vec<Option<Expr>>,
    /// Per output: its first scalar output index and its dimensions (a record output: one
    /// dimension, its number of fields).
    pub outputs: Vec<(usize, Vec<usize>)>,
    /// Per output: its record class and fields, for a record output.
    pub record_outputs: Vec<Option<RecordType>>,
}

/// A translated function's key: its class and the sizes of its inputs.
pub(super) type FunctionKey = (ClassId, Vec<Vec<usize>>);

/// The scalar fields of a record, by dotted name (`g.ratio`), in order.
pub(super) type Fields = Vec<(String, ScalarType)>;

/// A record type: its class and its fields.
pub(super) type RecordType = (ClassId, Fields);

/// The type of a function variable.
pub(super) enum VarType {
    /// A scalar (or array) of a built-in type or an enumeration.
    Scalar(ScalarType),
    /// A record: its class and its scalar fields in order, with their dotted names.
    Record(ClassId, Fields),
}

/// A variable of a function body: its first slot and its dimensions (none for a scalar).
#[derive(Debug, Clone)]
pub(super) struct Local {
    pub first: usize,
    pub dims: Vec<usize>,
}

impl Local {
    /// Number of slots.
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }
}

/// The translation state of one function body.
pub(super) struct Body {
    pub class: ClassId,
    pub source: SourceId,
    pub name: String,
    /// Visible locals by name (loop variables shadow while their loop is read); the fields
    /// of a record variable by their dotted names (`g.ratio`).
    pub names: HashMap<String, Local>,
    /// Record variables: their class and their fields (one dimension, the field count).
    pub records: HashMap<String, (ClassId, Local)>,
    /// Variables of unrolled `for` loops and their values in the iteration being read.
    pub unrolled: HashMap<String, Expr>,
    /// The size of the dimension whose subscript is being read (the value of `end`).
    pub end: Option<usize>,
    /// How many copies of the statements being read the enclosing unrolled loops make.
    pub unrolled_copies: usize,
    pub slots: Vec<Slot>,
    /// Number of input slots (the inputs are slots `0..n_inputs`).
    pub n_inputs: usize,
    pub loops: usize,
}

impl Body {
    /// The state for translating function `class`.
    pub fn new(class: ClassId, source: SourceId, name: String) -> Body {
        Body {
            class,
            source,
            name,
            names: HashMap::new(),
            records: HashMap::new(),
            unrolled: HashMap::new(),
            end: None,
            unrolled_copies: 1,
            slots: vec![],
            n_inputs: 0,
            loops: 0,
        }
    }

    pub fn loc(&self, span: hmcc_lang::Span) -> Loc {
        Loc::new(self.source, span)
    }

    pub fn unsupported(&self, span: hmcc_lang::Span, what: &str) -> Diagnostic {
        Diagnostic::error(
            codes::UNSUPPORTED,
            format!("{what} in functions are not supported (in `{}`)", self.name),
        )
        .with_primary(self.loc(span), "not supported in a function")
    }

    /// A fresh hidden scalar slot.
    pub fn hidden(&mut self, name: &str, ty: ScalarType) -> usize {
        self.slots.push(Slot {
            name: format!("${name}"),
            ty,
        });
        self.slots.len() - 1
    }
}

/// The inputs, outputs and other variables of a function class, in slot order.
fn function_components(def: &ast::ClassDef) -> Vec<ast::Component> {
    let mut comps = vec![];
    if let ClassBody::Parts { elements, .. } = &def.body {
        for e in elements {
            if let ast::ElementKind::Component(c) = &e.kind {
                comps.push((**c).clone());
            }
        }
    }
    comps.sort_by_key(rank);
    comps
}

/// 0 for an input, 1 for an output, 2 for a protected variable.
fn rank(c: &ast::Component) -> u8 {
    match c.prefixes.causality {
        Some(ast::Causality::Input) => 0,
        Some(ast::Causality::Output) => 1,
        None => 2,
    }
}

impl Flattener<'_, '_> {
    /// The `function` class that `func` names from `lexical`, if it names one.
    pub(super) fn user_function(
        &mut self,
        func: &ast::ComponentRef,
        lexical: ClassId,
    ) -> Option<ClassId> {
        let name = ast::Name {
            global: false,
            parts: func.parts.iter().map(|p| p.ident.clone()).collect(),
            span: func.span,
        };
        match self.table.lookup_name(&name, Some(lexical), false) {
            Ok(c) if matches!(self.table.get(c).def.kind, ast::ClassKind::Function) => Some(c),
            _ => None,
        }
    }

    /// The table index of function `class` for inputs of sizes `dims`, translating it on
    /// first use; `at` is the call that needs it. A failed translation gives the same error
    /// at every call (the flattener reports it once).
    pub(super) fn function_id(
        &mut self,
        class: ClassId,
        dims: &[Vec<usize>],
        at: Loc,
    ) -> Result<u32, Diagnostic> {
        let key = (class, dims.to_vec());
        if let Some(r) = self.function_ids.get(&key) {
            return r.clone();
        }
        let id = self.model.functions.base.len() as u32;
        self.function_ids.insert(key.clone(), Ok(id));
        let entry = self.table.get(class).clone();
        let loc = Loc::new(entry.source, entry.def.name.span);
        self.model.functions.base.push(Function {
            name: entry.full_name.clone(),
            slots: vec![],
            n_inputs: 0,
            outputs: vec![],
            body: vec![],
            derivative: None,
            loc,
        });
        match self.translate_function(class, id, dims, at) {
            Ok(f) => {
                self.model.functions.base[id as usize] = f;
                Ok(id)
            }
            Err(d) => {
                self.function_ids.insert(key, Err(d.clone()));
                Err(d)
            }
        }
    }

    /// The dimensions of the function variable `c`: those of its input argument `given`,
    /// or else its declared ones, evaluated over the earlier variables of `b`.
    fn local_dims(
        &mut self,
        c: &ast::Component,
        given: Option<&Vec<usize>>,
        b: &mut Body,
        at: Loc,
    ) -> Result<Vec<usize>, Diagnostic> {
        let declared: Vec<&ast::Subscript> =
            c.type_subscripts.iter().chain(&c.subscripts).collect();
        if let Some(given) = given {
            let fits = given.len() == declared.len()
                && declared.iter().zip(given).try_fold(true, |ok, (d, &n)| {
                    Ok::<bool, Diagnostic>(
                        ok && match d {
                            ast::Subscript::Colon(_) => true,
                            ast::Subscript::Expr(x) => self.function_size(x, b)? == n,
                        },
                    )
                })?;
            if !fits {
                let want = declared
                    .iter()
                    .map(|d| match d {
                        ast::Subscript::Colon(_) => ":".to_string(),
                        ast::Subscript::Expr(x) => self
                            .function_size(x, b)
                            .map_or_else(|_| "?".into(), |n| n.to_string()),
                    })
                    .collect::<Vec<_>>()
                    .join(", ");
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "input `{}` of `{}` is declared with size [{want}], but the argument has size {}",
                        c.name.name,
                        b.name,
                        dims_text(given)
                    ),
                )
                .with_primary(at, "in this call")
                .with_secondary(b.loc(c.name.span), "the input"));
            }
            return Ok(given.clone());
        }
        let mut dims = vec![];
        for d in declared {
            match d {
                ast::Subscript::Colon(span) if rank(c) == 0 => {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                        "input `{}` of function `{}` gets no argument, so its size `:` is unknown",
                        c.name.name, b.name
                    ),
                    )
                    .with_primary(at, "in this call")
                    .with_secondary(b.loc(*span), "size taken from the argument"))
                }
                ast::Subscript::Colon(span) => {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "`{}` in function `{}` has a size `:`, which only inputs may have",
                            c.name.name, b.name
                        ),
                    )
                    .with_primary(b.loc(*span), "unknown size")
                    .with_hint("give the size from the inputs, e.g. `y[size(x, 1)]`"))
                }
                ast::Subscript::Expr(x) => dims.push(self.function_size(x, b)?),
            }
        }
        Ok(dims)
    }

    /// A size in a function: a non-negative integer known from the input sizes and
    /// constants.
    pub(super) fn function_size(
        &mut self,
        x: &ast::Expr,
        b: &mut Body,
    ) -> Result<usize, Diagnostic> {
        let v = self.function_expr(x, b)?;
        match crate::expr::simplify(v).as_const() {
            Some(n) if n >= 0.0 && n.fract() == 0.0 && n <= 1e6 => Ok(n as usize),
            Some(n) => Err(Diagnostic::error(
                codes::INVALID,
                format!("{n} is not a size"),
            )
            .with_primary(b.loc(x.span), "not a non-negative integer")),
            None => Err(Diagnostic::error(
                codes::UNSUPPORTED,
                format!(
                    "sizes in function `{}` must be known from the sizes of the inputs and constants",
                    b.name
                ),
            )
            .with_primary(b.loc(x.span), "depends on a value known only when the function runs")
            .with_hint("use `size(x, k)` of an input, or declare the variable as an input `x[:]`")),
        }
    }

    fn translate_function(
        &mut self,
        class: ClassId,
        id: u32,
        input_dims: &[Vec<usize>],
        at: Loc,
    ) -> Result<Function, Diagnostic> {
        let entry = self.table.get(class).clone();
        let def = &entry.def;
        let mut b = Body::new(class, entry.source, entry.full_name.clone());
        let ClassBody::Parts {
            elements,
            equations,
            algorithms,
            annotation,
            ..
        } = &def.body
        else {
            return Err(b.unsupported(def.name.span, "short function definitions"));
        };
        if let Some(eq) = equations.first() {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!("function `{}` has an equation section", b.name),
            )
            .with_primary(b.loc(eq.span), "equations are not allowed in a function")
            .with_hint("compute the outputs in an `algorithm` section with `:=`"));
        }
        // slots: inputs first, then outputs, then protected locals, each in declaration order
        for e in elements {
            if let ast::ElementKind::Extends(x) = &e.kind {
                return Err(b.unsupported(x.base.span, "`extends` clauses"));
            }
        }
        let comps = function_components(def);
        let mut bindings = vec![];
        let mut n_inputs = 0;
        let mut outputs = vec![];
        let mut record_outputs = vec![];
        let mut output_slots = vec![];
        let mut n_outputs = 0;
        let mut real_input_dims = vec![];
        for (k, c) in comps.iter().enumerate() {
            let given = if rank(c) == 0 {
                input_dims.get(k)
            } else {
                None
            };
            let (ty, record) = match self.var_type(&c.type_name, class, &b)? {
                VarType::Scalar(ty) => (ty, None),
                VarType::Record(rc, fields) => {
                    if !c.subscripts.is_empty() || !c.type_subscripts.is_empty() {
                        return Err(b.unsupported(c.name.span, "arrays of records"));
                    }
                    if let Some(m) = &c.modification {
                        return Err(
                            b.unsupported(m.span, "modifiers and bindings of record variables")
                        );
                    }
                    (ScalarType::Real, Some((rc, fields)))
                }
            };
            let first = b.slots.len();
            let dims = match &record {
                None => self.local_dims(c, given, &mut b, at)?,
                Some((_, fields)) => vec![fields.len()],
            };
            let local = Local {
                first,
                dims: dims.clone(),
            };
            let twice = match &record {
                None => b.names.insert(c.name.name.clone(), local.clone()).is_some(),
                Some((rc, fields)) => {
                    for (k, (f, _)) in fields.iter().enumerate() {
                        let field = Local {
                            first: first + k,
                            dims: vec![],
                        };
                        b.names.insert(format!("{}.{f}", c.name.name), field);
                    }
                    b.names.contains_key(&c.name.name)
                        || b.records
                            .insert(c.name.name.clone(), (*rc, local.clone()))
                            .is_some()
                }
            };
            if twice {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "`{}` is declared twice in function `{}`",
                        c.name.name, b.name
                    ),
                )
                .with_primary(b.loc(c.name.span), "second declaration"));
            }
            match &record {
                None => {
                    for idx in super::tree::expand_indices(&dims) {
                        let name = if idx.is_empty() {
                            c.name.name.clone()
                        } else {
                            let idx: Vec<String> = idx.iter().map(|i| i.to_string()).collect();
                            format!("{}[{}]", c.name.name, idx.join(","))
                        };
                        b.slots.push(Slot { name, ty });
                    }
                }
                Some((_, fields)) => {
                    for (f, ty) in fields {
                        b.slots.push(Slot {
                            name: format!("{}.{f}", c.name.name),
                            ty: *ty,
                        });
                    }
                }
            }
            match rank(c) {
                0 => {
                    b.n_inputs = b.slots.len();
                    n_inputs += 1;
                    if ty == ScalarType::Real && record.is_none() {
                        real_input_dims.push(dims.clone());
                    }
                }
                1 => {
                    outputs.push((n_outputs, dims.clone()));
                    record_outputs.push(record.clone());
                    n_outputs += local.len();
                    output_slots.extend(first..first + local.len());
                }
                _ => {}
            }
            if let Some(m) = &c.modification {
                // attributes (`output Real y(unit = "rad")`) do not change what a function
                // computes and are ignored; any other modifier is refused
                if let Some(a) = m.args.iter().find(|a| !is_attribute_modifier(a)) {
                    return Err(b.unsupported(a.span, "modifiers of function variables"));
                }
                if let Some(e) = &m.binding {
                    bindings.push((local, e.clone(), rank(c) == 0, n_inputs));
                }
            }
        }
        // defaults of inputs are expressions over the earlier inputs, substituted at calls
        let mut defaults = vec![None; n_inputs];
        let mut body = vec![];
        for (local, e, input, n) in bindings {
            if input {
                if !local.dims.is_empty() {
                    return Err(b.unsupported(e.span, "default values of array inputs"));
                }
                let x = self.function_expr(&e, &mut b)?;
                if x.vars().iter().any(|&v| v >= local.first) {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "the default of input `{}` uses a later input or a local",
                            b.slots[local.first].name
                        ),
                    )
                    .with_primary(b.loc(e.span), "default value"));
                }
                defaults[n - 1] = Some(x);
            } else {
                let v = self.function_shaped(&e, &mut b)?;
                self.assign_all(&local, v, b.loc(e.span), &mut b, &mut body)?;
            }
        }
        self.function_sigs.insert(
            id,
            Signature {
                inputs: comps
                    .iter()
                    .filter(|c| rank(c) == 0)
                    .map(|c| c.name.name.clone())
                    .collect(),
                defaults,
                outputs: outputs.clone(),
                record_outputs,
            },
        );
        for section in algorithms {
            if section.initial {
                return Err(b.unsupported(section.span, "`initial algorithm` sections"));
            }
            self.statements_into(&section.statements, &mut b, &mut body)?;
        }
        let derivative = match annotation.as_ref().and_then(derivative_name) {
            Some(name) => {
                let d = self
                    .table
                    .lookup_name(&name, Some(class), false)
                    .ok()
                    .filter(|&c| matches!(self.table.get(c).def.kind, ast::ClassKind::Function))
                    .ok_or_else(|| {
                        Diagnostic::error(
                            codes::UNKNOWN_FUNCTION,
                            format!("the derivative of `{}` names no function", entry.full_name),
                        )
                        .with_primary(b.loc(name.span), "not a function")
                    })?;
                // the derivative's inputs: these inputs, then one per Real input
                let mut der_dims = input_dims.to_vec();
                der_dims.extend(real_input_dims);
                let did = self.function_id(d, &der_dims, b.loc(name.span))?;
                let reals = b.slots[..b.n_inputs]
                    .iter()
                    .filter(|s| s.ty == ScalarType::Real)
                    .count();
                let target = &self.model.functions.base[did as usize];
                // the derivative may still be being translated (it calls this one)
                if !target.slots.is_empty()
                    && (target.n_inputs != b.n_inputs + reals
                        || target.outputs.len() != output_slots.len())
                {
                    return Err(Diagnostic::error(
                        codes::INVALID,
                        format!(
                            "the derivative `{}` of `{}` must have {} scalar inputs (the {} inputs, then the derivatives of the {} Real inputs) and {} scalar output(s); it has {} and {}",
                            target.name, entry.full_name, b.n_inputs + reals, b.n_inputs, reals,
                            output_slots.len(), target.n_inputs, target.outputs.len()
                        ),
                    )
                    .with_primary(b.loc(name.span), "derivative function"));
                }
                Some(did)
            }
            None => None,
        };
        Ok(Function {
            name: entry.full_name.clone(),
            slots: b.slots,
            n_inputs: b.n_inputs,
            outputs: output_slots,
            body,
            derivative,
            loc: Loc::new(entry.source, def.name.span),
        })
    }

    /// The type of a function variable declared with type `name`.
    pub(super) fn var_type(
        &mut self,
        name: &ast::Name,
        from: ClassId,
        b: &Body,
    ) -> Result<VarType, Diagnostic> {
        self.var_type_within(name, from, b, 0)
    }

    fn var_type_within(
        &mut self,
        name: &ast::Name,
        from: ClassId,
        b: &Body,
        depth: usize,
    ) -> Result<VarType, Diagnostic> {
        let mut name = name.clone();
        let mut from = from;
        for _ in 0..32 {
            if name.parts.len() == 1 {
                match name.parts[0].name.as_str() {
                    "Real" => return Ok(VarType::Scalar(ScalarType::Real)),
                    "Integer" => return Ok(VarType::Scalar(ScalarType::Integer)),
                    "Boolean" => return Ok(VarType::Scalar(ScalarType::Boolean)),
                    "String" => return Err(b.unsupported(name.span, "String variables")),
                    _ => {}
                }
            }
            let c = self.table.lookup_name(&name, Some(from), false)?;
            match &self.table.get(c).def.body {
                ClassBody::Enumeration { .. } => return Ok(VarType::Scalar(ScalarType::Integer)),
                ClassBody::Short {
                    base, subscripts, ..
                } if subscripts.is_empty() => {
                    name = base.clone();
                    from = self.table.get(c).parent.unwrap_or(c);
                }
                ClassBody::Short { .. } => {
                    return Err(
                        b.unsupported(name.span, "variables of array types (`type V = Real[3]`)")
                    )
                }
                ClassBody::Parts { .. }
                    if matches!(self.table.get(c).def.kind, ast::ClassKind::Record) =>
                {
                    if depth > 8 {
                        return Err(b.unsupported(name.span, "records nested this deeply"));
                    }
                    return Ok(VarType::Record(c, self.record_fields(c, b, depth)?));
                }
                _ => return Err(b.unsupported(name.span, "variables of models and connectors")),
            }
        }
        Err(b.unsupported(name.span, "deeply nested type definitions"))
    }

    /// The scalar fields of record class `c`, nested records expanded (`depth` records deep).
    fn record_fields(&mut self, c: ClassId, b: &Body, depth: usize) -> Result<Fields, Diagnostic> {
        let entry = self.table.get(c).clone();
        let ClassBody::Parts { elements, .. } = &entry.def.body else {
            return Err(b.unsupported(entry.def.name.span, "short record definitions"));
        };
        let mut fields = vec![];
        for e in elements {
            match &e.kind {
                ast::ElementKind::Extends(x) => {
                    return Err(b.unsupported(x.base.span, "records with `extends`"))
                }
                ast::ElementKind::Component(f) => {
                    if !f.subscripts.is_empty() || !f.type_subscripts.is_empty() {
                        return Err(b.unsupported(
                            f.name.span,
                            &format!("array fields of records (`{}`)", f.name.name),
                        ));
                    }
                    match self.var_type_within(&f.type_name, c, b, depth + 1)? {
                        VarType::Scalar(t) => fields.push((f.name.name.clone(), t)),
                        VarType::Record(_, sub) => fields.extend(
                            sub.into_iter()
                                .map(|(s, t)| (format!("{}.{s}", f.name.name), t)),
                        ),
                    }
                }
                _ => {}
            }
        }
        Ok(fields)
    }

    /// Output `k` of function `id` called with the scalar inputs `args`, as an array value.
    pub(super) fn function_result(&self, id: u32, k: usize, args: &[Expr]) -> Shaped {
        let (first, dims) = self.function_sigs[&id].outputs[k].clone();
        let n: usize = dims.iter().product();
        Shaped {
            dims,
            elems: (first..first + n)
                .map(|o| {
                    Expr::Fn(
                        FuncRef {
                            id,
                            order: 0,
                            output: o as u16,
                        },
                        args.to_vec(),
                    )
                })
                .collect(),
        }
    }

    /// The value of the call of function `class` at `loc` (written in class `lexical`): its
    /// first output.
    pub(super) fn function_value(
        &mut self,
        class: ClassId,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        (loc, lexical): (Loc, ClassId),
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<Shaped, Diagnostic> {
        let (id, xs) = self.call_inputs(class, func, args, (loc, lexical), convert)?;
        if let Some(Some((rc, _))) = self.function_sigs[&id].record_outputs.first() {
            return Err(Diagnostic::error(
                codes::UNSUPPORTED,
                format!(
                    "`{}` returns a record `{}`, which can only be equated whole to a record variable (`r = f(...)`), not used in an expression",
                    super::expr::ref_text(func),
                    self.table.get(*rc).full_name
                ),
            )
            .with_primary(loc, "a record value")
            .with_hint("write `r = f(...)` with a record variable `r`, and use its fields"));
        }
        if self.function_sigs[&id].outputs.is_empty() {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!(
                    "function `{}` has no output, so its call has no value",
                    super::expr::ref_text(func)
                ),
            )
            .with_primary(loc, "used as a value"));
        }
        Ok(self.function_result(id, 0, &xs))
    }

    /// The outputs of `(a, b) = f(x)` in an equation: one value per target, with the class
    /// and fields of a record output (whose value is one element per field).
    pub(super) fn function_outputs(
        &mut self,
        rhs: &ast::Expr,
        targets: usize,
        loc: Loc,
        lexical: ClassId,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<Vec<(Shaped, Option<RecordType>)>, Diagnostic> {
        let ExprKind::Call { func, args } = &rhs.kind else {
            return Err(Diagnostic::error(
                codes::INVALID,
                "the right side of `(a, b) = ...` must be a function call",
            )
            .with_primary(loc, "not a call"));
        };
        let Some(class) = self.user_function(func, lexical) else {
            return Err(unknown_function(func, Loc::new(loc.source, func.span)));
        };
        let (id, xs) = self.call_inputs(class, func, args, (loc, lexical), convert)?;
        let n = self.function_sigs[&id].outputs.len();
        if targets > n {
            return Err(too_many_targets(func, targets, n, loc));
        }
        Ok((0..targets)
            .map(|k| {
                let record = self.function_sigs[&id].record_outputs[k].clone();
                (self.function_result(id, k, &xs), record)
            })
            .collect())
    }

    /// The binding `b` of the record component at `path` of class `rc`: a binding per field
    /// of a parameter, else an equation per field.
    pub(super) fn record_binding(&mut self, path: &str, rc: ClassId, b: &super::tree::Bound) {
        let super::tree::Bound::Ast(e, scope) = b else {
            return;
        };
        let entry = self.table.get(rc).clone();
        let loc = Loc::new(self.source_of(scope.lexical), e.span);
        let probe = Body::new(rc, entry.source, entry.full_name.clone());
        let result = self.record_fields(rc, &probe, 0).and_then(|fields| {
            let scope = *scope;
            let values =
                self.record_arg(e, (rc, &fields), (loc, scope.lexical), &mut |me, a| {
                    me.shaped(a, scope, &vec![])
                })?;
            Ok((fields, values))
        });
        let (fields, values) = match result {
            Ok(r) => r,
            Err(d) => return self.error(d),
        };
        for ((f, _), value) in fields.iter().zip(values) {
            let name = format!("{path}.{f}");
            let Some(id) = self.model.variables.get_index_of(&name) else {
                continue;
            };
            let v = &mut self.model.variables[id];
            if matches!(v.kind, VarKind::Parameter | VarKind::Constant) {
                v.binding = Some(value);
            } else {
                self.model.equations.push(FlatEquation {
                    lhs: Expr::Var(id),
                    rhs: value,
                    origin: EquationOrigin::Binding(path.to_string()),
                    loc,
                });
            }
        }
    }

    /// The pairs `(lhs.f, value of f)` of the equation `lhs = rhs` when `rhs` calls a function
    /// (from class `lexical`) whose first output is a record; `None` for other equations.
    pub(super) fn record_equation(
        &mut self,
        (lhs, rhs): (&ast::Expr, &ast::Expr),
        (loc, lexical): (Loc, ClassId),
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Option<Result<Vec<(Expr, Expr)>, Diagnostic>> {
        let ExprKind::Call { func, .. } = &rhs.kind else {
            return None;
        };
        if crate::expr::Builtin::from_name(&super::expr::ref_text(func)).is_some() {
            return None;
        }
        let class = self.user_function(func, lexical)?;
        let entry = self.table.get(class).clone();
        let comps = function_components(&entry.def);
        let first = comps.iter().find(|c| rank(c) == 1)?;
        let probe = Body::new(class, entry.source, entry.full_name.clone());
        let VarType::Record(rc, fields) = self.var_type(&first.type_name, class, &probe).ok()?
        else {
            return None;
        };
        let pairs = (|| {
            let values = self.record_arg(rhs, (rc, &fields), (loc, lexical), convert)?;
            if !matches!(lhs.kind, ExprKind::Ref(_)) {
                return Err(Diagnostic::error(
                    codes::UNSUPPORTED,
                    "a record returned by a function can only be equated to a record variable",
                )
                .with_primary(Loc::new(loc.source, lhs.span), "not a record variable"));
            }
            let targets = self.record_arg(lhs, (rc, &fields), (loc, lexical), convert)?;
            Ok(targets.into_iter().zip(values).collect())
        })();
        Some(pairs)
    }

    /// The fields of the record value `e` (a record variable, a record constructor
    /// `Gear(ratio = 2)` or a call of a function whose first output is a record) for a
    /// record of class `rc` with the scalar fields `fields`; `at` is where it is needed.
    pub(super) fn record_arg(
        &mut self,
        e: &ast::Expr,
        (rc, fields): (ClassId, &[(String, ScalarType)]),
        (at, lexical): (Loc, ClassId),
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<Vec<Expr>, Diagnostic> {
        let record = self.table.get(rc).full_name.clone();
        let scalar = |me: &mut Self,
                      x: &ast::Expr,
                      convert: &mut dyn FnMut(
            &mut Self,
            &ast::Expr,
        ) -> Result<Shaped, Diagnostic>| {
            let v = convert(me, x)?;
            if !v.is_scalar() {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "a field of record `{record}` needs a scalar, not an array of size {}",
                        dims_text(&v.dims)
                    ),
                )
                .with_primary(Loc::new(at.source, x.span), "array value"));
            }
            Ok(v.elems.into_iter().next().unwrap_or(Expr::Const(0.0)))
        };
        match &e.kind {
            ExprKind::Ref(r) => {
                let mut out = vec![];
                for (f, _) in fields {
                    let mut rf = r.clone();
                    for part in f.split('.') {
                        rf.parts.push(ast::RefPart {
                            ident: ast::Ident {
                                name: part.to_string(),
                                span: r.span,
                            },
                            subscripts: vec![],
                        });
                    }
                    let x = ast::Expr {
                        kind: ExprKind::Ref(rf),
                        span: e.span,
                    };
                    let v = scalar(self, &x, convert).map_err(|d| {
                        Diagnostic::error(
                            d.code,
                            format!(
                                "`{}` is not a record `{record}` with a field `{f}`: {}",
                                super::expr::ref_text(r),
                                d.message
                            ),
                        )
                        .with_primary(at, format!("expected a record `{record}`"))
                    })?;
                    out.push(v);
                }
                Ok(out)
            }
            ExprKind::Call { func, args } => {
                let called = ast::Name {
                    global: false,
                    parts: func.parts.iter().map(|p| p.ident.clone()).collect(),
                    span: func.span,
                };
                let target = self.table.lookup_name(&called, Some(lexical), false).ok();
                if target == Some(rc) {
                    // the record constructor: one argument per field
                    if fields.iter().any(|(f, _)| f.contains('.')) {
                        return Err(Diagnostic::error(
                            codes::UNSUPPORTED,
                            format!("constructors of records with record fields (`{record}`) are not supported"),
                        )
                        .with_primary(at, "record constructor"));
                    }
                    let mut given: Vec<Option<Expr>> = vec![None; fields.len()];
                    for (k, a) in args.iter().enumerate() {
                        let slot = match &a.name {
                            None if k < fields.len() => k,
                            None => {
                                return Err(Diagnostic::error(
                                    codes::INVALID,
                                    format!(
                                    "record `{record}` has {} fields, but more arguments are given",
                                    fields.len()
                                ),
                                )
                                .with_primary(Loc::new(at.source, a.value.span), "extra argument"))
                            }
                            Some(n) => {
                                fields
                                    .iter()
                                    .position(|(f, _)| *f == n.name)
                                    .ok_or_else(|| {
                                        Diagnostic::error(
                                            codes::INVALID,
                                            format!("record `{record}` has no field `{}`", n.name),
                                        )
                                        .with_primary(Loc::new(at.source, n.span), "unknown field")
                                    })?
                            }
                        };
                        given[slot] = Some(scalar(self, &a.value, convert)?);
                    }
                    given
                        .into_iter()
                        .zip(fields)
                        .map(|(g, (f, _))| {
                            g.ok_or_else(|| {
                                Diagnostic::error(
                                    codes::UNSUPPORTED,
                                    format!("field `{f}` of `{record}` has no value in this constructor call"),
                                )
                                .with_primary(at, "record constructor")
                                .with_hint("give every field: default values of record fields are not used here")
                            })
                        })
                        .collect()
                } else if let Some(class) = target
                    .filter(|&c| matches!(self.table.get(c).def.kind, ast::ClassKind::Function))
                {
                    let (id, xs) = self.call_inputs(class, func, args, (at, lexical), convert)?;
                    match self.function_sigs[&id].record_outputs.first() {
                        Some(Some((out, _))) if *out == rc => {
                            Ok(self.function_result(id, 0, &xs).elems)
                        }
                        _ => Err(Diagnostic::error(
                            codes::INVALID,
                            format!(
                                "`{}` does not return a record `{record}`",
                                super::expr::ref_text(func)
                            ),
                        )
                        .with_primary(at, "expected a record")),
                    }
                } else {
                    Err(unknown_function(func, Loc::new(at.source, func.span)))
                }
            }
            _ => Err(Diagnostic::error(
                codes::INVALID,
                format!("expected a record `{record}` here"),
            )
            .with_primary(at, "not a record")
            .with_hint(
                "pass a record variable, a record constructor or a call returning the record",
            )),
        }
    }

    /// The translated function of a call of `class` and all its scalar inputs: the
    /// positional arguments, then the named ones, then the defaults.
    pub(super) fn call_inputs(
        &mut self,
        class: ClassId,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        (loc, lexical): (Loc, ClassId),
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<(u32, Vec<Expr>), Diagnostic> {
        let name = super::expr::ref_text(func);
        let entry = self.table.get(class).clone();
        let probe = Body::new(class, entry.source, entry.full_name.clone());
        let mut inputs: Vec<String> = vec![];
        let mut records = vec![];
        let mut array_defaults = vec![];
        for c in function_components(&entry.def)
            .iter()
            .filter(|c| rank(c) == 0)
        {
            inputs.push(c.name.name.clone());
            let is_array = !c.subscripts.is_empty() || !c.type_subscripts.is_empty();
            let default = c.modification.as_ref().and_then(|m| m.binding.as_ref());
            array_defaults.push(default.filter(|_| is_array).map(|d| d.span));
            // the translation reports a type that is not supported
            records.push(match self.var_type(&c.type_name, class, &probe) {
                Ok(VarType::Record(rc, fields)) => Some((rc, fields)),
                _ => None,
            });
        }
        let n = inputs.len();
        let mut given: Vec<Option<Shaped>> = vec![None; n];
        let mut positional = 0;
        for a in args {
            let k = match &a.name {
                None => {
                    positional += 1;
                    if positional > n {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!("`{name}` takes {n} input(s), but {} are given", args.len()),
                        )
                        .with_primary(Loc::new(loc.source, a.value.span), "extra argument"));
                    }
                    positional - 1
                }
                Some(id) => match inputs.iter().position(|i| *i == id.name) {
                    Some(k) => k,
                    None => {
                        let mut d = Diagnostic::error(
                            codes::INVALID,
                            format!("`{name}` has no input `{}`", id.name),
                        )
                        .with_primary(Loc::new(loc.source, id.span), "unknown input");
                        if let Some(s) =
                            crate::resolve::closest(&id.name, inputs.iter().map(|s| s.as_str()))
                        {
                            d = d.with_hint(format!("did you mean `{s}`?"));
                        }
                        return Err(d);
                    }
                },
            };
            if given[k].is_some() {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!("input `{}` of `{name}` is given twice", inputs[k]),
                )
                .with_primary(Loc::new(loc.source, a.value.span), "second value"));
            }
            given[k] = Some(match &records[k] {
                None => convert(self, &a.value)?,
                Some((rc, fields)) => {
                    let here = Loc::new(loc.source, a.value.span);
                    let elems =
                        self.record_arg(&a.value, (*rc, fields), (here, lexical), convert)?;
                    Shaped {
                        dims: vec![],
                        elems,
                    }
                }
            });
        }
        for (k, g) in given.iter().enumerate() {
            if let (None, Some(span)) = (g, array_defaults[k]) {
                return Err(Diagnostic::error(
                    codes::UNSUPPORTED,
                    format!(
                        "input `{}` of `{name}` is an array, and default values of array inputs are not supported",
                        inputs[k]
                    ),
                )
                .with_primary(loc, "the array input is left out here")
                .with_secondary(Loc::new(entry.source, span), "its default")
                .with_hint(format!("pass `{}` in the call", inputs[k])));
            }
        }
        let dims: Vec<Vec<usize>> = given
            .iter()
            .map(|g| g.as_ref().map(|s| s.dims.clone()).unwrap_or_default())
            .collect();
        let id = self.function_id(class, &dims, loc)?;
        let Some(sig) = self.function_sigs.get(&id).cloned() else {
            return Err(Diagnostic::error(
                codes::INVALID,
                format!("function `{name}` is called in its own input defaults"),
            )
            .with_primary(loc, "here"));
        };
        let mut out: Vec<Expr> = vec![];
        for (k, g) in given.into_iter().enumerate() {
            match g {
                Some(x) => out.extend(x.elems),
                None => match &sig.defaults[k] {
                    Some(d) => {
                        let x = d.clone().map(&mut |x| match x {
                            Expr::Var(j) => out.get(j).cloned().unwrap_or(Expr::Const(f64::NAN)),
                            o => o,
                        });
                        out.push(x);
                    }
                    None => {
                        return Err(Diagnostic::error(
                            codes::INVALID,
                            format!("input `{}` of `{name}` has no value", sig.inputs[k]),
                        )
                        .with_primary(loc, "in this call")
                        .with_hint(format!(
                            "pass it, by position or as `{} = ...`",
                            sig.inputs[k]
                        )))
                    }
                },
            }
        }
        Ok((id, out))
    }
}

pub(super) fn unknown_function(func: &ast::ComponentRef, loc: Loc) -> Diagnostic {
    Diagnostic::error(
        codes::UNKNOWN_FUNCTION,
        format!("unknown function `{}`", super::expr::ref_text(func)),
    )
    .with_primary(loc, "not a built-in or user-defined function")
}

pub(super) fn too_many_targets(
    func: &ast::ComponentRef,
    got: usize,
    n: usize,
    loc: Loc,
) -> Diagnostic {
    Diagnostic::error(
        codes::INVALID,
        format!(
            "{got} targets for `{}`, which has {n} output(s)",
            super::expr::ref_text(func)
        ),
    )
    .with_primary(loc, "too many targets")
}

/// The function named by `annotation(derivative = f_der)`.
fn derivative_name(a: &ast::Annotation) -> Option<ast::Name> {
    let arg = a
        .modification
        .args
        .iter()
        .find(|m| m.name.parts.len() == 1 && m.name.parts[0].name == "derivative")?;
    match &arg.modification.as_ref()?.binding.as_ref()?.kind {
        ExprKind::Ref(r) => Some(ast::Name {
            global: false,
            parts: r.parts.iter().map(|p| p.ident.clone()).collect(),
            span: r.span,
        }),
        _ => None,
    }
}

/// Whether a modifier of a function variable only sets a declaration attribute (`unit`,
/// `quantity`, `displayUnit`, `min`, `max`, `nominal`, `start`), which a function ignores.
fn is_attribute_modifier(a: &ast::ModArg) -> bool {
    a.redeclare.is_none()
        && a.modification.as_ref().is_none_or(|m| m.args.is_empty())
        && matches!(
            a.name.parts.as_slice(),
            [only] if matches!(
                only.name.as_str(),
                "unit" | "quantity" | "displayUnit" | "min" | "max" | "nominal" | "start"
            )
        )
}
