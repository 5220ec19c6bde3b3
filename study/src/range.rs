//! Range analysis of an orthogonal experiment and the choice of optimal levels.
//!
//! Contract: the data are observations per array row (`data[row]`, 0-based rows; an empty
//! vector is a row without results). For every column, `K_l` is the mean of all observations
//! whose row has level `l` in that column and `R = max K - min K` (factor, interaction and
//! empty columns alike). Effects are ranked by `R` (an interaction spread over two columns of
//! a three-level array takes the larger of its two `R`). Two-factor collocation (tie-in)
//! tables hold the mean at every level combination of an interaction's two factors.
//!
//! Optimal levels per response follow the procedure of the paper: walk the effects from the
//! largest `R` down; a main effect fixes its factor at its best `K` level if still free; an
//! interaction fixes the best cell of its tie-in table among the cells consistent with levels
//! already fixed. The comprehensive optimum over several responses uses the rule stated in
//! [`COMPREHENSIVE_RULE`].

use crate::arrays::{Design, EffectKind};
use crate::error::StudyError;
use crate::study::Goal;
use serde::Serialize;

/// Level means and range of one array column.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ColumnRange {
    /// 1-based column.
    pub column: usize,
    /// Effect label on the column or `e`.
    pub label: String,
    /// Mean response at level 1, 2 (, 3): `K1..Kn`.
    pub means: Vec<f64>,
    /// `max K - min K`.
    pub range: f64,
}

/// Range of one effect (factor or interaction), used for ranking.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EffectRange {
    /// `A` or `A×D`.
    pub label: String,
    /// What the effect is.
    pub kind: EffectKind,
    /// Its columns.
    pub columns: Vec<usize>,
    /// Its range `R`.
    pub range: f64,
}

/// Collocation (tie-in) table of two factors.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TieIn {
    /// Interaction label, e.g. `A×D`.
    pub label: String,
    /// First factor (index).
    pub first: usize,
    /// Second factor (index).
    pub second: usize,
    /// `means[l1][l2]`: mean response with the first factor at level `l1 + 1` and the second
    /// at `l2 + 1`.
    pub means: Vec<Vec<f64>>,
}

/// Complete range analysis of one response.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RangeAnalysis {
    /// Goal used for the optimum.
    pub goal: Goal,
    /// Grand mean of all observations.
    pub grand_mean: f64,
    /// Every column in order.
    pub columns: Vec<ColumnRange>,
    /// Effects sorted by decreasing `R` (declaration order breaks ties).
    pub ranking: Vec<EffectRange>,
    /// Tie-in tables of the design's interactions, in ranking order.
    pub tie_ins: Vec<TieIn>,
    /// Best level (1-based) of every factor from its own `K` values alone.
    pub main_optimum: Vec<u8>,
    /// Best level (1-based) of every factor from the ranked procedure (with interactions).
    pub optimum: Vec<u8>,
    /// Factor indices in the order the procedure fixed them (for codes like `A1D1C2B1`).
    pub optimum_order: Vec<usize>,
    /// One sentence per step of the procedure.
    pub steps: Vec<String>,
    /// Empty columns whose `R` exceeds that of some effect (a hint of unmodelled effects).
    pub suspicious_empty: Vec<usize>,
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// Index of the best value under `goal`; the first one wins ties.
fn best_index(values: &[f64], goal: Goal) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate() {
        if goal.better(v, values[best]) {
            best = i;
        }
    }
    best
}

