//! The comparison-with-the-paper section on responses synthesised from the paper's tie-in
//! tables (Tables 3–6): the per-index optima must be reported as agreeing, and every other
//! item must carry a verdict that matches the numbers it prints.

use hmcc_study::report::{paper_comparison, paper_reference};
use hmcc_study::{analyze, execute, Runner, Study};
use std::path::Path;

/// 2×2 tie-in table (first factor, second factor, [[f1=1,s=1],[f1=1,s=2]],[[f1=2,..]]).
type Tie = (usize, usize, [[f64; 2]; 2]);

/// Response with exactly the main effects and interactions of the tables (±1 codes), the
/// same construction as in `range_analysis.rs`; `levels` are the levels of A, B, C, D.
fn value(ties: &[Tie], levels: &[u8]) -> f64 {
    let s = |f: usize| if levels[f] == 1 { 1.0 } else { -1.0 };
    let mut main = [0.0f64; 4];
    let mut y = 0.0;
    for &(i, j, m) in ties {
        y += (m[0][0] + m[0][1] + m[1][0] + m[1][1]) / 4.0 / ties.len() as f64;
        main[i] = ((m[0][0] + m[0][1]) - (m[1][0] + m[1][1])) / 4.0;
        main[j] = ((m[0][0] + m[1][0]) - (m[0][1] + m[1][1])) / 4.0;
        y += ((m[0][0] + m[1][1]) - (m[0][1] + m[1][0])) / 4.0 * s(i) * s(j);
    }
    y + (0..4).map(|f| main[f] * s(f)).sum::<f64>()
}

struct PaperTables(Vec<(String, f64, Vec<Tie>)>, Study);

impl Runner for PaperTables {
    fn run(
        &self,
        run_index: usize,
        _params: &[(String, f64)],
    ) -> Result<Vec<(String, f64)>, String> {
        let levels = self.1.row_levels(run_index);
        Ok(self
            .0
            .iter()
            .map(|(n, scale, t)| (n.clone(), scale * value(t, &levels)))
            .collect())
    }
}

#[test]
fn comparison_reports_agreement_per_item() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/hm1_switch_l16.toml");
    let study = Study::from_file(&path).expect("study");
    let tables = vec![
        (
            "delta".to_string(),
            0.01, // the paper's δ is in percent, the metric is a fraction
            vec![
                (0, 3, [[6.589, 11.391], [11.829, 8.397]]),
                (2, 3, [[9.665, 6.813], [8.752, 12.975]]),
                (1, 2, [[9.412, 8.677], [7.066, 13.051]]),
            ],
        ),
        (
            "gamma".to_string(),
            1.0,
            vec![
                (0, 3, [[1.801, 2.198], [2.218, 1.798]]),
                (2, 3, [[2.042, 1.749], [1.976, 2.246]]),
                (1, 2, [[1.943, 1.928], [1.849, 2.295]]),
            ],
        ),
        (
            "J".to_string(),
            1.0,
            vec![
                (2, 3, [[8.289, 4.965], [8.171, 10.946]]),
                (0, 3, [[6.176, 8.498], [10.286, 7.413]]),
                (1, 2, [[7.329, 8.198], [5.925, 10.919]]),
            ],
        ),
        (
            "t".to_string(),
            1.0,
            vec![
                (0, 3, [[1.435, 1.865], [1.901, 1.643]]),
                (0, 2, [[1.585, 1.715], [1.826, 1.718]]),
                (1, 3, [[1.618, 1.789], [1.718, 1.719]]),
            ],
        ),
    ];
    let runner = PaperTables(tables, study.clone());
    let analysis = analyze(&study, &execute(&study, &runner, &|_| {}));
    let text = paper_comparison(&study, &analysis, &paper_reference());
    for code in ["A1D1C2B1", "A2D2C1B2", "C1D2A2B2", "A1D1C1B1"] {
        let line = text
            .lines()
            .find(|l| l.contains(&format!("paper {code}, study")))
            .unwrap_or_else(|| panic!("no optimum line for {code}\n{text}"));
        assert!(
            line.contains(&format!("study {code} (4 of 4")) && line.contains("**agrees**"),
            "{line}"
        );
    }
    // Most influential effect: A×D for δ, γ and t, C×D for J, as in the paper's text.
    assert_eq!(text.matches("- Most influential effect:").count(), 4);
    for line in text
        .lines()
        .filter(|l| l.starts_with("- Most influential effect:"))
    {
        assert!(line.contains("**agrees**"), "{line}");
    }
    // Every verdict matches the criterion it states: check the ±10 % items from their numbers.
    for line in text
        .lines()
        .filter(|l| l.contains("criterion: within ±10 %"))
    {
        let end = line
            .find(" %)")
            .unwrap_or_else(|| panic!("deviation in {line}"));
        let start = line[..end]
            .rfind('(')
            .unwrap_or_else(|| panic!("deviation in {line}"));
        let pct: f64 = line[start + 1..end].trim().parse().expect("number");
        assert_eq!(line.contains("**agrees**"), pct.abs() <= 10.0, "{line}");
    }
    // The summary counts the simulation items and the MIL-significance items apart.
    let summary = text.lines().last().expect("summary");
    let agrees = text.matches("**agrees**").count();
    let disagrees = text.matches("**disagrees**").count();
    let mil: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("- Factors significant at p < 0.1 (paper: MIL tests"))
        .collect();
    let mil_agree = mil.iter().filter(|l| l.contains("**agrees**")).count();
    assert_eq!(
        mil.len(),
        4,
        "the pooled study has an error term for every response"
    );
    assert_eq!(
        summary,
        format!(
            "Summary: the study agrees with the paper on {agrees} of {} compared items: {} of {} simulation items (section 3.3, Tables 3–7) and {mil_agree} of {} MIL-significance items (Tables 8–11).",
            agrees + disagrees,
            agrees - mil_agree,
            agrees + disagrees - mil.len(),
            mil.len()
        )
    );
    // the paper's two optima are both named
    assert!(text.contains("A1B1C1D2") && text.contains("The paper's two optima"));
}

