//! Canonical text and JSON forms of the flat model (what the snapshot tests hold).

use crate::expr::{fmt_number, Expr, ExprDisplay};
use crate::flat::{Causality, FlatModel, ScalarType, VarKind};
use crate::function::{Function, Stmt};
use serde_json::{json, Value};
use std::borrow::Cow;

/// Displays an expression of the flat model with its variable names.
pub fn flat_expr(model: &FlatModel, e: &Expr) -> String {
    let names = |v: usize| {
        model.variables.get_index(v).map_or_else(
            || Cow::Owned(format!("v{v}")),
            |(k, _)| Cow::Borrowed(k.as_str()),
        )
    };
    ExprDisplay {
        expr: e,
        names: &names,
        tables: &model.tables,
        functions: &model.functions.base,
    }
    .to_string()
}

fn kind_text(k: VarKind) -> &'static str {
    match k {
        VarKind::Continuous => "",
        VarKind::Discrete => "discrete ",
        VarKind::Parameter => "parameter ",
        VarKind::Constant => "constant ",
    }
}

fn type_text(t: ScalarType) -> &'static str {
    match t {
        ScalarType::Real => "Real",
        ScalarType::Integer => "Integer",
        ScalarType::Boolean => "Boolean",
    }
}

/// A function definition as text: its locals, then its algorithm, one statement per line.
pub fn function_text(f: &Function, functions: &[Function]) -> String {
    let names = |k: usize| {
        f.slots.get(k).map_or_else(
            || Cow::Owned(format!("v{k}")),
            |s| Cow::Borrowed(s.name.as_str()),
        )
    };
    let show = |e: &Expr| {
        ExprDisplay {
            expr: e,
            names: &names,
            tables: &[],
            functions,
        }
        .to_string()
    };
    let mut out = format!("function {}\n", f.name);
    let loop_vars = loop_variables(&f.body);
    let mut protected = String::new();
    for (k, slot) in f.slots.iter().enumerate() {
        if loop_vars.contains(&k) {
            continue;
        }
        let line = format!("{} {};\n", type_text(slot.ty), slot.name);
        if k < f.n_inputs {
            out += &format!("  input {line}");
        } else if f.outputs.contains(&k) {
            out += &format!("  output {line}");
        } else {
            protected += &format!("  {line}");
        }
    }
    if !protected.is_empty() {
        out += "protected\n";
        out += &protected;
    }
    out += "algorithm\n";
    fn stmts(
        out: &mut String,
        body: &[Stmt],
        depth: usize,
        show: &dyn Fn(&Expr) -> String,
        name: &dyn Fn(usize) -> String,
        functions: &[Function],
    ) {
        let pad = "  ".repeat(depth);
        for st in body {
            match st {
                Stmt::Assign(k, e) => *out += &format!("{pad}{} := {};\n", name(*k), show(e)),
                Stmt::Call {
                    targets,
                    func,
                    args,
                } => {
                    let targets: Vec<String> = targets
                        .iter()
                        .map(|t| t.map(name).unwrap_or_default())
                        .collect();
                    let args: Vec<String> = args.iter().map(show).collect();
                    let fname = functions
                        .get(func.id as usize)
                        .map_or("?", |f| f.name.as_str());
                    let primes = "'".repeat(func.order as usize);
                    *out += &format!(
                        "{pad}({}) := {fname}{primes}({});\n",
                        targets.join(", "),
                        args.join(", ")
                    );
                }
                Stmt::If(branches, other) => {
                    for (i, (c, b)) in branches.iter().enumerate() {
                        let kw = if i == 0 { "if" } else { "elseif" };
                        *out += &format!("{pad}{kw} {} then\n", show(c));
                        stmts(out, b, depth + 1, show, name, functions);
                    }
                    if !other.is_empty() {
                        *out += &format!("{pad}else\n");
                        stmts(out, other, depth + 1, show, name, functions);
                    }
                    *out += &format!("{pad}end if;\n");
                }
                Stmt::For {
                    var,
                    start,
                    step,
                    stop,
                    body,
                } => {
                    let range = match step.as_const() {
                        Some(1.0) => format!("{}:{}", show(start), show(stop)),
                        _ => format!("{}:{}:{}", show(start), show(step), show(stop)),
                    };
                    *out += &format!("{pad}for {} in {range} loop\n", name(*var));
                    stmts(out, body, depth + 1, show, name, functions);
                    *out += &format!("{pad}end for;\n");
                }
                Stmt::While(c, body) => {
                    *out += &format!("{pad}while {} loop\n", show(c));
                    stmts(out, body, depth + 1, show, name, functions);
                    *out += &format!("{pad}end while;\n");
                }
                Stmt::Break => *out += &format!("{pad}break;\n"),
                Stmt::Return => *out += &format!("{pad}return;\n"),
                Stmt::Assert {
                    condition, message, ..
                } => *out += &format!("{pad}assert({}, {message:?});\n", show(condition)),
            }
        }
    }
    let name = |k: usize| names(k).into_owned();
    stmts(&mut out, &f.body, 1, &show, &name, functions);
    if let Some(d) = f.derivative.and_then(|d| functions.get(d as usize)) {
        out += &format!("  annotation(derivative = {});\n", d.name);
    }
    out += &format!("end {};\n", f.name);
    out
}

