//! `hmcc doe --executor slurm` and `hmcc doe collect`: a study as one Slurm job array.
//!
//! Contract: [`run`] plans the study, refuses an output directory that already holds jobs,
//! compiles the model once (a model that does not compile is reported before anything is
//! submitted), writes job directory 1 ([`crate::jobdir`]), submits it as one array
//! (`sbatch --parsable --array=1-N[%M] [--sbatch-arg …] job.sbatch`, N = tasks of
//! `--rows-per-task` runs each), waits until Slurm no longer lists the array (progress from
//! the row files and `squeue`), then collects. [`collect`] merges the row files; when every
//! run has a usable row it writes the report files as the local run does, otherwise it lists
//! the missing and corrupt rows and fails (exit 1) without writing any. With `resubmit` it
//! first submits one new array (the next job directory, same binary, sources and settings)
//! for the missing, corrupt and failed runs, waits for it and collects again. Collecting
//! twice gives the same files. The Slurm commands are found on `PATH` and read `SLURM_CONF`
//! like any client; each task runs `DIR/jobs/<n>/hmcc doe run-rows DIR --job <n> --task I`,
//! so `DIR` must be on a file system that every node sees at the same path.

use crate::compile::{read_input, Session};
use crate::doe::{load_study, output_dir, ModelRunner};
use crate::error::CliError;
use crate::jobdir::{print_status, read_rows, report, Job, JobInputs};
use hmcc_study::TaskSplit;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

/// The `--executor slurm` flags that `hmcc doe` and `hmcc fit` share.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SlurmArgs {
    /// With `--executor slurm`: runs (doe) or candidates (fit) per array task (default: 1, or
    /// the fewest that keep the array within the cluster's MaxArraySize).
    #[arg(long, value_name = "K")]
    pub rows_per_task: Option<usize>,
    /// With `--executor slurm`: array tasks running at once (`--array=1-N%M`).
    #[arg(long, value_name = "M")]
    pub max_parallel: Option<usize>,
    /// With `--executor slurm`: an argument passed on to sbatch, e.g.
    /// `--sbatch-arg=--partition=long` (repeatable).
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
}

impl SlurmArgs {
    /// Whether any of the flags was given (they need `--executor slurm`).
    pub fn any(&self) -> bool {
        self.rows_per_task.is_some() || self.max_parallel.is_some() || !self.sbatch_args.is_empty()
    }
}

/// `hmcc doe STUDY.toml --executor slurm`.
#[derive(Debug, Clone)]
pub struct SlurmRequest {
    /// The study file.
    pub study: PathBuf,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// The array's flags.
    pub slurm: SlurmArgs,
}

/// Slurm's default `MaxArraySize`: task indices 0 to 1000.
const DEFAULT_MAX_ARRAY_SIZE: usize = 1001;

/// `MaxArraySize` of the cluster (`scontrol show config`), or Slurm's default.
pub(crate) fn max_array_size() -> usize {
    Command::new("scontrol")
        .args(["show", "config"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout).lines().find_map(|l| {
                let (k, v) = l.split_once('=')?;
                (k.trim() == "MaxArraySize").then(|| v.trim().parse().ok())?
            })
        })
        .unwrap_or(DEFAULT_MAX_ARRAY_SIZE)
}

/// The split of `runs` runs into tasks: `--rows-per-task`, or the fewest runs per task (at
/// least 1) that keep the array's indices `1..=tasks` below `max_array_size`.
pub(crate) fn choose_split(
    runs: usize,
    rows_per_task: Option<usize>,
    max_array_size: usize,
) -> Result<TaskSplit, CliError> {
    let max_tasks = max_array_size.saturating_sub(1).max(1);
    match rows_per_task {
        Some(0) => Err(CliError::Usage(
            "--rows-per-task must be at least 1".to_string(),
        )),
        Some(k) => {
            let split = TaskSplit { per_task: k };
            if split.tasks(runs) > max_tasks {
                return Err(CliError::Usage(format!(
                    "--rows-per-task {k}: {runs} runs make {} array tasks, but the cluster's MaxArraySize allows {max_tasks}; use --rows-per-task {} or more",
                    split.tasks(runs),
                    TaskSplit::fitting(runs, max_tasks).per_task
                )));
            }
            Ok(split)
        }
        None => Ok(TaskSplit::fitting(runs, max_tasks)),
    }
}

