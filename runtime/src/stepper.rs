//! Step-by-step integration for a caller that owns the time axis (an FMU's co-simulation
//! master or model-exchange integrator).
//!
//! Contract: [`Stepper::new`] applies the parameters of a [`SimOptions`], initializes as
//! [`CompiledModel::simulate`] does and sets up IDA with the same tolerances, linear solver
//! and event handling. [`Stepper::advance`] integrates from the current time to a given
//! time, handling every state, time and sample event on the way (event iteration, `reinit`,
//! IDA restart) exactly like `simulate`, and leaves the point at the end loaded with the whole
//! main program run, so [`Stepper::value`] reads any variable. [`Stepper::set_values`] changes
//! parameters or inputs between steps: the change is treated as an event at the current time
//! (algebraic re-solve, discrete update, IDA restart), so values held over the next step are
//! consistent. A [`Snapshot`] saves and restores the complete run state. Model exchange uses
//! [`Stepper::derivatives`], [`Stepper::indicators`] and [`Stepper::event_update`], which work
//! on the same register file without integrating.

use hmcc_compiler::dae::VarRole;
use hmcc_compiler::expr::VarId;

use crate::error::{SimError, SimErrorKind};
use crate::events::{algebraic_columns, handle_event, DiscreteState};
use crate::ida::{Ida, IdaConfig, IdaError, LinearSolverKind, Problem, StopReason};
use crate::init::{initialize, named};
use crate::model::{CompiledModel, Evaluator};
use crate::newton::newton;
use crate::simulate::{SimOptions, StallWatch, CHATTER_LIMIT, SPARSE_FROM};

/// How a call to [`Stepper::advance`] ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StepEnd {
    /// The requested time was reached.
    Reached,
    /// `terminate(message)` fired at the current time, before the requested time.
    Terminated(String),
}

/// A saved run state (see [`Stepper::snapshot`]).
#[derive(Debug, Clone)]
pub struct Snapshot {
    t: f64,
    regs: Vec<f64>,
    ds: DiscreteState,
    root_offset: Vec<f64>,
    root_band: Vec<f64>,
    events: u64,
}

/// One run advanced by its caller.
pub struct Stepper<'m> {
    m: &'m CompiledModel,
    ida: Ida<Evaluator<'m>>,
    ds: DiscreteState,
    t: f64,
    max_events: usize,
    events: u64,
    chatter: usize,
    last_event_t: f64,
    /// Model exchange: the next time event announced to the caller, with its conditions.
    announced: Option<(f64, Vec<usize>)>,
}

fn ida_error(e: &IdaError, message: &str) -> SimError {
    let t = e.time().unwrap_or(f64::NAN);
    let text = if message.is_empty() {
        format!("integration failed: {e}")
    } else {
        format!("integration failed: {e} — {message}")
    };
    SimError::new(SimErrorKind::Integration, text).at(t)
}

