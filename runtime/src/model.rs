//! `CompiledModel`: every program of a [`DaeSystem`], compiled once; and [`Evaluator`], the
//! per-run register file that runs them and serves as IDA's [`Problem`].
//!
//! Contract: a `CompiledModel` is immutable (`Send + Sync`) and may be shared by threads; each
//! simulation owns an `Evaluator`. Program order at one point `(t, y, y')`: `main`
//! (assignments, then residuals) → `main_jac` → `init` (initial residuals and their rows);
//! indicators, relations and assertions run after `main` in scopes of their own; discrete
//! equations, `when` conditions and statement values each run in their own scope. IDA's
//! residual, Jacobian and root callbacks run only the slices of `main` that the residuals,
//! the derivative programs and the indicators depend on, so observed variables outside those
//! slices are stale after them;
//! everything else runs the whole of `main` first.

use hmcc_compiler::dae::{Assignment, ConditionKind, DaeSystem};
use hmcc_compiler::expr::{BinOp, Builtin, Expr, Table, VarId};
use hmcc_lang::Loc;

use crate::eval::{CompileError, Program, Reg, TapeBuilder, CJ, EVENT, INITIAL, TIME};
use crate::ida::{CallbackResult, CscPattern, Problem};
use crate::jacobian::{csc_pattern, derivative_row, observed_rows, Row};
use crate::newton::Tolerances;

/// Where an equation came from, for messages.
#[derive(Debug, Clone, PartialEq)]
pub struct EquationInfo {
    /// Equation text.
    pub text: String,
    /// Source location.
    pub loc: Loc,
}

/// A compiled statement of a `when` branch.
#[derive(Debug, Clone)]
pub enum Statement {
    /// `var := value`.
    Assign {
        /// Variable.
        var: VarId,
        /// Program computing the value.
        program: Program,
        /// Register of the value.
        out: Reg,
    },
    /// `reinit(var, value)`.
    Reinit {
        /// The state.
        var: VarId,
        /// Program computing the value.
        program: Program,
        /// Register of the value.
        out: Reg,
    },
    /// `terminate(message)`.
    Terminate(String),
    /// `assert(condition, message)`.
    Assert {
        /// Program computing the condition.
        program: Program,
        /// Register of the condition.
        out: Reg,
        /// Message.
        message: String,
        /// Source.
        loc: Loc,
    },
}

/// A compiled `when` branch; its condition value is output `cond` of `when_conditions`.
#[derive(Debug, Clone)]
pub struct Branch {
    /// Index into the when-condition outputs.
    pub cond: usize,
    /// Statements.
    pub statements: Vec<Statement>,
}

/// How a condition changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CondKind {
    /// Root finding on its indicator (index into the root functions).
    State(usize),
    /// Time event at the instant computed into this register.
    Time(Reg),
    /// Sampled: start and interval registers.
    Sample(Reg, Reg),
}

/// Relative width of the hysteresis band of root functions (see
/// [`Evaluator::set_root_bands`]).
pub const ROOT_HYSTERESIS: f64 = 1e-12;

/// +1 for `a > b` and `a >= b` (true when the indicator `a - b` is positive) and for a held
/// `sign(x)` (whose value is the side of its indicator `x`), -1 for `<` and `<=`, 0 for any
/// other condition.
fn relation_polarity(relation: &Expr) -> f64 {
    match relation {
        Expr::Binary(BinOp::Gt | BinOp::Ge, ..) | Expr::Call(Builtin::Sign, _) => 1.0,
        Expr::Binary(BinOp::Lt | BinOp::Le, ..) => -1.0,
        _ => 0.0,
    }
}

