//! One env's consecutive steps, joined across batches, and the cut of a round at M̄.

use crate::{Batch, Dims, Transitions};

/// Consecutive steps of one env (GAE runs along them), the policy version each step was
/// collected with, and the observation after the last step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segment {
    /// The steps, in order.
    pub transitions: Transitions,
    /// The policy version of every step.
    pub versions: Vec<u64>,
    /// D values: the observation after the last step.
    pub bootstrap_observation: Vec<f32>,
}

impl Segment {
    /// Steps held.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether it holds no step.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Appends env `env`'s steps of `batch` (rows s·E + env), collected with policy `version`;
    /// the batch's bootstrap observation of that env becomes this segment's.
    pub fn extend_from_batch(&mut self, batch: &Batch, env: usize, version: u64, dims: &Dims) {
        for s in 0..batch.steps() {
            self.transitions
                .push_row(&batch.transitions, s * batch.num_envs + env, dims);
            self.versions.push(version);
        }
        self.bootstrap_observation.clear();
        self.bootstrap_observation
            .extend_from_slice(batch.bootstrap_observation(env, dims));
    }

    /// The observation after the first `steps` steps: step `steps`'s own observation, or the
    /// bootstrap observation when all of them are taken.
    pub fn observation_after(&self, steps: usize, dims: &Dims) -> &[f32] {
        if steps < self.len() {
            self.transitions.observation(steps, dims)
        } else {
            &self.bootstrap_observation
        }
    }
}

/// Takes `segments` in order until `target` transitions (M̄): each with the number of its
/// first steps taken, the last one cut where the target is reached; segments after it are not
/// yielded.
pub fn cut(segments: &[Segment], target: usize) -> impl Iterator<Item = (&Segment, usize)> {
    let mut room = target;
    segments.iter().map_while(move |s| {
        (room > 0).then(|| {
            let take = s.len().min(room);
            room -= take;
            (s, take)
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DIMS: Dims = Dims {
        num_uavs: 1,
        num_subcarriers: 1,
        num_users: 2,
        observation_len: 1,
    };

    /// A batch of `envs` envs and `steps` steps whose observation of row (s, e) is
    /// `tag + 10 s + e`, reward the row index.
    fn batch(envs: usize, steps: usize, tag: f32) -> Batch {
        let rows = envs * steps;
        let mut b = Batch::with_capacity(&DIMS, envs, steps);
        for s in 0..steps {
            for e in 0..envs {
                b.transitions
                    .observations
                    .push(tag + 10.0 * s as f32 + e as f32);
            }
        }
        let t = &mut b.transitions;
        t.assignments = vec![2; rows];
        t.continuous = vec![0.0; rows * DIMS.continuous_len()];
        t.log_probs = vec![-1.0; rows];
        t.masks = vec![0; rows];
        t.rewards = (0..rows).map(|r| r as f32).collect();
        t.dones = vec![0; rows];
        b.bootstrap_observations = (0..envs)
            .map(|e| tag + 10.0 * steps as f32 + e as f32)
            .collect();
        b.check(&DIMS, steps).unwrap();
        b
    }

    #[test]
    fn a_segment_joins_one_envs_rows_of_consecutive_batches() {
        let (first, second) = (batch(2, 2, 0.0), batch(2, 3, 20.0));
        let mut seg = Segment::default();
        seg.extend_from_batch(&first, 1, 4, &DIMS);
        seg.extend_from_batch(&second, 1, 5, &DIMS);
        assert_eq!(seg.transitions.observations, [1.0, 11.0, 21.0, 31.0, 41.0]);
        // Env 1's rows are 1, 3 of the first batch and 1, 3, 5 of the second.
        assert_eq!(seg.transitions.rewards, [1.0, 3.0, 1.0, 3.0, 5.0]);
        assert_eq!(seg.versions, [4, 4, 5, 5, 5]);
        assert_eq!(seg.bootstrap_observation, [51.0]);
        assert_eq!(seg.observation_after(2, &DIMS), [21.0]);
        assert_eq!(seg.observation_after(5, &DIMS), [51.0]);
        seg.transitions.check(&DIMS, 5).unwrap();
    }

    #[test]
    fn the_cut_takes_segments_in_order_up_to_exactly_the_target() {
        let b = batch(3, 4, 0.0);
        let segments: Vec<Segment> = (0..3)
            .map(|e| {
                let mut s = Segment::default();
                s.extend_from_batch(&b, e, 0, &DIMS);
                s
            })
            .collect();
        let taken: Vec<usize> = cut(&segments, 10).map(|(_, k)| k).collect();
        assert_eq!(taken, [4, 4, 2]);
        let taken: Vec<usize> = cut(&segments, 8).map(|(_, k)| k).collect();
        assert_eq!(taken, [4, 4]);
        let all: usize = cut(&segments, 100).map(|(_, k)| k).sum();
        assert_eq!(all, 12);
        assert_eq!(cut(&segments, 0).count(), 0);
    }

    #[test]
    fn a_wrong_column_length_is_named() {
        let mut b = batch(2, 2, 0.0);
        b.transitions.masks.pop();
        let e = b.check(&DIMS, 2).unwrap_err();
        assert_eq!((e.column, e.expected, e.actual), ("masks", 4, 3));
        let mut b = batch(2, 2, 0.0);
        b.bootstrap_observations.push(0.0);
        assert_eq!(
            b.check(&DIMS, 2).unwrap_err().column,
            "bootstrap_observations"
        );
    }
}