impl<'m> Stepper<'m> {
    /// Applies `opts.parameters`, initializes at `opts.start_time` and sets up IDA with
    /// `opts.tolerance` (`stop_time` and `interval` are not used).
    pub fn new(m: &'m CompiledModel, opts: &SimOptions) -> Result<Stepper<'m>, SimError> {
        if opts.tolerance <= 0.0 || !opts.start_time.is_finite() {
            return Err(SimError::new(
                SimErrorKind::Parameter,
                "invalid start time or tolerance",
            ));
        }
        let t0 = opts.start_time;
        let mut ev = m.evaluator();
        ev.tolerances = m.tolerances(opts.tolerance);
        m.apply_parameters(&mut ev, opts)?;
        let mut ds = DiscreteState::default();
        initialize(&mut ev, &mut ds, t0)?;
        ev.run_main();
        let (y0, yp0) = (ev.y().to_vec(), ev.yp().to_vec());
        let cfg = IdaConfig {
            rtol: opts.tolerance,
            atol: ev.tolerances.atol.clone(),
            id: m
                .differential
                .iter()
                .map(|&d| if d { 1.0 } else { 0.0 })
                .collect(),
            n_roots: m.roots.len(),
            pattern: m.pattern.clone(),
            linear_solver: if m.n < SPARSE_FROM {
                LinearSolverKind::Dense
            } else {
                LinearSolverKind::Klu
            },
            max_steps: 100_000,
            max_step: 0.0,
            suppress_algebraic: true,
        };
        let ida = Ida::new(ev, t0, &y0, &yp0, &cfg).map_err(|e| {
            SimError::new(SimErrorKind::Integration, format!("cannot set up IDA: {e}")).at(t0)
        })?;
        let mut s = Stepper {
            m,
            ida,
            ds,
            t: t0,
            max_events: opts.max_events,
            events: 0,
            chatter: 0,
            last_event_t: f64::NEG_INFINITY,
            announced: None,
        };
        s.announced = m.next_time_event(s.ida.problem(), t0);
        s.arm_roots();
        Ok(s)
    }

    /// The current time.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The number of events so far.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// The value of variable `v` at the current point.
    pub fn value(&self, v: VarId) -> f64 {
        self.ida.problem().var(v)
    }

    /// The message of a `terminate(...)` that fired, if any.
    pub fn terminated(&self) -> Option<&str> {
        self.ds.terminate.as_deref()
    }

    fn setup_err(&self, e: IdaError) -> SimError {
        SimError::new(SimErrorKind::Integration, format!("IDA: {e}")).at(self.t)
    }

    /// Evaluates the indicators at the loaded point and sets the root bands around them.
    fn arm_roots(&mut self) {
        let ev = self.ida.problem_mut();
        ev.run_main();
        ev.run_indicators();
        ev.set_root_bands();
        self.ds.record_indicators(ev);
    }

    /// Integrates to `t_end`, handling every event on the way.
    pub fn advance(&mut self, t_end: f64) -> Result<StepEnd, SimError> {
        let m = self.m;
        let end_eps = 1e-12 * (1.0 + t_end.abs());
        let mut stall = StallWatch::default();
        while self.t < t_end - end_eps {
            if let Some(msg) = &self.ds.terminate {
                return Ok(StepEnd::Terminated(msg.clone()));
            }
            let next_te = m.next_time_event(self.ida.problem(), self.t);
            let tstop = match &next_te {
                Some((te, _)) if *te < t_end => *te,
                _ => t_end,
            };
            self.ida
                .set_stop_time(tstop)
                .map_err(|e| self.setup_err(e))?;
            let reason = self.ida.step(tstop).map_err(|e| {
                let mut err = ida_error(&e, self.ida.last_message());
                err.last_step = Some(self.ida.last_step());
                err
            })?;
            let t = self.ida.t();
            let h = self.ida.last_step();
            if stall.step(reason == StopReason::Tout, h, t) {
                let mut err = SimError::new(
                    SimErrorKind::Integration,
                    format!("the step size collapsed to {h:e}"),
                )
                .at(t);
                err.last_step = Some(h);
                return Err(err);
            }
            self.t = t;
            let (y, yp) = (self.ida.y().to_vec(), self.ida.yp().to_vec());
            let ev = self.ida.problem_mut();
            ev.load(t, &y, &yp);
            ev.run_main();
            ev.run(&m.assertions);
            if let Some(i) = m.assert_out.iter().position(|&r| ev.reg(r) == 0.0) {
                let a = &m.dae.assertions[i];
                return Err(SimError::new(
                    SimErrorKind::Assertion,
                    format!("assertion failed: {}", a.message),
                )
                .at(t));
            }
            let crossed: Vec<(usize, i32)> = match &reason {
                StopReason::Tout => {
                    ev.run_indicators();
                    self.ds.record_indicators(ev);
                    ev.relax_root_shifts();
                    continue;
                }
                StopReason::RootFound { roots } => roots
                    .iter()
                    .enumerate()
                    .filter(|(_, &r)| r != 0)
                    .map(|(i, &r)| (m.roots[i], r))
                    .collect(),
                StopReason::TstopReached => match &next_te {
                    Some((te, ks)) if (te - t).abs() <= 1e-12 * (1.0 + t.abs()) => {
                        ks.iter().map(|&k| (k, 0)).collect()
                    }
                    _ => continue,
                },
            };
            self.event(&crossed)?;
        }
        // Land exactly on the requested time (IDA stops at it; round-off of the sum of steps).
        self.t = self.t.max(t_end);
        Ok(match &self.ds.terminate {
            Some(msg) => StepEnd::Terminated(msg.clone()),
            None => StepEnd::Reached,
        })
    }

    /// Handles an event at the current time (`crossed` as for [`handle_event`]) and restarts IDA.
    fn event(&mut self, crossed: &[(usize, i32)]) -> Result<(), SimError> {
        let t = self.t;
        self.events += 1;
        if self.events as usize > self.max_events {
            return Err(SimError::new(
                SimErrorKind::TooManyEvents,
                format!("more than {} events", self.max_events),
            )
            .at(t));
        }
        if t - self.last_event_t < 1e-10 * (1.0 + t.abs()) {
            self.chatter += 1;
            if self.chatter >= CHATTER_LIMIT {
                return Err(SimError::new(
                    SimErrorKind::Chattering,
                    format!("{CHATTER_LIMIT} events without time advancing (chattering)"),
                )
                .at(t));
            }
        } else {
            self.chatter = 0;
        }
        self.last_event_t = t;
        let ev = self.ida.problem_mut();
        handle_event(ev, &mut self.ds, t, crossed)?;
        ev.run_indicators();
        ev.set_root_bands();
        let tol = self.ds.crossing_tolerances();
        ev.shift_crossed_roots(crossed, &tol);
        self.ds.record_indicators(ev);
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        self.ida.reinit(t, &y, &yp).map_err(|e| self.setup_err(e))
    }

    /// Sets parameters or inputs (by variable) at the current time, computes the dependent
    /// parameters again, and makes the rest of the point consistent with them (an event
    /// without crossings).
    pub fn set_values(&mut self, values: &[(VarId, f64)]) -> Result<(), SimError> {
        let m = self.m;
        let ev = self.ida.problem_mut();
        for &(v, x) in values {
            if m.dae.variables[v].role != VarRole::Parameter {
                return Err(SimError::new(
                    SimErrorKind::Parameter,
                    format!("`{}` is not a parameter or input", m.dae.variables[v].name),
                ));
            }
            ev.set_var(v, x);
        }
        // the parameters computed from them follow (those set here keep their value)
        for (v, p) in &m.param_bindings {
            if !values.iter().any(|&(w, _)| w == *v) {
                ev.run(p);
            }
        }
        ev.run(&m.event_times);
        self.event(&[])
    }

    /// Saves the complete run state.
    pub fn snapshot(&self) -> Snapshot {
        let ev = self.ida.problem();
        Snapshot {
            t: self.t,
            regs: ev.regs.clone(),
            ds: self.ds.clone(),
            root_offset: ev.root_offset.clone(),
            root_band: ev.root_band.clone(),
            events: self.events,
        }
    }

    /// Restores a state saved by [`Stepper::snapshot`] of a stepper of the same model.
    pub fn restore(&mut self, s: &Snapshot) -> Result<(), SimError> {
        self.t = s.t;
        self.ds = s.ds.clone();
        self.events = s.events;
        self.chatter = 0;
        let ev = self.ida.problem_mut();
        ev.regs.clone_from(&s.regs);
        ev.root_offset.clone_from(&s.root_offset);
        ev.root_band.clone_from(&s.root_band);
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        let t = self.t;
        self.ida.reinit(t, &y, &yp).map_err(|e| self.setup_err(e))
    }

    // Model exchange: the caller integrates the differential unknowns itself.

    /// Indices (into IDA's unknowns) of the continuous states of the ODE form: the
    /// differential unknowns.
    pub fn state_indices(&self) -> Vec<usize> {
        (0..self.m.n).filter(|&i| self.m.differential[i]).collect()
    }

    /// The variable of IDA's unknown `i`.
    pub fn unknown_var(&self, i: usize) -> VarId {
        self.m.dae.unknowns[i].var
    }

    /// The current value of IDA's unknown `i`.
    pub fn unknown(&self, i: usize) -> f64 {
        self.ida.problem().y()[i]
    }

    /// The current derivative of IDA's unknown `i` (valid after [`Stepper::derivatives`]).
    pub fn unknown_derivative(&self, i: usize) -> f64 {
        self.ida.problem().yp()[i]
    }

    /// Sets the time and the differential unknowns `(index, value)` of the ODE form; call
    /// [`Stepper::derivatives`] before reading anything that depends on them.
    pub fn set_states(&mut self, t: f64, states: &[(usize, f64)]) {
        self.t = t;
        let ev = self.ida.problem_mut();
        let mut y = ev.y().to_vec();
        for &(i, x) in states {
            y[i] = x;
        }
        let yp = ev.yp().to_vec();
        ev.load(t, &y, &yp);
    }

    /// Solves the residuals for the algebraic unknowns and every derivative at the loaded time
    /// and states (the ODE form of the index-1 DAE), then runs the main program.
    pub fn derivatives(&mut self) -> Result<(), SimError> {
        let t = self.t;
        let ev = self.ida.problem_mut();
        let cols = algebraic_columns(ev);
        let tol = ev.tolerances.clone();
        if let Err(fail) = newton(ev, &cols, false, &tol) {
            let mut e = SimError::new(
                SimErrorKind::Integration,
                format!("cannot solve for the derivatives: {}", fail.reason),
            )
            .at(t);
            e.equations = named(ev, &fail.worst);
            return Err(e);
        }
        ev.run_main();
        Ok(())
    }

    /// The event indicators (the root functions IDA would watch) at the current point.
    pub fn indicators(&mut self, g: &mut [f64]) {
        let t = self.t;
        let ev = self.ida.problem_mut();
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        ev.roots(t, &y, &yp, g);
    }

    /// Accepts the loaded point as a completed step of the caller's integrator (after
    /// [`Stepper::derivatives`]): records the indicator magnitudes and relaxes the root shifts,
    /// as an accepted IDA step does.
    pub fn accept_point(&mut self) {
        let ev = self.ida.problem_mut();
        ev.run_indicators();
        self.ds.record_indicators(ev);
        ev.relax_root_shifts();
    }

    /// The next time or sample event (model exchange: the one [`Stepper::event_update`]
    /// fires when the caller reaches it).
    pub fn next_time_event(&self) -> Option<f64> {
        self.announced.as_ref().map(|(t, _)| *t)
    }

    /// Handles an event of the ODE form at the current point: the indicators whose sign
    /// differs from `before` and the announced time event, if it is due, fire. Returns whether
    /// a continuous state was re-initialized.
    pub fn event_update(&mut self, before: &[f64]) -> Result<bool, SimError> {
        let m = self.m;
        let t = self.t;
        let mut g = vec![0.0; m.roots.len()];
        self.indicators(&mut g);
        let mut crossed: Vec<(usize, i32)> = Vec::new();
        for (i, (&b, &a)) in before.iter().zip(&g).enumerate() {
            if (b > 0.0) != (a > 0.0) {
                crossed.push((m.roots[i], if a > b { 1 } else { -1 }));
            }
        }
        let eps = 1e-12 * (1.0 + t.abs());
        if let Some((te, ks)) = &self.announced {
            if t >= te - eps {
                crossed.extend(ks.iter().map(|&k| (k, 0)));
            }
        }
        let x_before: Vec<f64> = self
            .state_indices()
            .iter()
            .map(|&i| self.unknown(i))
            .collect();
        self.event(&crossed)?;
        self.announced = m.next_time_event(self.ida.problem(), t);
        let changed = self
            .state_indices()
            .iter()
            .zip(&x_before)
            .any(|(&i, &x)| self.unknown(i) != x);
        Ok(changed)
    }
}
