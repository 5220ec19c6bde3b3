//! The generated L16(2^15) with the paper's header must equal the paper's Table 2.
//!
//! Fixture: Table 2 of Zhu et al., Appl. Sci. 2024, 14, 4914 ("L16(2^15) orthogonal table",
//! generated there by MINITAB 17), transcribed by hand from the paper's text (each line of the
//! extracted table is the run number followed by the 15 column levels).

use hmcc_study::{Design, OrthogonalArray};

const PAPER_HEADER: [&str; 15] = [
    "A", "B", "A × B", "C", "A × C", "B × C", "Empty", "D", "A × D", "B × D", "Empty", "C × D",
    "Empty", "Empty", "Empty",
];

const PAPER_TABLE_2: [&str; 16] = [
    "111111111111111",
    "111111122222222",
    "111222211112222",
    "111222222221111",
    "122112211221122",
    "122112222112211",
    "122221111222211",
    "122221122111122",
    "212121212121212",
    "212121221212121",
    "212212112122121",
    "212212121211212",
    "221122112211221",
    "221122121122112",
    "221211212212112",
    "221211221121221",
];

#[test]
fn generated_l16_with_paper_header_equals_table_2() {
    let names = ["A", "B", "C", "D"];
    let factors: Vec<(String, Option<usize>)> =
        names.iter().map(|n| (n.to_string(), None)).collect();
    // Interactions in the paper's header, as factor index pairs.
    let interactions = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)];
    let array = OrthogonalArray::by_name("L16").expect("L16 exists");
    let design = Design::new(array, &factors, &interactions).expect("the paper's header fits");
    assert_eq!(design.factor_columns(), &[1, 2, 4, 8]);

    let want_labels: Vec<String> = PAPER_HEADER
        .iter()
        .map(|h| {
            if *h == "Empty" {
                "e".to_string()
            } else {
                h.replace(" × ", "×")
            }
        })
        .collect();
    assert_eq!(design.column_labels(), want_labels);
    assert_eq!(design.empty_columns(), vec![7, 11, 13, 14, 15]);

    let array = design.array();
    assert_eq!(array.runs(), PAPER_TABLE_2.len());
    for (r, line) in PAPER_TABLE_2.iter().enumerate() {
        let want: Vec<u8> = line.bytes().map(|b| b - b'0').collect();
        assert_eq!(array.row(r), want.as_slice(), "run {}", r + 1);
    }
}

#[test]
fn paper_runs_5_and_16_are_the_optimum_and_the_baseline() {
    let rows: Vec<Vec<u8>> = PAPER_TABLE_2
        .iter()
        .map(|l| l.bytes().map(|b| b - b'0').collect())
        .collect();
    // Factor columns 1 (A), 2 (B), 4 (C), 8 (D): run 5 is A1 B2 C1 D1, run 16 all level 2.
    let levels = |r: usize| [rows[r][0], rows[r][1], rows[r][3], rows[r][7]];
    assert_eq!(levels(4), [1, 2, 1, 1]);
    assert_eq!(levels(15), [2, 2, 2, 2]);
}
