//! `hmcc doe --executor slurm` on a real single-node Slurm cluster (Debian's slurmctld, slurmd
//! and munge, started by `tests/slurm/cluster.sh` in a temporary directory and stopped when
//! the test ends, also when it fails). The shipped L16 study must give the local run's
//! responses bit for bit, and survive a cancelled pending task, a task killed mid-run and a
//! truncated row file: `hmcc doe collect --resubmit` completes it with the same results.
//! `hmcc fit --executor slurm` must give the local fit's files (all but the wall time) bit for
//! bit, also when tasks of a generation are cancelled (they are submitted again).
//! Where the packages are missing (or the test does not run as root) the test prints why and
//! passes without checking anything; every command it runs has a time limit. The tests that
//! start a cluster take turns (one cluster at a time).

mod common;

use common::{root, wait_limited};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Held while a test's cluster runs: one private cluster at a time.
static CLUSTER: Mutex<()> = Mutex::new(());

fn one_cluster() -> MutexGuard<'static, ()> {
    CLUSTER.lock().unwrap_or_else(|e| e.into_inner())
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-slurm-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// The private cluster; stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    /// Starts the cluster, or says why it cannot and returns `None`.
    fn start() -> Option<Cluster> {
        let dir = scratch("cluster");
        let child = Command::new(root().join("tests/slurm/cluster.sh"))
            .arg("start")
            .arg(&dir)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cluster.sh runs");
        let o = wait_limited(child, Duration::from_secs(90), "cluster.sh start");
        let cluster = Cluster {
            conf: dir.join("slurm.conf"),
            dir,
        };
        match o.status.code() {
            Some(0) => Some(cluster),
            Some(3) => {
                eprintln!(
                    "skipped: no Slurm cluster can be started here: {}",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                None
            }
            _ => panic!(
                "the private Slurm cluster did not start:\n{}",
                String::from_utf8_lossy(&o.stderr)
            ),
        }
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    /// An hmcc command against this cluster.
    fn hmcc(&self, cwd: &Path, args: &[&str]) -> Command {
        let mut c = self.command(env!("CARGO_BIN_EXE_hmcc"));
        c.current_dir(cwd)
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// The `(task, state)` pairs Slurm lists for array `id`.
    fn tasks(&self, id: &str) -> Vec<(String, String)> {
        let o = self
            .command("squeue")
            .args(["-h", "-r", "-j", id, "-o", "%i %T"])
            .output()
            .expect("squeue runs");
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .filter_map(|l| {
                let (t, s) = l.trim().split_once(' ')?;
                Some((t.to_string(), s.to_string()))
            })
            .collect()
    }

    fn scancel(&self, task: &str) {
        let o = self
            .command("scancel")
            .arg(task)
            .output()
            .expect("scancel runs");
        assert!(o.status.success(), "scancel {task}: {o:?}");
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let stopped = Command::new(root().join("tests/slurm/cluster.sh"))
            .arg("stop")
            .arg(&self.dir)
            .status();
        if !matches!(stopped, Ok(s) if s.success()) {
            eprintln!(
                "warning: stopping the cluster in {} failed",
                self.dir.display()
            );
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

const LIMIT: Duration = Duration::from_secs(600);

fn run(mut c: Command, what: &str) -> Output {
    wait_limited(c.spawn().expect("hmcc runs"), LIMIT, what)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The records of a CSV text: fields split at commas outside double quotes, `""` inside
/// quotes read as one quote, and records at newlines outside quotes (a failed run's error
/// message is a quoted field that may hold commas and newlines).
fn csv_records(text: &str) -> Vec<Vec<String>> {
    let (mut records, mut record, mut field) = (vec![], vec![], String::new());
    let (mut quoted, mut chars) = (false, text.chars().peekable());
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (_, '"') => quoted = !quoted,
            (false, ',') => record.push(std::mem::take(&mut field)),
            (false, '\n') => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
            }
            (_, c) => field.push(c),
        }
    }
    if !field.is_empty() || !record.is_empty() {
        record.push(field);
        records.push(record);
    }
    records
}

/// The study's response columns of a runs.csv (everything but the wall time), as text: the
/// values are printed as the shortest decimals that read back to the same bits, so equal text
/// is equal bits.
fn responses(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("runs.csv")).expect("runs.csv");
    let records = csv_records(&text);
    let header = &records[0];
    let keep: Vec<usize> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| *h != "seconds")
        .map(|(i, _)| i)
        .collect();
    assert_eq!(keep.len() + 1, header.len(), "{header:?}");
    records
        .iter()
        .map(|f| {
            assert_eq!(f.len(), header.len(), "a record of runs.csv: {f:?}");
            keep.iter()
                .map(|&i| f[i].as_str())
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

/// The analysis and report of a run: the same files must come out of both executors.
fn same_results(local: &Path, cluster: &Path) {
    let r = responses(local);
    assert_eq!(r.len(), 17, "16 runs and a header");
    assert_eq!(r, responses(cluster), "runs.csv responses differ");
    for f in ["analysis.json", "analysis.csv", "report.md"] {
        let a = std::fs::read_to_string(local.join(f)).expect(f);
        let b = std::fs::read_to_string(cluster.join(f)).expect(f);
        assert_eq!(a, b, "{f} differs");
    }
}

/// Polls until `cond` holds, at most `limit`.
fn poll<T>(limit: Duration, what: &str, mut cond: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(x) = cond() {
            return x;
        }
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn job_id(out: &Path, job: usize) -> String {
    slurm_job_id(&out.join(format!("jobs/{job}/slurm_job_id")))
}

/// Slurm's job id, once hmcc has written it to `f`.
fn slurm_job_id(f: &Path) -> String {
    poll(Duration::from_secs(180), "the submission", || {
        std::fs::read_to_string(f)
            .ok()
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    })
}

/// The pid of the `run-rows` process of `task` working in `out` (read from /proc).
fn run_rows_pid(out: &Path, task: usize) -> Option<u32> {
    let needle = format!("run-rows\0{}\0", out.display());
    let task = format!("--task\0{task}\0");
    std::fs::read_dir("/proc").ok()?.find_map(|e| {
        let e = e.ok()?;
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let cmd = String::from_utf8_lossy(&cmd);
        (cmd.contains(&needle) && cmd.contains(&task)).then_some(pid)
    })
}

#[test]
fn slurm_study_equals_the_local_run_and_survives_cancelled_killed_and_truncated_rows() {
    let _turn = one_cluster();
    let Some(cluster) = Cluster::start() else {
        return;
    };
    let work = scratch("work");
    let study = root().join("studies/hm1_switch_l16.toml");
    let study = study.to_str().expect("utf-8 path");
    let local = work.join("local");
    let o = run(
        cluster.hmcc(
            &work,
            &["doe", study, "--out", local.to_str().expect("path")],
        ),
        "the local study",
    );
    assert!(o.status.success(), "{}", stderr(&o));

    // 1. one task per run, two at a time: cancel a pending task and a running one
    let a = work.join("a");
    let a_str = a.to_str().expect("path");
    let child = cluster
        .hmcc(
            &work,
            &[
                "doe",
                study,
                "--executor",
                "slurm",
                "--out",
                a_str,
                "--max-parallel",
                "2",
                "--sbatch-arg=--time=10",
            ],
        )
        .spawn()
        .expect("hmcc runs");
    let id = job_id(&a, 1);
    let running = poll(Duration::from_secs(120), "a running task", || {
        let tasks = cluster.tasks(&id);
        tasks
            .iter()
            .find(|(_, s)| s == "RUNNING")
            .map(|(t, _)| t.clone())
    });
    cluster.scancel(&running);
    let pending = format!("{id}_16");
    cluster.scancel(&pending);
    let o = wait_limited(child, LIMIT, "the Slurm study");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("missing runs:"), "{err}");
    assert!(
        err.contains(" 16"),
        "run 16 was cancelled before it started: {err}"
    );
    assert!(
        !a.join("runs.csv").exists(),
        "a partial study wrote results"
    );
    let o = run(
        cluster.hmcc(&work, &["doe", "collect", a_str, "--resubmit"]),
        "collect",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(a.join("jobs/2/runs.txt").exists());
    same_results(&local, &a);

    // 2. a row file truncated by a crash is found, refused and simulated again
    let row = a.join("rows/5.json");
    let text = std::fs::read_to_string(&row).expect("row 5");
    std::fs::write(&row, &text[..text.len() / 3]).expect("truncate");
    let before = std::fs::read_to_string(a.join("analysis.json")).expect("analysis");
    let o = run(cluster.hmcc(&work, &["doe", "collect", a_str]), "collect");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("corrupt run 5"), "{}", stderr(&o));
    let o = run(
        cluster.hmcc(&work, &["doe", "collect", a_str, "--resubmit"]),
        "collect",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // the new file holds the same run and outcome; host, times and task may differ
    let old: serde_json::Value = serde_json::from_str(&text).expect("row 5 was JSON");
    let new: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&row).expect("row 5")).expect("JSON");
    for field in ["run", "parameters", "responses", "error"] {
        assert_eq!(old[field], new[field], "{field}");
    }
    same_results(&local, &a);
    // collect is idempotent: once more, the same files
    let o = run(cluster.hmcc(&work, &["doe", "collect", a_str]), "collect");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(a.join("analysis.json")).expect("analysis"),
        before
    );
    same_results(&local, &a);

    // 3. eight runs per task: kill one task's process mid-run (a node that dies)
    let b = work.join("b");
    let b_str = b.to_str().expect("path");
    let child = cluster
        .hmcc(
            &work,
            &[
                "doe",
                study,
                "--executor",
                "slurm",
                "--out",
                b_str,
                "--rows-per-task",
                "8",
            ],
        )
        .spawn()
        .expect("hmcc runs");
    let canonical_b = poll(Duration::from_secs(60), "the output directory", || {
        std::fs::canonicalize(&b).ok()
    });
    let pid = poll(Duration::from_secs(120), "task 1 writing rows", || {
        let written = (1..=8)
            .filter(|r| canonical_b.join(format!("rows/{r}.json")).exists())
            .count();
        if written >= 2 {
            run_rows_pid(&canonical_b, 1)
        } else {
            None
        }
    });
    let killed = Command::new("kill")
        .args(["-KILL", &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let o = wait_limited(child, LIMIT, "the Slurm study");
    let err = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "task 1 was killed before its last row: {err}"
    );
    assert!(err.contains("missing runs:"), "{err}");
    assert!(
        err.contains("0 corrupt"),
        "a killed task left a damaged row: {err}"
    );
    let o = run(
        cluster.hmcc(&work, &["doe", "collect", b_str, "--resubmit"]),
        "collect",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    same_results(&local, &b);
    let _ = std::fs::remove_dir_all(&work);
}

/// A fit's result files with the wall time taken out: `fitted.toml`, `fit.json` without its
/// `seconds` and `report.md` without the one line that gives it.
fn fit_files(dir: &Path) -> (String, serde_json::Value, String) {
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).expect(f);
    let mut json: serde_json::Value = serde_json::from_str(&read("fit.json")).expect("fit.json");
    let seconds = json
        .as_object_mut()
        .expect("an object")
        .remove("seconds")
        .expect("fit.json has seconds");
    let timed = format!(" in {:.1} s;", seconds.as_f64().expect("a number"));
    let report = read("report.md");
    assert_eq!(
        report.lines().filter(|l| l.contains(&timed)).count(),
        1,
        "one line of report.md gives the time:\n{report}"
    );
    let report: Vec<&str> = report.lines().filter(|l| !l.contains(&timed)).collect();
    (read("fitted.toml"), json, report.join("\n"))
}

#[test]
fn slurm_fit_equals_the_local_fit_and_resubmits_cancelled_candidates() {
    let _turn = one_cluster();
    let Some(cluster) = Cluster::start() else {
        return;
    };
    let work = scratch("fit");
    let fit = root().join("tests/data/fit/two_inertia_slurm.toml");
    let fit = fit.to_str().expect("utf-8 path");
    let local = work.join("local");
    let o = run(
        cluster.hmcc(&work, &["fit", fit, "--out", local.to_str().expect("path")]),
        "the local fit",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let expected = fit_files(&local);

    // 1. one candidate per task, two at a time; in generation 2 a running and a pending task
    //    are cancelled: both candidates are submitted again and the fit is the same
    let a = work.join("a");
    let child = cluster
        .hmcc(
            &work,
            &[
                "fit",
                fit,
                "--executor",
                "slurm",
                "--out",
                a.to_str().expect("path"),
                "--max-parallel",
                "2",
                "--sbatch-arg=--time=10",
            ],
        )
        .spawn()
        .expect("hmcc runs");
    let id = slurm_job_id(&a.join("generations/2/1/slurm_job_id"));
    let running = poll(Duration::from_secs(120), "a running task", || {
        let tasks = cluster.tasks(&id);
        tasks
            .iter()
            .find(|(_, s)| s == "RUNNING")
            .map(|(t, _)| t.clone())
    });
    cluster.scancel(&running);
    cluster.scancel(&format!("{id}_4"));
    let o = wait_limited(child, LIMIT, "the Slurm fit");
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    // a cancelled task may already have written its candidate (the tasks take well under a
    // second), so the test counts the candidates the fit reports lost: one or both of those
    // two, each submitted again, and nothing else
    let lost: usize = err
        .split("generation 2: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the fit says how many candidates were lost:\n{err}"));
    assert!((1..=2).contains(&lost), "{err}");
    let again = std::fs::read_to_string(a.join("generations/2/2/candidates.txt"))
        .expect("a second submission of generation 2");
    let cancelled = ["4", running.rsplit('_').next().expect("a task id")];
    assert!(
        again.lines().all(|l| cancelled.contains(&l)),
        "only cancelled candidates are submitted again:\n{again}"
    );
    assert_eq!(again.lines().count(), lost, "{again}");
    assert_eq!(fit_files(&a), expected, "the cluster fit differs");

    // 2. all four candidates of a generation in one task
    let b = work.join("b");
    let o = run(
        cluster.hmcc(
            &work,
            &[
                "fit",
                fit,
                "--executor",
                "slurm",
                "--out",
                b.to_str().expect("path"),
                "--rows-per-task",
                "4",
            ],
        ),
        "the Slurm fit",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "generation 2 of fit two_inertia_slurm: 4 candidates, submission 1 in 1 tasks"
        ),
        "{}",
        stderr(&o)
    );
    assert_eq!(fit_files(&b), expected, "the cluster fit differs");
    let _ = std::fs::remove_dir_all(&work);
}

fn hmcc_plain(cwd: &Path, args: &[&str], path: Option<&Path>) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hmcc"));
    c.current_dir(cwd).args(args);
    if let Some(p) = path {
        c.env("PATH", p);
    }
    wait_limited(
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("hmcc runs"),
        LIMIT,
        "hmcc",
    )
}

#[test]
fn slurm_flags_and_directories_are_checked_before_anything_runs() {
    let work = scratch("usage");
    let study = root().join("studies/hm1_switch_l16.toml");
    let study = study.to_str().expect("utf-8 path");
    let fit = root().join("tests/data/fit/two_inertia_slurm.toml");
    let fit = fit.to_str().expect("utf-8 path");
    let cases: [(&[&str], &str); 8] = [
        (
            &["doe", study, "--rows-per-task", "2"],
            "need --executor slurm",
        ),
        (
            &["doe", study, "--executor", "slurm", "--confirm"],
            "local executor only",
        ),
        (
            &["doe", study, "--executor", "slurm", "--rows-per-task", "0"],
            "at least 1",
        ),
        (&["doe", "collect", "nothing_here"], "holds no cluster jobs"),
        (
            &["doe", "run-rows", "nothing_here", "--task", "1"],
            "holds no cluster jobs",
        ),
        (
            &["fit", fit, "--max-parallel", "2"],
            "need --executor slurm",
        ),
        (
            &["fit", fit, "--executor", "slurm", "-j", "2"],
            "local executor only",
        ),
        (
            &[
                "fit",
                "run-candidates",
                "nothing_here",
                "--generation",
                "1",
                "--attempt",
                "1",
                "--task",
                "1",
            ],
            "holds no cluster fit",
        ),
    ];
    for (args, message) in cases {
        let o = hmcc_plain(&work, args, None);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(message), "{args:?}: {}", stderr(&o));
    }
    // without sbatch the submission fails and leaves no job behind: the command can be repeated
    let empty = work.join("no-slurm-here");
    std::fs::create_dir_all(&empty).expect("dir");
    for (command, file) in [("doe", study), ("fit", fit)] {
        let out = work.join(format!("{command}_out"));
        let args = [
            command,
            file,
            "--executor",
            "slurm",
            "--out",
            out.to_str().expect("path"),
        ];
        for _ in 0..2 {
            let o = hmcc_plain(&work, &args, Some(&empty));
            assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
            assert!(stderr(&o).contains("cannot run `sbatch`"), "{}", stderr(&o));
            assert!(!out.join("jobs").exists(), "{args:?} left a job behind");
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}
