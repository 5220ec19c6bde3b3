//! The job directory of a study run on a cluster, what one array task does in it
//! (`hmcc doe run-rows`), and reading its row files back.
//!
//! Contract: a study's output directory `DIR` (`--out`) holds
//!
//! - `DIR/jobs/<n>/`: one directory per submitted array (1 for the study, 2, 3 … for
//!   resubmissions), self-contained: `job.json` (the [`JobManifest`]), `runs.txt` (the run
//!   list: 1-based run numbers, one a line; task `t` takes the entries
//!   `(t-1)·K+1 ..= t·K`, `K` = `rows_per_task`), `hmcc` (a copy of the submitting binary, so
//!   that every task runs the same code), `src/` (the study file, the model and the library
//!   files exactly as the submitting compilation read them, at their paths relative to their
//!   common folder; the standard library is inside the binary), and the scheduler's files
//!   (`job.sbatch`, `logs/`, `slurm_job_id`, written by [`crate::slurm`]);
//! - `DIR/rows/<run>.json`: one row file per run ([`hmcc_study::RowRecord`]), written by the
//!   task that simulated it to a temporary name in the same directory, flushed to disk and
//!   renamed, so a reader sees the whole file or none.
//!
//! [`run_rows`] simulates a task's runs on the job's own copies (`HMC_PATH` is not consulted)
//! through the same [`ModelRunner`] and [`hmcc_study::run_one`] as the local executor, so the
//! responses are bit-identical to a local run of the same binary. A run whose row file is
//! already there and records a success is not simulated again. [`read_rows`] merges the row
//! files of the study's runs; [`report`] writes the same report files as the local run.

use crate::compile::{read_input, Session};
use crate::doe::{load_study, write_reports, ModelRunner};
use crate::error::CliError;
use hmcc_runtime::result::SimStats;
use hmcc_study::{analyze, merge, run_one, Collected, RowRecord, Runner, SolverCounts, Study};
use hmcc_study::{RunPlan, TaskSplit};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write as _;
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

/// The `format` field of `job.json`.
const JOB_FORMAT: &str = "hmcc-job/1";

/// What a task needs to know about its job (`DIR/jobs/<n>/job.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobManifest {
    /// Always `hmcc-job/1`.
    pub format: String,
    /// The study's name.
    pub study_name: String,
    /// The study file, relative to the job directory.
    pub study: PathBuf,
    /// The model file, relative to the job directory.
    pub model: PathBuf,
    /// The model path as the study named it (shown in the report).
    pub model_shown: PathBuf,
    /// Library roots (the `--lib` and `HMC_PATH` roots files were read from, in search
    /// order), relative to the job directory.
    pub libs: Vec<PathBuf>,
    /// Runs per array task.
    pub rows_per_task: usize,
    /// Tasks running at once (`%M` of `--array`), if limited.
    pub max_parallel: Option<usize>,
    /// Extra `sbatch` arguments (`--sbatch-arg`), kept for resubmissions.
    pub sbatch_args: Vec<String>,
    /// Version of the binary copied into the job.
    pub hmcc_version: String,
}

/// One job directory and its run list.
#[derive(Debug, Clone)]
pub struct Job {
    /// The study's output directory.
    pub out: PathBuf,
    /// 1-based job number (`DIR/jobs/<n>`).
    pub number: usize,
    /// The job directory.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: JobManifest,
    /// 1-based run numbers of the study that this job simulates.
    pub runs: Vec<usize>,
}

fn io_err(what: &str, path: &Path, e: std::io::Error) -> CliError {
    CliError::Model(format!("cannot {what} {}: {e}", path.display()))
}

/// Writes `text` to `path` whole or not at all: a temporary file in the same directory,
/// flushed to disk, then renamed over `path`.
pub fn write_atomic(path: &Path, text: &str) -> Result<(), CliError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.{}.tmp", host(), std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        // the rename itself reaches the disk with the directory
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io_err("write", path, e)
    })
}

/// The name of this machine: Slurm's node name in a task, else the kernel's host name.
pub(crate) fn host() -> String {
    std::env::var("SLURMD_NODENAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".to_string())
}

/// Simulations an array task runs at once: `SLURM_CPUS_PER_TASK`, or 1 outside Slurm.
pub(crate) fn task_threads() -> usize {
    std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|n| n.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or(1)
}

/// The array task this process runs as (`JOBID_TASK`), outside Slurm `None`.
pub(crate) fn task_name() -> Option<String> {
    match (
        std::env::var("SLURM_ARRAY_JOB_ID"),
        std::env::var("SLURM_ARRAY_TASK_ID"),
    ) {
        (Ok(j), Ok(t)) => Some(format!("{j}_{t}")),
        _ => None,
    }
}

