//! One FMU instance: the FMI 2.0 state machine on top of the runtime's [`Stepper`].
//!
//! Contract: an [`Instance`] owns its compiled model and the stepper that borrows it (the
//! stepper is dropped first). Values set before initialization are kept per value reference
//! and applied when the run starts (at `fmi2ExitInitializationMode`, or at the first read in
//! initialization mode). Inputs set later are collected and applied together as one event at
//! the current time, before the next step or read, and only if a value changed. A `tunable`
//! parameter is set the same way, in event mode (model exchange) or between steps
//! (co-simulation); the parameters computed from it are computed again. A `fixed` parameter
//! (one that an event time is computed from) is set before initialization only; a later
//! `fmi2Set*` on it, or on a tunable one in continuous-time mode, is refused with the reason. For model exchange the algebraic
//! unknowns and derivatives are re-solved (Newton on the residuals) whenever time, states or
//! inputs changed and something is read. Errors are returned as text; the C layer logs them.

use hmcc_compiler::expr::VarId;
use hmcc_runtime::model::CompiledModel;
use hmcc_runtime::simulate::SimOptions;
use hmcc_runtime::stepper::{Snapshot, StepEnd, Stepper};

use crate::data::{FmiCausality, FmiVariability, FmuModel, Source};

/// Which FMI interface the instance was created for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Model exchange.
    ModelExchange,
    /// Co-simulation.
    CoSimulation,
}

/// Where the instance is in the FMI state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// After instantiation or reset.
    Instantiated,
    /// Between enter and exit initialization mode.
    Initialization,
    /// Model exchange: event mode.
    Event,
    /// Model exchange: continuous-time mode.
    Continuous,
    /// Co-simulation: step mode.
    Step,
    /// After `fmi2Terminate`.
    Terminated,
    /// After an error: only reset, free and getters of the last values are allowed.
    Error,
}

/// How a co-simulation step ended.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// The step was completed.
    Done,
    /// The model called `terminate(message)` inside the step.
    Terminated(String),
}

/// A saved instance state (`fmi2GetFMUstate`).
pub struct SavedState {
    phase: Phase,
    snapshot: Option<Snapshot>,
    pending: Vec<Option<f64>>,
}

/// One instance.
pub struct Instance {
    /// The instance name given at instantiation.
    pub name: String,
    /// The interface.
    pub kind: Kind,
    /// Whether the master asked for debug logging.
    pub logging: bool,
    /// Current phase.
    pub phase: Phase,
    data: FmuModel,
    model: *mut CompiledModel,
    stepper: Option<Stepper<'static>>,
    pending: Vec<Option<f64>>,
    inputs: Vec<(VarId, f64)>,
    start_time: Option<f64>,
    tolerance: Option<f64>,
    ode_solved: bool,
    indicators_before: Vec<f64>,
    last_time: f64,
}

impl Drop for Instance {
    fn drop(&mut self) {
        // The stepper borrows the model: drop it first.
        self.stepper = None;
        // SAFETY: `model` came from `Box::into_raw` in `new` and nothing borrows it any more.
        drop(unsafe { Box::from_raw(self.model) });
    }
}

impl Instance {
    /// Compiles `data` for a new instance.
    pub fn new(
        name: String,
        kind: Kind,
        logging: bool,
        data: FmuModel,
    ) -> Result<Instance, String> {
        let model = CompiledModel::new(&data.dae).map_err(|e| e.to_string())?;
        let n = data.variables.len();
        Ok(Instance {
            name,
            kind,
            logging,
            phase: Phase::Instantiated,
            model: Box::into_raw(Box::new(model)),
            stepper: None,
            pending: vec![None; n],
            inputs: Vec::new(),
            start_time: None,
            tolerance: None,
            ode_solved: false,
            indicators_before: vec![0.0; data.event_indicators],
            last_time: data.dae.experiment.start_time.unwrap_or(0.0),
            data,
        })
    }

