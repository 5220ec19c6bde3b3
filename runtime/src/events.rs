//! Modelica event semantics: held conditions, discrete equations, `when` clauses, `reinit`,
//! and the event iteration that makes them consistent with the continuous part.
//!
//! Contract: between events every condition is held (`Cond(k)` registers). At an event,
//! [`handle_event`] sets `pre := current`, then loops: re-solve the algebraic unknowns and all
//! `y'` with the differential `y` fixed; re-evaluate every relation (a condition whose indicator
//! crossed zero at this event takes the value on the far side of the crossing while its
//! indicator is still within round-off of zero, so it cannot flip back); run the discrete equations in order; fire each
//! `when` clause's first branch whose condition rose from its `pre` value; apply `reinit`s.
//! When nothing changed the event is done; otherwise the changed discrete values, conditions
//! and when-conditions become the new `pre` values and the loop repeats (at most
//! [`MAX_ITERATIONS`] times). Sampled conditions are true only during their event.

use hmcc_compiler::dae::VarRole;
use hmcc_compiler::expr::{Builtin, VarId};

use crate::error::{SimError, SimErrorKind};
use crate::init::named;
use crate::model::{CondKind, Evaluator, Statement};
use crate::newton::{newton, Col};

/// Iteration cap of one event.
pub const MAX_ITERATIONS: usize = 100;

/// Discrete bookkeeping kept across events.
#[derive(Debug, Clone, Default)]
pub struct DiscreteState {
    /// Held condition values at the last commit.
    pub pre_cond: Vec<f64>,
    /// Held condition values when the current event started.
    pub cond_at_event: Vec<f64>,
    /// When-branch conditions at the last commit.
    pub pre_when: Vec<bool>,
    /// Indicator magnitudes at the last accepted step (scale of "within round-off of zero").
    pub g_ref: Vec<f64>,
    /// Set by `terminate(...)`.
    pub terminate: Option<String>,
    discrete_vars: Vec<VarId>,
}

impl DiscreteState {
    /// Initial bookkeeping from the start values: conditions from their relations, when-conditions
    /// evaluated with `initial()` false (so only `initial()` itself can fire at the start).
    pub fn start(&mut self, ev: &mut Evaluator) {
        let m = ev.m;
        self.discrete_vars = (0..m.dae.variables.len())
            .filter(|&v| m.dae.variables[v].role == VarRole::Discrete)
            .collect();
        self.g_ref = vec![0.0; m.dae.conditions.len()];
        ev.set_initial(false);
        ev.run_main();
        ev.run_relations();
        for (k, &r) in m.rel_out.iter().enumerate() {
            let v = held(ev, k, ev.reg(r));
            ev.regs[m.cond_reg[k] as usize] = v;
        }
        self.pre_cond = m.cond_reg.iter().map(|&r| ev.reg(r)).collect();
        self.cond_at_event = self.pre_cond.clone();
        ev.run_main();
        ev.run(&m.when_conditions);
        self.pre_when = m.when_out.iter().map(|&r| ev.reg(r) != 0.0).collect();
    }

    /// Makes the current discrete values, conditions and when-conditions the `pre` values.
    pub fn commit_pre(&mut self, ev: &mut Evaluator) {
        let m = ev.m;
        for &v in &self.discrete_vars {
            ev.regs[m.pre_reg[v] as usize] = ev.regs[m.var_reg[v] as usize];
        }
        self.pre_cond = m.cond_reg.iter().map(|&r| ev.reg(r)).collect();
        self.pre_when = m.when_out.iter().map(|&r| ev.reg(r) != 0.0).collect();
    }

    /// The current when-conditions become their `pre` values (after [`end_samples`] at the
    /// end of the initialization: a `sample` due at the start time is over).
    pub fn commit_when(&mut self, ev: &Evaluator) {
        self.pre_when = ev.m.when_out.iter().map(|&r| ev.reg(r) != 0.0).collect();
    }

    /// `pre := current` for every variable (the left limits of the next event).
    pub fn commit_all(&mut self, ev: &mut Evaluator) {
        let m = ev.m;
        for v in 0..m.dae.variables.len() {
            ev.regs[m.pre_reg[v] as usize] = ev.regs[m.var_reg[v] as usize];
        }
        self.pre_cond = m.cond_reg.iter().map(|&r| ev.reg(r)).collect();
    }

    /// How close to zero indicator `k` counts as "on the switching point" (round-off level).
    pub fn crossing_tolerance(&self, k: usize) -> f64 {
        1e-8 * (1.0 + self.g_ref.get(k).copied().unwrap_or(0.0))
    }

