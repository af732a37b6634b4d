//! E envs stepped together: what an actor fills and a fragment carries.

use swarm_env::EpisodeMetrics;

use crate::{ColumnLengthError, Dims, Transitions};

/// An episode that finished inside a batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// Which env of the shard.
    pub env_id: u32,
    /// That env's episode counter.
    pub episode: u64,
    /// The episode's metrics (return, fairness, energy, ...).
    pub metrics: EpisodeMetrics,
}

/// `num_envs` envs stepped the same number of slots S: `transitions` holds S × E rows, step
/// major (row s·E + e); `next_observations` the E observations after the last step, stored as
/// the rows are (with `next_positions`, [`crate::distances`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    /// E, the envs stepped together.
    pub num_envs: usize,
    /// S × E transitions, row s·E + e.
    pub transitions: Transitions,
    /// E × the stored observation length: the observations after the last step, whose values
    /// bootstrap GAE.
    pub next_observations: Vec<f32>,
    /// E × P positions of those observations (empty without the observation extras).
    pub next_positions: Vec<f64>,
    /// Episodes that finished during the S steps.
    pub episodes: Vec<EpisodeRecord>,
}

impl Batch {
    /// An empty batch of `num_envs` envs with room for `steps` steps.
    pub fn with_capacity(dims: &Dims, num_envs: usize, steps: usize) -> Self {
        Self {
            num_envs,
            transitions: Transitions::with_capacity(dims, num_envs * steps),
            next_observations: Vec::with_capacity(num_envs * dims.stored_observation_len()),
            next_positions: Vec::with_capacity(num_envs * dims.positions_len()),
            episodes: Vec::new(),
        }
    }

    /// S, the steps of every env.
    pub fn steps(&self) -> usize {
        self.transitions
            .len()
            .checked_div(self.num_envs)
            .unwrap_or(0)
    }

    /// Empties it for `num_envs` envs, keeping the capacity.
    pub fn clear(&mut self, num_envs: usize) {
        self.num_envs = num_envs;
        self.transitions.clear();
        self.next_observations.clear();
        self.next_positions.clear();
        self.episodes.clear();
    }

    /// Checks that it holds exactly `steps` steps of every env, and E next observations.
    pub fn check(&self, dims: &Dims, steps: usize) -> Result<(), ColumnLengthError> {
        self.transitions.check(dims, steps * self.num_envs)?;
        let columns = [
            (
                "next_observations",
                dims.stored_observation_len(),
                self.next_observations.len(),
            ),
            (
                "next_positions",
                dims.positions_len(),
                self.next_positions.len(),
            ),
        ];
        for (column, width, actual) in columns {
            let expected = self.num_envs * width;
            if actual != expected {
                return Err(ColumnLengthError {
                    column,
                    expected,
                    actual,
                });
            }
        }
        Ok(())
    }

    /// The stored observation of env `env` after the last step.
    pub fn next_observation(&self, env: usize, dims: &Dims) -> &[f32] {
        let d = dims.stored_observation_len();
        &self.next_observations[env * d..(env + 1) * d]
    }

    /// The positions of env `env`'s observation after the last step.
    pub fn next_positions(&self, env: usize, dims: &Dims) -> &[f64] {
        let p = dims.positions_len();
        &self.next_positions[env * p..(env + 1) * p]
    }
}
