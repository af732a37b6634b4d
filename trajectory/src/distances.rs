//! The observation extras' M·K UAV–GU distances (SPEC §6 with `observation_extras`) are the one
//! block of an observation that grows with M·K (at 64 UAVs and 192 GUs, 12,288 of its 13,249
//! values). A transition does not store them: it stores the rest of the observation (f32,
//! [`Dims::stored_observation_len`]) and the positions the block is computed from (f64,
//! [`Dims::positions_len`]), so it grows linearly in M + K; the update recomputes the block
//! with the environment's own function ([`swarm_env::observation::distance_entry`]), so the
//! observation it learns from is the one the actor acted on, bit for bit.

use swarm_env::observation::{distance_entry, inverse_diagonal};
use swarm_env::SwarmEnv;

use crate::{Dims, Observations};

/// Appends what a transition stores of `env`'s current observation: the observation but the
/// distances, as f32, to `observations`, and with distances the positions, to `positions`.
pub fn store(
    env: &SwarmEnv,
    dims: &Dims,
    observations: &mut impl Extend<f32>,
    positions: &mut Vec<f64>,
) {
    let stored = dims.stored_observation_len();
    observations.extend(env.observation()[..stored].iter().map(|&x| x as f32));
    if dims.has_distances() {
        env.extend_positions_m(positions);
    }
}

/// Rebuilds whole observations from stored ones: one scenario's sizes and its diagonal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Expander {
    dims: Dims,
    inverse_diagonal: f64,
}

impl Expander {
    /// The expander of `config`'s scenario.
    pub fn of(config: &swarm_env::Config) -> Self {
        Self {
            dims: Dims::of(config),
            inverse_diagonal: inverse_diagonal(config),
        }
    }

    /// Whether stored observations lack anything (the scenario has the distances).
    pub fn expands(&self) -> bool {
        self.dims.has_distances()
    }

    /// Appends the whole observations (rows × D) of stored rows: `stored` rows ×
    /// [`Dims::stored_observation_len`] values and `positions` rows × [`Dims::positions_len`].
    /// Panics if the two disagree on the rows (the caller holds them as one table).
    pub fn expand_into(&self, stored: &[f32], positions: &[f64], out: &mut Observations) {
        let d = &self.dims;
        let (s_len, p_len) = (d.stored_observation_len(), d.positions_len());
        let rows = stored.len() / s_len;
        assert_eq!(stored.len(), rows * s_len, "whole stored observations");
        assert_eq!(positions.len(), rows * p_len, "positions of every row");
        if !self.expands() {
            out.extend_from_slice(stored);
            return;
        }
        let k_users = d.num_users;
        for (head, p) in stored
            .chunks_exact(s_len)
            .zip(positions.chunks_exact(p_len))
        {
            out.extend_from_slice(head);
            let (uavs, users) = p.split_at(3 * d.num_uavs);
            out.extend(uavs.chunks_exact(3).flat_map(|q| {
                users.chunks_exact(2).take(k_users).map(move |w| {
                    distance_entry([q[0], q[1], q[2]], [w[0], w[1]], self.inverse_diagonal) as f32
                })
            }));
        }
    }

    /// [`Expander::expand_into`] into a new column.
    pub fn expand(&self, stored: &[f32], positions: &[f64]) -> Observations {
        // Never 0: every observation holds t/T.
        let rows = stored.len() / self.dims.stored_observation_len();
        let mut out = Observations::with_capacity(rows * self.dims.observation_len);
        self.expand_into(stored, positions, &mut out);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(extras: bool) -> swarm_env::Config {
        let mut config = swarm_env::Config::default();
        config.observation_extras = extras;
        config
    }

    #[test]
    fn stored_then_expanded_is_the_environments_observation_bit_for_bit() {
        // Through resets (60-slot episodes), with idle UAVs and moving ones.
        for extras in [true, false] {
            let config = scenario(extras);
            let dims = Dims::of(&config);
            let expander = Expander::of(&config);
            let mut env = SwarmEnv::new(config.clone()).unwrap();
            env.reset(7);
            let mut action = swarm_env::JointAction::idle(&config);
            // Moving, and serving a GU each (so that the served shares are not all zero).
            for (m, uav) in action.uavs.iter_mut().enumerate() {
                uav.speed_mps = 5.0 + 3.0 * m as f64;
                uav.azimuth_rad = 0.7 * m as f64;
                uav.assignment[0] = Some(2 * m);
                uav.power_w[0] = 0.5 * config.p_max_w;
            }
            let (mut stored, mut positions, mut expected) =
                (Observations::default(), vec![], vec![]);
            for slot in 0..130 {
                store(&env, &dims, &mut stored, &mut positions);
                expected.extend(env.observation().iter().map(|&x| x as f32));
                if env.step(&action).unwrap().done {
                    env.reset(slot);
                }
            }
            let rows = 130;
            assert_eq!(stored.len(), rows * dims.stored_observation_len());
            assert_eq!(positions.len(), rows * dims.positions_len());
            let whole = expander.expand(&stored, &positions);
            assert_eq!(whole.len(), expected.len());
            let same_bits = whole
                .iter()
                .zip(&expected)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same_bits, "extras {extras}");
        }
    }

    #[test]
    fn a_distance_is_the_uavs_slant_range_over_the_diagonal() {
        // By hand: a UAV 300 m east and 400 m north of a GU at 100 m height, in the paper's
        // 1500 m square: √(300² + 400² + 100²) = √260000 m over 1500 √2 m.
        let config = scenario(true);
        let (m, k) = (config.num_uavs, config.num_users);
        let dims = Dims::of(&config);
        let mut stored = vec![0.5f32; dims.stored_observation_len()];
        stored[0] = 0.25;
        let mut positions = vec![0.0; dims.positions_len()];
        positions[..3].copy_from_slice(&[700.0, 900.0, 100.0]);
        positions[3 * m..3 * m + 2].copy_from_slice(&[400.0, 500.0]);
        let whole = Expander::of(&config).expand(&stored, &positions);
        assert_eq!(&whole[..dims.stored_observation_len()], stored.as_slice());
        let first = whole[dims.stored_observation_len()];
        let by_hand = 260_000f64.sqrt() / (1500.0 * 2f64.sqrt());
        assert!(
            (f64::from(first) - by_hand).abs() < 1e-7,
            "{first} against {by_hand}"
        );
        assert_eq!(whole.len(), dims.stored_observation_len() + m * k);
    }
}
