//! Membership from joins, heartbeats and silence.

use std::time::{Duration, Instant};

use learner::membership::{Membership, MembershipEvent};
use protocol::{Control, PROTOCOL_VERSION};

const HASH: u64 = 0xabcdef;

#[test]
fn membership_tracks_joins_silence_and_rejoins() {
    let t0 = Instant::now();
    let mut m = Membership::new(Duration::from_secs(10));
    let join = |id, pid| Control::Join {
        protocol_version: PROTOCOL_VERSION,
        config_hash: HASH,
        actor_id: id,
        process_id: pid,
        num_envs: 2,
    };
    assert_eq!(
        m.on_control(&join(1, 100), t0),
        Some(MembershipEvent::Joined {
            actor_id: 1,
            rejoined: false
        })
    );
    assert_eq!(
        m.on_control(&join(2, 200), t0),
        Some(MembershipEvent::Joined {
            actor_id: 2,
            rejoined: false
        })
    );
    assert_eq!(m.on_fragment(1, t0 + Duration::from_secs(5)), None);
    assert_eq!(m.alive_count(), 2);
    // Actor 2 goes silent; actor 1 keeps sending.
    let t1 = t0 + Duration::from_secs(12);
    assert_eq!(m.on_fragment(1, t1), None);
    let lost = m.check_timeouts(t1);
    assert_eq!(lost.len(), 1);
    assert!(
        matches!(lost[0], MembershipEvent::Lost { actor_id: 2, silent_for } if silent_for == Duration::from_secs(12))
    );
    assert_eq!(m.alive().collect::<Vec<_>>(), vec![1]);
    assert!(m.check_timeouts(t1).is_empty(), "lost once");
    // A restarted actor 2 rejoins.
    assert_eq!(
        m.on_control(&join(2, 201), t1),
        Some(MembershipEvent::Joined {
            actor_id: 2,
            rejoined: true
        })
    );
    assert_eq!(m.get(2).unwrap().process_id, 201);
    assert_eq!(
        m.get(2).unwrap().num_envs,
        2,
        "the join's shard size is kept"
    );
    // An actor restarted before it was declared lost (new pid) also counts as a rejoin.
    assert_eq!(
        m.on_control(&join(1, 101), t1),
        Some(MembershipEvent::Joined {
            actor_id: 1,
            rejoined: true
        })
    );
    // Leave, then heard from again.
    assert_eq!(
        m.on_control(&Control::Leave { actor_id: 1 }, t1),
        Some(MembershipEvent::Left { actor_id: 1 })
    );
    assert_eq!(m.alive_count(), 1);
    assert_eq!(
        m.on_fragment(1, t1),
        Some(MembershipEvent::Joined {
            actor_id: 1,
            rejoined: true
        })
    );
    assert_eq!(m.get(1).unwrap().fragments, 3);
    // A fragment from an actor never seen (learner restarted under it) joins it.
    assert_eq!(
        m.on_fragment(7, t1),
        Some(MembershipEvent::Joined {
            actor_id: 7,
            rejoined: false
        })
    );
}