/// The row file of 1-based `run`.
pub fn row_path(out: &Path, run: usize) -> PathBuf {
    out.join("rows").join(format!("{run}.json"))
}

pub(crate) fn jobs_dir(out: &Path) -> PathBuf {
    out.join("jobs")
}

/// Absolute, symlink-free form of an existing path.
fn canonical(path: &Path) -> Result<PathBuf, CliError> {
    std::fs::canonicalize(path).map_err(|e| io_err("find", path, e))
}

/// The deepest folder that holds every path of `paths` (absolute, canonical).
fn common_folder(paths: &[PathBuf]) -> PathBuf {
    let mut common: Vec<Component> = match paths.first() {
        Some(p) => p.parent().unwrap_or(p).components().collect(),
        None => return PathBuf::from("/"),
    };
    for p in &paths[1..] {
        let parts: Vec<Component> = p.parent().unwrap_or(p).components().collect();
        let same = common
            .iter()
            .zip(&parts)
            .take_while(|(a, b)| a == b)
            .count();
        common.truncate(same);
    }
    common.iter().collect()
}

/// The library roots of `session` in search order: `--lib`, then `HMC_PATH`.
fn search_roots(session: &Session) -> Vec<PathBuf> {
    let mut roots = session.libs.clone();
    if let Ok(p) = std::env::var("HMC_PATH") {
        roots.extend(p.split(':').filter(|s| !s.is_empty()).map(PathBuf::from));
    }
    roots
}

/// What a new job directory is made of.
pub struct JobInputs<'a> {
    /// The study file as given.
    pub study_file: &'a Path,
    /// The validated study.
    pub study: &'a Study,
    /// The sources of the submitting compilation.
    pub sources: &'a hmcc_lang::SourceMap,
    /// Runs per task.
    pub rows_per_task: usize,
    /// Tasks at once.
    pub max_parallel: Option<usize>,
    /// Extra sbatch arguments.
    pub sbatch_args: Vec<String>,
}

/// The sources copied into a job directory's `src/`, at their paths relative to the deepest
/// folder that holds them all and the library roots they came from.
pub struct Staged {
    /// That common folder (canonical).
    base: PathBuf,
    /// The library roots files were read from, in search order, relative to the job
    /// directory.
    pub libs: Vec<PathBuf>,
}

impl Staged {
    /// Copies `inputs` (read from disk) and every file of `sources` that is not the built-in
    /// standard library into `dir/src/`.
    pub fn copy(
        dir: &Path,
        session: &Session,
        inputs: &[&Path],
        sources: &hmcc_lang::SourceMap,
    ) -> Result<Staged, CliError> {
        let src = dir.join("src");
        std::fs::create_dir_all(&src).map_err(|e| io_err("create", &src, e))?;
        // the files to copy: (canonical path, text as compiled)
        let mut files: Vec<(PathBuf, String)> = Vec::new();
        for input in inputs {
            let p = canonical(input)?;
            if !files.iter().any(|(q, _)| *q == p) {
                files.push((p, read_input(input)?));
            }
        }
        for (_, f) in sources.iter() {
            if f.name.starts_with("<stdlib>/") {
                continue;
            }
            let p = canonical(Path::new(&f.name))?;
            if !files.iter().any(|(q, _)| *q == p) {
                files.push((p, f.text.clone()));
            }
        }
        let roots: Vec<PathBuf> = search_roots(session)
            .iter()
            .filter_map(|r| std::fs::canonicalize(r).ok())
            .filter(|r| files.iter().any(|(p, _)| p.starts_with(r)))
            .collect();
        let mut all: Vec<PathBuf> = files.iter().map(|(p, _)| p.clone()).collect();
        // a root is a folder: its own path (with a dummy file name) keeps it inside
        all.extend(roots.iter().map(|r| r.join("x")));
        let mut staged = Staged {
            base: common_folder(&all),
            libs: Vec::new(),
        };
        staged.libs = roots.iter().map(|r| staged.rel_canonical(r)).collect();
        for (p, text) in &files {
            let target = dir.join(staged.rel_canonical(p));
            if let Some(parent) = target.parent() {
                std::fs::create_dir_all(parent).map_err(|e| io_err("create", parent, e))?;
            }
            std::fs::write(&target, text).map_err(|e| io_err("write", &target, e))?;
        }
        copy_binary(dir)?;
        Ok(staged)
    }

    fn rel_canonical(&self, p: &Path) -> PathBuf {
        Path::new("src").join(p.strip_prefix(&self.base).unwrap_or(p))
    }

