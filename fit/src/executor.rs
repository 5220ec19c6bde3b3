//! Evaluating candidates: the seam between the optimizer and the simulations.
//!
//! Contract: the optimizer hands a whole generation at once to an [`Executor`]: a list of
//! candidates, each the values of the fitted parameters in fit-file order. The executor runs
//! every [`RunSpec`] of the [`Problem`] for every candidate and returns, per candidate, one
//! `Result<RunOutput, String>` per run, in order; it never fails as a whole (a simulation
//! that fails, or panics, is an `Err` for that run and a penalty for that candidate).
//! [`LocalExecutor`] does this on the current rayon pool through a [`Simulator`], which
//! simulates one run (the CLI's simulator shares one compilation of the model). Another
//! executor (a batch system, say) implements [`Executor`] alone: it needs
//! [`Problem::assignments`] for the parameter values of each run (for `hmcc simulate
//! --params`), [`RunSpec::columns`] and [`RunSpec::metrics`] for what to record, and returns
//! the same [`RunOutput`]s.

use crate::problem::{Problem, RunOutput, RunSpec};
use rayon::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};

/// Simulates one run with given parameter values. Called from several threads at once.
pub trait Simulator: Sync {
    /// Runs `run` with `parameters` (fitted values, then the run's `set`; a later entry wins)
    /// and returns the recorded columns and metrics in `run`'s order, or why it failed.
    fn simulate(&self, run: &RunSpec, parameters: &[(String, f64)]) -> Result<RunOutput, String>;
}

/// Evaluates a generation of candidates.
pub trait Executor {
    /// Per candidate, the output of each of `problem.runs`, in order.
    fn evaluate(
        &self,
        problem: &Problem,
        candidates: &[Vec<f64>],
    ) -> Vec<Vec<Result<RunOutput, String>>>;
}

/// Runs every candidate × run as one parallel job on the current rayon pool.
#[derive(Debug, Clone)]
pub struct LocalExecutor<S> {
    /// What runs one simulation.
    pub simulator: S,
}

impl<S: Simulator> Executor for LocalExecutor<S> {
    fn evaluate(
        &self,
        problem: &Problem,
        candidates: &[Vec<f64>],
    ) -> Vec<Vec<Result<RunOutput, String>>> {
        let runs = problem.runs.len();
        let jobs: Vec<(usize, usize)> = (0..candidates.len())
            .flat_map(|c| (0..runs).map(move |r| (c, r)))
            .collect();
        let mut outputs: Vec<Result<RunOutput, String>> = jobs
            .par_iter()
            .map(|&(c, r)| {
                let params = problem.assignments(&candidates[c], r);
                catch_unwind(AssertUnwindSafe(|| {
                    self.simulator.simulate(&problem.runs[r], &params)
                }))
                .unwrap_or_else(|_| Err("the simulation panicked".to_string()))
            })
            .collect();
        let mut out = Vec::with_capacity(candidates.len());
        for _ in 0..candidates.len() {
            out.push(outputs.drain(..runs).collect());
        }
        out
    }
}
