//! What the process-level tests share: running the workspace's commands, reading a run's
//! metrics.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A command of the workspace (`learner`, `actor`, `eval`, `report`, `study-table`,
/// `export`) as a process: this package's multi-call binary, `swarmrl-tests NAME`, which runs
/// exactly that binary's code (see `src/main.rs`), built for these tests.
pub fn command(name: &str) -> Command {
    let mut c = Command::new(multi_call());
    c.arg(name);
    c
}

/// The multi-call binary's path.
pub fn multi_call() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_swarmrl-tests"))
}

/// A test that cannot run here (`why`: what is missing) skips, saying so, off CI; under
/// `CI=true`, where everything the tests need is installed, that is a failure, so a CI that
/// lost root or a tool does not stay green.
#[allow(dead_code)] // not every test binary that includes this module needs the machine
pub fn cannot_run(why: &str) {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    assert!(!ci, "CI=true, but this test cannot run here: {why}");
    // Straight to stderr, past the test harness's capture, so the skip shows in the output.
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "skipped (not on CI): {why}");
}

/// metrics.csv's columns that measure time, not learning: they differ between any two runs.
pub const WALL_CLOCK_COLUMNS: [&str; 6] = [
    "samples_per_s",
    "gather_s",
    "update_s",
    "wall_s",
    "train_s",
    "eval_s",
];

/// The rows of `dir`'s metrics.csv (the header first) without [`WALL_CLOCK_COLUMNS`].
#[allow(dead_code)] // not every test binary that includes this module compares runs
pub fn learning_columns(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap_or_default();
    let Some(header) = text.lines().next() else {
        return Vec::new();
    };
    let keep: Vec<usize> = header
        .split(',')
        .enumerate()
        .filter(|(_, name)| !WALL_CLOCK_COLUMNS.contains(name))
        .map(|(i, _)| i)
        .collect();
    text.lines()
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}
