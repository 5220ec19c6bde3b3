//! The search: CMA-ES or Nelder–Mead over the normalized parameter space.
//!
//! Contract: [`optimize`] searches the unit cube [0, 1]ⁿ onto which each parameter's scale
//! maps its bounds ([`crate::spec::Scale`]), starting at the fit file's `start` values. A point
//! outside the cube is simulated at its projection onto the cube and costs
//! `f + (1 + f) · 100 · d²` (`d` its distance to the cube), so the search is pulled back inside
//! and every simulated value lies within the bounds. A candidate whose simulation fails costs
//! [`FAILURE_OBJECTIVE`] · (1 + |u − u_start|²): worse than any that worked, and less bad
//! nearer the start, which worked when the fit began. Candidates go to the [`Executor`] a
//! generation at a time (CMA-ES: the whole population; Nelder–Mead: the starting simplex, then
//! each trial point). The search stops when the next generation would exceed
//! `max_evaluations`, or when the method converges (`tolerance` on the spread of the objective).
//! The best candidate that did not fail is returned, with its [`Evaluation`].
//!
//! The methods come from crates: CMA-ES from `cmaes`, Nelder–Mead from `argmin`. `cmaes` has
//! no ask-and-tell interface (it calls the objective one point at a time), so a generation is
//! obtained by deterministic replay: a fresh `CMAES` with the same seed is fed the objective
//! values already known, which reproduces the same states bit for bit, and the points it
//! samples next are the generation asked for. Replaying costs only the algorithm's own
//! arithmetic (no simulations); the replayed points are checked against the recorded ones.

use crate::error::FitError;
use crate::executor::Executor;
use crate::problem::{Evaluation, Problem, FAILURE_OBJECTIVE};
use crate::spec::Method;
use argmin::core::{CostFunction, Executor as ArgminExecutor, State};
use argmin::solver::neldermead::NelderMead;
use cmaes::{CMAESOptions, DVector};
use std::cell::RefCell;

/// Coefficient of the squared distance outside the unit cube.
const BOUND_PENALTY: f64 = 100.0;

/// Reported after every generation.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress {
    /// Generations so far (Nelder–Mead: evaluations / (n + 1)).
    pub generation: usize,
    /// Objective evaluations so far.
    pub evaluations: usize,
    /// The budget.
    pub max_evaluations: usize,
    /// Best objective so far (of candidates that did not fail), if any.
    pub best: Option<f64>,
    /// Failed candidates so far.
    pub failed: usize,
}

/// What the search found.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOutcome {
    /// Best fitted values, in fit-file order.
    pub parameters: Vec<f64>,
    /// Their evaluation.
    pub evaluation: Evaluation,
    /// The starting values' evaluation.
    pub start: Evaluation,
    /// Objective evaluations (candidates).
    pub evaluations: usize,
    /// Simulations (candidates × runs).
    pub simulations: usize,
    /// Candidates whose simulation failed.
    pub failed: usize,
    /// The first failure message, if any candidate failed.
    pub first_failure: Option<String>,
    /// Generations.
    pub generations: usize,
    /// Why the search stopped.
    pub stop: String,
    /// Best objective after each generation: (evaluations, objective).
    pub history: Vec<(usize, f64)>,
}

/// Scores batches of normalized points through the executor and keeps the best.
struct Scorer<'a> {
    problem: &'a Problem,
    executor: &'a dyn Executor,
    start: Vec<f64>,
    evaluations: usize,
    failed: usize,
    first_failure: Option<String>,
    best: Option<(Vec<f64>, Evaluation)>,
    history: Vec<(usize, f64)>,
}

