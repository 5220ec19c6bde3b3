//! The MSL CoupledClutches example (`models/coupled_clutches.hmc`) against the published
//! reference results in `tests/data/reference/coupled_clutches/` (see its `SOURCES.md`): Dymola 2020x (MAP-LIB v4.0.0,
//! the current model with `sin2.phase = pi/2`), and MapleSim 2021.2 and SimulationX 3.7
//! (the older model with `phase = 1.57`). Trajectories J1.w..J4.w, the event instants and the
//! clutch mode sequence are compared.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A CSV file: header names and rows.
struct Table {
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

impl Table {
    fn read(path: &Path) -> Table {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let mut lines = text.lines();
        let names = lines
            .next()
            .unwrap()
            .split(',')
            .map(|s| s.trim().trim_matches('"').to_string())
            .collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                l.split(',')
                    .map(|x| x.trim().parse::<f64>().unwrap())
                    .collect()
            })
            .collect();
        Table { names, rows }
    }

    fn col(&self, name: &str) -> usize {
        self.names
            .iter()
            .position(|n| n == name)
            .unwrap_or_else(|| panic!("no column {name} in {:?}", self.names))
    }

    /// Value of column `c` at time `t` by linear interpolation inside the smooth segment that
    /// contains `t` (never across an event, where the time stamp repeats).
    fn at(&self, c: usize, t: f64) -> f64 {
        let i = self.rows.partition_point(|r| r[0] < t);
        if i < self.rows.len() && self.rows[i][0] == t {
            // at an event instant the value after it; elsewhere the row itself
            let mut j = i;
            while j + 1 < self.rows.len() && self.rows[j + 1][0] == t {
                j += 1;
            }
            return self.rows[j][c];
        }
        let (a, b) = (&self.rows[i - 1], &self.rows[i]);
        a[c] + (b[c] - a[c]) * (t - a[0]) / (b[0] - a[0])
    }

    /// Instants where a mode column changes (from the before/after row pair), with the modes after.
    fn mode_events(&self, modes: &[usize]) -> Vec<(f64, Vec<f64>)> {
        let mut out = vec![];
        for w in self.rows.windows(2) {
            if w[0][0] == w[1][0] && modes.iter().any(|&m| w[0][m] != w[1][m]) {
                out.push((w[1][0], modes.iter().map(|&m| w[1][m]).collect()));
            }
        }
        out
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

fn reference(name: &str) -> PathBuf {
    root()
        .join("tests/data/reference/coupled_clutches")
        .join(name)
}

fn simulate(extra: &[&str]) -> Table {
    let dir = std::env::temp_dir().join(format!("hmcc-cc-{}-{}", std::process::id(), extra.len()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("cc.csv");
    let status = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .arg("simulate")
        .arg(root().join("models/coupled_clutches.hmc"))
        .args([
            "--interval",
            "0.0005",
            "--vars",
            "J1.w,J2.w,J3.w,J4.w,clutch1.mode,clutch2.mode,clutch3.mode",
            "-o",
        ])
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    Table::read(&out)
}

/// Max |ours - reference| of J1.w..J4.w at the reference's sample times, skipping samples
/// within `guard` seconds of one of our events (where interpolating across the kink of a
/// sparse reference grid is not meaningful).
fn max_speed_error(ours: &Table, reference: &Table, cols: [&str; 4], guard: f64) -> [f64; 4] {
    let events: Vec<f64> = ours
        .rows
        .windows(2)
        .filter(|w| w[0][0] == w[1][0])
        .map(|w| w[0][0])
        .collect();
    let mut max = [0.0f64; 4];
    for r in &reference.rows {
        let t = r[0];
        if t <= 0.0 || t >= 1.5 || events.iter().any(|e| (e - t).abs() < guard) {
            continue;
        }
        for (k, name) in cols.iter().enumerate() {
            let ours_v = ours.at(ours.col(&format!("J{}.w", k + 1)), t);
            max[k] = max[k].max((ours_v - r[reference.col(name)]).abs());
        }
    }
    max
}

#[test]
fn matches_dymola_map_lib_reference() {
    let ours = simulate(&[]);
    let dymola = Table::read(&reference("MAP-LIB_v4.0.0_Dymola2020x_J1-J4.csv"));
    let err = max_speed_error(&ours, &dymola, ["J1.w", "J2.w", "J3.w", "J4.w"], 1e-9);
    eprintln!("max |J_i.w - Dymola| = {err:?}");
    for (k, e) in err.iter().enumerate() {
        // acceptance 3e-4 (SOURCES.md); this holds the tight target 1e-4
        assert!(*e < 1e-4, "J{}.w differs from Dymola by {e}", k + 1);
    }
    // the same mode changes at the same instants (MAP-LIB_v4.0.0_events.txt)
    let modes: Vec<usize> = (1..=3)
        .map(|i| ours.col(&format!("clutch{i}.mode")))
        .collect();
    let expected: [(f64, [f64; 3]); 9] = [
        (0.4, [-1.0, -1.0, 2.0]),
        (0.709621464, [-1.0, 0.0, 2.0]),
        (0.791658284, [0.0, 0.0, 2.0]),
        (0.831108506, [-1.0, 0.0, 2.0]),
        (0.9, [-1.0, 0.0, -1.0]),
        (0.906849138, [0.0, 0.0, -1.0]),
        (1.000295860, [-1.0, 0.0, -1.0]),
        (1.143969630, [-1.0, 0.0, 0.0]),
        (1.25, [2.0, 0.0, 0.0]),
    ];
    let events = ours.mode_events(&modes);
    let shown: Vec<String> = events
        .iter()
        .map(|(t, m)| format!("{t:.9} {m:?}"))
        .collect();
    assert_eq!(events.len(), expected.len(), "mode changes: {shown:#?}");
    for ((t, m), (te, me)) in events.iter().zip(expected.iter()) {
        assert!(
            (t - te).abs() < 1e-5,
            "event at {t}, Dymola has it at {te}: {shown:#?}"
        );
        assert_eq!(m.as_slice(), me.as_slice(), "modes after the event at {t}");
    }
}

#[test]
fn phase_1_57_variant_matches_maplesim_and_simulationx() {
    let ours = simulate(&["--set", "sin2.phase=1.57"]);
    let maplesim = Table::read(&reference(
        "MapleSim_2021.2_me_win64_CoupledClutches_ref.csv",
    ));
    let err = max_speed_error(
        &ours,
        &maplesim,
        ["outputs[1]", "outputs[2]", "outputs[3]", "outputs[4]"],
        1e-9,
    );
    eprintln!("max |J_i.w - MapleSim| = {err:?}");
    for (k, e) in err.iter().enumerate() {
        // MapleSim is within 5.3e-5 of the exact solution (SOURCES.md)
        assert!(*e < 1e-4, "J{}.w differs from MapleSim by {e}", k + 1);
    }
    let simx = Table::read(&reference(
        "SimulationX_3.7.41138_cs_win64_CoupledClutches_ref.csv",
    ));
    let err = max_speed_error(&ours, &simx, ["J1.w", "J2.w", "J3.w", "J4.w"], 1e-9);
    eprintln!("max |J_i.w - SimulationX| = {err:?}");
    for (k, e) in err.iter().enumerate() {
        // SimulationX itself is 2.2e-4 from the exact solution (SOURCES.md)
        assert!(*e < 4e-4, "J{}.w differs from SimulationX by {e}", k + 1);
    }
    // clutch1 becomes free when fn1 = 20*sin(0.4*pi*t + 1.57) reaches 0: t = (pi - 1.57)/(0.4*pi)
    let modes: Vec<usize> = (1..=3)
        .map(|i| ours.col(&format!("clutch{i}.mode")))
        .collect();
    let free = ours
        .mode_events(&modes)
        .into_iter()
        .find(|(_, m)| m[0] == 2.0)
        .expect("clutch1 frees");
    let exact = (std::f64::consts::PI - 1.57) / (0.4 * std::f64::consts::PI);
    assert!(
        (free.0 - exact).abs() < 1e-9,
        "clutch1 free at {}, exact {exact}",
        free.0
    );
}
