//! Execution through a fake runner, CSV round trip, and the reports.

use hmcc_study::report::{
    analysis_csv, analysis_json, main_effects_svg, markdown, paper_comparison, paper_reference,
    runs_csv,
};
use hmcc_study::{analyze, analyze_csv, execute, Runner, Study, StudySpec};
use std::sync::atomic::{AtomicUsize, Ordering};

fn study(repeats: usize) -> Study {
    let text = format!(
        r#"
name = "toy"
model = "toy.hmc"
array = "L8"
interactions = ["A×B"]
repeats = {repeats}
[[factor]]
name = "A"
parameter = "pa"
levels = [1.0, 3.0]
[[factor]]
name = "B"
parameter = "pb"
levels = [0.0, 1.0]
[[factor]]
name = "C"
parameter = "pc"
levels = [5.0, 6.0]
[[response]]
name = "y"
metric = "final(x)"
goal = "larger"
[[response]]
name = "z"
metric = "max(x)"
"#
    );
    Study::from_spec(&StudySpec::from_toml(&text).expect("toml")).expect("valid")
}

/// y = 2 pa + 5 pb + pa pb, z = pc - pa (+ 0.1 per repeat index parity); fails on run 3.
struct Toy {
    calls: AtomicUsize,
    fail: Option<usize>,
}

impl Runner for Toy {
    fn run(
        &self,
        run_index: usize,
        params: &[(String, f64)],
    ) -> Result<Vec<(String, f64)>, String> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        if Some(run_index) == self.fail {
            return Err("solver gave up".into());
        }
        let get = |n: &str| {
            params
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, v)| *v)
                .unwrap_or(f64::NAN)
        };
        let (a, b, c) = (get("pa"), get("pb"), get("pc"));
        let wobble = if run_index.is_multiple_of(2) {
            0.1
        } else {
            -0.1
        };
        Ok(vec![
            ("y".into(), 2.0 * a + 5.0 * b + a * b + wobble),
            ("z".into(), c - a + wobble),
        ])
    }
}

#[test]
fn execute_runs_every_plan_and_analysis_matches_the_model() {
    let s = study(2);
    let toy = Toy {
        calls: AtomicUsize::new(0),
        fail: None,
    };
    let results = execute(&s, &toy, &|_| {});
    assert_eq!(toy.calls.load(Ordering::SeqCst), 16);
    assert_eq!(results.runs.len(), 16);
    for (i, r) in results.runs.iter().enumerate() {
        assert_eq!(
            (r.plan.index, r.plan.row, r.plan.repeat),
            (i, i / 2 + 1, i % 2 + 1)
        );
    }
    let a = analyze(&s, &results);
    assert!(a.failed.is_empty());
    let y = a.responses[0].range.as_ref().expect("range");
    // A: pa 1 → 3, mean over pb of 2pa + 5pb + pa pb = 2.5 pa + 2.5, so K_A = 5, 10; the
    // repeat wobble ±0.1 cancels within each row.
    assert!(
        (y.columns[0].means[0] - 5.0).abs() < 1e-12 && (y.columns[0].means[1] - 10.0).abs() < 1e-12
    );
    assert_eq!(y.optimum, vec![2, 2, 1]);
    let t = a.responses[0].anova.as_ref().expect("anova");
    // Pure error: within-row deviations ±0.1, 16 observations → SS 0.16 with 8 dof, plus the
    // empty columns (exactly zero here).
    assert_eq!(t.error.dof, 8 + 3);
    assert!((t.error.ss - 0.16).abs() < 1e-9);
    // CSV round trip gives the same analysis.
    let csv = runs_csv(&s, &results);
    let b = analyze_csv(&s, &csv).expect("csv");
    assert_eq!(a.responses, b.responses);
    assert!(analysis_csv(&a).lines().count() == 1 + 2 * 7);
    let json = analysis_json(&a).expect("json");
    let v: serde_json::Value = serde_json::from_str(&json).expect("valid JSON");
    assert_eq!(v["responses"][1]["name"], "z");
}

#[test]
fn failed_runs_are_listed_and_skipped() {
    let s = study(1);
    let toy = Toy {
        calls: AtomicUsize::new(0),
        fail: Some(3),
    };
    let results = execute(&s, &toy, &|_| {});
    let a = analyze(&s, &results);
    assert_eq!(a.failed.len(), 1);
    assert_eq!(
        (a.failed[0].row, a.failed[0].reason.as_str()),
        (4, "solver gave up")
    );
    let y = &a.responses[0];
    assert!(y.range.is_some(), "range analysis still possible");
    assert!(y.anova.is_none());
    assert!(
        y.notes.iter().any(|n| n.contains("no ANOVA")),
        "{:?}",
        y.notes
    );
    let md = markdown(&s, &a);
    assert!(md.contains("## Failed runs") && md.contains("row 4 repeat 1: solver gave up"));
    // The CSV keeps the failure and reading it back skips it again.
    let b = analyze_csv(&s, &runs_csv(&s, &results)).expect("csv");
    assert_eq!(b.failed.len(), 1);
}

#[test]
fn csv_errors_are_reported_with_lines() {
    let s = study(1);
    let e = analyze_csv(&s, "run,y\n1,2\n").expect_err("no z column");
    assert!(e.to_string().contains("response 'z'"));
    let e = analyze_csv(&s, "run,y,z\n1,2,3\n9,1,1\n").expect_err("row 9");
    assert!(e.to_string().contains("line 3"), "{e}");
    let e = analyze_csv(&s, "y,z\n1,2\n").expect_err("no run");
    assert!(e.to_string().contains("'run'"));
}

#[test]
fn reports_render() {
    let s = study(1);
    let a = analyze(
        &s,
        &execute(
            &s,
            &Toy {
                calls: AtomicUsize::new(0),
                fail: None,
            },
            &|_| {},
        ),
    );
    let md = markdown(&s, &a);
    for part in [
        "# Orthogonal experiment: toy",
        "| K1 |",
        "Order of influence",
        "A×B tie-in",
        "Comprehensive optimum",
        "Rule: For each factor",
        "| Error (",
    ] {
        assert!(md.contains(part), "missing {part}\n{md}");
    }
    let svg = main_effects_svg(&s, &a.responses[0]).expect("svg");
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("Main effects: y") && svg.contains("<circle"));
    // No response of this study matches the paper's metrics: the comparison says so.
    let cmp = paper_comparison(&s, &a, &paper_reference());
    assert!(cmp.contains("Not compared: the study has no response with metric `velocity_drop`"));
    assert!(cmp.contains("no factor named D"));
}

#[test]
fn main_effects_of_extreme_responses_plot_without_hanging() {
    // level means of ±1e308 overflow the axis width; a constant of 1e16 leaves no room for
    // ticks: both used to loop forever inside the plotting crate
    let s = study(1);
    for (y_even, y_odd) in [(1e308, -1e308), (1e16, 1e16)] {
        let mut csv = String::from("run,y,z\n");
        for run in 1..=8 {
            let y: f64 = if run % 2 == 0 { y_even } else { y_odd };
            csv.push_str(&format!("{run},{y:e},{run}\n"));
        }
        let a = analyze_csv(&s, &csv).expect("analysis");
        let svg = main_effects_svg(&s, &a.responses[0]).expect("svg");
        assert!(svg.contains("Main effects: y"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"), "{svg}");
    }
}
