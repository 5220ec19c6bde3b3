//! Reports of a study: Markdown, CSV, JSON, main-effects plots (SVG) and the comparison with
//! the paper's findings.
//!
//! Contract: every function returns text (or writes files in [`write_all`]); nothing here
//! changes the analysis. Level means in tables are means (not sums) of the observations.
//! Velocity drop values are fractions (0.176 = 17.6 %) and are shown in percent where the
//! paper uses percent. The comparison section states, item by item, whether the study agrees
//! with the paper; it never hides a disagreement.

use crate::anova::AnovaTable;
use crate::error::StudyError;
use crate::exec::{Analysis, ResponseAnalysis, StudyResults};
use crate::range::{fmt_num, RangeAnalysis};
use crate::study::{Metric, Study};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let _ = writeln!(s, "|{}", header.iter().map(|_| "---|").collect::<String>());
    for r in rows {
        let _ = writeln!(s, "| {} |", r.join(" | "));
    }
    s
}

fn strings<const N: usize>(items: [&str; N]) -> Vec<String> {
    items.iter().map(|s| s.to_string()).collect()
}

fn opt_num(v: Option<f64>) -> String {
    v.map(fmt_num).unwrap_or_else(|| "–".into())
}

fn p_text(p: Option<f64>) -> String {
    match p {
        Some(p) if p < 0.001 => "<0.001".into(),
        Some(p) => format!("{p:.3}"),
        None => "–".into(),
    }
}

/// Code such as `A1D1C2B1` of `levels`, factors listed in `order`.
pub fn level_code(study: &Study, levels: &[u8], order: &[usize]) -> String {
    let l: Vec<usize> = levels.iter().map(|&x| x as usize).collect();
    study.level_code(&l, order)
}

/// The array with the level of every column and the mean of every response per row.
pub fn array_table(study: &Study, analysis: &Analysis) -> String {
    let array = study.design.array();
    let mut header = vec!["Run".to_string()];
    header.extend(analysis.column_labels.iter().cloned());
    header.extend(analysis.responses.iter().map(|r| r.name.clone()));
    let rows: Vec<Vec<String>> = (0..array.runs())
        .map(|r| {
            let mut row = vec![(r + 1).to_string()];
            row.extend(array.row(r).iter().map(|l| l.to_string()));
            row.extend(analysis.responses.iter().map(|a| opt_num(a.row_mean(r))));
            row
        })
        .collect();
    table(&header, &rows)
}

/// Level means `K`, range `R` and rank of every column of one response.
pub fn range_table(study: &Study, range: &RangeAnalysis) -> String {
    let levels = study.design.array().levels() as usize;
    let mut header = vec!["".to_string()];
    header.extend(range.columns.iter().map(|c| c.label.clone()));
    let mut rows = Vec::new();
    for l in 0..levels {
        let mut row = vec![format!("K{}", l + 1)];
        row.extend(range.columns.iter().map(|c| fmt_num(c.means[l])));
        rows.push(row);
    }
    let mut row = vec!["R".to_string()];
    row.extend(range.columns.iter().map(|c| fmt_num(c.range)));
    rows.push(row);
    let mut row = vec!["Rank".to_string()];
    row.extend(range.columns.iter().map(|c| {
        range
            .ranking
            .iter()
            .position(|e| e.columns.contains(&c.column))
            .map(|p| (p + 1).to_string())
            .unwrap_or_default()
    }));
    rows.push(row);
    table(&header, &rows)
}

/// Tie-in tables of one response, rows = levels of the second factor, columns = levels of
/// the first (as in the paper's Tables 3–6).
pub fn tie_in_tables(study: &Study, range: &RangeAnalysis) -> String {
    let names = study.design.factor_names();
    let mut s = String::new();
    for t in &range.tie_ins {
        let name = |i: usize| names.get(i).map(String::as_str).unwrap_or("?");
        let (a, b) = (name(t.first), name(t.second));
        let _ = writeln!(s, "**{} tie-in** (mean response)\n", t.label);
        let mut header = vec![t.label.clone()];
        header.extend((1..=t.means.len()).map(|l| format!("{a}{l}")));
        let rows: Vec<Vec<String>> = (0..t.means.len())
            .map(|lj| {
                let mut row = vec![format!("{b}{}", lj + 1)];
                row.extend(t.means.iter().map(|col| fmt_num(col[lj])));
                row
            })
            .collect();
        s.push_str(&table(&header, &rows));
        s.push('\n');
    }
    s
}

/// ANOVA table of one response.
pub fn anova_table(t: &AnovaTable) -> String {
    let header = strings([
        "Source",
        "DF",
        "SS",
        "MS",
        "F",
        "p",
        "Sig.",
        "Contribution %",
    ]);
    let mut rows: Vec<Vec<String>> = t
        .rows
        .iter()
        .chain(t.unassigned.iter())
        .map(|r| {
            vec![
                r.label.clone(),
                r.dof.to_string(),
                fmt_num(r.ss),
                fmt_num(r.ms),
                opt_num(r.f),
                p_text(r.p),
                r.mark.clone(),
                format!("{:.1}", r.contribution),
            ]
        })
        .collect();
    rows.push(vec![
        format!("Error ({})", t.error_sources),
        t.error.dof.to_string(),
        fmt_num(t.error.ss),
        fmt_num(t.error.ms),
        String::new(),
        String::new(),
        String::new(),
        format!("{:.1}", t.error.contribution),
    ]);
    rows.push(vec![
        "Total".into(),
        t.total_dof.to_string(),
        fmt_num(t.total_ss),
        String::new(),
        String::new(),
        String::new(),
        String::new(),
        "100.0".into(),
    ]);
    let mut s = table(&header, &rows);
    s.push_str("\nSignificance: *** p < 0.01, ** p < 0.05, * p < 0.1.\n");
    for n in &t.notes {
        let _ = writeln!(s, "\nNote: {n}.");
    }
    s
}

