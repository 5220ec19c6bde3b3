//! CSV writer and column selection: header layout of the reference files, bit-exact values,
//! event rows, glob selection, errors with close names, atomic replacement.

use hmcc_runtime::output::csv::write_csv;
use hmcc_runtime::output::select_columns;
use hmcc_runtime::result::{Column, ColumnKind, SimResult};
use std::fs;
use std::path::PathBuf;

fn col(name: &str, kind: ColumnKind) -> Column {
    Column {
        name: name.to_string(),
        unit: None,
        description: None,
        kind,
        repeats: None,
    }
}

/// Four variables and one parameter on t = 0, 0.1, …, 1 with an event at t = 0.5 (two rows).
fn sample() -> SimResult {
    let columns = vec![
        col("J1.w", ColumnKind::Variable),
        col("J1.J", ColumnKind::Parameter),
        col("J2.w", ColumnKind::Variable),
        col("clutch1.mode", ColumnKind::Variable),
        col("clutch2.mode", ColumnKind::Variable),
    ];
    let mut time = Vec::new();
    let mut data = Vec::new();
    for k in 0..=10 {
        let t = k as f64 * 0.1;
        let reps = if k == 5 { 2 } else { 1 };
        for r in 0..reps {
            let after = k > 5 || (k == 5 && r == 1);
            let mode = if after { 1.0 } else { -1.0 };
            time.push(t);
            data.push(vec![
                10.0 / 3.0 * (1.0 - t) + 1e-300,
                0.1 + 0.2,
                t * t * std::f64::consts::PI - if after { 1e-7 } else { 0.0 },
                mode,
                -mode,
            ]);
        }
    }
    SimResult {
        model: "Sample".to_string(),
        columns,
        time,
        data,
        event_times: vec![0.5],
        ..SimResult::default()
    }
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-output-csv-{tag}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

/// Splits a header line of quoted names (`"a","b"`), undoubling `""`.
fn parse_header(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', false) => quoted = true,
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                cur.push('"');
            }
            ('"', true) => quoted = false,
            (',', false) => out.push(std::mem::take(&mut cur)),
            (c, _) => cur.push(c),
        }
    }
    out.push(cur);
    out
}

#[test]
fn header_follows_the_reference_files() {
    // The header line of the Dymola 2020x reference result of CoupledClutches
    // (shared/reference/coupled_clutches/MAP-LIB_v4.0.0_Dymola2020x_J1-J4.csv, copied here
    // so that the test reads nothing outside the repository).
    let text = concat!(
        r#""time","J1.w","J2.w","J3.w","J4.w","clutch1.mode","clutch2.mode","clutch3.mode""#,
        "\n"
    );
    // The reference layout: every name quoted, time first.
    let first = text.lines().next().unwrap();
    assert_eq!(
        parse_header(first),
        [
            "time",
            "J1.w",
            "J2.w",
            "J3.w",
            "J4.w",
            "clutch1.mode",
            "clutch2.mode",
            "clutch3.mode"
        ]
    );
    assert!(first
        .split(',')
        .all(|f| f.starts_with('"') && f.ends_with('"')));
    let d = tmpdir("header");
    let p = d.join("r.csv");
    write_csv(&sample(), None, &p).unwrap();
    let text = fs::read_to_string(&p).unwrap();
    let first = text.lines().next().unwrap();
    assert_eq!(
        first,
        "\"time\",\"J1.w\",\"J2.w\",\"clutch1.mode\",\"clutch2.mode\""
    );
    assert_eq!(
        parse_header(first),
        ["time", "J1.w", "J2.w", "clutch1.mode", "clutch2.mode"]
    );
}