    /// Crossing tolerances of every condition.
    pub fn crossing_tolerances(&self) -> Vec<f64> {
        (0..self.g_ref.len())
            .map(|k| self.crossing_tolerance(k))
            .collect()
    }

    /// Records the indicator magnitudes at an accepted step (after `main` and indicators ran).
    pub fn record_indicators(&mut self, ev: &Evaluator) {
        for (g, &r) in self.g_ref.iter_mut().zip(&ev.m.ind_out) {
            *g = ev.reg(r).abs();
        }
    }
}

/// The value of built-in `f` just past the jump its argument `x` is crossing in direction
/// `dir` of its indicator (`x` for `sign`, `sin(π·x)` for the others), so that round-off at
/// the event instant cannot leave the value on the old side; `None` if `x` is not at a jump.
fn far_side(f: Builtin, x: f64, dir: i32) -> Option<f64> {
    if f == Builtin::Sign {
        return Some(f64::from(dir.signum()));
    }
    let n = x.round();
    if (x - n).abs() > 1e-6 * (1.0 + n.abs()) {
        return None;
    }
    // sin(π·x) rises through an even n when x rises, through an odd n when x falls
    let parity = if n.rem_euclid(2.0) == 0.0 { 1.0 } else { -1.0 };
    let past = n + 0.5 * f64::from(dir) * parity;
    match f {
        Builtin::Floor | Builtin::Integer => Some(past.floor()),
        Builtin::Ceil => Some(past.ceil()),
        Builtin::Div => Some(past.trunc()),
        _ => None,
    }
}

/// The value condition `k` holds for relation value `x`: `x` itself for a value condition,
/// else its truth (1 or 0).
fn held(ev: &Evaluator, k: usize, x: f64) -> f64 {
    if ev.m.cond_value[k].is_some() {
        x
    } else {
        truth(x)
    }
}

fn truth(x: f64) -> f64 {
    if x != 0.0 && !x.is_nan() {
        1.0
    } else {
        0.0
    }
}

/// One pass of relations → discrete equations → `when` clauses. Returns the names of what
/// changed relative to the `pre` values (empty at a fixed point).
pub fn update_discrete(
    ev: &mut Evaluator,
    ds: &mut DiscreteState,
    crossed: &[(usize, i32)],
) -> Result<Vec<String>, SimError> {
    let m = ev.m;
    ev.run_main();
    ev.run_indicators();
    ev.run_relations();
    for k in 0..m.cond_reg.len() {
        let mut v = held(ev, k, ev.reg(m.rel_out[k]));
        if let Some(f) = m.cond_value[k] {
            if let Some(&(_, dir)) = crossed.iter().find(|c| c.0 == k && c.1 != 0) {
                ev.run(&m.cond_args);
                v = far_side(f, ev.reg(m.cond_arg_out[k]), dir).unwrap_or(v);
            }
        } else if let Some(&(_, dir)) = crossed.iter().find(|c| c.0 == k) {
            let g = ev.reg(m.ind_out[k]);
            let tol = ds.crossing_tolerance(k);
            if g == 0.0 || dir == 0 {
                // Exactly on the switching point (or a time event): the relation has flipped.
                if g.abs() <= tol && v == ds.cond_at_event[k] {
                    v = 1.0 - ds.cond_at_event[k];
                }
            } else if g * f64::from(dir) < 0.0 && g.abs() <= tol {
                // Not yet across numerically: take the value on the far side of the crossing.
                v = 1.0 - v;
            }
        }
        ev.regs[m.cond_reg[k] as usize] = v;
    }
    ev.run_main();
    ev.run(&m.discrete);
    // During initialization a `when` is active only through `initial()`: a condition that is
    // already true without it does not fire (its value becomes the `pre` value instead).
    let without_initial: Option<Vec<bool>> = if ev.is_initial() {
        ev.set_initial(false);
        ev.run(&m.when_conditions);
        let v = m.when_out.iter().map(|&r| ev.reg(r) != 0.0).collect();
        ev.set_initial(true);
        Some(v)
    } else {
        None
    };
    ev.run(&m.when_conditions);
    let mut changed = Vec::new();
    for branches in &m.whens {
        let Some(br) = branches.iter().find(|b| {
            ev.reg(m.when_out[b.cond]) != 0.0
                && !ds.pre_when[b.cond]
                && without_initial.as_ref().is_none_or(|w| !w[b.cond])
        }) else {
            continue;
        };
        for s in &br.statements {
            match s {
                Statement::Assign { var, program, out } => {
                    ev.run(program);
                    let x = ev.reg(*out);
                    ev.set_var(*var, x);
                }
                Statement::Reinit { var, program, out } => {
                    ev.run(program);
                    let x = ev.reg(*out);
                    ev.set_var(*var, x);
                    changed.push(format!("reinit({})", m.dae.variables[*var].name));
                }
                Statement::Terminate(msg) => ds.terminate = Some(msg.clone()),
                Statement::Assert {
                    program,
                    out,
                    message,
                    loc,
                } => {
                    ev.run(program);
                    if ev.reg(*out) == 0.0 {
                        let mut e = SimError::new(
                            SimErrorKind::Assertion,
                            format!("assertion failed: {message}"),
                        );
                        e.equations.push(crate::error::EquationResidual {
                            text: message.clone(),
                            loc: *loc,
                            value: 0.0,
                        });
                        return Err(e);
                    }
                }
            }
        }
    }
    for &v in &ds.discrete_vars {
        let (now, pre) = (
            ev.regs[m.var_reg[v] as usize],
            ev.regs[m.pre_reg[v] as usize],
        );
        if now != pre && !(now.is_nan() && pre.is_nan()) {
            changed.push(m.dae.variables[v].name.clone());
        }
    }
    for (k, c) in m.dae.conditions.iter().enumerate() {
        if ev.reg(m.cond_reg[k]) != ds.pre_cond[k] {
            changed.push(c.text.clone());
        }
    }
    for (b, &r) in m.when_out.iter().enumerate() {
        if (ev.reg(r) != 0.0) != ds.pre_when[b] {
            changed.push(format!("when condition #{b}"));
        }
    }
    Ok(changed)
}

