//! The search on closed-form "simulations" (no hmcc): y(t) = a·e^(−b t) sampled on a grid.
//! Known answers: the data are generated with a = 3, b = 1.5; the fits start 3× off.

use hmcc_fit::{
    optimize, sensitivity, Executor, FitReport, FitSpec, LocalExecutor, Problem, Reference,
    RunOutput, RunSpec, Simulator,
};
use std::path::Path;
use std::sync::Mutex;

/// y = a·e^(−b t) on t = 0, 0.02, …, 2; fails (like a solver) when b exceeds `fail_above`.
struct Decay {
    fail_above: f64,
}

fn value(params: &[(String, f64)], name: &str) -> f64 {
    params
        .iter()
        .rev()
        .find(|(n, _)| n == name)
        .map(|p| p.1)
        .unwrap_or_else(|| panic!("no {name}"))
}

impl Simulator for Decay {
    fn simulate(&self, run: &RunSpec, params: &[(String, f64)]) -> Result<RunOutput, String> {
        let (a, b) = (value(params, "a"), value(params, "b"));
        if b > self.fail_above {
            return Err(format!("b = {b} is beyond the stable region"));
        }
        let time: Vec<f64> = (0..=100).map(|k| k as f64 * 0.02).collect();
        let y: Vec<f64> = time.iter().map(|t| a * (-b * t).exp()).collect();
        Ok(RunOutput {
            columns: run.columns.iter().map(|_| y.clone()).collect(),
            metrics: vec![],
            time,
        })
    }
}

fn reference_csv(a: f64, b: f64) -> String {
    let mut s = String::from("time,y\n");
    // a coarser grid than the simulation: the fit interpolates
    for k in 0..=40 {
        let t = k as f64 * 0.05;
        s.push_str(&format!("{t},{}\n", a * (-b * t).exp()));
    }
    s
}

fn problem(method: &str, extra: &str, a_max: f64) -> Problem {
    problem_with(method, extra, a_max, 400)
}

fn problem_with(method: &str, extra: &str, a_max: f64, max_evaluations: usize) -> Problem {
    let text = format!(
        r#"
name = "decay"
model = "none.hmc"
[[parameter]]
name = "a"
min = 0.1
max = {a_max}
start = 1
[[parameter]]
name = "b"
min = 0.1
max = 10
start = 4.5
scale = "log"
[[target]]
kind = "trajectory"
file = "ref.csv"
columns = ["y"]
[optimizer]
method = "{method}"
max_evaluations = {max_evaluations}
{extra}
"#
    );
    let spec = FitSpec::parse(&text, "decay.toml", Path::new("")).expect("valid fit file");
    Problem::new(spec, |_| {
        Reference::parse(&reference_csv(3.0, 1.5), "ref.csv")
    })
    .expect("problem")
}

/// Records the size of every batch it is given.
struct Recording<E> {
    inner: E,
    batches: Mutex<Vec<usize>>,
}

impl<E: Executor> Executor for Recording<E> {
    fn evaluate(
        &self,
        p: &Problem,
        candidates: &[Vec<f64>],
    ) -> Vec<Vec<Result<RunOutput, String>>> {
        self.batches.lock().expect("lock").push(candidates.len());
        self.inner.evaluate(p, candidates)
    }
}

fn run(p: &Problem, fail_above: f64) -> (hmcc_fit::FitOutcome, Vec<usize>) {
    let ex = Recording {
        inner: LocalExecutor {
            simulator: Decay { fail_above },
        },
        batches: Mutex::new(vec![]),
    };
    let mut generations = 0;
    let out = optimize(p, &ex, &mut |_| generations += 1).expect("fit");
    assert!(generations > 0);
    let batches = ex.batches.into_inner().expect("lock");
    (out, batches)
}

fn assert_recovered(out: &hmcc_fit::FitOutcome, tolerance: f64) {
    let (a, b) = (out.parameters[0], out.parameters[1]);
    assert!((a / 3.0 - 1.0).abs() < tolerance, "a = {a}");
    assert!((b / 1.5 - 1.0).abs() < tolerance, "b = {b}");
}

