//! Gathering one update's buffer from fragments: which fragments count, and how they become
//! the M̄ transitions of a [`Rollout`].
//!
//! Fragments are ordered by (actor, sequence), never by arrival, so the buffer does not depend
//! on thread or process scheduling. Consecutive fragments of one actor continue each other's
//! env trajectories and are joined into one segment per env (GAE runs across fragment
//! boundaries); a gap in an actor's sequence starts new segments, bootstrapped from the
//! fragment before the gap. The buffer is cut at exactly M̄ transitions in that order.

use std::collections::BTreeMap;

use protocol::{EpisodeRecord, Fragment};
use trajectory::{Batch, Dims, Rollout};

/// A finished episode with where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatheredEpisode {
    /// The actor id it was given (`--id`), unique within the run.
    pub actor_id: u32,
    /// The policy version it was played with (its last slot's).
    pub policy_version: u64,
    /// The episode's env, counter and metrics.
    pub record: EpisodeRecord,
}

/// The fragments of one update in the making.
#[derive(Debug)]
pub struct Round {
    target: usize,
    fragments: BTreeMap<(u32, u64), Fragment>,
    rows: usize,
    /// Rows received per policy version.
    pub rows_by_version: BTreeMap<u64, usize>,
    /// Rows received per actor.
    pub rows_by_actor: BTreeMap<u32, usize>,
}

/// What went into a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundOutcome {
    /// The M̄ transitions.
    pub rollout: Rollout,
    /// Slots collected (all rows received, including those cut off).
    pub slots: usize,
    /// Rows used per policy version.
    pub used_by_version: BTreeMap<u64, usize>,
    /// Episodes that finished in the received fragments, in (actor, sequence) order.
    pub episodes: Vec<GatheredEpisode>,
}

impl Round {
    /// An empty round that completes at `target` rows (M̄).
    pub fn new(target: usize) -> Self {
        Self {
            target,
            fragments: BTreeMap::new(),
            rows: 0,
            rows_by_version: BTreeMap::new(),
            rows_by_actor: BTreeMap::new(),
        }
    }

    /// Takes a fragment (a duplicate (actor, sequence) replaces nothing and is ignored).
    pub fn accept(&mut self, fragment: Fragment) -> bool {
        let key = (fragment.info.actor_id, fragment.info.sequence);
        if self.fragments.contains_key(&key) {
            return false;
        }
        let rows = fragment.batch.transitions.len();
        self.rows += rows;
        *self
            .rows_by_version
            .entry(fragment.info.policy_version)
            .or_default() += rows;
        *self.rows_by_actor.entry(key.0).or_default() += rows;
        self.fragments.insert(key, fragment);
        true
    }

    /// Rows received.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Rows still missing.
    pub fn missing(&self) -> usize {
        self.target.saturating_sub(self.rows)
    }

    /// Whether M̄ rows are in.
    pub fn is_complete(&self) -> bool {
        self.rows >= self.target
    }

