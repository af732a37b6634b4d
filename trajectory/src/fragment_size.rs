//! How many bytes a batch takes as a fragment on the wire (the layout is the protocol's,
//! documented in `protocol::fragment`): here, below the protocol, so that a run configuration
//! is sized without the transports.

use crate::{ColumnLens, Dims};

/// Bytes of the fixed part of a fragment payload: ten u32 counts, six u64 identities.
pub const FRAGMENT_META_LEN: usize = 10 * 4 + 6 * 8;
/// Real-valued metrics in an episode record ([`swarm_env::EpisodeMetrics::reals`]).
pub const EPISODE_REALS: usize = swarm_env::EpisodeMetrics::REALS;
/// Counts in an episode record ([`swarm_env::EpisodeMetrics::counts`]).
pub const EPISODE_COUNTS: usize = swarm_env::EpisodeMetrics::COUNTS;
/// Bytes of one [`crate::EpisodeRecord`] on the wire: env id and slots (u32), episode (u64),
/// then [`EPISODE_REALS`] f64 and [`EPISODE_COUNTS`] u64 (the metrics' own lists, arrays of
/// these lengths).
pub const EPISODE_RECORD_LEN: usize = 2 * std::mem::size_of::<u32>()
    + std::mem::size_of::<u64>()
    + std::mem::size_of::<[f64; EPISODE_REALS]>()
    + std::mem::size_of::<[u64; EPISODE_COUNTS]>();
/// The transports' initial largest fragment (1 MiB): a run file whose fragments would not fit
/// is refused before it starts.
pub const FRAGMENT_BYTES: usize = 1 << 20;

/// The dimensions of a fragment: E envs × S steps of a scenario's [`Dims`]. On the wire every
/// count is a u32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FragmentShape {
    /// E, environments of the actor's shard.
    pub num_envs: usize,
    /// S, consecutive steps of every env.
    pub num_steps: usize,
    /// M, N, K, D (and C, W derived from them).
    pub dims: Dims,
}

impl FragmentShape {
    /// S × E, the transitions in the fragment.
    pub fn rows(&self) -> usize {
        self.num_steps * self.num_envs
    }

    /// Payload bytes for a fragment of this shape with `episodes` finished episodes and
    /// `shard_state` bytes of shard state, or `None` if that overflows (a hostile header).
    pub fn payload_len(&self, episodes: usize, shard_state: usize) -> Option<usize> {
        let rows = self.num_steps.checked_mul(self.num_envs)?;
        let c = ColumnLens::of(&self.dims, rows)?;
        let next_observations = self
            .num_envs
            .checked_mul(self.dims.stored_observation_len())?;
        let next_positions = self.num_envs.checked_mul(self.dims.positions_len())?;
        let bytes = [
            FRAGMENT_META_LEN,
            self.num_envs.checked_mul(4)?,
            c.observations.checked_mul(4)?,
            c.positions.checked_mul(8)?,
            c.assignments.checked_mul(2)?,
            c.continuous.checked_mul(4)?,
            c.log_probs.checked_mul(4)?,
            c.start_masks.checked_mul(8)?,
            c.rewards.checked_mul(4)?,
            c.dones,
            next_observations.checked_mul(4)?,
            next_positions.checked_mul(8)?,
            episodes.checked_mul(EPISODE_RECORD_LEN)?,
            shard_state,
        ];
        bytes.iter().try_fold(0usize, |acc, &b| acc.checked_add(b))
    }
}
