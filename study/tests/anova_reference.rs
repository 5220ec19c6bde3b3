//! ANOVA against independent reference values.
//!
//! The fixture `fixtures/anova_reference.json` was produced once by
//! `python3 study/tests/fixtures/anova_reference.py > study/tests/fixtures/anova_reference.json`
//! (numpy 2.4.6, statsmodels 0.15.0, scipy 1.17.1): random responses from numpy's
//! `default_rng(seed)`, an OLS fit with the factors as categorical variables and interactions
//! modelled as `C(A):C(B)` products (not as array columns), and `anova_lm(typ=1)`. See the
//! script's docstring for the cases. Here the same data go through `hmcc_study::anova`.

use hmcc_study::anova::{anova, AnovaOptions, ErrorTerm, Pooling};
use hmcc_study::study::parse_interaction;
use hmcc_study::{Design, OrthogonalArray};
use serde_json::Value;

fn close(a: f64, b: f64, what: &str) {
    let tol = 1e-9 * (1.0 + b.abs());
    assert!((a - b).abs() <= tol, "{what}: got {a}, reference {b}");
}

#[test]
fn anova_matches_statsmodels_reference() {
    let fixture: Value =
        serde_json::from_str(include_str!("fixtures/anova_reference.json")).expect("valid JSON");
    let cases = fixture["cases"].as_array().expect("cases");
    assert_eq!(cases.len(), 5);
    for case in cases {
        let name = case["name"].as_str().expect("name");
        let factors: Vec<String> = case["factors"]
            .as_array()
            .expect("factors")
            .iter()
            .map(|f| f.as_str().expect("factor").to_string())
            .collect();
        let effects: Vec<String> = case["effects"]
            .as_array()
            .expect("effects")
            .iter()
            .map(|e| e.as_str().expect("effect").to_string())
            .collect();
        let pairs: Vec<(usize, usize)> = effects
            .iter()
            .filter(|e| e.contains('×'))
            .map(|e| parse_interaction(e, &factors).expect("interaction"))
            .collect();
        let placement: Vec<(String, Option<usize>)> =
            factors.iter().map(|f| (f.clone(), None)).collect();
        let array =
            OrthogonalArray::by_name(case["array"].as_str().expect("array")).expect("array");
        let design = Design::new(array, &placement, &pairs).expect("design fits");
        let data: Vec<Vec<f64>> = case["data"]
            .as_array()
            .expect("data")
            .iter()
            .map(|row| {
                row.as_array()
                    .expect("row")
                    .iter()
                    .map(|v| v.as_f64().expect("number"))
                    .collect()
            })
            .collect();
        let options = AnovaOptions {
            error: if case["error"] == "empty" {
                ErrorTerm::Empty
            } else {
                ErrorTerm::All
            },
            pooling: if case["pool"] == true {
                Pooling::Auto
            } else {
                Pooling::None
            },
        };
        let table = anova(&design, &data, &options).expect("ANOVA runs");
        let mut pooled: Vec<String> = case["pooled"]
            .as_array()
            .expect("pooled")
            .iter()
            .map(|p| p.as_str().expect("label").to_string())
            .collect();
        let mut got = table.pooled.clone();
        got.sort();
        pooled.sort();
        assert_eq!(got, pooled, "{name}: pooled effects");
        let rows = case["rows"].as_object().expect("rows");
        assert_eq!(
            table.rows.len(),
            rows.len(),
            "{name}: number of effect rows"
        );
        for row in &table.rows {
            let want = &rows[&row.label];
            let what = format!("{name} / {}", row.label);
            assert_eq!(
                row.dof as f64,
                want["df"].as_f64().expect("df"),
                "{what} dof"
            );
            close(
                row.ss,
                want["ss"].as_f64().expect("ss"),
                &format!("{what} SS"),
            );
            close(
                row.f.expect("F"),
                want["F"].as_f64().expect("F"),
                &format!("{what} F"),
            );
            close(
                row.p.expect("p"),
                want["p"].as_f64().expect("p"),
                &format!("{what} p"),
            );
        }
        let res = &case["residual"];
        assert_eq!(
            table.error.dof as f64,
            res["df"].as_f64().expect("df"),
            "{name}: error dof"
        );
        close(
            table.error.ss,
            res["ss"].as_f64().expect("ss"),
            &format!("{name}: error SS"),
        );
        close(
            table.total_ss,
            case["total_ss"].as_f64().expect("total"),
            &format!("{name}: total SS"),
        );
    }
}