/// Slots of `for` loop variables (declared by their loops, not as locals).
fn loop_variables(body: &[Stmt]) -> Vec<usize> {
    let mut out = vec![];
    for st in body {
        match st {
            Stmt::For { var, body, .. } => {
                out.push(*var);
                out.extend(loop_variables(body));
            }
            Stmt::While(_, body) => out.extend(loop_variables(body)),
            Stmt::If(branches, other) => {
                for (_, b) in branches {
                    out.extend(loop_variables(b));
                }
                out.extend(loop_variables(other));
            }
            _ => {}
        }
    }
    out
}

/// The flat model as text: the functions it calls, then one declaration per line, then one
/// equation per line with its origin.
pub fn flat_text(model: &FlatModel) -> String {
    let mut out = String::new();
    for f in &model.functions.base {
        out += &function_text(f, &model.functions.base);
        out += "\n";
    }
    out += &format!("model {}\n", model.name);
    for v in model.variables.values() {
        let mut attrs = vec![];
        if let Some(s) = &v.start {
            attrs.push(format!("start = {}", flat_expr(model, s)));
        }
        if let Some(f) = v.fixed {
            attrs.push(format!("fixed = {f}"));
        }
        if let Some(n) = &v.nominal {
            attrs.push(format!("nominal = {}", flat_expr(model, n)));
        }
        if let Some(n) = &v.min {
            attrs.push(format!("min = {}", flat_expr(model, n)));
        }
        if let Some(n) = &v.max {
            attrs.push(format!("max = {}", flat_expr(model, n)));
        }
        if let Some(u) = &v.unit {
            attrs.push(format!("unit = \"{u}\""));
        }
        if v.state_select != Default::default() {
            attrs.push(format!(
                "stateSelect = StateSelect.{}",
                v.state_select.name()
            ));
        }
        let attrs = if attrs.is_empty() {
            String::new()
        } else {
            format!("({})", attrs.join(", "))
        };
        let caus = match v.causality {
            Some(Causality::Input) => "input ",
            Some(Causality::Output) => "output ",
            None => "",
        };
        let flow = if v.flow { "flow " } else { "" };
        let num = |x: f64| {
            if v.ty == ScalarType::Boolean {
                (x != 0.0).to_string()
            } else {
                fmt_number(x)
            }
        };
        let binding = match (&v.binding, v.value) {
            (Some(b), Some(x)) if b.as_const().is_none() => {
                format!(" = {} /* {} */", flat_expr(model, b), num(x))
            }
            (_, Some(x)) => format!(" = {}", num(x)),
            (Some(b), None) => format!(" = {}", flat_expr(model, b)),
            _ => String::new(),
        };
        out.push_str(&format!(
            "  {caus}{flow}{}{} {}{attrs}{binding};\n",
            kind_text(v.kind),
            type_text(v.ty),
            v.name
        ));
    }
    if !model.initial_equations.is_empty() {
        out.push_str("initial equation\n");
        for e in &model.initial_equations {
            out.push_str(&format!(
                "  {} = {};  // {}\n",
                flat_expr(model, &e.lhs),
                flat_expr(model, &e.rhs),
                e.origin
            ));
        }
    }
    out.push_str("equation\n");
    for e in &model.equations {
        out.push_str(&format!(
            "  {} = {};  // {}\n",
            flat_expr(model, &e.lhs),
            flat_expr(model, &e.rhs),
            e.origin
        ));
    }
    for w in &model.when_clauses {
        for (i, b) in w.branches.iter().enumerate() {
            let kw = if i == 0 { "when" } else { "elsewhen" };
            out.push_str(&format!("  {kw} {} then\n", flat_expr(model, &b.condition)));
            for s in &b.statements {
                out.push_str(&format!("    {};\n", statement_text(model, s)));
            }
        }
        out.push_str("  end when;\n");
    }
    for a in &model.assertions {
        out.push_str(&format!(
            "  assert({}, \"{}\");\n",
            flat_expr(model, &a.condition),
            a.message
        ));
    }
    out.push_str(&format!("end {};\n", model.name));
    out
}