    fn model(&self) -> &'static CompiledModel {
        // SAFETY: the box lives until `drop`, which first drops every borrower (the stepper);
        // the `'static` borrow never leaves this instance.
        unsafe { &*self.model }
    }

    /// `fmi2SetupExperiment`.
    pub fn setup(&mut self, tolerance: Option<f64>, start: f64) {
        self.tolerance = tolerance;
        self.start_time = Some(start);
        self.last_time = start;
    }

    /// `fmi2Reset`: back to the instantiated state with the model's start values.
    pub fn reset(&mut self) {
        self.stepper = None;
        self.pending.iter_mut().for_each(|p| *p = None);
        self.inputs.clear();
        self.phase = Phase::Instantiated;
        self.ode_solved = false;
    }

    fn check_vr(&self, vr: u32) -> Result<usize, String> {
        let k = vr as usize;
        if k < self.data.variables.len() {
            Ok(k)
        } else {
            Err(format!("value reference {vr} does not exist"))
        }
    }

    /// Starts the run if it has not started (parameters and inputs set so far apply).
    fn ensure_started(&mut self) -> Result<(), String> {
        if self.stepper.is_some() {
            return Ok(());
        }
        let mut opts = SimOptions::from_experiment(&self.data.dae);
        if let Some(t0) = self.start_time {
            opts.start_time = t0;
        }
        if let Some(tol) = self.tolerance {
            opts.tolerance = tol;
        }
        for (k, p) in self.pending.iter().enumerate() {
            if let (Some(x), Source::Var(v)) = (p, self.data.variables[k].source) {
                opts.parameters
                    .push((self.data.dae.variables[v].name.clone(), *x));
            }
        }
        let stepper = Stepper::new(self.model(), &opts).map_err(|e| e.to_string())?;
        self.last_time = stepper.time();
        self.stepper = Some(stepper);
        self.ode_solved = true;
        Ok(())
    }

    /// Applies the inputs set since the last step, and re-solves the ODE form if needed.
    fn refresh(&mut self) -> Result<(), String> {
        let Some(s) = self.stepper.as_mut() else {
            return Ok(());
        };
        if !self.inputs.is_empty() {
            let changes: Vec<(VarId, f64)> = std::mem::take(&mut self.inputs)
                .into_iter()
                .filter(|&(v, x)| s.value(v) != x)
                .collect();
            if !changes.is_empty() {
                s.set_values(&changes).map_err(|e| e.to_string())?;
            }
        }
        if !self.ode_solved {
            s.derivatives().map_err(|e| e.to_string())?;
            self.ode_solved = true;
        }
        Ok(())
    }

    /// `fmi2EnterInitializationMode`.
    pub fn enter_initialization(&mut self) -> Result<(), String> {
        self.require(&[Phase::Instantiated], "fmi2EnterInitializationMode")?;
        self.phase = Phase::Initialization;
        Ok(())
    }

    /// `fmi2ExitInitializationMode`.
    pub fn exit_initialization(&mut self) -> Result<(), String> {
        self.require(&[Phase::Initialization], "fmi2ExitInitializationMode")?;
        self.ensure_started()?;
        self.refresh()?;
        self.phase = match self.kind {
            Kind::CoSimulation => Phase::Step,
            Kind::ModelExchange => {
                self.indicators_before = self.indicators()?;
                Phase::Event
            }
        };
        Ok(())
    }

    fn require(&self, phases: &[Phase], call: &str) -> Result<(), String> {
        if phases.contains(&self.phase) {
            Ok(())
        } else {
            Err(format!("{call} is not allowed in phase {:?}", self.phase))
        }
    }

    /// The value of reference `vr` now.
    pub fn get(&mut self, vr: u32) -> Result<f64, String> {
        let k = self.check_vr(vr)?;
        if self.phase == Phase::Initialization {
            self.ensure_started()?;
        }
        if self.phase != Phase::Error {
            self.refresh()?;
        }
        let var = &self.data.variables[k];
        let before = |v: VarId| {
            self.data
                .variables
                .iter()
                .position(|w| w.source == Source::Var(v))
                .and_then(|j| self.pending[j])
                .unwrap_or(self.data.dae.variables[v].start)
        };
        let value = |v: VarId| match &self.stepper {
            Some(s) => s.value(v),
            None => before(v),
        };
        Ok(match var.source {
            Source::Var(v) => value(v),
            Source::Affine { var, scale, offset } => scale * value(var) + offset,
            Source::Constant(c) => c,
            Source::Derivative(i) => self
                .stepper
                .as_ref()
                .map_or(0.0, |s| s.unknown_derivative(i)),
        })
    }

    /// Sets reference `vr` (a parameter before initialization, or an input).
    pub fn set(&mut self, vr: u32, x: f64) -> Result<(), String> {
        let k = self.check_vr(vr)?;
        let var = &self.data.variables[k];
        if !var.settable() {
            return Err(format!(
                "`{}` cannot be set: only parameters and inputs can",
                var.name
            ));
        }
        let Source::Var(v) = var.source else {
            return Err(format!("`{}` cannot be set", var.name));
        };
        match (var.causality, self.phase) {
            (_, Phase::Instantiated) | (_, Phase::Initialization) => {
                self.pending[k] = Some(x);
                // A run started by a read in initialization mode starts again with the value.
                self.stepper = None;
                Ok(())
            }
            (FmiCausality::Input, Phase::Step | Phase::Continuous | Phase::Event) => {
                self.inputs.push((v, x));
                self.ode_solved = self.kind == Kind::CoSimulation;
                Ok(())
            }
            (FmiCausality::Parameter, Phase::Step | Phase::Event)
                if var.variability == FmiVariability::Tunable =>
            {
                self.inputs.push((v, x));
                self.ode_solved = self.kind == Kind::CoSimulation;
                Ok(())
            }
            (FmiCausality::Parameter, Phase::Continuous)
                if var.variability == FmiVariability::Tunable =>
            {
                Err(format!(
                    "parameter `{}` is tunable at events only: call fmi2EnterEventMode first",
                    var.name
                ))
            }
            (FmiCausality::Parameter, _) => Err(format!(
                "parameter `{}` is fixed (an event time is computed from it when the run starts): set it before fmi2ExitInitializationMode",
                var.name
            )),
            _ => Err(format!(
                "`{}` cannot be set in phase {:?}",
                var.name, self.phase
            )),
        }
    }

    /// `fmi2DoStep` from `t` over `h`.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<StepOutcome, String> {
        self.require(&[Phase::Step], "fmi2DoStep")?;
        if h.is_nan() || h < 0.0 {
            return Err(format!("communication step size {h} is negative"));
        }
        self.refresh()?;
        let s = self.stepper.as_mut().expect("step mode has a run");
        let now = s.time();
        if (t - now).abs() > 1e-9 * (1.0 + now.abs()) {
            return Err(format!(
                "the step starts at {t} but the FMU is at {now} (restore a saved state to go back)"
            ));
        }
        match s.advance(t + h) {
            Ok(StepEnd::Reached) => {
                self.last_time = s.time();
                Ok(StepOutcome::Done)
            }
            Ok(StepEnd::Terminated(msg)) => {
                self.last_time = s.time();
                Ok(StepOutcome::Terminated(msg))
            }
            Err(e) => {
                self.phase = Phase::Error;
                Err(e.to_string())
            }
        }
    }

    /// The last time the run reached.
    pub fn last_time(&self) -> f64 {
        self.last_time
    }

    /// True if the model called `terminate(...)`.
    pub fn terminated_by_model(&self) -> bool {
        self.stepper
            .as_ref()
            .is_some_and(|s| s.terminated().is_some())
    }

    // Model exchange.

    fn running(&mut self) -> Result<&mut Stepper<'static>, String> {
        if self.phase == Phase::Initialization {
            self.ensure_started()?;
        }
        self.stepper
            .as_mut()
            .ok_or_else(|| "the model is not initialized".to_string())
    }

    /// `fmi2SetTime`.
    pub fn set_time(&mut self, t: f64) -> Result<(), String> {
        self.running()?.set_states(t, &[]);
        self.ode_solved = false;
        Ok(())
    }

    /// `fmi2SetContinuousStates`.
    pub fn set_states(&mut self, x: &[f64]) -> Result<(), String> {
        let s = self.running()?;
        let idx = s.state_indices();
        if x.len() != idx.len() {
            return Err(format!(
                "{} states given, the model has {}",
                x.len(),
                idx.len()
            ));
        }
        let t = s.time();
        let pairs: Vec<(usize, f64)> = idx.into_iter().zip(x.iter().copied()).collect();
        s.set_states(t, &pairs);
        self.ode_solved = false;
        Ok(())
    }

    /// `fmi2GetContinuousStates`.
    pub fn states(&mut self) -> Result<Vec<f64>, String> {
        let s = self.running()?;
        Ok(s.state_indices().iter().map(|&i| s.unknown(i)).collect())
    }

    /// `fmi2GetNominalsOfContinuousStates`.
    pub fn nominals(&mut self) -> Result<Vec<f64>, String> {
        let s = self.running()?;
        let vars: Vec<VarId> = s
            .state_indices()
            .iter()
            .map(|&i| s.unknown_var(i))
            .collect();
        let dae = &self.data.dae;
        Ok(vars
            .iter()
            .map(|&v| dae.variables[v].nominal.abs().max(1e-12))
            .collect())
    }

    /// `fmi2GetDerivatives`.
    pub fn derivatives(&mut self) -> Result<Vec<f64>, String> {
        self.running()?;
        self.refresh()?;
        let s = self.running()?;
        Ok(s.state_indices()
            .iter()
            .map(|&i| s.unknown_derivative(i))
            .collect())
    }

    /// `fmi2GetEventIndicators`.
    pub fn indicators(&mut self) -> Result<Vec<f64>, String> {
        self.running()?;
        self.refresh()?;
        let n = self.data.event_indicators;
        let s = self.running()?;
        let mut g = vec![0.0; n];
        s.indicators(&mut g);
        Ok(g)
    }

    /// `fmi2EnterEventMode`.
    pub fn enter_event_mode(&mut self) -> Result<(), String> {
        self.require(&[Phase::Continuous, Phase::Event], "fmi2EnterEventMode")?;
        self.phase = Phase::Event;
        Ok(())
    }

    /// `fmi2NewDiscreteStates`: returns (states changed, terminate, next time event).
    pub fn new_discrete_states(&mut self) -> Result<(bool, bool, Option<f64>), String> {
        self.require(&[Phase::Event], "fmi2NewDiscreteStates")?;
        self.refresh()?;
        let before = std::mem::take(&mut self.indicators_before);
        let s = self.running()?;
        let changed = s.event_update(&before).map_err(|e| e.to_string())?;
        let terminate = s.terminated().is_some();
        let next = s.next_time_event();
        self.indicators_before = self.indicators()?;
        Ok((changed, terminate, next))
    }

    /// `fmi2EnterContinuousTimeMode`.
    pub fn enter_continuous_mode(&mut self) -> Result<(), String> {
        self.require(&[Phase::Event], "fmi2EnterContinuousTimeMode")?;
        self.phase = Phase::Continuous;
        Ok(())
    }

    /// `fmi2CompletedIntegratorStep`: returns (enter event mode, terminate). An indicator
    /// whose sign differs from the last completed step or event asks for event mode, and the
    /// indicators before the crossing stay the reference of that event; otherwise the
    /// indicators now become the reference.
    pub fn completed_step(&mut self) -> Result<(bool, bool), String> {
        self.require(&[Phase::Continuous], "fmi2CompletedIntegratorStep")?;
        self.running()?;
        self.refresh()?;
        self.running()?.accept_point();
        let g = self.indicators()?;
        let crossed = g
            .iter()
            .zip(&self.indicators_before)
            .any(|(&a, &b)| (a > 0.0) != (b > 0.0));
        if !crossed {
            self.indicators_before = g;
        }
        let s = self.running()?;
        let (t, terminated) = (s.time(), s.terminated().is_some());
        self.last_time = t;
        Ok((crossed, terminated))
    }

    // States.

    /// `fmi2GetFMUstate`.
    pub fn save(&self) -> SavedState {
        SavedState {
            phase: self.phase,
            snapshot: self.stepper.as_ref().map(Stepper::snapshot),
            pending: self.pending.clone(),
        }
    }

    /// `fmi2SetFMUstate`.
    pub fn restore(&mut self, s: &SavedState) -> Result<(), String> {
        self.pending.clone_from(&s.pending);
        self.inputs.clear();
        match &s.snapshot {
            None => self.stepper = None,
            Some(snap) => {
                self.ensure_started()?;
                let st = self.stepper.as_mut().expect("started");
                st.restore(snap).map_err(|e| e.to_string())?;
                self.last_time = st.time();
            }
        }
        self.phase = s.phase;
        self.ode_solved = self.kind == Kind::CoSimulation;
        Ok(())
    }
}