/// The unknowns re-solved at events: algebraic `y` and every `y'`.
pub fn algebraic_columns(ev: &Evaluator) -> Vec<Col> {
    let m = ev.m;
    (0..m.n)
        .map(|i| {
            if m.differential[i] {
                Col::Yp(i)
            } else {
                Col::Y(i)
            }
        })
        .collect()
}

/// What an event did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EventOutcome {
    /// Whether anything changed (see [`handle_event`]).
    pub changed: bool,
    /// The states that `reinit` set to a new value.
    pub reinitialized: Vec<VarId>,
}

/// Handles an event at `t` (the point is loaded); `crossed` lists the conditions whose
/// indicator crossed zero, with the direction (+1 rising, -1 falling), or whose time instant
/// this is (direction 0). Returns whether the event changed anything: a discrete value, a
/// state (`reinit`), a condition that a continuous equation reads, or `terminate`. A relation
/// that flips without any of these (it only feeds discrete equations whose values stay) is
/// no event of the model, and the caller records none.
pub fn handle_event(
    ev: &mut Evaluator,
    ds: &mut DiscreteState,
    t: f64,
    crossed: &[(usize, i32)],
) -> Result<EventOutcome, SimError> {
    let m = ev.m;
    ev.set_event(true);
    ds.commit_all(ev);
    let discrete_before: Vec<f64> = ds.discrete_vars.iter().map(|&v| ev.var(v)).collect();
    let states_before: Vec<f64> = (0..m.n)
        .filter(|&i| m.differential[i])
        .map(|i| ev.regs[m.y0 + i])
        .collect();
    ds.cond_at_event = ds.pre_cond.clone();
    let cols = algebraic_columns(ev);
    let tol = ev.tolerances.clone();
    let mut last = Vec::new();
    let mut done = false;
    for _ in 0..MAX_ITERATIONS {
        if let Err(fail) = newton(ev, &cols, false, &tol) {
            ev.set_event(false);
            let mut e = SimError::new(
                SimErrorKind::EventIteration,
                format!("no consistent values after the event: {}", fail.reason),
            )
            .at(t);
            if let Some(&(row, x)) = fail.worst.first().filter(|w| !w.1.is_finite()) {
                if let Some((why, at)) = ev.explain_row(row) {
                    e.assertion = at;
                    e.message.push_str(&format!(
                        " ({} is {x}: {why})",
                        named(ev, &[(row, x)])[0].text
                    ));
                }
            }
            e.equations = named(ev, &fail.worst);
            return Err(e);
        }
        let changed = match update_discrete(ev, ds, crossed) {
            Ok(c) => c,
            Err(e) => {
                ev.set_event(false);
                return Err(e.at(t));
            }
        };
        if changed.is_empty() {
            done = true;
            break;
        }
        ds.commit_pre(ev);
        last = changed;
    }
    if !done {
        ev.set_event(false);
        last.dedup();
        return Err(SimError::new(
            SimErrorKind::EventIteration,
            format!("the event iteration did not converge in {MAX_ITERATIONS} iterations; still changing: {}", last.join(", ")),
        )
        .at(t));
    }
    ev.set_event(false);
    end_samples(ev);
    let reinitialized: Vec<VarId> = (0..m.n)
        .filter(|&i| m.differential[i])
        .zip(&states_before)
        .filter(|&(i, &x)| ev.regs[m.y0 + i] != x)
        .map(|(i, _)| m.dae.unknowns[i].var)
        .collect();
    let changed = ds.terminate.is_some()
        || !reinitialized.is_empty()
        || ds
            .discrete_vars
            .iter()
            .zip(&discrete_before)
            .any(|(&v, &x)| ev.var(v) != x && !(x.is_nan() && ev.var(v).is_nan()))
        || (0..m.cond_reg.len()).any(|k| {
            m.cond_continuous[k]
                && !matches!(m.cond_kind[k], CondKind::Sample(..))
                && ev.reg(m.cond_reg[k]) != ds.cond_at_event[k]
        });
    ds.commit_pre(ev);
    ds.commit_all(ev);
    ev.run_main();
    Ok(EventOutcome {
        changed,
        reinitialized,
    })
}