fn response_section(study: &Study, a: &ResponseAnalysis) -> String {
    let mut s = String::new();
    let response = study.responses.iter().find(|r| r.name == a.name);
    let metric = response.map(|r| r.metric.to_string()).unwrap_or_default();
    let unit = response
        .and_then(|r| r.unit.as_deref())
        .map(|u| format!(" [{u}]"))
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "## Response {} — {}{} ({} is better)\n",
        a.name,
        metric,
        unit,
        a.goal.as_str()
    );
    for n in &a.notes {
        let _ = writeln!(s, "Note: {n}.\n");
    }
    if let Some(range) = &a.range {
        let _ = writeln!(s, "### Range analysis\n");
        let _ = writeln!(s, "Grand mean {}.\n", fmt_num(range.grand_mean));
        s.push_str(&range_table(study, range));
        let order: Vec<String> = range.ranking.iter().map(|e| e.label.clone()).collect();
        let _ = writeln!(s, "\nOrder of influence (by R): {}.\n", order.join(", "));
        if !range.suspicious_empty.is_empty() {
            let cols: Vec<String> = range
                .suspicious_empty
                .iter()
                .map(|c| c.to_string())
                .collect();
            let _ = writeln!(
                s,
                "Warning: empty column(s) {} have a larger R than some effect: an effect not in the model may be present.\n",
                cols.join(", ")
            );
        }
        if !range.tie_ins.is_empty() {
            let _ = writeln!(s, "### Tie-in (collocation) tables\n");
            s.push_str(&tie_in_tables(study, range));
        }
        let _ = writeln!(s, "### Optimal levels\n");
        for step in &range.steps {
            let _ = writeln!(s, "- {step}");
        }
        let _ = writeln!(
            s,
            "\nOptimum for {}: **{}** (from main effects alone: {}).\n",
            a.name,
            level_code(study, &range.optimum, &range.optimum_order),
            level_code(study, &range.main_optimum, &range.optimum_order)
        );
    }
    if let Some(t) = &a.anova {
        let _ = writeln!(s, "### Analysis of variance\n");
        s.push_str(&anova_table(t));
        s.push('\n');
    }
    s
}

/// The comprehensive optimum with its vote table and rule.
pub fn comprehensive_section(study: &Study, analysis: &Analysis) -> String {
    let Some(c) = &analysis.comprehensive else {
        return "## Comprehensive optimum\n\nNot available: no response has a range analysis.\n"
            .into();
    };
    let mut s = String::from("## Comprehensive optimum\n\n");
    let _ = writeln!(
        s,
        "Comprehensive optimum: **{}**.\n\nRule: {}\n",
        level_code(study, &c.levels, &c.order),
        c.rule
    );
    let mut header = vec!["Response".to_string()];
    header.extend(
        study
            .factors
            .iter()
            .map(|f| format!("{} (level, weight)", f.name)),
    );
    let with_range: Vec<&ResponseAnalysis> = analysis
        .responses
        .iter()
        .filter(|r| r.range.is_some())
        .collect();
    let mut rows: Vec<Vec<String>> = with_range
        .iter()
        .zip(&c.weights)
        .map(|(a, w)| {
            let mut row = vec![a.name.clone()];
            if let Some(range) = &a.range {
                row.extend(
                    range
                        .optimum
                        .iter()
                        .zip(w)
                        .map(|(l, w)| format!("{l}, {w:.3}")),
                );
            }
            row
        })
        .collect();
    let mut row = vec!["Chosen".to_string()];
    row.extend(c.levels.iter().enumerate().map(|(f, l)| {
        if c.tie_broken.contains(&f) {
            format!("{l} (tie rule)")
        } else {
            l.to_string()
        }
    }));
    rows.push(row);
    s.push_str(&table(&header, &rows));
    s
}

