//! MAT v4 writer: the file is parsed twice, by an independent Rust reader of the level-4
//! matrix headers written here and by scipy.io.loadmat (tests/read_mat.py), and both must give
//! back the names, descriptions, dataInfo and bit-exact values of the SimResult.
//!
//! The scipy test runs `/usr/bin/python3` (the Debian Python that `python3-scipy` installs
//! into), else the first `python3` or `python` on PATH, whichever first imports scipy.io; only
//! when none does is it skipped, with the reason printed.

use hmcc_runtime::output::mat::write_mat;
use hmcc_runtime::result::{Column, ColumnKind, Repeat, SimResult};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

fn col(name: &str, unit: Option<&str>, description: Option<&str>, kind: ColumnKind) -> Column {
    Column {
        name: name.to_string(),
        unit: unit.map(str::to_string),
        description: description.map(str::to_string),
        kind,
        repeats: None,
    }
}

/// Variables and parameters interleaved, on t = 0, 0.25, …, 2 with an event at t = 1.
fn sample() -> SimResult {
    let columns = vec![
        col(
            "J1.w",
            Some("rad/s"),
            Some("Absolute angular velocity"),
            ColumnKind::Variable,
        ),
        col(
            "J1.J",
            Some("kg.m2"),
            Some("Moment of inertia"),
            ColumnKind::Parameter,
        ),
        col("clutch1.mode", None, None, ColumnKind::Variable),
        col("freqHz", Some("Hz"), None, ColumnKind::Parameter),
        col(
            "a.rather.long.component.name.phi",
            Some("rad"),
            None,
            ColumnKind::Variable,
        ),
    ];
    let mut time = Vec::new();
    let mut data = Vec::new();
    for k in 0..=8 {
        let t = k as f64 * 0.25;
        let reps = if k == 4 { 2 } else { 1 };
        for r in 0..reps {
            let after = k > 4 || (k == 4 && r == 1);
            time.push(t);
            data.push(vec![
                (1.0 + t).ln() / 3.0,
                0.1 + 0.2,
                if after { 1.0 } else { -1.0 },
                std::f64::consts::E,
                -t.exp() * 1e-200,
            ]);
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
    let d = std::env::temp_dir().join(format!("hmcc-output-mat-{tag}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    fs::create_dir_all(&d).unwrap();
    d
}

/// One matrix as stored: MOPT type, dimensions, and the raw element bytes.
struct Matrix {
    name: String,
    ty: i32,
    mrows: usize,
    ncols: usize,
    bytes: Vec<u8>,
}

impl Matrix {
    fn element_size(&self) -> usize {
        match self.ty {
            0 => 8,
            20 => 4,
            51 => 1,
            t => panic!("unexpected MOPT type {t} of {}", self.name),
        }
    }

    /// Column-major element (i, j) as f64.
    fn f64_at(&self, i: usize, j: usize) -> f64 {
        assert_eq!(self.ty, 0);
        let k = 8 * (j * self.mrows + i);
        f64::from_le_bytes(self.bytes[k..k + 8].try_into().unwrap())
    }

    fn i32_at(&self, i: usize, j: usize) -> i32 {
        assert_eq!(self.ty, 20);
        let k = 4 * (j * self.mrows + i);
        i32::from_le_bytes(self.bytes[k..k + 4].try_into().unwrap())
    }

    /// Strings of a text matrix: one per column (`by_column`) or one per row, NULs removed.
    fn strings(&self, by_column: bool) -> Vec<String> {
        assert_eq!(self.ty, 51);
        let (n, len) = if by_column {
            (self.ncols, self.mrows)
        } else {
            (self.mrows, self.ncols)
        };
        (0..n)
            .map(|s| {
                let chars: Vec<u8> = (0..len)
                    .map(|c| {
                        let (i, j) = if by_column { (c, s) } else { (s, c) };
                        self.bytes[j * self.mrows + i]
                    })
                    .take_while(|&b| b != 0)
                    .collect();
                String::from_utf8(chars).unwrap()
            })
            .collect()
    }
}

/// Parses a whole MAT v4 file: five little-endian i32, the NUL-terminated name, the data.
fn read_matrices(path: &Path) -> Vec<Matrix> {
    let bytes = fs::read(path).unwrap();
    let mut pos = 0;
    let mut out = Vec::new();
    let int = |pos: &mut usize| {
        let v = i32::from_le_bytes(bytes[*pos..*pos + 4].try_into().unwrap());
        *pos += 4;
        v
    };
    while pos < bytes.len() {
        let ty = int(&mut pos);
        let mrows = int(&mut pos) as usize;
        let ncols = int(&mut pos) as usize;
        let imagf = int(&mut pos);
        let namelen = int(&mut pos) as usize;
        assert_eq!(imagf, 0);
        let name_bytes = &bytes[pos..pos + namelen];
        assert_eq!(
            name_bytes[namelen - 1],
            0,
            "namelen must count the trailing NUL"
        );
        let name = String::from_utf8(name_bytes[..namelen - 1].to_vec()).unwrap();
        pos += namelen;
        let mut m = Matrix {
            name,
            ty,
            mrows,
            ncols,
            bytes: Vec::new(),
        };
        let size = m.element_size() * mrows * ncols;
        m.bytes = bytes[pos..pos + size].to_vec();
        pos += size;
        out.push(m);
    }
    assert_eq!(pos, bytes.len());
    out
}

#[test]
fn rust_reader_recovers_everything() {
    let r = sample();
    let d = tmpdir("rust");
    let p = d.join("Sample_res.mat");
    write_mat(&r, None, &p).unwrap();
    let m = read_matrices(&p);
    let order: Vec<&str> = m.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(
        order,
        [
            "Aclass",
            "name",
            "description",
            "dataInfo",
            "data_1",
            "data_2"
        ]
    );
    let (aclass, name, desc, info, d1, d2) = (&m[0], &m[1], &m[2], &m[3], &m[4], &m[5]);

    assert_eq!((aclass.ty, aclass.mrows, aclass.ncols), (51, 4, 11));
    assert_eq!(
        aclass.strings(false),
        ["Atrajectory", "1.1", "", "binTrans"]
    );

    let names = name.strings(true);
    let mut expected = vec!["time".to_string()];
    expected.extend(r.columns.iter().map(|c| c.name.clone()));
    assert_eq!(names, expected);
    let longest = expected.iter().map(String::len).max().unwrap();
    assert_eq!((name.mrows, name.ncols), (longest + 1, expected.len()));

    let descriptions = desc.strings(true);
    assert_eq!(descriptions[1], "Absolute angular velocity [rad/s]");
    assert_eq!(descriptions[3], "");
    assert_eq!(descriptions[4], "[Hz]");

    assert_eq!((info.ty, info.mrows, info.ncols), (20, 4, expected.len()));
    let column = |j: usize| [0, 1, 2, 3].map(|i| info.i32_at(i, j));
    assert_eq!(column(0), [0, 1, 0, -1]);
    assert_eq!(column(1), [2, 2, 0, -1]);
    assert_eq!(column(2), [1, 2, 0, -1]);
    assert_eq!(column(3), [2, 3, 0, -1]);
    assert_eq!(column(4), [1, 3, 0, -1]);
    assert_eq!(column(5), [2, 4, 0, -1]);

    let n = r.time.len();
    assert_eq!((d1.ty, d1.mrows, d1.ncols), (0, 3, 2));
    assert_eq!((d2.ty, d2.mrows, d2.ncols), (0, 4, n));
    // Every signal, looked up through dataInfo, gives the SimResult's values bit for bit.
    for (j, signal) in names.iter().enumerate() {
        let [block, index, _, _] = column(j);
        let row = index.unsigned_abs() as usize - 1;
        match block {
            0 | 2 => {
                for k in 0..n {
                    let want = if j == 0 { r.time[k] } else { r.data[k][j - 1] };
                    assert_eq!(
                        d2.f64_at(row, k).to_bits(),
                        want.to_bits(),
                        "{signal} row {k}"
                    );
                }
            }
            1 => {
                assert_eq!(d1.f64_at(row, 0).to_bits(), r.data[0][j - 1].to_bits());
                assert_eq!(d1.f64_at(row, 1).to_bits(), r.data[n - 1][j - 1].to_bits());
            }
            b => panic!("block {b}"),
        }
    }
    assert_eq!(d1.f64_at(0, 0), r.time[0]);
    assert_eq!(d1.f64_at(0, 1), r.time[n - 1]);
    // Both event rows are kept: two data_2 columns at t = 1, mode before -1 and after 1.
    let at_event: Vec<usize> = (0..n).filter(|&k| d2.f64_at(0, k) == 1.0).collect();
    assert_eq!(at_event.len(), 2);
    assert_eq!(d2.f64_at(2, at_event[0]), -1.0);
    assert_eq!(d2.f64_at(2, at_event[1]), 1.0);
}

#[test]
fn selection_and_errors() {
    let r = sample();
    let d = tmpdir("select");
    let p = d.join("s_res.mat");
    write_mat(&r, Some(&["clutch*".to_string(), "freq?z".to_string()]), &p).unwrap();
    let m = read_matrices(&p);
    assert_eq!(m[1].strings(true), ["time", "clutch1.mode", "freqHz"]);
    assert_eq!((m[4].mrows, m[5].mrows), (2, 2));

    assert!(write_mat(&r, Some(&["J9*".to_string()]), &p).is_err());
    let empty = SimResult {
        columns: r.columns.clone(),
        ..SimResult::default()
    };
    let q = d.join("empty_res.mat");
    assert!(write_mat(&empty, None, &q).is_err());
    assert!(!q.exists());
}

/// The first Python that can import scipy.io: `/usr/bin/python3`, then `python3` and
/// `python` on PATH.
fn python_with_scipy() -> Option<&'static str> {
    ["/usr/bin/python3", "python3", "python"]
        .into_iter()
        .find(|py| {
            Command::new(py)
                .args(["-c", "import scipy.io"])
                .output()
                .is_ok_and(|o| o.status.success())
        })
}

/// The JSON written by read_mat.py (run by `python`), parsed with serde_json.
fn scipy_read(python: &str, path: &Path) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_mat.py");
    let out = Command::new(python)
        .arg(script)
        .arg(path)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    assert!(
        out.status.success(),
        "read_mat.py failed under {python}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn scipy_loadmat_round_trip() {
    let Some(python) = python_with_scipy() else {
        eprintln!(
            "skipped: no Python with scipy (tried /usr/bin/python3, python3, python); \
             on Debian: apt-get install python3-scipy"
        );
        return;
    };
    let r = sample();
    let d = tmpdir("scipy");
    let p = d.join("Sample_res.mat");
    write_mat(&r, None, &p).unwrap();
    let v = scipy_read(python, &p);
    assert_eq!(
        v["aclass"],
        serde_json::json!(["Atrajectory", "1.1", "", "binTrans"])
    );
    let n = r.time.len();
    assert_eq!(v["shapes"]["data_2"], serde_json::json!([4, n]));
    assert_eq!(v["shapes"]["data_1"], serde_json::json!([3, 2]));
    let signals = v["signals"].as_array().unwrap();
    assert_eq!(signals.len(), 1 + r.columns.len());
    let values = |s: &serde_json::Value| -> Vec<f64> {
        s["values"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_str().unwrap().parse().unwrap())
            .collect()
    };
    assert_eq!(signals[0]["name"], "time");
    assert_eq!(values(&signals[0]), r.time);
    for (j, c) in r.columns.iter().enumerate() {
        let s = &signals[j + 1];
        assert_eq!(s["name"].as_str().unwrap(), c.name);
        let got = values(s);
        let want: Vec<f64> = match c.kind {
            ColumnKind::Variable => r.data.iter().map(|row| row[j]).collect(),
            ColumnKind::Parameter => vec![r.data[0][j], r.data[n - 1][j]],
        };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&got), bits(&want), "{}", c.name);
    }
    assert_eq!(
        signals[2]["description"].as_str().unwrap(),
        "Moment of inertia [kg.m2]"
    );
}

#[test]
fn aliases_are_stored_once_through_data_info() {
    let mut r = sample();
    // an alias `J1.w_neg = -J1.w` and one `J1.J2 = J1.J` of the parameter
    r.columns.push(Column {
        repeats: Some(Repeat {
            of: 0,
            negated: true,
        }),
        ..col("J1.w_neg", Some("rad/s"), None, ColumnKind::Variable)
    });
    r.columns.push(Column {
        repeats: Some(Repeat {
            of: 1,
            negated: false,
        }),
        ..col("J1.J2", Some("kg.m2"), None, ColumnKind::Parameter)
    });
    for row in &mut r.data {
        let (w, j) = (row[0], row[1]);
        row.push(-w);
        row.push(j);
    }
    let d = tmpdir("alias");
    let p = d.join("alias.mat");
    write_mat(&r, None, &p).unwrap();
    let m = read_matrices(&p);
    let (info, d1, d2) = (&m[3], &m[4], &m[5]);
    let column = |j: usize| [0, 1, 2, 3].map(|i| info.i32_at(i, j));
    // the alias points at J1.w's row with a negative index, the parameter alias at J1.J's
    assert_eq!(column(6), [2, -2, 0, -1]);
    assert_eq!(column(7), [1, 2, 0, -1]);
    // no rows of their own
    assert_eq!((d1.mrows, d2.mrows), (3, 4));
    // read back through dataInfo, the alias has its values
    for k in 0..r.time.len() {
        assert_eq!(-d2.f64_at(1, k), r.data[k][5]);
    }
    // selected without the column it repeats, the alias gets a row of its own
    write_mat(&r, Some(&["J1.w_neg".to_string()]), &p).unwrap();
    let m = read_matrices(&p);
    assert_eq!(m[3].i32_at(1, 1), 2);
    assert_eq!(m[5].mrows, 2);
    let _ = std::fs::remove_dir_all(&d);
}
