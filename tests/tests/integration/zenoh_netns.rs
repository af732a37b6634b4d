//! Remote actors over zenoh, across two network namespaces joined by a veth pair (issue 13): the
//! learner in one namespace with a local iceoryx2 actor, two actors in the other over zenoh. Every
//! round mixes both kinds; a remote actor SIGKILLed is declared lost and rejoins after a restart; a
//! peer with the wrong token is refused, told why, and logged by the learner once with its address;
//! the link taken down for a few seconds and restored leaves no update short of its buffer and the
//! run goes on; the learner SIGKILLed and resumed is followed by the remote actors into its new
//! epoch.
//!
//! Needs root (`ip netns`); skipped with a message otherwise, a failure under `CI=true`. The namespaces, addresses
//! (10.213.x.0/24 on that pair only) and processes are removed even when the test fails.

use std::fs;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CONFIG: &str = r#"
[env]
slots_per_episode = 32
[mahppo]
buffer_size = 384
minibatch_size = 128
reuse = 1
episodes = 100000
[run]
envs_per_actor = 2
fragment_steps = 16
checkpoint_every = 1
heartbeat_ms = 100
actor_timeout_s = 2.0
stall_timeout_s = 30.0
no_actor_timeout_s = 120.0
no_learner_timeout_s = 30.0
learner_threads = 1
"#;