/// Full Markdown report: study summary, array with responses, failed runs, per-response range
/// analysis, tie-in tables, optimum and ANOVA, and the comprehensive optimum.
pub fn markdown(study: &Study, analysis: &Analysis) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Orthogonal experiment: {}\n", study.name);
    let _ = writeln!(
        s,
        "Model `{}`, array {} with {} row(s) × {} repeat(s).\n",
        study.model.display(),
        analysis.array,
        study.rows(),
        study.repeats
    );
    let header = strings(["Factor", "Parameter", "Column", "Levels"]);
    let rows: Vec<Vec<String>> = study
        .factors
        .iter()
        .map(|f| {
            let unit = f
                .unit
                .as_deref()
                .map(|u| format!(" {u}"))
                .unwrap_or_default();
            let levels: Vec<String> = f
                .levels
                .iter()
                .enumerate()
                .map(|(i, v)| format!("{}: {v}{unit}", i + 1))
                .collect();
            vec![
                f.name.clone(),
                format!("`{}`", f.parameter),
                f.column.to_string(),
                levels.join(", "),
            ]
        })
        .collect();
    s.push_str(&table(&header, &rows));
    let inter: Vec<String> = study
        .design
        .effects()
        .iter()
        .filter(|e| matches!(e.kind, crate::arrays::EffectKind::Interaction(..)))
        .map(|e| {
            let cols: Vec<String> = e.columns.iter().map(|c| c.to_string()).collect();
            format!("{} (column {})", e.label, cols.join(", "))
        })
        .collect();
    if !inter.is_empty() {
        let _ = writeln!(s, "\nInteractions: {}.", inter.join(", "));
    }
    let empty: Vec<String> = study
        .design
        .empty_columns()
        .iter()
        .map(|c| c.to_string())
        .collect();
    if !empty.is_empty() {
        let _ = writeln!(s, "\nEmpty columns: {}.", empty.join(", "));
    }
    let _ = writeln!(s, "\n## Array and responses (row means)\n");
    s.push_str(&array_table(study, analysis));
    if !analysis.failed.is_empty() {
        let _ = writeln!(s, "\n## Failed runs\n");
        for f in &analysis.failed {
            let _ = writeln!(s, "- row {} repeat {}: {}", f.row, f.repeat, f.reason);
        }
    }
    s.push('\n');
    for a in &analysis.responses {
        s.push_str(&response_section(study, a));
    }
    s.push_str(&comprehensive_section(study, analysis));
    s
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Per-run CSV: `run` (array row), `repeat`, the factor levels, the parameter values, the
/// responses, `error` and `seconds`. [`crate::analyze_csv`] reads it back.
pub fn runs_csv(study: &Study, results: &StudyResults) -> String {
    let mut header = vec!["run".to_string(), "repeat".to_string()];
    header.extend(study.factors.iter().map(|f| format!("level_{}", f.name)));
    header.extend(study.factors.iter().map(|f| f.parameter.clone()));
    header.extend(study.responses.iter().map(|r| r.name.clone()));
    header.push("error".into());
    header.push("seconds".into());
    let mut s = header
        .iter()
        .map(|h| csv_field(h))
        .collect::<Vec<_>>()
        .join(",");
    s.push('\n');
    for run in &results.runs {
        let mut row = vec![run.plan.row.to_string(), run.plan.repeat.to_string()];
        row.extend(run.plan.levels.iter().map(|l| l.to_string()));
        row.extend(study.factors.iter().map(|f| {
            run.plan
                .params
                .iter()
                .find(|(k, _)| k == &f.parameter)
                .map(|(_, v)| format!("{v}"))
                .unwrap_or_default()
        }));
        row.extend(
            run.values
                .iter()
                .map(|v| v.map(|x| format!("{x}")).unwrap_or_default()),
        );
        row.push(csv_field(run.error.as_deref().unwrap_or("")));
        row.push(format!("{:.3}", run.seconds));
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// Analysis CSV in long form: one line per response and column with `K1..Kn`, `R`, the rank
/// and, when available, SS, DF, F and p of the column's effect.
pub fn analysis_csv(analysis: &Analysis) -> String {
    let levels = analysis
        .responses
        .iter()
        .find_map(|r| {
            r.range
                .as_ref()
                .and_then(|x| x.columns.first())
                .map(|c| c.means.len())
        })
        .unwrap_or(2);
    let mut s = String::from("response,column,label");
    for l in 1..=levels {
        let _ = write!(s, ",K{l}");
    }
    s.push_str(",R,rank,effect_ss,effect_dof,F,p\n");
    for a in &analysis.responses {
        let Some(range) = &a.range else { continue };
        for c in &range.columns {
            let rank = range
                .ranking
                .iter()
                .position(|e| e.columns.contains(&c.column))
                .map(|p| (p + 1).to_string())
                .unwrap_or_default();
            let mut line = format!(
                "{},{},{}",
                csv_field(&a.name),
                c.column,
                csv_field(&c.label)
            );
            for m in &c.means {
                let _ = write!(line, ",{m}");
            }
            let _ = write!(line, ",{},{rank}", c.range);
            let row = a
                .anova
                .as_ref()
                .and_then(|t| t.rows.iter().find(|r| r.columns.contains(&c.column)));
            match row {
                Some(r) => {
                    let _ = write!(
                        line,
                        ",{},{},{},{}",
                        r.ss,
                        r.dof,
                        r.f.map(|f| f.to_string()).unwrap_or_default(),
                        r.p.map(|p| p.to_string()).unwrap_or_default()
                    );
                }
                None => line.push_str(",,,,"),
            }
            s.push_str(&line);
            s.push('\n');
        }
    }
    s
}

/// The analysis as pretty-printed JSON.
pub fn analysis_json(analysis: &Analysis) -> Result<String, StudyError> {
    serde_json::to_string_pretty(analysis).map_err(|e| StudyError::Io(format!("JSON: {e}")))
}

/// Largest magnitude a main-effects axis reaches; level means beyond it are drawn at it.
const AXIS_LIMIT: f64 = 1e300;

/// The y range of a main-effects plot around the level means [lo, hi]: clamped to
/// ±[`AXIS_LIMIT`], padded by 10 %, and at least 1e-6 of its magnitude wide, so that the
/// range and its ticks stay finite (a mean of ±1e308 would otherwise hang the axis layout).
fn axis_range(lo: f64, hi: f64) -> (f64, f64) {
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return (0.0, 1.0);
    }
    let (lo, hi) = (
        lo.clamp(-AXIS_LIMIT, AXIS_LIMIT),
        hi.clamp(-AXIS_LIMIT, AXIS_LIMIT),
    );
    let pad = ((0.5 * hi - 0.5 * lo) * 0.2).max(hi.abs().max(lo.abs()).max(1e-12) * 1e-6);
    (lo - pad, hi + pad)
}

/// Main-effects plot of one response as SVG: one panel per factor with the level means and a
/// dashed line at the grand mean, all panels on the same scale.
pub fn main_effects_svg(study: &Study, response: &ResponseAnalysis) -> Result<String, StudyError> {
    use plotters::prelude::*;
    let range = response.range.as_ref().ok_or_else(|| {
        StudyError::Analysis(format!(
            "response '{}' has no range analysis",
            response.name
        ))
    })?;
    let nf = study.factors.len();
    let means: Vec<&[f64]> = study
        .factors
        .iter()
        .map(|f| {
            range
                .columns
                .get(f.column.wrapping_sub(1))
                .map(|c| c.means.as_slice())
                .ok_or_else(|| {
                    StudyError::Analysis(format!(
                        "the analysis of '{}' does not belong to this study",
                        response.name
                    ))
                })
        })
        .collect::<Result<_, _>>()?;
    let lo = means
        .iter()
        .flat_map(|m| m.iter())
        .copied()
        .fold(f64::INFINITY, f64::min);
    let hi = means
        .iter()
        .flat_map(|m| m.iter())
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let (y0, y1) = axis_range(lo, hi);
    let levels = study.design.array().levels() as usize;
    let width = (220 * nf as u32).max(320) + 60;
    register_font()?;
    let mut svg = String::new();
    let err = |e: &dyn std::fmt::Display| StudyError::Io(format!("SVG plot: {e}"));
    {
        let root = SVGBackend::with_string(&mut svg, (width, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let title = format!("Main effects: {} ({})", response.name, range.goal.as_str());
        let root = root
            .titled(&title, ("sans-serif", 18))
            .map_err(|e| err(&e))?;
        let panels = root.split_evenly((1, nf.max(1)));
        for (k, (panel, f)) in panels.iter().zip(&study.factors).enumerate() {
            let mut chart = ChartBuilder::on(panel)
                .margin(8)
                .caption(&f.name, ("sans-serif", 15))
                .x_label_area_size(28)
                .y_label_area_size(if k == 0 { 70 } else { 8 })
                .build_cartesian_2d(0.5f64..(levels as f64 + 0.5), y0..y1)
                .map_err(|e| err(&e))?;
            let x_fmt = |x: &f64| format!("{}{}", f.name, x.round() as i64);
            let y_fmt = |y: &f64| fmt_num(*y);
            let mut mesh = chart.configure_mesh();
            mesh.x_labels(levels)
                .x_label_formatter(&x_fmt)
                .disable_x_mesh()
                .y_labels(6)
                .y_label_formatter(&y_fmt);
            let y_desc = format!("mean of {}", response.name);
            if k == 0 {
                mesh.y_desc(y_desc.as_str());
            } else {
                mesh.disable_y_axis();
            }
            mesh.draw().map_err(|e| err(&e))?;
            let pts: Vec<(f64, f64)> = means[k]
                .iter()
                .enumerate()
                .map(|(l, &m)| (l as f64 + 1.0, m.clamp(-AXIS_LIMIT, AXIS_LIMIT)))
                .collect();
            let g = range.grand_mean.clamp(-AXIS_LIMIT, AXIS_LIMIT);
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.5, g), (levels as f64 + 0.5, g)],
                    6,
                    4,
                    ShapeStyle::from(&RGBColor(150, 150, 150)).stroke_width(1),
                ))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
                .map_err(|e| err(&e))?;
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, BLUE.filled())))
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

