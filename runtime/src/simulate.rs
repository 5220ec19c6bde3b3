//! The simulation driver: parameters, initialization, IDA integration with events, output.
//!
//! Contract: [`CompiledModel::new`] compiles a [`DaeSystem`] once; [`CompiledModel::simulate`]
//! may then run concurrently from several threads with different [`SimOptions`]. Output rows lie
//! on the grid `start + k·interval` plus two rows (before, after) at each event instant.
//! Columns: the variables, aliases and parameters (constant, [`ColumnKind::Parameter`]) in
//! declaration order, each with its own unit and description, or the subset
//! [`SimOptions::outputs`] names, in the same order; a column equal to an earlier one up to
//! sign is marked as its [`Repeat`]. A result is only returned complete; any
//! failure is a [`SimError`] carrying the time, IDA's last step and the worst equations.

use std::time::Instant;

use hmcc_compiler::dae::{DaeSystem, VarRole};
use hmcc_compiler::expr::VarId;

use crate::bounds::BoundWatch;
use crate::error::{SimError, SimErrorKind};
use crate::eval::{Program, Reg};
use crate::ida::{Ida, IdaError, StopReason};
use crate::integration::{setup_error, Integration};
pub use crate::model::CompiledModel;
use crate::model::{CondKind, Evaluator};
use crate::result::{Column, ColumnKind, Repeat, SimResult, SimStats};

/// Unknown count from which the sparse (KLU) linear solver is used.
pub const SPARSE_FROM: usize = 20;

/// Relative step size below which a step counts as tiny.
pub const MIN_STEP: f64 = 1e-13;

/// Consecutive tiny steps after which the integration is considered stalled (a restart after
/// an event may legitimately begin with a few tiny steps).
pub const TINY_STEP_LIMIT: usize = 100;

/// Watches for a stalled integration: more than [`TINY_STEP_LIMIT`] tiny steps in a row
/// (below [`MIN_STEP`] relative to the time) that do not grow. A run of tiny steps that keeps
/// growing past one and a half times the largest before it is no stall: IDA's first steps from
/// a state whose rate is huge against its tolerance start tiny and double until they are not.
#[derive(Debug, Clone, Default)]
pub(crate) struct StallWatch {
    /// Tiny steps in the current run that did not grow.
    pub stalled: usize,
    largest: f64,
}

impl StallWatch {
    /// Records an internal step of size `h` ending at `t` (`plain`: not at a root or stop
    /// time); true once the integration has stalled.
    pub fn step(&mut self, plain: bool, h: f64, t: f64) -> bool {
        if !plain || h.abs() >= MIN_STEP * (1.0 + t.abs()) {
            *self = StallWatch::default();
            return false;
        }
        if h.abs() > 1.5 * self.largest {
            self.largest = h.abs();
        } else {
            self.stalled += 1;
        }
        self.stalled > TINY_STEP_LIMIT
    }
}

/// Consecutive events closer than 1e-10·(1+|t|) that count as chattering.
pub const CHATTER_LIMIT: usize = 50;

/// Settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Start time.
    pub start_time: f64,
    /// Stop time.
    pub stop_time: f64,
    /// Relative tolerance; the absolute tolerance of each unknown is `tolerance * nominal`.
    pub tolerance: f64,
    /// Output grid spacing.
    pub interval: f64,
    /// Overrides of parameters by name (their bindings are then not evaluated).
    pub parameters: Vec<(String, f64)>,
    /// Largest number of events before the run is stopped.
    pub max_events: usize,
    /// Names of the columns to record, `None` for every column. The result keeps the
    /// selected columns in [`CompiledModel::columns`] order; only what they depend on is
    /// evaluated at the output points.
    pub outputs: Option<Vec<String>>,
    /// How the output points between IDA's steps are computed.
    pub interpolation: Interpolation,
}