/// Quotes a path for `sh`.
pub(crate) fn shell_quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

/// One job array to submit: its batch script's folder and what each task runs.
pub(crate) struct ArrayJob<'a> {
    /// Folder of the batch script (`job.sbatch`), the task logs (`logs/`) and Slurm's job id
    /// (`slurm_job_id`).
    pub dir: &'a Path,
    /// Slurm's job name.
    pub name: String,
    /// What the array does, for the script's comment and the submission message.
    pub what: String,
    /// The arguments after the job's binary (`DIR/jobs/1/hmcc`); the task index is appended
    /// as `--task $SLURM_ARRAY_TASK_ID`.
    pub args: Vec<String>,
    /// The binary the tasks run.
    pub binary: PathBuf,
    /// Array tasks (`--array=1-N`).
    pub tasks: usize,
    /// Tasks at once (`%M`).
    pub max_parallel: Option<usize>,
    /// Extra sbatch arguments.
    pub sbatch_args: &'a [String],
}

impl ArrayJob<'_> {
    /// The batch script: every task runs the job's own binary on its task index.
    fn script(&self) -> String {
        let mut line = shell_quote(&self.binary.display().to_string());
        for a in &self.args {
            line.push(' ');
            line.push_str(&shell_quote(a));
        }
        format!(
            "#!/bin/sh\n\
             # {what} (written by hmcc)\n\
             #SBATCH --job-name={name}\n\
             #SBATCH --output={logs}/%A_%a.out\n\
             #SBATCH --open-mode=append\n\
             # the job's copies are the model's only sources\n\
             unset HMC_PATH\n\
             exec {line} --task \"$SLURM_ARRAY_TASK_ID\"\n",
            what = self.what,
            name = self.name,
            logs = self.dir.join("logs").display(),
        )
    }

    /// Writes the batch script and submits the array; returns Slurm's job id.
    pub(crate) fn submit(&self) -> Result<String, CliError> {
        let logs = self.dir.join("logs");
        std::fs::create_dir_all(&logs)
            .map_err(|e| CliError::Model(format!("cannot create {}: {e}", logs.display())))?;
        let path = self.dir.join("job.sbatch");
        crate::jobdir::write_atomic(&path, &self.script())?;
        let mut array = format!("--array=1-{}", self.tasks);
        if let Some(m) = self.max_parallel {
            array.push_str(&format!("%{m}"));
        }
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable")
            .arg(&array)
            .args(self.sbatch_args)
            .arg(&path);
        let shown = format!(
            "sbatch --parsable {array} {}{}",
            self.sbatch_args
                .iter()
                .map(|a| format!("{a} "))
                .collect::<String>(),
            path.display()
        );
        let o = cmd.output().map_err(|e| {
            CliError::Model(format!(
                "cannot run `sbatch` ({e}); is this a Slurm login node with sbatch on PATH?"
            ))
        })?;
        if !o.status.success() {
            return Err(CliError::Model(format!(
                "`{shown}` failed: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            )));
        }
        let stdout = String::from_utf8_lossy(&o.stdout);
        let id = stdout
            .trim()
            .split(';')
            .next()
            .filter(|id| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
            .ok_or_else(|| {
                CliError::Model(format!("`{shown}` printed no job id: '{}'", stdout.trim()))
            })?
            .to_string();
        crate::jobdir::write_atomic(&self.dir.join("slurm_job_id"), &format!("{id}\n"))?;
        eprintln!(
            "submitted Slurm job {id}: {} in {} tasks ({shown})",
            self.what, self.tasks
        );
        Ok(id)
    }
}

/// The job array of `job`: every task runs `doe run-rows` on its share of the runs.
fn array_of<'a>(job: &'a Job, out: &Path) -> ArrayJob<'a> {
    ArrayJob {
        dir: &job.dir,
        name: format!("hmcc-{}", job.manifest.study_name),
        what: format!(
            "{} runs of {} (job {}, {} per task)",
            job.runs.len(),
            job.manifest.study_name,
            job.number,
            job.manifest.rows_per_task
        ),
        args: vec![
            "doe".to_string(),
            "run-rows".to_string(),
            out.display().to_string(),
            "--job".to_string(),
            job.number.to_string(),
        ],
        binary: job.dir.join("hmcc"),
        tasks: job.split().tasks(job.runs.len()),
        max_parallel: job.manifest.max_parallel,
        sbatch_args: &job.manifest.sbatch_args,
    }
}

/// Writes the job's batch script and submits its array; returns Slurm's job id. A job that
/// could not be submitted is removed again, so that the command can simply be repeated.
fn submit(job: &Job) -> Result<String, CliError> {
    let submitted = std::fs::canonicalize(&job.out)
        .map_err(|e| CliError::Model(format!("cannot find {}: {e}", job.out.display())))
        .and_then(|out| array_of(job, &out).submit());
    submitted.inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&job.dir);
        // `jobs/` itself only if it is empty now
        if let Some(jobs) = job.dir.parent() {
            let _ = std::fs::remove_dir(jobs);
        }
    })
}

