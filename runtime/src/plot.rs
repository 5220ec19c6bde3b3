//! Trajectory plots of a [`SimResult`] as SVG or PNG, drawn with plotters.
//!
//! Contract: [`plot`] draws one panel per selected column, stacked vertically over the same
//! time range, each with axis labels (`time [s]`, `name [unit]`), a grid and a legend, under a
//! title. The format follows the file extension (`.svg` or `.png`, case-insensitive). Text is
//! set in DejaVu Sans, embedded in the binary (runtime/assets/fonts, Bitstream Vera licence),
//! so PNG output needs no system font. The file is written atomically (temporary file, then
//! rename). Both rows of an event instant are drawn, so jumps appear as vertical segments.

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

/// Width of the picture, pixels.
const WIDTH: u32 = 1000;
/// Height of one panel, pixels.
const PANEL_HEIGHT: u32 = 260;
/// Height of the title band, pixels.
const TITLE_HEIGHT: u32 = 40;

/// Plots the `columns` (indices into `result.columns`) of `result` to `path` (`.svg` or
/// `.png`) with the given title.
pub fn plot(result: &SimResult, columns: &[usize], path: &Path, title: &str) -> Result<(), String> {
    if columns.is_empty() {
        return Err("plot: no variables selected".to_string());
    }
    if let Some(&c) = columns.iter().find(|&&c| c >= result.columns.len()) {
        return Err(format!("plot: column index {c} out of range"));
    }
    if result.time.is_empty() || result.time.len() != result.data.len() {
        return Err("plot: the result has no rows (or rows and times differ)".to_string());
    }
    if let Some(r) = result
        .data
        .iter()
        .position(|row| columns.iter().any(|&c| c >= row.len()))
    {
        return Err(format!("plot: row {r} is shorter than the column list"));
    }
    register_font()?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let size = (WIDTH, TITLE_HEIGHT + PANEL_HEIGHT * columns.len() as u32);
    let fail = |e: std::io::Error| format!("plot: cannot write `{}`: {e}", path.display());
    match ext.as_deref() {
        Some("svg") => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
                draw(&root, result, columns, title)?;
            }
            write_atomic(path, |w| w.write_all(svg.as_bytes())).map_err(fail)
        }
        Some("png") => {
            let mut pixels = vec![0u8; size.0 as usize * size.1 as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut pixels, size).into_drawing_area();
                draw(&root, result, columns, title)?;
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

/// Line colours, cycled over the panels (dark enough to read on white).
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

/// Draws the title and the panels on `root` and presents it.
fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    result: &SimResult,
    columns: &[usize],
    title: &str,
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("plot: {e}");
    root.fill(&WHITE).map_err(err)?;
    let body = root
        .titled(title, ("sans-serif", 22).into_font())
        .map_err(err)?;
    let panels = body.split_evenly((columns.len(), 1));
    let (t0, t1) = padded_range(result.time.iter().copied());
    for (i, (panel, &c)) in panels.iter().zip(columns).enumerate() {
        let col = &result.columns[c];
        let points: Vec<(f64, f64)> = result
            .time
            .iter()
            .zip(&result.data)
            .map(|(&t, row)| (t, row[c]))
            .filter(|(t, y)| t.is_finite() && y.is_finite())
            .collect();
        let (y0, y1) = padded_range(points.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(t0..t1, y0..y1)
            .map_err(err)?;
        let y_desc = match col.unit.as_deref().filter(|u| !u.is_empty()) {
            Some(u) => format!("{} [{u}]", col.name),
            None => col.name.clone(),
        };
        chart
            .configure_mesh()
            .x_desc("time [s]")
            .y_desc(y_desc)
            .label_style(("sans-serif", 13).into_font())
            .axis_desc_style(("sans-serif", 15).into_font())
            .draw()
            .map_err(err)?;
        let color = COLORS[i % COLORS.len()].to_rgba();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(err)?
            .label(col.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(("sans-serif", 14).into_font())
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// The range of the finite values, widened by 5 % (or by 1 around a constant, or 0..1 if
/// there are none) so that lines do not sit on the frame.
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        (0.0, 1.0)
    } else if hi - lo <= f64::EPSILON * hi.abs().max(lo.abs()).max(1e-300) {
        let d = if lo == 0.0 { 1.0 } else { 0.05 * lo.abs() };
        (lo - d, hi + d)
    } else {
        let d = 0.05 * (hi - lo);
        (lo - d, hi + d)
    }
}
