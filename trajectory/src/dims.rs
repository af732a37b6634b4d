//! The dimensions of a scenario's transitions.

/// The sizes every column is built from, taken from a `swarm_env::Config` with [`Dims::of`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Dims {
    /// M, UAVs (agents).
    pub num_uavs: usize,
    /// N, subcarriers per UAV: assignment heads per agent.
    pub num_subcarriers: usize,
    /// K, ground users; assignment choice K means idle.
    pub num_users: usize,
    /// D, observation length (2K + 6M + 1, SPEC §6).
    pub observation_len: usize,
}

impl Dims {
    /// The dimensions of `config`'s scenario.
    pub fn of(config: &swarm_env::Config) -> Self {
        Self {
            num_uavs: config.num_uavs,
            num_subcarriers: config.num_subcarriers,
            num_users: config.num_users,
            observation_len: config.observation_len(),
        }
    }

    /// C = (N + 1) + 3 raw continuous samples per agent: N + 1 power shares (the last unused
    /// power), then speed, azimuth and polar angle (SPEC §7).
    pub fn continuous_len(&self) -> usize {
        self.num_subcarriers + 1 + 3
    }

    /// K + 1 options of one assignment head (the last is idle).
    pub fn options(&self) -> usize {
        self.num_users + 1
    }

    /// M × N assignment heads of the swarm.
    pub fn heads(&self) -> usize {
        self.num_uavs * self.num_subcarriers
    }

    /// W = ⌈K / 64⌉ u64 words of one taken-GU bitset.
    pub fn mask_words(&self) -> usize {
        self.num_users.div_ceil(64)
    }
}

#[cfg(test)]
mod tests {
    use super::Dims;

    #[test]
    fn the_paper_scenario_has_37_observations_and_7_continuous_values_per_uav() {
        let d = Dims::of(&swarm_env::Config::default());
        assert_eq!((d.num_uavs, d.num_subcarriers, d.num_users), (3, 3, 9));
        assert_eq!(d.observation_len, 2 * 9 + 6 * 3 + 1);
        assert_eq!(d.continuous_len(), 3 + 1 + 3);
        assert_eq!((d.options(), d.heads(), d.mask_words()), (10, 9, 1));
        let wide = Dims {
            num_users: 129,
            ..d
        };
        assert_eq!(wide.mask_words(), 3);
    }
}