/// Consecutive events re-initializing the same states whose spacing shrinks (each at most
/// [`ZENO_RATIO`] of the one before) after which the run stops as a Zeno point.
pub const ZENO_EVENTS: usize = 8;

/// Largest ratio of successive event spacings that counts as shrinking.
pub const ZENO_RATIO: f64 = 0.95;

/// Event spacing, relative to `1 + |t|`, below which shrinking re-initializations stop the run.
pub const ZENO_SPACING: f64 = 1e-4;

/// Watches the events that re-initialize states for a Zeno point: events of the same
/// `reinit`s whose spacing shrinks geometrically to nothing (a bouncing ball that comes to
/// rest), beyond which the integration cannot follow the model and a ball falls through its
/// floor.
#[derive(Debug, Clone, Default)]
pub struct ZenoWatch {
    vars: Vec<VarId>,
    times: Vec<f64>,
}

impl ZenoWatch {
    /// Records an event; returns a description of the Zeno point once it is reached.
    pub fn record(
        &mut self,
        m: &crate::model::CompiledModel,
        t: f64,
        o: &EventOutcome,
    ) -> Option<String> {
        if o.reinitialized.is_empty() {
            return None;
        }
        if o.reinitialized != self.vars {
            self.vars = o.reinitialized.clone();
            self.times.clear();
        }
        self.times.push(t);
        let n = self.times.len();
        if n < ZENO_EVENTS + 1 {
            return None;
        }
        let dt: Vec<f64> = self.times[n - ZENO_EVENTS - 1..]
            .windows(2)
            .map(|w| w[1] - w[0])
            .collect();
        let shrinking = dt.windows(2).all(|w| w[1] <= ZENO_RATIO * w[0]);
        let last = dt[dt.len() - 1];
        if !shrinking || last > ZENO_SPACING * (1.0 + t.abs()) {
            return None;
        }
        let r = last / dt[dt.len() - 2];
        let t_zeno = t + last * r / (1.0 - r);
        let names: Vec<String> = self
            .vars
            .iter()
            .map(|&v| format!("`{}`", m.dae().variables[v].name))
            .collect();
        let shown: Vec<String> = self.times[n - 5..].iter().map(|x| format!("{x}")).collect();
        Some(format!(
            "Zeno point: the events that reinit {} come ever faster (at t = {}, spacing {last:.2e} s, shrinking by {r:.2}) and accumulate at t ≈ {t_zeno}; the model needs a rest state there (e.g. a `when` that holds the body once its speed is small)",
            names.join(", "),
            shown.join(", ")
        ))
    }
}

/// Ends the sampled conditions that were true during the event just handled (they are true
/// only during their event) and re-evaluates what reads them, so that the `pre` values
/// committed next hold them false and the next sample instant is a rising edge again.
pub fn end_samples(ev: &mut Evaluator) {
    let m = ev.m;
    let mut reset = false;
    for (k, kind) in m.cond_kind.iter().enumerate() {
        if matches!(kind, CondKind::Sample(..)) && ev.reg(m.cond_reg[k]) != 0.0 {
            ev.regs[m.cond_reg[k] as usize] = 0.0;
            reset = true;
        }
    }
    if reset {
        ev.run_main();
        ev.run(&m.when_conditions);
    }
}
