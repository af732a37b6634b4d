//! Membership by identity (id, nonce): joins, heartbeats, silence, rejoins, and refusals of
//! another configuration or of a second live process with a taken id (issue 15).

use std::time::{Duration, Instant};

use learner::membership::{Membership, MembershipEvent, Refusal};
use protocol::{Control, PROTOCOL_VERSION};

const HASH: u64 = 0xabcdef;

fn join(id: u32, nonce: u64, pid: u32) -> Control {
    Control::Join {
        protocol_version: PROTOCOL_VERSION,
        config_hash: HASH,
        actor_id: id,
        nonce,
        process_id: pid,
        num_envs: 2,
    }
}

fn heartbeat(id: u32, nonce: u64, config_hash: u64) -> Control {
    Control::Heartbeat {
        actor_id: id,
        nonce,
        config_hash,
        process_id: 100 + id,
        num_envs: 2,
        learner_epoch: 1,
        policy_version: 0,
        fragments_sent: 0,
    }
}

fn joined(actor_id: u32, rejoined: bool) -> Option<MembershipEvent> {
    Some(MembershipEvent::Joined { actor_id, rejoined })
}

#[test]
fn silence_counts_only_while_the_learner_runs() {
    let s = Duration::from_secs;
    let t0 = Instant::now();
    let mut m = Membership::new(s(10), HASH);
    assert_eq!(m.on_control(&join(1, 11, 100), t0), joined(1, false));
    assert!(m.check_timeouts(t0 + s(1)).is_empty());
    // The learner stopped for 30 s: its next check sees a gap longer than the timeout. The
    // actor was not heard from in 31 s, but the learner was not listening for 30 of them.
    assert!(
        m.check_timeouts(t0 + s(31)).is_empty(),
        "a pause is no silence"
    );
    assert_eq!(m.alive_count(), 1);
    // From then on silence counts again: checked every second, lost after 10 s more.
    for t in 32..=41 {
        assert!(m.check_timeouts(t0 + s(t)).is_empty(), "at {t} s");
    }
    let lost = m.check_timeouts(t0 + s(42));
    assert!(
        matches!(lost[..], [MembershipEvent::Lost { actor_id: 1, silent_for }] if silent_for == s(11)),
        "{lost:?}"
    );
}

#[test]
fn membership_tracks_joins_silence_and_rejoins() {
    let t0 = Instant::now();
    let mut m = Membership::new(Duration::from_secs(10), HASH);
    assert_eq!(m.on_control(&join(1, 11, 100), t0), joined(1, false));
    assert_eq!(m.on_control(&join(2, 22, 200), t0), joined(2, false));
    assert_eq!(
        m.on_fragment(1, 11, t0 + Duration::from_secs(5)),
        (true, None)
    );
    assert_eq!(m.alive_count(), 2);
    // Actor 2 goes silent; actor 1 keeps sending.
    let t1 = t0 + Duration::from_secs(12);
    assert_eq!(m.on_fragment(1, 11, t1), (true, None));
    let lost = m.check_timeouts(t1);
    assert_eq!(lost.len(), 1);
    assert!(
        matches!(lost[0], MembershipEvent::Lost { actor_id: 2, silent_for } if silent_for == Duration::from_secs(12))
    );
    assert_eq!(m.alive().collect::<Vec<_>>(), vec![1]);
    assert!(m.check_timeouts(t1).is_empty(), "lost once");
    // A restarted actor 2 (new process: new nonce and pid) rejoins.
    assert_eq!(m.on_control(&join(2, 23, 201), t1), joined(2, true));
    assert_eq!(m.get(2).unwrap().process_id, 201);
    assert_eq!(m.get(2).unwrap().num_envs, 2, "the join's shard size");
    // The same process joining a new learner epoch again is no event.
    assert_eq!(m.on_control(&join(2, 23, 201), t1), None);
    // Leave, then heard from again by a fragment of the same process.
    let leave = Control::Leave {
        actor_id: 1,
        nonce: 11,
    };
    assert_eq!(
        m.on_control(&leave, t1),
        Some(MembershipEvent::Left { actor_id: 1 })
    );
    assert_eq!(m.alive_count(), 1);
    assert_eq!(m.on_fragment(1, 11, t1), (true, joined(1, true)));
    assert_eq!(m.get(1).unwrap().fragments, 3);
    // A heartbeat carries the identity: a learner that restarted under its actors takes them
    // in without a join.
    assert_eq!(m.on_control(&heartbeat(7, 77, HASH), t1), joined(7, false));
    // A fragment from an identity never admitted is not a member's.
    assert_eq!(m.on_fragment(8, 88, t1), (false, None));
}

