//! Row files: the outcome of one run of a study, written by a cluster task, and their merge.
//!
//! Contract: a [`RowRecord`] is what one run produced: its plan (run, row, repeat, levels,
//! parameters), each response's value or the run's error, the solver statistics, the host and
//! the wall time. [`RowRecord::to_json`] serialises it as one JSON document (format
//! [`ROW_FORMAT`]); floats are printed as the shortest text that reads back to the same bits,
//! and parsing is exact (serde_json's `float_roundtrip`), so a response survives the file bit
//! for bit. [`RowRecord::parse`] refuses a truncated or foreign document, and
//! [`RowRecord::check`] refuses a record that does not belong to the planned run (another
//! study, other parameter values). [`merge`] turns the row texts found for a study's runs into
//! the [`StudyResults`] the local executor would have built, and lists the runs that are
//! missing, corrupt or failed. [`TaskSplit`] assigns consecutive runs of a run list to the
//! tasks of a job array. Nothing here touches the file system.

use crate::exec::{RunPlan, RunResult, StudyResults};
use crate::study::Study;
use serde::{Deserialize, Serialize};

/// The `format` field of every row file.
pub const ROW_FORMAT: &str = "hmcc-row/1";

/// Solver statistics of one run (what the CLI's simulation reports).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SolverCounts {
    /// Internal integrator steps.
    pub steps: u64,
    /// Residual evaluations.
    pub residual_evals: u64,
    /// Jacobian evaluations.
    pub jacobian_evals: u64,
    /// Events handled.
    pub events: u64,
    /// Wall time of the initialization, s.
    pub init_seconds: f64,
    /// Wall time of the integration, s.
    pub integration_seconds: f64,
}

/// The outcome of one run as a row file holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowRecord {
    /// Always [`ROW_FORMAT`].
    pub format: String,
    /// Name of the study.
    pub study: String,
    /// 1-based run number over rows × repeats (the file's name).
    pub run: usize,
    /// 1-based array row.
    pub row: usize,
    /// 1-based repeat.
    pub repeat: usize,
    /// 1-based level of each factor.
    pub levels: Vec<u8>,
    /// The parameter values the run was simulated with, in plan order.
    pub parameters: Vec<(String, f64)>,
    /// Each response's value, in study order; `null` when missing.
    pub responses: Vec<(String, Option<f64>)>,
    /// Why single responses are missing.
    pub notes: Vec<String>,
    /// Why the run failed as a whole.
    pub error: Option<String>,
    /// Solver statistics (absent when the run failed before simulating).
    pub solver: Option<SolverCounts>,
    /// Host name of the machine that ran it.
    pub host: String,
    /// Wall time of the run, s.
    pub seconds: f64,
    /// The cluster's name for the task, e.g. Slurm's `JOBID_TASK`.
    pub task: Option<String>,
}

impl RowRecord {
    /// The record of a finished run of `study`.
    pub fn new(
        study: &Study,
        result: &RunResult,
        solver: Option<SolverCounts>,
        host: &str,
        task: Option<String>,
    ) -> RowRecord {
        RowRecord {
            format: ROW_FORMAT.to_string(),
            study: study.name.clone(),
            run: result.plan.index + 1,
            row: result.plan.row,
            repeat: result.plan.repeat,
            levels: result.plan.levels.clone(),
            parameters: result.plan.params.clone(),
            responses: study
                .responses
                .iter()
                .zip(&result.values)
                .map(|(r, v)| (r.name.clone(), *v))
                .collect(),
            notes: result.notes.clone(),
            error: result.error.clone(),
            solver,
            host: host.to_string(),
            seconds: result.seconds,
            task,
        }
    }

