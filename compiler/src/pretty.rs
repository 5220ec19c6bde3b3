//! Canonical text and JSON forms of the flat model (what the snapshot tests hold).

use crate::expr::{fmt_number, Expr, ExprDisplay};
use crate::flat::{Causality, FlatModel, ScalarType, VarKind};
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

/// The flat model as text: one declaration per line, then one equation per line with its origin.
pub fn flat_text(model: &FlatModel) -> String {
    let mut out = format!("model {}\n", model.name);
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
    json!({
        "model": model.name,
        "variables": vars,
        "equations": model.equations.iter().map(eq).collect::<Vec<_>>(),
        "initial_equations": model.initial_equations.iter().map(eq).collect::<Vec<_>>(),
        "when_clauses": model.when_clauses.len(),
    })
}
