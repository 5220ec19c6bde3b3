//! Analysis of variance of an orthogonal experiment.
//!
//! Contract: the data are observations per array row, the same number `r >= 1` in every row
//! (balanced; otherwise an error says which rows differ). With `N` observations and grand
//! mean `ȳ`, the sum of squares of a column is `Σ_l n_l (K_l - ȳ)²` (`n_l` observations at
//! level `l`; for two levels this equals `N (K1 - K2)² / 4`), with `levels - 1` degrees of
//! freedom; an effect sums its columns. The error term is chosen by [`ErrorTerm`]: empty
//! columns and/or pure error (within-row scatter of repeats, `rows (r - 1)` dof). Pooling
//! moves effects into the error: the ones listed, or with [`Pooling::Auto`] every effect whose
//! mean square is below the unpooled error mean square. `F = MS / MS_error` and `p` is the
//! upper tail of the F(dof, dof_error) distribution. Significance marks: `***` p < 0.01,
//! `**` p < 0.05, `*` p < 0.1. Repeats that are identical in every row (a deterministic
//! simulation run several times) are not replications: they are analysed as one observation
//! per row, with a note, so they add no error degrees of freedom.

use crate::arrays::Design;
use crate::error::StudyError;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

/// Which variation forms the error term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ErrorTerm {
    /// Empty columns plus pure error from repeats (the usual residual).
    All,
    /// Empty columns only, analysing the mean of each row's repeats (as the paper did).
    Empty,
    /// Pure error from repeats only; empty columns appear as an unassigned row.
    Pure,
}

/// Which effects are pooled into the error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Pooling {
    /// No pooling.
    None,
    /// Pool every effect whose mean square is below the unpooled error mean square.
    Auto,
    /// Pool the effects with these labels.
    List(Vec<String>),
}

/// ANOVA settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnovaOptions {
    /// Error term.
    pub error: ErrorTerm,
    /// Pooling.
    pub pooling: Pooling,
}

impl Default for AnovaOptions {
    fn default() -> Self {
        AnovaOptions {
            error: ErrorTerm::All,
            pooling: Pooling::None,
        }
    }
}

/// One line of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnovaRow {
    /// Effect label (`A`, `A×B`), `e (unassigned)` or `Error`.
    pub label: String,
    /// 1-based columns.
    pub columns: Vec<usize>,
    /// Degrees of freedom.
    pub dof: usize,
    /// Sum of squares.
    pub ss: f64,
    /// Mean square `ss / dof`.
    pub ms: f64,
    /// F value, when an error term with positive mean square exists.
    pub f: Option<f64>,
    /// p value of `f`.
    pub p: Option<f64>,
    /// `***`, `**`, `*` or empty.
    pub mark: String,
    /// Share of the total sum of squares in percent.
    pub contribution: f64,
}

/// Complete ANOVA of one response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AnovaTable {
    /// Effects that were not pooled, in design order.
    pub rows: Vec<AnovaRow>,
    /// Empty columns when they are not part of the error ([`ErrorTerm::Pure`]).
    pub unassigned: Option<AnovaRow>,
    /// Labels of the pooled effects.
    pub pooled: Vec<String>,
    /// The error line (dof may be 0, then F and p are absent everywhere).
    pub error: AnovaRow,
    /// What the error is made of, in words.
    pub error_sources: String,
    /// Total degrees of freedom `N - 1`.
    pub total_dof: usize,
    /// Total sum of squares about the grand mean.
    pub total_ss: f64,
    /// Observations analysed.
    pub observations: usize,
    /// Remarks (no error dof, zero error, pooling not possible).
    pub notes: Vec<String>,
}

/// Significance mark of a p value.
pub fn significance_mark(p: Option<f64>) -> &'static str {
    match p {
        Some(p) if p < 0.01 => "***",
        Some(p) if p < 0.05 => "**",
        Some(p) if p < 0.1 => "*",
        _ => "",
    }
}

/// Upper-tail probability of F(d1, d2) at `f`.
pub fn f_p_value(f: f64, d1: usize, d2: usize) -> Option<f64> {
    let dist = FisherSnedecor::new(d1 as f64, d2 as f64).ok()?;
    let p = dist.sf(f);
    p.is_finite().then_some(p.clamp(0.0, 1.0))
}

