//! The learner binary's handling of bad input: a clear message naming the problem, exit 1.

use std::process::Command;

fn learner(args: &[&str]) -> (i32, String) {
    learner_logging(args, "off")
}

fn learner_logging(args: &[&str], rust_log: &str) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(args)
        .env("RUST_LOG", rust_log)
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

#[test]
fn set_overrides_are_applied_after_the_file_and_bad_ones_name_the_key() {
    let dir = std::env::temp_dir().join(format!("swarmrl-learner-set-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("run.toml");
    std::fs::write(
        &file,
        "[env]\nnum_users = 7\n[mahppo]\nminibatch_size = 5000\n",
    )
    .unwrap();
    let out = dir.join("never");
    let args = |extra: &[&str]| {
        let mut a = vec!["--transport", "inproc", "--spawn-actors", "1"];
        a.extend_from_slice(&[
            "--config",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        a.extend_from_slice(extra);
        a.into_iter().map(str::to_string).collect::<Vec<_>>()
    };
    let call = |extra: &[&str]| {
        let a = args(extra);
        learner_logging(&a.iter().map(String::as_str).collect::<Vec<_>>(), "info")
    };
    // An unknown key, a value of the wrong type, a malformed override: named, exit 1 or 2.
    let (code, err) = call(&["--set", "mahppo.minibatch_sise=64"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("--set mahppo.minibatch_sise=64") && err.contains("minibatch_sise"),
        "{err}"
    );
    let (code, err) = call(&["--set", "env.num_users=many"]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("--set env.num_users=many"), "{err}");
    let (code, err) = call(&["--set", "env.num_users"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("expected KEY=VALUE"), "{err}");
    // The file's bad value stays an error naming the file, with the overrides named too ...
    let (code, err) = call(&["--set", "env.num_users=8"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("run.toml with --set env.num_users=8") && err.contains("minibatch_size"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written for a refused start");
    // ... and an override fixes it: the later one wins, the rest of the file stays.
    let (code, err) = call(&[
        "--set",
        "mahppo.minibatch_size=64",
        "--set",
        "mahppo.buffer_size=128",
        "--set",
        "mahppo.episodes=0",
        "--set",
        "mahppo.episodes=8",
        "--set",
        "env.slots_per_episode=16",
        "--set",
        "mahppo.actor_trunk=[16]",
        "--set",
        "mahppo.critic_hidden=[16]",
        "--set",
        "mahppo.branch_width=8",
        "--set",
        "run.fragment_steps=16",
        "--no-tensorboard",
    ]);
    assert_eq!(code, 0, "{err}");
    let written = run_config::RunConfig::from_file(&out.join("config.toml")).unwrap();
    assert_eq!(written.env.num_users, 7, "the file's value");
    assert_eq!(written.mahppo.minibatch_size, 64);
    assert_eq!(written.mahppo.episodes, 8);
    assert_eq!(written.mahppo.actor_trunk, vec![16]);
    assert!(!out.join("tb").exists(), "--no-tensorboard");
    let log = std::fs::read_to_string(out.join("learner.log")).unwrap();
    assert!(
        log.contains("resolved configuration") && log.contains("minibatch_size = 64"),
        "the whole configuration is logged"
    );

    // --config is repeatable: a second file is layered over the first (a scenario over a
    // learning configuration), errors name both, and config.toml is the resolved whole.
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, "[env]\nnum_users = 6\nslots_per_episode = 16\n").unwrap();
    let out2 = dir.join("layered");
    let layered = |extra: &[&str]| {
        let mut a = vec![
            "--transport",
            "inproc",
            "--spawn-actors",
            "1",
            "--no-tensorboard",
        ];
        for f in [&file, &scenario] {
            a.extend_from_slice(&["--config", f.to_str().unwrap()]);
        }
        a.extend_from_slice(&["--out", out2.to_str().unwrap()]);
        a.extend_from_slice(extra);
        learner_logging(&a, "info")
    };
    let (code, err) = layered(&[]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("run.toml + ")
            && err.contains("scenario.toml")
            && err.contains("minibatch_size"),
        "{err}"
    );
    let small = [
        "--set",
        "mahppo.minibatch_size=64",
        "--set",
        "mahppo.buffer_size=128",
        "--set",
        "mahppo.episodes=8",
        "--set",
        "mahppo.actor_trunk=[16]",
        "--set",
        "mahppo.critic_hidden=[16]",
        "--set",
        "mahppo.branch_width=8",
    ];
    let (code, err) = layered(&small);
    assert_eq!(code, 0, "{err}");
    let written = run_config::RunConfig::from_file(&out2.join("config.toml")).unwrap();
    assert_eq!(written.env.num_users, 6, "the later file's value");
    assert_eq!(written.env.slots_per_episode, 16);
    assert_eq!(written.mahppo.minibatch_size, 64);
    let _ = std::fs::remove_dir_all(&dir);
}