/// The states Slurm lists for the tasks of array `id`, or `None` once it lists none;
/// `Err` when `squeue` cannot be asked.
fn task_states(id: &str) -> Result<Vec<String>, String> {
    let o = Command::new("squeue")
        .args(["-h", "-r", "-j", id, "-o", "%T"])
        .output()
        .map_err(|e| format!("cannot run squeue: {e}"))?;
    let stderr = String::from_utf8_lossy(&o.stderr);
    if !o.status.success() {
        // a job purged from the controller's memory is finished
        if stderr.contains("Invalid job id") {
            return Ok(Vec::new());
        }
        return Err(format!("squeue failed: {}", stderr.trim()));
    }
    Ok(String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| l.trim().to_string())
        .filter(|l| !l.is_empty())
        .collect())
}

/// How many of `wanted` have a file `<n>.json` in `folder` written since `since` (one
/// directory listing).
pub(crate) fn files_written(folder: &Path, wanted: &[usize], since: SystemTime) -> usize {
    let wanted: HashSet<usize> = wanted.iter().copied().collect();
    std::fs::read_dir(folder)
        .map(|d| {
            d.filter_map(|e| {
                let e = e.ok()?;
                let n = e
                    .file_name()
                    .to_str()?
                    .strip_suffix(".json")?
                    .parse()
                    .ok()?;
                let fresh = e.metadata().ok()?.modified().ok()? >= since;
                (fresh && wanted.contains(&n)).then_some(())
            })
            .count()
        })
        .unwrap_or(0)
}

/// How long Slurm may stay unreachable before the wait gives up.
const SLURM_SILENCE: Duration = Duration::from_secs(600);

/// Waits until Slurm lists no task of array `id`. `written` counts the results so far, out
/// of `total`; a line shows them when they or the task counts change. `poll` is the interval
/// between looks; `later` says what to run when the wait gives up.
pub(crate) fn wait_array(
    id: &str,
    total: usize,
    noun: &str,
    poll: Duration,
    written: &dyn Fn() -> usize,
    later: &str,
) -> Result<(), CliError> {
    let mut last = String::new();
    let mut unreachable_since: Option<Instant> = None;
    loop {
        let written = written();
        match task_states(id) {
            Ok(states) => {
                unreachable_since = None;
                let running = states
                    .iter()
                    .filter(|s| matches!(s.as_str(), "RUNNING" | "COMPLETING" | "CONFIGURING"))
                    .count();
                let pending = states.iter().filter(|s| s.as_str() == "PENDING").count();
                let line = format!(
                    "job {id}: {written}/{total} {noun} written, {running} tasks running, {pending} pending"
                );
                if line != last {
                    eprintln!("{line}");
                    last = line;
                }
                if states.is_empty() {
                    return Ok(());
                }
            }
            Err(e) => {
                let since = *unreachable_since.get_or_insert_with(Instant::now);
                if since.elapsed() > SLURM_SILENCE {
                    return Err(CliError::Model(format!(
                        "{e} for {} s; job {id} may still be running: {later}",
                        SLURM_SILENCE.as_secs(),
                    )));
                }
                if last != e {
                    eprintln!("warning: {e} (retrying)");
                    last = e;
                }
            }
        }
        std::thread::sleep(poll);
    }
}