/// Sum of squares of one column: `Σ_l n_l (K_l - ȳ)²` over the observations in `data`.
pub fn column_ss(design: &Design, data: &[Vec<f64>], column: usize, grand: f64) -> f64 {
    let array = design.array();
    (1..=array.levels())
        .map(|l| {
            let values: Vec<f64> = (0..array.runs().min(data.len()))
                .filter(|&r| array.level(r, column) == Some(l))
                .flat_map(|r| data[r].iter().copied())
                .collect();
            if values.is_empty() {
                return 0.0;
            }
            let n = values.len() as f64;
            let m = values.iter().sum::<f64>() / n;
            n * (m - grand).powi(2)
        })
        .sum()
}

/// Whether every row's observations are equal to each other within round-off (relative
/// 1e-12 of the largest magnitude in the data).
pub fn identical_repeats(data: &[Vec<f64>]) -> bool {
    let scale = data
        .iter()
        .flatten()
        .fold(0.0f64, |m, y| m.max(y.abs()))
        .max(f64::MIN_POSITIVE);
    data.iter()
        .all(|d| d.iter().all(|y| (y - d[0]).abs() <= 1e-12 * scale))
}

fn line(label: String, columns: Vec<usize>, dof: usize, ss: f64) -> AnovaRow {
    AnovaRow {
        label,
        columns,
        dof,
        ss,
        ms: if dof > 0 { ss / dof as f64 } else { 0.0 },
        f: None,
        p: None,
        mark: String::new(),
        contribution: 0.0,
    }
}

