//! One update's transitions: the first M̄ rows of a round's batches, one segment per env run.

use std::ops::Range;

use crate::{Batch, Dims, Transitions};

/// The transitions of one update, grouped in segments: consecutive steps of one env (GAE runs
/// along each), every segment followed by its next observation (the observation after its
/// last step, whose value bootstraps GAE there).
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    dims: Dims,
    /// The rows, segment after segment.
    pub transitions: Transitions,
    /// Each segment's rows in `transitions`.
    pub segments: Vec<Range<usize>>,
    /// One stored observation per segment: the one after its last step.
    pub next_observations: Vec<f32>,
    /// Its positions, one row per segment (empty without the observation extras).
    pub next_positions: Vec<f64>,
}

impl Rollout {
    /// An empty rollout of `dims`.
    pub fn new(dims: Dims) -> Self {
        Self {
            dims,
            transitions: Transitions::default(),
            segments: Vec::new(),
            next_observations: Vec::new(),
            next_positions: Vec::new(),
        }
    }

    /// Its dimensions.
    pub fn dims(&self) -> &Dims {
        &self.dims
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether it holds no row.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Segment `i`'s next stored observation.
    pub fn next_observation(&self, i: usize) -> &[f32] {
        let d = self.dims.stored_observation_len();
        &self.next_observations[i * d..(i + 1) * d]
    }

    /// Appends the first `steps` rows of `transitions` (one env's consecutive steps) as a
    /// segment followed by `next_observation` (stored, with its `next_positions`). Panics if
    /// they do not fit the dimensions (the caller built them from the same scenario).
    pub fn push_segment(
        &mut self,
        transitions: &Transitions,
        steps: usize,
        next_observation: &[f32],
        next_positions: &[f64],
    ) {
        assert_eq!(
            (next_observation.len(), next_positions.len()),
            (
                self.dims.stored_observation_len(),
                self.dims.positions_len()
            ),
            "a segment's next observation"
        );
        let start = self.len();
        self.transitions
            .extend_rows(transitions, 0..steps, &self.dims);
        self.segments.push(start..start + steps);
        self.next_observations.extend_from_slice(next_observation);
        self.next_positions.extend_from_slice(next_positions);
    }

    /// The rollout of the first `target` rows (M̄) of `runs`, copying each row once. A run is
    /// batches that continue each other (the same E envs, consecutive in time); env e's rows
    /// of a run, in order, are one segment. Runs are taken in order, and each run env by env,
    /// until `target` rows are in: the last segment is cut there, its next observation the
    /// step after the cut. A segment starts whenever there is room, even an empty one.
    /// Returns the rollout and the rows taken from each batch (runs flattened, in order).
    pub fn from_runs(dims: Dims, runs: &[Vec<&Batch>], target: usize) -> (Self, Vec<usize>) {
        let total: usize = runs.iter().flatten().map(|b| b.transitions.len()).sum();
        let mut rollout = Self {
            dims,
            transitions: Transitions::with_capacity(&dims, total.min(target)),
            segments: Vec::new(),
            next_observations: Vec::new(),
            next_positions: Vec::new(),
        };
        let mut taken = Vec::new();
        for run in runs {
            let first = taken.len();
            taken.resize(first + run.len(), 0);
            let envs = run.first().map_or(0, |b| b.num_envs);
            for env in 0..envs {
                if rollout.len() >= target {
                    return (rollout, taken);
                }
                rollout.push_env_of_run(run, env, target, &mut taken[first..]);
            }
        }
        (rollout, taken)
    }

    /// Appends env `env`'s rows of `run` as one segment, up to `target` rows in all, counting
    /// the rows taken from each batch in `taken`.
    fn push_env_of_run(&mut self, run: &[&Batch], env: usize, target: usize, taken: &mut [usize]) {
        let start = self.len();
        let dims = self.dims;
        for (b, batch) in run.iter().enumerate() {
            for s in 0..batch.steps() {
                let row = s * batch.num_envs + env;
                if self.len() >= target {
                    // Cut here: this row's observation is the segment's next one.
                    self.segments.push(start..self.len());
                    self.next_observations
                        .extend_from_slice(batch.transitions.observation(row, &dims));
                    self.next_positions
                        .extend_from_slice(batch.transitions.positions(row, &dims));
                    return;
                }
                self.transitions.push_row(&batch.transitions, row, &dims);
                taken[b] += 1;
            }
        }
        self.segments.push(start..self.len());
        let last = run.last().expect("a run holds a batch");
        self.next_observations
            .extend_from_slice(last.next_observation(env, &dims));
        self.next_positions
            .extend_from_slice(last.next_positions(env, &dims));
    }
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
        t.start_masks = vec![0; rows];
        t.rewards = (0..rows).map(|r| r as f32).collect();
        t.dones = vec![0; rows];
        b.next_observations = (0..envs)
            .map(|e| tag + 10.0 * steps as f32 + e as f32)
            .collect();
        b.check(&DIMS, steps).unwrap();
        b
    }

