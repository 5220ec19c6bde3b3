//! Trajectory plots of a [`SimResult`] as SVG or PNG, drawn with plotters.
//!
//! Contract: [`plot_figure`] draws a [`Figure`]: panels stacked under a title (two columns of
//! panels from five panels on), each panel overlaying one or more columns in distinct colours
//! over the same time range (the whole run, or [`Figure::window`]). Every panel has the axis
//! labels `time [s]` and `name [unit]` (several columns with one unit: `[unit]`), a grid,
//! tick labels in engineering notation (`20e6`, `-150e-9`, plain between 0.001 and 99999,
//! no trailing zeros)
//! and a legend in a band right of the data, never over it. The format follows the file
//! extension (`.svg` or `.png`, case-insensitive). Text is set in DejaVu Sans, embedded in the
//! binary (runtime/assets/fonts, Bitstream Vera licence), so PNG output needs no system font.
//! The file is written atomically. Both rows of an event instant are drawn, so jumps appear
//! as vertical segments. Values that are not finite leave a gap in the line; finite values
//! beyond ±[`CLAMP`] are drawn at ±[`CLAMP`], so that no range overflows (a signal of ±1e308
//! plots and does not hang the axis computation).

use crate::output::write_atomic;
use crate::result::SimResult;
use image::ImageEncoder;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::io::Write;
use std::path::Path;
use std::sync::OnceLock;

/// The embedded font.
static FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");

/// Width of one column of panels, pixels.
const WIDTH: u32 = 1000;
/// Height of one panel, pixels.
const PANEL_HEIGHT: u32 = 260;
/// Height of the title band, pixels.
const TITLE_HEIGHT: u32 = 40;
/// Width of the legend band right of each panel's data, pixels.
const LEGEND_WIDTH: u32 = 250;
/// Panels from which the figure uses two columns of panels.
const TWO_COLUMNS_FROM: usize = 5;

/// Largest magnitude drawn; larger finite values are drawn at this limit.
pub const CLAMP: f64 = 1e300;

/// What to draw: the panels, each a list of column indices overlaid, and the time window.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Figure {
    /// Title above the panels.
    pub title: String,
    /// Panels from top to bottom; each lists the columns (indices into `result.columns`) it
    /// overlays, in legend order.
    pub panels: Vec<Vec<usize>>,
    /// Time range drawn, `(from, to)`; `None`: the whole run.
    pub window: Option<(f64, f64)>,
}

/// Plots the `columns` of `result` one panel each to `path` (`.svg` or `.png`) with the given
/// title.
pub fn plot(result: &SimResult, columns: &[usize], path: &Path, title: &str) -> Result<(), String> {
    let figure = Figure {
        title: title.to_string(),
        panels: columns.iter().map(|&c| vec![c]).collect(),
        window: None,
    };
    plot_figure(result, &figure, path)
}

/// Draws `figure` of `result` to `path` (`.svg` or `.png`).
pub fn plot_figure(result: &SimResult, figure: &Figure, path: &Path) -> Result<(), String> {
    if figure.panels.is_empty() || figure.panels.iter().any(Vec::is_empty) {
        return Err("plot: no variables selected".to_string());
    }
    let all = figure.panels.iter().flatten();
    if let Some(&c) = all.clone().find(|&&c| c >= result.columns.len()) {
        return Err(format!("plot: column index {c} out of range"));
    }
    if result.time.is_empty() || result.time.len() != result.data.len() {
        return Err("plot: the result has no rows (or rows and times differ)".to_string());
    }
    if let Some(r) = result
        .data
        .iter()
        .position(|row| all.clone().any(|&c| c >= row.len()))
    {
        return Err(format!("plot: row {r} is shorter than the column list"));
    }
    let window = time_window(result, figure.window)?;
    register_font()?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let n = figure.panels.len();
    let grid_cols = if n >= TWO_COLUMNS_FROM { 2 } else { 1 };
    let grid_rows = n.div_ceil(grid_cols) as u32;
    let size = (
        WIDTH * grid_cols as u32,
        TITLE_HEIGHT + PANEL_HEIGHT * grid_rows,
    );
    let fail = |e: std::io::Error| format!("plot: cannot write `{}`: {e}", path.display());
    let layout = Layout {
        window,
        grid: (grid_rows as usize, grid_cols),
    };
    match ext.as_deref() {
        Some("svg") => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(&root, result, figure, &layout)?;
            }
            write_atomic(path, |w| w.write_all(svg.as_bytes())).map_err(fail)
        }
        Some("png") => {
            let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
                draw(&root, result, figure, &layout)?;
            }
            write_atomic(path, |w| {
                image::codecs::png::PngEncoder::new(w)
                    .write_image(&pixels, size.0, size.1, image::ColorType::Rgb8)
                    .map_err(std::io::Error::other)
            })
            .map_err(fail)
        }
        _ => Err(format!(
            "plot: `{}` must end in .svg or .png",
            path.display()
        )),
    }
}

