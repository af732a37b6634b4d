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
    /// D, observation length (2K + 6M + 1, SPEC §6; with the observation extras
    /// 3K + 6M + 1 + M·K).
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

    /// Whether the observation has the extras' layout (D = 3K + 6M + 1 + M·K: the served
    /// shares, then the M·K UAV–GU distances last).
    pub fn has_distances(&self) -> bool {
        let (m, k) = (self.num_uavs, self.num_users);
        self.observation_len == 3 * k + 6 * m + 1 + m * k
    }

    /// The values of an observation a transition stores (f32): all of it but the M·K
    /// distances, which are recomputed from [`Dims::positions_len`] f64 positions
    /// ([`crate::distances`]), so that a transition grows linearly in M + K.
    pub fn stored_observation_len(&self) -> usize {
        if self.has_distances() {
            self.observation_len - self.num_uavs * self.num_users
        } else {
            self.observation_len
        }
    }

    /// P, the f64 positions stored beside an observation with distances: every UAV's
    /// (x, y, h) then every GU's (x, y), in metres (3M + 2K); 0 without distances.
    pub fn positions_len(&self) -> usize {
        if self.has_distances() {
            3 * self.num_uavs + 2 * self.num_users
        } else {
            0
        }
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
        assert!(!d.has_distances());
        assert_eq!((d.stored_observation_len(), d.positions_len()), (37, 0));
    }

    #[test]
    fn with_the_extras_a_transition_stores_positions_instead_of_the_distances() {
        let mut config = swarm_env::Config::default();
        config.observation_extras = true;
        let d = Dims::of(&config);
        assert_eq!(d.observation_len, 37 + 9 + 27);
        assert!(d.has_distances());
        assert_eq!(d.stored_observation_len(), 37 + 9);
        assert_eq!(d.positions_len(), 3 * 3 + 2 * 9);
        // Linear in M + K: at 64 UAVs and 192 GUs, 961 f32 and 576 f64 instead of 13,249 f32.
        let big = Dims {
            num_uavs: 64,
            num_users: 192,
            observation_len: 3 * 192 + 6 * 64 + 1 + 64 * 192,
            ..d
        };
        assert_eq!(
            (big.stored_observation_len(), big.positions_len()),
            (961, 576)
        );
    }
}