/// Waits until Slurm lists no task of `job`'s array `id`, printing progress when it changes.
fn wait(job: &Job, id: &str, since: SystemTime) -> Result<(), CliError> {
    let total = job.runs.len();
    // one listing of the rows folder and one squeue call per poll; slower for big arrays
    let poll = Duration::from_millis(1000 + (total as u64 / 10).min(29_000));
    let rows = job.out.join("rows");
    wait_array(
        id,
        total,
        "runs",
        poll,
        &|| files_written(&rows, &job.runs, since),
        &format!(
            "run `hmcc doe collect {}` when it is done",
            job.out.display()
        ),
    )
}

/// `hmcc doe STUDY.toml --executor slurm`.
pub fn run(session: &Session, req: &SlurmRequest) -> Result<(), CliError> {
    let study = load_study(&req.study)?;
    read_input(&study.model)?;
    if req.slurm.max_parallel == Some(0) {
        return Err(CliError::Usage(
            "--max-parallel must be at least 1".to_string(),
        ));
    }
    let out = output_dir(&study, &req.study, req.out.as_deref());
    if out.join("jobs").exists() {
        return Err(CliError::Usage(format!(
            "{} already holds a cluster study; run `hmcc doe collect {}` (with --resubmit to finish it), or give another --out",
            out.display(),
            out.display()
        )));
    }
    let runs = study.runs().len();
    let split = choose_split(runs, req.slurm.rows_per_task, max_array_size())?;
    let runner = ModelRunner::new(session, &study);
    let Some(sources) = runner.sources() else {
        // the same compilation again, for its diagnostics
        session.compile(&study.model, study.class.as_deref(), &[])?;
        return Err(CliError::Model(format!(
            "{}: the model compiles but cannot be prepared for simulation",
            study.model.display()
        )));
    };
    let job = Job::create(
        &out,
        session,
        &JobInputs {
            study_file: &req.study,
            study: &study,
            sources,
            rows_per_task: split.per_task,
            max_parallel: req.slurm.max_parallel,
            sbatch_args: req.slurm.sbatch_args.clone(),
        },
    )?;
    let since = SystemTime::now();
    let id = submit(&job)?;
    wait(&job, &id, since)?;
    collect(&out, false)
}

/// `hmcc doe collect DIR [--resubmit]`.
pub fn collect(out: &Path, resubmit: bool) -> Result<(), CliError> {
    let (mut job, mut study, mut collected) = read_rows(out)?;
    print_status(out, &collected);
    if resubmit {
        let runs = collected.to_rerun();
        if !runs.is_empty() {
            let rerun = Job::rerun(out, runs)?;
            let since = SystemTime::now();
            let id = submit(&rerun)?;
            wait(&rerun, &id, since)?;
            (job, study, collected) = read_rows(out)?;
            print_status(out, &collected);
        }
    }
    if !collected.is_complete() {
        return Err(CliError::Model(format!(
            "{} of {} rows are missing or corrupt; nothing written. The tasks' output is in {}/jobs/*/logs/; run `hmcc doe collect {} --resubmit` to simulate them again",
            collected.missing.len() + collected.corrupt.len(),
            collected.runs.len(),
            out.display(),
            out.display()
        )));
    }
    report(out, &job, &study, &collected)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_respects_max_array_size() {
        assert_eq!(
            choose_split(16, None, 1001).ok(),
            Some(TaskSplit { per_task: 1 })
        );
        assert_eq!(
            choose_split(100_000, None, 1001).ok(),
            Some(TaskSplit { per_task: 100 })
        );
        assert_eq!(
            choose_split(16, Some(5), 1001).ok(),
            Some(TaskSplit { per_task: 5 })
        );
        assert!(choose_split(16, Some(0), 1001).is_err());
        let e = choose_split(5000, Some(1), 1001).unwrap_err().to_string();
        assert!(e.contains("--rows-per-task 5 or more"), "{e}");
    }

    #[test]
    fn shell_quoting_survives_quotes() {
        assert_eq!(shell_quote("/a b/c"), "'/a b/c'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
    }
}