#[test]
fn cmaes_recovers_a_and_b_and_evaluates_whole_generations() {
    let p = problem("cmaes", "seed = 5", 10.0);
    let (out, batches) = run(&p, f64::INFINITY);
    assert_recovered(&out, 1e-4);
    assert!(out.evaluations <= 400);
    assert_eq!(out.failed, 0);
    // the start alone, then generations of 4 + ⌊3 ln 2⌋ = 6 candidates
    assert_eq!(batches[0], 1);
    assert!(batches[1..].iter().all(|&b| b == 6), "{batches:?}");
    assert_eq!(batches.iter().sum::<usize>(), out.evaluations);
    assert!(out.evaluation.objective < 1e-8 * out.start.objective);
}

#[test]
fn cmaes_is_reproducible_from_its_seed() {
    let p = problem_with("cmaes", "seed = 5", 10.0, 61);
    let (one, _) = run(&p, f64::INFINITY);
    let (two, _) = run(&p, f64::INFINITY);
    assert_eq!(one.parameters, two.parameters);
    assert_eq!(one.history, two.history);
    let q = problem_with("cmaes", "seed = 6", 10.0, 61);
    let (three, _) = run(&q, f64::INFINITY);
    assert_ne!(one.parameters, three.parameters);
}

#[test]
fn nelder_mead_recovers_a_and_b() {
    let p = problem("nelder-mead", "", 10.0);
    let (out, batches) = run(&p, f64::INFINITY);
    assert_recovered(&out, 1e-4);
    // the start, then the rest of the starting simplex as one batch, then single points
    assert_eq!(&batches[..2], &[1, 2]);
    assert!(batches[2..].iter().all(|&b| b == 1), "{batches:?}");
}

#[test]
fn a_failing_region_costs_a_penalty() {
    // every b above 2 fails; the start (4.5) is in it
    let p = problem("cmaes", "seed = 2", 10.0);
    let ex = LocalExecutor {
        simulator: Decay { fail_above: 2.0 },
    };
    let e = optimize(&p, &ex, &mut |_| {}).expect_err("the start fails");
    assert!(e.message.contains("fails at the starting values"), "{e}");
    assert!(e.message.contains("beyond the stable region"), "{e}");
    // a start that works, next to the failing region
    let q = problem("cmaes", "seed = 2", 10.0);
    let mut spec = q.spec.clone();
    spec.parameters[1].start = 0.5;
    let q = Problem::new(spec, |_| {
        Reference::parse(&reference_csv(3.0, 1.5), "ref.csv")
    })
    .expect("problem");
    let (out, _) = run(&q, 2.0);
    assert!(
        out.failed > 0,
        "the search never entered the failing region"
    );
    assert!(out
        .first_failure
        .as_deref()
        .is_some_and(|f| f.contains("beyond")));
    assert_recovered(&out, 1e-3);
}

#[test]
fn an_optimum_beyond_a_bound_stops_at_the_bound() {
    // a = 3 is outside [0.1, 2]: the fit ends at the bound and the report says so
    let p = problem("cmaes", "seed = 4", 2.0);
    let ex = LocalExecutor {
        simulator: Decay {
            fail_above: f64::INFINITY,
        },
    };
    let out = optimize(&p, &ex, &mut |_| {}).expect("fit");
    assert!(
        (out.parameters[0] - 2.0).abs() < 1e-3,
        "{:?}",
        out.parameters
    );
    assert!(out.parameters[0] <= 2.0);
    let sens = sensitivity(&p, &ex, &out.parameters, &out.evaluation);
    let report = FitReport {
        problem: &p,
        outcome: &out,
        sensitivity: &sens,
        seconds: 0.0,
        fit_file: "decay.toml".into(),
    };
    let md = report.markdown();
    assert!(md.contains("**at the upper bound**"), "{md}");
    // one-sided differences at the bound still give a sensitivity for every parameter
    assert!(sens.total.iter().all(Option::is_some), "{sens:?}");
    let files = report.files();
    let names: Vec<&str> = files.iter().map(|f| f.0.as_str()).collect();
    assert_eq!(names, ["fit.json", "report.md", "fitted.toml"]);
    let back = hmcc_fit::parse_params(&files[2].1, "fitted.toml").expect("fitted.toml reads back");
    assert_eq!(
        back,
        vec![
            ("a".to_string(), out.parameters[0]),
            ("b".to_string(), out.parameters[1])
        ]
    );
}