/// How the values at the output points inside an IDA step are computed. Both evaluate IDA's
/// interpolating polynomial of the step; they differ in round-off only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// The polynomial's Taylor coefficients are read once per step (`IDAGetDky` of orders
    /// 0 to the step's order at its end) and evaluated in Rust at each output point.
    #[default]
    StepPolynomial,
    /// `IDAGetDky` at every output point (once for y, once more for y' if needed): the
    /// reference the step polynomial is tested against.
    PerPoint,
}

/// IDA's interpolating polynomial over the last step, as Taylor coefficients about the step
/// end `tn`: y(t) = Σ_j a_j (t − tn)^j, with a_j = y^(j)(tn)/j!, j = 0 ..= order.
struct StepPolynomial {
    tn: f64,
    /// Number of coefficients (order + 1).
    terms: usize,
    /// `coef[j*n .. (j+1)*n]` = a_j.
    coef: Vec<f64>,
    n: usize,
}

impl StepPolynomial {
    fn new(n: usize) -> StepPolynomial {
        StepPolynomial {
            tn: f64::NAN,
            terms: 0,
            coef: vec![0.0; n * (crate::ida::MAX_ORDER + 1)],
            n,
        }
    }

    /// Reads the polynomial of the step that ended at `tn`.
    fn read<P: crate::ida::Problem>(&mut self, ida: &mut Ida<P>, tn: f64) -> Result<(), IdaError> {
        let order = ida.last_order().min(crate::ida::MAX_ORDER);
        let n = self.n;
        let mut factorial = 1.0;
        for j in 0..=order {
            if j > 0 {
                factorial *= j as f64;
            }
            let a = &mut self.coef[j * n..(j + 1) * n];
            ida.dky(tn, j as i32, a)?;
            if j > 1 {
                a.iter_mut().for_each(|x| *x /= factorial);
            }
        }
        self.tn = tn;
        self.terms = order + 1;
        Ok(())
    }

    /// y(t) into `y` at the unknowns `y_at` and, if given, y'(t) into `yp` at the unknowns
    /// `yp_at` (Horner's scheme); the other entries are left as they are.
    fn eval(&self, t: f64, y: &mut [f64], y_at: &[usize], yp: Option<(&mut [f64], &[usize])>) {
        let (n, s, last) = (self.n, t - self.tn, self.terms - 1);
        let a = |j: usize, i: usize| self.coef[j * n + i];
        for &i in y_at {
            let mut v = a(last, i);
            for j in (0..last).rev() {
                v = v * s + a(j, i);
            }
            y[i] = v;
        }
        if let Some((yp, yp_at)) = yp {
            for &i in yp_at {
                let mut d = 0.0;
                if last > 0 {
                    d = last as f64 * a(last, i);
                    for j in (1..last).rev() {
                        d = d * s + j as f64 * a(j, i);
                    }
                }
                yp[i] = d;
            }
        }
    }
}

impl SimOptions {
    /// Options from a model's `experiment` annotation, with defaults 0, 1, 1e-6, (stop-start)/500.
    pub fn from_experiment(dae: &DaeSystem) -> SimOptions {
        let e = dae.experiment;
        let start_time = e.start_time.unwrap_or(0.0);
        let stop_time = e.stop_time.unwrap_or(1.0);
        SimOptions {
            start_time,
            stop_time,
            tolerance: e.tolerance.unwrap_or(1e-6),
            interval: e.interval.unwrap_or((stop_time - start_time) / 500.0),
            parameters: Vec::new(),
            max_events: 100_000,
            outputs: None,
            interpolation: Interpolation::default(),
        }
    }
}

/// Where one result column's value comes from: `scale · register + offset` (no register:
/// the constant `offset`).
#[derive(Debug, Clone, Copy)]
struct ColumnSource {
    reg: Option<Reg>,
    scale: f64,
    offset: f64,
}

