//! Plots: an SVG and a PNG are written, the SVG names every plotted variable, the PNG has the
//! documented size and visible text/lines, overlaid panels and time windows draw what they
//! name with the legend beside the data, extreme values plot (no hang), and bad requests are
//! errors.

use hmcc_runtime::plot::{plot, plot_figure, Figure};
use hmcc_runtime::result::{Column, SimResult};
use std::fs;
use std::path::PathBuf;

fn sample() -> SimResult {
    let columns = ["J1.w", "J2.w", "clutch1.mode"]
        .iter()
        .map(|n| Column {
            name: n.to_string(),
            unit: if n.ends_with(".w") {
                Some("rad/s".to_string())
            } else {
                None
            },
            ..Column::default()
        })
        .collect();
    let mut time = Vec::new();
    let mut data = Vec::new();
    for k in 0..=200 {
        let t = k as f64 * 0.01;
        time.push(t);
        data.push(vec![
            10.0 * (-t).exp(),
            t.sin(),
            if t < 1.0 { -1.0 } else { 1.0 },
        ]);
        if k == 100 {
            // Event at t = 1: the row after.
            time.push(t);
            data.push(vec![10.0 * (-t).exp(), t.sin(), 1.0]);
        }
    }
    SimResult {
        model: "Sample".to_string(),
        columns,
        time,
        data,
        event_times: vec![1.0],
        ..SimResult::default()
    }
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-output-plot-{tag}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn svg_names_every_variable() {
    let r = sample();
    let d = tmpdir("svg");
    let p = d.join("plot.svg");
    plot(&r, &[0, 2], &p, "Coupled clutches").unwrap();
    let svg = fs::read_to_string(&p).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.contains("J1.w"));
    assert!(svg.contains("clutch1.mode"));
    assert!(!svg.contains("J2.w"), "an unselected variable was drawn");
    assert!(svg.contains("Coupled clutches"));
    assert!(svg.contains("time [s]"));
    assert!(svg.contains("J1.w [rad/s]"));
}

#[test]
fn png_has_the_documented_size_and_ink() {
    let r = sample();
    let d = tmpdir("png");
    let p = d.join("plot.PNG");
    plot(&r, &[0, 1, 2], &p, "Three panels").unwrap();
    let img = image::open(&p).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (1000, 40 + 3 * 260));
    // The title band (text needs the embedded font) and each panel contain dark pixels.
    let dark = |y0: u32, y1: u32| {
        (y0..y1)
            .flat_map(|y| (0..1000).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&c| c < 100))
            .count()
    };
    assert!(dark(0, 40) > 50, "no title text in the PNG");
    for k in 0..3 {
        assert!(
            dark(40 + 260 * k, 40 + 260 * (k + 1)) > 500,
            "panel {k} is empty"
        );
    }
    // Only the target is left in the directory (atomic write through a temporary file).
    assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
}

#[test]
fn bad_requests_are_errors() {
    let r = sample();
    let d = tmpdir("bad");
    assert!(plot(&r, &[], &d.join("a.svg"), "t").is_err());
    assert!(plot(&r, &[7], &d.join("a.svg"), "t").is_err());
    assert!(plot(&r, &[0], &d.join("a.pdf"), "t").is_err());
    assert!(plot(&SimResult::default(), &[0], &d.join("a.svg"), "t").is_err());
    assert!(plot(&r, &[0], &d.join("missing/a.svg"), "t").is_err());
    assert_eq!(fs::read_dir(&d).unwrap().count(), 0);
}

/// The contents of the `<text>` elements of an SVG, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

#[test]
fn overlaid_panel_and_window() {
    let r = sample();
    let d = tmpdir("group");
    let p = d.join("group.svg");
    let figure = Figure {
        title: "Overlay".to_string(),
        panels: vec![vec![0, 1], vec![2]],
        window: Some((0.5, 1.5)),
    };
    plot_figure(&r, &figure, &p).unwrap();
    let svg = fs::read_to_string(&p).unwrap();
    let texts = svg_texts(&svg);
    let has = |t: &str| texts.iter().any(|x| x == t);
    // one unit in the overlaid panel: the axis says `[rad/s]`, the legend names both
    assert!(has("[rad/s]"), "no shared unit label in {texts:?}");
    assert!(has("J1.w") && has("J2.w") && has("clutch1.mode"));
    // the time axis is the window: ticks inside it, none outside
    assert!(has("0.6") && has("1.4"), "{texts:?}");
    assert!(
        !has("0.4") && !has("1.6"),
        "ticks outside the window: {texts:?}"
    );
    // two panels: the height of two, not three
    assert!(svg.contains(&format!("height=\"{}\"", 40 + 2 * 260)));
    // a window outside the run is an error
    let outside = Figure {
        window: Some((5.0, 6.0)),
        ..figure
    };
    assert!(plot_figure(&r, &outside, &d.join("no.svg")).is_err());
}

#[test]
fn legend_is_beside_the_data() {
    let r = sample();
    let d = tmpdir("legend");
    let p = d.join("legend.png");
    plot(&r, &[0], &p, "Legend").unwrap();
    let img = image::open(&p).unwrap().to_rgb8();
    // the legend's line sample is drawn in the series colour right of the plotting area,
    // inside the band of the last 250 pixels
    let blue = |x: u32, y: u32| {
        let [r, g, b] = img.get_pixel(x, y).0;
        b > 150 && r < 80 && g > 90 && g < 150
    };
    let band_blue = (750..1000)
        .flat_map(|x| (40..300).map(move |y| (x, y)))
        .filter(|&(x, y)| blue(x, y))
        .count();
    assert!(
        band_blue > 20,
        "no legend sample in the band ({band_blue} px)"
    );
}

#[test]
fn extreme_values_plot() {
    let mut r = sample();
    // ±1e308 (the width of the range overflows), a gap of NaN, and a huge constant
    for (k, row) in r.data.iter_mut().enumerate() {
        row[0] = if k % 2 == 0 { 1e308 } else { -1e308 };
        row[1] = if k == 50 { f64::NAN } else { 1e16 };
    }
    let d = tmpdir("extreme");
    for name in ["x.svg", "x.png"] {
        plot(&r, &[0, 1], &d.join(name), "Extreme").unwrap();
    }
    let svg = fs::read_to_string(d.join("x.svg")).unwrap();
    assert!(!svg.contains("NaN") && !svg.contains("inf"));
    assert!(
        svg.contains("e300") || svg.contains("e297"),
        "no engineering tick labels"
    );
}
