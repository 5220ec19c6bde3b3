//! `hmcc`: the command-line front end of the hmcc compiler and simulator.
//!
//! Contract: this file only declares the command line (clap derive) and maps each subcommand
//! to its module: `check` and `flatten` ([`inspect`]), `simulate` ([`simulate`]), `doe`
//! ([`doe`]; `--executor slurm` and `doe collect` in [`slurm`], `doe run-rows` in
//! [`jobdir`]), `fit` ([`fit`]; `--executor slurm` and `fit run-candidates` in [`fitjob`])
//! and `fmu` ([`fmu`]). It is the only crate of the
//! workspace that does file IO or prints. Exit codes:
//! 0 success, 1 model errors (rendered diagnostics on stderr), 2 usage errors (clap's own
//! code, and missing or unreadable input files), 130 after an interrupt (the temporary file of
//! a result being written is removed first).

mod compile;
mod doe;
mod error;
mod fit;
mod fitjob;
mod fmu;
mod inspect;
mod jobdir;
mod loader;
mod runs;
mod simulate;
mod slurm;

use clap::{Args, Parser, Subcommand, ValueEnum};
use compile::Session;
use error::CliError;
use hmcc_compiler::flatten::Override;
use std::path::PathBuf;
use std::process::ExitCode;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Compiles and simulates acausal `.hmc` models (a Modelica subset) with SUNDIALS IDA.
#[derive(Debug, Parser)]
#[command(name = "hmcc", version, about, propagate_version = true)]
struct Cli {
    /// Library root searched for top-level packages before HMC_PATH, the model's directory and
    /// the built-in standard library (repeatable; searched in the order given).
    #[arg(long = "lib", value_name = "DIR", global = true)]
    libs: Vec<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Parse, flatten and index-reduce a model; print a one-line summary.
    Check(CheckArgs),
    /// Print the flat (or structurally reduced) model.
    Flatten(FlattenArgs),
    /// Simulate a model and write its trajectories.
    Simulate(SimulateArgs),
    /// Run a design-of-experiments study (orthogonal array) or analyse its results.
    Doe(DoeArgs),
    /// Calibrate model parameters to measured trajectories and metrics.
    Fit(FitArgs),
    /// Export the model as an FMI 2.0 FMU (co-simulation and/or model exchange).
    Fmu(FmuArgs),
}

/// The FMI interfaces of an exported FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum FmuKindArg {
    /// Co-simulation: the FMU integrates itself (SUNDIALS IDA inside).
    Cs,
    /// Model exchange: the master's integrator solves the ODE form.
    Me,
    /// Both interfaces in one FMU.
    Both,
}

#[derive(Debug, Args)]
struct FmuArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Which FMI interfaces to provide.
    #[arg(long, value_enum, default_value_t = FmuKindArg::Cs)]
    kind: FmuKindArg,
    /// The FMU file to write (`.fmu`).
    #[arg(short = 'o', long = "output", value_name = "OUT.fmu")]
    output: PathBuf,
}

/// The model to compile: a file and, if it holds several models, which one.
#[derive(Debug, Args)]
struct ModelArgs {
    /// The `.hmc` file.
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// Dotted name of the model class (default: the file's only model).
    #[arg(long, value_name = "NAME")]
    model: Option<String>,
}

#[derive(Debug, Args)]
struct CheckArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Also print the counts before and after each structural stage.
    #[arg(long)]
    stats: bool,
}

/// Output format of `flatten`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// Canonical text: one declaration or equation per line.
    Text,
    /// JSON document.
    Json,
}

/// What `flatten` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Stage {
    /// The flat model as flattening produced it.
    Flat,
    /// The system after alias elimination and index reduction.
    Reduced,
}

#[derive(Debug, Args)]
struct FlattenArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    format: Format,
    /// Which stage to print.
    #[arg(long, value_enum, default_value_t = Stage::Flat)]
    stage: Stage,
}

