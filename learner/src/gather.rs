//! Gathering one update's buffer from fragments: which fragments count, and how they become
//! the M̄ transitions of a [`Rollout`].
//!
//! Fragments are ordered by (actor, sequence), never by arrival, so the buffer does not depend
//! on thread or process scheduling. Consecutive fragments of one actor continue each other's
//! env trajectories and are joined into one segment per env (GAE runs across fragment
//! boundaries); a gap in an actor's sequence starts new segments, bootstrapped from the
//! fragment before the gap. The buffer is cut at exactly M̄ transitions in that order.

use std::collections::BTreeMap;

use mahppo::ppo::{Rollout, Segment, SegmentColumns};
use mahppo::ActionLayout;
use protocol::{EpisodeRecord, Fragment};

/// A finished episode with where it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GatheredEpisode {
    /// The actor.
    pub actor_id: u32,
    /// The policy version it was played with (its last slot's).
    pub policy_version: u64,
    /// The record.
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
        let rows = fragment.shape.rows();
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

    /// Builds the rollout of the first M̄ rows (all of them if fewer).
    pub fn finish(self, layout: ActionLayout) -> RoundOutcome {
        let mut segments: Vec<SegmentBuf> = Vec::new();
        let mut episodes = Vec::new();
        // Per actor: the env segments being extended and the last sequence seen.
        let mut open: Vec<SegmentBuf> = Vec::new();
        let mut last: Option<(u32, u64, u32)> = None;
        for ((actor, seq), f) in &self.fragments {
            let continues =
                last.is_some_and(|(a, s, e)| a == *actor && s + 1 == *seq && e == f.shape.num_envs);
            if !continues {
                segments.append(&mut open);
                open = (0..f.shape.num_envs)
                    .map(|_| SegmentBuf::default())
                    .collect();
            }
            last = Some((*actor, *seq, f.shape.num_envs));
            for (e, buf) in open.iter_mut().enumerate() {
                buf.extend(f, e, &layout);
            }
            episodes.extend(f.episodes.iter().map(|&record| GatheredEpisode {
                actor_id: *actor,
                policy_version: f.info.policy_version,
                record,
            }));
        }
        segments.append(&mut open);

        let mut rollout = Rollout::new(layout);
        let mut used_by_version = BTreeMap::new();
        let mut room = self.target;
        for seg in &segments {
            if room == 0 {
                break;
            }
            let take = seg.columns.len().min(room);
            room -= take;
            seg.push_prefix(&mut rollout, take, &layout, &mut used_by_version);
        }
        RoundOutcome {
            rollout,
            slots: self.rows,
            used_by_version,
            episodes,
        }
    }
}

/// One env's consecutive steps, gathered across fragments.
#[derive(Debug, Default)]
struct SegmentBuf {
    columns: SegmentColumns,
    /// Policy version of each step.
    versions: Vec<u64>,
    bootstrap: Vec<f32>,
}

impl SegmentBuf {
    /// Appends env `e`'s rows of fragment `f` (rows s·E + e).
    fn extend(&mut self, f: &Fragment, e: usize, l: &ActionLayout) {
        let d = l.observation_len as usize;
        let batch = Segment {
            obs: &f.observations,
            assignments: &f.assignments,
            raw: &f.continuous,
            log_probs: &f.log_probs,
            masks: &f.masks,
            rewards: &f.rewards,
            dones: &f.dones,
            bootstrap_obs: &f.bootstrap_observations,
        };
        let envs = f.shape.num_envs as usize;
        for s in 0..f.shape.num_steps as usize {
            self.columns.push_row(&batch, s * envs + e, l);
            self.versions.push(f.info.policy_version);
        }
        self.bootstrap.clear();
        self.bootstrap
            .extend_from_slice(&f.bootstrap_observations[e * d..(e + 1) * d]);
    }

    /// Pushes the first `k` steps; the bootstrap is the observation after step k.
    fn push_prefix(
        &self,
        rollout: &mut Rollout,
        k: usize,
        l: &ActionLayout,
        used: &mut BTreeMap<u64, usize>,
    ) {
        let d = l.observation_len as usize;
        let bootstrap = if k < self.columns.len() {
            &self.columns.obs[k * d..(k + 1) * d]
        } else {
            &self.bootstrap[..]
        };
        for &v in &self.versions[..k] {
            *used.entry(v).or_default() += 1;
        }
        rollout.push_segment(self.columns.prefix(k, bootstrap, l));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{FragmentInfo, FragmentShape};

    const LAYOUT: ActionLayout = ActionLayout {
        num_agents: 1,
        num_subcarriers: 1,
        num_users: 2,
        observation_len: 1,
    };

    /// A fragment whose observation of row (s, e) is `tag + 10 s + e`.
    fn fragment(actor: u32, seq: u64, steps: u32, envs: u32, tag: f32) -> Fragment {
        let shape = FragmentShape {
            num_envs: envs,
            num_steps: steps,
            observation_len: 1,
            num_agents: 1,
            num_subcarriers: 1,
            num_users: 2,
            continuous_len: LAYOUT.continuous_len() as u32,
        };
        let info = FragmentInfo {
            actor_id: actor,
            policy_version: 7,
            sequence: seq,
            ..FragmentInfo::default()
        };
        let rows = shape.rows();
        let mut f = Fragment::with_capacity(info, shape);
        f.env_ids = (0..envs).collect();
        for s in 0..steps {
            for e in 0..envs {
                f.observations.push(tag + 10.0 * s as f32 + e as f32);
            }
        }
        f.assignments = vec![2; rows];
        f.continuous = vec![0.0; rows * LAYOUT.continuous_len() as usize];
        f.log_probs = vec![-1.0; rows];
        f.masks = vec![0; rows];
        f.rewards = (0..rows).map(|r| r as f32).collect();
        f.dones = vec![0; rows];
        f.bootstrap_observations = (0..envs)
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
        let (ra, rb) = (a.finish(LAYOUT), b.finish(LAYOUT));
        assert_eq!(ra, rb);
        let r = ra.rollout;
        assert_eq!(r.len(), 12);
        // Actor 0's env 0: steps of both fragments in one segment, then env 1, then actor 1.
        assert_eq!(&r.obs[..4], &[0.0, 10.0, 20.0, 30.0]);
        assert_eq!(&r.obs[4..8], &[1.0, 11.0, 21.0, 31.0]);
        assert_eq!(&r.obs[8..10], &[100.0, 110.0]);
        assert_eq!(r.segments.len(), 4);
        assert_eq!(r.segments[0].0, 0);
        assert_eq!(r.segments[0].1, 4);
        assert_eq!(
            r.segments[0].2,
            vec![40.0],
            "bootstrap from the later fragment"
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
        let out = round.finish(LAYOUT);
        let r = out.rollout;
        assert_eq!(r.len(), 5);
        assert_eq!(out.slots, 6);
        assert_eq!(r.segments[0].2, vec![20.0], "gap: own bootstrap");
        assert_eq!(&r.obs[2..5], &[50.0, 60.0, 70.0]);
        assert_eq!(
            r.segments[1].2,
            vec![80.0],
            "cut after 3 steps: the 4th observation"
        );
    }
}
