//! Plots: an SVG and a PNG are written, the SVG names every plotted variable, the PNG has the
//! documented size and visible text/lines, and bad requests are errors.

use hmcc_runtime::plot::plot;
use hmcc_runtime::result::{Column, ColumnKind, SimResult};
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
            description: None,
            kind: ColumnKind::Variable,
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
