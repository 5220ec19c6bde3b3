//! One run of IDA with its events: the loop that [`crate::simulate`] and [`crate::stepper`]
//! share.
//!
//! Contract: [`Integration::start`] applies the parameters, initializes and sets up IDA.
//! Each turn of a caller's loop is [`Integration::step`] (one IDA step towards a time,
//! stopping at the next time event; a failure or a stalled step size is a [`SimError`] naming
//! the worst equations), then, after the caller has read what it needs from IDA's
//! interpolant, [`Integration::check_step`] (the point at the step's end loaded, the
//! assertions and the root indicators evaluated, a failed assertion bisected to its instant),
//! [`Integration::crossings`] (what fired, if anything) and, if something did,
//! [`Integration::event`]: the event count and its limit, chattering, Zeno points, the event
//! iteration of [`handle_event`], the root functions re-armed and IDA restarted. A change of
//! parameters between steps is an event without crossings.

use crate::error::{EquationResidual, SimError, SimErrorKind};
use crate::eval::Program;
use crate::events::{handle_event, DiscreteState, EventOutcome, ZenoWatch};
use crate::ida::{Ida, IdaConfig, IdaError, IdaStats, LinearSolverKind, StopReason};
use crate::init::initialize;
use crate::model::{CompiledModel, Evaluator};
use crate::simulate::{SimOptions, StallWatch, CHATTER_LIMIT, SPARSE_FROM};

/// One IDA step as [`Integration::step`] took it.
#[derive(Debug, Clone)]
pub(crate) struct Step {
    /// Time at the start of the step.
    pub t_prev: f64,
    /// Time at its end.
    pub t: f64,
    /// Why IDA returned.
    pub reason: StopReason,
    /// The time event the step was stopped at (or short of), with its conditions.
    pub next_te: Option<(f64, Vec<usize>)>,
}

/// A run of IDA on one model with its discrete state and the watches over its events.
pub(crate) struct Integration<'m> {
    pub m: &'m CompiledModel,
    pub ida: Ida<Evaluator<'m>>,
    pub ds: DiscreteState,
    /// The current time.
    pub t: f64,
    /// Events that changed something.
    pub events: u64,
    /// The registers just before the last event (the left limits), for its rows.
    pub before_event: Vec<f64>,
    max_events: usize,
    chatter: usize,
    last_event_t: f64,
    zeno: ZenoWatch,
    stall: StallWatch,
    /// What must run after every step: what the assertions, bounds and indicators read.
    step_program: Program,
    /// IDA's counters before its last restart (a restart resets them).
    banked: IdaStats,
}

/// The sum of IDA's counters over two stretches of a run.
fn add(a: IdaStats, b: IdaStats) -> IdaStats {
    IdaStats {
        steps: a.steps + b.steps,
        residual_evals: a.residual_evals + b.residual_evals,
        jacobian_evals: a.jacobian_evals + b.jacobian_evals,
        corrector_failures: a.corrector_failures + b.corrector_failures,
        error_test_failures: a.error_test_failures + b.error_test_failures,
    }
}

/// IDA's settings for `m` at relative tolerance `rtol`.
fn ida_config(m: &CompiledModel, ev: &Evaluator, rtol: f64) -> IdaConfig {
    IdaConfig {
        rtol,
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
        // Algebraic unknowns (accelerations, torques, constraint angles) follow from the
        // states; testing their local error only makes IDA chase round-off in poorly
        // scaled constraints.
        suppress_algebraic: true,
    }
}

/// A [`SimError`] for an IDA call that could not be made (setup, stop time, interpolation).
pub(crate) fn setup_error(e: IdaError, t: f64) -> SimError {
    SimError::new(SimErrorKind::Integration, format!("IDA: {e}")).at(t)
}

