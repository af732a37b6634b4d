//! The transitions of MAHPPO-AM (SPEC §7) as one column table, from the actor that collects
//! them to the update that learns from them. Torch-free, so the protocol and the configuration
//! need no libtorch.
//!
//! * [`Dims`] — M, N, K, the observation length D and the continuous width C of a scenario.
//! * [`Transitions`] — rows of transitions in eight columns: observations, positions (with
//!   the observation extras), assignments, continuous (raw samples), log-probs, start masks,
//!   rewards, dones (the next observations, after a run of steps, live beside them in a
//!   [`Batch`] or a [`Rollout`]). Every crate uses these names; every column grows linearly
//!   in M + K. The observations are an [`Observations`] column: a `[f32]` aligned like a
//!   libtorch tensor, so that the update views a rollout's observations instead of copying them.
//! * [`Batch`] — E envs stepped S times together (rows step-major, row s·E + e), the observation
//!   after the last step of each env and the episodes that finished: what an actor fills and a
//!   protocol fragment carries.
//! * [`Rollout`] — one update's M̄ transitions in segments (one env's consecutive steps,
//!   joined across batches), built from a round's batches with each row copied once.
//! * [`distances`] — with the observation extras, what a transition stores of an observation
//!   (all but the M·K distances, and the positions they follow from) and how the update
//!   rebuilds the whole one.
//! * [`FragmentShape`] — how many bytes a batch takes as a protocol fragment, so a run
//!   configuration is sized below the protocol.
#![deny(missing_docs)]

mod batch;
mod dims;
pub mod distances;
pub mod fragment_size;
mod observations;
mod rollout;
mod transitions;

pub use batch::{Batch, EpisodeRecord};
pub use dims::Dims;
pub use fragment_size::FragmentShape;
pub use observations::{Observations, ALIGNMENT_BYTES};
pub use rollout::Rollout;
/// The sequential mask of eq. 33 the start masks are bitsets of (re-exported, so the protocol
/// replays a stored slot's choices without depending on the environment).
pub use swarm_env::mask::{AssignmentMask, MaskError};
/// An episode's metrics as the environment reports them (re-exported, so the protocol
/// carries them without depending on the environment).
pub use swarm_env::{EpisodeMetrics, Interventions};
pub use transitions::{ColumnLengthError, ColumnLens, Transitions};
