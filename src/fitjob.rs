//! `hmcc fit --executor slurm`: every generation of candidates as one Slurm job array, and
//! what one array task runs (`hmcc fit run-candidates`).
//!
//! Contract: the fit's output directory `DIR` (`--out`) holds
//!
//! - `DIR/jobs/1/`: written once before the search, self-contained like a study's job
//!   directory ([`crate::jobdir`]): `job.json` (the [`FitJobManifest`]), `hmcc` (a copy of
//!   the submitting binary) and `src/` (the fit file, its reference CSVs, the model and the
//!   library files as the submitting compilation read them);
//! - `DIR/generations/<g>/candidates.json`: the candidates of the `g`-th batch the optimizer
//!   hands over (1-based; the start, the generations, then the sensitivity batch), their
//!   values as IEEE-754 bit patterns;
//! - `DIR/generations/<g>/<c>.json`: the outputs of candidate `c` (1-based): per run of the
//!   problem, the recorded times, columns and metrics as bit patterns, or the run's error;
//!   written by the task to a temporary name, flushed and renamed;
//! - `DIR/generations/<g>/<a>/`: submission `a` of that batch: `candidates.txt` (the
//!   candidate numbers, one a line; task `t` takes entries `(t-1)·K+1 ..= t·K`), the batch
//!   script, the task logs and Slurm's job id.
//!
//! [`SlurmExecutor`] is an [`Executor`]: it writes a batch, submits one array (`sbatch
//! --array=1-N[%M]`), waits until Slurm lists none of its tasks, and reads the result files.
//! A candidate without a usable result (its task cancelled, killed or lost with its node, or
//! the file damaged) is submitted once more in a second array; only if that fails too does it
//! become a failed run, which the optimizer penalizes. A submission or wait that fails (no
//! `sbatch`, the controller silent for 10 minutes) is fatal: every later batch fails at once
//! and [`SlurmExecutor::fatal`] returns the error for the command to report. Each task
//! ([`run_candidates`]) rebuilds the problem and the shared compilation from the job's copies
//! and evaluates its candidates with the same local executor as `hmcc fit`, so the outputs,
//! and with them the whole search, equal the local fit's bit for bit.

use crate::compile::{read_input, Session};
use crate::error::CliError;
use crate::fit::{prepare, Prepared};
use crate::jobdir::{host, jobs_dir, task_name, task_threads, write_atomic, Staged};
use crate::slurm::{choose_split, files_written, max_array_size, wait_array, ArrayJob, SlurmArgs};
use hmcc_fit::spec::TargetKind;
use hmcc_fit::{Executor, Problem, RunOutput};
use hmcc_study::TaskSplit;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cell::{Cell, RefCell};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime};

/// The `format` field of a fit's `job.json`.
const FIT_JOB_FORMAT: &str = "hmcc-fit-job/1";
/// The `format` field of `candidates.json`.
const CANDIDATES_FORMAT: &str = "hmcc-fit-candidates/1";
/// The `format` field of a candidate's result file.
const RESULT_FORMAT: &str = "hmcc-fit-result/1";
/// Submissions of one batch before a candidate without a result counts as failed.
const ATTEMPTS: usize = 2;
/// Interval between looks at the array while it runs.
const POLL: Duration = Duration::from_millis(500);

/// What a task needs to know about the fit (`DIR/jobs/1/job.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitJobManifest {
    /// Always `hmcc-fit-job/1`.
    pub format: String,
    /// The fit's name.
    pub fit_name: String,
    /// The fit file's copy, relative to the job directory.
    pub fit: PathBuf,
    /// The fit file as the command named it (messages name it so).
    pub fit_shown: String,
    /// The folder the fit file's paths were resolved against on the submitting host.
    pub fit_dir: PathBuf,
    /// Each file the fit names (model, reference CSVs), as resolved there, and its copy
    /// relative to the job directory.
    pub files: Vec<(PathBuf, PathBuf)>,
    /// Library roots, relative to the job directory.
    pub libs: Vec<PathBuf>,
    /// Candidates per array task.
    pub rows_per_task: usize,
    /// Tasks running at once, if limited.
    pub max_parallel: Option<usize>,
    /// Extra `sbatch` arguments.
    pub sbatch_args: Vec<String>,
    /// Version of the binary copied into the job.
    pub hmcc_version: String,
}

