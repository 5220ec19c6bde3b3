//! `StructuralReport`: what alias elimination, index reduction, state selection and BLT
//! sorting did, kept beside the `DaeSystem` rather than inside it.

use crate::dae::{DaeSystem, VarRole};
use crate::expr::{Expr, ExprDisplay};
use serde_json::{json, Value};
use std::borrow::Cow;

/// The structural facts of one compilation.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StructuralReport {
    /// (stage, unknowns, equations) after each stage.
    pub stages: Vec<(String, usize, usize)>,
    /// Number of variables removed as aliases or constants.
    pub aliases: usize,
    /// Equations added by differentiation (index reduction).
    pub differentiated: Vec<String>,
    /// Selected states.
    pub states: Vec<String>,
    /// Dummy derivatives (derivatives that became algebraic).
    pub dummy_derivatives: Vec<String>,
    /// BLT blocks in evaluation order, as text.
    pub blocks: Vec<String>,
    /// States whose start value is used although not `fixed` (too few initial conditions):
    /// name, start value and the declaration.
    pub defaulted_starts: Vec<(String, f64, hmcc_lang::Loc)>,
    /// Initial equations and fixed start values that over-determine the initial system
    /// (text and location): they must agree, or initialization fails naming them.
    pub surplus_initial: Vec<(String, hmcc_lang::Loc)>,
}

impl StructuralReport {
    /// Warnings about the initial system: each defaulted start value, each surplus initial
    /// condition (empty when the initial system is structurally square).
    pub fn initial_warnings(&self) -> Vec<hmcc_lang::Diagnostic> {
        let mut out = Vec::new();
        for (name, start, loc) in &self.defaulted_starts {
            out.push(hmcc_lang::Diagnostic::warning(
                "W0310",
                format!(
                    "initialization is under-determined: `{name}` starts at its start value {} (not fixed)",
                    crate::expr::fmt_number(*start)
                ),
            )
            .with_primary(*loc, "declared here")
            .with_hint(format!("set `{name}(fixed = true)` or add an initial equation to choose it yourself")));
        }
        if let Some((_, loc)) = self.surplus_initial.first() {
            let mut d = hmcc_lang::Diagnostic::warning(
                "W0311",
                format!(
                    "initialization is over-determined: {} initial conditions compete for the same unknowns and must agree",
                    self.surplus_initial.len()
                ),
            )
            .with_primary(*loc, self.surplus_initial[0].0.clone());
            for (text, loc) in &self.surplus_initial[1..] {
                d = d.with_secondary(*loc, text.clone());
            }
            out.push(d.with_hint(
                "remove `fixed = true` or initial equations until each state is given once",
            ));
        }
        out
    }

    pub(crate) fn stage(&mut self, name: &str, unknowns: usize, equations: usize) {
        self.stages.push((name.to_string(), unknowns, equations));
    }

    /// Counts before and after each stage, one line per stage.
    pub fn stats(&self) -> String {
        let mut out = String::from("stage      unknowns  equations\n");
        for (s, u, e) in &self.stages {
            out.push_str(&format!("{s:<10} {u:>8}  {e:>9}\n"));
        }
        out.push_str(&format!(
            "aliases removed: {}\ndifferentiated equations: {}\nstates: {}\n",
            self.aliases,
            self.differentiated.len(),
            self.states.len()
        ));
        out
    }

    /// Canonical text of the index-reduced system (`hmcc flatten --stage reduced`).
    pub fn text(&self, dae: &DaeSystem) -> String {
        let f = |v: usize| Cow::Borrowed(dae.variables.get(v).map_or("", |x| x.name.as_str()));
        let show = |e: &Expr| {
            ExprDisplay {
                expr: e,
                names: &f,
                tables: &dae.tables,
                functions: &dae.functions.base,
            }
            .to_string()
        };
        let mut out = format!("model {} (reduced)\n", dae.name);
        let list = |role: VarRole| {
            dae.variables
                .iter()
                .filter(|v| v.role == role)
                .map(|v| v.name.clone())
                .collect::<Vec<_>>()
        };
        out.push_str(&format!("states: {}\n", list(VarRole::State).join(", ")));
        out.push_str(&format!(
            "algebraic: {}\n",
            list(VarRole::Algebraic).join(", ")
        ));
        out.push_str(&format!(
            "observed: {}\n",
            list(VarRole::Observed).join(", ")
        ));
        out.push_str(&format!(
            "discrete: {}\n",
            list(VarRole::Discrete).join(", ")
        ));
        out.push_str(&format!(
            "dummy derivatives: {}\n",
            self.dummy_derivatives.join(", ")
        ));
        out.push_str("differentiated equations:\n");
        for d in &self.differentiated {
            out.push_str(&format!("  [differentiated] {d}\n"));
        }
        out.push_str("blocks:\n");
        for b in &self.blocks {
            out.push_str(&format!("  {b}\n"));
        }
        out.push_str("residuals:\n");
        for r in &dae.residuals {
            out.push_str(&format!("  0 = {}\n", show(&r.expr)));
        }
        out.push_str("assignments:\n");
        for a in &dae.assignments {
            out.push_str(&format!("  {} := {}\n", f(a.var), show(&a.expr)));
        }
        if !dae.discrete_equations.is_empty() {
            out.push_str("discrete:\n");
            for a in &dae.discrete_equations {
                out.push_str(&format!("  {} := {}\n", f(a.var), show(&a.expr)));
            }
        }
        if !dae.conditions.is_empty() {
            out.push_str("conditions:\n");
            for (k, c) in dae.conditions.iter().enumerate() {
                out.push_str(&format!("  cond[{k}] = {}\n", c.text));
            }
        }
        out.push_str("initial equations:\n");
        for r in &dae.initial_equations {
            out.push_str(&format!("  0 = {}    // {}\n", show(&r.expr), r.text));
        }
        out
    }

    /// The same as [`StructuralReport::text`], as JSON.
    pub fn json(&self, dae: &DaeSystem) -> Value {
        let f = |v: usize| Cow::Borrowed(dae.variables.get(v).map_or("", |x| x.name.as_str()));
        let show = |e: &Expr| {
            ExprDisplay {
                expr: e,
                names: &f,
                tables: &dae.tables,
                functions: &dae.functions.base,
            }
            .to_string()
        };
        json!({
            "model": dae.name,
            "variables": dae.variables.iter().map(|v| json!({"name": v.name, "role": format!("{:?}", v.role).to_lowercase(), "start": v.start})).collect::<Vec<_>>(),
            "states": self.states,
            "dummy_derivatives": self.dummy_derivatives,
            "differentiated_equations": self.differentiated,
            "blocks": self.blocks,
            "residuals": dae.residuals.iter().map(|r| json!({"text": show(&r.expr), "origin": r.text})).collect::<Vec<_>>(),
            "assignments": dae.assignments.iter().map(|a| json!({"var": f(a.var), "expr": show(&a.expr)})).collect::<Vec<_>>(),
            "conditions": dae.conditions.iter().map(|c| c.text.clone()).collect::<Vec<_>>(),
            "stages": self.stages.iter().map(|(s, u, e)| json!({"stage": s, "unknowns": u, "equations": e})).collect::<Vec<_>>(),
        })
    }
}