/// Writes `report.md`, `runs.csv` (when `results` is given), `analysis.csv`, `analysis.json`
/// and `main_effects_<response>.svg` into `dir` (created if needed); returns the paths.
pub fn write_all(
    dir: &Path,
    study: &Study,
    results: Option<&StudyResults>,
    analysis: &Analysis,
    extra_markdown: Option<&str>,
) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| StudyError::Io(format!("cannot create {}: {e}", dir.display())))?;
    let mut written = Vec::new();
    let mut put = |name: String, text: String| -> Result<(), StudyError> {
        let path = dir.join(name);
        std::fs::write(&path, text)
            .map_err(|e| StudyError::Io(format!("cannot write {}: {e}", path.display())))?;
        written.push(path);
        Ok(())
    };
    let mut md = markdown(study, analysis);
    if let Some(extra) = extra_markdown {
        md.push('\n');
        md.push_str(extra);
    }
    put("report.md".into(), md)?;
    if let Some(results) = results {
        put("runs.csv".into(), runs_csv(study, results))?;
    }
    put("analysis.csv".into(), analysis_csv(analysis))?;
    put("analysis.json".into(), analysis_json(analysis)?)?;
    for r in &analysis.responses {
        if r.range.is_some() {
            put(
                format!("main_effects_{}.svg", r.name),
                main_effects_svg(study, r)?,
            )?;
        }
    }
    Ok(written)
}

