//! The UAV swarm environment of MAHPPO-AM: M UAVs serve K moving ground users (GUs) over N
//! shared subcarriers, trading fair throughput against propulsion energy (SPEC.md §1–6).
//!
//! # Overview
//! * [`Config`] — the scenario (Table 1 defaults), loaded from TOML and validated.
//! * Physics as pure functions by domain: [`channel`] (UMi-AV path loss, fading), [`rate`]
//!   (SINR with co-channel interference), [`fairness`] (Jain), [`energy`] (rotary-wing
//!   propulsion), [`mobility`] (GU random walk, UAV kinematics and hard constraints),
//!   [`obstruction`].
//! * [`mask`] — the action mask of eq. 33, shared by the policies and the environment.
//! * [`SwarmEnv`] — one episode, `reset(seed)` / `step(&JointAction)`; [`VecEnv`] — an actor's
//!   shard of E envs with derived seeds and auto-reset.
//! * [`policy`] — the non-learning [`RandomPolicy`] and [`HeuristicPolicy`]; [`evaluate()`].
//! * `reference` (feature `reference`, off by default) — recomputes the values of
//!   `shared/reference/golden.json`; test support and the `check_reference` example.
//!
//! # Example
//! ```
//! use swarm_env::{Config, HeuristicPolicy, JointAction, Policy, SwarmEnv};
//!
//! let config = Config::default();
//! let mut env = SwarmEnv::new(config.clone()).unwrap();
//! let mut policy = HeuristicPolicy::new(&config);
//! let mut action = JointAction::idle(&config);
//! let mut observation = env.reset(7).to_vec();
//! let mut episode_return = 0.0;
//! loop {
//!     policy.act(&observation, &mut action);
//!     let t = env.step(&action).unwrap();
//!     episode_return += t.reward;
//!     if t.done {
//!         break;
//!     }
//!     observation.copy_from_slice(t.observation);
//! }
//! assert_eq!(env.episode_metrics().slots, 60);
//! assert!(episode_return > 0.0);
//! ```
#![deny(missing_docs)]

pub mod action;
pub mod channel;
pub mod config;
pub mod energy;
pub mod env;
pub mod evaluate;
pub mod fairness;
pub mod mask;
pub mod mobility;
pub mod observation;
pub mod obstruction;
pub mod policy;
pub mod rate;
#[cfg(feature = "reference")]
pub mod reference;
pub mod vec_env;

pub use action::{ActionError, JointAction, UavAction};
pub use config::{Config, ConfigError};
pub use energy::{AccelerationEnergy, EnergyReading};
pub use env::{EnvState, EpisodeMetrics, RestoreError, SlotInfo, StepError, SwarmEnv, Transition};
pub use evaluate::{
    evaluate, evaluate_observed, Evaluation, MetricSummary, EVALUATION_STREAM,
    TRAINING_EVALUATION_STREAM,
};
pub use fairness::{carried_fairness, carried_fairness_with_ci, CarriedFairness, FairnessReset};
pub use mask::AssignmentMask;
pub use mobility::{Interventions, UavStart};
pub use policy::{HeuristicPolicy, Policy, RandomPolicy};
pub use vec_env::{
    episode_seed, FinishedEpisode, StateBytesError, VecEnv, VecEnvState, VecRestoreError, VecStep,
};
