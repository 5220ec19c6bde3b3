//! The paper's ANOVA Tables 8–11 reproduced from their sums of squares.
//!
//! The paper analysed MIL results on L16 with the four factors A, B, C, D on columns 1, 2, 4, 8
//! and the other 11 columns as error (DF 1 each, error DF 11). We build responses whose sums of
//! squares equal the paper's: for a two-level array SS_col = N (K1 - K2)² / 4, so the response
//! `y = 10 + Σ_col c_col s_col` with the column contrasts `s = ±1` and `c_col = sqrt(SS_col / N)`
//! has exactly SS_col on every column (columns are orthogonal). The error SS is spread evenly
//! over the 11 empty columns. F and p must then match the paper to its printed rounding: the
//! paper printed SS rounded (e.g. 0.042), so the test also runs the ANOVA with every SS moved
//! by half a unit of its last printed digit in the direction that lowers, then raises F, and
//! requires the paper's F (2 decimals) and p (3 decimals) to lie within that band.

use hmcc_study::anova::{anova, AnovaOptions, AnovaTable};
use hmcc_study::{Design, OrthogonalArray};

/// (table, SS of A, B, C, D, error SS, F of A..D, p of A..D, marks) as printed in the paper.
type PaperTable = (
    &'static str,
    [&'static str; 4],
    &'static str,
    [f64; 4],
    [f64; 4],
    [&'static str; 4],
);

const TABLES: [PaperTable; 4] = [
    (
        "Table 8 (velocity drop)",
        ["157.433", "6.908", "1.827", "45.95"],
        "144.453",
        [11.99, 0.53, 0.14, 3.50],
        [0.005, 0.483, 0.716, 0.088],
        ["***", "", "", "*"],
    ),
    (
        "Table 9 (dynamic load coefficient)",
        ["63.083", "2.878", "2.232", "50.368"],
        "53.93",
        [12.87, 0.59, 0.46, 10.27],
        [0.004, 0.460, 0.514, 0.008],
        ["***", "", "", "***"],
    ),
    (
        "Table 10 (impact strength)",
        ["66.83", "2.78", "380.77", "228.00"],
        "768.17",
        [0.96, 0.04, 5.45, 3.26],
        [0.349, 0.846, 0.040, 0.098],
        ["", "", "**", "*"],
    ),
    (
        "Table 11 (switching time)",
        ["1.038", "0.042", "0.092", "0.307"],
        "3.340",
        [3.42, 0.14, 0.30, 1.01],
        [0.092, 0.719, 0.593, 0.337],
        ["*", "", "", ""],
    ),
];

/// Value and half a unit of the last printed digit.
fn printed(s: &str) -> (f64, f64) {
    let v: f64 = s.parse().expect("number");
    let decimals = s.split_once('.').map(|(_, d)| d.len()).unwrap_or(0) as i32;
    (v, 0.5 * 10f64.powi(-decimals))
}

fn run(design: &Design, ss: [f64; 4], ss_error: f64) -> AnovaTable {
    let array = design.array();
    let empty = design.empty_columns();
    let n = array.runs() as f64;
    let mut coeff = vec![0.0; array.columns() + 1];
    for (k, &c) in design.factor_columns().iter().enumerate() {
        coeff[c] = (ss[k] / n).sqrt();
    }
    for &c in &empty {
        coeff[c] = (ss_error / empty.len() as f64 / n).sqrt();
    }
    let data: Vec<Vec<f64>> = (0..array.runs())
        .map(|r| {
            let y = 10.0
                + (1..=array.columns())
                    .map(|c| {
                        let s = if array.level(r, c) == Some(1) {
                            1.0
                        } else {
                            -1.0
                        };
                        coeff[c] * s
                    })
                    .sum::<f64>();
            vec![y]
        })
        .collect();
    let t = anova(design, &data, &AnovaOptions::default()).expect("ANOVA");
    assert_eq!(t.error.dof, 11);
    assert!(
        (t.error.ss - ss_error).abs() < 1e-9 * ss_error.max(1.0),
        "error SS"
    );
    for (k, row) in t.rows.iter().enumerate() {
        assert_eq!((row.label.as_str(), row.dof), (["A", "B", "C", "D"][k], 1));
        assert!(
            (row.ss - ss[k]).abs() < 1e-9 * ss[k].max(1.0),
            "{} SS",
            row.label
        );
    }
    t
}

#[test]
fn paper_anova_tables_8_to_11_are_reproduced() {
    let factors: Vec<(String, Option<usize>)> = ["A", "B", "C", "D"]
        .iter()
        .map(|n| (n.to_string(), None))
        .collect();
    let design = Design::new(OrthogonalArray::by_name("L16").expect("L16"), &factors, &[])
        .expect("main effects fit");
    assert_eq!(design.factor_columns(), &[1, 2, 4, 8]);
    assert_eq!(design.empty_columns().len(), 11);
    for (name, ss_text, err_text, f_paper, p_paper, marks) in TABLES {
        let ss: Vec<(f64, f64)> = ss_text.iter().map(|s| printed(s)).collect();
        let (e, he) = printed(err_text);
        let nominal = run(&design, [ss[0].0, ss[1].0, ss[2].0, ss[3].0], e);
        let low = run(&design, [0, 1, 2, 3].map(|k| ss[k].0 - ss[k].1), e + he);
        let high = run(&design, [0, 1, 2, 3].map(|k| ss[k].0 + ss[k].1), e - he);
        for k in 0..4 {
            let label = nominal.rows[k].label.clone();
            let f = |t: &AnovaTable| t.rows[k].f.expect("F");
            let p = |t: &AnovaTable| t.rows[k].p.expect("p");
            assert!(
                f(&low) - 0.005 <= f_paper[k] && f_paper[k] <= f(&high) + 0.005,
                "{name} {label}: paper F {} outside [{}, {}] (nominal {})",
                f_paper[k],
                f(&low),
                f(&high),
                f(&nominal)
            );
            assert!(
                p(&high) - 0.0005 <= p_paper[k] && p_paper[k] <= p(&low) + 0.0005,
                "{name} {label}: paper p {} outside [{}, {}] (nominal {})",
                p_paper[k],
                p(&high),
                p(&low),
                p(&nominal)
            );
            assert_eq!(nominal.rows[k].mark, marks[k], "{name} {label}");
        }
    }
}