/// The recorded columns of one run and how to compute them at an output point.
struct OutputPlan {
    columns: Vec<Column>,
    sources: Vec<ColumnSource>,
    /// The part of the main program the recorded columns depend on.
    observe: Program,
    /// Whether the recorded columns depend on `y'` (else it is not interpolated).
    needs_yp: bool,
    /// The unknowns whose `y` the recorded columns read (the only ones interpolated).
    y_at: Vec<usize>,
    /// The unknowns whose `y'` they read.
    yp_at: Vec<usize>,
}

/// The rows recorded so far.
struct Output<'p> {
    plan: &'p OutputPlan,
    time: Vec<f64>,
    data: Vec<Vec<f64>>,
}

impl Output<'_> {
    /// Records the row at `t` from the registers of `ev`; a value that is not finite (an
    /// observed variable out of its domain, such as `sqrt` of a negative number) stops the run
    /// with the variable's name.
    fn push(&mut self, ev: &Evaluator, t: f64) -> Result<(), SimError> {
        let row: Vec<f64> = self
            .plan
            .sources
            .iter()
            .map(|s| s.reg.map_or(0.0, |r| s.scale * ev.reg(r)) + s.offset)
            .collect();
        if let Some(i) = row.iter().position(|x| !x.is_finite()) {
            let name = &self.plan.columns[i].name;
            return Err(SimError::new(
                SimErrorKind::DomainError,
                format!("`{name}` is {} at t = {t}: an expression left its domain (for example sqrt or log of a negative number)", row[i]),
            )
            .at(t));
        }
        self.time.push(t);
        self.data.push(row);
        Ok(())
    }
}

/// The result columns of `dae` (every column a run can record), in result order.
pub fn result_columns(d: &DaeSystem) -> Vec<Column> {
    column_table(d).into_iter().map(|(c, _)| c).collect()
}

/// Where a result column's value comes from: `scale · var + offset` (no variable: the constant
/// `offset`).
#[derive(Debug, Clone, Copy)]
struct ColumnOrigin {
    var: Option<VarId>,
    scale: f64,
    offset: f64,
}

/// Every result column with its origin, in declaration order (the order of the model text;
/// derivative variables after the declared ones): the variables (not the internal `$` ones),
/// the aliases, and the parameters. Each column carries the unit and description of its own
/// declaration, so an alias `n = 30/pi * w` keeps `1/min` while `w` keeps `rad/s`.
fn column_table(d: &DaeSystem) -> Vec<(Column, ColumnOrigin)> {
    let mut cols: Vec<(usize, Column, ColumnOrigin)> =
        Vec::with_capacity(d.variables.len() + d.aliases.len());
    for (i, v) in d.variables.iter().enumerate() {
        if v.name.starts_with('$') {
            continue;
        }
        let kind = if v.role == VarRole::Parameter {
            ColumnKind::Parameter
        } else {
            ColumnKind::Variable
        };
        let column = Column {
            name: v.name.clone(),
            unit: v.unit.clone(),
            description: v.description.clone(),
            kind,
            repeats: None,
        };
        let origin = ColumnOrigin {
            var: Some(i),
            scale: 1.0,
            offset: 0.0,
        };
        cols.push((v.declared, column, origin));
    }
    for a in &d.aliases {
        let kind = match a.var.and_then(|v| d.variables.get(v)) {
            Some(v) if v.role != VarRole::Parameter => ColumnKind::Variable,
            _ => ColumnKind::Parameter,
        };
        let column = Column {
            name: a.name.clone(),
            unit: a.unit.clone(),
            description: a.description.clone(),
            kind,
            repeats: None,
        };
        let origin = ColumnOrigin {
            var: a.var,
            scale: a.scale,
            offset: a.offset,
        };
        cols.push((a.declared, column, origin));
    }
    // declaration indices are unique among the columns
    cols.sort_unstable_by_key(|c| c.0);
    cols.into_iter().map(|(_, c, o)| (c, o)).collect()
}