#[test]
fn values_round_trip_bit_for_bit_with_event_rows() {
    let r = sample();
    let d = tmpdir("values");
    let p = d.join("r.csv");
    write_csv(&r, None, &p).unwrap();
    let text = fs::read_to_string(&p).unwrap();
    let lines: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(lines.len(), r.time.len());
    let variables = [0usize, 2, 3, 4];
    for (i, line) in lines.iter().enumerate() {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        assert_eq!(v.len(), 1 + variables.len());
        assert_eq!(v[0].to_bits(), r.time[i].to_bits());
        for (k, &c) in variables.iter().enumerate() {
            assert_eq!(
                v[1 + k].to_bits(),
                r.data[i][c].to_bits(),
                "row {i} col {c}"
            );
        }
    }
    // The event instant appears twice with equal time: before (mode -1) and after (mode 1).
    let at_event: Vec<&&str> = lines.iter().filter(|l| l.starts_with("0.5,")).collect();
    assert_eq!(at_event.len(), 2);
    assert!(at_event[0].contains(",-1.0,1.0"));
    assert!(at_event[1].contains(",1.0,-1.0"));
}

#[test]
fn globs_select_columns_in_result_order() {
    let r = sample();
    let pats = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    assert_eq!(
        select_columns(&r.columns, &pats(&["J*.w"])).unwrap(),
        [0, 2]
    );
    assert_eq!(
        select_columns(&r.columns, &pats(&["clutch?.mode"])).unwrap(),
        [3, 4]
    );
    assert_eq!(
        select_columns(&r.columns, &pats(&["clutch2.mode", "J1.*"])).unwrap(),
        [0, 1, 4]
    );
    assert_eq!(
        select_columns(&r.columns, &pats(&["clutch[!1].mode"])).unwrap(),
        [4]
    );
    assert_eq!(
        select_columns(&r.columns, &pats(&["time", "J2.w"])).unwrap(),
        [2]
    );
    let err = select_columns(&r.columns, &pats(&["J1.v"])).unwrap_err();
    assert!(err.contains("J1.v"), "{err}");
    assert!(err.contains("J1.w"), "close names missing: {err}");
    assert!(select_columns(&r.columns, &pats(&[""])).is_err());

    let d = tmpdir("globs");
    let p = d.join("r.csv");
    write_csv(&r, Some(&pats(&["clutch?.mode", "J1.J"])), &p).unwrap();
    let text = fs::read_to_string(&p).unwrap();
    assert!(text.starts_with("\"time\",\"J1.J\",\"clutch1.mode\",\"clutch2.mode\"\n"));
    assert!(text
        .lines()
        .nth(1)
        .unwrap()
        .starts_with("0.0,0.30000000000000004,"));
}

#[test]
fn write_is_all_or_nothing() {
    let r = sample();
    let d = tmpdir("atomic");
    let p = d.join("r.csv");
    fs::write(&p, "old").unwrap();
    // A failing selection leaves the old file and no temporary file.
    assert!(write_csv(&r, Some(&["nothing*".to_string()]), &p).is_err());
    assert_eq!(fs::read_to_string(&p).unwrap(), "old");
    // A malformed result (row shorter than the column list) is rejected, file untouched.
    let mut bad = r.clone();
    bad.data[3].pop();
    assert!(write_csv(&bad, None, &p).is_err());
    assert_eq!(fs::read_to_string(&p).unwrap(), "old");
    // A successful write replaces it and leaves only the target in the directory.
    write_csv(&r, None, &p).unwrap();
    assert!(fs::read_to_string(&p).unwrap().starts_with("\"time\""));
    let names: Vec<_> = fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["r.csv"]);
    // A missing directory is an error, not a panic.
    assert!(write_csv(&r, None, &d.join("no/such/dir/r.csv")).is_err());
}

#[test]
fn concurrent_writers_of_one_file_never_mix() {
    let r = sample();
    let d = tmpdir("threads");
    let p = d.join("r.csv");
    let expected = {
        write_csv(&r, None, &p).unwrap();
        fs::read_to_string(&p).unwrap()
    };
    std::thread::scope(|s| {
        for _ in 0..8 {
            s.spawn(|| write_csv(&r, None, &p).unwrap());
        }
    });
    assert_eq!(fs::read_to_string(&p).unwrap(), expected);
    assert_eq!(fs::read_dir(&d).unwrap().count(), 1);
}