/// A batch of candidates (`candidates.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Batch {
    format: String,
    generation: usize,
    /// Per candidate, its parameter values as bit patterns.
    candidates: Vec<Vec<u64>>,
}

/// One run's outcome in a result file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
enum RunRecord {
    /// The run's output, numbers as bit patterns.
    Output {
        time: Vec<u64>,
        columns: Vec<Vec<u64>>,
        metrics: Vec<u64>,
    },
    /// Why the run failed.
    Error(String),
}

/// The result file of one candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CandidateResult {
    format: String,
    generation: usize,
    candidate: usize,
    /// The candidate's values as bit patterns (the file must belong to them).
    values: Vec<u64>,
    runs: Vec<RunRecord>,
    host: String,
    seconds: f64,
    task: Option<String>,
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

fn floats(v: &[u64]) -> Vec<f64> {
    v.iter().map(|&b| f64::from_bits(b)).collect()
}

impl RunRecord {
    fn new(r: &Result<RunOutput, String>) -> RunRecord {
        match r {
            Ok(o) => RunRecord::Output {
                time: bits(&o.time),
                columns: o.columns.iter().map(|c| bits(c)).collect(),
                metrics: bits(&o.metrics),
            },
            Err(e) => RunRecord::Error(e.clone()),
        }
    }

    fn output(&self) -> Result<RunOutput, String> {
        match self {
            RunRecord::Output {
                time,
                columns,
                metrics,
            } => Ok(RunOutput {
                time: floats(time),
                columns: columns.iter().map(|c| floats(c)).collect(),
                metrics: floats(metrics),
            }),
            RunRecord::Error(e) => Err(e.clone()),
        }
    }
}

fn io_err(what: &str, path: &Path, e: std::io::Error) -> CliError {
    CliError::Model(format!("cannot {what} {}: {e}", path.display()))
}

fn to_json<T: Serialize>(value: &T) -> Result<String, CliError> {
    serde_json::to_string(value)
        .map(|s| s + "\n")
        .map_err(|e| CliError::Model(format!("cannot write JSON: {e}")))
}

fn generation_dir(out: &Path, g: usize) -> PathBuf {
    out.join("generations").join(g.to_string())
}

fn result_path(out: &Path, g: usize, candidate: usize) -> PathBuf {
    generation_dir(out, g).join(format!("{candidate}.json"))
}

/// The outputs in the result file of `candidate` of batch `g`, if it is whole and belongs to
/// `values` and `runs` runs; else why not.
fn read_result(
    out: &Path,
    g: usize,
    candidate: usize,
    values: &[f64],
    runs: usize,
) -> Result<Vec<Result<RunOutput, String>>, String> {
    let path = result_path(out, g, candidate);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("cannot read it: {e}"))?;
    let r: CandidateResult =
        serde_json::from_str(&text).map_err(|e| format!("not a result file ({e})"))?;
    if r.format != RESULT_FORMAT
        || r.generation != g
        || r.candidate != candidate
        || r.values != bits(values)
        || r.runs.len() != runs
    {
        return Err("it belongs to another candidate or fit".to_string());
    }
    Ok(r.runs.iter().map(RunRecord::output).collect())
}

/// The fit's job directory.
struct FitJob {
    dir: PathBuf,
    manifest: FitJobManifest,
}

impl FitJob {
    fn open(out: &Path) -> Result<FitJob, CliError> {
        let dir = jobs_dir(out).join("1");
        let path = dir.join("job.json");
        if !path.exists() {
            return Err(CliError::Usage(format!(
                "{} holds no cluster fit; start one with `hmcc fit FIT.toml --executor slurm --out {}`",
                out.display(),
                out.display()
            )));
        }
        let manifest: FitJobManifest = serde_json::from_str(&read_input(&path)?).map_err(|e| {
            CliError::Usage(format!("{}: not a fit job manifest: {e}", path.display()))
        })?;
        if manifest.format != FIT_JOB_FORMAT {
            return Err(CliError::Usage(format!(
                "{}: format '{}', this hmcc reads '{FIT_JOB_FORMAT}'",
                path.display(),
                manifest.format
            )));
        }
        Ok(FitJob { dir, manifest })
    }

    fn split(&self) -> TaskSplit {
        TaskSplit {
            per_task: self.manifest.rows_per_task,
        }
    }

    /// The job's copy of a file the fit names (the path itself if the job has none).
    fn copy_of(&self, path: &Path) -> PathBuf {
        self.manifest
            .files
            .iter()
            .find(|(original, _)| original == path)
            .map_or_else(|| path.to_path_buf(), |(_, rel)| self.dir.join(rel))
    }
}