/// Marks each column of `columns` whose origin is `±var` with the first such column of the
/// same variable as a [`Repeat`] of it.
fn mark_repeats(columns: &mut [Column], origins: &[ColumnOrigin]) {
    let mut first: std::collections::HashMap<VarId, (usize, f64)> = Default::default();
    for (i, o) in origins.iter().enumerate() {
        let Some(v) = o.var else { continue };
        if o.offset != 0.0 || o.scale.abs() != 1.0 {
            continue;
        }
        match first.get(&v) {
            Some(&(of, scale)) => {
                columns[i].repeats = Some(Repeat {
                    of,
                    negated: scale != o.scale,
                })
            }
            None => {
                first.insert(v, (i, o.scale));
            }
        }
    }
}

impl CompiledModel {
    /// Compiles `dae` for simulation.
    pub fn new(dae: &DaeSystem) -> Result<CompiledModel, SimError> {
        CompiledModel::compile(dae).map_err(|e| {
            SimError::new(
                SimErrorKind::Compile,
                format!("cannot compile the model: {}", e.0),
            )
        })
    }

    /// The result columns.
    pub fn columns(&self) -> Vec<Column> {
        result_columns(&self.dae)
    }

    /// The recorded columns for `outputs` (`None`: all) and their sources.
    fn output_plan(&self, outputs: Option<&[String]>) -> Result<OutputPlan, SimError> {
        let (columns, origins): (Vec<Column>, Vec<_>) = column_table(&self.dae).into_iter().unzip();
        let keep: Vec<usize> = match outputs {
            None => (0..columns.len()).collect(),
            Some(names) => {
                let mut keep = Vec::with_capacity(names.len());
                for name in names {
                    match columns.iter().position(|c| &c.name == name) {
                        Some(i) => keep.push(i),
                        None => {
                            return Err(SimError::new(
                                SimErrorKind::Parameter,
                                format!("the model has no variable `{name}` to record"),
                            ))
                        }
                    }
                }
                keep.sort_unstable();
                keep.dedup();
                keep
            }
        };
        let sources: Vec<ColumnSource> = keep
            .iter()
            .map(|&i| {
                let o: ColumnOrigin = origins[i];
                ColumnSource {
                    reg: o.var.map(|v| self.var_reg[v]),
                    scale: o.scale,
                    offset: o.offset,
                }
            })
            .collect();
        let mut columns: Vec<Column> = keep.iter().map(|&i| columns[i].clone()).collect();
        let kept: Vec<ColumnOrigin> = keep.iter().map(|&i| origins[i]).collect();
        mark_repeats(&mut columns, &kept);
        let needed: Vec<Reg> = sources.iter().filter_map(|s| s.reg).collect();
        let observe = self.main.slice(&needed);
        let yp = (self.yp0 as Reg)..(self.yp0 + self.n) as Reg;
        let needs_yp = observe.reads_any(yp.clone()) || needed.iter().any(|r| yp.contains(r));
        let mut read = observe.sources();
        read.extend(&needed);
        let unknowns_in = |first: usize| {
            let mut at: Vec<usize> = read
                .iter()
                .map(|&r| r as usize)
                .filter(|r| (first..first + self.n).contains(r))
                .map(|r| r - first)
                .collect();
            at.sort_unstable();
            at.dedup();
            at
        };
        let (y_at, yp_at) = (unknowns_in(self.y0), unknowns_in(self.yp0));
        Ok(OutputPlan {
            columns,
            sources,
            observe,
            needs_yp,
            y_at,
            yp_at,
        })
    }

    /// The part of the main program that the assertions and the root indicators read: what
    /// must run after every step.
    pub(crate) fn step_program(&self) -> Program {
        let mut needed = self.assertions.sources();
        needed.extend(self.indicators.sources());
        needed.extend(self.bounds.sources());
        needed.extend(self.bound_out.iter().flatten());
        // an output may be a register of `main` itself (an indicator that is one variable)
        needed.extend(&self.assert_out);
        needed.extend(&self.ind_out);
        self.main.slice(&needed)
    }