    /// Builds the rollout of the first M̄ rows (all of them if fewer), each row copied once
    /// from its fragment.
    pub fn finish(self, dims: Dims) -> RoundOutcome {
        // Runs of fragments that continue each other: one actor, consecutive sequences, the
        // same envs.
        let mut runs: Vec<Vec<&Batch>> = Vec::new();
        let mut versions = Vec::with_capacity(self.fragments.len());
        let mut episodes = Vec::new();
        let mut last: Option<(u32, u64, usize)> = None;
        for ((actor, seq), f) in &self.fragments {
            let envs = f.batch.num_envs;
            let continues = last.is_some_and(|(a, s, e)| a == *actor && s + 1 == *seq && e == envs);
            match runs.last_mut() {
                Some(run) if continues => run.push(&f.batch),
                _ => runs.push(vec![&f.batch]),
            }
            last = Some((*actor, *seq, envs));
            versions.push(f.info.policy_version);
            episodes.extend(f.batch.episodes.iter().map(|&record| GatheredEpisode {
                actor_id: *actor,
                policy_version: f.info.policy_version,
                record,
            }));
        }
        let (rollout, taken) = Rollout::from_runs(dims, &runs, self.target);
        let mut used_by_version = BTreeMap::new();
        for (version, rows) in versions.into_iter().zip(taken) {
            if rows > 0 {
                *used_by_version.entry(version).or_default() += rows;
            }
        }
        RoundOutcome {
            rollout,
            slots: self.rows,
            used_by_version,
            episodes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::FragmentInfo;

    const DIMS: Dims = Dims {
        num_uavs: 1,
        num_subcarriers: 1,
        num_users: 2,
        observation_len: 1,
    };

    /// A fragment whose observation of row (s, e) is `tag + 10 s + e`.
    fn fragment(actor: u32, seq: u64, steps: usize, envs: usize, tag: f32) -> Fragment {
        let info = FragmentInfo {
            actor_id: actor,
            policy_version: 7,
            sequence: seq,
            ..FragmentInfo::default()
        };
        let rows = steps * envs;
        let mut f = Fragment::with_capacity(info, DIMS, envs, steps);
        f.env_ids = (0..envs as u32).collect();
        let t = &mut f.batch.transitions;
        for s in 0..steps {
            for e in 0..envs {
                t.observations.push(tag + 10.0 * s as f32 + e as f32);
            }
        }
        t.assignments = vec![2; rows];
        t.continuous = vec![0.0; rows * DIMS.continuous_len()];
        t.log_probs = vec![-1.0; rows];
        t.start_masks = vec![0; rows];
        t.rewards = (0..rows).map(|r| r as f32).collect();
        t.dones = vec![0; rows];
        f.batch.next_observations = (0..envs)
            .map(|e| tag + 10.0 * steps as f32 + e as f32)
            .collect();
        f.check_lengths().unwrap();
        f
    }

    #[test]
    fn buffer_is_ordered_by_actor_and_sequence_not_arrival_and_joins_fragments() {
        let mut a = Round::new(100);
        let mut b = Round::new(100);
        let frags = [
            fragment(1, 0, 2, 2, 100.0),
            fragment(0, 0, 2, 2, 0.0),
            fragment(0, 1, 2, 2, 20.0),
        ];
        for f in frags.iter().cloned() {
            a.accept(f);
        }
        for f in frags.iter().rev().cloned() {
            b.accept(f);
        }
        assert!(!a.accept(frags[0].clone()), "duplicates are ignored");
        let (ra, rb) = (a.finish(DIMS), b.finish(DIMS));
        assert_eq!(ra, rb);
        let r = ra.rollout;
        assert_eq!(r.len(), 12);
        // Actor 0's env 0: steps of both fragments in one segment, then env 1, then actor 1.
        assert_eq!(&r.transitions.observations[..4], &[0.0, 10.0, 20.0, 30.0]);
        assert_eq!(&r.transitions.observations[4..8], &[1.0, 11.0, 21.0, 31.0]);
        assert_eq!(&r.transitions.observations[8..10], &[100.0, 110.0]);
        assert_eq!(r.segments, [0..4, 4..8, 8..10, 10..12]);
        assert_eq!(
            r.next_observation(0),
            [40.0],
            "the next observation of the later fragment"
        );
        assert_eq!(ra.slots, 12);
        assert_eq!(ra.used_by_version.get(&7), Some(&12));
    }

    #[test]
    fn a_sequence_gap_starts_new_segments_and_the_cut_bootstraps_from_the_next_row() {
        let mut round = Round::new(5);
        round.accept(fragment(0, 0, 2, 1, 0.0));
        round.accept(fragment(0, 2, 4, 1, 50.0));
        assert!(round.is_complete());
        assert_eq!(round.missing(), 0);
        let out = round.finish(DIMS);
        let r = out.rollout;
        assert_eq!(r.len(), 5);
        assert_eq!(out.slots, 6);
        assert_eq!(
            r.next_observation(0),
            [20.0],
            "gap: its own next observation"
        );
        assert_eq!(&r.transitions.observations[2..5], &[50.0, 60.0, 70.0]);
        assert_eq!(
            r.next_observation(1),
            [80.0],
            "cut after 3 steps: the 4th observation"
        );
        assert_eq!(
            out.used_by_version.get(&7),
            Some(&5),
            "cut rows are not used"
        );
    }
}