    /// The JSON document of a row file (ends with a newline).
    pub fn to_json(&self) -> String {
        // a struct of strings, numbers and options always serialises
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Reads a row file's text; a truncated, malformed or foreign document is an error that
    /// says what is wrong.
    pub fn parse(text: &str) -> Result<RowRecord, String> {
        let record: RowRecord = serde_json::from_str(text).map_err(|e| {
            if e.is_eof() {
                format!("the file is truncated ({e})")
            } else {
                format!("not a row file: {e}")
            }
        })?;
        if record.format != ROW_FORMAT {
            return Err(format!(
                "format is '{}', expected '{ROW_FORMAT}'",
                record.format
            ));
        }
        Ok(record)
    }

    /// Checks that this record is the outcome of `plan` in `study`: same study name, run,
    /// row, repeat, levels, bit-identical parameter values and the study's responses.
    pub fn check(&self, study: &Study, plan: &RunPlan) -> Result<(), String> {
        if self.study != study.name {
            return Err(format!(
                "written for study '{}', not '{}'",
                self.study, study.name
            ));
        }
        if (self.run, self.row, self.repeat) != (plan.index + 1, plan.row, plan.repeat) {
            return Err(format!(
                "holds run {} (row {}, repeat {}), expected run {} (row {}, repeat {})",
                self.run,
                self.row,
                self.repeat,
                plan.index + 1,
                plan.row,
                plan.repeat
            ));
        }
        let same_params = self.parameters.len() == plan.params.len()
            && self
                .parameters
                .iter()
                .zip(&plan.params)
                .all(|((a, x), (b, y))| a == b && x.to_bits() == y.to_bits());
        if self.levels != plan.levels || !same_params {
            return Err("its parameter values differ from the study's plan".to_string());
        }
        let names: Vec<&str> = self.responses.iter().map(|(n, _)| n.as_str()).collect();
        let expected: Vec<&str> = study.responses.iter().map(|r| r.name.as_str()).collect();
        if names != expected {
            return Err(format!(
                "its responses are [{}], the study's are [{}]",
                names.join(", "),
                expected.join(", ")
            ));
        }
        Ok(())
    }

    /// The run result this record stands for (the planned run with the recorded outcome).
    pub fn into_result(self, plan: &RunPlan) -> RunResult {
        RunResult {
            plan: plan.clone(),
            values: self.responses.into_iter().map(|(_, v)| v).collect(),
            error: self.error,
            notes: self.notes,
            seconds: self.seconds,
        }
    }
}

/// A run whose row file is unusable.
#[derive(Debug, Clone, PartialEq)]
pub struct CorruptRow {
    /// 1-based run number.
    pub run: usize,
    /// What is wrong with the file.
    pub reason: String,
}

/// What [`merge`] found for the runs of a study.
#[derive(Debug, Clone, PartialEq)]
pub struct Collected {
    /// One entry per planned run, in plan order; `None` for a missing or corrupt row.
    pub runs: Vec<Option<RunResult>>,
    /// 1-based numbers of the runs without a row file.
    pub missing: Vec<usize>,
    /// Runs whose row file cannot be used.
    pub corrupt: Vec<CorruptRow>,
    /// 1-based numbers of the runs whose row file records a failed run.
    pub failed: Vec<usize>,
}

impl Collected {
    /// Every run has a usable row (failed runs included, as in a local study).
    pub fn is_complete(&self) -> bool {
        self.missing.is_empty() && self.corrupt.is_empty()
    }

    /// The runs to simulate again: missing, corrupt and failed, in run order.
    pub fn to_rerun(&self) -> Vec<usize> {
        let mut runs: Vec<usize> = self
            .missing
            .iter()
            .chain(&self.failed)
            .copied()
            .chain(self.corrupt.iter().map(|c| c.run))
            .collect();
        runs.sort_unstable();
        runs.dedup();
        runs
    }