/// Every program of one model.
pub struct CompiledModel {
    /// Model name.
    pub name: String,
    pub(crate) dae: DaeSystem,
    pub(crate) tables: Vec<Table>,
    pub(crate) n_regs: usize,
    pub(crate) constants: Vec<(Reg, f64)>,
    pub(crate) var_reg: Vec<Reg>,
    pub(crate) pre_reg: Vec<Reg>,
    pub(crate) cond_reg: Vec<Reg>,
    pub(crate) n: usize,
    pub(crate) y0: usize,
    pub(crate) yp0: usize,
    pub(crate) differential: Vec<bool>,
    pub(crate) param_bindings: Vec<(VarId, Program)>,
    pub(crate) event_times: Program,
    pub(crate) main: Program,
    /// The part of `main` the residuals depend on (IDA's residual callback).
    pub(crate) main_for_residuals: Program,
    /// IDA's root function: the indicators from `y` where residuals state `der(x)` explicitly
    /// (see [`explicit_derivatives`]); `roots_out[k]` is condition `k`'s indicator.
    pub(crate) roots_program: Program,
    pub(crate) roots_out: Vec<Reg>,
    /// Whether `indicators` runs after `roots_program` (when no derivative is read through its
    /// equation, `roots_program` is the slice of `main` the indicators need).
    pub(crate) roots_then_indicators: bool,
    pub(crate) res_out: Vec<Reg>,
    pub(crate) main_jac: Program,
    /// The part of `main` that IDA's Jacobian callback needs before `main_jac`: what the
    /// residuals and the derivative programs read.
    pub(crate) main_for_jacobian: Program,
    pub(crate) pattern: CscPattern,
    pub(crate) jac_out: Vec<Reg>,
    pub(crate) res_rows: Vec<Row>,
    pub(crate) init: Program,
    pub(crate) init_out: Vec<Reg>,
    pub(crate) init_rows: Vec<Row>,
    pub(crate) indicators: Program,
    pub(crate) ind_out: Vec<Reg>,
    pub(crate) relations: Program,
    pub(crate) rel_out: Vec<Reg>,
    pub(crate) cond_kind: Vec<CondKind>,
    /// Per condition: the discontinuous built-in whose value it holds (`None`: a truth value).
    pub(crate) cond_value: Vec<Option<Builtin>>,
    /// Per condition: true if a continuous equation or assignment reads it (a change of it is
    /// a change of the equations, not only of discrete bookkeeping).
    pub(crate) cond_continuous: Vec<bool>,
    /// Per condition: the argument of its built-in (`a/b` for `div`), 0 for a truth value.
    pub(crate) cond_args: Program,
    /// Registers of the arguments, one per condition.
    pub(crate) cond_arg_out: Vec<Reg>,
    pub(crate) roots: Vec<usize>,
    /// Per root function: +1 if its condition is true for a positive indicator (`>`, `>=`),
    /// -1 if for a negative one (`<`, `<=`), 0 otherwise (no hysteresis).
    pub(crate) root_polarity: Vec<f64>,
    pub(crate) discrete: Program,
    pub(crate) when_conditions: Program,
    pub(crate) when_out: Vec<Reg>,
    pub(crate) whens: Vec<Vec<Branch>>,
    pub(crate) assertions: Program,
    pub(crate) assert_out: Vec<Reg>,
    /// The bounds of `DaeSystem::bounds`: per variable the registers of value, min, max.
    pub(crate) bounds: Program,
    pub(crate) bound_out: Vec<[Reg; 3]>,
    pub(crate) residual_info: Vec<EquationInfo>,
    pub(crate) initial_info: Vec<EquationInfo>,
}

fn compile_value(tb: &mut TapeBuilder, e: &Expr) -> Result<(Program, Reg), CompileError> {
    tb.new_scope();
    let mut p = Program::default();
    let r = tb.compile(e, &mut p)?;
    Ok((p, r))
}