impl Scorer<'_> {
    /// The parameter values at normalized point `u` (projected onto the cube).
    fn values(&self, u: &[f64]) -> Vec<f64> {
        self.problem
            .spec
            .parameters
            .iter()
            .zip(u)
            .map(|(p, &x)| p.from_unit(x))
            .collect()
    }

    /// Penalized objective values of `points`.
    fn batch(&mut self, points: &[Vec<f64>]) -> Vec<f64> {
        self.score(points).into_iter().map(|(v, _)| v).collect()
    }

    /// Penalized objective values and evaluations of `points`.
    fn score(&mut self, points: &[Vec<f64>]) -> Vec<(f64, Evaluation)> {
        let xs: Vec<Vec<f64>> = points.iter().map(|u| self.values(u)).collect();
        let outputs = self.executor.evaluate(self.problem, &xs);
        let mut values = Vec::with_capacity(points.len());
        for ((u, x), out) in points.iter().zip(xs).zip(outputs) {
            let e = self.problem.evaluate(&out);
            self.evaluations += 1;
            let outside: f64 = u
                .iter()
                .map(|&v| (v - v.clamp(0.0, 1.0)).powi(2))
                .sum::<f64>();
            let value = match &e.failure {
                Some(f) => {
                    self.failed += 1;
                    if self.first_failure.is_none() {
                        self.first_failure = Some(f.clone());
                    }
                    let d: f64 = u
                        .iter()
                        .zip(&self.start)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    FAILURE_OBJECTIVE * (1.0 + d)
                }
                None => e.objective + (1.0 + e.objective) * BOUND_PENALTY * outside,
            };
            let better = e.failure.is_none()
                && self
                    .best
                    .as_ref()
                    .is_none_or(|(_, b)| e.objective < b.objective);
            if better {
                self.best = Some((x, e.clone()));
            }
            values.push((value, e));
        }
        if let Some((_, b)) = &self.best {
            self.history.push((self.evaluations, b.objective));
        }
        values
    }

    fn progress(&self, generation: usize) -> Progress {
        Progress {
            generation,
            evaluations: self.evaluations,
            max_evaluations: self.problem.spec.optimizer.max_evaluations,
            best: self.best.as_ref().map(|(_, e)| e.objective),
            failed: self.failed,
        }
    }
}

/// Searches for the parameter values that minimize the objective of `problem`.
pub fn optimize(
    problem: &Problem,
    executor: &dyn Executor,
    progress: &mut dyn FnMut(&Progress),
) -> Result<FitOutcome, FitError> {
    let start: Vec<f64> = problem
        .spec
        .parameters
        .iter()
        .map(|p| p.to_unit(p.start))
        .collect();
    let mut scorer = Scorer {
        problem,
        executor,
        start: start.clone(),
        evaluations: 0,
        failed: 0,
        first_failure: None,
        best: None,
        history: vec![],
    };
    // the starting point first: its evaluation is reported, and a failure there is fatal
    let Some((_, start_evaluation)) = scorer.score(std::slice::from_ref(&start)).pop() else {
        return Err(FitError::new(
            "the executor returned no result for the start",
        ));
    };
    progress(&scorer.progress(0));
    if let Some(f) = &start_evaluation.failure {
        return Err(FitError::new(format!(
            "the model fails at the starting values; fix them (or the model) before fitting:\n{f}"
        )));
    }
    let (generations, stop) = match problem.spec.optimizer.method {
        Method::Cmaes => cmaes_search(&mut scorer, &start, progress)?,
        Method::NelderMead => {
            nelder_mead_search(&mut scorer, &start, start_evaluation.objective, progress)?
        }
    };
    let Some((parameters, evaluation)) = scorer.best.take() else {
        return Err(FitError::new("every candidate failed"));
    };
    let simulations = scorer.evaluations * problem.runs.len();
    Ok(FitOutcome {
        parameters,
        evaluation,
        start: start_evaluation,
        evaluations: scorer.evaluations,
        simulations,
        failed: scorer.failed,
        first_failure: scorer.first_failure.take(),
        generations,
        stop,
        history: std::mem::take(&mut scorer.history),
    })
}

/// Default CMA-ES population for `n` parameters: 4 + ⌊3 ln n⌋.
pub fn default_population(n: usize) -> usize {
    4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
}

/// The next generation of a CMA-ES run that has seen `values` at `points` so far (whole
/// generations), or why it has terminated.
fn cmaes_ask(
    options: &CMAESOptions,
    generations: usize,
    points: &[Vec<f64>],
    values: &[f64],
) -> Result<Result<Vec<Vec<f64>>, String>, FitError> {
    let mut cursor = 0usize;
    let mut asked: Vec<Vec<f64>> = Vec::new();
    let mut diverged = false;
    let mut objective = |x: &DVector<f64>| -> f64 {
        if let Some(&v) = values.get(cursor) {
            if points[cursor].as_slice() != x.as_slice() {
                diverged = true;
            }
            cursor += 1;
            v
        } else {
            asked.push(x.as_slice().to_vec());
            0.0
        }
    };
    let mut terminated = None;
    {
        let mut state = options
            .clone()
            .build(&mut objective)
            .map_err(|e| FitError::new(format!("CMA-ES rejected its options: {e:?}")))?;
        for _ in 0..generations {
            if let Some(t) = state.next() {
                terminated = Some(format!("CMA-ES converged ({:?})", t.reasons));
                break;
            }
        }
        if terminated.is_none() {
            // the values returned for this generation are placeholders: the state is dropped
            let _ = state.next();
        }
    }
    if diverged {
        return Err(FitError::new(
            "internal error: replaying CMA-ES did not reproduce its earlier points",
        ));
    }
    Ok(match terminated {
        Some(reason) => Err(reason),
        None => Ok(asked),
    })
}