/// What the paper reports for one evaluation index.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperResponse {
    /// Index name in the paper.
    pub title: &'static str,
    /// Matching study metric.
    pub metric: Metric,
    /// Effects by decreasing R (section 3.3 text of the paper, Figures 15–18).
    pub ranking: &'static [&'static str],
    /// Per-response optimum from the tie-in tables (Tables 3–6, Table 12).
    pub optimum: &'static str,
    /// p values of A, B, C, D in the MIL ANOVA (Tables 8–11).
    pub anova_p: [f64; 4],
    /// Value of the baseline run (all clutches at 20 s, row 16) (Table 7).
    pub baseline: f64,
    /// Value of the comprehensive optimum A1D1C1B2 (Table 7).
    pub optimum_value: f64,
    /// Multiplier for display (100 for the velocity drop, shown in %).
    pub display_scale: f64,
    /// Display unit.
    pub unit: &'static str,
}

/// The paper's findings (Zhu et al., Appl. Sci. 2024, 14, 4914), transcribed from its text
/// and Tables 3–12. Factors: A = C1, B = C2, C = C4, D = C5; level 1 = 19.5 s, level 2 = 20 s.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperReference {
    /// The four evaluation indices δ, γ, J, t.
    pub responses: Vec<PaperResponse>,
    /// Comprehensive optimum (section 3.3, abstract, Table 7).
    pub comprehensive: &'static str,
    /// The optimum as the conclusion describes it in words (C1, C2, C4 early, C5 on time).
    pub conclusion: &'static str,
}

/// The paper's findings as a [`PaperReference`].
pub fn paper_reference() -> PaperReference {
    PaperReference {
        responses: vec![
            PaperResponse {
                title: "velocity drop δ",
                metric: Metric::VelocityDrop,
                ranking: &["A×D", "C×D", "B×C", "C", "A×C", "A", "B×D", "B", "A×B", "D"],
                optimum: "A1D1C2B1",
                anova_p: [0.005, 0.483, 0.716, 0.088],
                baseline: 0.17647,
                optimum_value: 0.06591,
                display_scale: 100.0,
                unit: "%",
            },
            PaperResponse {
                title: "dynamic load coefficient γ",
                metric: Metric::DynamicLoadCoefficient,
                ranking: &["A×D", "C×D", "B×C", "C", "A×C", "B", "B×D", "A×B", "D", "A"],
                optimum: "A2D2C1B2",
                anova_p: [0.004, 0.460, 0.514, 0.008],
                baseline: 2.743,
                optimum_value: 1.857,
                display_scale: 1.0,
                unit: "",
            },
            PaperResponse {
                title: "impact strength J",
                metric: Metric::ImpactStrength,
                ranking: &["C×D", "C", "A×D", "B×C", "A×C", "A", "B×D", "B", "D", "A×B"],
                optimum: "C1D2A2B2",
                anova_p: [0.349, 0.846, 0.040, 0.098],
                baseline: 14.125,
                optimum_value: 5.67,
                display_scale: 1.0,
                unit: " m/s³",
            },
            PaperResponse {
                title: "switching time t",
                metric: Metric::SwitchingTime,
                ranking: &["A×D", "A", "A×C", "B×D", "D", "A×B", "B×C", "C×D"],
                optimum: "A1D1C1B1",
                anova_p: [0.092, 0.719, 0.593, 0.337],
                baseline: 2.13,
                optimum_value: 1.71,
                display_scale: 1.0,
                unit: " s",
            },
        ],
        comprehensive: "A1D1C1B2",
        conclusion: "A1B1C1D2",
    }
}

/// Parses a code such as `A1D1C2B1` into factor name → level for the study's factor names.
fn parse_code(code: &str, names: &[String]) -> Vec<(String, u8)> {
    let mut out = Vec::new();
    let mut rest = code;
    while !rest.is_empty() {
        let Some(name) = names
            .iter()
            .filter(|n| rest.starts_with(n.as_str()))
            .max_by_key(|n| n.len())
        else {
            break;
        };
        let tail = &rest[name.len()..];
        let digits: String = tail.chars().take_while(char::is_ascii_digit).collect();
        let Ok(level) = digits.parse::<u8>() else {
            break;
        };
        out.push((name.clone(), level));
        rest = &tail[digits.len()..];
    }
    out
}

/// Why the study ranks effects differently: where each of the paper's `effects` stands in the
/// study's ranking, with its range, against the study's first.
fn ranking_why(effects: &[&str], range: &RangeAnalysis) -> String {
    let study: Vec<String> = range.ranking.iter().map(|e| canonical(&e.label)).collect();
    let places: Vec<String> = effects
        .iter()
        .map(|p| match study.iter().position(|e| *e == canonical(p)) {
            Some(k) => format!(
                "{p} is {} of {} (R = {})",
                ordinal(k + 1),
                study.len(),
                fmt_num(range.ranking[k].range)
            ),
            None => format!("{p} is not an effect of the study"),
        })
        .collect();
    match range.ranking.first() {
        Some(top) => format!(
            " Why: here {}, against {} first (R = {}).",
            places.join(", "),
            top.label,
            fmt_num(top.range)
        ),
        None => String::new(),
    }
}