/// The derivatives that residuals of `dae` state explicitly: `der(x) - e` or `e - der(x)` with
/// `e` free of derivatives, for a differential unknown `x`. At every consistent point `der(x)`
/// equals `e`, which depends on `y` alone; IDA's `y'` of `x` does not, between its steps and
/// in the first steps after a restart, by more than its error test controls.
fn explicit_derivatives(dae: &DaeSystem) -> Vec<Option<Expr>> {
    let mut out = vec![None; dae.variables.len()];
    let differential: Vec<bool> = {
        let mut d = vec![false; dae.variables.len()];
        for u in dae.unknowns.iter().filter(|u| u.differential) {
            d[u.var] = true;
        }
        d
    };
    for r in &dae.residuals {
        let Expr::Binary(BinOp::Sub, a, b) = &r.expr else {
            continue;
        };
        let found = match (&**a, &**b) {
            (Expr::Der(x), e) | (e, Expr::Der(x)) if !e.has_der() => match **x {
                Expr::Var(v) if differential[v] => Some((v, e.clone())),
                _ => None,
            },
            _ => None,
        };
        if let Some((v, e)) = found {
            if out[v].is_none() {
                out[v] = Some(e);
            }
        }
    }
    out
}

/// `e` with every `der(x)` that a residual states explicitly replaced by its expression.
fn with_explicit_derivatives(e: &Expr, explicit: &[Option<Expr>]) -> Expr {
    e.clone().map(&mut |node| match &node {
        Expr::Der(x) => match **x {
            Expr::Var(v) => explicit.get(v).cloned().flatten().unwrap_or(node),
            _ => node,
        },
        _ => node,
    })
}

fn compile_list<'a>(
    tb: &mut TapeBuilder,
    es: impl Iterator<Item = &'a Expr>,
) -> Result<(Program, Vec<Reg>), CompileError> {
    let mut p = Program::default();
    let mut out = Vec::new();
    for e in es {
        out.push(tb.compile(e, &mut p)?);
    }
    Ok((p, out))
}

