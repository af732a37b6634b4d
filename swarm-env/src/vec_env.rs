//! [`VecEnv`]: E independent environments stepped together — an actor's environment shard.
//!
//! Each env's episodes get their own seed, derived from the shard's seed, the env's index and
//! the episode's index ([`episode_seed`]), so a shard is reproducible as a whole and no two
//! episodes share random numbers. A finished env is reset at once; its episode's metrics are
//! reported in that step's [`VecStep::finished`].
//!
//! [`VecEnv::reseed`] starts a new seed stream mid-run (the actor does so for every policy
//! version), so the seed of an episode can depend only on when it started, not on how many
//! episodes the process has played: a restarted actor replays the same episodes.

use serde::{Deserialize, Serialize};

use crate::action::JointAction;
use crate::config::{Config, ConfigError};
use crate::env::{EnvState, EpisodeMetrics, RestoreError, StepError, SwarmEnv};

/// SplitMix64's increment (2⁶⁴/φ).
const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's finaliser, a bijective mix of 64 bits: rand_xoshiro's `SplitMix64` output
/// from the state that its step takes to `z`.
fn mix64(z: u64) -> u64 {
    use rand::{RngCore, SeedableRng};
    rand_xoshiro::SplitMix64::seed_from_u64(z.wrapping_sub(GOLDEN)).next_u64()
}

/// The seed of episode `episode` of env `env_index` in a shard seeded with `base_seed`.
pub fn episode_seed(base_seed: u64, env_index: u64, episode: u64) -> u64 {
    mix64(
        mix64(mix64(base_seed).wrapping_add(env_index.wrapping_mul(GOLDEN))).wrapping_add(episode),
    )
}

/// An episode that ended during a `VecEnv::step`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinishedEpisode {
    /// Which env of the shard.
    pub env_index: usize,
    /// That env's episode counter (0-based).
    pub episode: u64,
    /// The seed the episode was reset with.
    pub seed: u64,
    /// The episode's metrics (return, fairness, energy, ...).
    pub metrics: EpisodeMetrics,
}

/// A step of the whole shard failed; no env was stepped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VecStepError {
    /// Not one action per env.
    #[error("got {got} joint actions for {expected} envs")]
    WrongActionCount {
        /// E.
        expected: usize,
        /// Actions given.
        got: usize,
    },
    /// One env's action was invalid.
    #[error("env {env_index}: {source}")]
    Env {
        /// Which env.
        env_index: usize,
        /// The underlying error.
        source: StepError,
    },
}

/// The result of stepping every env once (the observations after it:
/// [`VecEnv::observation`] or [`VecEnv::gather_observations`]).
#[derive(Debug)]
pub struct VecStep<'a> {
    /// r(t) of each env.
    pub rewards: &'a [f64],
    /// Whether each env's episode ended in this step (it has been reset since).
    pub dones: &'a [bool],
    /// The episodes that ended in this step.
    pub finished: &'a [FinishedEpisode],
}

/// Everything of a [`VecEnv`] that changes as it steps: each env's [`EnvState`] and the
/// shard's seed stream and episode counters. What an actor's checkpoint holds, so that a
/// resumed run continues every unfinished episode exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VecEnvState {
    base_seed: u64,
    episodes: Vec<u64>,
    resets: Vec<u64>,
    seeds: Vec<u64>,
    envs: Vec<EnvState>,
}

impl VecEnvState {
    /// E, the envs it holds.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// The state as bytes (bincode, little-endian; every f64 bit for bit), what an actor
    /// sends and a checkpoint keeps.
    pub fn to_bytes(&self) -> Vec<u8> {
        bincode::serde::encode_to_vec(self, bincode::config::standard())
            .expect("a shard state always encodes")
    }

    /// Parses [`VecEnvState::to_bytes`]; whether it fits a shard is [`VecEnv::restore`]'s
    /// check.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, StateBytesError> {
        let (state, used): (Self, usize) =
            bincode::serde::decode_from_slice(bytes, bincode::config::standard())
                .map_err(|e| StateBytesError(e.to_string()))?;
        if used != bytes.len() {
            return Err(StateBytesError(format!(
                "{} trailing bytes",
                bytes.len() - used
            )));
        }
        Ok(state)
    }

    /// An upper bound of [`VecEnvState::to_bytes`]'s length for `num_envs` envs of `config`
    /// (the integers it holds are variable-length; this allows each its widest); `usize::MAX`
    /// if that does not fit.
    pub fn max_bytes(config: &Config, num_envs: usize) -> Result<usize, ConfigError> {
        let one = VecEnv::new(config, 1, 0)?.state().to_bytes().len();
        // Each counter, slot and GU index can grow to 9 bytes from the 1 it takes here.
        let c = config;
        let integers = 4 + 1 + c.num_uavs * c.num_subcarriers + 12;
        // Saturating: a shard too large to exist is refused by the caller, not a panic here.
        Ok(num_envs
            .saturating_mul(one + 8 * integers)
            .saturating_add(32))
    }
}