#[test]
fn another_configuration_and_a_taken_id_are_refused_and_the_member_keeps_its_place() {
    let t0 = Instant::now();
    let mut m = Membership::new(Duration::from_secs(10), HASH);
    // Before: a heartbeat of another configuration made it a member that every synchronous
    // round then waited for.
    let rogue = m.on_control(&heartbeat(5, 55, HASH ^ 1), t0);
    assert!(
        matches!(
            rogue,
            Some(MembershipEvent::Refused {
                actor_id: 5,
                nonce: 55,
                why: Refusal::OtherConfig { .. },
                ..
            })
        ),
        "{rogue:?}"
    );
    assert_eq!(m.alive_count(), 0);
    assert_eq!(m.on_fragment(5, 55, t0), (false, None));
    // Told once a second, not on every heartbeat.
    let soon = t0 + Duration::from_millis(500);
    assert_eq!(m.on_control(&heartbeat(5, 55, HASH ^ 1), soon), None);
    let later = t0 + Duration::from_millis(1500);
    assert!(m.on_control(&heartbeat(5, 55, HASH ^ 1), later).is_some());
    let text = Refusal::OtherConfig {
        actor_hash: 1,
        learner_hash: 2,
    }
    .to_string();
    assert!(text.contains("config.toml"), "{text}");

    // Before: a second process with --id 0 was merged with the first.
    assert_eq!(m.on_control(&join(0, 1, 100), t0), joined(0, false));
    let t = t0 + Duration::from_millis(500);
    assert_eq!(m.on_control(&heartbeat(0, 1, HASH), t), None);
    let dup = m.on_control(&join(0, 2, 101), t);
    assert_eq!(
        dup,
        Some(MembershipEvent::Refused {
            actor_id: 0,
            nonce: 2,
            process_id: 101,
            why: Refusal::IdTaken { holder_pid: 100 },
        })
    );
    assert_eq!(
        m.on_fragment(0, 2, t),
        (false, None),
        "the duplicate's data"
    );
    assert_eq!(m.on_fragment(0, 1, t), (true, None), "the member's data");
    // The duplicate's leave does not remove the member.
    let leave = Control::Leave {
        actor_id: 0,
        nonce: 2,
    };
    assert_eq!(m.on_control(&leave, t), None);
    assert_eq!(m.get(0).unwrap().nonce, 1);
    // The holder dies (silent for a quarter of the timeout): a new process takes the id over.
    let t2 = t + Duration::from_millis(2600);
    assert_eq!(m.on_control(&join(0, 3, 102), t2), joined(0, true));
    assert_eq!(m.get(0).unwrap().process_id, 102);
    assert_eq!(
        m.on_fragment(0, 1, t2),
        (false, None),
        "the old process's data"
    );
    // Another protocol version is refused too.
    let old = Control::Join {
        protocol_version: PROTOCOL_VERSION - 1,
        config_hash: HASH,
        actor_id: 9,
        nonce: 9,
        process_id: 9,
        num_envs: 1,
    };
    assert!(matches!(
        m.on_control(&old, t2),
        Some(MembershipEvent::Refused {
            why: Refusal::OtherProtocol { .. },
            ..
        })
    ));
}