impl CompiledModel {
    /// Compiles every program of `dae`.
    pub fn compile(dae: &DaeSystem) -> Result<CompiledModel, CompileError> {
        let n = dae.unknowns.len();
        if dae.residuals.len() != n {
            return Err(CompileError(format!(
                "{} residuals for {} unknowns",
                dae.residuals.len(),
                n
            )));
        }
        for u in &dae.unknowns {
            if u.var >= dae.variables.len() {
                return Err(CompileError(format!(
                    "unknown refers to variable index {} out of range",
                    u.var
                )));
            }
        }
        // The assignments read the derivatives that residuals state explicitly through those
        // residuals' expressions (`der(phi)` of an inertia as its speed state): at every
        // consistent point the values are the same, but IDA's corrector then sees a friction
        // torque of the speed state and not of `cj` times an angle correction, which at small
        // steps turns a steep tanh(w_rel/w_slip) into a step the Newton cannot follow.
        // An expression that reads an assignment target stands in only for the assignments
        // after that target's own (the assignments run in order).
        let mut position = vec![None; dae.variables.len()];
        for (i, a) in dae.assignments.iter().enumerate() {
            position[a.var] = Some(i);
        }
        let explicit = explicit_derivatives(dae);
        let needs: Vec<Option<usize>> = explicit
            .iter()
            .map(|e| {
                e.as_ref()
                    .and_then(|e| e.vars().iter().filter_map(|&v| position[v]).max())
            })
            .collect();
        let substituted = DaeSystem {
            assignments: dae
                .assignments
                .iter()
                .enumerate()
                .map(|(i, a)| Assignment {
                    var: a.var,
                    expr: a.expr.clone().map(&mut |node| match &node {
                        Expr::Der(x) => match **x {
                            Expr::Var(v) if needs[v].is_none_or(|p| p < i) => {
                                explicit[v].clone().unwrap_or(node)
                            }
                            _ => node,
                        },
                        _ => node,
                    }),
                })
                .collect(),
            ..dae.clone()
        };
        let dae = &substituted;
        let mut tb = TapeBuilder::new(dae);
        let lay = tb.layout.clone();

        let mut param_bindings = Vec::new();
        for a in &dae.parameter_bindings {
            tb.new_scope();
            let mut p = Program::default();
            let target = *lay
                .var_reg
                .get(a.var)
                .ok_or_else(|| CompileError("binding target out of range".into()))?;
            tb.compile_into(&a.expr, target, &mut p)?;
            param_bindings.push((a.var, p));
        }

        // Time and sample instants (parameters only).
        tb.new_scope();
        let mut event_times = Program::default();
        let mut cond_kind = Vec::new();
        let mut roots = Vec::new();
        for (k, c) in dae.conditions.iter().enumerate() {
            cond_kind.push(match &c.kind {
                ConditionKind::State => {
                    roots.push(k);
                    CondKind::State(roots.len() - 1)
                }
                ConditionKind::Time(e) => CondKind::Time(tb.compile(e, &mut event_times)?),
                ConditionKind::Sample { start, interval } => CondKind::Sample(
                    tb.compile(start, &mut event_times)?,
                    tb.compile(interval, &mut event_times)?,
                ),
            });
        }

        // Continuous chain: main → main_jac → init.
        tb.new_scope();
        let mut main = Program::default();
        for a in &dae.assignments {
            let target = *lay
                .var_reg
                .get(a.var)
                .ok_or_else(|| CompileError("assignment target out of range".into()))?;
            tb.compile_into(&a.expr, target, &mut main)?;
        }
        let mut res_out = Vec::with_capacity(n);
        for r in &dae.residuals {
            res_out.push(tb.compile(&r.expr, &mut main)?);
        }
        let mut main_jac = Program::default();
        let obs = observed_rows(dae, &mut tb, &mut main_jac)?;
        let mut res_rows = Vec::with_capacity(n);
        for r in &dae.residuals {
            res_rows.push(derivative_row(dae, &r.expr, &mut tb, &mut main_jac, &obs)?);
        }
        let (pattern, jac_out) = csc_pattern(&res_rows, n);
        let mut init = Program::default();
        let mut init_out = Vec::new();
        let mut init_rows = Vec::new();
        for r in &dae.initial_equations {
            init_out.push(tb.compile(&r.expr, &mut init)?);
            init_rows.push(derivative_row(dae, &r.expr, &mut tb, &mut init, &obs)?);
        }

        tb.new_scope();
        let (indicators, ind_out) =
            compile_list(&mut tb, dae.conditions.iter().map(|c| &c.indicator))?;
        // IDA's root function: the assignments and indicators again, with the derivatives the
        // residuals state explicitly computed from `y` (for a brake, `der(phi)` of its angle
        // state read as its speed state), so that the indicators IDA watches are the values
        // the event iteration sees at the consistent point after the event.
        let explicit = explicit_derivatives(dae);
        let reads_explicit = |e: &Expr| e.der_vars().iter().any(|&v| explicit[v].is_some());
        let (roots_program, roots_out, roots_then_indicators) = if dae.conditions.is_empty()
            || !(dae.assignments.iter().any(|a| reads_explicit(&a.expr))
                || dae.conditions.iter().any(|c| reads_explicit(&c.indicator)))
        {
            // nothing to read differently: the slice of `main` and the indicators (an
            // indicator may be a register of `main` itself, a shared subexpression)
            let p = main.slice(&[indicators.sources(), ind_out.clone()].concat());
            (p, ind_out.clone(), true)
        } else {
            tb.new_scope();
            let mut roots_main = Program::default();
            for a in &dae.assignments {
                let target = lay.var_reg[a.var];
                tb.compile_into(
                    &with_explicit_derivatives(&a.expr, &explicit),
                    target,
                    &mut roots_main,
                )?;
            }
            let mut roots_out = Vec::with_capacity(dae.conditions.len());
            for c in &dae.conditions {
                roots_out.push(tb.compile(
                    &with_explicit_derivatives(&c.indicator, &explicit),
                    &mut roots_main,
                )?);
            }
            (roots_main.slice(&roots_out), roots_out, false)
        };
        tb.new_scope();
        let (relations, rel_out) =
            compile_list(&mut tb, dae.conditions.iter().map(|c| &c.relation))?;
        tb.new_scope();
        let args: Vec<Expr> = dae
            .conditions
            .iter()
            .map(|c| match &c.relation {
                Expr::Call(_, a) if c.holds_value() && a.len() == 2 => {
                    Expr::div(a[0].clone(), a[1].clone())
                }
                Expr::Call(_, a) if c.holds_value() && a.len() == 1 => a[0].clone(),
                _ => Expr::Const(0.0),
            })
            .collect();
        let (cond_args, cond_arg_out) = compile_list(&mut tb, args.iter())?;
        tb.new_scope();
        let (assertions, assert_out) =
            compile_list(&mut tb, dae.assertions.iter().map(|a| &a.condition))?;
        tb.new_scope();
        let (lo, hi) = (Expr::Const(f64::NEG_INFINITY), Expr::Const(f64::INFINITY));
        let (bounds, flat_out) = compile_list(
            &mut tb,
            dae.bounds.iter().flat_map(|b| {
                [
                    &b.value,
                    b.min.as_ref().unwrap_or(&lo),
                    b.max.as_ref().unwrap_or(&hi),
                ]
            }),
        )?;
        let bound_out = flat_out.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();

        tb.new_scope();
        let mut discrete = Program::default();
        for a in &dae.discrete_equations {
            let target = *lay
                .var_reg
                .get(a.var)
                .ok_or_else(|| CompileError("discrete target out of range".into()))?;
            tb.compile_into(&a.expr, target, &mut discrete)?;
        }

        tb.new_scope();
        let mut when_conditions = Program::default();
        let mut when_out = Vec::new();
        for w in &dae.when_clauses {
            for br in &w.branches {
                when_out.push(tb.compile(&br.condition, &mut when_conditions)?);
            }
        }
        let mut whens = Vec::new();
        let mut k = 0;
        for w in &dae.when_clauses {
            let mut branches = Vec::new();
            for br in &w.branches {
                use hmcc_compiler::flat::WhenStatement as W;
                let mut statements = Vec::new();
                for s in &br.statements {
                    statements.push(match s {
                        W::Assign { var, value, .. } => {
                            let (program, out) = compile_value(&mut tb, value)?;
                            Statement::Assign {
                                var: *var,
                                program,
                                out,
                            }
                        }
                        W::Reinit { var, value, .. } => {
                            let (program, out) = compile_value(&mut tb, value)?;
                            Statement::Reinit {
                                var: *var,
                                program,
                                out,
                            }
                        }
                        W::Terminate { message, .. } => Statement::Terminate(message.clone()),
                        W::Assert(a) => {
                            let (program, out) = compile_value(&mut tb, &a.condition)?;
                            Statement::Assert {
                                program,
                                out,
                                message: a.message.clone(),
                                loc: a.loc,
                            }
                        }
                    });
                }
                branches.push(Branch {
                    cond: k,
                    statements,
                });
                k += 1;
            }
            whens.push(branches);
        }

        let cond_continuous = lay
            .cond_reg
            .iter()
            .map(|&r| main.reads_any(r..r + 1))
            .collect();
        Ok(CompiledModel {
            name: dae.name.clone(),
            dae: dae.clone(),
            tables: dae.tables.clone(),
            n_regs: tb.n_regs(),
            constants: tb.constants(),
            var_reg: lay.var_reg.clone(),
            pre_reg: lay.pre_reg.clone(),
            cond_reg: lay.cond_reg.clone(),
            n,
            y0: lay.y0,
            yp0: lay.yp0,
            differential: dae.unknowns.iter().map(|u| u.differential).collect(),
            param_bindings,
            event_times,
            main_for_residuals: main.slice(&res_out),
            main_for_jacobian: main.slice(&[res_out.clone(), main_jac.sources()].concat()),
            roots_program,
            roots_out,
            roots_then_indicators,
            main,
            res_out,
            main_jac,
            pattern,
            jac_out,
            res_rows,
            init,
            init_out,
            init_rows,
            indicators,
            ind_out,
            relations,
            rel_out,
            cond_kind,
            cond_value: dae
                .conditions
                .iter()
                .map(|c| match &c.relation {
                    Expr::Call(f, _) if c.holds_value() => Some(*f),
                    _ => None,
                })
                .collect(),
            cond_continuous,
            cond_args,
            cond_arg_out,
            root_polarity: roots
                .iter()
                .map(|&k| relation_polarity(&dae.conditions[k].relation))
                .collect(),
            roots,
            discrete,
            when_conditions,
            when_out,
            whens,
            assertions,
            assert_out,
            bounds,
            bound_out,
            residual_info: dae
                .residuals
                .iter()
                .map(|r| EquationInfo {
                    text: r.text.clone(),
                    loc: r.loc,
                })
                .collect(),
            initial_info: dae
                .initial_equations
                .iter()
                .map(|r| EquationInfo {
                    text: r.text.clone(),
                    loc: r.loc,
                })
                .collect(),
        })
    }