#[test]
fn disagreeing_items_say_why_with_the_study_s_own_numbers() {
    // δ built from the paper's J tables: C×D leads instead of the paper's A×D, and the δ
    // optimum moves; the other responses are the paper's own tables and agree
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../studies/hm1_switch_l16.toml");
    let study = Study::from_file(&path).expect("study");
    let j_ties = vec![
        (2, 3, [[8.289, 4.965], [8.171, 10.946]]),
        (0, 3, [[6.176, 8.498], [10.286, 7.413]]),
        (1, 2, [[7.329, 8.198], [5.925, 10.919]]),
    ];
    let tables = vec![
        ("delta".to_string(), 0.01, j_ties.clone()),
        ("gamma".to_string(), 1.0, j_ties.clone()),
        ("J".to_string(), 1.0, j_ties.clone()),
        ("t".to_string(), 1.0, j_ties),
    ];
    let runner = PaperTables(tables, study.clone());
    let analysis = analyze(&study, &execute(&study, &runner, &|_| {}));
    let text = paper_comparison(&study, &analysis, &paper_reference());
    let delta = analysis
        .responses
        .iter()
        .find(|r| r.name == "delta")
        .expect("delta");
    let range = delta.range.as_ref().expect("range analysis");
    let k = range
        .ranking
        .iter()
        .position(|e| e.label == "A×D")
        .expect("A×D ranked");
    let line = text
        .lines()
        .find(|l| l.starts_with("- Most influential effect: paper A×D"))
        .expect("δ's most influential effect");
    assert!(line.contains("**disagrees**"), "{line}");
    let place = [
        "1st", "2nd", "3rd", "4th", "5th", "6th", "7th", "8th", "9th", "10th",
    ][k];
    assert!(
        line.contains(&format!("Why: here A×D is {place} of 10 (R = ")),
        "{line}"
    );
    assert!(
        line.contains(&format!("against {} first", range.ranking[0].label)),
        "{line}"
    );
    // the paper's δ optimum A1D1C2B1 is the row with A = 1, B = 1, C = 2, D = 1
    let row = (0..study.rows())
        .find(|&r| study.row_levels(r) == vec![1, 1, 2, 1])
        .expect("row A1B1C2D1");
    let line = text
        .lines()
        .find(|l| l.starts_with("- Optimum for this index: paper A1D1C2B1"))
        .expect("δ's optimum");
    assert!(line.contains("**disagrees**"), "{line}");
    assert!(
        line.contains(&format!("Why: the paper's optimum is row {} (", row + 1)),
        "{line}"
    );
    // an agreeing item gives no reason
    let j_top = text
        .lines()
        .find(|l| l.starts_with("- Most influential effect: paper C×D"))
        .expect("J's most influential effect");
    assert!(
        j_top.contains("**agrees**") && !j_top.contains("Why"),
        "{j_top}"
    );
}