/// An IDA failure as a [`SimError`]: a non-finite residual is a domain error naming its
/// equation, anything else an integration failure with IDA's own message.
fn err_from_ida(ev: &Evaluator, e: &IdaError, message: &str, last_step: f64) -> SimError {
    let t = e.time().unwrap_or(f64::NAN);
    let (kind, msg) = match ev.bad_residual {
        Some((i, tb))
            if matches!(
                e,
                IdaError::ResidualFailure { .. }
                    | IdaError::ConvFailure { .. }
                    | IdaError::ErrFailure { .. }
            ) =>
        {
            (
                SimErrorKind::DomainError,
                format!(
                    "the residual of `{}` is not finite (first at time {tb}): {e}",
                    ev.m.residual_info[i].text
                ),
            )
        }
        _ => (
            SimErrorKind::Integration,
            format!(
                "integration failed: {e}{}",
                if message.is_empty() {
                    String::new()
                } else {
                    format!(" — {message}")
                }
            ),
        ),
    };
    let mut err = SimError::new(kind, msg).at(t);
    err.last_step = Some(last_step);
    err
}

/// The equations with the largest residuals at the loaded point (non-finite first).
fn worst_equations(ev: &mut Evaluator, k: usize) -> Vec<EquationResidual> {
    ev.run_main();
    let mut v: Vec<(usize, f64)> = (0..ev.m.n).map(|i| (i, ev.residual_value(i))).collect();
    let key = |x: f64| {
        if x.is_finite() {
            x.abs()
        } else {
            f64::INFINITY
        }
    };
    v.sort_by(|a, b| key(b.1).total_cmp(&key(a.1)));
    v.truncate(k);
    v.into_iter()
        .map(|(i, value)| {
            let info = &ev.m.residual_info[i];
            EquationResidual {
                text: info.text.clone(),
                loc: info.loc,
                value,
            }
        })
        .collect()
}

/// Adds the worst equations at the loaded point to `err` and, for a non-finite residual, the
/// operation that made it, its equation first.
fn explain(ev: &mut Evaluator, err: &mut SimError) {
    err.equations = worst_equations(ev, 3);
    let Some((i, _)) = ev.bad_residual else {
        return;
    };
    if err.kind != SimErrorKind::DomainError {
        return;
    }
    if let Some((why, at)) = ev.explain_row(i) {
        err.message.push_str(&format!(": {why}"));
        err.assertion = at;
    }
    let info = &ev.m.residual_info[i];
    err.equations.retain(|q| q.text != info.text);
    err.equations.insert(
        0,
        EquationResidual {
            text: info.text.clone(),
            loc: info.loc,
            value: f64::NAN,
        },
    );
}