/// Bytes that are not a [`VecEnvState`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("not a shard state: {0}")]
pub struct StateBytesError(pub String);

/// A state that does not fit this shard.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum VecRestoreError {
    /// Another number of envs.
    #[error("the state holds {actual} envs, this shard has {expected}")]
    NumEnvs {
        /// This shard's E.
        expected: usize,
        /// The state's.
        actual: usize,
    },
    /// An env's state does not fit the scenario.
    #[error("env {env_index}: {source}")]
    Env {
        /// Which env.
        env_index: usize,
        /// What does not fit.
        source: RestoreError,
    },
}

/// E environments of one scenario with derived seeds and auto-reset.
#[derive(Debug, Clone)]
pub struct VecEnv {
    envs: Vec<SwarmEnv>,
    base_seed: u64,
    /// Episodes played by each env (for the records).
    episodes: Vec<u64>,
    /// Resets of each env since the last (re)seed (for the seeds).
    resets: Vec<u64>,
    /// The seed of each env's current episode.
    seeds: Vec<u64>,
    observation_len: usize,
    /// Row-major E × D: the current observations, gathered from the envs when asked
    /// ([`Self::gather_observations`]); stale in between.
    gathered: Vec<f64>,
    /// Row-major E × D: the last observation of each env's episode that ended in the last
    /// step (rows of other envs are stale), for bootstrapping across the time limit.
    final_observations: Vec<f64>,
    rewards: Vec<f64>,
    dones: Vec<bool>,
    finished: Vec<FinishedEpisode>,
}

impl VecEnv {
    /// `num_envs` environments of `config`, each reset with its first episode seed.
    pub fn new(config: &Config, num_envs: usize, seed: u64) -> Result<Self, ConfigError> {
        let template = SwarmEnv::new(config.clone())?;
        let observation_len = config.observation_len();
        let mut vec_env = Self {
            envs: vec![template; num_envs],
            base_seed: seed,
            episodes: vec![0; num_envs],
            resets: vec![0; num_envs],
            seeds: vec![0; num_envs],
            observation_len,
            gathered: vec![0.0; num_envs * observation_len],
            final_observations: vec![0.0; num_envs * observation_len],
            rewards: vec![0.0; num_envs],
            dones: vec![false; num_envs],
            finished: Vec::with_capacity(num_envs),
        };
        for i in 0..num_envs {
            vec_env.reset_env(i);
        }
        Ok(vec_env)
    }

    fn reset_env(&mut self, i: usize) {
        let seed = episode_seed(self.base_seed, i as u64, self.resets[i]);
        self.resets[i] += 1;
        self.seeds[i] = seed;
        self.envs[i].reset(seed);
    }

    /// Switches to the seed stream of `seed`: envs at the start of an episode (slot 0) are
    /// reset again with its first seeds, envs in mid-episode finish their episode and then
    /// continue with it. Episode counters are kept.
    pub fn reseed(&mut self, seed: u64) {
        self.base_seed = seed;
        for i in 0..self.envs.len() {
            self.resets[i] = 0;
            if self.envs[i].slot() == 0 {
                self.reset_env(i);
            }
        }
    }

    /// The shard's dynamic state (see [`VecEnvState`]).
    pub fn state(&self) -> VecEnvState {
        VecEnvState {
            base_seed: self.base_seed,
            episodes: self.episodes.clone(),
            resets: self.resets.clone(),
            seeds: self.seeds.clone(),
            envs: self.envs.iter().map(SwarmEnv::state).collect(),
        }
    }