    /// Number of IDA unknowns.
    pub fn n_unknowns(&self) -> usize {
        self.n
    }

    /// Sparsity pattern of the iteration matrix `dF/dy + cj dF/dy'`.
    pub fn jacobian_pattern(&self) -> &CscPattern {
        &self.pattern
    }

    /// The `DaeSystem` it was compiled from.
    pub fn dae(&self) -> &DaeSystem {
        &self.dae
    }

    /// A fresh evaluator with start values, parameters and constants loaded.
    pub fn evaluator(&self) -> Evaluator<'_> {
        let mut regs = vec![0.0; self.n_regs];
        for &(r, v) in &self.constants {
            regs[r as usize] = v;
        }
        for (v, var) in self.dae.variables.iter().enumerate() {
            regs[self.var_reg[v] as usize] = var.start;
            regs[self.pre_reg[v] as usize] = var.start;
        }
        Evaluator {
            m: self,
            regs,
            residual_evals: 0,
            jacobian_evals: 0,
            bad_residual: None,
            bad_point: None,
            root_offset: vec![0.0; self.roots.len()],
            root_band: vec![0.0; self.roots.len()],
            tolerances: self.tolerances(1e-6),
        }
    }

    /// IDA's tolerances of the unknowns for relative tolerance `rtol`.
    pub fn tolerances(&self, rtol: f64) -> Tolerances {
        Tolerances::new(
            rtol,
            self.dae
                .unknowns
                .iter()
                .map(|u| self.dae.variables[u.var].nominal),
        )
    }
}