    /// The study's results when every run has a usable row.
    pub fn results(&self) -> Option<StudyResults> {
        self.runs
            .iter()
            .cloned()
            .collect::<Option<Vec<_>>>()
            .map(|runs| StudyResults { runs })
    }
}

/// Merges the row files of `study`'s runs; `texts[i]` is what reading run `i + 1`'s row file
/// gave: `None` when there is none, the text, or why it could not be read.
pub fn merge(study: &Study, texts: &[Option<Result<String, String>>]) -> Collected {
    let mut out = Collected {
        runs: Vec::new(),
        missing: Vec::new(),
        corrupt: Vec::new(),
        failed: Vec::new(),
    };
    for plan in study.runs() {
        let run = plan.index + 1;
        let Some(text) = texts.get(plan.index).and_then(Option::as_ref) else {
            out.missing.push(run);
            out.runs.push(None);
            continue;
        };
        let record = text
            .clone()
            .and_then(|t| RowRecord::parse(&t))
            .and_then(|r| r.check(study, &plan).map(|()| r));
        match record {
            Ok(record) => {
                if record.error.is_some() {
                    out.failed.push(run);
                }
                out.runs.push(Some(record.into_result(&plan)));
            }
            Err(reason) => {
                out.corrupt.push(CorruptRow { run, reason });
                out.runs.push(None);
            }
        }
    }
    out
}

/// How a run list is cut into the tasks of a job array: task `t` (1-based) takes the
/// `per_task` consecutive entries starting at `(t - 1) * per_task`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskSplit {
    /// Runs per task, at least 1.
    pub per_task: usize,
}

impl TaskSplit {
    /// The number of tasks for a list of `runs` entries.
    pub fn tasks(self, runs: usize) -> usize {
        runs.div_ceil(self.per_task.max(1))
    }

    /// The index range of the run list that 1-based `task` takes; `None` outside the array.
    pub fn range(self, runs: usize, task: usize) -> Option<std::ops::Range<usize>> {
        let k = self.per_task.max(1);
        if task == 0 || task > self.tasks(runs) {
            return None;
        }
        let start = (task - 1) * k;
        Some(start..(start + k).min(runs))
    }