/// Runs the ANOVA of one response.
pub fn anova(
    design: &Design,
    data: &[Vec<f64>],
    options: &AnovaOptions,
) -> Result<AnovaTable, StudyError> {
    let array = design.array();
    if data.len() != array.runs() {
        return Err(StudyError::Analysis(format!(
            "{} rows of data for {} runs of {}",
            data.len(),
            array.runs(),
            array.name()
        )));
    }
    let r = data.first().map(Vec::len).unwrap_or(0);
    let uneven: Vec<String> = data
        .iter()
        .enumerate()
        .filter(|(_, d)| d.len() != r)
        .map(|(i, d)| format!("{} ({})", i + 1, d.len()))
        .collect();
    if r == 0 || !uneven.is_empty() {
        return Err(StudyError::Analysis(format!(
            "ANOVA needs the same number (at least 1) of successful runs in every row; row 1 has {r}, differing rows (count): {}",
            if uneven.is_empty() { "none".to_string() } else { uneven.join(", ") }
        )));
    }
    let mut notes = Vec::new();
    // Identical repeats (a deterministic simulation run twice) carry no information about
    // the error: counting them would add error degrees of freedom with a zero sum of squares
    // and make every effect look significant. Such data are analysed as one observation per
    // row; true replication (measured data that scatter) is kept.
    let identical = r > 1 && identical_repeats(data);
    if identical {
        notes.push(format!(
            "the {r} repeats of every row are identical (a deterministic simulation): they are not replications and add no error degrees of freedom; analysed as one observation per row (use empty columns or pooling for an error term)"
        ));
    }
    let averaged: Vec<Vec<f64>>;
    let data: &[Vec<f64>] = if (options.error == ErrorTerm::Empty || identical) && r > 1 {
        averaged = data
            .iter()
            .map(|d| vec![d.iter().sum::<f64>() / d.len() as f64])
            .collect();
        &averaged
    } else {
        data
    };
    let r = data[0].len();
    let n_obs = array.runs() * r;
    let grand = data.iter().flatten().sum::<f64>() / n_obs as f64;
    let total_ss: f64 = data.iter().flatten().map(|y| (y - grand).powi(2)).sum();
    let pure_ss: f64 = data
        .iter()
        .map(|d| {
            let m = d.iter().sum::<f64>() / d.len() as f64;
            d.iter().map(|y| (y - m).powi(2)).sum::<f64>()
        })
        .sum();
    let pure_dof = array.runs() * (r - 1);
    let per_col = array.levels() as usize - 1;
    // Sums of squares at rounding-noise level (relative to the uncentred Σy²) are zero.
    let noise = 1e-24 * data.iter().flatten().map(|y| y * y).sum::<f64>();
    let col_ss: Vec<f64> = (1..=array.columns())
        .map(|c| column_ss(design, data, c, grand))
        .map(|ss| if ss <= noise { 0.0 } else { ss })
        .collect();
    let mut effects: Vec<AnovaRow> = design
        .effects()
        .iter()
        .map(|e| {
            line(
                e.label.clone(),
                e.columns.clone(),
                per_col * e.columns.len(),
                e.columns.iter().map(|&c| col_ss[c - 1]).sum(),
            )
        })
        .collect();
    let empty = design.empty_columns();
    let empty_ss: f64 = empty.iter().map(|&c| col_ss[c - 1]).sum();
    let empty_dof = per_col * empty.len();
    let (mut err_ss, mut err_dof, mut sources, unassigned) = match options.error {
        ErrorTerm::All | ErrorTerm::Empty => {
            let mut parts = Vec::new();
            if empty_dof > 0 {
                parts.push(format!("{} empty column(s)", empty.len()));
            }
            if pure_dof > 0 {
                parts.push(format!("pure error of {r} repeats"));
            }
            (empty_ss + pure_ss, empty_dof + pure_dof, parts, None)
        }
        ErrorTerm::Pure => {
            let un = (empty_dof > 0)
                .then(|| line("e (unassigned)".into(), empty.clone(), empty_dof, empty_ss));
            let parts = if pure_dof > 0 {
                vec![format!("pure error of {r} repeats")]
            } else {
                Vec::new()
            };
            (pure_ss, pure_dof, parts, un)
        }
    };
    let base_ms = if err_dof > 0 {
        err_ss / err_dof as f64
    } else {
        0.0
    };
    let pool_set: Vec<String> = match &options.pooling {
        Pooling::None => Vec::new(),
        Pooling::List(list) => {
            for name in list {
                if !effects.iter().any(|e| &e.label == name) {
                    return Err(StudyError::Analysis(format!(
                        "cannot pool '{name}': not an effect of the design"
                    )));
                }
            }
            list.clone()
        }
        Pooling::Auto => {
            if err_dof == 0 {
                notes.push(
                    "automatic pooling needs an error estimate (empty columns or repeats); nothing was pooled"
                        .into(),
                );
                Vec::new()
            } else {
                effects
                    .iter()
                    .filter(|e| e.ms < base_ms)
                    .map(|e| e.label.clone())
                    .collect()
            }
        }
    };
    if !pool_set.is_empty() {
        sources.push(format!("pooled {}", pool_set.join(", ")));
    }
    let mut pooled = Vec::new();
    effects.retain(|e| {
        if pool_set.contains(&e.label) {
            err_ss += e.ss;
            err_dof += e.dof;
            pooled.push(e.label.clone());
            false
        } else {
            true
        }
    });
    let mut error = line("Error".into(), Vec::new(), err_dof, err_ss);
    let scale = if total_ss > 0.0 {
        100.0 / total_ss
    } else {
        0.0
    };
    error.contribution = err_ss * scale;
    if err_dof == 0 {
        notes.push(
            "the error has no degrees of freedom (saturated design without repeats): F and p cannot be computed; add repeats, leave columns empty or pool effects"
                .into(),
        );
    } else if error.ms <= f64::EPSILON * total_ss.max(f64::MIN_POSITIVE) {
        notes.push("the error mean square is zero: F and p are undefined".into());
    }
    let can_test = err_dof > 0 && error.ms > f64::EPSILON * total_ss.max(f64::MIN_POSITIVE);
    let mut rows_to_test: Vec<&mut AnovaRow> = effects.iter_mut().collect();
    let mut unassigned = unassigned;
    if let Some(u) = unassigned.as_mut() {
        rows_to_test.push(u);
    }
    for row in rows_to_test {
        row.contribution = row.ss * scale;
        if can_test && row.dof > 0 {
            let f = row.ms / error.ms;
            row.f = Some(f);
            row.p = f_p_value(f, row.dof, err_dof);
            row.mark = significance_mark(row.p).to_string();
        }
    }
    Ok(AnovaTable {
        rows: effects,
        unassigned,
        pooled,
        error,
        error_sources: if sources.is_empty() {
            "none".into()
        } else {
            sources.join(" + ")
        },
        total_dof: n_obs - 1,
        total_ss,
        observations: n_obs,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arrays::OrthogonalArray;

    fn design(array: &str, names: &[&str], inter: &[(usize, usize)]) -> Design {
        let f: Vec<(String, Option<usize>)> = names.iter().map(|n| (n.to_string(), None)).collect();
        Design::new(OrthogonalArray::by_name(array).expect("array"), &f, inter).expect("design")
    }

    /// Deterministic pseudo-random numbers (LCG), enough for identities.
    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect()
    }

    #[test]
    fn sums_of_squares_add_up_to_the_total() {
        for (array, names) in [("L8", vec!["A", "B"]), ("L27", vec!["A", "B", "C"])] {
            let d = design(array, &names, &[(0, 1)]);
            let runs = d.array().runs();
            let y = noise(runs * 3, 7);
            let data: Vec<Vec<f64>> = y.chunks(3).map(|c| c.to_vec()).collect();
            for error in [ErrorTerm::All, ErrorTerm::Pure] {
                let t = anova(
                    &d,
                    &data,
                    &AnovaOptions {
                        error,
                        pooling: Pooling::None,
                    },
                )
                .expect("anova");
                let effects: f64 = t.rows.iter().map(|r| r.ss).sum();
                let un = t.unassigned.as_ref().map(|u| u.ss).unwrap_or(0.0);
                assert!((effects + un + t.error.ss - t.total_ss).abs() < 1e-12 * t.total_ss);
                let dof: usize = t.rows.iter().map(|r| r.dof).sum::<usize>()
                    + t.unassigned.as_ref().map(|u| u.dof).unwrap_or(0)
                    + t.error.dof;
                assert_eq!(dof, t.total_dof);
                if error == ErrorTerm::Pure {
                    assert_eq!(t.error.dof, runs * 2);
                    assert!(t.unassigned.as_ref().is_some_and(|u| u.f.is_some()));
                }
            }
        }
    }

    #[test]
    fn two_level_column_ss_is_n_times_squared_range_over_four() {
        let d = design("L16", &["A", "B", "C", "D"], &[]);
        let data: Vec<Vec<f64>> = noise(32, 3).chunks(2).map(|c| c.to_vec()).collect();
        let all: Vec<f64> = data.iter().flatten().copied().collect();
        let grand = all.iter().sum::<f64>() / 32.0;
        for c in 1..=15 {
            let k = |l: u8| {
                let v: Vec<f64> = (0..16)
                    .filter(|&r| d.array().level(r, c) == Some(l))
                    .flat_map(|r| data[r].clone())
                    .collect();
                v.iter().sum::<f64>() / v.len() as f64
            };
            let want = 32.0 * (k(1) - k(2)).powi(2) / 4.0;
            assert!((column_ss(&d, &data, c, grand) - want).abs() < 1e-12);
        }
    }

    #[test]
    fn identical_repeats_are_not_replications() {
        let d = design(
            "L16",
            &["A", "B", "C", "D"],
            &[(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3)],
        );
        let y = noise(16, 11);
        let once: Vec<Vec<f64>> = y.iter().map(|v| vec![*v]).collect();
        let thrice: Vec<Vec<f64>> = y.iter().map(|v| vec![*v; 3]).collect();
        let opts = AnovaOptions::default();
        let t1 = anova(&d, &once, &opts).expect("anova");
        let t3 = anova(&d, &thrice, &opts).expect("anova");
        // the same table as one observation per row: no extra error dof, the same p values
        // (not the tiny ones a zero pure error would give)
        assert_eq!(t3.error.dof, t1.error.dof);
        assert_eq!(t3.observations, 16);
        assert!(t1.rows.iter().any(|r| r.p.is_some()));
        for (a, b) in t3.rows.iter().zip(&t1.rows) {
            assert_eq!(a.dof, b.dof, "{}", a.label);
            let (pa, pb) = (a.p.expect("p"), b.p.expect("p"));
            assert!((pa - pb).abs() < 1e-12, "{}: p {pa} vs {pb}", a.label);
        }
        assert!(t3.notes.iter().any(|n| n.contains("identical")));
        // true replication keeps its pure error
        let scattered: Vec<Vec<f64>> = y
            .iter()
            .zip(noise(16, 5))
            .map(|(v, e)| vec![*v, v + 0.01 * e])
            .collect();
        let t = anova(&d, &scattered, &opts).expect("anova");
        assert_eq!(t.error.dof, 16 + d.empty_columns().len());
        assert!(!t.notes.iter().any(|n| n.contains("identical")));
    }

    #[test]
    fn saturated_design_without_repeats_has_no_test() {
        let d = design("L4", &["A", "B"], &[(0, 1)]);
        let data = vec![vec![1.0], vec![2.0], vec![4.0], vec![3.5]];
        let t = anova(&d, &data, &AnovaOptions::default()).expect("anova");
        assert_eq!(t.error.dof, 0);
        assert!(t.rows.iter().all(|r| r.f.is_none() && r.mark.is_empty()));
        assert!(!t.notes.is_empty());
        let t = anova(
            &d,
            &data,
            &AnovaOptions {
                error: ErrorTerm::All,
                pooling: Pooling::List(vec!["A×B".into()]),
            },
        )
        .expect("anova");
        assert_eq!((t.error.dof, t.rows.len()), (1, 2));
        assert!(t.rows.iter().all(|r| r.f.is_some()));
        let bad = vec![vec![1.0], vec![], vec![4.0], vec![3.5]];
        assert!(anova(&d, &bad, &AnovaOptions::default()).is_err());
    }
}