fn statement_text(model: &FlatModel, s: &crate::flat::WhenStatement) -> String {
    use crate::flat::WhenStatement::*;
    let name = |v: &usize| model.var(*v).name.clone();
    match s {
        Assign { var, value, .. } => format!("{} = {}", name(var), flat_expr(model, value)),
        Reinit { var, value, .. } => format!("reinit({}, {})", name(var), flat_expr(model, value)),
        Terminate { message, .. } => format!("terminate(\"{message}\")"),
        Assert(a) => format!(
            "assert({}, \"{}\")",
            flat_expr(model, &a.condition),
            a.message
        ),
    }
}

/// The flat model as JSON: `{"model", "variables": [{"name", ...}], "equations": [{"text", "origin"}]}`.
pub fn flat_json(model: &FlatModel, sources: &hmcc_lang::SourceMap) -> Value {
    let vars: Vec<Value> = model
        .variables
        .values()
        .map(|v| {
            json!({
                "name": v.name,
                "kind": match v.kind { VarKind::Continuous => "continuous", VarKind::Discrete => "discrete", VarKind::Parameter => "parameter", VarKind::Constant => "constant" },
                "type": type_text(v.ty),
                "causality": v.causality.map(|c| match c { Causality::Input => "input", Causality::Output => "output" }),
                "flow": v.flow,
                "start": v.start.as_ref().map(|s| flat_expr(model, s)),
                "fixed": v.fixed,
                "nominal": v.nominal.as_ref().map(|s| flat_expr(model, s)),
                "min": v.min.as_ref().map(|s| flat_expr(model, s)),
                "max": v.max.as_ref().map(|s| flat_expr(model, s)),
                "unit": v.unit,
                "stateSelect": v.state_select.name(),
                "binding": v.binding.as_ref().map(|s| flat_expr(model, s)),
                "value": v.value,
                "description": v.description,
                "location": sources.describe(v.loc),
            })
        })
        .collect();
    let eq = |e: &crate::flat::FlatEquation| {
        json!({
            "text": format!("{} = {}", flat_expr(model, &e.lhs), flat_expr(model, &e.rhs)),
            "origin": e.origin.to_string(),
            "location": sources.describe(e.loc),
        })
    };
    let functions: Vec<Value> = model
        .functions
        .base
        .iter()
        .map(|f| function_json(f, &model.functions.base, sources))
        .collect();
    json!({
        "model": model.name,
        "functions": functions,
        "variables": vars,
        "equations": model.equations.iter().map(eq).collect::<Vec<_>>(),
        "initial_equations": model.initial_equations.iter().map(eq).collect::<Vec<_>>(),
        "when_clauses": model.when_clauses.len(),
    })
}

/// A function as JSON: its name, inputs, outputs and protected locals (name and type), the
/// function named by its `derivative` annotation, its place, and its text as `hmcc flatten`
/// prints it.
fn function_json(f: &Function, functions: &[Function], sources: &hmcc_lang::SourceMap) -> Value {
    let loop_vars = loop_variables(&f.body);
    let slot = |k: usize| json!({"name": f.slots[k].name, "type": type_text(f.slots[k].ty)});
    let inputs: Vec<Value> = (0..f.n_inputs).map(slot).collect();
    let outputs: Vec<Value> = f.outputs.iter().map(|&k| slot(k)).collect();
    let protected: Vec<Value> = (f.n_inputs..f.slots.len())
        .filter(|k| !f.outputs.contains(k) && !loop_vars.contains(k))
        .map(slot)
        .collect();
    json!({
        "name": f.name,
        "inputs": inputs,
        "outputs": outputs,
        "protected": protected,
        "derivative": f.derivative.and_then(|d| functions.get(d as usize)).map(|d| d.name.clone()),
        "location": sources.describe(f.loc),
        "text": function_text(f, functions),
    })
}