    /// Puts `state` (from [`VecEnv::state`] of a shard of the same configuration and size) in
    /// place: every env continues its episode exactly as the shard it came from would have.
    /// A state that does not fit is an error and changes nothing.
    pub fn restore(&mut self, state: VecEnvState) -> Result<(), VecRestoreError> {
        let e = self.envs.len();
        let counts = [
            state.envs.len(),
            state.episodes.len(),
            state.resets.len(),
            state.seeds.len(),
        ];
        if let Some(&actual) = counts.iter().find(|&&n| n != e) {
            return Err(VecRestoreError::NumEnvs {
                expected: e,
                actual,
            });
        }
        // Restored into copies first, so a misfit leaves every env as it was.
        let mut envs = self.envs.clone();
        for (env_index, (env, s)) in envs.iter_mut().zip(state.envs).enumerate() {
            env.restore(s)
                .map_err(|source| VecRestoreError::Env { env_index, source })?;
        }
        self.envs = envs;
        self.base_seed = state.base_seed;
        self.episodes = state.episodes;
        self.resets = state.resets;
        self.seeds = state.seeds;
        Ok(())
    }

    /// Episodes finished so far by each env.
    pub fn episodes(&self) -> &[u64] {
        &self.episodes
    }

    /// E.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// D, the length of one observation.
    pub fn observation_len(&self) -> usize {
        self.observation_len
    }

    /// Env `i`'s current observation (a finished env shows its next episode's first), in the
    /// env's own memory: what an actor copies, once, into its batch.
    pub fn observation(&self, i: usize) -> &[f64] {
        self.envs[i].observation()
    }

    /// The E current observations, row-major E × D, copied into one buffer of the shard's
    /// (the same buffer every time, so a view of it, as Python's, sees each refresh).
    pub fn gather_observations(&mut self) -> &[f64] {
        let d = self.observation_len;
        for (row, env) in self.gathered.chunks_exact_mut(d).zip(&self.envs) {
            row.copy_from_slice(env.observation());
        }
        &self.gathered
    }

    /// Row-major E × D last observations of the episodes that ended in the last step: row i
    /// is meaningful where [`Self::dones`]`[i]` (the observation after the final slot, before
    /// the reset that [`Self::observation`] shows).
    pub fn final_observations(&self) -> &[f64] {
        &self.final_observations
    }

    /// r(t) of each env in the last step.
    pub fn rewards(&self) -> &[f64] {
        &self.rewards
    }

    /// Whether each env's episode ended in the last step.
    pub fn dones(&self) -> &[bool] {
        &self.dones
    }

    /// The envs, for inspection.
    pub fn envs(&self) -> &[SwarmEnv] {
        &self.envs
    }

    /// Steps every env with its action; finished envs are reset and reported. All actions are
    /// checked first, so an invalid one steps nothing.
    pub fn step(&mut self, actions: &[JointAction]) -> Result<VecStep<'_>, VecStepError> {
        if actions.len() != self.envs.len() {
            return Err(VecStepError::WrongActionCount {
                expected: self.envs.len(),
                got: actions.len(),
            });
        }
        for (env_index, (env, action)) in self.envs.iter_mut().zip(actions).enumerate() {
            env.check(action)
                .map_err(|source| VecStepError::Env { env_index, source })?;
        }
        self.finished.clear();
        for (i, action) in actions.iter().enumerate() {
            let env = &mut self.envs[i];
            env.advance(action);
            let t = env.transition();
            self.rewards[i] = t.reward;
            self.dones[i] = t.done;
            if t.done {
                let d = self.observation_len;
                self.final_observations[i * d..(i + 1) * d].copy_from_slice(t.observation);
                self.finished.push(FinishedEpisode {
                    env_index: i,
                    episode: self.episodes[i],
                    seed: self.seeds[i],
                    metrics: env.episode_metrics(),
                });
                self.episodes[i] += 1;
                self.reset_env(i);
            }
        }
        Ok(VecStep {
            rewards: &self.rewards,
            dones: &self.dones,
            finished: &self.finished,
        })
    }
}

#[cfg(test)]
mod seed_tests {
    use super::*;

    #[test]
    fn the_mix_is_splitmix64s_finaliser() {
        // Vigna's splitmix64.c seeded with 1234567: its first two outputs are the finaliser of
        // the state after one and two steps.
        assert_eq!(
            mix64(1_234_567u64.wrapping_add(GOLDEN)),
            6_457_827_717_110_365_317
        );
        assert_eq!(
            mix64(1_234_567u64.wrapping_add(GOLDEN.wrapping_mul(2))),
            3_203_168_211_198_807_973
        );
    }
}