/// Why the study's optimum differs from the paper's: how the paper's combination and the
/// study's do among the array's rows.
fn optimum_why(
    study: &Study,
    a: &ResponseAnalysis,
    paper: &[(String, u8)],
    own: &[(String, u8)],
    show: &dyn Fn(f64) -> String,
) -> String {
    let means: Vec<f64> = (0..study.rows()).filter_map(|r| a.row_mean(r)).collect();
    let place = |levels: &[(String, u8)]| -> Option<String> {
        let r = row_with(study, levels)?;
        let v = a.row_mean(r)?;
        let better = means.iter().filter(|&&m| a.goal.better(m, v)).count();
        Some(format!(
            "row {} ({}, {} of {} rows)",
            r + 1,
            show(v),
            ordinal(better + 1),
            means.len()
        ))
    };
    match (place(paper), place(own)) {
        (Some(p), Some(o)) => format!(" Why: the paper's optimum is {p} here, the study's {o}."),
        (Some(p), None) => format!(" Why: the paper's optimum is {p} here."),
        _ => String::new(),
    }
}

/// `1st`, `2nd`, `3rd`, `4th`, ...
fn ordinal(n: usize) -> String {
    let suffix = match (n % 10, n % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{n}{suffix}")
}

/// Normalises an effect label so that `D×A` and `A×D` compare equal.
fn canonical(label: &str) -> String {
    let mut parts: Vec<&str> = label.split('×').collect();
    parts.sort_unstable();
    parts.join("×")
}

/// Kendall's tau-a between two orderings over their common items (`None` with fewer than 2).
fn kendall_tau(a: &[String], b: &[String]) -> Option<f64> {
    let common: Vec<&String> = a.iter().filter(|x| b.contains(x)).collect();
    if common.len() < 2 {
        return None;
    }
    let pos = |list: &[String], x: &String| list.iter().position(|y| y == x).unwrap_or(0) as i64;
    let mut score = 0i64;
    let mut pairs = 0i64;
    for i in 0..common.len() {
        for j in (i + 1)..common.len() {
            let da = pos(a, common[i]) - pos(a, common[j]);
            let db = pos(b, common[i]) - pos(b, common[j]);
            score += (da * db).signum();
            pairs += 1;
        }
    }
    Some(score as f64 / pairs as f64)
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "**agrees**"
    } else {
        "**disagrees**"
    }
}

/// Row (0-based) of the array whose factor levels equal `levels` (factor name → level).
fn row_with(study: &Study, levels: &[(String, u8)]) -> Option<usize> {
    if levels.len() != study.factors.len() {
        return None;
    }
    (0..study.rows()).find(|&r| {
        levels.iter().all(|(name, l)| {
            study
                .design
                .factor_index(name)
                .and_then(|f| study.design.factor_level(r, f))
                == Some(*l)
        })
    })
}

