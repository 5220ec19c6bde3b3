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
use crate::events::{algebraic_columns, DiscreteState};
use crate::ida::Problem;
use crate::init::named;
use crate::integration::{setup_error, Integration};
use crate::model::CompiledModel;
use crate::newton::newton;
use crate::simulate::SimOptions;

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
    run: Integration<'m>,
    /// Model exchange: the next time event announced to the caller, with its conditions.
    announced: Option<(f64, Vec<usize>)>,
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
        let run = Integration::start(m, opts)?;
        let announced = m.next_time_event(run.ida.problem(), opts.start_time);
        Ok(Stepper { m, run, announced })
    }

    /// The current time.
    pub fn time(&self) -> f64 {
        self.run.t
    }

    /// The number of events so far (those that changed something).
    pub fn events(&self) -> u64 {
        self.run.events
    }

    /// The value of variable `v` at the current point.
    pub fn value(&self, v: VarId) -> f64 {
        self.run.ida.problem().var(v)
    }

    /// The message of a `terminate(...)` that fired, if any.
    pub fn terminated(&self) -> Option<&str> {
        self.run.ds.terminate.as_deref()
    }

    /// Integrates to `t_end`, handling every event on the way as `simulate` does.
    pub fn advance(&mut self, t_end: f64) -> Result<StepEnd, SimError> {
        let end_eps = 1e-12 * (1.0 + t_end.abs());
        while self.run.t < t_end - end_eps && self.run.ds.terminate.is_none() {
            let step = self.run.step(t_end)?;
            self.run.check_step(&step)?;
            if let Some(crossed) = self.run.crossings(&step) {
                self.run.event(&crossed)?;
            }
        }
        self.run.ida.problem_mut().run_main();
        // Land exactly on the requested time (IDA stops at it; round-off of the sum of steps).
        if self.run.ds.terminate.is_none() {
            self.run.t = self.run.t.max(t_end);
        }
        Ok(match &self.run.ds.terminate {
            Some(msg) => StepEnd::Terminated(msg.clone()),
            None => StepEnd::Reached,
        })
    }

    /// Sets parameters or inputs (by variable) at the current time, computes the dependent
    /// parameters again, and makes the rest of the point consistent with them (an event
    /// without crossings).
    pub fn set_values(&mut self, values: &[(VarId, f64)]) -> Result<(), SimError> {
        let m = self.m;
        let ev = self.run.ida.problem_mut();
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
        self.run.event(&[]).map(|_| ())
    }

    /// Saves the complete run state.
    pub fn snapshot(&self) -> Snapshot {
        let ev = self.run.ida.problem();
        Snapshot {
            t: self.run.t,
            regs: ev.regs.clone(),
            ds: self.run.ds.clone(),
            root_offset: ev.root_offset.clone(),
            root_band: ev.root_band.clone(),
            events: self.run.events,
        }
    }

    /// Restores a state saved by [`Stepper::snapshot`] of a stepper of the same model.
    pub fn restore(&mut self, s: &Snapshot) -> Result<(), SimError> {
        let run = &mut self.run;
        run.t = s.t;
        run.ds = s.ds.clone();
        run.events = s.events;
        run.reset_watches();
        let ev = run.ida.problem_mut();
        ev.regs.clone_from(&s.regs);
        ev.root_offset.clone_from(&s.root_offset);
        ev.root_band.clone_from(&s.root_band);
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        run.ida
            .reinit(s.t, &y, &yp)
            .map_err(|e| setup_error(e, s.t))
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
        self.run.ida.problem().y()[i]
    }

    /// The current derivative of IDA's unknown `i` (valid after [`Stepper::derivatives`]).
    pub fn unknown_derivative(&self, i: usize) -> f64 {
        self.run.ida.problem().yp()[i]
    }

    /// Sets the time and the differential unknowns `(index, value)` of the ODE form; call
    /// [`Stepper::derivatives`] before reading anything that depends on them.
    pub fn set_states(&mut self, t: f64, states: &[(usize, f64)]) {
        self.run.t = t;
        let ev = self.run.ida.problem_mut();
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
        let t = self.run.t;
        let ev = self.run.ida.problem_mut();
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
        let t = self.run.t;
        let ev = self.run.ida.problem_mut();
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        ev.roots(t, &y, &yp, g);
    }

    /// Accepts the loaded point as a completed step of the caller's integrator (after
    /// [`Stepper::derivatives`]): records the indicator magnitudes and relaxes the root shifts,
    /// as an accepted IDA step does.
    pub fn accept_point(&mut self) {
        let ev = self.run.ida.problem_mut();
        ev.run_indicators();
        self.run.ds.record_indicators(ev);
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
        let t = self.run.t;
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
        self.run.event(&crossed)?;
        self.announced = m.next_time_event(self.run.ida.problem(), t);
        let changed = self
            .state_indices()
            .iter()
            .zip(&x_before)
            .any(|(&i, &x)| self.unknown(i) != x);
        Ok(changed)
    }
}
