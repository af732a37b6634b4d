//! Real processes over iceoryx2: a learner (this test) and `transport_peer` actor processes
//! (the example of that name, which `cargo test` builds next to the test binaries).
//! One actor is killed with SIGKILL mid-stream; the learner carries on with the other, sees
//! the dead one go silent, and the restarted actor rejoins. Then the learner itself restarts
//! with a new epoch and the actors follow it; an actor of another config is rejected.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use learner::inbox::{Accepted, Inbox};
use learner::membership::{Membership, MembershipEvent};
use protocol::transport::ipc::{IpcLearner, IpcSettings};
use protocol::transport::LearnerPort;
use protocol::{Control, WeightsInfo};

const CONFIG_HASH: u64 = 77;

/// The `transport_peer` example binary.
fn peer_binary() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(std::path::Path::parent).unwrap();
    let bin = profile_dir.join("examples").join("transport_peer");
    assert!(
        bin.exists(),
        "{} not built (cargo test builds examples)",
        bin.display()
    );
    bin
}

struct Peer {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Peer {
    fn spawn(prefix: &str, id: u32, config_hash: u64) -> Self {
        let mut child = Command::new(peer_binary())
            .args([
                "--prefix",
                prefix,
                "--id",
                &id.to_string(),
                "--config-hash",
                &config_hash.to_string(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn transport-peer");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { child, lines }
    }

    fn saw(&self, what: &str) -> bool {
        self.lines.try_iter().any(|l| l.starts_with(what))
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The learner side: port, inbox and what it has seen.
struct Learner {
    port: IpcLearner,
    inbox: Inbox,
    epoch: u64,
    fragments: BTreeMap<u32, u64>,
    events: Vec<MembershipEvent>,
    last_tick: Instant,
}

impl Learner {
    fn start(settings: &IpcSettings, epoch: u64) -> Self {
        let mut port = IpcLearner::new(settings).unwrap();
        let info = WeightsInfo {
            learner_epoch: epoch,
            policy_version: 0,
            layout_hash: 1,
            config_hash: CONFIG_HASH,
            steps_per_env: 0,
        };
        port.publish_weights(info, &[0.5; 4096], &[]).unwrap();
        Self {
            port,
            inbox: Inbox::new(
                CONFIG_HASH,
                epoch,
                Membership::new(Duration::from_millis(1500), CONFIG_HASH),
            ),
            epoch,
            fragments: BTreeMap::new(),
            events: Vec::new(),
            last_tick: Instant::now(),
        }
    }

    /// Receives for `duration` (or until `done` holds), keeping the periodic tick.
    fn pump(&mut self, duration: Duration, mut done: impl FnMut(&Self) -> bool) -> bool {
        let deadline = Instant::now() + duration;
        while Instant::now() < deadline {
            if done(self) {
                return true;
            }
            if self.last_tick.elapsed() >= Duration::from_millis(200) {
                self.last_tick = Instant::now();
                self.port.maintain().unwrap();
                let lost = self.inbox.check_timeouts(Instant::now());
                self.events.extend(lost);
            }
            if let Some(received) = self.port.recv(Duration::from_millis(50)).unwrap() {
                let mut events = Vec::new();
                if let Some(Accepted::Fragment(view)) =
                    self.inbox.accept(&received, Instant::now(), &mut events)
                {
                    assert_eq!(view.info.learner_epoch, self.epoch);
                    *self.fragments.entry(view.info.actor_id).or_default() += 1;
                }
                self.events.extend(events);
            }
        }
        done(self)
    }

    fn count(&self, actor: u32) -> u64 {
        self.fragments.get(&actor).copied().unwrap_or(0)
    }
}

#[test]
fn killed_actor_is_survived_restarted_actor_rejoins_and_actors_follow_a_restarted_learner() {
    let prefix = format!("swarmrl-test/multiprocess-{}", std::process::id());
    let settings = IpcSettings::new(&prefix);
    let mut learner = Learner::start(&settings, 1001);
    let a0 = Peer::spawn(&prefix, 0, CONFIG_HASH);
    let mut a1 = Peer::spawn(&prefix, 1, CONFIG_HASH);
    assert!(
        learner.pump(Duration::from_secs(20), |l| l.count(0) >= 10
            && l.count(1) >= 10),
        "both actors stream: {:?}",
        learner.fragments
    );
    assert!(learner.events.contains(&MembershipEvent::Joined {
        actor_id: 0,
        rejoined: false
    }));

    // SIGKILL actor 1 mid-stream.
    a1.child.kill().unwrap();
    a1.child.wait().unwrap();
    let before = learner.count(0);
    assert!(
        learner
            .pump(Duration::from_secs(10), |l| l.events.iter().any(
                |e| matches!(e, MembershipEvent::Lost { actor_id: 1, .. })
            )),
        "the silent actor is declared lost: {:?}",
        learner.events
    );
    assert!(learner.count(0) > before + 10, "the other actor carries on");
    assert_eq!(
        learner.inbox.counts().rejected.total(),
        0,
        "no corrupt message after the kill"
    );
    assert_eq!(
        learner.inbox.membership().alive().collect::<Vec<_>>(),
        vec![0]
    );

    // Restart actor 1: it rejoins and streams again.
    let a1 = Peer::spawn(&prefix, 1, CONFIG_HASH);
    let before = learner.count(1);
    assert!(
        learner.pump(Duration::from_secs(20), |l| l.count(1) >= before + 10),
        "restarted actor streams again"
    );
    assert!(
        learner.events.contains(&MembershipEvent::Joined {
            actor_id: 1,
            rejoined: true
        }),
        "{:?}",
        learner.events
    );

    // An actor built for another config is refused (the learner's port tells it; here the
    // refusal is the membership event) and never becomes a member.
    let stranger = Peer::spawn(&prefix, 9, CONFIG_HASH + 1);
    assert!(
        learner.pump(Duration::from_secs(20), |l| l.events.iter().any(
            |e| matches!(
                e,
                MembershipEvent::Refused {
                    actor_id: 9,
                    why: learner::membership::Refusal::OtherConfig { .. },
                    ..
                }
            )
        )),
        "a config mismatch is refused"
    );
    assert_eq!(learner.count(9), 0);
    assert!(learner.inbox.membership().get(9).is_none());
    drop(stranger);

    // The learner restarts with a new epoch; the actors keep running, follow it, and only
    // fragments of the new epoch are accepted.
    drop(learner);
    let mut learner = Learner::start(&settings, 2002);
    assert!(
        learner.pump(Duration::from_secs(20), |l| l.count(0) >= 5
            && l.count(1) >= 5),
        "actors follow the new learner: {:?}",
        learner.fragments
    );
    assert!(a0.saw("weights epoch=2002"));

    // Shutdown reaches both actors, which exit cleanly.
    let shutdown = Control::Shutdown {
        learner_epoch: 2002,
        reason: "test over".into(),
    };
    assert!(learner.port.broadcast(&shutdown).unwrap().delivered());
    for mut peer in [a0, a1] {
        let deadline = Instant::now() + Duration::from_secs(10);
        let status = loop {
            if let Some(status) = peer.child.try_wait().unwrap() {
                break status;
            }
            assert!(Instant::now() < deadline, "actor did not exit on shutdown");
            learner.pump(Duration::from_millis(100), |_| false);
        };
        assert!(status.success(), "{status}");
    }
    assert!(learner
        .events
        .iter()
        .any(|e| matches!(e, MembershipEvent::Left { .. })));
}
