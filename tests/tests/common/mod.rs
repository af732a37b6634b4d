//! What the process-level tests share: finding the workspace's binaries, reading a run's
//! metrics.

use std::path::{Path, PathBuf};

/// The path of binary `name` of this build (`target/<profile>/<name>`, beside the test's own
/// `target/<profile>/deps/<test>-…`).
#[allow(dead_code)] // not every test binary that includes this module runs binaries
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let path = exe.parent().unwrap().parent().unwrap().join(name);
    assert!(
        path.is_file(),
        "{} not built; run the tests with `cargo test --workspace` (it builds every binary)",
        path.display()
    );
    path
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
