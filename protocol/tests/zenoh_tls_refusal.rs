//! zenoh over TLS refuses what it should, and says why: an actor pinned to another
//! certificate, an actor connecting to an address the learner's certificate was not made for,
//! an actor speaking clear TCP to a TLS learner, and endpoints of the wrong kind. A correctly
//! pinned actor joins the same learner.
//!
//! One test in its own binary: the handshake layer's state is per process.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use protocol::control::Control;
use protocol::message::Outgoing;
use protocol::transport::zenoh::{
    handshakes, tls, ZenohActor, ZenohLearner, ZenohSettings, ZenohTls,
};
use protocol::transport::{ActorPort, LearnerPort};
use tracing_subscriber::layer::SubscriberExt;

mod common;

const LIMIT: Duration = Duration::from_secs(20);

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

fn pair(dir: &Path, name: &str, names: &[&str]) -> (PathBuf, PathBuf) {
    let (cert, key) = (
        dir.join(format!("{name}.pem")),
        dir.join(format!("{name}.key")),
    );
    let names: Vec<String> = names.iter().map(|n| n.to_string()).collect();
    tls::read_or_create_learner_certificate(&cert, &key, &names).unwrap();
    (cert, key)
}

fn delivered(actor: &mut ZenohActor, id: u32) -> bool {
    actor
        .send(&Outgoing::control(&heartbeat(id)))
        .unwrap()
        .delivered()
}

/// Polls the actor's port until maintain reports an error; it never delivers meanwhile.
fn refusal(actor: &mut ZenohActor, id: u32) -> String {
    let start = Instant::now();
    loop {
        assert!(
            start.elapsed() < LIMIT,
            "actor {id} was never told it was refused"
        );
        assert!(!delivered(actor, id), "actor {id} got a session");
        if let Err(e) = actor.maintain() {
            return e.to_string();
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn tls_refuses_a_foreign_certificate_a_wrong_name_and_clear_tcp() {
    tracing::subscriber::set_global_default(
        tracing_subscriber::registry().with(handshakes::layer()),
    )
    .unwrap();
    let dir = std::env::temp_dir().join(format!("swarmrl-tls-refusal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (cert, key) = pair(&dir, "learner", &["127.0.0.1"]);
    let (other_cert, _) = pair(&dir, "other", &["127.0.0.1"]);
    let plain = common::loopback_endpoint();
    let endpoint = plain.replacen("tcp/", "tls/", 1);
    let base = ZenohSettings::new(
        format!("swarmrl-test/tls-{}", std::process::id()),
        "a-test-token",
    );
    let learner_settings = ZenohSettings {
        listen: vec![endpoint.clone()],
        tls: Some(ZenohTls::learner(&cert, &key)),
        ..base.clone()
    };
    let actor_settings = |connect: &str, pinned: Option<&Path>| ZenohSettings {
        connect: vec![connect.to_string()],
        tls: pinned.map(ZenohTls::actor),
        ..base.clone()
    };

    // Endpoints of the wrong kind are refused before anything is opened.
    let err = ZenohActor::new(&actor_settings(&plain, Some(&cert)), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("is not a TLS endpoint"), "{err}");
    let err = ZenohActor::new(&actor_settings(&endpoint, None), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("is a TLS endpoint: it needs TLS on"), "{err}");
    let err = ZenohLearner::new(&ZenohSettings {
        listen: vec![plain.clone()],
        ..learner_settings.clone()
    })
    .err()
    .unwrap()
    .to_string();
    assert!(err.contains("is not a TLS endpoint"), "{err}");

    let mut learner = ZenohLearner::new(&learner_settings).unwrap();

    // Pinned to another learner's certificate.
    let mut foreign = ZenohActor::new(&actor_settings(&endpoint, Some(&other_cert)), 2).unwrap();
    let err = refusal(&mut foreign, 2);
    assert!(
        err.contains("certificate was refused")
            && err.contains("(invalid peer certificate: BadSignature)")
            && err.contains("other.pem"),
        "{err}"
    );
    drop(foreign);

    // The right certificate, but a name it was not made for: `localhost` reaches the same
    // learner, whose certificate names 127.0.0.1 only.
    let port = endpoint.rsplit(':').next().unwrap();
    let mut misnamed = ZenohActor::new(
        &actor_settings(&format!("tls/localhost:{port}"), Some(&cert)),
        3,
    )
    .unwrap();
    let err = refusal(&mut misnamed, 3);
    assert!(
        err.contains("certificate was refused") && err.contains("not valid for name \"localhost\""),
        "{err}"
    );
    drop(misnamed);

    // Clear TCP to the TLS learner: never a session; the learner counts the failed handshakes.
    let mut clear = ZenohActor::new(&actor_settings(&plain, None), 4).unwrap();
    let until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < until {
        assert!(!delivered(&mut clear, 4), "a clear-TCP actor got a session");
        clear.maintain().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(clear);
    let (failed, first) = handshakes::take_tls_failures();
    assert!(failed >= 1, "the learner saw no failed TLS handshake");
    assert!(first.is_some());

    // The pinned certificate at the right address: a session.
    let mut good = ZenohActor::new(&actor_settings(&endpoint, Some(&cert)), 5).unwrap();
    let start = Instant::now();
    while !delivered(&mut good, 5) {
        assert!(start.elapsed() < LIMIT, "the pinned actor never connected");
        good.maintain().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    learner.maintain().unwrap();
    let start = Instant::now();
    while learner.recv(Duration::from_millis(200)).unwrap().is_none() {
        assert!(start.elapsed() < LIMIT, "the learner received nothing");
    }
    drop(good);
    drop(learner);
    std::fs::remove_dir_all(&dir).unwrap();
}