#[derive(Debug, Args)]
struct SimulateArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Start time in s (default: the experiment annotation, else 0).
    #[arg(long, value_name = "T0", allow_negative_numbers = true)]
    start_time: Option<f64>,
    /// Stop time in s (default: the experiment annotation, else 1).
    #[arg(long, value_name = "T")]
    stop_time: Option<f64>,
    /// Relative tolerance (default: the experiment annotation, else 1e-6).
    #[arg(long, value_name = "TOL")]
    tolerance: Option<f64>,
    /// Output interval in s (default: the experiment annotation, else (stop - start)/500).
    #[arg(long, value_name = "DT")]
    interval: Option<f64>,
    /// Set a parameter: NAME=VALUE with a number, `true` or `false` (repeatable; wins over
    /// `--params`).
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    set: Vec<Override>,
    /// Set the parameters of a TOML file of `name = value` lines (such as the `fitted.toml`
    /// of `hmcc fit`), as if each were given with `--set`.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Result file: `.csv`, or `.mat` for MAT v4 (default: <Model>_res.csv).
    #[arg(short = 'o', long = "output", value_name = "FILE")]
    output: Option<PathBuf>,
    /// Comma-separated glob patterns of the variables to write and plot, `'*'` for all
    /// (default: the top-level variables, the states and the shift-quality columns).
    #[arg(long, value_name = "GLOB,...", value_delimiter = ',')]
    vars: Vec<String>,
    /// Also plot the variables to an `.svg` or `.png` file, one panel each in `--vars` order.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Panels of the plot: `;` separates panels, `,` the variables (globs) overlaid in one,
    /// e.g. `C1.tau,C2.tau;J_O.w`. The variables are recorded too.
    #[arg(long, value_name = "GLOB,...;...", requires = "plot")]
    plot_group: Option<String>,
    /// Time window of the plot, `FROM:TO` in s (either side may be left out: `19:`).
    #[arg(long, value_name = "FROM:TO", requires = "plot", value_parser = parse_window, allow_hyphen_values = true)]
    plot_window: Option<(Option<f64>, Option<f64>)>,
    /// Write the shift-quality metrics as JSON (needs a `__hmc(shiftQuality(...))` annotation).
    #[arg(long, value_name = "FILE")]
    metrics_json: Option<PathBuf>,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct DoeArgs {
    #[command(subcommand)]
    action: Option<DoeAction>,
    /// The study file (TOML).
    #[arg(value_name = "STUDY.toml", required = true)]
    study: Option<PathBuf>,
    /// Also simulate the comprehensive optimum and the baseline (the model as written).
    #[arg(long)]
    confirm: bool,
    /// Directory for the report files (default: <study>_results next to the study file).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// With `--confirm`: plot output speed, torque and jerk of the baseline and the optimum
    /// (the paper's Figure 19) to an `.svg` or `.png` file.
    #[arg(long, value_name = "FILE", requires = "confirm")]
    plot: Option<PathBuf>,
    /// Print the planned runs and stop.
    #[arg(long)]
    dry_run: bool,
    /// Parallel simulations (default: the number of cores).
    #[arg(long, short = 'j', value_name = "N")]
    jobs: Option<usize>,
    /// Where the runs are simulated: here, or as one Slurm job array.
    #[arg(long, value_enum, default_value_t = Executor::Local)]
    executor: Executor,
    #[command(flatten)]
    slurm: slurm::SlurmArgs,
}

/// Where `hmcc doe` and `hmcc fit` simulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Executor {
    /// In parallel on this machine.
    Local,
    /// As one Slurm job array (see docs/slurm.md).
    Slurm,
}

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
struct FitArgs {
    #[command(subcommand)]
    action: Option<FitAction>,
    /// The fit file (TOML).
    #[arg(value_name = "FIT.toml", required = true)]
    fit: Option<PathBuf>,
    /// Directory for fit.json, report.md and fitted.toml (default: <name>_fit next to the fit
    /// file).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Parallel simulations (default: the number of cores).
    #[arg(long, short = 'j', value_name = "N")]
    jobs: Option<usize>,
    /// Where the candidates are simulated: here, or each generation as one Slurm job array.
    #[arg(long, value_enum, default_value_t = Executor::Local)]
    executor: Executor,
    #[command(flatten)]
    slurm: slurm::SlurmArgs,
}

#[derive(Debug, Subcommand)]
enum FitAction {
    /// Evaluate the candidates of one array task of a cluster fit (what each Slurm task runs).
    RunCandidates(RunCandidatesArgs),
}

#[derive(Debug, Args)]
struct RunCandidatesArgs {
    /// The fit's output directory (holds `jobs/` and `generations/`).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// The batch of candidates (DIR/generations/G).
    #[arg(long, value_name = "G")]
    generation: usize,
    /// The submission of that batch (DIR/generations/G/A).
    #[arg(long, value_name = "A")]
    attempt: usize,
    /// 1-based array task index (Slurm's SLURM_ARRAY_TASK_ID).
    #[arg(long, value_name = "I")]
    task: usize,
}

