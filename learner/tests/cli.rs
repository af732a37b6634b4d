//! The learner binary's handling of bad input: a clear message naming the problem, exit 1.

use std::process::Command;

fn learner(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(args)
        .env("RUST_LOG", "off")
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_are_errors_naming_what_is_wrong() {
    let dir = std::env::temp_dir().join(format!("swarmrl-learner-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[mahppo]\nminibatch_size = 5000\n").unwrap();
    let (code, err) = learner(&["--config", bad.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("minibatch_size"),
        "{err}"
    );

    let (code, err) = learner(&["--resume", "/nonexistent/run"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("cannot resume from /nonexistent/run") && err.contains("does not exist"),
        "{err}"
    );

    // A run directory with no checkpoint.
    let empty = dir.join("empty-run");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, err) = learner(&["--resume", empty.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("neither a checkpoint"), "{err}");

    // In-process actors that cannot exist: an error, not a wait for ever.
    let (code, err) = learner(&["--transport", "inproc", "--spawn-actors", "0"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--spawn-actors must be ≥ 1"), "{err}");

    let (code, err) = learner(&["--transport", "carrier-pigeon"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("iceoryx2") && err.contains("inproc"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
