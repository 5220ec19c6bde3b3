//! Helpers shared by the test files that run external programs (`tests/fmu.rs`,
//! `tests/slurm.rs`): where the repository is, and running a child process with a time limit
//! so that a hanging program fails the test instead of stalling CI.

use std::path::Path;
use std::process::{Child, Output};
use std::time::{Duration, Instant};

/// The repository root (the `hmcc` package's folder).
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Waits for `child` at most `limit`; kills it (and fails the test) after that.
pub fn wait_limited(mut child: Child, limit: Duration, what: &str) -> Output {
    let start = Instant::now();
    loop {
        match child.try_wait().expect("try_wait") {
            Some(_) => return child.wait_with_output().expect("output"),
            None if start.elapsed() > limit => {
                let _ = child.kill();
                let o = child.wait_with_output().expect("output");
                panic!(
                    "{what} did not finish within {} s\nstderr:\n{}",
                    limit.as_secs(),
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            None => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}
