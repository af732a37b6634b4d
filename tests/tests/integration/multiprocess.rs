//! The real thing over iceoryx2: a learner process and two actor processes (debug builds of
//! the `learner` and `actor` binaries), with the faults the system must survive: an actor
//! SIGKILLed and restarted, the learner SIGKILLed and resumed from its checkpoint, and a
//! final SIGINT that must checkpoint and stop everything cleanly; and a resume from inside
//! episodes that is exact, over iceoryx2 and over zenoh on loopback.

use std::fs;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{command, learning_columns};

const CONFIG: &str = r#"
[env]
slots_per_episode = 32
[mahppo]
buffer_size = 256
minibatch_size = 64
reuse = 2
episodes = 100000
[run]
envs_per_actor = 2
fragment_steps = 16
checkpoint_every = 1
heartbeat_ms = 100
actor_timeout_s = 1.5
stall_timeout_s = 3.0
no_actor_timeout_s = 60.0
learner_threads = 1
"#;

struct Run {
    dir: PathBuf,
    service: String,
}

/// A child process killed when dropped, so a failing test leaves no learner or actor behind.
struct Proc(Child);

impl std::ops::Deref for Proc {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Proc {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Run {
    fn learner(&self, extra: &[&str]) -> Proc {
        let child = command("learner")
            .args([
                "--spawn-actors",
                "0",
                "--min-actors",
                "2",
                "--service",
                &self.service,
            ])
            .arg("--out")
            .arg(&self.dir)
            .args(extra)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        Proc(child)
    }

    fn actor(&self, id: u32) -> Proc {
        let log = fs::File::options()
            .create(true)
            .append(true)
            .open(self.dir.join(format!("actor-{id}.log")))
            .unwrap();
        let child = command("actor")
            .args(["--id", &id.to_string(), "--service", &self.service])
            .arg("--config")
            .arg(self.dir.join("config.toml"))
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        Proc(child)
    }

    /// Update numbers in metrics.csv.
    fn updates(&self) -> Vec<u64> {
        fs::read_to_string(self.dir.join("metrics.csv"))
            .unwrap_or_default()
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse().ok())
            .collect()
    }

    /// The `actors` column of the last metrics row.
    fn last_actors(&self) -> Option<usize> {
        let text = fs::read_to_string(self.dir.join("metrics.csv")).ok()?;
        let column = text
            .lines()
            .next()?
            .split(',')
            .position(|c| c == "actors")?;
        text.lines()
            .skip(1)
            .last()?
            .split(',')
            .nth(column)?
            .parse()
            .ok()
    }

