//! Round trips of every message and rejection of every kind of corruption.

use proptest::prelude::*;
use protocol::{
    decode, Control, DecodeError, EpisodeRecord, Fragment, FragmentInfo, Message, MessageHeader,
    Outgoing, RejectCounts, RejectReason, WeightsInfo, MAGIC, PROTOCOL_VERSION,
};
use trajectory::Dims;
use trajectory::{EpisodeMetrics, Interventions};

const HASH: u64 = 0xabcdef;

fn fragment() -> Fragment {
    // K = 70 users, so masks have two words and the tail-bit check is exercised; the
    // observation extras' length, so positions travel instead of the 140 distances.
    let (num_envs, num_steps) = (3, 4);
    let dims = Dims {
        num_uavs: 2,
        num_subcarriers: 3,
        num_users: 70,
        observation_len: 3 * 70 + 6 * 2 + 1 + 2 * 70,
    };
    let (stored, p_len) = (dims.stored_observation_len(), dims.positions_len());
    assert_eq!((stored, p_len), (223, 146));
    let info = FragmentInfo {
        actor_id: 9,
        learner_epoch: 0x1234_5678_9abc,
        policy_version: 42,
        sequence: 17,
        config_hash: HASH,
        nonce: 0xfeed,
    };
    let rows = num_envs * num_steps;
    let mut f = Fragment::with_capacity(info, dims, num_envs, num_steps);
    f.env_ids = vec![0, 1, 2];
    f.batch.transitions.observations = (0..rows * stored).map(|i| (i as f32).sin()).collect();
    f.batch.transitions.positions = (0..rows * p_len).map(|i| i as f64 * 3.5).collect();
    // Row r chooses GUs 6r .. 6r + 5 (mod 71; 70 is idle): distinct, as eq. 33 wants.
    f.batch.transitions.assignments = (0..rows * 6).map(|i| (i % 71) as u16).collect();
    f.batch.transitions.continuous = (0..rows * 2 * 7).map(|i| i as f32 * -0.25).collect();
    f.batch.transitions.log_probs = (0..rows * 2).map(|i| -(i as f32) / 3.0).collect();
    // Row r holds back every 7th GU from r (both words) that it does not choose.
    f.batch.transitions.start_masks = (0..rows)
        .flat_map(|r| {
            let chosen: Vec<usize> = (0..6).map(|h| (6 * r + h) % 71).collect();
            let mut words = [0u64; 2];
            for g in (r % 7..70).step_by(7).filter(|g| !chosen.contains(g)) {
                words[g / 64] |= 1 << (g % 64);
            }
            words
        })
        .collect();
    f.batch.transitions.rewards = (0..rows).map(|i| i as f32 * 0.01).collect();
    f.batch.transitions.dones = (0..rows).map(|i| u8::from(i % 5 == 4)).collect();
    f.batch.next_observations = vec![0.5; 3 * stored];
    f.batch.next_positions = vec![750.0; 3 * p_len];
    f.batch.episodes = vec![EpisodeRecord {
        env_id: 2,
        episode: 3,
        metrics: EpisodeMetrics {
            slots: 60,
            episode_return: 12.5,
            final_fairness: 0.97,
            mean_fairness: 0.9,
            energy_kj: 11.2,
            sum_rate: 800.0,
            energy_efficiency: 0.2,
            interventions: Interventions {
                speed_clipped: 1,
                accel_clipped: 2,
                box_clipped: 3,
                separation_halved: 4,
                separation_stopped: 5,
            },
            mean_altitude_m: 52.5,
            mean_speed_mps: 9.75,
            idle_fraction: 0.25,
            unserved_users: 2,
        },
    }];
    f.shard_state = (0..300u32).map(|i| (i * 7) as u8).collect();
    f.check_lengths().unwrap();
    f
}

/// Two actors' shard states, as a resumed run's first weights carry them.
fn restores() -> Vec<u8> {
    protocol::restore::encode_restores(&[
        protocol::ShardRestore {
            actor_id: 0,
            num_envs: 4,
            state: vec![1, 2, 3],
        },
        protocol::ShardRestore {
            actor_id: 5,
            num_envs: 2,
            state: (0..40).collect(),
        },
    ])
}

fn weights_msg() -> (MessageHeader, Vec<u8>) {
    let info = WeightsInfo {
        learner_epoch: 5,
        policy_version: 6,
        layout_hash: 7,
        config_hash: HASH,
        steps_per_env: 256,
    };
    let params: Vec<f32> = (0..333).map(|i| i as f32 - 100.0).collect();
    Outgoing::Weights {
        info,
        params: &params,
        restore: &restores(),
    }
    .to_vec()
}