/// Range analysis of one response. Fails when `data` does not have one entry per array row
/// or some level (or level combination of an interaction) has no observation.
pub fn range_analysis(
    design: &Design,
    data: &[Vec<f64>],
    goal: Goal,
) -> Result<RangeAnalysis, StudyError> {
    let array = design.array();
    if data.len() != array.runs() {
        return Err(StudyError::Analysis(format!(
            "{} rows of data for {} runs of {}",
            data.len(),
            array.runs(),
            array.name()
        )));
    }
    let grand_mean = mean(data.iter().flatten().copied())
        .ok_or_else(|| StudyError::Analysis("no observations at all".into()))?;
    let levels = array.levels() as usize;
    let labels = design.column_labels();
    let mut columns = Vec::with_capacity(array.columns());
    for c in 1..=array.columns() {
        let mut means = Vec::with_capacity(levels);
        for l in 1..=levels {
            let m = mean(
                (0..array.runs())
                    .filter(|&r| array.level(r, c) == Some(l as u8))
                    .flat_map(|r| data[r].iter().copied()),
            )
            .ok_or_else(|| {
                StudyError::Analysis(format!(
                    "column {c} ({}) has no observation at level {l}",
                    labels[c - 1]
                ))
            })?;
            means.push(m);
        }
        let max = means.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = means.iter().copied().fold(f64::INFINITY, f64::min);
        columns.push(ColumnRange {
            column: c,
            label: labels[c - 1].clone(),
            means,
            range: max - min,
        });
    }
    // Ranges at rounding-noise level (a column without effect) are exactly zero.
    let scale = data.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let noise = 1e-12 * scale;
    for c in &mut columns {
        if c.range <= noise {
            c.range = 0.0;
        }
    }
    let mut ranking: Vec<EffectRange> = design
        .effects()
        .iter()
        .map(|e| EffectRange {
            label: e.label.clone(),
            kind: e.kind,
            columns: e.columns.clone(),
            range: e
                .columns
                .iter()
                .map(|&c| columns[c - 1].range)
                .fold(0.0, f64::max),
        })
        .collect();
    ranking.sort_by(|a, b| b.range.total_cmp(&a.range));
    let smallest_effect = ranking.last().map(|e| e.range).unwrap_or(f64::INFINITY);
    let suspicious_empty = design
        .empty_columns()
        .into_iter()
        .filter(|&c| columns[c - 1].range > smallest_effect + noise)
        .collect();

    let mut tie_ins = Vec::new();
    for e in &ranking {
        if let EffectKind::Interaction(i, j) = e.kind {
            let mut means = vec![vec![0.0; levels]; levels];
            for (li, row) in means.iter_mut().enumerate() {
                for (lj, cell) in row.iter_mut().enumerate() {
                    *cell = mean(
                        (0..array.runs())
                            .filter(|&r| {
                                design.factor_level(r, i) == Some(li as u8 + 1)
                                    && design.factor_level(r, j) == Some(lj as u8 + 1)
                            })
                            .flat_map(|r| data[r].iter().copied()),
                    )
                    .ok_or_else(|| {
                        StudyError::Analysis(format!(
                            "no observation with {}{} and {}{}",
                            design.factor_names()[i],
                            li + 1,
                            design.factor_names()[j],
                            lj + 1
                        ))
                    })?;
                }
            }
            tie_ins.push(TieIn {
                label: e.label.clone(),
                first: i,
                second: j,
                means,
            });
        }
    }

    let names = design.factor_names();
    let main_optimum: Vec<u8> = design
        .factor_columns()
        .iter()
        .map(|&c| best_index(&columns[c - 1].means, goal) as u8 + 1)
        .collect();
    let mut fixed: Vec<Option<u8>> = vec![None; names.len()];
    let mut order = Vec::new();
    let mut steps = Vec::new();
    for e in &ranking {
        match e.kind {
            EffectKind::Factor(i) => {
                if fixed[i].is_none() {
                    fixed[i] = Some(main_optimum[i]);
                    order.push(i);
                    steps.push(format!(
                        "{} (R = {}): best mean at level {} → {}{}",
                        e.label,
                        fmt_num(e.range),
                        main_optimum[i],
                        names[i],
                        main_optimum[i]
                    ));
                }
            }
            EffectKind::Interaction(i, j) => {
                let Some(t) = tie_ins.iter().find(|t| t.label == e.label) else {
                    continue;
                };
                if fixed[i].is_some() && fixed[j].is_some() {
                    continue;
                }
                let mut best: Option<(usize, usize)> = None;
                for li in 0..levels {
                    for lj in 0..levels {
                        let ok_i = fixed[i].is_none_or(|l| l as usize == li + 1);
                        let ok_j = fixed[j].is_none_or(|l| l as usize == lj + 1);
                        if !(ok_i && ok_j) {
                            continue;
                        }
                        let better = match best {
                            None => true,
                            Some((bi, bj)) => goal.better(t.means[li][lj], t.means[bi][bj]),
                        };
                        if better {
                            best = Some((li, lj));
                        }
                    }
                }
                let Some((li, lj)) = best else { continue };
                let constraint = match (fixed[i], fixed[j]) {
                    (Some(l), None) => format!(" given {}{}", names[i], l),
                    (None, Some(l)) => format!(" given {}{}", names[j], l),
                    _ => String::new(),
                };
                for (f, l) in [(i, li), (j, lj)] {
                    if fixed[f].is_none() {
                        fixed[f] = Some(l as u8 + 1);
                        order.push(f);
                    }
                }
                steps.push(format!(
                    "{} (R = {}): best tie-in cell{} is {}{}{}{} (mean {})",
                    e.label,
                    fmt_num(e.range),
                    constraint,
                    names[i],
                    li + 1,
                    names[j],
                    lj + 1,
                    fmt_num(t.means[li][lj])
                ));
            }
        }
    }
    let optimum: Vec<u8> = fixed
        .iter()
        .zip(&main_optimum)
        .map(|(f, &m)| f.unwrap_or(m))
        .collect();
    Ok(RangeAnalysis {
        goal,
        grand_mean,
        columns,
        ranking,
        tie_ins,
        main_optimum,
        optimum,
        optimum_order: order,
        steps,
        suspicious_empty,
    })
}

