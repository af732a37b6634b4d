//! Who owns a run directory (issue 15): one learner at a time, refused starts write nothing,
//! spawned actors do not outlive a SIGKILL'd learner, stale temporaries are swept.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const TINY: &str = "[env]\nslots_per_episode = 10\n\
[mahppo]\nactor_trunk = [16]\nbranch_width = 8\ncritic_hidden = [16]\nbuffer_size = 40\n\
minibatch_size = 20\nreuse = 1\nepisodes = 8\n\
[run]\nenvs_per_actor = 2\nfragment_steps = 10\ncheckpoint_every = 1\nheartbeat_ms = 100\n\
no_actor_timeout_s = 60\n";

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarmrl-own-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("tiny.toml"), TINY).unwrap();
    dir
}

fn learner() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_learner"));
    c.env("RUST_LOG", "info").stdin(Stdio::null());
    c
}

fn run(args: &[&str]) -> (i32, String) {
    let out = learner().args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Waits until `cond` holds, at most `limit`.
fn wait_for(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    cond()
}

/// A finished tiny run at `dir/run` (in-process actors, a few seconds).
fn trained_run(dir: &Path) -> PathBuf {
    let run_dir = dir.join("run");
    let (code, err) = run(&[
        "--transport",
        "inproc",
        "--spawn-actors",
        "1",
        "--config",
        dir.join("tiny.toml").to_str().unwrap(),
        "--out",
        run_dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    run_dir
}

/// `run_dir` resumed to 16 episodes with an in-process actor.
fn resume_inproc(run_dir: &Path) -> (i32, String) {
    run(&[
        "--transport",
        "inproc",
        "--spawn-actors",
        "1",
        "--resume",
        run_dir.to_str().unwrap(),
        "--episodes",
        "16",
    ])
}

/// A learner resuming `run_dir` over iceoryx2 and waiting for actors that never come: it owns
/// the run directory until killed.
fn owner(run_dir: &Path, service: &str) -> Child {
    let child = learner()
        .args([
            "--spawn-actors",
            "0",
            "--service",
            service,
            "--episodes",
            "1000",
        ])
        .arg("--resume")
        .arg(run_dir)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    let lock = run_dir.join("run.lock");
    let log = run_dir.join("learner.log");
    assert!(
        wait_for(Duration::from_secs(20), || {
            std::fs::read_to_string(&lock).is_ok_and(|t| t.trim() == pid)
                && std::fs::read_to_string(&log)
                    .is_ok_and(|l| l.matches("waiting for actors").count() >= 2)
        }),
        "the learner never took the lock and opened the run"
    );
    child
}

#[test]
fn a_run_directory_has_one_owner_and_a_refused_start_writes_nothing() {
    let dir = scratch("lock");
    let run_dir = trained_run(&dir);
    let service = format!("swarmrl-own-test-{}", std::process::id());
    let mut first = owner(&run_dir, &service);
    let read = |name: &str| std::fs::read_to_string(run_dir.join(name)).unwrap();
    let (config_before, metrics_before) = (read("config.toml"), read("metrics.csv"));

    // A second learner resuming the same run is refused, naming the owner's pid.
    let (code, err) = resume_inproc(&run_dir);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("in use by another learner") && err.contains(&first.id().to_string()),
        "{err}"
    );
    // A fresh start into the run (another algorithm) is refused before anything is written:
    // before, config.toml was overwritten first and the report then mislabelled the run.
    let (code, err) = run(&[
        "--transport",
        "inproc",
        "--spawn-actors",
        "1",
        "--algo",
        "hppo",
        "--out",
        run_dir.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("already holds a run"), "{err}");
    assert_eq!(read("config.toml"), config_before);
    assert_eq!(read("metrics.csv"), metrics_before);

    // Another run on the owner's service is refused, naming it (before: actors bounced
    // between the two learners).
    let other = dir.join("other-run");
    let (code, err) = run(&[
        "--spawn-actors",
        "1",
        "--service",
        &service,
        "--config",
        dir.join("tiny.toml").to_str().unwrap(),
        "--out",
        other.to_str().unwrap(),
    ]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!(
            "pid {}) is running on service {service}",
            first.id()
        )),
        "{err}"
    );
    assert!(!other.exists(), "nothing written for a refused start");

    // SIGKILL frees the lock (the OS releases it): the run resumes and finishes.
    first.kill().unwrap();
    first.wait().unwrap();
    let (code, err) = resume_inproc(&run_dir);
    assert_eq!(code, 0, "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stale_temporaries_are_swept_when_a_run_resumes() {
    let dir = scratch("sweep");
    let run_dir = trained_run(&dir);
    // What a checkpoint interrupted by a crash or a full disk leaves behind.
    let ckpts = run_dir.join("checkpoints");
    let tmp = ckpts.join(".update-000009.tmp-4242");
    std::fs::create_dir_all(&tmp).unwrap();
    std::fs::write(tmp.join("tensors.f32"), [0u8; 64]).unwrap();
    std::fs::create_dir_all(ckpts.join(".update-000002.old-4242")).unwrap();
    std::fs::write(run_dir.join(".config.toml.tmp"), "").unwrap();
    let (code, err) = resume_inproc(&run_dir);
    assert_eq!(code, 0, "{err}");
    let left: Vec<String> = std::fs::read_dir(&ckpts)
        .unwrap()
        .chain(std::fs::read_dir(&run_dir).unwrap())
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn spawned_actors_exit_when_their_learner_is_killed() {
    let dir = scratch("orphans");
    let run_dir = dir.join("run");
    let service = format!("swarmrl-own-orphans-{}", std::process::id());
    let mut learner_proc = learner()
        .args([
            "--spawn-actors",
            "2",
            "--service",
            &service,
            "--episodes",
            "100000",
        ])
        .arg("--config")
        .arg(dir.join("tiny.toml"))
        .arg("--out")
        .arg(&run_dir)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The actors' pids, from the learner's log once both have started.
    let log = run_dir.join("learner.log");
    let mut pids: Vec<u32> = Vec::new();
    assert!(
        wait_for(Duration::from_secs(30), || {
            pids = std::fs::read_to_string(&log)
                .unwrap_or_default()
                .lines()
                .filter(|l| l.contains("actor process started"))
                .filter_map(|l| {
                    l.split("pid=")
                        .nth(1)?
                        .split_whitespace()
                        .next()?
                        .parse()
                        .ok()
                })
                .collect();
            pids.len() >= 2 && run_dir.join("metrics.csv").is_file()
        }),
        "actors never started"
    );
    learner_proc.kill().unwrap();
    learner_proc.wait().unwrap();
    // Before: they waited for a learner for minutes (forever). Now SIGTERM at its death.
    let alive = |pid: &u32| {
        // A zombie has exited: only its parent (now init) has yet to reap it.
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .is_ok_and(|s| s.split_whitespace().nth(2).is_none_or(|state| state != "Z"))
    };

    assert!(
        wait_for(Duration::from_secs(15), || !pids.iter().any(alive)),
        "actors {pids:?} outlived their learner"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_tamperable_iceoryx2_directory_is_refused_before_anything_is_spawned_or_written() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch("ipc-root");
    let root = dir.join("iceoryx2");
    std::fs::create_dir(&root).unwrap();
    // Pre-created for everybody to write (before: used silently).
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o777)).unwrap();
    let out = dir.join("run");
    let result = learner()
        .env(protocol::transport::ipc::ROOT_ENV, &root)
        .args(["--spawn-actors", "2", "--config"])
        .arg(dir.join("tiny.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&result.stderr);
    assert_eq!(result.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&root.display().to_string())
            && err.contains("mode 777")
            && err.contains(protocol::transport::ipc::ROOT_ENV),
        "{err}"
    );
    assert!(!out.exists(), "nothing written for a refused start");
    assert_eq!(
        std::fs::read_dir(&root).unwrap().count(),
        0,
        "iceoryx2 used it"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