/// The time range to draw: the window (checked against the run), else the run's range.
fn time_window(result: &SimResult, window: Option<(f64, f64)>) -> Result<(f64, f64), String> {
    let (first, last) = (result.time[0], result.time[result.time.len() - 1]);
    match window {
        None => Ok(safe_range(first, last, 0.0)),
        Some((a, b)) => {
            if !(a.is_finite() && b.is_finite() && a < b) {
                return Err(format!(
                    "plot: the window {a}:{b} must be two finite times, the first before the second"
                ));
            }
            if b < first || a > last {
                return Err(format!(
                    "plot: the window {a}:{b} lies outside the run ({first} to {last} s)"
                ));
            }
            Ok((a, b))
        }
    }
}

/// Where the panels go: the time range and the grid (rows, columns) of panels.
struct Layout {
    window: (f64, f64),
    grid: (usize, usize),
}

/// Line colours, cycled over the columns of a panel (dark enough to read on white).
const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 23, 23),
];

/// Registers the embedded font as `sans-serif` (once per process).
fn register_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| "plot: the embedded font is invalid".to_string())
    })
    .clone()
}

/// The y-axis label of a panel: `name [unit]` for one column; `[unit]` for several columns
/// of one unit; nothing when their units differ (the legend names them).
fn panel_label(result: &SimResult, columns: &[usize]) -> String {
    if let [c] = columns {
        return result.columns[*c].label();
    }
    let unit = |c: usize| result.columns[c].unit.as_deref().unwrap_or("");
    let first = unit(columns[0]);
    if !first.is_empty() && columns.iter().all(|&c| unit(c) == first) {
        format!("[{first}]")
    } else {
        String::new()
    }
}

