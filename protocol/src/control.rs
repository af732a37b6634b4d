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
        /// The actor's OS process id (for logs).
        process_id: u32,
        /// Environments the actor steps (its shard size E).
        num_envs: u32,
    },
    /// Actor → learner, periodically: "still alive".
    Heartbeat {
        /// The actor's id.
        actor_id: u32,
        /// Epoch of the weights the actor holds (0 before any).
        learner_epoch: u64,
        /// Version of the weights the actor holds.
        policy_version: u64,
        /// Fragments sent so far.
        fragments_sent: u64,
    },
    /// Actor → learner: the actor exits cleanly.
    Leave {
        /// The actor's id.
        actor_id: u32,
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

    /// Parses and validates a control payload; a `Join` of another protocol version or config
    /// is an error.
    pub fn parse(payload: &[u8], config_hash: u64) -> Result<Self, DecodeError> {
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
            protocol_version,
            config_hash: theirs,
            ..
        } = control
        {
            if protocol_version != crate::PROTOCOL_VERSION {
                return Err(DecodeError::VersionMismatch {
                    expected: crate::PROTOCOL_VERSION,
                    actual: protocol_version,
                });
            }
            if theirs != config_hash {
                return Err(DecodeError::ConfigMismatch {
                    expected: config_hash,
                    actual: theirs,
                });
            }
        }
        Ok(control)
    }
}
