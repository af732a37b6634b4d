//! What the process-level tests share: finding the workspace's binaries.

use std::path::PathBuf;

/// The path of binary `name` of this build (`target/<profile>/<name>`, beside the test's own
/// `target/<profile>/deps/<test>-…`).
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