/// The "comparison with the paper" section. Responses are matched to the paper's indices by
/// metric; factors by name (the study must call them A, B, C, D for factor items to compare).
/// Every item is stated as agreeing or disagreeing, with the numbers.
pub fn paper_comparison(study: &Study, analysis: &Analysis, paper: &PaperReference) -> String {
    let names = study.design.factor_names().to_vec();
    let mut s = String::from("## Comparison with the paper\n\n");
    s.push_str(
        "Paper: Zhu et al., Appl. Sci. 2024, 14, 4914 (factors A = C1, B = C2, C = C4, D = C5; level 1 = 19.5 s, level 2 = 20 s). \
The paper's rankings and per-index optima come from its simulation range analysis (section 3.3, Tables 3–6); its significance \
marks come from an ANOVA of MIL tests with main effects only (Tables 8–11), so that item compares like with unlike in model and data.\n\n",
    );
    let missing: Vec<&str> = ["A", "B", "C", "D"]
        .into_iter()
        .filter(|n| !names.iter().any(|m| m == n))
        .collect();
    if !missing.is_empty() {
        let _ = writeln!(
            s,
            "The study has no factor named {}: factor-level items below cannot all be compared.\n",
            missing.join(", ")
        );
    }
    // Two tallies: items that compare the study with the paper's simulation (sections 3.3,
    // Tables 3-7) and items that compare it with the paper's MIL tests (Tables 8-11).
    let mut sim = Tally::default();
    let mut mil = Tally::default();
    let baseline_row = row_with(
        study,
        &names.iter().map(|n| (n.clone(), 2u8)).collect::<Vec<_>>(),
    );
    let paper_opt = parse_code(paper.comprehensive, &names);
    let optimum_row = row_with(study, &paper_opt);
    for pr in &paper.responses {
        let found = study
            .responses
            .iter()
            .find(|r| r.metric == pr.metric)
            .and_then(|r| analysis.responses.iter().find(|a| a.name == r.name));
        let Some(a) = found else {
            let _ = writeln!(
                s,
                "### {}\n\nNot compared: the study has no response with metric `{}`.\n",
                pr.title, pr.metric
            );
            continue;
        };
        let _ = writeln!(s, "### {} (response `{}`)\n", pr.title, a.name);
        let unit = pr.unit;
        let show = |v: f64| format!("{}{unit}", fmt_num(v * pr.display_scale));
        if let Some(range) = &a.range {
            let paper_rank: Vec<String> = pr.ranking.iter().map(|l| canonical(l)).collect();
            let study_rank: Vec<String> =
                range.ranking.iter().map(|e| canonical(&e.label)).collect();
            let top_ok = study_rank.first() == paper_rank.first();
            let _ = writeln!(
                s,
                "- Most influential effect: paper {}, study {} — {}.{}",
                pr.ranking[0],
                range
                    .ranking
                    .first()
                    .map(|e| e.label.as_str())
                    .unwrap_or("–"),
                sim.count(top_ok),
                if top_ok {
                    String::new()
                } else {
                    ranking_why(&pr.ranking[..1], range)
                }
            );
            let mut p3: Vec<String> = paper_rank.iter().take(3).cloned().collect();
            let mut s3: Vec<String> = study_rank.iter().take(3).cloned().collect();
            p3.sort();
            s3.sort();
            let tau = kendall_tau(&paper_rank, &study_rank);
            let three_ok = p3 == s3;
            let _ = writeln!(
                s,
                "- Three most influential effects: paper {{{}}}, study {{{}}} — {}. Full study order: {}; rank correlation with the paper's order (Kendall τ over common effects): {}.{}",
                p3.join(", "),
                s3.join(", "),
                sim.count(three_ok),
                range.ranking.iter().map(|e| e.label.clone()).collect::<Vec<_>>().join(", "),
                tau.map(|t| format!("{t:.2}")).unwrap_or_else(|| "–".into()),
                if three_ok {
                    String::new()
                } else {
                    ranking_why(&pr.ranking[..pr.ranking.len().min(3)], range)
                }
            );
            let paper_levels = parse_code(pr.optimum, &names);
            let same = paper_levels
                .iter()
                .filter(|(n, l)| {
                    study
                        .design
                        .factor_index(n)
                        .and_then(|f| range.optimum.get(f))
                        == Some(l)
                })
                .count();
            let code = level_code(study, &range.optimum, &range.optimum_order);
            let optimum_ok = same == 4 && paper_levels.len() == 4;
            let study_levels: Vec<(String, u8)> = names
                .iter()
                .cloned()
                .zip(range.optimum.iter().copied())
                .collect();
            let _ = writeln!(
                s,
                "- Optimum for this index: paper {}, study {} ({} of {} factor levels equal) — {}.{}",
                pr.optimum,
                code,
                same,
                paper_levels.len().max(4),
                sim.count(optimum_ok),
                if optimum_ok {
                    String::new()
                } else {
                    optimum_why(study, a, &paper_levels, &study_levels, &show)
                }
            );
        } else {
            let _ = writeln!(s, "- No range analysis in the study (see its notes): ranking and optimum not compared.");
        }
        let testable = a
            .anova
            .as_ref()
            .filter(|t| t.rows.iter().any(|r| r.p.is_some()));
        if a.anova.is_some() && testable.is_none() {
            let _ = writeln!(
                s,
                "- Factor significance: not compared — the study's ANOVA has no usable error term (see its notes)."
            );
        }
        if let Some(t) = testable {
            let mut paper_sig = Vec::new();
            let mut study_sig = Vec::new();
            for (i, n) in ["A", "B", "C", "D"].iter().enumerate() {
                if pr.anova_p[i] < 0.1 {
                    paper_sig.push(*n);
                }
                if t.rows
                    .iter()
                    .any(|r| r.label == *n && r.p.is_some_and(|p| p < 0.1))
                {
                    study_sig.push(*n);
                }
            }
            let detail: Vec<String> = ["A", "B", "C", "D"]
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    let sp = t.rows.iter().find(|r| r.label == *n).and_then(|r| r.p);
                    format!(
                        "{n}: paper p = {:.3}, study p = {}",
                        pr.anova_p[i],
                        p_text(sp)
                    )
                })
                .collect();
            let sig_ok = paper_sig == study_sig;
            let _ = writeln!(
                s,
                "- Factors significant at p < 0.1 (paper: MIL tests, Tables 8–11): paper {{{}}}, study {{{}}} — {} ({}).{}",
                paper_sig.join(", "),
                study_sig.join(", "),
                mil.count(sig_ok),
                detail.join("; "),
                if sig_ok {
                    ""
                } else {
                    " Why: the paper's p values come from an ANOVA of its MIL tests (its model run as a DLL on an NI VeriStand test cabinet), the study's from its own simulation runs."
                }
            );
        }
        for (what, row, paper_value) in [
            ("Baseline (all clutches at 20 s)", baseline_row, pr.baseline),
            ("Paper optimum A1D1C1B2", optimum_row, pr.optimum_value),
        ] {
            match row.and_then(|r| a.row_mean(r).map(|v| (r, v))) {
                Some((r, v)) => {
                    let dev = (v - paper_value) / paper_value;
                    let _ = writeln!(
                        s,
                        "- {what} (row {}): paper {}, study {} ({:+.1} %) — {} (criterion: within ±10 %).",
                        r + 1,
                        show(paper_value),
                        show(v),
                        dev * 100.0,
                        sim.count(dev.abs() <= 0.10)
                    );
                }
                None => {
                    let _ = writeln!(
                        s,
                        "- {what}: not in the study's array or no result — not compared."
                    );
                }
            }
        }
        if let (Some(b), Some(o)) = (
            baseline_row.and_then(|r| a.row_mean(r)),
            optimum_row.and_then(|r| a.row_mean(r)),
        ) {
            let paper_gain = (pr.baseline - pr.optimum_value) / pr.baseline * 100.0;
            let study_gain = if b != 0.0 {
                (b - o) / b * 100.0
            } else {
                f64::NAN
            };
            let _ = writeln!(
                s,
                "- Improvement of A1D1C1B2 over the baseline: paper {paper_gain:.1} %, study {study_gain:.1} % — {} (criterion: same sign; a change under {NO_CHANGE} % is no change and agrees with no sign).",
                sim.count(same_sign(study_gain, paper_gain))
            );
        }
        s.push('\n');
    }
    if let Some(c) = &analysis.comprehensive {
        let code = level_code(study, &c.levels, &c.order);
        let same = paper_opt
            .iter()
            .filter(|(n, l)| study.design.factor_index(n).and_then(|f| c.levels.get(f)) == Some(l))
            .count();
        let _ = writeln!(
            s,
            "### Comprehensive optimum\n\n- Paper {}, study {} ({same} of 4 factor levels equal) — {}. The study applies its own stated rule (see the comprehensive optimum section); the paper does not state its rule.\n",
            paper.comprehensive,
            code,
            sim.count(same == 4 && paper_opt.len() == 4)
        );
    }
    s.push_str(&conclusion_section(study, analysis, paper, baseline_row));
    let _ = writeln!(
        s,
        "Summary: the study agrees with the paper on {} of {} compared items: {} of {} simulation items (section 3.3, Tables 3–7) and {} of {} MIL-significance items (Tables 8–11).",
        sim.agree + mil.agree,
        sim.total + mil.total,
        sim.agree,
        sim.total,
        mil.agree,
        mil.total
    );
    s
}

