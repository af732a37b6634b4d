//! Uniformly random valid actions.

use std::f64::consts::{FRAC_PI_3, TAU};

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Exp1};
use rand_xoshiro::Xoshiro256PlusPlus;

use super::Policy;
use crate::action::JointAction;
use crate::mask::AssignmentMask;
use crate::Config;

/// Draws each slot's action uniformly over the valid ones: assignments one (m, n) at a time,
/// uniform over the GUs the mask still allows plus idle; the power split uniform on the simplex
/// of N + 1 shares of p_max (the last share unused); speed, azimuth and polar uniform on their
/// ranges.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    num_users: usize,
    p_max_w: f64,
    v_max_mps: f64,
    rng: Xoshiro256PlusPlus,
    mask: AssignmentMask,
    options: Vec<Option<usize>>,
    shares: Vec<f64>,
}

impl RandomPolicy {
    /// A random policy for `config`'s scenario.
    pub fn new(config: &Config, seed: u64) -> Self {
        Self {
            num_users: config.num_users,
            p_max_w: config.p_max_w,
            v_max_mps: config.v_max_mps,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            mask: AssignmentMask::new(config.num_users),
            options: Vec::with_capacity(config.num_users + 1),
            shares: vec![0.0; config.num_subcarriers + 1],
        }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }

    fn reset(&mut self, seed: u64) {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    }

    fn act(&mut self, _observation: &[f64], action: &mut JointAction) {
        self.mask.clear();
        for uav in &mut action.uavs {
            for slot in &mut uav.assignment {
                self.options.clear();
                self.options.extend(self.mask.available().map(Some));
                self.options.push(None);
                debug_assert!(self.options.len() <= self.num_users + 1);
                let choice = self.options[self.rng.random_range(0..self.options.len())];
                self.mask
                    .choose(choice)
                    .expect("drawn from the mask's options");
                *slot = choice;
            }
            // Normalised Exp(1) draws are uniform on the simplex (Dirichlet(1, …, 1)).
            for share in &mut self.shares {
                *share = Exp1.sample(&mut self.rng);
            }
            let total: f64 = self.shares.iter().sum();
            for (p, share) in uav.power_w.iter_mut().zip(&self.shares) {
                *p = self.p_max_w * share / total;
            }
            uav.speed_mps = self.rng.random_range(0.0..=self.v_max_mps);
            uav.azimuth_rad = self.rng.random_range(0.0..TAU);
            uav.polar_rad = self.rng.random_range(FRAC_PI_3..=2.0 * FRAC_PI_3);
        }
    }
}
