//! Small control messages (serde + bincode): join, heartbeat, leave, shutdown.

use serde::{Deserialize, Serialize};

use crate::error::DecodeError;

/// Longest control payload accepted (a shutdown reason is the only variable part).
pub const MAX_CONTROL_LEN: usize = 4096;

/// A control message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Control {
    /// Actor → learner, on start and on every new learner epoch.
    Join {
        /// The actor's [`crate::PROTOCOL_VERSION`].
        protocol_version: u16,
        /// Hash of the actor's run configuration.
        config_hash: u64,
        /// The actor's id.
        actor_id: u32,
        /// A random number drawn once per actor process: with the id, the actor's identity
        /// (two processes started with the same `--id` differ in it).
        nonce: u64,
        /// The actor's OS process id (for logs).
        process_id: u32,
        /// Environments the actor steps (its shard size E).
        num_envs: u32,
    },
    /// Actor → learner, periodically: "still alive". It carries the identity and config hash
    /// of a join, so a learner that restarted can take its actors in without a new join.
    Heartbeat {
        /// The actor's id.
        actor_id: u32,
        /// The actor process's nonce (as in its join).
        nonce: u64,
        /// Hash of the actor's run configuration.
        config_hash: u64,
        /// The actor's OS process id.
        process_id: u32,
        /// Environments the actor steps.
        num_envs: u32,
        /// Epoch of the weights the actor holds (0 before any).
        learner_epoch: u64,
        /// Version of the weights the actor holds.
        policy_version: u64,
        /// Fragments of `learner_epoch` this process has sent so far (delivered to the
        /// transport): what the learner reconciles its own count against.
        fragments_sent: u64,
    },
    /// Actor → learner: the actor exits cleanly.
    Leave {
        /// The actor's id.
        actor_id: u32,
        /// Its process's nonce (a refused duplicate's leave does not remove the member).
        nonce: u64,
    },
    /// Learner → actors: the actor (id, nonce) is not admitted; it should exit with `reason`.
    Refused {
        /// The actor's id.
        actor_id: u32,
        /// The refused process's nonce (another process with the same id is not affected).
        nonce: u64,
        /// Why, for the actor's error message.
        reason: String,
    },
    /// Learner → actors: stop.
    Shutdown {
        /// The epoch of the learner asking.
        learner_epoch: u64,
        /// Why, for the actors' logs.
        reason: String,
    },
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_limit::<MAX_CONTROL_LEN>()
}

impl Control {
    /// The bincode payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        bincode::serde::encode_to_vec(self, bincode_config())
            .expect("control messages always encode")
    }

    /// Parses and validates a control payload; a `Join` of another protocol version is an
    /// error. A join's config hash is the learner's membership to check: it refuses the actor
    /// and tells it why, which a decode error could not.
    pub fn parse(payload: &[u8]) -> Result<Self, DecodeError> {
        if payload.len() > MAX_CONTROL_LEN {
            return Err(DecodeError::Layout(format!(
                "control payload of {} bytes",
                payload.len()
            )));
        }
        let (control, used): (Control, usize) =
            bincode::serde::decode_from_slice(payload, bincode_config())
                .map_err(|e| DecodeError::Control(e.to_string()))?;
        if used != payload.len() {
            return Err(DecodeError::Layout(format!(
                "control payload has {} trailing bytes",
                payload.len() - used
            )));
        }
        if let Control::Join {
            protocol_version, ..
        } = control
        {
            if protocol_version != crate::PROTOCOL_VERSION {
                return Err(DecodeError::VersionMismatch {
                    expected: crate::PROTOCOL_VERSION,
                    actual: protocol_version,
                });
            }
        }
        Ok(control)
    }
}