/// The register file of one run, with counters; IDA's [`Problem`].
pub struct Evaluator<'m> {
    /// The model.
    pub m: &'m CompiledModel,
    /// Registers.
    pub regs: Vec<f64>,
    /// Residual evaluations made through this evaluator.
    pub residual_evals: u64,
    /// Jacobian evaluations made through this evaluator.
    pub jacobian_evals: u64,
    /// First residual found non-finite: (index, time).
    pub bad_residual: Option<(usize, f64)>,
    /// The point `(t, y, y')` where [`Evaluator::bad_residual`] was found.
    pub bad_point: Option<(f64, Vec<f64>, Vec<f64>)>,
    /// Shift of each root function (see [`Evaluator::shift_crossed_roots`]).
    pub root_offset: Vec<f64>,
    /// Half-width of each root function's hysteresis band (see [`Evaluator::set_root_bands`]).
    pub root_band: Vec<f64>,
    /// The tolerances of the run: the scale of every nonlinear solve.
    pub tolerances: Tolerances,
}

impl Evaluator<'_> {
    /// Loads `t`, `y`, `y'`.
    pub fn load(&mut self, t: f64, y: &[f64], yp: &[f64]) {
        let m = self.m;
        self.regs[TIME as usize] = t;
        self.regs[m.y0..m.y0 + m.n].copy_from_slice(y);
        self.regs[m.yp0..m.yp0 + m.n].copy_from_slice(yp);
    }

    /// Current `y` (from the registers).
    pub fn y(&self) -> &[f64] {
        &self.regs[self.m.y0..self.m.y0 + self.m.n]
    }

    /// Current `y'`.
    pub fn yp(&self) -> &[f64] {
        &self.regs[self.m.yp0..self.m.yp0 + self.m.n]
    }

    /// Sets the `initial()` flag.
    pub fn set_initial(&mut self, on: bool) {
        self.regs[INITIAL as usize] = if on { 1.0 } else { 0.0 };
    }

    /// True while `initial()` is set.
    pub fn is_initial(&self) -> bool {
        self.regs[INITIAL as usize] != 0.0
    }

    /// Sets the event flag.
    pub fn set_event(&mut self, on: bool) {
        self.regs[EVENT as usize] = if on { 1.0 } else { 0.0 };
    }

    /// Value of a variable.
    pub fn var(&self, v: VarId) -> f64 {
        self.regs[self.m.var_reg[v] as usize]
    }

    /// Sets a variable.
    pub fn set_var(&mut self, v: VarId, x: f64) {
        let r = self.m.var_reg[v] as usize;
        self.regs[r] = x;
    }

    /// Runs the assignments and residuals on the loaded point.
    pub fn run_main(&mut self) {
        self.residual_evals += 1;
        self.m.main.run(&mut self.regs, &self.m.tables);
    }

    /// Residual values after [`Evaluator::run_main`].
    pub fn residual_value(&self, i: usize) -> f64 {
        self.regs[self.m.res_out[i] as usize]
    }

    /// Runs `main` and `main_jac` with `cj`.
    pub fn run_jacobian(&mut self, cj: f64) {
        self.regs[CJ as usize] = cj;
        self.jacobian_evals += 1;
        self.run_main();
        self.m.main_jac.run(&mut self.regs, &self.m.tables);
    }

    /// Runs `main`, `main_jac` and `init` with `cj`.
    pub fn run_init(&mut self, cj: f64) {
        self.run_jacobian(cj);
        self.m.init.run(&mut self.regs, &self.m.tables);
    }

    /// Evaluates indicators (after `main`).
    pub fn run_indicators(&mut self) {
        self.m.indicators.run(&mut self.regs, &self.m.tables);
    }

    /// Evaluates relations (after `main`).
    pub fn run_relations(&mut self) {
        self.m.relations.run(&mut self.regs, &self.m.tables);
    }

    /// Runs a standalone program.
    pub fn run(&mut self, p: &Program) {
        p.run(&mut self.regs, &self.m.tables);
    }

    /// Register value.
    pub fn reg(&self, r: Reg) -> f64 {
        self.regs[r as usize]
    }
}

