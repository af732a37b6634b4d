//! What the benches of this crate share: where the deploy files are, and writing a bench's own
//! figures (counted FLOP, memory, …) as JSON beside criterion's results in `target/criterion/`,
//! so a results page can quote both from files.

use std::path::{Path, PathBuf};

/// The repository's `deploy/` directory.
pub fn deploy_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

/// Writes `value` to `target/criterion/<name>` (honouring `CARGO_TARGET_DIR`).
pub fn write_beside_criterion(name: &str, value: serde_json::Value) {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"),
        PathBuf::from,
    );
    let path = target.join("criterion").join(name);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).expect("target/criterion");
    }
    let text = serde_json::to_string_pretty(&value).unwrap();
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}