/// Two namespaces and the veth pair between them; deleted on drop.
struct Net {
    learner_ns: String,
    actor_ns: String,
    actor_if: String,
    learner_ip: String,
    actor_ip: String,
}

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("the `ip` tool");
    assert!(
        out.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Net {
    /// The pair of one test, `tag` telling the tests of this binary apart (they run at once).
    fn new(tag: &str) -> Self {
        let id = std::process::id() % 100_000;
        // Interface names are at most 15 bytes.
        let net = Self {
            learner_ns: format!("swrl-l{tag}-{id}"),
            actor_ns: format!("swrl-a{tag}-{id}"),
            actor_if: format!("swa{tag}{id}"),
            learner_ip: format!("10.213.{}.1", id % 250),
            actor_ip: format!("10.213.{}.2", id % 250),
        };
        let learner_if = format!("swl{tag}{id}");
        let actor_ip = format!("{}/24", net.actor_ip);
        ip(&["netns", "add", &net.learner_ns]);
        ip(&["netns", "add", &net.actor_ns]);
        ip(&[
            "link",
            "add",
            &learner_if,
            "netns",
            &net.learner_ns,
            "type",
            "veth",
            "peer",
            "name",
            &net.actor_if,
            "netns",
            &net.actor_ns,
        ]);
        let in_ns = |ns: &str, args: &[&str]| {
            let mut full = vec!["-n", ns];
            full.extend_from_slice(args);
            ip(&full);
        };
        let learner_cidr = format!("{}/24", net.learner_ip);
        in_ns(
            &net.learner_ns,
            &["addr", "add", &learner_cidr, "dev", &learner_if],
        );
        in_ns(
            &net.actor_ns,
            &["addr", "add", &actor_ip, "dev", &net.actor_if],
        );
        for (ns, dev) in [
            (&net.learner_ns, &learner_if),
            (&net.actor_ns, &net.actor_if),
        ] {
            in_ns(ns, &["link", "set", dev, "up"]);
            in_ns(ns, &["link", "set", "lo", "up"]);
        }
        net
    }

    /// The workspace's command `name` (see [`crate::common::command`]) in namespace `ns`.
    fn exec(&self, ns: &str, name: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns])
            .arg(crate::common::multi_call())
            .arg(name);
        c
    }

    fn link(&self, up: bool) {
        ip(&[
            "-n",
            &self.actor_ns,
            "link",
            "set",
            &self.actor_if,
            if up { "up" } else { "down" },
        ]);
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth pair in it.
        for ns in [&self.learner_ns, &self.actor_ns] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// A child killed when dropped.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// On a failing test (dropped while panicking), prints the tail of every log of the run, so
/// that CI's output says what the processes saw.
struct LogsOnFailure(std::path::PathBuf);

impl Drop for LogsOnFailure {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            return;
        }
        let mut logs: Vec<_> = [
            self.0.join("run/learner.log"),
            self.0.join("run/actor-0.log"),
        ]
        .into_iter()
        .chain(
            fs::read_dir(&self.0)
                .into_iter()
                .flatten()
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "log")),
        )
        .collect();
        logs.sort();
        for path in logs {
            let text = fs::read_to_string(&path).unwrap_or_default();
            let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
            eprintln!("---- the last lines of {} ----", path.display());
            for line in &lines[lines.len().saturating_sub(30)..] {
                eprintln!("{}", line.chars().take(300).collect::<String>());
            }
        }
    }
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(
            start.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn metrics(dir: &Path) -> Vec<Vec<String>> {
    fs::read_to_string(dir.join("metrics.csv"))
        .unwrap_or_default()
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn column(rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let Some(i) = rows.first().and_then(|h| h.iter().position(|c| c == name)) else {
        return Vec::new();
    };
    rows[1..]
        .iter()
        .filter_map(|r| r.get(i)?.parse().ok())
        .collect()
}

/// Whether namespaces can be made here (root and iproute2); says why not otherwise, and under
/// `CI=true` fails instead (see [`crate::common::cannot_run`]).
fn can_make_namespaces() -> bool {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        crate::common::cannot_run("network namespaces need root");
        return false;
    }
    if Command::new("ip").arg("-V").output().is_err() {
        crate::common::cannot_run("no `ip` tool (iproute2: apt-get install iproute2)");
        return false;
    }
    true
}

#[test]
fn remote_actors_over_zenoh_across_namespaces() {
    if !can_make_namespaces() {
        return;
    }
    let net = Net::new("");
    let dir = std::env::temp_dir().join(format!("swarmrl-netns-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let _logs = LogsOnFailure(dir.clone());
    let input = dir.join("input.toml");
    fs::write(&input, CONFIG).unwrap();
    let run = dir.join("run");
    let service = format!("swarmrl-netns-{}", std::process::id());
    let endpoint = format!("tcp/{}:7447", net.learner_ip);
    // Generous: on a loaded 2-core machine a reconnect after the outage has taken over 90 s.
    let long = Duration::from_secs(180);

    // The learner (fresh with --config, or resumed), its stderr appended to learner.err.
    let start_learner = |how: &[&std::ffi::OsStr]| {
        let log = fs::File::options()
            .create(true)
            .append(true)
            .open(dir.join("learner.err"))
            .unwrap();
        Proc(
            net.exec(&net.learner_ns, "learner")
                .args([
                    "--spawn-actors",
                    "1",
                    "--min-actors",
                    "3",
                    "--service",
                    &service,
                ])
                .args(["--listen", &endpoint])
                .args(how)
                .env("RUST_LOG", "info")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap(),
        )
    };
    let mut learner = start_learner(&[
        "--config".as_ref(),
        input.as_os_str(),
        "--out".as_ref(),
        run.as_os_str(),
    ]);
    let token = run.join("token");
    wait_for("the token and config.toml", long, || {
        token.is_file() && run.join("config.toml").is_file()
    });
    let remote = |id: u32, token: &Path| {
        let log = fs::File::options()
            .create(true)
            .append(true)
            .open(dir.join(format!("remote-{id}.log")))
            .unwrap();
        Proc(
            net.exec(&net.actor_ns, "actor")
                .args(["--id", &id.to_string(), "--service", &service])
                .args(["--connect", &endpoint])
                .arg("--token")
                .arg(token)
                .arg("--config")
                .arg(run.join("config.toml"))
                .env("RUST_LOG", "info")
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(log)
                .spawn()
                .unwrap(),
        )
    };
    let mut remotes = vec![remote(10, &token), remote(11, &token)];

    // At least 3 updates, every one of them with all three actors (1 local + 2 remote).
    wait_for("3 updates", long, || metrics(&run).len() > 3);
    let actors = column(&metrics(&run), "actors");
    assert!(
        actors.iter().all(|&a| a == 3.0),
        "actors per update: {actors:?}"
    );
    let log = || fs::read_to_string(run.join("learner.log")).unwrap_or_default();
    assert!(
        log().contains("zenoh: listening for remote actors"),
        "{}",
        log()
    );

    // A peer with the wrong token cannot open a session. It is told why and exits at once
    // (long before its no-learner timeout); the learner logs it once, with its address.
    let wrong = dir.join("wrong-token");
    fs::write(&wrong, "not-the-token\n").unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        fs::set_permissions(&wrong, fs::Permissions::from_mode(0o600)).unwrap();
    }
    let mut intruder = remote(20, &wrong);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = intruder.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < long,
            "the wrong-token actor never gave up"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(!status.success());
    let refused_after = start.elapsed();
    let intruder_log = fs::read_to_string(dir.join("remote-20.log")).unwrap();
    assert!(
        intruder_log.contains("ended the handshake")
            && intruder_log.contains("--token must name a copy"),
        "{intruder_log}"
    );
    assert!(
        refused_after < Duration::from_secs(20),
        "the refused actor took {refused_after:?} to stop (its no-learner timeout is 30 s)"
    );
    let actor_host = net.actor_ip.split('/').next().unwrap().to_string();
    let refusal =
        format!("zenoh: refused a peer at {actor_host}: it does not hold this run's token");
    wait_for("the learner to log the refused peer", long, || {
        log().contains(&refusal)
    });
    // Once, though zenoh retried the handshake: a second attempt from that host is not logged.
    let mut again = remote(21, &wrong);
    wait_for("the second intruder to stop", long, || {
        again.0.try_wait().unwrap().is_some()
    });
    // The learner logs refusals from its port loop (`maintain`), between receives; an update
    // finished after the second intruder was refused means the loop has gone round since, so a
    // second log line would be there by now.
    let rows = metrics(&run).len();
    wait_for("an update after the second refusal", long, || {
        metrics(&run).len() > rows
    });
    assert_eq!(log().matches(&refusal).count(), 1, "{}", log());
    assert!(
        !log().contains("actor=20"),
        "the intruder got in:\n{}",
        log()
    );

    // SIGKILL a remote actor: declared lost, the rounds go on; restarted, it rejoins.
    let before = metrics(&run).len();
    remotes[1].0.kill().unwrap();
    let _ = remotes[1].0.wait();
    wait_for("actor 11 declared lost", long, || log().contains("lost"));
    wait_for("an update without it", long, || {
        column(&metrics(&run), "actors").last() == Some(&2.0)
    });
    remotes[1] = remote(11, &token);
    wait_for("an update with it again", long, || {
        let rows = metrics(&run);
        rows.len() > before + 2 && column(&rows, "actors").last() == Some(&3.0)
    });

    // The link down for 10 s (the issue's outage; zenoh's link lease is 10 s too), then up:
    // the run goes on, and no update is short of transitions: each one's rows (env slots
    // received) are its buffer of 384 plus fewer than one fragment's (16 steps × 2 envs). The
    // round completes on the fragment that reaches 384; rows past it come from the order
    // re-issued after a stall, ⌈missing / envs⌉ steps per env (256 missing over 6 envs: 43).
    let before = metrics(&run).len();
    net.link(false);
    std::thread::sleep(Duration::from_secs(10));
    net.link(true);
    wait_for("updates after the link came back", long, || {
        let rows = metrics(&run);
        rows.len() > before + 2 && column(&rows, "actors").last() == Some(&3.0)
    });
    let rows = metrics(&run);
    let steps = column(&rows, "env_steps");
    let fragment_rows = 16.0 * 2.0;
    assert!(
        steps
            .windows(2)
            .all(|w| (384.0..384.0 + fragment_rows).contains(&(w[1] - w[0]))),
        "every update took one full buffer of accepted transitions, overshooting it by less \
         than one fragment: {steps:?}"
    );

    // SIGKILL the learner and resume it from its newest checkpoint: the remote actors keep
    // waiting (their no-learner timeout is 30 s), reconnect and join the new epoch; its new
    // local actor replaces the one that died with the old learner.
    learner.0.kill().unwrap();
    let _ = learner.0.wait();
    let updates_before = column(&metrics(&run), "update")
        .last()
        .copied()
        .unwrap_or(0.0);
    learner = start_learner(&["--resume".as_ref(), run.as_os_str()]);
    wait_for(
        "two updates of the resumed learner with all three actors",
        long,
        || {
            let rows = metrics(&run);
            let updates = column(&rows, "update");
            updates.last().is_some_and(|&u| u >= updates_before + 2.0)
                && column(&rows, "actors").last() == Some(&3.0)
        },
    );
    for r in &mut remotes {
        assert!(
            r.0.try_wait().unwrap().is_none(),
            "a remote actor exited instead of following the resumed learner"
        );
    }

    // SIGINT: checkpoint, the actors (local and remote) are shut down, exit 0.
    let status = Command::new("kill")
        .args(["-INT", &learner.0.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let start = Instant::now();
    let status = loop {
        if let Some(s) = learner.0.try_wait().unwrap() {
            break s;
        }
        assert!(start.elapsed() < long, "the learner did not stop");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(status.success(), "{}", log());
    for r in &mut remotes {
        wait_for("the remote actors to stop", long, || {
            r.0.try_wait().unwrap().is_some()
        });
    }
    // SWARMRL_TEST_KEEP=1 keeps the logs for a look.
    if std::env::var_os("SWARMRL_TEST_KEEP").is_none() {
        let _ = fs::remove_dir_all(&dir);
    }
}

/// Waits for a child to exit and returns whether it succeeded.
fn exit_of(p: &mut Proc, what: &str, timeout: Duration) -> bool {
    let start = Instant::now();
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return s.success();
        }
        assert!(start.elapsed() < timeout, "{what} did not exit");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Issue 32 part 4: a run whose remote actors are over TLS completes; an actor speaking clear
/// TCP to it cannot join; an actor pinned to another certificate is refused and told why.
#[test]
fn a_tls_run_completes_and_refuses_clear_tcp_and_a_foreign_certificate() {
    if !can_make_namespaces() {
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let net = Net::new("t");
    let dir = std::env::temp_dir().join(format!("swarmrl-netns-tls-{}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    let _logs = LogsOnFailure(dir.clone());
    let input = dir.join("input.toml");
    // Three updates of one remote actor; a clear-TCP actor gives up after 10 s.
    let config = CONFIG
        .replace("episodes = 100000", "episodes = 36")
        .replace("no_learner_timeout_s = 30.0", "no_learner_timeout_s = 10.0");
    fs::write(&input, config).unwrap();
    let run = dir.join("run");
    let service = format!("swarmrl-netns-tls-{}", std::process::id());
    let tls_endpoint = format!("tls/{}:7447", net.learner_ip);
    let long = Duration::from_secs(180);
    let log = fs::File::create(dir.join("learner.err")).unwrap();
    let mut learner = Proc(
        net.exec(&net.learner_ns, "learner")
            .args(["--spawn-actors", "0", "--min-actors", "1"])
            .args(["--service", &service, "--listen", &tls_endpoint, "--tls"])
            .arg("--config")
            .arg(&input)
            .arg("--out")
            .arg(&run)
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap(),
    );
    let (token, cert) = (run.join("token"), run.join("learner-cert.pem"));
    wait_for("the token, certificate and config.toml", long, || {
        token.is_file() && cert.is_file() && run.join("config.toml").is_file()
    });
    for file in [&cert, &run.join("learner-key.pem")] {
        let mode = fs::metadata(file).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "{}", file.display());
    }
    let learner_log = || fs::read_to_string(run.join("learner.log")).unwrap_or_default();
    wait_for("the certificate's names in the log", long, || {
        learner_log().contains("TLS: created the learner's certificate")
    });
    assert!(learner_log().contains(&net.learner_ip), "{}", learner_log());
    let actor = |id: u32, endpoint: &str, pinned: Option<&Path>| {
        let log = fs::File::create(dir.join(format!("remote-{id}.log"))).unwrap();
        let mut c = net.exec(&net.actor_ns, "actor");
        c.args(["--id", &id.to_string(), "--service", &service])
            .args(["--connect", endpoint])
            .arg("--token")
            .arg(&token)
            .arg("--config")
            .arg(run.join("config.toml"))
            .env("RUST_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log);
        if let Some(pinned) = pinned {
            c.arg("--tls").arg(pinned);
        }
        Proc(c.spawn().unwrap())
    };

    // Pinned to another learner's certificate: refused at the TLS handshake, told why, and
    // stopped long before its no-learner timeout.
    let (foreign, foreign_key) = (dir.join("foreign.pem"), dir.join("foreign.key"));
    protocol::transport::zenoh::tls::read_or_create_learner_certificate(
        &foreign,
        &foreign_key,
        std::slice::from_ref(&net.learner_ip),
    )
    .unwrap();
    let start = Instant::now();
    let mut pinned_wrong = actor(20, &tls_endpoint, Some(&foreign));
    assert!(!exit_of(
        &mut pinned_wrong,
        "the foreign-pinned actor",
        long
    ));
    assert!(
        start.elapsed() < Duration::from_secs(9),
        "the foreign-pinned actor took {:?} (its no-learner timeout is 10 s)",
        start.elapsed()
    );
    let text = fs::read_to_string(dir.join("remote-20.log")).unwrap();
    assert!(
        text.contains("the learner's TLS certificate was refused") && text.contains("foreign.pem"),
        "{text}"
    );

    // Clear TCP to the TLS port: no session; it gives up at its no-learner timeout.
    let clear_endpoint = tls_endpoint.replacen("tls/", "tcp/", 1);
    let mut clear = actor(21, &clear_endpoint, None);
    // The pinned actor: the run completes (36 episodes, 3 updates) with it alone.
    let mut good = actor(10, &tls_endpoint, Some(&cert));
    assert!(
        exit_of(&mut learner, "the TLS learner", long),
        "{}",
        learner_log()
    );
    assert!(exit_of(&mut good, "the pinned actor", long));
    let updates = column(&metrics(&run), "update");
    assert_eq!(updates, vec![1.0, 2.0, 3.0]);
    assert!(!exit_of(&mut clear, "the clear-TCP actor", long));
    let text = fs::read_to_string(dir.join("remote-21.log")).unwrap();
    assert!(
        text.contains("no learner") && text.contains("serves TLS only"),
        "{text}"
    );
    let learner_text = learner_log();
    assert!(
        !learner_text.contains("actor=21") && !learner_text.contains("actor=20"),
        "a refused actor got in:\n{learner_text}"
    );
    assert!(
        learner_text.contains("a TLS handshake with a peer failed"),
        "{learner_text}"
    );
    if std::env::var_os("SWARMRL_TEST_KEEP").is_none() {
        let _ = fs::remove_dir_all(&dir);
    }
}