/// Compact number format used in texts and tables (4 significant digits, no exponent for
/// ordinary magnitudes).
pub fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e6).contains(&a) {
        return format!("{v:.3e}");
    }
    let digits = if a >= 1000.0 {
        1
    } else if a >= 100.0 {
        2
    } else if a >= 1.0 {
        3
    } else {
        4
    };
    format!("{v:.digits$}")
}

/// The rule used by [`comprehensive_optimum`], quoted verbatim in reports.
pub const COMPREHENSIVE_RULE: &str = "For each factor, every response votes for the level its \
own ranked procedure chose. A vote weighs the response's weight times the factor's normalised \
range in that response: the largest R among the effects involving the factor (its main effect \
and its interactions) divided by the largest R of any effect of that response. The level with \
the largest total weight wins; equal totals (within 1e-9 relative) go to the level chosen by the \
most important response (listed first). Factors are written in the code in decreasing order of \
their summed normalised range.";

/// Comprehensive optimum over several responses.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ComprehensiveOptimum {
    /// Chosen level (1-based) of every factor.
    pub levels: Vec<u8>,
    /// `votes[factor][level - 1]`: total vote weight of that level.
    pub votes: Vec<Vec<f64>>,
    /// `weights[response][factor]`: weight of that response's vote for the factor.
    pub weights: Vec<Vec<f64>>,
    /// Factor indices in decreasing summed normalised range.
    pub order: Vec<usize>,
    /// Factors whose choice was decided by the tie rule.
    pub tie_broken: Vec<usize>,
    /// The rule, as text.
    pub rule: String,
}

/// Combines per-response analyses (most important first, each with its weight) with the rule
/// in [`COMPREHENSIVE_RULE`].
pub fn comprehensive_optimum(
    design: &Design,
    analyses: &[(&RangeAnalysis, f64)],
) -> ComprehensiveOptimum {
    let nf = design.factor_names().len();
    let levels = design.array().levels() as usize;
    let mut weights = Vec::with_capacity(analyses.len());
    for (a, w) in analyses {
        let top = a.ranking.iter().map(|e| e.range).fold(0.0, f64::max);
        let row: Vec<f64> = (0..nf)
            .map(|f| {
                let involved = a
                    .ranking
                    .iter()
                    .filter(|e| match e.kind {
                        EffectKind::Factor(i) => i == f,
                        EffectKind::Interaction(i, j) => i == f || j == f,
                    })
                    .map(|e| e.range)
                    .fold(0.0, f64::max);
                if top > 0.0 {
                    w * involved / top
                } else {
                    0.0
                }
            })
            .collect();
        weights.push(row);
    }
    let mut votes = vec![vec![0.0; levels]; nf];
    for ((a, _), row) in analyses.iter().zip(&weights) {
        for f in 0..nf {
            let l = a.optimum.get(f).copied().unwrap_or(1) as usize;
            if (1..=levels).contains(&l) {
                votes[f][l - 1] += row[f];
            }
        }
    }
    let mut chosen = Vec::with_capacity(nf);
    let mut tie_broken = Vec::new();
    for (f, v) in votes.iter().enumerate() {
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let tol = 1e-9 * max.abs().max(f64::MIN_POSITIVE);
        let tied: Vec<usize> = (0..levels).filter(|&l| (v[l] - max).abs() <= tol).collect();
        let level = if tied.len() == 1 {
            tied[0] + 1
        } else {
            tie_broken.push(f);
            analyses
                .iter()
                .map(|(a, _)| a.optimum.get(f).copied().unwrap_or(1) as usize)
                .find(|l| tied.contains(&(l - 1)))
                .unwrap_or(tied.first().copied().unwrap_or(0) + 1)
        };
        chosen.push(level as u8);
    }
    let importance: Vec<f64> = (0..nf)
        .map(|f| weights.iter().map(|row| row[f]).sum())
        .collect();
    let mut order: Vec<usize> = (0..nf).collect();
    order.sort_by(|&a, &b| importance[b].total_cmp(&importance[a]));
    ComprehensiveOptimum {
        levels: chosen,
        votes,
        weights,
        order,
        tie_broken,
        rule: COMPREHENSIVE_RULE.to_string(),
    }
}