    /// The smallest split of `runs` entries into at most `max_tasks` tasks.
    pub fn fitting(runs: usize, max_tasks: usize) -> TaskSplit {
        TaskSplit {
            per_task: runs.div_ceil(max_tasks.max(1)).max(1),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::StudySpec;

    fn study() -> Study {
        let spec: StudySpec = toml::from_str(
            r#"
            name = "s"
            model = "m.hmc"
            array = "L4"
            repeats = 2
            [[factor]]
            name = "A"
            parameter = "a"
            levels = [0.1, 0.30000000000000004]
            [[factor]]
            name = "B"
            parameter = "b"
            levels = [1.0, 2.0]
            [[response]]
            name = "y"
            metric = "final(x)"
            [[response]]
            name = "z"
            metric = "max(x)"
            [simulation.parameters]
            c = 3.0
            "#,
        )
        .expect("spec");
        Study::from_spec(&spec).expect("study")
    }

    fn result(study: &Study, index: usize, values: Vec<Option<f64>>) -> RunResult {
        RunResult {
            plan: study.runs()[index].clone(),
            values,
            error: None,
            notes: vec![],
            seconds: 0.25,
        }
    }

    #[test]
    fn floats_survive_the_file_bit_for_bit() {
        let s = study();
        // values whose shortest decimal form needs 17 digits, subnormals and extremes
        let hard = [
            0.1 + 0.2,
            1.0 / 3.0,
            f64::MIN_POSITIVE / 3.0,
            f64::MAX,
            -2.2250738585072014e-308,
            9007199254740993.0,
            std::f64::consts::PI * 1e-300,
            5e-324,
        ];
        for (i, &x) in hard.iter().enumerate() {
            let r = result(&s, i % 8, vec![Some(x), Some(-x)]);
            let text = RowRecord::new(&s, &r, None, "h", None).to_json();
            let back = RowRecord::parse(&text).expect("parses");
            back.check(&s, &r.plan).expect("belongs");
            let got = back.into_result(&r.plan).values;
            assert_eq!(got[0].map(f64::to_bits), Some(x.to_bits()), "{x:e}");
            assert_eq!(got[1].map(f64::to_bits), Some((-x).to_bits()), "{x:e}");
        }
    }

    #[test]
    fn merge_gives_the_local_results_and_lists_what_is_wrong() {
        let s = study();
        let n = s.runs().len();
        assert_eq!(n, 8);
        let mut local = Vec::new();
        let mut texts = Vec::new();
        for i in 0..n {
            let mut r = result(
                &s,
                i,
                vec![Some(i as f64 * 0.7), Some(1.0 / (i + 1) as f64)],
            );
            if i == 5 {
                r.values = vec![None, None];
                r.error = Some("the solver failed at t = 1".to_string());
            }
            if i == 6 {
                r.values[1] = None;
                r.notes = vec!["response 'z' is NaN".to_string()];
            }
            texts.push(Some(Ok(
                RowRecord::new(&s, &r, None, "node1", None).to_json()
            )));
            local.push(r);
        }
        let all = merge(&s, &texts);
        assert!(all.is_complete());
        assert_eq!(all.failed, vec![6]);
        assert_eq!(
            all.results(),
            Some(StudyResults {
                runs: local.clone()
            })
        );
        assert_eq!(all.to_rerun(), vec![6]);

        // a missing row, a truncated one, and one written for another run
        let mut broken = texts.clone();
        broken[1] = None;
        let t = broken[2].clone().expect("text").expect("read");
        broken[2] = Some(Ok(t[..t.len() / 2].to_string()));
        broken[3] = texts[4].clone();
        broken[7] = Some(Err("permission denied".to_string()));
        let got = merge(&s, &broken);
        assert!(!got.is_complete());
        assert_eq!(got.results(), None);
        assert_eq!(got.missing, vec![2]);
        assert_eq!(got.corrupt.len(), 3);
        assert_eq!(got.corrupt[2].run, 8);
        assert_eq!(got.corrupt[2].reason, "permission denied");
        assert_eq!(got.corrupt[0].run, 3);
        assert!(
            got.corrupt[0].reason.contains("truncated"),
            "{:?}",
            got.corrupt
        );
        assert_eq!(got.corrupt[1].run, 4);
        assert!(
            got.corrupt[1].reason.contains("expected run 4"),
            "{:?}",
            got.corrupt
        );
        assert_eq!(got.to_rerun(), vec![2, 3, 4, 6, 8]);
        assert_eq!(got.runs[0], Some(local[0].clone()));
    }

    #[test]
    fn records_of_another_plan_or_format_are_refused() {
        let s = study();
        let r = result(&s, 0, vec![Some(1.0), Some(2.0)]);
        let rec = RowRecord::new(&s, &r, None, "h", Some("7_1".into()));
        let mut other = rec.clone();
        other.parameters[0].1 = f64::from_bits(other.parameters[0].1.to_bits() + 1);
        assert!(other.check(&s, &r.plan).is_err());
        let mut other = rec.clone();
        other.study = "t".into();
        assert!(other.check(&s, &r.plan).unwrap_err().contains("study 't'"));
        let mut other = rec.clone();
        other.responses.pop();
        assert!(other.check(&s, &r.plan).is_err());
        let text = rec.to_json().replace(ROW_FORMAT, "hmcc-row/0");
        assert!(RowRecord::parse(&text).unwrap_err().contains("hmcc-row/0"));
        assert!(RowRecord::parse("[1, 2]")
            .unwrap_err()
            .contains("not a row file"));
        assert!(RowRecord::parse("").unwrap_err().contains("truncated"));
    }

    #[test]
    fn task_split_covers_the_list_once() {
        for per_task in 1..6 {
            let split = TaskSplit { per_task };
            for runs in 0..20 {
                let mut seen = Vec::new();
                for t in 1..=split.tasks(runs) {
                    let r = split.range(runs, t).expect("task inside the array");
                    assert!(!r.is_empty() && r.len() <= per_task);
                    seen.extend(r);
                }
                assert_eq!(seen, (0..runs).collect::<Vec<_>>());
                assert_eq!(split.range(runs, 0), None);
                assert_eq!(split.range(runs, split.tasks(runs) + 1), None);
            }
        }
        assert_eq!(TaskSplit::fitting(100_000, 1000).per_task, 100);
        assert_eq!(TaskSplit::fitting(100_001, 1000).per_task, 101);
        assert_eq!(TaskSplit::fitting(16, 1000).per_task, 1);
    }
}