    pub(crate) fn apply_parameters(
        &self,
        ev: &mut Evaluator,
        opts: &SimOptions,
    ) -> Result<(), SimError> {
        let mut overridden = vec![false; self.dae.variables.len()];
        for (name, value) in &opts.parameters {
            match self.dae.var_id(name) {
                Some(v) if self.dae.variables[v].role == VarRole::Parameter => {
                    ev.set_var(v, *value);
                    overridden[v] = true;
                }
                Some(_) => {
                    return Err(SimError::new(
                        SimErrorKind::Parameter,
                        format!("`{name}` is not a parameter"),
                    ));
                }
                None => {
                    return Err(SimError::new(
                        SimErrorKind::Parameter,
                        format!("the model has no parameter `{name}`"),
                    ))
                }
            }
        }
        for (v, p) in &self.param_bindings {
            if !overridden[*v] {
                ev.run(p);
            }
        }
        for v in 0..self.dae.variables.len() {
            ev.regs[self.pre_reg[v] as usize] = ev.var(v);
        }
        ev.run(&self.event_times);
        Ok(())
    }

    /// Times of the time and sample events strictly after `t` (sorted, the first is next).
    pub(crate) fn next_time_event(&self, ev: &Evaluator, t: f64) -> Option<(f64, Vec<usize>)> {
        let eps = 1e-12 * (1.0 + t.abs());
        let mut best: Option<(f64, Vec<usize>)> = None;
        for (k, kind) in self.cond_kind.iter().enumerate() {
            let te = match *kind {
                CondKind::State(_) => continue,
                CondKind::Time(r) => ev.reg(r),
                CondKind::Sample(s, i) => {
                    let (s, i) = (ev.reg(s), ev.reg(i));
                    if i.is_nan() || i <= 0.0 {
                        continue;
                    }
                    if t + eps < s {
                        s
                    } else {
                        let k = ((t + eps - s) / i).floor() + 1.0;
                        s + k * i
                    }
                }
            };
            if !te.is_finite() || te <= t + eps {
                continue;
            }
            match &mut best {
                Some((bt, ks)) if (te - *bt).abs() <= eps => ks.push(k),
                Some((bt, _)) if te > *bt => {}
                _ => best = Some((te, vec![k])),
            }
        }
        best
    }

