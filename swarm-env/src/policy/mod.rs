//! Non-learning policies: observation → joint action.
//!
//! [`RandomPolicy`] draws uniformly over valid actions; [`HeuristicPolicy`] is a hand-made
//! reference (k-means coverage, greedy best-SINR assignment, equal power). The learned policies
//! live in the `mahppo` crate; the trait is what [`crate::evaluate`] runs.

mod heuristic;
mod random;

pub use heuristic::{
    fair_margin_of, held_back, HeuristicError, HeuristicPolicy, DEFAULT_HOLD_BACK_MARGIN,
};
pub use random::RandomPolicy;

use crate::action::JointAction;

/// A policy for one scenario: maps the global observation to a joint action.
pub trait Policy {
    /// A short name for reports (`random`, `heuristic`).
    fn name(&self) -> &str;

    /// Starts a new episode; `seed` fixes any randomness of the policy for it.
    fn reset(&mut self, seed: u64);

    /// Writes the action for `observation` (SPEC §6 layout) into `action`, which has the
    /// scenario's shape (see [`JointAction::idle`]).
    fn act(&mut self, observation: &[f64], action: &mut JointAction);
}
