//! An actor told "handshake ended" by a learner over zenoh: a wrong token stops an actor that
//! never had a session, but not one that had (zenoh ends a reconnection handshake the same
//! way while the learner is still closing the old session; CI once lost both remote actors
//! of the netns test to that race after a link outage).
//!
//! One test in its own binary: the handshake layer's state is per process.

use std::time::{Duration, Instant};

use protocol::control::Control;
use protocol::message::Outgoing;
use protocol::transport::zenoh::{handshakes, ZenohActor, ZenohLearner, ZenohSettings};
use protocol::transport::{ActorPort, LearnerPort};
use tracing_subscriber::layer::SubscriberExt;

mod common;

fn settings(endpoint: &str, token: &str) -> ZenohSettings {
    ZenohSettings {
        listen: vec![endpoint.to_string()],
        connect: vec![endpoint.to_string()],
        ..ZenohSettings::new(
            format!("swarmrl-test/refusal-{}", std::process::id()),
            token,
        )
    }
}

fn heartbeat(actor_id: u32) -> Control {
    Control::Heartbeat {
        actor_id,
        nonce: 7,
        config_hash: 1,
        process_id: std::process::id(),
        num_envs: 1,
        learner_epoch: 0,
        policy_version: 0,
        fragments_sent: 0,
    }
}

/// Sends heartbeats until one is delivered (the sessions are connected).
fn connect(actor: &mut ZenohActor, id: u32) {
    let start = Instant::now();
    while !actor
        .send(&Outgoing::control(&heartbeat(id)))
        .unwrap()
        .delivered()
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "actor {id} never connected"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_refused_handshake_stops_only_an_actor_that_never_had_a_session() {
    tracing::subscriber::set_global_default(
        tracing_subscriber::registry().with(handshakes::layer()),
    )
    .unwrap();
    let endpoint = common::loopback_endpoint();
    let good = settings(&endpoint, "token-of-the-first-run");

    // A session with the first learner.
    let first = ZenohLearner::new(&good).unwrap();
    let mut veteran = ZenohActor::new(&good, 1).unwrap();
    connect(&mut veteran, 1);
    veteran.maintain().unwrap();

    // The learner goes; another one, with another token, takes its endpoint. The veteran's
    // session reconnects and is refused, which its port takes as retryable.
    drop(first);
    let mut second = ZenohLearner::new(&settings(&endpoint, "another-token")).unwrap();
    let start = Instant::now();
    let mut refused = Vec::new();
    while refused.is_empty() {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the second learner never refused the veteran"
        );
        veteran
            .maintain()
            .expect("an actor that had a session retries a refused handshake");
        refused = handshakes::take_refused_peers();
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(refused[0].0, "127.0.0.1", "{refused:?}");
    // Its own side of that refusal (and later retries) is taken by maintain, without error.
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        veteran
            .maintain()
            .expect("an actor that had a session retries a refused handshake");
        assert!(
            !veteran
                .send(&Outgoing::control(&heartbeat(1)))
                .unwrap()
                .delivered(),
            "a session with the wrong token was opened"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(veteran);

    // A new actor with the first run's token never had a session: the refusal is final.
    let mut newcomer = ZenohActor::new(&good, 2).unwrap();
    let start = Instant::now();
    let err = loop {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the newcomer was never told it was refused"
        );
        assert!(!newcomer
            .send(&Outgoing::control(&heartbeat(2)))
            .unwrap()
            .delivered());
        if let Err(e) = newcomer.maintain() {
            break e.to_string();
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(err.contains("--token must name a copy"), "{err}");
    second.maintain().unwrap();
}
