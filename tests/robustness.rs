//! Bad input found by fuzzing, one test per class of defect: every case must end, in bounded
//! time, with exit code 1 (model error) or 2 (usage error) and a diagnostic that names the
//! file and, for model errors, the line and column. No panic, no signal, no hang.
//!
//! Each test writes its inputs into a scratch directory and runs the `hmcc` binary there with
//! a time limit (a run that is still going after it is killed and the test fails).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What one run of `hmcc` gave.
struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

/// Time limit of one run: generous for the debug build on a loaded machine, far below what
/// the defects took (endless loops, minutes of quadratic work).
const LIMIT: Duration = Duration::from_secs(60);

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmcc-robust-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create scratch dir");
    d
}

/// Runs `hmcc args` in `dir` with extra environment `env`, killing it after [`LIMIT`].
fn hmcc_env(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Run {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_hmcc"));
    cmd.current_dir(dir)
        .args(args)
        .env_remove("HMC_PATH")
        .env_remove("HMCC_MAX_ROWS")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().expect("run hmcc");
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let out_reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = out.read_to_end(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        let _ = err.read_to_end(&mut s);
        s
    });
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if started.elapsed() > LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            panic!("hmcc {args:?} did not finish within {LIMIT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let stdout = String::from_utf8_lossy(&out_reader.join().expect("stdout")).into_owned();
    let stderr = String::from_utf8_lossy(&err_reader.join().expect("stderr")).into_owned();
    Run {
        code: status.code(),
        stdout,
        stderr,
    }
}

fn hmcc(dir: &Path, args: &[&str]) -> Run {
    hmcc_env(dir, args, &[])
}

/// Writes `text` as `dir/name` and runs `hmcc check name` there.
fn check_text(dir: &Path, name: &str, text: &str, extra: &[&str]) -> Run {
    std::fs::write(dir.join(name), text).expect("write model");
    let mut args = vec!["check", name];
    args.extend_from_slice(extra);
    hmcc(dir, &args)
}

/// Asserts a model error: exit 1, no panic, and a `FILE:LINE:COL: error[` header for `file`.
fn assert_located(r: &Run, file: &str, what: &str) {
    assert_eq!(r.code, Some(1), "{what}: exit code; stderr:\n{}", r.stderr);
    assert!(
        !r.stderr.contains("panic") && !r.stderr.contains("internal compiler error"),
        "{what}: {}",
        r.stderr
    );
    let located = r.stderr.lines().any(|l| {
        l.strip_prefix(file)
            .and_then(|rest| rest.strip_prefix(':'))
            .is_some_and(|rest| {
                let mut it = rest.splitn(3, ':');
                let line = it.next().is_some_and(|x| x.parse::<u32>().is_ok());
                let col = it.next().is_some_and(|x| x.parse::<u32>().is_ok());
                line && col && it.next().is_some_and(|x| x.contains("error["))
            })
    });
    assert!(
        located,
        "{what}: no `{file}:LINE:COL: error[` header:\n{}",
        r.stderr
    );
    assert!(r.stdout.is_empty(), "{what}: stdout: {}", r.stdout);
}

/// Asserts a usage error: exit 2 and a message that contains `needle`.
fn assert_usage(r: &Run, needle: &str, what: &str) {
    assert_eq!(r.code, Some(2), "{what}: exit code; stderr:\n{}", r.stderr);
    assert!(
        r.stderr.contains(needle),
        "{what}: expected `{needle}` in:\n{}",
        r.stderr
    );
    assert!(!r.stderr.contains("panic"), "{what}: {}", r.stderr);
}

const SMALL: &str =
    "model Small\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\nend Small;\n";

// ---- item 1 and 14: recursion in name lookup and flattening ----

#[test]
fn recursive_class_structures_are_located_errors() {
    let dir = scratch("recursion");
    let cases = [
        ("extends_own_member", "model M\n  extends M.X;\nend M;\n", None),
        (
            "extends_through_package",
            "package P\n  model A\n    extends P.A.B;\n  end A;\nend P;\n",
            Some("P.A"),
        ),
        (
            "extends_nested_member",
            "model M\n  model N\n    extends M.N.Q;\n  end N;\n  N n;\nend M;\n",
            None,
        ),
        (
            "cyclic_extends",
            "package P\n  model A\n    extends B;\n  end A;\n  model B\n    extends A;\n  end B;\nend P;\n",
            Some("P.A"),
        ),
        (
            "type_is_itself",
            "package P\n  type T = T;\n  model M\n    T x;\n  equation\n    x = 1;\n  end M;\nend P;\n",
            Some("P.M"),
        ),
        (
            "type_cycle",
            "package P\n  type A = B;\n  type B = A;\n  model M\n    A x;\n  equation\n    x = 1;\n  end M;\nend P;\n",
            Some("P.M"),
        ),
        ("own_type_component", "model M\n  M inner1;\n  M inner2;\nend M;\n", None),
        (
            "own_type_deeper",
            "package P\n  model A\n    B b;\n  end A;\n  model B\n    A a;\n  end B;\n  model Top\n    A a;\n  end Top;\nend P;\n",
            Some("P.Top"),
        ),
    ];
    for (stem, text, model) in cases {
        let file = format!("{stem}.hmc");
        let extra: Vec<&str> = model.map(|m| vec!["--model", m]).unwrap_or_default();
        let r = check_text(&dir, &file, text, &extra);
        assert_located(&r, &file, stem);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_type_defined_by_itself_is_named_in_the_error() {
    let dir = scratch("typecycle");
    let text = "package P\n  type A = B;\n  type B = A;\n  model M\n    A x;\n    Real y;\n  equation\n    y = 1;\n  end M;\nend P;\n";
    let r = check_text(&dir, "t.hmc", text, &["--model", "P.M"]);
    assert_located(&r, "t.hmc", "type cycle");
    assert!(r.stderr.contains("P.A = P.B = P.A"), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 2: the output grid ----

#[test]
fn an_output_grid_that_cannot_be_walked_is_a_usage_error() {
    let dir = scratch("grid");
    std::fs::write(dir.join("small.hmc"), SMALL).expect("write");
    let r = hmcc(
        &dir,
        &[
            "simulate",
            "small.hmc",
            "--interval",
            "1e-17",
            "--start-time",
            "1",
            "--stop-time",
            "2",
        ],
    );
    assert_usage(&r, "too small to advance time", "interval 1e-17");
    let r = hmcc(
        &dir,
        &[
            "simulate",
            "small.hmc",
            "--start-time",
            "-1e308",
            "--stop-time",
            "1e308",
        ],
    );
    assert_usage(&r, "spans more time", "±1e308");
    let r = hmcc(&dir, &["simulate", "small.hmc", "--interval", "1e-10"]);
    assert_usage(&r, "HMCC_MAX_ROWS", "1e10 rows");
    assert!(r.stderr.contains("10000000"), "{}", r.stderr);
    // the limit can be lifted (and lowered)
    let r = hmcc_env(
        &dir,
        &["simulate", "small.hmc", "--interval", "0.1"],
        &[("HMCC_MAX_ROWS", "5")],
    );
    assert_usage(&r, "limit of 5", "lowered limit");
    let r = hmcc_env(
        &dir,
        &["simulate", "small.hmc", "--interval", "0.1", "-o", "ok.csv"],
        &[("HMCC_MAX_ROWS", "11")],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // from the experiment annotation it is an error of the model file
    let annotated = SMALL.replace(
        "end Small;",
        "  annotation(experiment(StopTime = 1, Interval = 1e-300));\nend Small;",
    );
    std::fs::write(dir.join("annotated.hmc"), annotated).expect("write");
    let r = hmcc(&dir, &["simulate", "annotated.hmc"]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stderr.contains("annotated.hmc") && r.stderr.contains("experiment"),
        "{}",
        r.stderr
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 4: diagnostics far out on a long line ----

#[test]
fn an_error_past_column_65535_is_rendered_with_a_short_excerpt() {
    let dir = scratch("column");
    let text = format!(
        "model Wide\n  Real x;\nequation\n  x = {}undefined_name;\nend Wide;\n",
        " ".repeat(70_000)
    );
    let r = check_text(&dir, "wide.hmc", &text, &[]);
    assert_located(&r, "wide.hmc", "wide line");
    assert!(r.stderr.contains("undefined_name"), "{}", r.stderr);
    assert!(r.stderr.len() < 4_000, "stderr is {} bytes", r.stderr.len());
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 6: "did you mean" on huge names ----

#[test]
fn huge_unknown_names_are_reported_quickly() {
    let dir = scratch("hugename");
    let a = "a".repeat(100_000);
    let b = format!("{}b", "a".repeat(99_999));
    let text = format!("model Huge\n  Real {a};\nequation\n  {a} = {b};\nend Huge;\n");
    let r = check_text(&dir, "huge.hmc", &text, &[]);
    assert_located(&r, "huge.hmc", "huge names");
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 7: long elseif chains and deep nesting ----

#[test]
fn long_elseif_chains_compile_in_linear_time() {
    let dir = scratch("elseif");
    let n = 20_000;
    let mut text =
        String::from("model Chain\n  Real x;\nequation\n  if time < 0 then\n    x = 0;\n");
    for k in 1..n {
        text.push_str(&format!("  elseif time < {k} then\n    x = {k};\n"));
    }
    text.push_str("  else\n    x = -1;\n  end if;\nend Chain;\n");
    let r = check_text(&dir, "chain.hmc", &text, &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // the same chain as an expression
    let mut e = String::from("model ExprChain\n  Real x;\nequation\n  x = if time < 0 then 0");
    for k in 1..n {
        e.push_str(&format!(" elseif time < {k} then {k}"));
    }
    e.push_str(" else -1;\nend ExprChain;\n");
    let r = check_text(&dir, "exprchain.hmc", &e, &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn deeply_nested_if_equations_are_refused_quickly() {
    let dir = scratch("nestedif");
    let n = 100_000;
    let mut text = String::from("model Nested\n  Real x;\nequation\n");
    for _ in 0..n {
        text.push_str("if time < 1 then\n");
    }
    text.push_str("x = 1;\n");
    for _ in 0..n {
        text.push_str("else x = 2; end if;\n");
    }
    text.push_str("end Nested;\n");
    let r = check_text(&dir, "nested.hmc", &text, &[]);
    assert_located(&r, "nested.hmc", "nested if");
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 8: study repeats ----

fn write_study(dir: &Path, body: &str) {
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/selfcontained/Drive.hmc"),
        dir.join("Drive.hmc"),
    )
    .expect("copy Drive.hmc");
    let study = format!(
        r#"{body}
model = "Drive.hmc"
class = "Drive.TwoInertias"
array = "L4"

[[factor]]
name = "A"
parameter = "source.tau0"
levels = [5.0, 10.0]

[[factor]]
name = "B"
parameter = "J2.J"
levels = [2.0, 4.0]

[[response]]
name = "w1"
metric = "final(J1.w)"

[simulation]
stop_time = 0.1
"#
    );
    std::fs::write(dir.join("s.toml"), study).expect("write study");
}

#[test]
fn absurd_repeats_are_refused_before_planning() {
    let dir = scratch("repeats");
    write_study(&dir, "repeats = 100000000");
    let r = hmcc(&dir, &["doe", "s.toml", "--dry-run"]);
    assert_usage(&r, "repeats", "repeats = 1e8");
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 9: the study name and the report directory ----

#[test]
fn a_study_name_cannot_hold_a_path() {
    let dir = scratch("studyname");
    for name in ["../../x", "/tmp/abs", "a/b", "..", ".hidden", ""] {
        write_study(&dir, &format!("name = {name:?}"));
        let r = hmcc(&dir, &["doe", "s.toml", "--dry-run"]);
        assert_usage(&r, "'name'", name);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn reports_go_next_to_the_study_file_by_default() {
    let dir = scratch("reportdir");
    let sub = dir.join("sub");
    std::fs::create_dir_all(&sub).expect("mkdir");
    write_study(&sub, "name = \"nextto\"");
    std::fs::write(sub.join("data.csv"), "run,w1\n1,1.0\n2,2.0\n3,3.5\n4,4.0\n")
        .expect("write data");
    let r = hmcc(
        &dir,
        &["doe", "analyze", "sub/data.csv", "--study", "sub/s.toml"],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(
        sub.join("nextto_results/report.md").is_file(),
        "{}",
        r.stderr
    );
    assert!(!dir.join("nextto_results").exists());
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 3 (study part): responses of ±1e308 ----

#[test]
fn huge_responses_do_not_hang_the_report() {
    let dir = scratch("hugeresp");
    write_study(&dir, "name = \"huge\"");
    std::fs::write(
        dir.join("data.csv"),
        "run,w1\n1,1e308\n2,-1e308\n3,1e308\n4,-1e308\n",
    )
    .expect("write data");
    let r = hmcc(
        &dir,
        &[
            "doe", "analyze", "data.csv", "--study", "s.toml", "--out", "out",
        ],
    );
    assert!(matches!(r.code, Some(0 | 1)), "{}", r.stderr);
    if r.code == Some(0) {
        assert!(dir.join("out/report.md").is_file());
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 11: an interrupt while the result is written ----

#[cfg(unix)]
#[test]
fn an_interrupt_while_writing_leaves_no_temporary_file() {
    let dir = scratch("sigint");
    let model = "model Wide\n  Real x(start = 1, fixed = true);\n  Real y[20];\nequation\n  der(x) = -x;\n  for i in 1:20 loop\n    y[i] = i * x;\n  end for;\nend Wide;\n";
    std::fs::write(dir.join("wide.hmc"), model).expect("write");
    // 200,001 rows of 22 columns: tens of megabytes, seconds of writing in a debug build
    let mut child = Command::new(env!("CARGO_BIN_EXE_hmcc"))
        .current_dir(&dir)
        .args([
            "simulate",
            "wide.hmc",
            "--interval",
            "5e-6",
            "-o",
            "big.csv",
        ])
        .env_remove("HMC_PATH")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("run hmcc");
    let temporary = |dir: &Path| {
        std::fs::read_dir(dir)
            .expect("list")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect::<Vec<_>>()
    };
    let started = Instant::now();
    loop {
        if !temporary(&dir).is_empty() {
            break;
        }
        if let Some(s) = child.try_wait().expect("wait") {
            panic!("hmcc finished ({s}) before its temporary file was seen");
        }
        assert!(started.elapsed() < LIMIT, "no temporary file appeared");
        std::thread::sleep(Duration::from_millis(2));
    }
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill -INT");
    assert!(kill.success());
    let status = child.wait().expect("wait");
    assert_eq!(status.code(), Some(130), "{status}");
    assert!(
        temporary(&dir).is_empty(),
        "left behind: {:?}",
        temporary(&dir)
    );
    assert!(
        !dir.join("big.csv").exists(),
        "a partial result was written"
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ---- items 12 and 13: variables assigned in `when` ----

#[test]
fn a_when_assigned_variable_read_by_an_equation_is_balanced() {
    let dir = scratch("whenread");
    let cases = [
        "model W\n  discrete Real k;\n  Real y;\nequation\n  when time > 0.5 then\n    k = 1;\n  end when;\n  y = k;\nend W;\n",
        "model W\n  Real x(start = 0, fixed = true);\n  discrete Real u;\nequation\n  when time > 0.5 then\n    u = 1;\n  end when;\n  der(x) = u;\nend W;\n",
    ];
    for (k, text) in cases.iter().enumerate() {
        std::fs::write(dir.join("w.hmc"), text).expect("write");
        let r = hmcc(&dir, &["simulate", "w.hmc", "-o", "w.csv"]);
        assert_eq!(r.code, Some(0), "case {k}: {}", r.stderr);
        let csv = std::fs::read_to_string(dir.join("w.csv")).expect("csv");
        let last: Vec<f64> = csv
            .lines()
            .last()
            .expect("rows")
            .split(',')
            .map(|x| x.parse().expect("number"))
            .collect();
        // y = k = 1 after the event; x = ∫u = 0.5 at t = 1
        let want = if k == 0 { 1.0 } else { 0.5 };
        assert!(
            last[1..].iter().any(|v| (v - want).abs() < 1e-6),
            "case {k}: {last:?}"
        );
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_equation_beside_a_when_assignment_is_over_determined() {
    let dir = scratch("whenover");
    let text = "model W\n  Real y;\nequation\n  y = 2;\n  when time > 0.5 then\n    y = 1;\n  end when;\nend W;\n";
    let r = check_text(&dir, "w.hmc", text, &[]);
    assert_located(&r, "w.hmc", "equation and when");
    assert!(r.stderr.contains("E0301"), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 15: a parameter bound to something that varies in time ----

#[test]
fn a_parameter_bound_to_der_is_a_located_error() {
    let dir = scratch("paramder");
    for (stem, binding) in [("der", "der(p)"), ("time", "2 * time"), ("var", "p")] {
        let text = format!(
            "model P\n  Real p(start = 1, fixed = true);\n  parameter Real c = {binding};\nequation\n  der(p) = -p;\nend P;\n"
        );
        let file = format!("{stem}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, binding);
        assert!(r.stderr.contains("parameter `c`"), "{}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 18: a metric that cannot be computed is a warning ----

#[test]
fn a_run_too_short_for_the_switch_time_warns_once() {
    let dir = scratch("shortswitch");
    let model = "model S\n  Real w(start = 1, fixed = true);\n  Real tau = 1;\nequation\n  der(w) = -w;\n  annotation(__hmc(shiftQuality(speed = \"w\", torque = \"tau\", switchTime = 20, wheelRadius = 1, axleRatio = 1)));\nend S;\n";
    std::fs::write(dir.join("s.hmc"), model).expect("write");
    let r = hmcc(&dir, &["simulate", "s.hmc", "-o", "s.csv"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(dir.join("s.csv").is_file());
    assert!(r.stderr.contains("warning: shift quality:"), "{}", r.stderr);
    assert!(
        !r.stderr.contains("shift quality: shift quality"),
        "{}",
        r.stderr
    );
    // asked for explicitly, the metrics are an error (once prefixed)
    let r = hmcc(
        &dir,
        &[
            "simulate",
            "s.hmc",
            "-o",
            "s.csv",
            "--metrics-json",
            "m.json",
        ],
    );
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        !r.stderr.contains("shift quality: shift quality"),
        "{}",
        r.stderr
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ---- items 18 and 19: files that are not text, experiment annotation errors ----

#[test]
fn a_model_file_that_is_not_text_is_a_model_error() {
    let dir = scratch("nottext");
    let cases: [(&str, Vec<u8>); 3] = [
        ("utf8.hmc", b"model M\n  Real x = 1\xff;\nend M;\n".to_vec()),
        (
            "random.hmc",
            (0..400u64)
                .map(|k| (k * 2_654_435_761 % 251) as u8)
                .collect(),
        ),
        ("nul.hmc", b"model M\n  Real x\0 = 1;\nend M;\n".to_vec()),
    ];
    for (file, bytes) in &cases {
        std::fs::write(dir.join(file), bytes).expect("write");
        let r = hmcc(&dir, &["check", file]);
        assert_located(&r, file, file);
    }
    let r = hmcc(&dir, &["check", "utf8.hmc"]);
    assert!(r.stderr.starts_with("utf8.hmc:2:13:"), "{}", r.stderr);
    let r = hmcc(&dir, &["check", "nul.hmc"]);
    assert!(r.stderr.contains("NUL"), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_experiment_annotation_error_names_the_model_file() {
    let dir = scratch("experiment");
    for (k, ann) in ["StopTime = -1", "Tolerance = 0", "Interval = -0.1"]
        .iter()
        .enumerate()
    {
        let text = SMALL.replace(
            "end Small;",
            &format!("  annotation(experiment({ann}));\nend Small;"),
        );
        std::fs::write(dir.join("e.hmc"), text).expect("write");
        let r = hmcc(&dir, &["simulate", "e.hmc", "-o", "e.csv"]);
        assert_eq!(r.code, Some(1), "case {k}: {}", r.stderr);
        assert!(
            r.stderr.contains("e.hmc") && r.stderr.contains("experiment"),
            "{}",
            r.stderr
        );
    }
    // the same values on the command line stay usage errors
    let r = hmcc(&dir, &["simulate", "e.hmc", "--interval", "-0.1"]);
    assert_eq!(r.code, Some(2), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 16: what --set may set ----

#[test]
fn set_takes_only_public_parameters_with_values_of_their_type() {
    let dir = scratch("set");
    let model = "model S\n  parameter Real k = 1;\n  parameter Boolean on = true;\n  parameter Integer n = 2;\n  Sub sub;\n  Real x(start = 1, fixed = true);\nprotected\n  constant Real c = 3;\n  parameter Real hidden = 4;\nequation\n  der(x) = -k * x * c * hidden * n;\nend S;\nmodel Sub\n  parameter Real g = 9.81;\nend Sub;\n";
    std::fs::write(dir.join("s.hmc"), model).expect("write");
    let refused = [
        ("c=5", "protected"),
        ("hidden=5", "protected"),
        ("on=2", "Boolean"),
        ("n=1.5", "Integer"),
        ("x=2", "not a parameter"),
        ("sub=1", "is a component"),
    ];
    for (set, why) in refused {
        let r = hmcc(&dir, &["check", "s.hmc", "--model", "S", "--set", set]);
        // check has no --set; simulate does
        let r = if r.code == Some(2) && r.stderr.contains("unexpected argument") {
            hmcc(
                &dir,
                &[
                    "simulate", "s.hmc", "--model", "S", "--set", set, "-o", "s.csv",
                ],
            )
        } else {
            r
        };
        assert_eq!(r.code, Some(1), "--set {set}: {}", r.stderr);
        assert!(
            r.stderr.contains("--set") && r.stderr.contains(why),
            "--set {set}: {}",
            r.stderr
        );
        assert!(
            r.stderr.len() < 2_000,
            "--set {set}: {} bytes of stderr",
            r.stderr.len()
        );
    }
    for set in ["k=2", "on=false", "n=3", "sub.g=1"] {
        let r = hmcc(
            &dir,
            &[
                "simulate", "s.hmc", "--model", "S", "--set", set, "-o", "s.csv",
            ],
        );
        assert_eq!(r.code, Some(0), "--set {set}: {}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- found by the mutation test: a singular initialization Jacobian ----

#[test]
fn a_structurally_singular_initialization_fails_without_a_panic() {
    // a pump displacement of -6 m3 (a mutant of 75e-6) leaves the Newton matrix singular
    let dir = scratch("singularinit");
    let model =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/h_mode.hmc"))
            .expect("h_mode.hmc")
            .replace("= 75e-6 \"Pump displacement", "= 0-6 \"Pump displacement");
    std::fs::write(dir.join("h.hmc"), model).expect("write");
    let r = hmcc(
        &dir,
        &["simulate", "h.hmc", "--stop-time", "0.05", "-o", "h.csv"],
    );
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    assert!(r.stderr.contains("singular"), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17 (part): sample intervals that never advance ----

#[test]
fn a_sample_interval_that_does_not_advance_is_refused() {
    let dir = scratch("sample");
    for (k, args) in ["0, 0", "0, -1", "0, 0/0", "0/0, 1"].iter().enumerate() {
        let text = format!(
            "model S\n  discrete Real n(start = 0, fixed = true);\nequation\n  when sample({args}) then\n    n = pre(n) + 1;\n  end when;\nend S;\n"
        );
        let file = format!("s{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, args);
        assert!(r.stderr.contains("sample"), "{}", r.stderr);
    }
    let ok = "model S\n  discrete Real n(start = 0, fixed = true);\nequation\n  when sample(0, 0.1) then\n    n = pre(n) + 1;\n  end when;\nend S;\n";
    let r = check_text(&dir, "ok.hmc", ok, &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17: ill-formed arrays and tables ----

#[test]
fn ragged_matrices_and_disordered_tables_are_located_errors() {
    let dir = scratch("tables");
    let cases = [
        (
            "ragged.hmc",
            "model R\n  parameter Real A[2, 2] = [1, 2; 3];\n  Real y;\nequation\n  y = A[1, 1];\nend R;\n",
            "different lengths",
        ),
        (
            "raggedtable.hmc",
            "model R\n  Blocks.Tables.CombiTable1Ds t(table = [0, 1; 1]);\nequation\n  t.u = time;\nend R;\n",
            "different lengths",
        ),
        (
            "decreasing.hmc",
            "model R\n  Blocks.Tables.CombiTable1Ds t(table = [0, 1; 2, 3; 1, 5]);\nequation\n  t.u = time;\nend R;\n",
            "2 is followed by 1",
        ),
        (
            "decreasing2d.hmc",
            "model R\n  Blocks.Tables.CombiTable2Ds t(table = [0, 2, 1; 0, 1, 2; 1, 3, 4]);\nequation\n  t.u1 = time;\n  t.u2 = 1;\nend R;\n",
            "row 1",
        ),
        (
            "nan.hmc",
            "model R\n  Blocks.Sources.TimeTable t(table = [0, 1; 0/0, 2]);\nend R;\n",
            "finite",
        ),
        (
            "raggednested.hmc",
            "model R\n  parameter Real A[2, 2] = {{1, 2}, {3}};\n  Real y = A[1, 1] * time;\nend R;\n",
            "different sizes",
        ),
        (
            "size3.hmc",
            "model R\n  parameter Real t[2, 2] = [1, 2; 3, 4];\n  parameter Integer n = size(t, 3);\n  Real y = n * time;\nend R;\n",
            "`t` has 2 dimensions",
        ),
        (
            "size0.hmc",
            "model R\n  parameter Real t[2, 2] = [1, 2; 3, 4];\n  Real y = size(t, 0) * time;\nend R;\n",
            "`t` has 2 dimensions",
        ),
    ];
    for (file, text, why) in cases {
        let r = check_text(&dir, file, text, &[]);
        assert_located(&r, file, file);
        assert!(r.stderr.contains(why), "{file}: {}", r.stderr);
        // located in the user's file, where the value was written
        assert!(r.stderr.starts_with(file), "{file}: {}", r.stderr);
        // a value evaluated twice is reported once
        assert_eq!(
            r.stderr.matches("error[").count(),
            1,
            "{file}: {}",
            r.stderr
        );
    }
    // a repeated abscissa is a jump, and is accepted
    let ok = "model R\n  Blocks.Sources.TimeTable t(table = [0, 0; 1, 0; 1, 1; 2, 1]);\nend R;\n";
    let r = check_text(&dir, "jump.hmc", ok, &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17: reinit of what is not a state ----

#[test]
fn reinit_of_a_parameter_or_a_discrete_variable_is_refused() {
    let dir = scratch("reinit");
    for (k, (decl, what)) in [
        ("parameter Real p = 1", "is a parameter"),
        (
            "discrete Real p(start = 0, fixed = true)",
            "is a discrete variable",
        ),
    ]
    .iter()
    .enumerate()
    {
        let text = format!(
            "model R\n  {decl};\n  Real x(start = 1, fixed = true);\nequation\n  der(x) = -x;\n  when x < 0.5 then\n    reinit(p, 2);\n  end when;\nend R;\n"
        );
        let file = format!("r{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, decl);
        assert!(r.stderr.contains(what), "{}", r.stderr);
        assert!(r.stderr.contains(&format!("{file}:7:5")), "{}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17: Integer overflow, Booleans as numbers, edge of a Real ----

#[test]
fn integer_overflow_is_refused_or_reported() {
    let dir = scratch("intoverflow");
    for (k, binding) in ["n + 1", "2 * n", "-n - 2", "n * n"].iter().enumerate() {
        let text = format!(
            "model R\n  parameter Integer n = 2147483647;\n  parameter Integer m = {binding};\n  Real y = m * time;\nend R;\n"
        );
        let file = format!("i{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, binding);
        assert!(r.stderr.contains("Integer range"), "{}", r.stderr);
        assert!(r.stderr.contains(&format!("{file}:3:3")), "{}", r.stderr);
    }
    // an Integer variable that overflows during the run is reported once, with time and value
    let text = "model R\n  parameter Integer n = 2147483647;\n  Integer m = n + integer(time * 10);\n  Real y = m;\nend R;\n";
    std::fs::write(dir.join("run.hmc"), text).expect("write");
    let r = hmcc(&dir, &["simulate", "run.hmc", "-o", "run.csv"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let warnings: Vec<&str> = r.stderr.lines().filter(|l| l.contains("warning")).collect();
    assert_eq!(warnings.len(), 1, "{}", r.stderr);
    assert!(
        warnings[0].starts_with("run.hmc:3:3: warning: `m` = 2147483648 at time 0.1"),
        "{}",
        r.stderr
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn booleans_are_not_numbers() {
    let dir = scratch("booleans");
    let cases = [
        ("Real y = b + 1", "`+`", "3:12"),
        ("Real y = 1 - (time > 1)", "`-`", "3:16"),
        ("Real y = 2 * true", "`*`", "3:16"),
        ("Real y = -b", "negated", "3:13"),
        ("parameter Real p = true + 1", "`+`", "3:22"),
        ("Boolean e = edge(x)", "`edge` needs a Boolean", "3:20"),
        ("Boolean e = edge(n)", "`edge` needs a Boolean", "3:20"),
    ];
    for (k, (line, why, at)) in cases.iter().enumerate() {
        let text = format!(
            "model R\n  Boolean b = time > 0.5;\n  {line};\n  Real x = time;\n  Integer n = integer(time);\nend R;\n"
        );
        let file = format!("b{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, line);
        assert!(r.stderr.contains(why), "{line}: {}", r.stderr);
        assert!(
            r.stderr.contains(&format!("{file}:{at}")),
            "{line}: {}",
            r.stderr
        );
    }
    let ok = "model R\n  Boolean b = time > 0.5;\n  Real y = if b then 1 else 0;\n  Boolean e = edge(b);\n  Boolean c = (time > 1) and not b;\nend R;\n";
    let r = check_text(&dir, "ok.hmc", ok, &[]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17: duplicate modifiers ----

#[test]
fn duplicate_modifiers_are_located_and_refused_fast() {
    let dir = scratch("dupmods");
    let sub = "model Sub\n  parameter Real k = 1;\n  Real w(start = 0, fixed = true);\nequation\n  der(w) = -k * w;\nend Sub;\n";
    let cases = [
        ("Sub s(k = 1, k = 2);", "`k`", "2:16"),
        ("Sub s(w(start = 1), w(start = 2));", "`w`", "2:25"),
        ("Sub s(w.start = 1, w(start = 2));", "`w`", "2:24"),
        ("Sub s(w(start = 1, start = 2));", "`start`", "2:22"),
    ];
    for (k, (decl, what, at)) in cases.iter().enumerate() {
        let text = format!("model R\n  {decl}\nend R;\n{sub}");
        let file = format!("d{k}.hmc");
        let r = check_text(&dir, &file, &text, &["--model", "R"]);
        assert_located(&r, &file, decl);
        assert!(
            r.stderr.contains(what) && r.stderr.contains("twice"),
            "{decl}: {}",
            r.stderr
        );
        assert!(
            r.stderr.contains(&format!("{file}:{at}")),
            "{decl}: {}",
            r.stderr
        );
    }
    // distinct attributes of one element are not duplicates
    let text = format!("model R\n  Sub s(w(start = 1), w(fixed = true), k = 2);\nend R;\n{sub}");
    let r = check_text(&dir, "ok.hmc", &text, &["--model", "R"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    // 100,000 of them: one short message, in bounded time
    let mods: Vec<String> = (0..100_000).map(|i| format!("k = {i}")).collect();
    let text = format!("model R\n  Sub s({});\nend R;\n{sub}", mods.join(", "));
    let started = Instant::now();
    let r = check_text(&dir, "many.hmc", &text, &["--model", "R"]);
    assert_located(&r, "many.hmc", "100k duplicates");
    assert_eq!(r.stderr.matches("error[").count(), 1, "{}", r.stderr.len());
    assert!(r.stderr.len() < 4_000, "{} bytes", r.stderr.len());
    assert!(started.elapsed() < LIMIT);
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 17: min/max attributes during the run ----

#[test]
fn min_and_max_violations_warn_once_with_time_and_value() {
    let dir = scratch("minmax");
    let text = "model R\n  Real x(start = 1, fixed = true, min = 0.5);\n  Real v(max = 0.2) = 1 - x;\n  Real ok(min = -1, max = 1) = x;\n  parameter Real m(min = 0) = -2;\nequation\n  der(x) = -x * m * m / 4;\nend R;\n";
    std::fs::write(dir.join("m.hmc"), text).expect("write");
    let r = hmcc(&dir, &["simulate", "m.hmc", "-o", "m.csv"]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert!(dir.join("m.csv").is_file());
    let warnings: Vec<&str> = r.stderr.lines().filter(|l| l.contains("warning")).collect();
    assert_eq!(warnings.len(), 3, "{}", r.stderr);
    // x = exp(-t) leaves [0.5, ∞) at ln 2 and v = 1 - x leaves (-∞, 0.2] at ln 1.25; the
    // check runs after each step, so the time reported is the end of the step that crossed
    let seen = |line: &str, name: &str, side: &str, t_cross: f64| {
        assert!(line.contains(&format!("`{name}` = ")), "{line}");
        assert!(line.contains(side), "{line}");
        let t: f64 = line
            .split("at time ")
            .nth(1)
            .and_then(|s| s.split(' ').next())
            .and_then(|s| s.parse().ok())
            .expect("a time");
        assert!(t >= t_cross && t < t_cross + 0.2, "{line}");
    };
    let line = |name: &str| {
        *warnings
            .iter()
            .find(|l| l.contains(&format!("`{name}`")))
            .expect("warned")
    };
    seen(line("x"), "x", "below its min = 0.5", 2f64.ln());
    seen(line("v"), "v", "above its max = 0.2", 1.25f64.ln());
    assert!(line("x").starts_with("m.hmc:2:3: warning:"), "{}", r.stderr);
    // a parameter outside its bounds is reported at the start
    assert!(
        line("m").starts_with("m.hmc:5:3: warning: `m` = -2 at time 0 is below its min = 0"),
        "{}",
        r.stderr
    );
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 18: clearer messages ----

#[test]
fn vars_selects_an_array_element() {
    let dir = scratch("varselem");
    let text = "model R\n  Real x[3](each start = 1, each fixed = true);\nequation\n  for i in 1:3 loop\n    der(x[i]) = -i * x[i];\n  end for;\nend R;\n";
    std::fs::write(dir.join("a.hmc"), text).expect("write");
    let r = hmcc(
        &dir,
        &["simulate", "a.hmc", "-o", "a.csv", "--vars", "x[2]"],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let csv = std::fs::read_to_string(dir.join("a.csv")).expect("csv");
    assert_eq!(csv.lines().next(), Some("\"time\",\"x[2]\""));
    let r = hmcc(
        &dir,
        &["simulate", "a.hmc", "-o", "a.csv", "--vars", "x[*]"],
    );
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let csv = std::fs::read_to_string(dir.join("a.csv")).expect("csv");
    assert_eq!(
        csv.lines().next(),
        Some("\"time\",\"x[1]\",\"x[2]\",\"x[3]\"")
    );
    // an element that does not exist: the suggestions are names that do
    let r = hmcc(
        &dir,
        &["simulate", "a.hmc", "-o", "a.csv", "--vars", "x[4]"],
    );
    assert_usage(&r, "no variable matches `x[4]`", "x[4]");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_table_column_is_named_as_written() {
    let dir = scratch("table-column");
    for (k, col) in ["-1", "0", "1", "3", "2.5"].iter().enumerate() {
        let text = format!(
            "model R\n  Blocks.Tables.CombiTable1Ds t(table = [0, 1; 1, 2], icol = {col});\nequation\n  t.u = time;\nend R;\n"
        );
        let file = format!("c{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_located(&r, &file, col);
        assert!(
            r.stderr.contains(&format!("column {col} is outside")),
            "{col}: {}",
            r.stderr
        );
        assert!(r.stderr.starts_with(&format!("{file}:2:")), "{}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_string_variable_is_named_as_a_string() {
    let dir = scratch("string");
    let text = "model R\n  String s = \"a\";\n  Real y = if s == \"a\" then 1 else 2;\nend R;\n";
    let r = check_text(&dir, "s.hmc", text, &[]);
    assert_located(&r, "s.hmc", "String");
    assert!(
        r.stderr.contains("`s` is a String") && !r.stderr.contains("unknown variable"),
        "{}",
        r.stderr
    );
    assert!(r.stderr.contains("s.hmc:2:3"), "{}", r.stderr);
    // a String parameter is a message of `assert`
    let text = "model R\n  parameter String s = \"y passed \" + \"0.5\";\n  Real y = time;\nequation\n  assert(y < 0.5, s);\nend R;\n";
    std::fs::write(dir.join("a.hmc"), text).expect("write");
    let r = hmcc(&dir, &["simulate", "a.hmc", "-o", "a.csv"]);
    assert_eq!(r.code, Some(1), "{}", r.stderr);
    assert!(
        r.stderr.contains("assertion failed: y passed 0.5"),
        "{}",
        r.stderr
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn an_unconnected_input_is_named_with_its_component() {
    let dir = scratch("input");
    let text = "model R\n  Rotational.Components.Inertia J1(J = 1, w(start = 1, fixed = true));\n  Rotational.Components.Inertia J2(J = 1, w(start = 0, fixed = true));\n  Rotational.Components.Clutch c(fn_max = 100);\nequation\n  connect(J1.flange_b, c.flange_a);\n  connect(c.flange_b, J2.flange_a);\nend R;\n";
    let r = check_text(&dir, "in.hmc", text, &[]);
    assert_located(&r, "in.hmc", "unconnected input");
    assert!(
        r.stderr
            .starts_with("in.hmc:4:3: error[E0302]: the input `c.f_normalized` is not connected"),
        "{}",
        r.stderr
    );
    assert!(!r.stderr.contains("J2.a"), "{}", r.stderr);
    // given a value by a modifier, an equation or a connection, it is fine
    for fix in [
        text.replace("c(fn_max = 100)", "c(fn_max = 100, f_normalized = 1)"),
        text.replace("equation\n", "equation\n  c.f_normalized = 1;\n"),
        text.replace(
            "equation\n",
            "  Blocks.Sources.Constant one(k = 1);\nequation\n  connect(one.y, c.f_normalized);\n",
        ),
    ] {
        let r = check_text(&dir, "ok.hmc", &fix, &[]);
        assert_eq!(r.code, Some(0), "{fix}\n{}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 12 (a variant): a discrete variable with an equation, read on the right ----

#[test]
fn a_discrete_variable_read_on_the_right_is_balanced() {
    let dir = scratch("discreteright");
    for (k, decl) in [
        "Integer m = 3",
        "Integer m = n + 1",
        "discrete Real m = n",
        "Integer m = integer(time)",
    ]
    .iter()
    .enumerate()
    {
        let text = format!(
            "model R\n  parameter Integer n = 2;\n  {decl};\n  Real y;\nequation\n  y = m;\nend R;\n"
        );
        let file = format!("m{k}.hmc");
        let r = check_text(&dir, &file, &text, &[]);
        assert_eq!(r.code, Some(0), "{decl}: {}", r.stderr);
        assert!(r.stdout.contains("0 states"), "{decl}: {}", r.stdout);
    }
    let _ = std::fs::remove_dir_all(dir);
}

// ---- item 3 (simulate part): plotting ±1e308 ends ----

#[test]
fn plotting_huge_values_ends() {
    let dir = scratch("plothuge");
    let text = "model R\n  Real y = 1e308 * sin(10 * time);\n  Real z = -1e308;\n  Real w = if time < 0.5 then 1e308 else -1e308;\nend R;\n";
    std::fs::write(dir.join("p.hmc"), text).expect("write");
    for plot in ["p.svg", "p.png"] {
        let r = hmcc(&dir, &["simulate", "p.hmc", "-o", "p.csv", "--plot", plot]);
        assert_eq!(r.code, Some(0), "{plot}: {}", r.stderr);
        assert!(dir.join(plot).is_file());
    }
    let _ = std::fs::remove_dir_all(dir);
}