fn join(protocol_version: u16, config_hash: u64) -> Control {
    Control::Join {
        protocol_version,
        config_hash,
        actor_id: 4,
        nonce: 0x5eed,
        process_id: 1234,
        num_envs: 2,
    }
}

/// Recomputes length and checksum after a payload edit, so deeper checks are reached.
fn reseal(header: &mut MessageHeader, payload: &[u8]) {
    header.payload_len = payload.len() as u64;
    header.checksum = protocol::header::checksum(payload);
}

fn rejected(header: &MessageHeader, payload: &[u8]) -> DecodeError {
    match decode(header, payload, HASH) {
        Ok(m) => panic!("accepted a bad message: {m:?}"),
        Err(e) => e,
    }
}

#[test]
fn every_message_round_trips() {
    let f = fragment();
    let (h, p) = Outgoing::Fragment(&f).to_vec();
    assert_eq!(p.len(), f.payload_len());
    let Message::Fragment(view) = decode(&h, &p, HASH).unwrap() else {
        panic!()
    };
    assert_eq!(view.to_fragment(), f);
    assert_eq!(view.num_episodes(), 1);
    let mut obs = vec![0.0; f.batch.transitions.observations.len()];
    view.copy_observations(&mut obs);
    assert_eq!(obs, f.batch.transitions.observations);

    let (h, p) = weights_msg();
    let Message::Weights(w) = decode(&h, &p, HASH).unwrap() else {
        panic!()
    };
    assert_eq!(w.info.policy_version, 6);
    assert_eq!(w.info.steps_per_env, 256);
    assert_eq!(w.len(), 333);
    assert_eq!(w.to_vec()[0], -100.0);

    for c in [
        join(PROTOCOL_VERSION, HASH),
        Control::Heartbeat {
            actor_id: 1,
            nonce: 11,
            config_hash: HASH,
            process_id: 12,
            num_envs: 3,
            learner_epoch: 2,
            policy_version: 3,
            fragments_sent: 4,
        },
        Control::Leave {
            actor_id: 8,
            nonce: 13,
        },
        Control::Refused {
            actor_id: 8,
            nonce: 14,
            reason: "id taken".into(),
        },
        Control::Shutdown {
            learner_epoch: 9,
            reason: "SIGINT".into(),
        },
    ] {
        let (h, p) = Outgoing::control(&c).to_vec();
        let Message::Control(back) = decode(&h, &p, HASH).unwrap() else {
            panic!()
        };
        assert_eq!(back, c);
    }
    // The header survives its byte form.
    assert_eq!(MessageHeader::from_bytes(&h.to_bytes()), h);
}