    #[test]
    fn a_segment_joins_one_envs_rows_of_consecutive_batches() {
        let (first, second) = (batch(2, 2, 0.0), batch(2, 3, 20.0));
        let (r, taken) = Rollout::from_runs(DIMS, &[vec![&first, &second]], 100);
        // Env 0 then env 1, each across both batches.
        assert_eq!(
            r.transitions.observations,
            [0.0, 10.0, 20.0, 30.0, 40.0, 1.0, 11.0, 21.0, 31.0, 41.0]
        );
        // Env 1's rows are 1, 3 of the first batch and 1, 3, 5 of the second.
        assert_eq!(&r.transitions.rewards[5..], [1.0, 3.0, 1.0, 3.0, 5.0]);
        assert_eq!(r.segments, [0..5, 5..10]);
        assert_eq!(r.next_observations, [50.0, 51.0]);
        assert_eq!(taken, [4, 6]);
        r.transitions.check(&DIMS, 10).unwrap();
    }

    #[test]
    fn the_round_is_cut_at_exactly_the_target_and_the_cut_bootstraps_from_the_next_step() {
        let b = batch(3, 4, 0.0);
        let (r, taken) = Rollout::from_runs(DIMS, &[vec![&b]], 10);
        assert_eq!(r.segments, [0..4, 4..8, 8..10]);
        // Env 2 cut after 2 steps: its next observation is its step 2's, 20 + 2.
        assert_eq!(r.next_observations, [40.0, 41.0, 22.0]);
        assert_eq!(taken, [10]);
        let (r, _) = Rollout::from_runs(DIMS, &[vec![&b]], 8);
        assert_eq!(r.segments, [0..4, 4..8]);
        // Two runs: the second starts its own segments; a target inside its first env.
        let c = batch(1, 2, 100.0);
        let (r, taken) = Rollout::from_runs(DIMS, &[vec![&b], vec![&c]], 13);
        assert_eq!(r.segments, [0..4, 4..8, 8..12, 12..13]);
        assert_eq!(r.next_observation(3), [110.0]);
        assert_eq!(taken, [12, 1]);
        let (r, taken) = Rollout::from_runs(DIMS, &[vec![&b]], 0);
        assert!(r.is_empty() && r.segments.is_empty() && taken == [0]);
    }

    #[test]
    fn push_segment_is_the_same_table() {
        let b = batch(1, 3, 0.0);
        let mut r = Rollout::new(DIMS);
        r.push_segment(&b.transitions, 2, &[7.0], &[]);
        assert_eq!(r.segments.len(), 1);
        assert_eq!(r.segments[0], 0..2);
        assert_eq!(r.transitions.observations, [0.0, 10.0]);
        assert_eq!(r.next_observation(0), [7.0]);
    }
}
