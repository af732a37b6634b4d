//! The actor binary's handling of bad input: a clear message naming the problem, exit 1.

use std::process::Command;

fn actor(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_actor"))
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
fn a_bad_config_is_an_error_naming_the_file_and_field() {
    let dir = std::env::temp_dir().join(format!("swarmrl-actor-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[env]\nnum_users = 0\n").unwrap();
    let (code, err) = actor(&[
        "--id",
        "0",
        "--service",
        "s",
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("num_users"),
        "{err}"
    );

    let (code, err) = actor(&[
        "--id",
        "0",
        "--service",
        "s",
        "--config",
        "/nonexistent/run.toml",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("/nonexistent/run.toml"), "{err}");

    let (code, err) = actor(&["--id", "0", "--service", "s", "--envs", "0"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--envs"), "{err}");

    let (code, err) = actor(&["--config", bad.to_str().unwrap()]);
    assert_eq!(code, 2, "clap's usage error: {err}");
    assert!(err.contains("--id"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_actor_with_no_learner_exits_after_its_timeout() {
    let dir = std::env::temp_dir().join(format!("swarmrl-actor-alone-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("alone.toml");
    std::fs::write(
        &config,
        "[run]\nno_learner_timeout_s = 2.0\nheartbeat_ms = 100\n",
    )
    .unwrap();
    let service = format!("swarmrl-alone-{}", std::process::id());
    let start = std::time::Instant::now();
    let (code, err) = actor(&[
        "--id",
        "0",
        "--service",
        &service,
        "--config",
        config.to_str().unwrap(),
    ]);
    // Before: it waited for a learner for ever (an orphan of a SIGKILL'd learner did too).
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("no learner for 2 s"), "{err}");
    assert!(start.elapsed() < std::time::Duration::from_secs(30));
    let _ = std::fs::remove_dir_all(&dir);
}
