//! Helpers to build `DaeSystem`s by hand in tests and benches.
#![allow(dead_code)]

use hmcc_compiler::dae::{
    Assignment, Condition, ConditionKind, DaeSystem, DaeVariable, Residual, Unknown, VarRole,
};
use hmcc_compiler::expr::{BinOp, Expr, VarId};
use hmcc_compiler::flat::ScalarType;
use hmcc_runtime::simulate::SimOptions;

/// A `DaeSystem` under construction.
#[derive(Default)]
pub struct Builder {
    pub dae: DaeSystem,
}

pub fn c(x: f64) -> Expr {
    Expr::Const(x)
}
pub fn v(i: VarId) -> Expr {
    Expr::Var(i)
}
pub fn der(i: VarId) -> Expr {
    Expr::der_var(i)
}
pub fn rel(op: BinOp, a: Expr, b: Expr) -> Expr {
    Expr::Binary(op, Box::new(a), Box::new(b))
}
pub fn ite(cond: Expr, a: Expr, b: Expr) -> Expr {
    Expr::If(Box::new(cond), Box::new(a), Box::new(b))
}

impl Builder {
    pub fn new(name: &str) -> Builder {
        let mut b = Builder::default();
        b.dae.name = name.into();
        b
    }

    pub fn var(&mut self, name: &str, role: VarRole, start: f64) -> VarId {
        let ty = if role == VarRole::Discrete {
            ScalarType::Integer
        } else {
            ScalarType::Real
        };
        self.dae.variables.push(DaeVariable {
            name: name.into(),
            role,
            ty,
            start,
            nominal: 1.0,
            unit: None,
            description: None,
            declared: self.dae.variables.len(),
        });
        let id = self.dae.variables.len() - 1;
        match role {
            VarRole::State => self.dae.unknowns.push(Unknown {
                var: id,
                differential: true,
            }),
            VarRole::Algebraic => self.dae.unknowns.push(Unknown {
                var: id,
                differential: false,
            }),
            _ => {}
        }
        id
    }

    pub fn residual(&mut self, text: &str, e: Expr) {
        self.dae.residuals.push(Residual {
            expr: e,
            text: text.into(),
            loc: Default::default(),
        });
    }

    pub fn initial(&mut self, text: &str, e: Expr) {
        self.dae.initial_equations.push(Residual {
            expr: e,
            text: text.into(),
            loc: Default::default(),
        });
    }

    /// `x = start` as an initial equation.
    pub fn fix(&mut self, x: VarId, value: f64) {
        let name = self.dae.variables[x].name.clone();
        self.initial(&format!("{name} = {value}"), Expr::sub(v(x), c(value)));
    }

    pub fn assign(&mut self, x: VarId, e: Expr) {
        self.dae.assignments.push(Assignment { var: x, expr: e });
    }

    /// Adds a condition and returns `Cond(k)`.
    pub fn condition(
        &mut self,
        text: &str,
        relation: Expr,
        indicator: Expr,
        kind: ConditionKind,
    ) -> Expr {
        self.dae.conditions.push(Condition {
            relation,
            indicator,
            kind,
            text: text.into(),
        });
        Expr::Cond(self.dae.conditions.len() - 1)
    }
}

pub fn opts(stop: f64, tol: f64, interval: f64) -> SimOptions {
    SimOptions {
        start_time: 0.0,
        stop_time: stop,
        tolerance: tol,
        interval,
        parameters: vec![],
        max_events: 10_000,
        outputs: None,
        interpolation: Default::default(),
    }
}

/// The value of `name` at the last row whose time is <= t (the grid value at t).
pub fn at(res: &hmcc_runtime::result::SimResult, name: &str, t: f64) -> f64 {
    let c = res.column(name).expect("column");
    let i = res.time.iter().rposition(|&x| x <= t + 1e-12).expect("row");
    res.data[i][c]
}

pub fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

/// Reads top-level packages from the repository's `stdlib/`.
struct StdlibDir(std::path::PathBuf);

impl hmcc_compiler::resolve::SourceLoader for StdlibDir {
    fn load(&mut self, name: &str) -> Option<(String, String)> {
        let p = self.0.join(format!("{name}.hmc"));
        std::fs::read_to_string(&p)
            .ok()
            .map(|t| (p.display().to_string(), t))
    }
}

/// The repository root.
pub fn repo() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Compiles `text` (shown as `file_name`) against the repository's stdlib, down to the
/// runtime's `CompiledModel`; compile errors panic with their rendered diagnostics.
pub fn compile_text(
    file_name: &str,
    text: String,
    model: Option<&str>,
) -> hmcc_runtime::simulate::CompiledModel {
    use hmcc_compiler::pipeline::{flatten_file, lower, CompileInput};
    let input = CompileInput {
        file_name: file_name.to_string(),
        text,
        model: model.map(str::to_string),
        overrides: vec![],
    };
    let flat = flatten_file(&mut StdlibDir(repo().join("stdlib")), &input)
        .unwrap_or_else(|f| panic!("{}", hmcc_lang::render(&f.sources, &f.diagnostics)));
    let (dae, _) =
        lower(&flat.flat).unwrap_or_else(|d| panic!("{}", hmcc_lang::render(&flat.sources, &d)));
    hmcc_runtime::simulate::CompiledModel::new(&dae).unwrap_or_else(|e| panic!("{e}"))
}

/// [`compile_text`] of a repository file.
pub fn compile_file(path: &str, model: Option<&str>) -> hmcc_runtime::simulate::CompiledModel {
    let p = repo().join(path);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    compile_text(path, text, model)
}