/// Runs each batch of candidates as one Slurm job array (see the module header).
pub struct SlurmExecutor {
    out: PathBuf,
    job: FitJob,
    /// Batches handed over so far.
    generation: Cell<usize>,
    /// Arrays that Slurm accepted.
    submitted: Cell<usize>,
    /// The error that stopped the cluster work, if any.
    fatal: RefCell<Option<CliError>>,
}

impl SlurmExecutor {
    /// Writes the fit's job directory `out/jobs/1` for the fit file `file` (paths resolved
    /// against `dir`) and its prepared problem. An `out` that holds a cluster job already is
    /// refused.
    pub(crate) fn create(
        session: &Session,
        file: &Path,
        dir: &Path,
        prepared: &Prepared<'_>,
        out: &Path,
        options: &SlurmArgs,
    ) -> Result<SlurmExecutor, CliError> {
        if options.max_parallel == Some(0) {
            return Err(CliError::Usage(
                "--max-parallel must be at least 1".to_string(),
            ));
        }
        let problem = &prepared.problem;
        let population = match problem.spec.optimizer.method {
            hmcc_fit::Method::Cmaes => problem
                .spec
                .optimizer
                .population
                .unwrap_or_else(|| hmcc_fit::optimize::default_population(problem.dimension())),
            hmcc_fit::Method::NelderMead => problem.dimension() + 1,
        }
        .max(2 * problem.dimension());
        let split = choose_split(population, options.rows_per_task, max_array_size())?;
        if jobs_dir(out).exists() {
            return Err(CliError::Usage(format!(
                "{} already holds a cluster fit; remove it or give another --out",
                out.display()
            )));
        }
        let Some((compiled, _)) = &prepared.runs.base else {
            return Err(CliError::Model(
                "the fit's model has no shared compilation".to_string(),
            ));
        };
        let mut named: Vec<PathBuf> = vec![problem.spec.model.clone()];
        for t in &problem.spec.targets {
            if let TargetKind::Trajectory { file, .. } = &t.kind {
                if !named.contains(file) {
                    named.push(file.clone());
                }
            }
        }
        let job_dir = jobs_dir(out).join("1");
        let mut inputs: Vec<&Path> = vec![file];
        inputs.extend(named.iter().map(PathBuf::as_path));
        let staged = Staged::copy(&job_dir, session, &inputs, &compiled.flattened.sources)
            .inspect_err(|_| {
                let _ = std::fs::remove_dir_all(jobs_dir(out));
            })?;
        let files = named
            .iter()
            .map(|p| Ok((p.clone(), staged.rel(p)?)))
            .collect::<Result<Vec<_>, CliError>>()?;
        let manifest = FitJobManifest {
            format: FIT_JOB_FORMAT.to_string(),
            fit_name: problem.spec.name.clone(),
            fit: staged.rel(file)?,
            fit_shown: file.display().to_string(),
            fit_dir: dir.to_path_buf(),
            files,
            libs: staged.libs.clone(),
            rows_per_task: split.per_task,
            max_parallel: options.max_parallel,
            sbatch_args: options.sbatch_args.clone(),
            hmcc_version: env!("CARGO_PKG_VERSION").to_string(),
        };
        let json = serde_json::to_string_pretty(&manifest)
            .map_err(|e| CliError::Model(format!("job manifest: {e}")))?;
        write_atomic(&job_dir.join("job.json"), &(json + "\n"))?;
        let out = std::fs::canonicalize(out).map_err(|e| io_err("find", out, e))?;
        Ok(SlurmExecutor {
            out,
            job: FitJob {
                dir: job_dir,
                manifest,
            },
            generation: Cell::new(0),
            submitted: Cell::new(0),
            fatal: RefCell::new(None),
        })
    }

    /// The error that stopped the cluster work, if one did. When Slurm accepted no array at
    /// all, the job directory is removed again, so that the command can simply be repeated.
    pub(crate) fn fatal(&self) -> Option<CliError> {
        let e = self.fatal.borrow().clone()?;
        if self.submitted.get() == 0 {
            let _ = std::fs::remove_dir_all(jobs_dir(&self.out));
            let _ = std::fs::remove_dir_all(self.out.join("generations"));
            // the output directory itself only if it is empty now
            let _ = std::fs::remove_dir(&self.out);
        }
        Some(e)
    }