fn cmaes_search(
    scorer: &mut Scorer<'_>,
    start: &[f64],
    progress: &mut dyn FnMut(&Progress),
) -> Result<(usize, String), FitError> {
    let o = &scorer.problem.spec.optimizer;
    let lambda = o
        .population
        .unwrap_or_else(|| default_population(start.len()));
    let options = CMAESOptions::new(start.to_vec(), o.step)
        .population_size(lambda)
        .seed(o.seed)
        .tol_fun(o.tolerance)
        .parallel_update(false);
    let max = o.max_evaluations;
    let mut points: Vec<Vec<f64>> = Vec::new();
    let mut values: Vec<f64> = Vec::new();
    let mut generation = 0;
    loop {
        if scorer.evaluations + lambda > max {
            return Ok((
                generation,
                format!("max_evaluations ({max}) reached: a further generation of {lambda} would exceed it"),
            ));
        }
        let asked = match cmaes_ask(&options, generation, &points, &values)? {
            Ok(asked) => asked,
            Err(reason) => return Ok((generation, reason)),
        };
        let v = scorer.batch(&asked);
        points.extend(asked);
        values.extend(v);
        generation += 1;
        progress(&scorer.progress(generation));
    }
}

/// Marks the error argmin returns when the evaluation budget is spent.
const BUDGET_SPENT: &str = "max_evaluations reached";

/// The objective as argmin sees it: cached values for the starting simplex (evaluated as one
/// batch beforehand), one-point batches afterwards.
struct SimplexCost<'s, 'a, 'p> {
    scorer: RefCell<&'s mut Scorer<'a>>,
    cache: Vec<(Vec<f64>, f64)>,
    progress: RefCell<&'p mut dyn FnMut(&Progress)>,
}

impl CostFunction for SimplexCost<'_, '_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        if let Some((_, v)) = self.cache.iter().find(|(p, _)| p == u) {
            return Ok(*v);
        }
        let mut scorer = self.scorer.borrow_mut();
        if scorer.evaluations >= scorer.problem.spec.optimizer.max_evaluations {
            return Err(argmin::core::Error::msg(BUDGET_SPENT));
        }
        let v = scorer.batch(std::slice::from_ref(u))[0];
        let n = scorer.problem.dimension() + 1;
        let p = scorer.progress(scorer.evaluations / n);
        (self.progress.borrow_mut())(&p);
        Ok(v)
    }
}

fn nelder_mead_search(
    scorer: &mut Scorer<'_>,
    start: &[f64],
    start_value: f64,
    progress: &mut dyn FnMut(&Progress),
) -> Result<(usize, String), FitError> {
    let o = scorer.problem.spec.optimizer.clone();
    // the simplex: the start and one step along each axis, inward from a bound
    let mut simplex = vec![start.to_vec()];
    for i in 0..start.len() {
        let mut p = start.to_vec();
        p[i] += if start[i] + o.step <= 1.0 {
            o.step
        } else {
            -o.step
        };
        simplex.push(p);
    }
    let mut cache: Vec<(Vec<f64>, f64)> = vec![];
    let first = scorer.batch(&simplex[1..]);
    // the start's penalized value is its objective: it is inside the cube and worked
    cache.push((simplex[0].clone(), start_value));
    cache.extend(simplex[1..].iter().cloned().zip(first));
    let n = start.len() + 1;
    progress(&scorer.progress(scorer.evaluations / n));
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(o.tolerance)
        .map_err(|e| FitError::new(format!("Nelder–Mead rejected its options: {e}")))?;
    let cost = SimplexCost {
        scorer: RefCell::new(&mut *scorer),
        cache,
        progress: RefCell::new(&mut *progress),
    };
    let result = ArgminExecutor::new(cost, solver)
        .configure(|s| s.max_iters(o.max_evaluations as u64))
        .run();
    let stop = match result {
        Ok(r) => format!(
            "Nelder–Mead stopped: {}",
            r.state().get_termination_status()
        ),
        Err(e) if e.to_string() == BUDGET_SPENT => {
            format!("max_evaluations ({}) reached", o.max_evaluations)
        }
        Err(e) => return Err(FitError::new(format!("Nelder–Mead failed: {e}"))),
    };
    Ok((scorer.evaluations / n, stop))
}