impl Evaluator<'_> {
    /// The operation that makes row `i` (a residual, or initial equation `i - n`) not finite:
    /// at the point recorded with [`Evaluator::bad_residual`] if there is one, else at the
    /// loaded point. See [`crate::domain::explain`].
    pub fn explain_row(&mut self, i: usize) -> Option<(String, Option<hmcc_lang::Loc>)> {
        if let Some((t, y, yp)) = self.bad_point.clone() {
            self.load(t, &y, &yp);
        }
        let m = self.m;
        let e = if i < m.n {
            self.run_main();
            &m.dae.residuals.get(i)?.expr
        } else {
            self.run_init(0.0);
            &m.dae.initial_equations.get(i - m.n)?.expr
        };
        crate::domain::explain(self, e)
    }
}

impl Evaluator<'_> {
    /// After an event (indicators evaluated at the restart point): a root function that crossed
    /// in direction `dir` but is back on its old side within round-off (`|g| <= tol[k]`; the
    /// algebraic re-solve moved it) is shifted to lie just on its new side, so IDA does not
    /// report the same crossing again. Other crossed roots lose their shift.
    pub fn shift_crossed_roots(&mut self, crossed: &[(usize, i32)], tol: &[f64]) {
        for (i, &k) in self.m.roots.iter().enumerate() {
            let Some(&(_, dir)) = crossed.iter().find(|c| c.0 == k) else {
                continue;
            };
            let g = self.regs[self.m.ind_out[k] as usize];
            let dir = f64::from(dir);
            let back =
                dir != 0.0 && g * dir <= 0.0 && g.abs() <= tol.get(k).copied().unwrap_or(0.0);
            self.root_offset[i] = if back {
                g - dir * 1e-12 * (1.0 + g.abs())
            } else {
                0.0
            };
        }
    }

    /// Sets the hysteresis of every root function for the integration segment that starts at
    /// the loaded point (indicators evaluated): a held condition changes only once its
    /// indicator is [`ROOT_HYSTERESIS`]·(1 + |g|) past zero on the far side, `g` the indicator
    /// now. Round-off that dithers an indicator around zero (a relative speed of an open
    /// clutch that is zero in exact arithmetic) then triggers no events; a real crossing is
    /// found that much later, far below the event-time tolerance.
    pub fn set_root_bands(&mut self) {
        for (i, &k) in self.m.roots.iter().enumerate() {
            let g = self.regs[self.m.ind_out[k] as usize];
            self.root_band[i] = ROOT_HYSTERESIS * (1.0 + g.abs());
        }
    }

    /// Drops the shifts of root functions that have moved far from zero (indicators evaluated
    /// at an accepted step), where removing the shift cannot change their sign.
    pub fn relax_root_shifts(&mut self) {
        for (i, &k) in self.m.roots.iter().enumerate() {
            let g = self.regs[self.m.ind_out[k] as usize];
            if self.root_offset[i] != 0.0 && g.abs() > 1e3 * self.root_offset[i].abs() {
                self.root_offset[i] = 0.0;
            }
        }
    }
}