#[test]
fn every_corruption_is_rejected_with_its_reason() {
    let f = fragment();
    let (h, p) = Outgoing::Fragment(&f).to_vec();
    let mut counts = RejectCounts::default();
    let mut check = |header: &MessageHeader, payload: &[u8], reason: RejectReason| {
        let e = rejected(header, payload);
        assert_eq!(e.reason(), reason, "{e}");
        counts.record(&e);
        e
    };

    let mut bad = h;
    bad.magic = 0xdead_beef;
    check(&bad, &p, RejectReason::BadMagic);
    let mut bad = h;
    bad.protocol_version = PROTOCOL_VERSION + 1;
    let e = check(&bad, &p, RejectReason::Version);
    assert!(e.to_string().contains("rebuild"), "{e}");
    let mut bad = h;
    bad.kind = 99;
    check(&bad, &p, RejectReason::Kind);
    let mut bad = h;
    bad.reserved = 1;
    check(&bad, &p, RejectReason::Kind);
    let mut bad = h;
    bad.payload_len += 1;
    check(&bad, &p, RejectReason::Length);
    check(&h, &p[..p.len() - 1], RejectReason::Length);
    let mut flipped = p.clone();
    flipped[100] ^= 0x10;
    check(&h, &flipped, RejectReason::Checksum);

    // Deeper checks, with a valid checksum over the edited payload.
    let edit = |edit: &dyn Fn(&mut Fragment)| {
        let mut g = fragment();
        edit(&mut g);
        Outgoing::Fragment(&g).to_vec()
    };
    let (h2, p2) = edit(&|g| g.batch.transitions.observations[3] = f32::NAN);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.rewards[0] = f32::INFINITY);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.continuous[5] = f32::NEG_INFINITY);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.log_probs[1] = f32::NAN);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.next_observations[0] = f32::NAN);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.assignments[2] = 71);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.dones[0] = 2);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.start_masks[1] = 1 << 6);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.transitions.positions[4] = f64::NAN);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.batch.next_positions[2] = f64::INFINITY);
    check(&h2, &p2, RejectReason::Value);
    // Eq. 33: a GU chosen twice in a slot (row 1's second choice repeats its first, GU 6),
    // or one its start mask holds (row 2 chooses GU 12; bit 12 set).
    let (h2, p2) = edit(&|g| g.batch.transitions.assignments[7] = 6);
    let e = check(&h2, &p2, RejectReason::Value);
    assert!(
        e.to_string()
            .contains("row 1: UAV 0, subcarrier 1 chooses GU 6")
            && e.to_string().contains("eq. 33"),
        "{e}"
    );
    let (h2, p2) = edit(&|g| g.batch.transitions.start_masks[4] |= 1 << 12);
    let e = check(&h2, &p2, RejectReason::Value);
    assert!(
        e.to_string()
            .contains("row 2: UAV 0, subcarrier 0 chooses GU 12"),
        "{e}"
    );
    // Idle (K = 70) may be chosen on every head of a slot.
    let (h2, p2) = edit(&|g| g.batch.transitions.assignments[6 * 11..6 * 12].fill(70));
    assert!(decode(&h2, &p2, HASH).is_ok());
    let (h2, p2) = edit(&|g| g.batch.episodes[0].metrics.energy_kj = f64::NAN);
    check(&h2, &p2, RejectReason::Value);
    let (h2, p2) = edit(&|g| g.info.config_hash = HASH + 1);
    let e = check(&h2, &p2, RejectReason::Config);
    assert!(e.to_string().contains("another config"), "{e}");

    // A shape that no longer matches the payload (num_steps is the third u32).
    let mut p2 = p.clone();
    p2[8] = 5;
    let mut h2 = h;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Length);
    // Truncated inside the fixed part.
    let p2 = p[..20].to_vec();
    let mut h2 = h;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Length);
    // Hostile dimensions that overflow.
    let mut p2 = p.clone();
    p2[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
    p2[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    p2[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    let mut h2 = h;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Length);

    // Weights.
    let (wh, wp) = weights_msg();
    let mut p2 = wp.clone();
    // The last of the 333 parameters (the shard restores follow them).
    let last = protocol::weights::WEIGHTS_META_LEN + 4 * 332;
    p2[last..last + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut h2 = wh;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Value);
    let mut p2 = wp.clone();
    p2[24] ^= 1; // config hash
    let mut h2 = wh;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Config);
    let p2 = wp[..wp.len() - 4].to_vec();
    let mut h2 = wh;
    reseal(&mut h2, &p2);
    check(&h2, &p2, RejectReason::Length);

    // Control.
    let (ch, cp) = Outgoing::control(&join(PROTOCOL_VERSION + 1, HASH)).to_vec();
    check(&ch, &cp, RejectReason::Version);
    // A join of another configuration decodes: the learner's membership refuses it and tells
    // the actor why (a decode error could not).
    let other = join(PROTOCOL_VERSION, HASH ^ 0xff);
    let (ch, cp) = Outgoing::control(&other).to_vec();
    assert!(matches!(decode(&ch, &cp, HASH), Ok(Message::Control(c)) if c == other));
    let mut garbage = MessageHeader::for_payload(protocol::MessageKind::Control, &[0xff; 9]);
    check(&garbage, &[0xff; 9], RejectReason::Control);
    let (_, mut cp) = Outgoing::control(&Control::Leave {
        actor_id: 1,
        nonce: 2,
    })
    .to_vec();
    cp.push(0);
    reseal(&mut garbage, &cp);
    check(&garbage, &cp, RejectReason::Length);

    assert_eq!(counts.total(), 30, "every case above was counted");
    assert_eq!(counts.get(RejectReason::Checksum), 1);
    assert!(counts.to_string().contains("value="), "{counts}");
}