impl<'m> Integration<'m> {
    /// Applies `opts.parameters`, initializes at `opts.start_time` and sets up IDA with
    /// `opts.tolerance`; the initialized point is loaded with the main program run.
    pub fn start(m: &'m CompiledModel, opts: &SimOptions) -> Result<Integration<'m>, SimError> {
        let t0 = opts.start_time;
        let mut ev = m.evaluator();
        ev.tolerances = m.tolerances(opts.tolerance);
        m.apply_parameters(&mut ev, opts)?;
        let mut ds = DiscreteState::default();
        initialize(&mut ev, &mut ds, t0)?;
        ev.run_main();
        let (y0, yp0) = (ev.y().to_vec(), ev.yp().to_vec());
        let cfg = ida_config(m, &ev, opts.tolerance);
        let ida = Ida::new(ev, t0, &y0, &yp0, &cfg).map_err(|e| {
            SimError::new(SimErrorKind::Integration, format!("cannot set up IDA: {e}")).at(t0)
        })?;
        let mut run = Integration {
            m,
            ida,
            ds,
            t: t0,
            events: 0,
            before_event: Vec::new(),
            max_events: opts.max_events,
            chatter: 0,
            last_event_t: f64::NEG_INFINITY,
            zeno: ZenoWatch::default(),
            stall: StallWatch::default(),
            step_program: m.step_program(),
            banked: IdaStats::default(),
        };
        run.arm_roots();
        Ok(run)
    }

    /// IDA's counters so far, over every restart.
    pub fn ida_stats(&self) -> IdaStats {
        add(self.banked, self.ida.stats())
    }

    /// Evaluates the indicators at the loaded point and sets the root bands around them.
    pub fn arm_roots(&mut self) {
        let ev = self.ida.problem_mut();
        ev.run_main();
        ev.run_indicators();
        ev.set_root_bands();
        self.ds.record_indicators(ev);
    }

    /// Forgets the history of the event watches (after a restored snapshot).
    pub fn reset_watches(&mut self) {
        self.chatter = 0;
        self.last_event_t = f64::NEG_INFINITY;
        self.zeno = ZenoWatch::default();
        self.stall = StallWatch::default();
    }

    /// Takes one IDA step towards `t_end`, stopping at the next time event before it. A
    /// failure, or a step size that collapsed, is an error naming the worst equations.
    pub fn step(&mut self, t_end: f64) -> Result<Step, SimError> {
        let t_prev = self.t;
        let next_te = self.m.next_time_event(self.ida.problem(), t_prev);
        let tstop = match &next_te {
            Some((te, _)) if *te < t_end => *te,
            _ => t_end,
        };
        self.ida
            .set_stop_time(tstop)
            .map_err(|e| setup_error(e, t_prev))?;
        let reason = match self.ida.step(tstop) {
            Ok(r) => r,
            Err(e) => {
                let h = self.ida.last_step();
                let msg = self.ida.last_message().to_string();
                let mut err = err_from_ida(self.ida.problem(), &e, &msg, h);
                let (ty, typ) = (self.ida.y().to_vec(), self.ida.yp().to_vec());
                let ev = self.ida.problem_mut();
                let te = err.time.filter(|x| x.is_finite()).unwrap_or(t_prev);
                ev.load(te, &ty, &typ);
                explain(ev, &mut err);
                return Err(err);
            }
        };
        let t = self.ida.t();
        let h = self.ida.last_step();
        if self.stall.step(reason == StopReason::Tout, h, t) {
            let ev = self.ida.problem_mut();
            let (kind, message) = match ev.bad_residual {
                Some((i, _)) => (
                    SimErrorKind::DomainError,
                    format!(
                        "the residual of `{}` is not finite and the step size collapsed",
                        self.m.residual_info[i].text
                    ),
                ),
                None => (
                    SimErrorKind::Integration,
                    format!(
                        "the step size collapsed to {h:e} (singularity or finite-time blow-up?)"
                    ),
                ),
            };
            let mut err = SimError::new(kind, message).at(t);
            err.last_step = Some(h);
            explain(ev, &mut err);
            return Err(err);
        }
        if self.stall.stalled == 0 {
            let ev = self.ida.problem_mut();
            ev.bad_residual = None;
            ev.bad_point = None;
        }
        self.t = t;
        Ok(Step {
            t_prev,
            t,
            reason,
            next_te,
        })
    }

    /// Loads the point at the end of `step` and runs what the assertions, bounds and root
    /// indicators read; a failed assertion is E0408 at the instant it starts to fail (bisected
    /// on IDA's interpolant over the step).
    pub fn check_step(&mut self, step: &Step) -> Result<(), SimError> {
        let m = self.m;
        let t = step.t;
        let (y, yp) = (self.ida.y().to_vec(), self.ida.yp().to_vec());
        let ev = self.ida.problem_mut();
        ev.load(t, &y, &yp);
        ev.run(&self.step_program);
        ev.run(&m.assertions);
        let Some(i) = m.assert_out.iter().position(|&r| ev.reg(r) == 0.0) else {
            return Ok(());
        };
        let (mut buf_y, mut buf_yp) = (y, yp);
        let (mut lo, mut hi) = (step.t_prev, t);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            let at = |e| setup_error(e, mid);
            self.ida.dky(mid, 0, &mut buf_y).map_err(at)?;
            self.ida.dky(mid, 1, &mut buf_yp).map_err(at)?;
            let ev = self.ida.problem_mut();
            ev.load(mid, &buf_y, &buf_yp);
            ev.run_main();
            ev.run(&m.assertions);
            if ev.reg(m.assert_out[i]) == 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let a = &m.dae.assertions[i];
        let mut e = SimError::new(
            SimErrorKind::Assertion,
            format!("assertion failed: {}", a.message),
        )
        .at(hi);
        e.last_step = Some(self.ida.last_step());
        e.equations.push(EquationResidual {
            text: a.message.clone(),
            loc: a.loc,
            value: 0.0,
        });
        Err(e)
    }

    /// The conditions that fire at the end of `step` (after [`Integration::check_step`]):
    /// the roots IDA found with their directions, or the time event reached (direction 0);
    /// `None` for a plain step, whose indicators are then recorded as the scale of round-off.
    pub fn crossings(&mut self, step: &Step) -> Option<Vec<(usize, i32)>> {
        let m = self.m;
        match &step.reason {
            StopReason::Tout => {
                let ev = self.ida.problem_mut();
                ev.run_indicators();
                self.ds.record_indicators(ev);
                ev.relax_root_shifts();
                None
            }
            StopReason::RootFound { roots } => Some(
                roots
                    .iter()
                    .enumerate()
                    .filter(|(_, &r)| r != 0)
                    .map(|(i, &r)| (m.roots[i], r))
                    .collect(),
            ),
            StopReason::TstopReached => match &step.next_te {
                Some((te, ks)) if (te - step.t).abs() <= 1e-12 * (1.0 + step.t.abs()) => {
                    Some(ks.iter().map(|&k| (k, 0)).collect())
                }
                _ => None,
            },
        }
    }

    /// Handles an event at the current time: `crossed` as for [`handle_event`] (empty for a
    /// change of parameters). Counts it if it changed something (more than `max_events` is
    /// E0409), stops a storm of events without time advancing or a Zeno point (E0407), keeps
    /// the left limits in [`Integration::before_event`], re-arms the root functions and
    /// restarts IDA from the consistent point.
    pub fn event(&mut self, crossed: &[(usize, i32)]) -> Result<EventOutcome, SimError> {
        let m = self.m;
        let t = self.t;
        let h = self.ida.last_step();
        if self.events as usize >= self.max_events {
            return Err(SimError::new(
                SimErrorKind::TooManyEvents,
                format!("more than {} events", self.max_events),
            )
            .at(t));
        }
        if t - self.last_event_t < 1e-10 * (1.0 + t.abs()) {
            self.chatter += 1;
            if self.chatter >= CHATTER_LIMIT {
                let names: Vec<&str> = crossed
                    .iter()
                    .map(|&(k, _)| m.dae.conditions[k].text.as_str())
                    .collect();
                let mut e = SimError::new(
                    SimErrorKind::Chattering,
                    format!(
                        "{CHATTER_LIMIT} events without time advancing (chattering) on: {}",
                        names.join(", ")
                    ),
                )
                .at(t);
                e.last_step = Some(h);
                return Err(e);
            }
        } else {
            self.chatter = 0;
        }
        self.last_event_t = t;
        let ev = self.ida.problem_mut();
        ev.run_main();
        self.before_event.clone_from(&ev.regs);
        let outcome = handle_event(ev, &mut self.ds, t, crossed)?;
        if let Some(why) = self.zeno.record(m, t, &outcome) {
            let mut e = SimError::new(SimErrorKind::Chattering, why).at(t);
            e.last_step = Some(h);
            return Err(e);
        }
        if outcome.changed {
            self.events += 1;
        }
        ev.run_indicators();
        ev.set_root_bands();
        let tol = self.ds.crossing_tolerances();
        ev.shift_crossed_roots(crossed, &tol);
        self.ds.record_indicators(ev);
        let (y, yp) = (ev.y().to_vec(), ev.yp().to_vec());
        self.banked = add(self.banked, self.ida.stats());
        self.ida.reinit(t, &y, &yp).map_err(|e| setup_error(e, t))?;
        Ok(outcome)
    }
}
