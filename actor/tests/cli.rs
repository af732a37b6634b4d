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

    // Before: "capacity overflow", a panic (found by tests/tests/integration/cli_fuzz.rs).
    let (code, err) = actor(&[
        "--id",
        "0",
        "--service",
        "s",
        "--envs",
        "18446744073709551615",
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("--envs 18446744073709551615") && err.contains("fragment"),
        "{err}"
    );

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

/// A test that cannot run here (`why`: what is missing) skips, saying so, off CI; under
/// `CI=true`, where everything the tests need is there, that is a failure.
fn cannot_run(why: &str) {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    assert!(!ci, "CI=true, but this test cannot run here: {why}");
    // Straight to stderr, past the test harness's capture, so the skip shows in the output.
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr(), "skipped (not on CI): {why}");
}

/// The actor binary and the libraries it loads from `$LIBTORCH/lib`, linked (or copied, across
/// file systems) into `dir`, so that another user can run it even where the checkout lies
/// under a directory that user may not enter (e.g. /root).
fn reachable_actor(dir: &std::path::Path) -> std::path::PathBuf {
    let link_or_copy = |from: &std::path::Path, to: &std::path::Path| {
        if std::fs::hard_link(from, to).is_err() {
            std::fs::copy(from, to).unwrap_or_else(|e| panic!("{}: {e}", from.display()));
        }
    };
    let exe = dir.join("actor");
    link_or_copy(env!("CARGO_BIN_EXE_actor").as_ref(), &exe);
    let libtorch = std::path::PathBuf::from(
        std::env::var("LIBTORCH").expect("LIBTORCH (set by .cargo/config.toml)"),
    );
    let libs = dir.join("lib");
    std::fs::create_dir(&libs).unwrap();
    for entry in std::fs::read_dir(libtorch.join("lib")).unwrap() {
        let path = entry.unwrap().path();
        // Following symbolic links: the copy holds files only.
        link_or_copy(
            &std::fs::canonicalize(&path).unwrap(),
            &libs.join(path.file_name().unwrap()),
        );
    }
    exe
}

#[test]
fn another_users_actor_is_told_whose_iceoryx2_directory_it_met_and_what_to_do() {
    use std::os::unix::fs::PermissionsExt;
    use std::os::unix::process::CommandExt;
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        cannot_run("starting an actor as another user needs root");
        return;
    }
    let dir = std::env::temp_dir().join(format!("swarmrl-actor-foreign-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let exe = reachable_actor(&dir);
    // The learner's (root's) iceoryx2 directory, as iceoryx2 leaves it: 0750.
    let root = dir.join("iceoryx2");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o750)).unwrap();
    let out = Command::new(&exe)
        .args(["--id", "0", "--service", "swarmrl-foreign"])
        .env("RUST_LOG", "off")
        .env("LD_LIBRARY_PATH", dir.join("lib"))
        .env(protocol::transport::ipc::ROOT_ENV, &root)
        .uid(65534)
        .gid(65534)
        .output()
        .unwrap_or_else(|e| panic!("starting {} as uid 65534: {e}", exe.display()));
    let err = String::from_utf8_lossy(&out.stderr);
    // Before: iceoryx2's `InternalError`, naming no cause.
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&root.display().to_string())
            && err.contains("belongs to another user (uid 0)")
            && err.contains("this one (uid 65534)")
            && err.contains(protocol::transport::ipc::ROOT_ENV),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
