//! Range analysis: a hand-checked L4 example, an additive L9 example, and the paper's tie-in
//! tables (Tables 3–6) leading to the paper's per-index optima.

use hmcc_study::range::{comprehensive_optimum, range_analysis};
use hmcc_study::{Design, Goal, OrthogonalArray};

fn design(array: &str, names: &[&str], interactions: &[(usize, usize)]) -> Design {
    let factors: Vec<(String, Option<usize>)> =
        names.iter().map(|n| (n.to_string(), None)).collect();
    Design::new(
        OrthogonalArray::by_name(array).expect("array"),
        &factors,
        interactions,
    )
    .expect("design fits")
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// L4 rows (A, B, A×B): 111, 122, 212, 221; y = 10, 14, 20, 12.
/// By hand: K_A = (10+14)/2 = 12, (20+12)/2 = 16, R = 4; K_B = (10+20)/2 = 15, (14+12)/2 = 13,
/// R = 2; K_AB = (10+12)/2 = 11, (14+20)/2 = 17, R = 6. Ranking A×B, A, B. Tie-in A1B1 = 10,
/// A1B2 = 14, A2B1 = 20, A2B2 = 12. Smaller is better: main effects say A1 B2, but the
/// top-ranked interaction's best cell is A1B1 (10), so the optimum is A1B1. Larger is better:
/// best cell A2B1 (20), which here equals the main-effect choice A2 B1.
#[test]
fn l4_hand_example() {
    let d = design("L4", &["A", "B"], &[(0, 1)]);
    let data = vec![vec![10.0], vec![14.0], vec![20.0], vec![12.0]];
    let r = range_analysis(&d, &data, Goal::Smaller).expect("analysis");
    assert!(near(r.grand_mean, 14.0));
    let k: Vec<(Vec<f64>, f64)> = r
        .columns
        .iter()
        .map(|c| (c.means.clone(), c.range))
        .collect();
    assert_eq!(
        k,
        vec![
            (vec![12.0, 16.0], 4.0),
            (vec![15.0, 13.0], 2.0),
            (vec![11.0, 17.0], 6.0)
        ]
    );
    let order: Vec<&str> = r.ranking.iter().map(|e| e.label.as_str()).collect();
    assert_eq!(order, ["A×B", "A", "B"]);
    assert_eq!(r.tie_ins[0].means, vec![vec![10.0, 14.0], vec![20.0, 12.0]]);
    assert_eq!(r.main_optimum, vec![1, 2]);
    assert_eq!(r.optimum, vec![1, 1]);
    let r = range_analysis(&d, &data, Goal::Larger).expect("analysis");
    assert_eq!(
        (r.main_optimum.clone(), r.optimum.clone()),
        (vec![2, 1], vec![2, 1])
    );
    // With two repeats per row the level means are the means of all observations.
    let rep: Vec<Vec<f64>> = data.iter().map(|v| vec![v[0] - 1.0, v[0] + 1.0]).collect();
    let r2 = range_analysis(&d, &rep, Goal::Smaller).expect("analysis");
    assert_eq!(r2.columns[0].means, vec![12.0, 16.0]);
}

/// Comprehensive optimum, by hand. y1 is the L4 example above (smaller; optimum A1B1;
/// R: A×B 6, A 4, B 2, so both factors weigh max(4, 6)/6 = 1 and max(2, 6)/6 = 1).
/// y2 = 1, 2, 5, 6 (larger): K_A = 1.5, 5.5 (R 4), K_B = 3, 4 (R 1), K_AB = 3.5, 3.5 (R 0);
/// optimum A2B2; weights A 4/4 = 1, B 1/4 = 0.25.
/// Votes with equal response weights: A1 = 1 vs A2 = 1, a tie won by the first response (A1);
/// B1 = 1 vs B2 = 0.25 → B1. With weight 3 on y2: A2 = 3 beats A1 = 1; B1 = 1 beats B2 = 0.75.
#[test]
fn comprehensive_optimum_by_hand() {
    let d = design("L4", &["A", "B"], &[(0, 1)]);
    let y1 = range_analysis(
        &d,
        &[vec![10.0], vec![14.0], vec![20.0], vec![12.0]],
        Goal::Smaller,
    )
    .expect("y1");
    let y2 = range_analysis(
        &d,
        &[vec![1.0], vec![2.0], vec![5.0], vec![6.0]],
        Goal::Larger,
    )
    .expect("y2");
    assert_eq!(y2.optimum, vec![2, 2]);
    let c = comprehensive_optimum(&d, &[(&y1, 1.0), (&y2, 1.0)]);
    assert_eq!(c.levels, vec![1, 1]);
    assert_eq!(c.tie_broken, vec![0]);
    assert!(near(c.weights[1][1], 0.25) && near(c.weights[0][0], 1.0));
    assert_eq!(c.order, vec![0, 1]);
    let c = comprehensive_optimum(&d, &[(&y1, 1.0), (&y2, 3.0)]);
    assert_eq!(c.levels, vec![2, 1]);
    assert!(c.tie_broken.is_empty());
}

/// L9 with y = 3a + b + 1 (a, b the 0-based levels of A and B, i.e. y = row number 1..9):
/// K_A = 2, 5, 8 (R 6), K_B = 4, 5, 6 (R 2), and the additive model leaves both interaction
/// columns 3 and 4 with equal means 5, 5, 5 (R 0).
#[test]
fn l9_additive_response_has_no_interaction() {
    let d = design("L9", &["A", "B"], &[(0, 1)]);
    let data: Vec<Vec<f64>> = (1..=9).map(|y| vec![y as f64]).collect();
    let r = range_analysis(&d, &data, Goal::Smaller).expect("analysis");
    assert_eq!(r.columns[0].means, vec![2.0, 5.0, 8.0]);
    assert_eq!(r.columns[1].means, vec![4.0, 5.0, 6.0]);
    for c in [2, 3] {
        assert!(r.columns[c].means.iter().all(|&m| near(m, 5.0)));
    }
    assert_eq!(r.ranking[0].label, "A");
    assert!(near(r.ranking[2].range, 0.0));
    assert_eq!(r.optimum, vec![1, 1]);
    assert_eq!(r.tie_ins[0].means[2][2], 9.0);
}

/// One of the paper's 2×2 tie-in tables: cells (first factor level, second factor level).
struct Tie {
    first: usize,
    second: usize,
    /// [[f1=1,s=1], [f1=1,s=2]], [[f1=2,s=1], [f1=2,s=2]]
    cells: [[f64; 2]; 2],
}

/// Response on the L16 factor columns (a full 2^4 factorial) with exactly the main effects
/// and two-factor interactions of the given tie-in tables and no other effect. With codes
/// s = +1 at level 1 and -1 at level 2, a 2×2 table m gives the effects of its first factor
/// ((m11+m12) - (m21+m22))/4, second factor ((m11+m21) - (m12+m22))/4 and interaction
/// ((m11+m22) - (m12+m21))/4; the grand mean is the mean of the cells.
fn synthesize(d: &Design, ties: &[Tie]) -> Vec<Vec<f64>> {
    let mut main = [0.0f64; 4];
    let mut inter = Vec::new();
    let mut grand = 0.0;
    for t in ties {
        let m = t.cells;
        grand += (m[0][0] + m[0][1] + m[1][0] + m[1][1]) / 4.0 / ties.len() as f64;
        main[t.first] = ((m[0][0] + m[0][1]) - (m[1][0] + m[1][1])) / 4.0;
        main[t.second] = ((m[0][0] + m[1][0]) - (m[0][1] + m[1][1])) / 4.0;
        inter.push((
            t.first,
            t.second,
            ((m[0][0] + m[1][1]) - (m[0][1] + m[1][0])) / 4.0,
        ));
    }
    (0..16)
        .map(|r| {
            let s = |f: usize| {
                if d.factor_level(r, f) == Some(1) {
                    1.0
                } else {
                    -1.0
                }
            };
            let y = grand
                + (0..4).map(|f| main[f] * s(f)).sum::<f64>()
                + inter.iter().map(|&(i, j, e)| e * s(i) * s(j)).sum::<f64>();
            vec![y]
        })
        .collect()
}

/// Tables 3–6 of the paper transcribed (A=0, B=1, C=2, D=3). The paper prints each table with
/// the second factor's levels as rows; e.g. Table 3(a) "A × D: D1 6.589 11.829 / D2 11.391
/// 8.397" means A1D1 = 6.589, A2D1 = 11.829, A1D2 = 11.391, A2D2 = 8.397. Table 5(b) is headed
/// "A × D C1 C2" in the extracted text; its columns are A1, A2.
#[test]
fn paper_tie_in_tables_give_the_paper_optima() {
    let interactions = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)];
    let d = design("L16", &["A", "B", "C", "D"], &interactions);
    let cases: [(&str, Vec<Tie>, &str); 4] = [
        (
            "velocity drop (Table 3)",
            vec![
                Tie {
                    first: 0,
                    second: 3,
                    cells: [[6.589, 11.391], [11.829, 8.397]],
                },
                Tie {
                    first: 2,
                    second: 3,
                    cells: [[9.665, 6.813], [8.752, 12.975]],
                },
                Tie {
                    first: 1,
                    second: 2,
                    cells: [[9.412, 8.677], [7.066, 13.051]],
                },
            ],
            "A1D1C2B1",
        ),
        (
            "dynamic load coefficient (Table 4)",
            vec![
                Tie {
                    first: 0,
                    second: 3,
                    cells: [[1.801, 2.198], [2.218, 1.798]],
                },
                Tie {
                    first: 2,
                    second: 3,
                    cells: [[2.042, 1.749], [1.976, 2.246]],
                },
                Tie {
                    first: 1,
                    second: 2,
                    cells: [[1.943, 1.928], [1.849, 2.295]],
                },
            ],
            "A2D2C1B2",
        ),
        (
            "impact strength (Table 5)",
            vec![
                Tie {
                    first: 2,
                    second: 3,
                    cells: [[8.289, 4.965], [8.171, 10.946]],
                },
                Tie {
                    first: 0,
                    second: 3,
                    cells: [[6.176, 8.498], [10.286, 7.413]],
                },
                Tie {
                    first: 1,
                    second: 2,
                    cells: [[7.329, 8.198], [5.925, 10.919]],
                },
            ],
            "C1D2A2B2",
        ),
        (
            "switching time (Table 6)",
            vec![
                Tie {
                    first: 0,
                    second: 3,
                    cells: [[1.435, 1.865], [1.901, 1.643]],
                },
                Tie {
                    first: 0,
                    second: 2,
                    cells: [[1.585, 1.715], [1.826, 1.718]],
                },
                Tie {
                    first: 1,
                    second: 3,
                    cells: [[1.618, 1.789], [1.718, 1.719]],
                },
            ],
            "A1D1C1B1",
        ),
    ];
    let names = d.factor_names().to_vec();
    for (name, ties, paper_code) in cases {
        let data = synthesize(&d, &ties);
        let r = range_analysis(&d, &data, Goal::Smaller).expect("analysis");
        // Our tie-in tables reproduce the paper's cells (to its 3-decimal rounding; margins
        // shared by two tables were printed separately rounded).
        for t in &ties {
            let ours = r
                .tie_ins
                .iter()
                .find(|x| {
                    (x.first, x.second) == (t.first, t.second)
                        || (x.first, x.second) == (t.second, t.first)
                })
                .expect("tie-in table");
            for a in 0..2 {
                for b in 0..2 {
                    let v = if ours.first == t.first {
                        ours.means[a][b]
                    } else {
                        ours.means[b][a]
                    };
                    assert!(
                        (v - t.cells[a][b]).abs() < 0.002,
                        "{name}: cell {a}{b}: {v} vs {}",
                        t.cells[a][b]
                    );
                }
            }
        }
        let code: String = r
            .optimum_order
            .iter()
            .map(|&f| format!("{}{}", names[f], r.optimum[f]))
            .collect();
        assert_eq!(code, paper_code, "{name}: steps {:?}", r.steps);
    }
}