    /// Runs one simulation.
    pub fn simulate(&self, opts: &SimOptions) -> Result<SimResult, SimError> {
        // the grid must advance time: `t + interval == t` would never reach the stop time
        let valid = opts.stop_time >= opts.start_time
            && opts.interval > 0.0
            && opts.tolerance > 0.0
            && opts.start_time + opts.interval > opts.start_time
            && ((opts.stop_time - opts.start_time) / opts.interval).is_finite();
        if !valid {
            return Err(SimError::new(
                SimErrorKind::Parameter,
                "invalid start/stop time, interval or tolerance",
            ));
        }
        let t0 = opts.start_time;
        let plan = self.output_plan(opts.outputs.as_deref())?;
        let init_start = Instant::now();
        let mut run = Integration::start(self, opts)?;
        let init_seconds = init_start.elapsed().as_secs_f64();

        let mut out = Output {
            plan: &plan,
            time: Vec::new(),
            data: Vec::new(),
        };
        // the initialized point is loaded with the main program run
        let ev = run.ida.problem_mut();
        out.push(ev, t0)?;
        let mut bounds = BoundWatch::new(ev);
        bounds.check(ev, t0);
        let mut stats = SimStats {
            init_seconds,
            ..Default::default()
        };
        let mut event_times = Vec::new();

        let int_start = Instant::now();
        let n = self.n;
        let mut k_grid: u64 = 1;
        let grid = |k: u64| t0 + k as f64 * opts.interval;
        let end_eps = 1e-12 * (1.0 + opts.stop_time.abs());
        let mut buf_y = vec![0.0; n];
        let mut buf_yp = vec![0.0; n];
        let mut poly = StepPolynomial::new(n);

        while run.t < opts.stop_time - end_eps && run.ds.terminate.is_none() {
            let step = run.step(opts.stop_time)?;
            let t_new = step.t;
            // Output grid points passed by this step (an event instant gets its own rows),
            // from the step's interpolating polynomial, read once when a point needs it.
            let mut poly_read = false;
            let setup_err = |e| setup_error(e, t_new);
            while grid(k_grid) <= t_new + end_eps && grid(k_grid) <= opts.stop_time + end_eps {
                let tg = grid(k_grid).min(t_new);
                let at_event =
                    !matches!(step.reason, StopReason::Tout) && (tg - t_new).abs() <= end_eps;
                if at_event && t_new < opts.stop_time - end_eps {
                    k_grid += 1;
                    continue;
                }
                match opts.interpolation {
                    Interpolation::StepPolynomial => {
                        if !poly_read {
                            poly.read(&mut run.ida, t_new).map_err(setup_err)?;
                            poly_read = true;
                        }
                        let yp = plan
                            .needs_yp
                            .then_some((buf_yp.as_mut_slice(), plan.yp_at.as_slice()));
                        poly.eval(tg, &mut buf_y, &plan.y_at, yp);
                    }
                    Interpolation::PerPoint => {
                        run.ida.dky(tg, 0, &mut buf_y).map_err(setup_err)?;
                        if plan.needs_yp {
                            run.ida.dky(tg, 1, &mut buf_yp).map_err(setup_err)?;
                        }
                    }
                }
                let ev = run.ida.problem_mut();
                ev.load(tg, &buf_y, &buf_yp);
                ev.run(&plan.observe);
                out.push(ev, tg)?;
                k_grid += 1;
            }
            run.check_step(&step)?;
            bounds.check(run.ida.problem_mut(), t_new);
            let Some(crossed) = run.crossings(&step) else {
                continue;
            };
            let events_before = run.events;
            run.event(&crossed)?;
            let t = run.t;
            let ev = run.ida.problem_mut();
            if run.events > events_before {
                event_times.push(t);
                let after = std::mem::replace(&mut ev.regs, std::mem::take(&mut run.before_event));
                out.push(ev, t)?;
                run.before_event = std::mem::replace(&mut ev.regs, after);
                out.push(ev, t)?;
            } else if k_grid > 1 && (grid(k_grid - 1) - t).abs() <= end_eps {
                // a relation flipped and changed nothing: no event of the model (the grid row
                // left to the event's rows is written once)
                out.push(ev, t)?;
            }
        }
        // Grid points not reached (terminate): none are emitted beyond the final time.
        let t = run.t;
        if out.time.last().is_some_and(|&tl| tl < t - end_eps) {
            let ev = run.ida.problem_mut();
            ev.run_main();
            out.push(ev, t)?;
        }
        stats.events = run.events;
        let ida_stats = run.ida_stats();
        stats.steps = ida_stats.steps;
        stats.corrector_failures = ida_stats.corrector_failures;
        stats.error_test_failures = ida_stats.error_test_failures;
        stats.residual_evals = run.ida.problem().residual_evals;
        stats.jacobian_evals = run.ida.problem().jacobian_evals;
        stats.integration_seconds = int_start.elapsed().as_secs_f64();
        let (time, data) = (out.time, out.data);
        Ok(SimResult {
            model: self.dae.name.clone(),
            columns: plan.columns,
            time,
            data,
            event_times,
            stats,
            bound_violations: bounds.violations,
            terminated: run.ds.terminate.clone().map(|m| (t, m)),
        })
    }
}
