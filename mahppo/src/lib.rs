//! MAHPPO-AM (SPEC §7) in libtorch on CPU: per-UAV actors with a masked hybrid action
//! distribution, a centralised critic, the PPO update of Algorithm 1, the HPPO and
//! Exploration baselines, flat weights for the transport, and checkpoints.
//!
//! # Overview
//! * [`MahppoConfig`] — every hyperparameter, with the paper's symbols.
//! * [`network`] — actors (trunk 256–128, five branches of 64) and the critic (256–128–64–1).
//! * [`entity`] — the size-free networks (`network = "entity"`): one actor for any swarm.
//! * [`policy`] — [`policy::sample`] joint actions under the mask of eq. 33 and
//!   [`policy::evaluate`] stored ones.
//! * [`continuous`] — each parametrisation of the continuous actions once: forward, inverse
//!   (imitation's targets) and description (export).
//! * [`ppo`] — GAE and the clipped update; [`adam`] — Adam with checkpointable moments.
//! * [`runtime`] — libtorch threads and allocator settings for a learner or actor process.
//! * [`weights`] — parameters as one flat `f32` buffer with a named layout and its hash.
//! * [`model`] — the networks as safetensors, for PyTorch and for deployment.
//! * [`evaluation`] — the policy's mode on whole episodes, stepped together (the learner's
//!   evaluation during training).
//! * [`imitation`] — behaviour cloning of a reference policy before PPO (beyond the paper).
#![deny(missing_docs)]

pub mod adam;
pub mod checkpoint;
pub mod continuous;
pub mod entity;
pub mod evaluation;
pub mod imitation;
/// The hyperparameters (the `mahppo-config` crate, torch-free).
pub mod config {
    pub use mahppo_config::*;
}
pub mod model;
pub mod network;
pub mod policy;
pub mod ppo;
pub mod runtime;
pub mod weights;

pub use config::{Algo, MahppoConfig};
pub use network::{ActionLayout, Networks};
pub use trajectory::Dims;