impl Problem for Evaluator<'_> {
    fn residual(&mut self, t: f64, y: &[f64], yp: &[f64], r: &mut [f64]) -> CallbackResult {
        self.load(t, y, yp);
        self.residual_evals += 1;
        self.m
            .main_for_residuals
            .run(&mut self.regs, &self.m.tables);
        let mut ok = true;
        for (i, (dst, &reg)) in r.iter_mut().zip(&self.m.res_out).enumerate() {
            let v = self.regs[reg as usize];
            if !v.is_finite() && ok {
                ok = false;
                if self.bad_residual.is_none() {
                    self.bad_point = Some((t, y.to_vec(), yp.to_vec()));
                }
                self.bad_residual = Some((i, t));
            }
            *dst = v;
        }
        if ok {
            CallbackResult::Ok
        } else {
            CallbackResult::Recoverable
        }
    }

    fn jacobian(
        &mut self,
        t: f64,
        cj: f64,
        y: &[f64],
        yp: &[f64],
        values: &mut [f64],
    ) -> CallbackResult {
        self.load(t, y, yp);
        self.regs[CJ as usize] = cj;
        self.jacobian_evals += 1;
        self.residual_evals += 1;
        let m = self.m;
        m.main_for_jacobian.run(&mut self.regs, &m.tables);
        m.main_jac.run(&mut self.regs, &m.tables);
        for (dst, &reg) in values.iter_mut().zip(&self.m.jac_out) {
            *dst = self.regs[reg as usize];
        }
        if values.iter().all(|v| v.is_finite()) {
            CallbackResult::Ok
        } else {
            CallbackResult::Recoverable
        }
    }

    fn roots(&mut self, t: f64, y: &[f64], yp: &[f64], g: &mut [f64]) -> CallbackResult {
        self.load(t, y, yp);
        self.m.roots_program.run(&mut self.regs, &self.m.tables);
        if self.m.roots_then_indicators {
            self.run_indicators();
        }
        for (i, (dst, &k)) in g.iter_mut().zip(&self.m.roots).enumerate() {
            // the held condition's side decides where the band puts the crossing
            let held = self.regs[self.m.cond_reg[k] as usize];
            let side = if self.m.cond_value[k].is_some() {
                // a held `sign(x)`: its value is the side
                held.signum() * f64::from(held != 0.0)
            } else if held != 0.0 {
                1.0
            } else {
                -1.0
            };
            let band = self.m.root_polarity[i] * self.root_band[i] * side;
            *dst = self.regs[self.m.roots_out[k] as usize] - self.root_offset[i] + band;
        }
        CallbackResult::Ok
    }
}