/// Draws the title and the panels on `root` and presents it.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    result: &SimResult,
    figure: &Figure,
    layout: &Layout,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("plot: {e}");
    root.fill(&WHITE).map_err(err)?;
    let body = root
        .titled(&figure.title, ("sans-serif", 22).into_font())
        .map_err(err)?;
    let cells = body.split_evenly(layout.grid);
    let (t0, t1) = layout.window;
    let units_differ = |cols: &[usize]| panel_label(result, cols).is_empty() && cols.len() > 1;
    for (cell, columns) in cells.iter().zip(&figure.panels) {
        let (w, _) = cell.dim_in_pixel();
        let (plot_area, legend_area) = cell.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        // the rows inside the window, with the neighbours just outside so lines reach the frame
        let first = result.time.partition_point(|&t| t < t0).saturating_sub(1);
        let last = (result.time.partition_point(|&t| t <= t1) + 1).min(result.time.len());
        let series: Vec<Vec<Vec<(f64, f64)>>> = columns
            .iter()
            .map(|&c| segments(&result.time[first..last], &result.data[first..last], c))
            .collect();
        let in_window = series
            .iter()
            .flatten()
            .flatten()
            .filter(|p| p.0 >= t0 && p.0 <= t1)
            .map(|p| p.1);
        let (lo, hi) = in_window.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        let (y0, y1) = if lo > hi {
            (0.0, 1.0)
        } else {
            safe_range(lo, hi, 0.05)
        };
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(10)
            .margin_right(4)
            .x_label_area_size(40)
            .y_label_area_size(88)
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(err)?;
        let x_step = nice_step(t1 - t0, 10);
        let y_step = nice_step(y1 - y0, 6);
        let y_scale = y0.abs().max(y1.abs());
        let x_fmt = |x: &f64| engineering(*x, x_step, t0.abs().max(t1.abs()));
        let y_fmt = |y: &f64| engineering(*y, y_step, y_scale);
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(panel_label(result, columns))
            .x_labels(10)
            .y_labels(6)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .label_style(("sans-serif", 13).into_font())
            .axis_desc_style(("sans-serif", 15).into_font())
            .draw()
            .map_err(err)?;
        let plotting = chart.plotting_area().clone();
        for (k, segs) in series.into_iter().enumerate() {
            let color = COLORS[k % COLORS.len()];
            for seg in segs {
                let clipped = seg.into_iter().map(|(t, y)| (t.clamp(t0, t1), y));
                plotting
                    .draw(&PathElement::new(
                        clipped.collect::<Vec<_>>(),
                        color.stroke_width(2),
                    ))
                    .map_err(err)?;
            }
        }
        // legend band: a line sample and the name of each column, top to bottom
        let show_units = units_differ(columns);
        for (k, &c) in columns.iter().enumerate() {
            let col = &result.columns[c];
            let y = 16 + 22 * k as i32;
            let color = COLORS[k % COLORS.len()];
            legend_area
                .draw(&PathElement::new(
                    vec![(6, y), (30, y)],
                    color.stroke_width(3),
                ))
                .map_err(err)?;
            let text = if show_units {
                col.label()
            } else {
                col.name.clone()
            };
            legend_area
                .draw(&Text::new(
                    shorten(&text, 30),
                    (36, y - 7),
                    ("sans-serif", 13).into_font(),
                ))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

/// The points of column `c` over `time`, split at values that are not finite; finite values
/// are clamped to ±[`CLAMP`].
fn segments(time: &[f64], data: &[Vec<f64>], c: usize) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for (&t, row) in time.iter().zip(data) {
        let y = row[c];
        if t.is_finite() && y.is_finite() {
            out.last_mut()
                .expect("never empty")
                .push((t, y.clamp(-CLAMP, CLAMP)));
        } else if out.last().is_some_and(|s| !s.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|s| !s.is_empty());
    out
}

/// A name cut to `n` characters with an ellipsis in the middle, so both ends stay readable.
fn shorten(s: &str, n: usize) -> String {
    let chars: Vec<char> = s.chars().collect();
    if chars.len() <= n {
        return s.to_string();
    }
    let head = (n - 1) / 2;
    let tail = n - 1 - head;
    let mut out: String = chars[..head].iter().collect();
    out.push('…');
    out.extend(&chars[chars.len() - tail..]);
    out
}

/// An axis range around [lo, hi] that plotters can divide into ticks: both ends within
/// ±[`CLAMP`], widened by the fraction `pad` of its width, and at least 1e-9 of its magnitude
/// wide (a constant signal gets ±5 %, or ±1 around zero).
pub fn safe_range(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    let (lo, hi) = (lo.clamp(-CLAMP, CLAMP), hi.clamp(-CLAMP, CLAMP));
    let magnitude = lo.abs().max(hi.abs());
    let min_width = 1e-9 * magnitude;
    if hi - lo <= min_width {
        let d = if magnitude == 0.0 {
            1.0
        } else {
            0.05 * magnitude
        };
        let mid = 0.5 * lo + 0.5 * hi;
        return (mid - d, mid + d);
    }
    // halves first, so that the padded width stays finite near the clamp
    let d = pad * (0.5 * hi - 0.5 * lo) * 2.0;
    (lo - d, hi + d)
}

/// A round tick spacing (1, 2 or 5 × 10^k) giving about `n` ticks over `width`.
fn nice_step(width: f64, n: usize) -> f64 {
    let raw = (width / n as f64).abs();
    if !raw.is_finite() || raw == 0.0 {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let nice = if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * p
}

/// A tick label in engineering notation: plain decimals while the axis' largest magnitude
/// `scale` lies in [0.001, 1e5), else a mantissa and an exponent that is a multiple of 3
/// (`20e6`, `-150e-9`); the fewest decimals that show the tick exactly at the resolution of
/// the tick spacing `step`.
pub fn engineering(v: f64, step: f64, scale: f64) -> String {
    let exponent = if scale == 0.0 || (1e-3..1e5).contains(&scale) {
        0
    } else {
        (scale.log10() / 3.0).floor() as i32 * 3
    };
    let unit = 10f64.powi(exponent);
    let (m, s) = (v / unit, step / unit);
    // the fewest decimals that show the tick exactly at the resolution of the spacing (a tick
    // of 12.5 on a spacing of 2.5 or 5 keeps its decimal)
    let resolution = if s > 0.0 && s.is_finite() {
        1e-6 * s
    } else {
        1e-6
    };
    let decimals = (0..12)
        .find(|&d| {
            let p = 10f64.powi(d);
            ((m * p).round() / p - m).abs() <= resolution
        })
        .unwrap_or(12) as usize;
    // a tick at zero of a rounded axis reads `0`, not `-0` or `0.000e6`
    if m.abs() < 0.5 * s || m == 0.0 {
        return "0".to_string();
    }
    let mut text = format!("{m:.decimals$}");
    // plotters may place fewer ticks than `step` assumes: `32.0` reads `32`
    if text.contains('.') {
        text.truncate(text.trim_end_matches('0').trim_end_matches('.').len());
    }
    if exponent == 0 {
        text
    } else {
        format!("{text}e{exponent}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn engineering_ticks() {
        assert_eq!(engineering(20_000_000.0, 5e6, 2e7), "20e6");
        assert_eq!(engineering(2_500_000.0, 5e5, 2e7), "2.5e6");
        assert_eq!(engineering(0.0015, 5e-4, 0.002), "0.0015");
        assert_eq!(engineering(0.0006, 2e-4, 0.0008), "600e-6");
        assert_eq!(engineering(-1.5e-7, 5e-8, 2e-7), "-150e-9");
        assert_eq!(engineering(12.5, 2.5, 100.0), "12.5");
        assert_eq!(engineering(100.0, 20.0, 100.0), "100");
        assert_eq!(engineering(-1e-17, 0.5, 3.0), "0");
        assert_eq!(engineering(0.0, 5e5, 3e6), "0");
        assert_eq!(engineering(32.0, 1.0, 34.0), "32");
    }

    #[test]
    fn ranges_stay_finite_and_wide_enough() {
        for (lo, hi) in [
            (-1e308, 1e308),
            (f64::MAX, f64::MAX),
            (1e16, 1e16 + 2.0),
            (0.0, 0.0),
            (-5.0, 3.0),
        ] {
            let (a, b) = safe_range(lo, hi, 0.05);
            assert!(
                a.is_finite() && b.is_finite() && a < b,
                "{lo} {hi}: {a} {b}"
            );
            assert!(b - a >= 1e-9 * a.abs().max(b.abs()), "{lo} {hi}");
            assert!((b - a).is_finite());
        }
        assert_eq!(safe_range(-5.0, 3.0, 0.0), (-5.0, 3.0));
    }

    #[test]
    fn long_names_keep_both_ends() {
        assert_eq!(shorten("short", 26), "short");
        let s = shorten("engine.governor.integrator.state.value", 16);
        assert_eq!(s.chars().count(), 16);
        assert!(s.starts_with("engine.") && s.ends_with("value"), "{s}");
    }
}