    fn log(&self) -> String {
        fs::read_to_string(self.dir.join("learner.log")).unwrap_or_default()
    }
}

/// A fresh scratch directory for test `name` with CONFIG in it as input.toml, and the run
/// (its directory and iceoryx2 service) of this test process.
fn scratch(name: &str) -> (PathBuf, PathBuf, Run) {
    let dir = std::env::temp_dir().join(format!("swarmrl-mp-{name}-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let config = dir.join("input.toml");
    fs::write(&config, CONFIG).unwrap();
    let run = Run {
        dir: dir.join("run"),
        service: format!("swarmrl-test-{name}-{}", std::process::id()),
    };
    (dir, config, run)
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn signal(child: &Child, sig: &str) {
    let status = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
}

fn wait_exit(child: &mut Child, timeout: Duration) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            panic!("process {} did not exit within {timeout:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn actors_and_the_learner_survive_sigkill_and_the_run_resumes() {
    let (dir, config, run) = scratch("mp");
    let long = Duration::from_secs(60);

    let mut learner = run.learner(&["--config", config.to_str().unwrap()]);
    wait_for("config.toml", long, || {
        run.dir.join("config.toml").is_file()
    });
    let mut actors = [run.actor(0), run.actor(1)];
    wait_for("2 updates", long, || run.updates().len() >= 2);
    assert_eq!(run.last_actors(), Some(2));

    // SIGKILL actor 1: it is declared lost and the run goes on with actor 0.
    signal(&actors[1], "-KILL");
    let _ = actors[1].wait();
    wait_for("actor 1 lost", long, || {
        run.log()
            .lines()
            .any(|l| l.contains("actor lost") && l.contains("actor=1"))
    });
    let before = run.updates().len();
    wait_for("updates with one actor", long, || {
        run.updates().len() >= before + 2 && run.last_actors() == Some(1)
    });
    // Restarted with the same id, it rejoins and the rounds use both again.
    actors[1] = run.actor(1);
    wait_for("actor 1 rejoined", long, || {
        run.log().lines().any(|l| {
            l.contains("actor joined") && l.contains("actor=1") && l.contains("rejoined=true")
        })
    });
    wait_for("updates with two actors again", long, || {
        run.last_actors() == Some(2)
    });

    // SIGKILL the learner; resume it from its newest checkpoint. The actors keep waiting and
    // join the new learner epoch.
    signal(&learner, "-KILL");
    let _ = learner.wait();
    let checkpoints: Vec<u64> = fs::read_dir(run.dir.join("checkpoints"))
        .unwrap()
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_prefix("update-")?.parse().ok()
        })
        .collect();
    let resumed_from = *checkpoints.iter().max().expect("a checkpoint was written");
    assert!(resumed_from >= 4, "{checkpoints:?}");
    learner = run.learner(&["--resume", run.dir.to_str().unwrap()]);
    wait_for("updates after the resume", long, || {
        run.updates().last().is_some_and(|&u| u >= resumed_from + 2)
    });
    assert!(run.log().contains("resuming"));
    // metrics.csv reads as one run: updates 1, 2, 3, ... with no gap or repeat.
    let updates = run.updates();
    let n = updates.len() as u64;
    assert_eq!(updates, (1..=n).collect::<Vec<_>>());

    // SIGINT: checkpoint, shut the actors down, exit 0.
    signal(&learner, "-INT");
    let status = wait_exit(&mut learner, long);
    assert!(status.success(), "learner exited with {status}");
    for (id, a) in actors.iter_mut().enumerate() {
        let status = wait_exit(a, Duration::from_secs(20));
        assert!(status.success(), "actor {id} exited with {status}");
    }
    let last = *run.updates().last().unwrap();
    assert!(
        run.dir
            .join(format!("checkpoints/update-{last:06}/checkpoint.json"))
            .is_file(),
        "a checkpoint of the last update ({last}) on SIGINT"
    );
    let _ = fs::remove_dir_all(&dir);
}

/// Issue 15: an actor of another configuration, and a second process with a taken id, are
/// refused, told why and exit non-zero, while the run's rounds go on at their normal pace.
/// Before, the rogue actor became a member each round waited 15 s for, and the duplicate's
/// data was merged with the member's.
#[test]
fn a_rogue_config_and_a_duplicate_id_are_refused_and_rounds_go_on() {
    let (dir, config, run) = scratch("rogue");
    let long = Duration::from_secs(60);
    let mut learner = run.learner(&["--config", config.to_str().unwrap()]);
    wait_for("config.toml", long, || {
        run.dir.join("config.toml").is_file()
    });
    let mut members = [run.actor(0), run.actor(1)];
    wait_for("2 updates", long, || run.updates().len() >= 2);

    // A copy of the run's configuration with 12 GUs.
    let rogue_config = dir.join("rogue.toml");
    let text = fs::read_to_string(run.dir.join("config.toml")).unwrap();
    fs::write(
        &rogue_config,
        text.replace("num_users = 9", "num_users = 12"),
    )
    .unwrap();
    let rogue_log = dir.join("rogue.log");
    let mut rogue = Proc(
        command("actor")
            .args(["--id", "5", "--service", &run.service])
            .arg("--config")
            .arg(&rogue_config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(fs::File::create(&rogue_log).unwrap())
            .spawn()
            .unwrap(),
    );
    let status = wait_exit(&mut rogue, Duration::from_secs(20));
    assert!(!status.success(), "the rogue actor exits non-zero");
    let said = fs::read_to_string(&rogue_log).unwrap();
    assert!(
        said.contains("refused") && said.contains("configuration"),
        "{said}"
    );

    // A second process with the member's id.
    let dup_log = dir.join("duplicate.log");
    let mut duplicate = Proc(
        command("actor")
            .args(["--id", "0", "--service", &run.service])
            .arg("--config")
            .arg(run.dir.join("config.toml"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(fs::File::create(&dup_log).unwrap())
            .spawn()
            .unwrap(),
    );
    let status = wait_exit(&mut duplicate, Duration::from_secs(20));
    assert!(!status.success(), "the duplicate exits non-zero");
    let said = fs::read_to_string(&dup_log).unwrap();
    assert!(said.contains("taken by a live process"), "{said}");

    // Rounds went on with the two members, at their pace (a round is well under a second).
    let before = run.updates().len();
    let start = Instant::now();
    wait_for("3 more updates", Duration::from_secs(30), || {
        run.updates().len() >= before + 3
    });
    assert!(
        start.elapsed() < Duration::from_secs(15),
        "{:?}",
        start.elapsed()
    );
    assert_eq!(run.last_actors(), Some(2));
    let log = run.log();
    assert!(
        log.contains("refused an actor"),
        "the learner logs each refusal"
    );
    assert!(
        !log.lines()
            .any(|l| l.contains("actor joined") && l.contains("actor=5")),
        "the rogue never joined"
    );
    signal(&learner, "-INT");
    let _ = wait_exit(&mut learner, long);
    for m in &mut members {
        let _ = wait_exit(m, long);
    }
    let _ = fs::remove_dir_all(&dir);
}

/// The learner and both actors SIGSTOPped together for longer than the learner's timeouts (a
/// laptop's suspend, a VM's pause, Ctrl-Z then `fg`), then SIGCONT: no process dies of the
/// signal (issue 32: SIGCONT interrupted iceoryx2's wait, and actors and the learner exited on
/// `receive failed (wait): InterruptSignal`), training goes on, and SIGINT still ends the run
/// cleanly. Nobody's silence is counted while the observer itself was stopped: no actor is
/// declared lost, no actor finds the learner gone.
#[test]
fn a_paused_run_goes_on_after_sigcont() {
    let (dir, config, run) = scratch("pause");
    // Generous: this test shares 2 cores with the exact-resume tests' default configuration.
    let long = Duration::from_secs(150);
    // Every timeout shorter than the pause: the learner's actor_timeout_s (1.5 s),
    // stall_timeout_s (3 s) and no_actor_timeout_s, and the actors' no_learner_timeout_s.
    let mut learner = run.learner(&[
        "--config",
        config.to_str().unwrap(),
        "--set",
        "run.no_actor_timeout_s=3",
        "--set",
        "run.no_learner_timeout_s=3",
    ]);
    wait_for("config.toml", long, || {
        run.dir.join("config.toml").is_file()
    });
    let mut actors = [run.actor(0), run.actor(1)];
    wait_for("2 updates", long, || run.updates().len() >= 2);

    // Three pauses of 5 s: all three processes, continued learner first (it finds the
    // actors silent for 5 s) and then actors first (they find the learner silent); then the
    // learner alone, its actors running on.
    let pause = Duration::from_secs(5);
    let lag = Duration::from_millis(500);
    for (stopped, first, then) in [
        (
            vec![&*learner, &*actors[0], &*actors[1]],
            vec![&*learner],
            vec![&*actors[0], &*actors[1]],
        ),
        (
            vec![&*learner, &*actors[0], &*actors[1]],
            vec![&*actors[0], &*actors[1]],
            vec![&*learner],
        ),
        (vec![&*learner], vec![&*learner], vec![]),
    ] {
        for p in &stopped {
            signal(p, "-STOP");
        }
        std::thread::sleep(pause);
        for p in &first {
            signal(p, "-CONT");
        }
        std::thread::sleep(lag);
        for p in &then {
            signal(p, "-CONT");
        }
        let before = run.updates().len();
        wait_for("3 updates after the pause", long, || {
            run.updates().len() >= before + 3
        });
    }
    for (id, actor) in actors.iter_mut().enumerate() {
        let log = fs::read_to_string(run.dir.join(format!("actor-{id}.log"))).unwrap();
        assert!(
            actor.try_wait().unwrap().is_none(),
            "actor {id} exited after SIGCONT:\n{log}"
        );
        assert!(!log.contains("ERROR"), "actor {id} logged an error:\n{log}");
    }
    assert!(learner.try_wait().unwrap().is_none(), "{}", run.log());
    // Nobody's silence was counted while the observer itself was stopped.
    for sign in ["actor lost", "publishing again", "no actor alive"] {
        assert!(
            !run.log().contains(sign),
            "the learner counted its own pause ({sign}):\n{}",
            run.log()
        );
    }
    assert!(
        !run.log().contains("InterruptSignal"),
        "the learner saw the signal as an error:\n{}",
        run.log()
    );

    // One stop request sent twice at once, as `timeout -s INT` does (to the process, then to
    // its group): the learner checkpoints and exits 0, not "second interrupt, exit at once".
    signal(&learner, "-INT");
    signal(&learner, "-INT");
    let status = wait_exit(&mut learner, long);
    assert!(
        status.success(),
        "learner exited {status:?}:\n{}",
        run.log()
    );
    assert!(
        run.log().contains("interrupted; resume with --resume"),
        "{}",
        run.log()
    );
    for actor in &mut actors {
        let _ = wait_exit(actor, long);
    }
    let _ = fs::remove_dir_all(&dir);
}

/// Trains the CONFIG run for `episodes` with the learner and two actors, sending `storm`
/// (when given) to all three processes until the learner exits; returns metrics.csv's rows
/// and the number of signals sent.
fn train_through(name: &str, episodes: usize, storm: Option<&Storm>) -> (Vec<Vec<String>>, u64) {
    let (dir, config, run) = scratch(name);
    let long = Duration::from_secs(120);
    let episodes = format!("mahppo.episodes={episodes}");
    let mut learner = run.learner(&["--config", config.to_str().unwrap(), "--set", &episodes]);
    wait_for("config.toml", long, || {
        run.dir.join("config.toml").is_file()
    });
    let mut actors = [run.actor(0), run.actor(1)];
    let pids: Vec<i32> = [&*learner, &*actors[0], &*actors[1]]
        .iter()
        .map(|c| c.id() as i32)
        .collect();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let sender = storm.map(|storm| {
        let (storm, stop) = (storm.clone(), std::sync::Arc::clone(&stop));
        std::thread::spawn(move || storm.blow(&pids, &stop))
    });
    let status = wait_exit(&mut learner, long);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let sent = sender.map_or(0, |s| s.join().unwrap());
    assert!(
        status.success(),
        "{name}: learner exited {status:?}:\n{}",
        run.log()
    );
    for (id, actor) in actors.iter_mut().enumerate() {
        let status = wait_exit(actor, long);
        let log = fs::read_to_string(run.dir.join(format!("actor-{id}.log"))).unwrap();
        assert!(
            status.success(),
            "{name}: actor {id} exited {status:?}:\n{log}"
        );
        assert!(
            !log.contains("ERROR"),
            "{name}: actor {id} logged an error:\n{log}"
        );
    }
    let log = run.log();
    for sign in ["ERROR", "actor lost", "InterruptSignal"] {
        assert!(
            !log.contains(sign),
            "{name}: the learner logged {sign}:\n{log}"
        );
    }
    let rows = fs::read_to_string(run.dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    let _ = fs::remove_dir_all(&dir);
    (rows, sent)
}

/// Signals sent again and again to running processes.
#[derive(Clone)]
struct Storm {
    signals: Vec<i32>,
    every: Duration,
    /// Also stop and continue every process for this long on every 10th turn, so the storm
    /// holds real stops and continues, not only signals ignored by default. (Stops this short
    /// did not interrupt iceoryx2's wait here: this test passed with the transport's retry of
    /// an interrupted wait removed, for stops of 20 and 300 ms. The 5 s pauses of
    /// `a_paused_run_goes_on_after_sigcont` are what fail without it.)
    stop_for: Duration,
}

impl Storm {
    fn blow(&self, pids: &[i32], stop: &std::sync::atomic::AtomicBool) -> u64 {
        let mut sent = 0;
        let mut turn = 0u64;
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            for &pid in pids {
                for &sig in &self.signals {
                    // SAFETY: kill(2) on a child of this test; ESRCH once it exited is fine.
                    if unsafe { libc::kill(pid, sig) } == 0 {
                        sent += 1;
                    }
                }
            }
            turn += 1;
            if turn.is_multiple_of(10) && !self.stop_for.is_zero() {
                for &pid in pids {
                    // SAFETY: as above.
                    unsafe { libc::kill(pid, libc::SIGSTOP) };
                }
                std::thread::sleep(self.stop_for);
                for &pid in pids {
                    // SAFETY: as above.
                    if unsafe { libc::kill(pid, libc::SIGCONT) } == 0 {
                        sent += 1;
                    }
                }
            }
            std::thread::sleep(self.every);
        }
        sent
    }
}

/// Issue 32: signals that mean "nothing happened to you" (SIGCHLD, SIGWINCH, SIGCONT) sent to
/// the learner and both actors every 5 ms for a whole run, with a 20 ms stop of all three every
/// 50 ms, change nothing: every process exits 0 without an error, nobody is declared lost,
/// and metrics.csv's learning columns are, bit for bit, those of the same run without them.
#[test]
fn a_signal_storm_changes_nothing() {
    let episodes = 48; // 6 updates of 8 episodes
    let (calm, _) = train_through("calm", episodes, None);
    let storm = Storm {
        signals: vec![libc::SIGCHLD, libc::SIGWINCH, libc::SIGCONT],
        every: Duration::from_millis(5),
        stop_for: Duration::from_millis(20),
    };
    let (stormy, sent) = train_through("storm", episodes, Some(&storm));
    assert!(
        sent >= 300,
        "only {sent} signals were sent: the run was too short to test"
    );
    assert_eq!(calm.len(), 7, "a header and 6 updates: {calm:?}");
    assert_eq!(calm[0], stormy[0]);
    let timing = ["samples_per_s", "gather_s", "update_s", "wall_s", "train_s"];
    let mut compared = 0;
    for (i, name) in calm[0].iter().enumerate() {
        if timing.contains(&name.as_str()) || name.starts_with("eval_") {
            continue;
        }
        compared += 1;
        for (a, b) in calm.iter().zip(&stormy).skip(1) {
            assert_eq!(a[i], b[i], "{name}, update {}", a[0]);
        }
    }
    assert!(compared >= 20, "{compared} columns compared");
    assert_eq!(calm.len(), stormy.len());
}

/// How the exact-resume runs reach their actors.
#[derive(Clone, Copy, Debug)]
enum Link {
    /// `learner --spawn-actors 2`: two actors over iceoryx2.
    Iceoryx2,
    /// `learner --listen tcp/127.0.0.1:PORT` and two `actor --connect` processes.
    Zenoh,
}

/// Trains the default configuration (Table 1, 2 actors × 4 envs) in `run` to `episodes`, or
/// resumes it (`resume`, with the configuration of its checkpoint), to the end; returns the
/// learner's log. Its reuse is 2 instead of 20: every update still makes more than one pass
/// over its buffer (so each epoch's shuffle draws from the saved rng), at a tenth of the
/// debug build's update time (these runs were 2 of the tests' slowest minutes).
fn train_default(link: Link, run: &std::path::Path, episodes: usize, resume: bool) -> String {
    let long = Duration::from_secs(300);
    let service = format!(
        "swarmrl-exact-{link:?}-{}-{}",
        run.file_name().unwrap().to_string_lossy(),
        std::process::id()
    );
    let mut args: Vec<String> = vec!["--episodes".into(), episodes.to_string()];
    if resume {
        args.extend(["--resume".into(), run.display().to_string()]);
    } else {
        args.extend([
            "--out".into(),
            run.display().to_string(),
            "--seed".into(),
            "3".into(),
            "--set".into(),
            "mahppo.reuse=2".into(),
        ]);
    }
    args.extend([
        "--service".into(),
        service.clone(),
        "--threads".into(),
        "1".into(),
    ]);
    let mut actors = Vec::new();
    let mut learner = match link {
        Link::Iceoryx2 => {
            args.extend(["--spawn-actors".into(), "2".into()]);
            Proc(
                command("learner")
                    .args(&args)
                    .env("RUST_LOG", "info")
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            )
        }
        Link::Zenoh => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            let endpoint = format!("tcp/127.0.0.1:{port}");
            args.extend([
                "--spawn-actors".into(),
                "0".into(),
                "--min-actors".into(),
                "2".into(),
                "--listen".into(),
                endpoint.clone(),
            ]);
            let err = fs::File::create(run.with_extension("err")).unwrap();
            let learner = Proc(
                command("learner")
                    .args(&args)
                    .env("RUST_LOG", "info")
                    .stdin(Stdio::null())
                    .stdout(Stdio::null())
                    .stderr(err)
                    .spawn()
                    .unwrap(),
            );
            wait_for("the token", Duration::from_secs(60), || {
                let err = fs::read_to_string(run.with_extension("err")).unwrap_or_default();
                assert!(!err.contains("error"), "the learner failed: {err}");
                run.join("token").is_file() && run.join("config.toml").is_file()
            });
            for id in 0..2u32 {
                let log = fs::File::options()
                    .create(true)
                    .append(true)
                    .open(run.join(format!("remote-{id}.log")))
                    .unwrap();
                actors.push(Proc(
                    command("actor")
                        .args([
                            "--id",
                            &id.to_string(),
                            "--service",
                            &service,
                            "--connect",
                            &endpoint,
                        ])
                        .arg("--token")
                        .arg(run.join("token"))
                        .arg("--config")
                        .arg(run.join("config.toml"))
                        .env("RUST_LOG", "info")
                        .stdin(Stdio::null())
                        .stdout(Stdio::null())
                        .stderr(log)
                        .spawn()
                        .unwrap(),
                ));
            }
            learner
        }
    };
    let status = wait_exit(&mut learner, long);
    let log = fs::read_to_string(run.join("learner.log")).unwrap_or_default();
    assert!(
        status.success(),
        "{link:?}: learner exited {status:?}:\n{log}"
    );
    for actor in &mut actors {
        let _ = wait_exit(actor, long);
    }
    log
}

/// Issue 32, part 2: the default configuration (reuse 2) trained straight for 200 episodes (6 updates),
/// and trained for 100 (4 updates: 1024 slots per env, inside the 18th episode) then resumed
/// to 200, agree bit for bit in every metrics.csv column but the wall-clock ones, and in
/// episodes.csv; over iceoryx2 and over zenoh. The same checkpoint without its actors' shards
/// (as a learner before exact resume wrote it) resumes too, says it is not exact, and
/// update 5 is another.
fn resume_is_exact(link: Link) {
    let (dir, _, _) = scratch(&format!("exact-{link:?}").to_lowercase());
    let straight = dir.join("straight");
    let split = dir.join("split");
    let old = dir.join("old");
    train_default(link, &straight, 200, false);
    train_default(link, &split, 100, false);
    let a = learning_columns(&straight);
    assert_eq!(a.len(), 7, "a header and 6 updates");
    assert_eq!(learning_columns(&split).len(), 5, "a header and 4 updates");
    assert!(split
        .join("checkpoints/update-000004/actor_shards.bin")
        .is_file());
    let status = Command::new("cp")
        .arg("-a")
        .arg(&split)
        .arg(&old)
        .status()
        .unwrap();
    assert!(status.success());
    let log = train_default(link, &split, 200, true);
    assert!(log.contains("resuming exactly"), "{link:?}:\n{log}");
    let b = learning_columns(&split);
    assert_eq!(a[0], b[0]);
    assert!(a[0].len() >= 20, "{:?}", a[0]);
    for (x, y) in a.iter().zip(&b).skip(1) {
        assert_eq!(
            x, y,
            "{link:?}: update {} differs (columns {:?})",
            x[0], a[0]
        );
    }
    assert_eq!(a.len(), b.len());
    assert_eq!(
        fs::read_to_string(straight.join("episodes.csv")).unwrap(),
        fs::read_to_string(split.join("episodes.csv")).unwrap()
    );

    // Without the shards: resumed from fresh episodes, inexactly, and it says so.
    let ckpt = old.join("checkpoints/update-000004");
    fs::remove_file(ckpt.join("actor_shards.bin")).unwrap();
    let manifest = ckpt.join("checkpoint.json");
    let mut value: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&manifest).unwrap()).unwrap();
    value["extra"]
        .as_object_mut()
        .unwrap()
        .remove("actor_shards")
        .unwrap();
    fs::write(&manifest, serde_json::to_string(&value).unwrap()).unwrap();
    let log = train_default(link, &old, 200, true);
    assert!(
        log.contains("this continuation is not exact"),
        "{link:?}:\n{log}"
    );
    let c = learning_columns(&old);
    assert_eq!(a[..5], c[..5], "updates 1–4 are the checkpoint's");
    assert_ne!(a[5], c[5], "update 5 from fresh episodes is another");
    let _ = fs::remove_dir_all(&dir);
}

#[test]
fn a_resume_from_inside_episodes_is_exact_over_iceoryx2() {
    resume_is_exact(Link::Iceoryx2);
}

#[test]
fn a_resume_from_inside_episodes_is_exact_over_zenoh() {
    resume_is_exact(Link::Zenoh);
}
