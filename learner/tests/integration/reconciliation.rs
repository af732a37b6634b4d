//! The learner's count of each actor process's fragments against the process's own count in
//! its heartbeats (issue 32 part 3): equal when nothing is lost, `missing` when fragments did
//! not arrive, `surplus` when more were taken than sent; other epochs and non-members apart.

use std::time::{Duration, Instant};

use learner::inbox::{Accepted, Inbox, Reconciliation};
use learner::membership::Membership;
use protocol::transport::inproc::{InProcessHub, InProcessLearner};
use protocol::transport::{ActorPort, LearnerPort};
use protocol::{Control, Fragment, FragmentInfo, Outgoing, PROTOCOL_VERSION};
use trajectory::Dims;

const HASH: u64 = 0x5eed;
const EPOCH: u64 = 9;

fn join(actor_id: u32, nonce: u64) -> Control {
    Control::Join {
        protocol_version: PROTOCOL_VERSION,
        config_hash: HASH,
        actor_id,
        nonce,
        process_id: 100 + actor_id,
        num_envs: 1,
    }
}

fn heartbeat(actor_id: u32, nonce: u64, learner_epoch: u64, fragments_sent: u64) -> Control {
    Control::Heartbeat {
        actor_id,
        nonce,
        config_hash: HASH,
        process_id: 100 + actor_id,
        num_envs: 1,
        learner_epoch,
        policy_version: 1,
        fragments_sent,
    }
}

fn fragment(actor_id: u32, nonce: u64, learner_epoch: u64, sequence: u64) -> Fragment {
    let dims = Dims {
        num_uavs: 1,
        num_subcarriers: 1,
        num_users: 1,
        observation_len: 2,
    };
    let info = FragmentInfo {
        actor_id,
        learner_epoch,
        policy_version: 1,
        sequence,
        config_hash: HASH,
        nonce,
    };
    let mut f = Fragment::with_capacity(info, dims, 1, 1);
    f.env_ids = vec![0];
    f.batch.transitions.observations = vec![0.5; 2].into();
    f.batch.transitions.assignments = vec![0];
    f.batch.transitions.continuous = vec![0.0; 5];
    f.batch.transitions.log_probs = vec![0.0];
    f.batch.transitions.start_masks = vec![0];
    f.batch.transitions.rewards = vec![1.0];
    f.batch.transitions.dones = vec![0];
    f.batch.next_observations = vec![0.5; 2];
    f.check_lengths().unwrap();
    f
}

/// Takes everything waiting at the learner's port; returns how many fragments were accepted.
fn drain(port: &mut InProcessLearner, inbox: &mut Inbox) -> u64 {
    let mut fragments = 0;
    let mut events = Vec::new();
    while let Some(m) = port.recv(Duration::from_millis(20)).unwrap() {
        if let Some(Accepted::Fragment(_)) = inbox.accept(&m, Instant::now(), &mut events) {
            fragments += 1;
        }
    }
    fragments
}

#[test]
fn fragments_are_reconciled_per_actor_process_at_its_heartbeats() {
    let hub = InProcessHub::new();
    let mut learner = hub.learner();
    let mut a = hub.actor();
    let mut b = hub.actor();
    let mut inbox = Inbox::new(HASH, EPOCH, Membership::new(Duration::from_secs(60), HASH));
    let send = |port: &mut protocol::transport::inproc::InProcessActor, m: Outgoing<'_>| {
        assert!(port.send(&m).unwrap().delivered());
    };

    // Actor 1 (nonce 11): three fragments, then a heartbeat saying three: equal.
    send(&mut a, Outgoing::control(&join(1, 11)));
    for seq in 0..3 {
        send(&mut a, Outgoing::Fragment(&fragment(1, 11, EPOCH, seq)));
    }
    send(&mut a, Outgoing::control(&heartbeat(1, 11, EPOCH, 3)));
    assert_eq!(drain(&mut learner, &mut inbox), 3);
    let expected = Reconciliation {
        processes: 1,
        sent: 3,
        received: 3,
        surplus: 0,
        missing: 0,
    };
    assert_eq!(inbox.counts().reconciled, expected);

    // Actor 2 (nonce 22) says it sent five; two of them never arrived (a link outage).
    send(&mut b, Outgoing::control(&join(2, 22)));
    for seq in 0..3 {
        send(&mut b, Outgoing::Fragment(&fragment(2, 22, EPOCH, seq)));
    }
    send(&mut b, Outgoing::control(&heartbeat(2, 22, EPOCH, 5)));
    // A fragment and a heartbeat of another learner epoch count for neither.
    send(&mut b, Outgoing::Fragment(&fragment(2, 22, EPOCH - 1, 9)));
    send(&mut b, Outgoing::control(&heartbeat(2, 22, EPOCH - 1, 40)));
    // A process that never joined: its fragment is not taken (the same id, another nonce).
    send(&mut b, Outgoing::Fragment(&fragment(2, 23, EPOCH, 0)));
    assert_eq!(drain(&mut learner, &mut inbox), 3);
    let counts = inbox.counts();
    assert_eq!(counts.other_epoch, 1);
    assert_eq!(counts.not_member, 1);
    assert_eq!(
        counts.reconciled,
        Reconciliation {
            processes: 2,
            sent: 8,
            received: 6,
            surplus: 0,
            missing: 2,
        }
    );

    // Actor 1 under-reports (a fragment taken twice would look like this): surplus 1. Its
    // last heartbeat is what counts; the earlier equal one is replaced.
    send(&mut a, Outgoing::Fragment(&fragment(1, 11, EPOCH, 3)));
    send(&mut a, Outgoing::control(&heartbeat(1, 11, EPOCH, 3)));
    assert_eq!(drain(&mut learner, &mut inbox), 1);
    assert_eq!(
        inbox.counts().reconciled,
        Reconciliation {
            processes: 2,
            sent: 8,
            received: 7,
            surplus: 1,
            missing: 2,
        }
    );
}