#[derive(Debug, Subcommand)]
enum DoeAction {
    /// Analyse results given as CSV (a `run` column and one column per response).
    Analyze(AnalyzeArgs),
    /// Simulate the runs of one array task of a cluster study (what each Slurm task runs).
    RunRows(RunRowsArgs),
    /// Merge the row files of a cluster study into the report files; list missing rows.
    Collect(CollectArgs),
}

#[derive(Debug, Args)]
struct RunRowsArgs {
    /// The study's output directory (holds `jobs/` and `rows/`).
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// 1-based array task index (Slurm's SLURM_ARRAY_TASK_ID).
    #[arg(long, value_name = "I")]
    task: usize,
    /// Job directory number under DIR/jobs (default: the last).
    #[arg(long, value_name = "N")]
    job: Option<usize>,
}

#[derive(Debug, Args)]
struct CollectArgs {
    /// The study's output directory.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Submit one new array for the missing, corrupt and failed runs, wait, then collect.
    #[arg(long)]
    resubmit: bool,
}

#[derive(Debug, Args)]
struct AnalyzeArgs {
    /// The results CSV.
    #[arg(value_name = "DATA.csv")]
    data: PathBuf,
    /// The study the results belong to.
    #[arg(long, value_name = "STUDY.toml")]
    study: PathBuf,
    /// Directory for the report files (default: <study>_results next to the study file).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// Parses `--set NAME=VALUE`.
fn parse_set(text: &str) -> Result<Override, String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("`{text}` is not NAME=VALUE"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("`{text}`: the parameter name is empty"));
    }
    let value = match value.trim() {
        "true" => 1.0,
        "false" => 0.0,
        v => v
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{v}` is not a finite number, `true` or `false`"))?,
    };
    Ok(Override {
        name: name.to_string(),
        value,
    })
}

/// Parses `--plot-window FROM:TO`; an empty side is open.
fn parse_window(text: &str) -> Result<(Option<f64>, Option<f64>), String> {
    let (a, b) = text
        .split_once(':')
        .ok_or_else(|| format!("`{text}` is not FROM:TO (for example 19:23)"))?;
    let side = |s: &str| -> Result<Option<f64>, String> {
        let s = s.trim();
        if s.is_empty() {
            return Ok(None);
        }
        s.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .map(Some)
            .ok_or_else(|| format!("`{s}` in `{text}` is not a finite time"))
    };
    let (a, b) = (side(a)?, side(b)?);
    if let (Some(x), Some(y)) = (a, b) {
        if x >= y {
            return Err(format!("`{text}`: FROM must be before TO"));
        }
    }
    Ok((a, b))
}

fn run(cli: Cli) -> Result<(), CliError> {
    let session = Session { libs: cli.libs };
    match cli.command {
        Command::Check(a) => {
            inspect::check(&session, &a.model.file, a.model.model.as_deref(), a.stats)
        }
        Command::Flatten(a) => inspect::flatten(
            &session,
            &a.model.file,
            a.model.model.as_deref(),
            a.format == Format::Json,
            a.stage == Stage::Reduced,
        ),
        Command::Simulate(a) => simulate::command(
            &session,
            &simulate::SimulateRequest {
                file: a.model.file,
                model: a.model.model,
                start_time: a.start_time,
                stop_time: a.stop_time,
                tolerance: a.tolerance,
                interval: a.interval,
                overrides: a.set,
                params: a.params,
                output: a.output,
                vars: a.vars,
                plot: a.plot,
                plot_group: a.plot_group,
                plot_window: a.plot_window,
                metrics_json: a.metrics_json,
            },
        ),
        Command::Fmu(a) => fmu::command(
            &session,
            &fmu::FmuRequest {
                file: a.model.file,
                model: a.model.model,
                kind: match a.kind {
                    FmuKindArg::Cs => fmu::FmuKind::CoSimulation,
                    FmuKindArg::Me => fmu::FmuKind::ModelExchange,
                    FmuKindArg::Both => fmu::FmuKind::Both,
                },
                output: a.output,
            },
        ),
        Command::Doe(a) => match a.action {
            Some(DoeAction::Analyze(x)) => doe::analyze(&x.data, &x.study, x.out.as_deref()),
            Some(DoeAction::RunRows(x)) => jobdir::run_rows(&x.dir, x.job, x.task),
            Some(DoeAction::Collect(x)) => slurm::collect(&x.dir, x.resubmit),
            None => match a.study {
                Some(study) if a.executor == Executor::Slurm => {
                    if a.confirm || a.jobs.is_some() || a.dry_run {
                        return Err(CliError::Usage(
                            "--executor slurm: --confirm, --dry-run and --jobs work with the local executor only".to_string(),
                        ));
                    }
                    slurm::run(
                        &session,
                        &slurm::SlurmRequest {
                            study,
                            out: a.out,
                            slurm: a.slurm,
                        },
                    )
                }
                Some(_) if a.slurm.any() => Err(CliError::Usage(
                    "--rows-per-task, --max-parallel and --sbatch-arg need --executor slurm"
                        .to_string(),
                )),
                Some(study) => doe::run(
                    &session,
                    &doe::DoeRequest {
                        study,
                        confirm: a.confirm,
                        plot: a.plot,
                        out: a.out,
                        dry_run: a.dry_run,
                        jobs: a.jobs,
                    },
                ),
                None => Err(CliError::Usage(
                    "hmcc doe: give a STUDY.toml file or `analyze`".to_string(),
                )),
            },
        },
        Command::Fit(a) => match (a.action, a.fit) {
            (Some(FitAction::RunCandidates(x)), _) => {
                fitjob::run_candidates(&x.dir, x.generation, x.attempt, x.task)
            }
            (None, Some(file)) => {
                let slurm = match a.executor {
                    Executor::Slurm => Some(a.slurm),
                    Executor::Local if a.slurm.any() => return Err(CliError::Usage(
                        "--rows-per-task, --max-parallel and --sbatch-arg need --executor slurm"
                            .to_string(),
                    )),
                    Executor::Local => None,
                };
                fit::run(
                    &session,
                    &fit::FitRequest {
                        file,
                        out: a.out,
                        jobs: a.jobs,
                        slurm,
                    },
                )
            }
            (None, None) => Err(CliError::Usage(
                "hmcc fit: give a FIT.toml file".to_string(),
            )),
        },
    }
}

/// Stack of the thread that runs the compiler: deeply nested expressions are handled by
/// recursive descent, and a 20,000-deep parenthesis must give a diagnostic, not a crash.
const COMPILER_STACK_BYTES: usize = 256 << 20;

/// Exit code after an interrupt (128 + SIGINT, as shells report it).
const INTERRUPTED_EXIT: i32 = 130;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // SIGINT, SIGTERM or SIGHUP while a result file is written: remove its temporary file,
    // then stop. Without a handler the process would die leaving the temporary file behind.
    // If no handler can be installed, the default action (stop at once) remains.
    let _ = ctrlc::set_handler(|| {
        hmcc_runtime::output::remove_pending_files();
        std::process::exit(INTERRUPTED_EXIT);
    });
    let outcome = std::thread::Builder::new()
        .stack_size(COMPILER_STACK_BYTES)
        .spawn(move || run(cli));
    let result = match outcome {
        Ok(handle) => handle.join().unwrap_or_else(|_| {
            Err(CliError::Model(
                "internal compiler error (panic)".to_string(),
            ))
        }),
        Err(e) => Err(CliError::Model(format!(
            "cannot start the compiler thread: {e}"
        ))),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let text = e.to_string();
            // rendered diagnostics end with a newline and carry their own `error[...]` header
            if text.ends_with('\n') {
                eprint!("{text}");
            } else {
                eprintln!("error: {text}");
            }
            ExitCode::from(e.exit_code())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn set_values() {
        assert_eq!(
            parse_set("a.b=2.5"),
            Ok(Override {
                name: "a.b".into(),
                value: 2.5
            })
        );
        assert_eq!(parse_set("on = true").map(|o| o.value), Ok(1.0));
        assert_eq!(parse_set("on=false").map(|o| o.value), Ok(0.0));
        assert_eq!(parse_set("x=-1e-3").map(|o| o.value), Ok(-1e-3));
        assert!(parse_set("x").is_err());
        assert!(parse_set("=1").is_err());
        assert!(parse_set("x=abc").is_err());
        assert!(parse_set("x=inf").is_err());
    }

    #[test]
    fn plot_windows() {
        assert_eq!(parse_window("19:23"), Ok((Some(19.0), Some(23.0))));
        assert_eq!(parse_window("19:"), Ok((Some(19.0), None)));
        assert_eq!(parse_window(":-1"), Ok((None, Some(-1.0))));
        assert!(parse_window("23:19").is_err());
        assert!(parse_window("19").is_err());
        assert!(parse_window("a:2").is_err());
    }
}