fn valid_messages() -> Vec<(MessageHeader, Vec<u8>)> {
    let f = fragment();
    vec![
        Outgoing::Fragment(&f).to_vec(),
        weights_msg(),
        Outgoing::control(&join(PROTOCOL_VERSION, HASH)).to_vec(),
        Outgoing::control(&Control::Shutdown {
            learner_epoch: 1,
            reason: "x".repeat(40),
        })
        .to_vec(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, .. ProptestConfig::default() })]

    /// Random bytes under a plausible header: never a panic, and never accepted: unsealed
    /// (checksum 0), by the checksum; resealed, a fragment or weights message by its deeper
    /// checks (random bytes are not a fragment's or weights' layout), and a control message
    /// (a bincode enum, which short random bytes can spell) only as what it re-encodes to.
    #[test]
    fn random_bytes_are_rejected(kind in 0u16..5, bytes in proptest::collection::vec(any::<u8>(), 0..600), reseal_it in any::<bool>()) {
        let mut header = MessageHeader {
            magic: MAGIC,
            protocol_version: PROTOCOL_VERSION,
            kind,
            payload_len: bytes.len() as u64,
            checksum: 0,
            reserved: 0,
        };
        if reseal_it {
            reseal(&mut header, &bytes);
        }
        let sealed = header.checksum == protocol::header::checksum(&bytes);
        match decode(&header, &bytes, HASH) {
            Err(DecodeError::UnknownKind { .. }) => prop_assert!(!(1..=3).contains(&kind)),
            Err(_) => {}
            Ok(Message::Control(c)) => {
                prop_assert!(sealed);
                let (h, p) = Outgoing::control(&c).to_vec();
                let Ok(Message::Control(again)) = decode(&h, &p, HASH) else { panic!("re-encoded control rejected") };
                prop_assert_eq!(again, c);
            }
            Ok(m) => prop_assert!(false, "accepted random bytes as {m:?}"),
        }
    }

    /// Any change of a valid message's bytes that keeps the header is caught by the checksum.
    #[test]
    fn any_unsealed_mutation_is_rejected(which in 0usize..4, flips in proptest::collection::vec((any::<prop::sample::Index>(), 1u8..=255), 1..8)) {
        let (header, mut payload) = valid_messages().swap_remove(which);
        for (index, xor) in &flips {
            let i = index.index(payload.len());
            payload[i] ^= xor;
        }
        if payload != valid_messages()[which].1 {
            prop_assert!(decode(&header, &payload, HASH).is_err());
        }
    }

    /// Resealed mutations reach the deep checks: never a panic, and whatever is accepted
    /// re-encodes to exactly the bytes received.
    #[test]
    fn resealed_mutations_are_rejected_or_consistent(which in 0usize..4, flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let (mut header, mut payload) = valid_messages().swap_remove(which);
        for (index, value) in &flips {
            let i = index.index(payload.len());
            payload[i] = *value;
        }
        reseal(&mut header, &payload);
        match decode(&header, &payload, HASH) {
            Err(_) => {}
            Ok(Message::Fragment(view)) => {
                let f = view.to_fragment();
                prop_assert_eq!(Outgoing::Fragment(&f).to_vec().1, payload);
            }
            Ok(Message::Weights(w)) => {
                let params = w.to_vec();
                prop_assert_eq!(Outgoing::Weights { info: w.info, params: &params, restore: w.restore_bytes() }.to_vec().1, payload);
            }
            Ok(Message::Control(c)) => {
                // bincode accepts non-minimal varints, so compare values, not bytes.
                let (h, p) = Outgoing::control(&c).to_vec();
                let Ok(Message::Control(again)) = decode(&h, &p, HASH) else { panic!("re-encoded control rejected") };
                prop_assert_eq!(again, c);
            }
        }
    }
}

/// The shard state a fragment carries and the restores a weights message carries arrive as
/// sent; each actor finds its own; a restore section that is not whole entries, and a shard
/// state above the bound, are refused.
#[test]
fn shard_states_and_restores_travel_whole_and_malformed_ones_are_refused() {
    let f = fragment();
    let (h, p) = Outgoing::Fragment(&f).to_vec();
    let Message::Fragment(view) = decode(&h, &p, HASH).unwrap() else {
        panic!()
    };
    assert_eq!(view.shard_state(), &f.shard_state[..]);

    let (h, p) = weights_msg();
    let Message::Weights(w) = decode(&h, &p, HASH).unwrap() else {
        panic!()
    };
    assert_eq!(w.restore_for(0), Some((4, &[1u8, 2, 3][..])));
    assert_eq!(w.restore_for(5).map(|(e, s)| (e, s.len())), Some((2, 40)));
    assert_eq!(w.restore_for(1), None);
    assert_eq!(w.len(), 333);

    // The last entry cut short: a truncated section, with the lengths resealed.
    let mut cut = p.clone();
    cut.truncate(cut.len() - 1);
    let restore_len = protocol::weights::WEIGHTS_META_LEN - 8;
    let declared = u64::from_le_bytes(cut[restore_len..restore_len + 8].try_into().unwrap());
    cut[restore_len..restore_len + 8].copy_from_slice(&(declared - 1).to_le_bytes());
    let mut header = h;
    reseal(&mut header, &cut);
    assert!(matches!(
        rejected(&header, &cut),
        DecodeError::Truncated {
            what: "weights' shard restores"
        }
    ));

    // A fragment declaring more shard state than the bound.
    let (h, mut p) = Outgoing::Fragment(&f).to_vec();
    let at = 10 * 4 + 5 * 8;
    p[at..at + 8]
        .copy_from_slice(&(protocol::fragment::MAX_SHARD_STATE_LEN as u64 + 1).to_le_bytes());
    let mut header = h;
    reseal(&mut header, &p);
    let err = rejected(&header, &p);
    assert!(err.to_string().contains("shard state"), "{err}");
}