    /// Submits batch `g` of `candidates` until each has a result or [`ATTEMPTS`] arrays ran.
    fn run_batch(
        &self,
        problem: &Problem,
        g: usize,
        candidates: &[Vec<f64>],
    ) -> Result<Vec<Vec<Result<RunOutput, String>>>, CliError> {
        let gdir = generation_dir(&self.out, g);
        std::fs::create_dir_all(&gdir).map_err(|e| io_err("create", &gdir, e))?;
        let batch = Batch {
            format: CANDIDATES_FORMAT.to_string(),
            generation: g,
            candidates: candidates.iter().map(|c| bits(c)).collect(),
        };
        write_atomic(&gdir.join("candidates.json"), &to_json(&batch)?)?;
        let runs = problem.runs.len();
        let mut results: Vec<Option<Vec<Result<RunOutput, String>>>> = vec![None; candidates.len()];
        let name = &self.job.manifest.fit_name;
        for attempt in 1..=ATTEMPTS {
            let missing: Vec<usize> = (1..=candidates.len())
                .filter(|&c| results[c - 1].is_none())
                .collect();
            if missing.is_empty() {
                break;
            }
            if attempt > 1 {
                eprintln!(
                    "generation {g}: {} candidate(s) have no result (a task was cancelled or lost); submitting them again",
                    missing.len()
                );
            }
            let adir = gdir.join(attempt.to_string());
            std::fs::create_dir_all(&adir).map_err(|e| io_err("create", &adir, e))?;
            let list: String = missing.iter().map(|c| format!("{c}\n")).collect();
            write_atomic(&adir.join("candidates.txt"), &list)?;
            let array = ArrayJob {
                dir: &adir,
                name: format!("hmcc-fit-{name}"),
                what: format!(
                    "generation {g} of fit {name}: {} candidates, submission {attempt}",
                    missing.len()
                ),
                args: vec![
                    "fit".to_string(),
                    "run-candidates".to_string(),
                    self.out.display().to_string(),
                    "--generation".to_string(),
                    g.to_string(),
                    "--attempt".to_string(),
                    attempt.to_string(),
                ],
                binary: self.job.dir.join("hmcc"),
                tasks: self.job.split().tasks(missing.len()),
                max_parallel: self.job.manifest.max_parallel,
                sbatch_args: &self.job.manifest.sbatch_args,
            };
            let since = SystemTime::now();
            let id = array.submit()?;
            self.submitted.set(self.submitted.get() + 1);
            wait_array(
                &id,
                missing.len(),
                "candidates",
                POLL,
                &|| files_written(&gdir, &missing, since),
                &format!(
                    "the fit cannot go on without it; its files are in {}",
                    self.out.display()
                ),
            )?;
            for &c in &missing {
                match read_result(&self.out, g, c, &candidates[c - 1], runs) {
                    Ok(r) => results[c - 1] = Some(r),
                    Err(why) if result_path(&self.out, g, c).exists() => {
                        eprintln!("warning: {}: {why}", result_path(&self.out, g, c).display())
                    }
                    Err(_) => {}
                }
            }
        }
        Ok(results
            .into_iter()
            .enumerate()
            .map(|(i, r)| {
                r.unwrap_or_else(|| {
                    let why = format!(
                        "candidate {} of generation {g} has no result after {ATTEMPTS} submissions (its task was cancelled or lost; see {}/*/logs/)",
                        i + 1,
                        gdir.display()
                    );
                    vec![Err(why); runs]
                })
            })
            .collect())
    }
}

impl Executor for SlurmExecutor {
    fn evaluate(
        &self,
        problem: &Problem,
        candidates: &[Vec<f64>],
    ) -> Vec<Vec<Result<RunOutput, String>>> {
        let failed = |why: &str| -> Vec<Vec<Result<RunOutput, String>>> {
            vec![vec![Err(why.to_string()); problem.runs.len()]; candidates.len()]
        };
        if let Some(e) = self.fatal.borrow().as_ref() {
            return failed(&e.to_string());
        }
        let g = self.generation.get() + 1;
        self.generation.set(g);
        match self.run_batch(problem, g, candidates) {
            Ok(r) => r,
            Err(e) => {
                let why = format!("generation {g} on Slurm: {e}");
                *self.fatal.borrow_mut() = Some(CliError::Model(why.clone()));
                failed(&why)
            }
        }
    }
}

