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
use crate::flat::ScalarType;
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
    /// Per output: its first scalar output index and its dimensions.
    pub outputs: Vec<(usize, Vec<usize>)>,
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
    /// Visible locals by name (loop variables shadow while their loop is read).
    pub names: HashMap<String, Local>,
    /// Variables of unrolled `for` loops and their values in the iteration being read.
    pub consts: HashMap<String, f64>,
    pub slots: Vec<Slot>,
    /// Number of input slots (the inputs are slots `0..n_inputs`).
    pub n_inputs: usize,
    pub loops: usize,
}

impl Body {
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
        let mut b = Body {
            class,
            source: entry.source,
            name: entry.full_name.clone(),
            names: HashMap::new(),
            consts: HashMap::new(),
            slots: vec![],
            n_inputs: 0,
            loops: 0,
        };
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
        let mut input_slots = vec![];
        let mut outputs = vec![];
        let mut n_outputs = 0;
        let mut real_input_dims = vec![];
        for (k, c) in comps.iter().enumerate() {
            let ty = self.slot_type(&c.type_name, class, &b)?;
            let given = if rank(c) == 0 {
                input_dims.get(k)
            } else {
                None
            };
            let dims = self.local_dims(c, given, &mut b, at)?;
            let local = Local {
                first: b.slots.len(),
                dims: dims.clone(),
            };
            if b.names.insert(c.name.name.clone(), local.clone()).is_some() {
                return Err(Diagnostic::error(
                    codes::INVALID,
                    format!(
                        "`{}` is declared twice in function `{}`",
                        c.name.name, b.name
                    ),
                )
                .with_primary(b.loc(c.name.span), "second declaration"));
            }
            for idx in super::tree::expand_indices(&dims) {
                let name = if idx.is_empty() {
                    c.name.name.clone()
                } else {
                    let idx: Vec<String> = idx.iter().map(|i| i.to_string()).collect();
                    format!("{}[{}]", c.name.name, idx.join(","))
                };
                b.slots.push(Slot { name, ty });
            }
            match rank(c) {
                0 => {
                    b.n_inputs = b.slots.len();
                    input_slots.push(local.first);
                    if ty == ScalarType::Real {
                        real_input_dims.push(dims.clone());
                    }
                }
                1 => {
                    outputs.push((n_outputs, dims.clone()));
                    n_outputs += local.len();
                }
                _ => {}
            }
            if let Some(m) = &c.modification {
                if let Some(a) = m.args.first() {
                    return Err(b.unsupported(a.span, "modifiers of function variables"));
                }
                if let Some(e) = &m.binding {
                    bindings.push((local, e.clone(), rank(c) == 0, input_slots.len()));
                }
            }
        }
        let output_slots: Vec<usize> = comps
            .iter()
            .filter(|c| rank(c) == 1)
            .flat_map(|c| {
                let l = &b.names[&c.name.name];
                l.first..l.first + l.len()
            })
            .collect();
        // defaults of inputs are expressions over the earlier inputs, substituted at calls
        let mut defaults = vec![None; input_slots.len()];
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

    /// The scalar type of a function variable declared with type `name`.
    fn slot_type(
        &mut self,
        name: &ast::Name,
        from: ClassId,
        b: &Body,
    ) -> Result<ScalarType, Diagnostic> {
        let mut name = name.clone();
        let mut from = from;
        for _ in 0..32 {
            if name.parts.len() == 1 {
                match name.parts[0].name.as_str() {
                    "Real" => return Ok(ScalarType::Real),
                    "Integer" => return Ok(ScalarType::Integer),
                    "Boolean" => return Ok(ScalarType::Boolean),
                    "String" => return Err(b.unsupported(name.span, "String variables")),
                    _ => {}
                }
            }
            let c = self.table.lookup_name(&name, Some(from), false)?;
            match &self.table.get(c).def.body {
                ClassBody::Enumeration { .. } => return Ok(ScalarType::Integer),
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
                _ => return Err(b.unsupported(name.span, "variables of records and models")),
            }
        }
        Err(b.unsupported(name.span, "deeply nested type definitions"))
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

    /// The value of the call of function `class` at `loc`: its first output.
    pub(super) fn function_value(
        &mut self,
        class: ClassId,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        loc: Loc,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<Shaped, Diagnostic> {
        let (id, xs) = self.call_inputs(class, func, args, loc, convert)?;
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

    /// The outputs of `(a, b) = f(x)` in an equation: one value per target.
    pub(super) fn function_outputs(
        &mut self,
        rhs: &ast::Expr,
        targets: usize,
        loc: Loc,
        lexical: ClassId,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<Vec<Shaped>, Diagnostic> {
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
        let (id, xs) = self.call_inputs(class, func, args, loc, convert)?;
        let n = self.function_sigs[&id].outputs.len();
        if targets > n {
            return Err(too_many_targets(func, targets, n, loc));
        }
        Ok((0..targets)
            .map(|k| self.function_result(id, k, &xs))
            .collect())
    }

    /// The translated function of a call of `class` and all its scalar inputs: the
    /// positional arguments, then the named ones, then the defaults.
    pub(super) fn call_inputs(
        &mut self,
        class: ClassId,
        func: &ast::ComponentRef,
        args: &[ast::FunctionArg],
        loc: Loc,
        convert: &mut dyn FnMut(&mut Self, &ast::Expr) -> Result<Shaped, Diagnostic>,
    ) -> Result<(u32, Vec<Expr>), Diagnostic> {
        let name = super::expr::ref_text(func);
        let def = std::rc::Rc::clone(&self.table.get(class).def);
        let inputs: Vec<String> = function_components(&def)
            .iter()
            .filter(|c| rank(c) == 0)
            .map(|c| c.name.name.clone())
            .collect();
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
            given[k] = Some(convert(self, &a.value)?);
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
            parts: r.parts.iter().map(|p| p.ident.clone()).collect(),
            span: r.span,
        }),
        _ => None,
    }
}