    /// Where the copy of `path` (an existing file) is, relative to the job directory.
    pub fn rel(&self, path: &Path) -> Result<PathBuf, CliError> {
        Ok(self.rel_canonical(&canonical(path)?))
    }
}

impl Job {
    /// Creates `DIR/jobs/1` for every run of the study: copies the binary, the study, the
    /// model and the library files the compilation read.
    pub fn create(out: &Path, session: &Session, inputs: &JobInputs<'_>) -> Result<Job, CliError> {
        let dir = jobs_dir(out).join("1");
        std::fs::create_dir_all(out.join("rows"))
            .map_err(|e| io_err("create", &out.join("rows"), e))?;
        let staged = Staged::copy(&dir, session, &[inputs.study_file], inputs.sources)?;
        let manifest = JobManifest {
            format: JOB_FORMAT.to_string(),
            study_name: inputs.study.name.clone(),
            study: staged.rel(inputs.study_file)?,
            model: staged.rel(&inputs.study.model)?,
            model_shown: inputs.study.model.clone(),
            libs: staged.libs.clone(),
            rows_per_task: inputs.rows_per_task,
            max_parallel: inputs.max_parallel,
            sbatch_args: inputs.sbatch_args.clone(),
            hmcc_version: env!("CARGO_PKG_VERSION").to_string(),
        };
        let runs: Vec<usize> = (1..=inputs.study.runs().len()).collect();
        Job::finish(out, 1, dir, manifest, runs)
    }

    /// Creates the next job directory for `runs` of the study of job 1: the same binary,
    /// sources and settings.
    pub fn rerun(out: &Path, runs: Vec<usize>) -> Result<Job, CliError> {
        let first = Job::open(out, Some(1))?;
        let number = Job::numbers(out)?.last().copied().unwrap_or(1) + 1;
        let dir = jobs_dir(out).join(number.to_string());
        std::fs::create_dir_all(&dir).map_err(|e| io_err("create", &dir, e))?;
        copy_tree(&first.dir.join("src"), &dir.join("src"))?;
        let bin = dir.join("hmcc");
        if std::fs::hard_link(first.dir.join("hmcc"), &bin).is_err() {
            std::fs::copy(first.dir.join("hmcc"), &bin).map_err(|e| io_err("write", &bin, e))?;
        }
        Job::finish(out, number, dir, first.manifest, runs)
    }

    fn finish(
        out: &Path,
        number: usize,
        dir: PathBuf,
        manifest: JobManifest,
        runs: Vec<usize>,
    ) -> Result<Job, CliError> {
        let json = serde_json::to_string_pretty(&manifest)
            .map_err(|e| CliError::Model(format!("job manifest: {e}")))?;
        let list: String = runs.iter().map(|r| format!("{r}\n")).collect();
        write_atomic(&dir.join("runs.txt"), &list)?;
        write_atomic(&dir.join("job.json"), &(json + "\n"))?;
        Ok(Job {
            out: out.to_path_buf(),
            number,
            dir,
            manifest,
            runs,
        })
    }

    /// The job numbers present under `DIR/jobs`, ascending.
    fn numbers(out: &Path) -> Result<Vec<usize>, CliError> {
        let jobs = jobs_dir(out);
        let entries = std::fs::read_dir(&jobs).map_err(|e| {
            CliError::Usage(format!(
                "{} holds no cluster jobs ({e}); start one with `hmcc doe STUDY.toml --executor slurm --out {}`",
                out.display(),
                out.display()
            ))
        })?;
        let mut numbers: Vec<usize> = entries
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
            .collect();
        numbers.sort_unstable();
        Ok(numbers)
    }