/// `hmcc fit run-candidates DIR --generation G --attempt A --task I`: evaluates the candidates
/// of task `I` of submission `A` of batch `G` and writes their result files. A candidate whose
/// result file is there already (a requeued task) is skipped. Runs `SLURM_CPUS_PER_TASK`
/// simulations at once (1 outside Slurm).
pub fn run_candidates(
    out: &Path,
    generation: usize,
    attempt: usize,
    task: usize,
) -> Result<(), CliError> {
    let job = FitJob::open(out)?;
    let gdir = generation_dir(out, generation);
    let batch_path = gdir.join("candidates.json");
    let batch: Batch = serde_json::from_str(&read_input(&batch_path)?).map_err(|e| {
        CliError::Usage(format!(
            "{}: not a candidate list: {e}",
            batch_path.display()
        ))
    })?;
    let list_path = gdir.join(attempt.to_string()).join("candidates.txt");
    let list: Vec<usize> = read_input(&list_path)?
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.trim()
                .parse::<usize>()
                .ok()
                .filter(|&c| c >= 1 && c <= batch.candidates.len())
                .ok_or_else(|| {
                    CliError::Usage(format!(
                        "{}: '{l}' is not a candidate number (1 to {})",
                        list_path.display(),
                        batch.candidates.len()
                    ))
                })
        })
        .collect::<Result<_, _>>()?;
    let range = job.split().range(list.len(), task).ok_or_else(|| {
        CliError::Usage(format!(
            "--task {task}: submission {attempt} of generation {generation} has tasks 1 to {}",
            job.split().tasks(list.len())
        ))
    })?;
    let threads = task_threads();
    // fails only if the pool was built already, which cannot happen before this point
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global();
    let session = Session {
        libs: job.manifest.libs.iter().map(|l| job.dir.join(l)).collect(),
    };
    let text = read_input(&job.dir.join(&job.manifest.fit))?;
    let prepared = prepare(
        &session,
        &text,
        &job.manifest.fit_shown,
        &job.manifest.fit_dir,
        &|p| job.copy_of(p),
    )?;
    let problem = &prepared.problem;
    let executor = prepared.local();
    let task_name = task_name();
    let host = host();
    let outcomes: Vec<Result<(), CliError>> = list[range]
        .par_iter()
        .map(|&c| {
            let values = floats(&batch.candidates[c - 1]);
            if read_result(out, generation, c, &values, problem.runs.len()).is_ok() {
                eprintln!("candidate {c}: result present, not evaluated again");
                return Ok(());
            }
            let clock = Instant::now();
            let outputs = executor
                .evaluate(problem, std::slice::from_ref(&values))
                .pop()
                .unwrap_or_default();
            let record = CandidateResult {
                format: RESULT_FORMAT.to_string(),
                generation,
                candidate: c,
                values: bits(&values),
                runs: outputs.iter().map(RunRecord::new).collect(),
                host: host.clone(),
                seconds: clock.elapsed().as_secs_f64(),
                task: task_name.clone(),
            };
            for e in outputs.iter().filter_map(|r| r.as_ref().err()) {
                eprintln!("candidate {c}: a run failed: {e}");
            }
            write_atomic(&result_path(out, generation, c), &to_json(&record)?)?;
            eprintln!("candidate {c}: {:.3} s on {host}", record.seconds);
            Ok(())
        })
        .collect();
    outcomes.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_records_keep_every_bit() {
        let out = RunOutput {
            time: vec![0.0, 0.1, 0.1 + 0.2],
            columns: vec![vec![f64::NAN, -0.0, f64::INFINITY]],
            metrics: vec![f64::MIN_POSITIVE / 3.0],
        };
        let json = serde_json::to_string(&RunRecord::new(&Ok(out.clone()))).expect("json");
        let back: RunRecord = serde_json::from_str(&json).expect("parse");
        let got = back.output().expect("an output");
        let same = |a: &[f64], b: &[f64]| bits(a) == bits(b);
        assert!(same(&got.time, &out.time));
        assert!(same(&got.columns[0], &out.columns[0]));
        assert!(same(&got.metrics, &out.metrics));
        let err = RunRecord::new(&Err("IDA failed".to_string()));
        let json = serde_json::to_string(&err).expect("json");
        let back: RunRecord = serde_json::from_str(&json).expect("parse");
        assert_eq!(back.output(), Err("IDA failed".to_string()));
    }
}