/// Relative change (percent of the baseline) below which an improvement counts as none.
const NO_CHANGE: f64 = 0.5;

/// Whether two improvements (in percent) have the same sign; a change smaller than
/// [`NO_CHANGE`] has no sign, so it agrees with neither a gain nor a loss.
fn same_sign(study: f64, paper: f64) -> bool {
    study.is_finite()
        && study.abs() >= NO_CHANGE
        && paper.abs() >= NO_CHANGE
        && (study > 0.0) == (paper > 0.0)
}

/// Counts compared items and the agreeing ones.
#[derive(Default)]
struct Tally {
    agree: usize,
    total: usize,
}

impl Tally {
    /// Counts one item and returns its verdict text.
    fn count(&mut self, ok: bool) -> &'static str {
        self.total += 1;
        if ok {
            self.agree += 1;
        }
        verdict(ok)
    }
}

/// The paper's conclusion names a different comprehensive optimum from its section 3.3 and
/// abstract; this section says so and shows the study's results for both against the
/// baseline (not part of the tallies).
fn conclusion_section(
    study: &Study,
    analysis: &Analysis,
    paper: &PaperReference,
    baseline_row: Option<usize>,
) -> String {
    let names = study.design.factor_names().to_vec();
    let mut s = format!(
        "### The paper's two optima

Section 3.3 and the abstract give {} as the comprehensive optimum (C1, C4, C5 at 19.5 s, C2 at 20 s), which Table 7's values belong to; the conclusion describes it as \"C1, C2 and C4 0.5 s ahead, C5 on time\", which is {}. The paper contradicts itself; the study's values for both (not counted above):\n\n",
        paper.comprehensive, paper.conclusion
    );
    let header: Vec<String> = std::iter::once("response".to_string())
        .chain(
            [paper.comprehensive, paper.conclusion]
                .iter()
                .map(|c| format!("{c} (change from baseline)")),
        )
        .collect();
    let mut rows = Vec::new();
    for a in &analysis.responses {
        let base = baseline_row.and_then(|r| a.row_mean(r));
        let mut row = vec![a.name.clone()];
        for code in [paper.comprehensive, paper.conclusion] {
            let v = row_with(study, &parse_code(code, &names)).and_then(|r| a.row_mean(r));
            row.push(match (v, base) {
                (Some(v), Some(b)) if b != 0.0 => {
                    format!("{} ({:+.1} %)", fmt_num(v), (v - b) / b * 100.0)
                }
                (Some(v), _) => fmt_num(v),
                _ => "–".into(),
            });
        }
        rows.push(row);
    }
    s.push_str(&table(&header, &rows));
    s.push('\n');
    s
}

/// The font used for plot text: DejaVu Sans, shipped with the runtime crate (Bitstream Vera
/// licence, see runtime/assets/fonts). plotters measures text with it even for SVG output.
static FONT: &[u8] = include_bytes!("../../runtime/assets/fonts/DejaVuSans.ttf");

/// Registers the font as `sans-serif` (once per process).
fn register_font() -> Result<(), StudyError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, FONT)
            .is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(StudyError::Io(
            "SVG plot: the embedded font is invalid".into(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_change_has_no_sign() {
        assert!(same_sign(20.0, 62.7));
        assert!(same_sign(-3.0, -1.0));
        assert!(!same_sign(-20.0, 62.7));
        // a zero (or round-off) improvement agrees with neither a gain nor a loss
        assert!(!same_sign(0.0, 62.7));
        assert!(!same_sign(0.01, 62.7));
        assert!(!same_sign(-0.0, -5.0));
        assert!(!same_sign(f64::NAN, 5.0));
    }
}