    /// Opens job `number` of `out` (default: the last one).
    pub fn open(out: &Path, number: Option<usize>) -> Result<Job, CliError> {
        let numbers = Job::numbers(out)?;
        let number = match number {
            Some(n) if numbers.contains(&n) => n,
            Some(n) => {
                return Err(CliError::Usage(format!(
                    "{} has no job {n} (jobs: {})",
                    jobs_dir(out).display(),
                    numbers
                        .iter()
                        .map(usize::to_string)
                        .collect::<Vec<_>>()
                        .join(", ")
                )))
            }
            None => numbers.last().copied().ok_or_else(|| {
                CliError::Usage(format!("{} has no job directory", jobs_dir(out).display()))
            })?,
        };
        let dir = jobs_dir(out).join(number.to_string());
        let path = dir.join("job.json");
        let manifest: JobManifest = serde_json::from_str(&read_input(&path)?)
            .map_err(|e| CliError::Usage(format!("{}: not a job manifest: {e}", path.display())))?;
        if manifest.format != JOB_FORMAT {
            return Err(CliError::Usage(format!(
                "{}: format '{}', this hmcc reads '{JOB_FORMAT}'",
                path.display(),
                manifest.format
            )));
        }
        let list = dir.join("runs.txt");
        let runs = read_input(&list)?
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                l.trim().parse::<usize>().map_err(|_| {
                    CliError::Usage(format!(
                        "{}:{}: '{l}' is not a run number",
                        list.display(),
                        i + 1
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Job {
            out: out.to_path_buf(),
            number,
            dir,
            manifest,
            runs,
        })
    }

    /// The study as the job's copy describes it; its model is the job's copy.
    pub fn study(&self) -> Result<Study, CliError> {
        let mut study = load_study(&self.dir.join(&self.manifest.study))?;
        study.model = self.dir.join(&self.manifest.model);
        Ok(study)
    }

    /// The compilation session of the job: its own library roots only.
    pub fn session(&self) -> Session {
        Session {
            libs: self
                .manifest
                .libs
                .iter()
                .map(|l| self.dir.join(l))
                .collect(),
        }
    }

    /// The task split of this job.
    pub fn split(&self) -> TaskSplit {
        TaskSplit {
            per_task: self.manifest.rows_per_task,
        }
    }
}

/// Copies the running binary to `dir/hmcc`.
fn copy_binary(dir: &Path) -> Result<(), CliError> {
    let exe = std::env::current_exe()
        .map_err(|e| CliError::Model(format!("cannot find the hmcc binary: {e}")))?;
    let target = dir.join("hmcc");
    std::fs::copy(&exe, &target).map_err(|e| io_err("write", &target, e))?;
    Ok(())
}

/// Copies a directory tree of regular files.
fn copy_tree(from: &Path, to: &Path) -> Result<(), CliError> {
    std::fs::create_dir_all(to).map_err(|e| io_err("create", to, e))?;
    for entry in std::fs::read_dir(from).map_err(|e| io_err("read", from, e))? {
        let entry = entry.map_err(|e| io_err("read", from, e))?;
        let (src, dst) = (entry.path(), to.join(entry.file_name()));
        if src.is_dir() {
            copy_tree(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(|e| io_err("write", &dst, e))?;
        }
    }
    Ok(())
}

/// A runner that keeps each run's solver statistics beside its responses.
struct Recording<'a> {
    inner: &'a ModelRunner<'a>,
    stats: Mutex<HashMap<usize, SimStats>>,
}

impl Runner for Recording<'_> {
    fn run(
        &self,
        run_index: usize,
        params: &[(String, f64)],
    ) -> Result<Vec<(String, f64)>, String> {
        let m = self.inner.measure_full(params)?;
        if let Ok(mut s) = self.stats.lock() {
            s.insert(run_index, m.result.stats);
        }
        Ok(m.values)
    }
}

/// The row file of `plan` when it is there, belongs to it and records a success.
fn done_already(out: &Path, study: &Study, plan: &RunPlan) -> bool {
    std::fs::read_to_string(row_path(out, plan.index + 1))
        .ok()
        .and_then(|t| RowRecord::parse(&t).ok())
        .is_some_and(|r| r.error.is_none() && r.check(study, plan).is_ok())
}

/// `hmcc doe run-rows DIR --task I [--job N]`: simulates the runs of task `I` of job `N`
/// (default the last) and writes their row files. Runs `SLURM_CPUS_PER_TASK` simulations at
/// once (1 outside Slurm).
pub fn run_rows(out: &Path, job: Option<usize>, task: usize) -> Result<(), CliError> {
    let job = Job::open(out, job)?;
    let range = job.split().range(job.runs.len(), task).ok_or_else(|| {
        CliError::Usage(format!(
            "--task {task}: job {} has tasks 1 to {}",
            job.number,
            job.split().tasks(job.runs.len())
        ))
    })?;
    let study = job.study()?;
    let plans = study.runs();
    let mine: Vec<&RunPlan> = job.runs[range]
        .iter()
        .map(|&r| {
            plans.get(r.wrapping_sub(1)).ok_or_else(|| {
                CliError::Usage(format!(
                    "{}: run {r} is not a run of {} (1 to {})",
                    job.dir.join("runs.txt").display(),
                    study.name,
                    plans.len()
                ))
            })
        })
        .collect::<Result<_, _>>()?;
    let session = job.session();
    let runner = ModelRunner::new(&session, &study);
    let recording = Recording {
        inner: &runner,
        stats: Mutex::new(HashMap::new()),
    };
    let threads = task_threads();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| CliError::Model(format!("cannot start {threads} threads: {e}")))?;
    let task_name = task_name();
    let host = host();
    let outcomes: Vec<Result<(), CliError>> = pool.install(|| {
        mine.par_iter()
            .map(|&plan| {
                let run = plan.index + 1;
                if done_already(out, &study, plan) {
                    eprintln!("run {run}: row file present, not simulated again");
                    return Ok(());
                }
                let result = run_one(&study, &recording, plan.clone());
                let solver = recording
                    .stats
                    .lock()
                    .ok()
                    .and_then(|mut s| s.remove(&plan.index))
                    .map(|s| SolverCounts {
                        steps: s.steps,
                        residual_evals: s.residual_evals,
                        jacobian_evals: s.jacobian_evals,
                        events: s.events,
                        init_seconds: s.init_seconds,
                        integration_seconds: s.integration_seconds,
                    });
                if let Some(e) = &result.error {
                    eprintln!("run {run} failed: {e}");
                }
                let record = RowRecord::new(&study, &result, solver, &host, task_name.clone());
                write_atomic(&row_path(out, run), &record.to_json())?;
                eprintln!("run {run}: {:.3} s on {host}", result.seconds);
                Ok(())
            })
            .collect()
    });
    outcomes.into_iter().collect()
}

/// Reads the row files of every run of job 1's study.
pub fn read_rows(out: &Path) -> Result<(Job, Study, Collected), CliError> {
    let job = Job::open(out, Some(1))?;
    let study = job.study()?;
    let texts: Vec<Option<Result<String, String>>> = (1..=study.runs().len())
        .map(|run| {
            let path = row_path(out, run);
            match std::fs::read(&path) {
                Ok(bytes) => Some(
                    String::from_utf8(bytes)
                        .map_err(|_| "the file is not UTF-8 text (damaged)".to_string()),
                ),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
                Err(e) => Some(Err(format!("cannot read it: {e}"))),
            }
        })
        .collect();
    let collected = merge(&study, &texts);
    Ok((job, study, collected))
}

/// Prints what is missing, corrupt or failed among the rows.
pub fn print_status(out: &Path, collected: &Collected) {
    let total = collected.runs.len();
    let usable = collected.runs.iter().filter(|r| r.is_some()).count();
    eprintln!(
        "{}: {usable} of {total} rows collected ({} missing, {} corrupt, {} failed)",
        out.display(),
        collected.missing.len(),
        collected.corrupt.len(),
        collected.failed.len()
    );
    let list = |v: &[usize]| v.iter().map(usize::to_string).collect::<Vec<_>>().join(" ");
    if !collected.missing.is_empty() {
        eprintln!("  missing runs: {}", list(&collected.missing));
    }
    for c in &collected.corrupt {
        eprintln!(
            "  corrupt run {}: {}: {}",
            c.run,
            row_path(out, c.run).display(),
            c.reason
        );
    }
    if !collected.failed.is_empty() {
        eprintln!("  failed runs: {}", list(&collected.failed));
    }
}

/// Analyses complete rows and writes the report files into `out`, as the local run does.
pub fn report(out: &Path, job: &Job, study: &Study, collected: &Collected) -> Result<(), CliError> {
    let results = collected.results().ok_or_else(|| {
        CliError::Model(format!(
            "{}: rows are missing; nothing written",
            out.display()
        ))
    })?;
    if results.runs.iter().all(|r| r.error.is_some()) {
        return Err(CliError::Model(format!(
            "all {} runs of {} failed",
            results.runs.len(),
            study.name
        )));
    }
    for r in results.runs.iter().filter(|r| r.error.is_some()) {
        eprintln!(
            "run {} (row {}, repeat {}) failed: {}",
            r.plan.index + 1,
            r.plan.row,
            r.plan.repeat,
            r.error.as_deref().unwrap_or("")
        );
    }
    // the report names the model as the study does, not the job's copy
    let mut shown = study.clone();
    shown.model = job.manifest.model_shown.clone();
    let analysis = analyze(&shown, &results);
    write_reports(
        &shown,
        Some(&results),
        &analysis,
        "",
        Path::new(""),
        Some(out),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_folder_of_files_and_roots() {
        let p = |s: &str| PathBuf::from(s);
        assert_eq!(
            common_folder(&[p("/r/studies/s.toml"), p("/r/models/m.hmc")]),
            p("/r")
        );
        assert_eq!(common_folder(&[p("/r/models/m.hmc")]), p("/r/models"));
        assert_eq!(
            common_folder(&[p("/r/a/s.toml"), p("/r/a/m.hmc"), p("/lib/x")]),
            p("/")
        );
    }
}
