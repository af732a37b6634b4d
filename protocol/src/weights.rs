//! Policy weights, learner → actors: one flat `f32` buffer with the identity of the policy.
//!
//! Payload, little-endian: learner epoch, policy version, layout hash, config hash, steps per
//! env, parameter count, restore bytes (u64 each), then the parameters (f32), then the
//! actors' shard states to restore ([`crate::restore`]; empty except in a resumed run's first
//! weights).

use crate::error::DecodeError;
use crate::message::checksum_or;
use crate::wire::{all_finite_f32, copy_f32s, PayloadWriter, Reader, Scan};

/// Bytes before the parameters.
pub const WEIGHTS_META_LEN: usize = 7 * 8;

/// Which policy a weights message holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct WeightsInfo {
    /// Changes on every learner start, so a restarted learner's version 0 is never mistaken
    /// for an old one.
    pub learner_epoch: u64,
    /// Policy version within the epoch (0 = initial weights, +1 per update).
    pub policy_version: u64,
    /// Hash of the parameter layout (names and shapes); a mismatch means another network.
    pub layout_hash: u64,
    /// Hash of the run configuration.
    pub config_hash: u64,
    /// The collection order that comes with these weights: every env of every actor steps
    /// exactly this many slots with them and then waits for the next weights (synchronous
    /// training); 0 = keep stepping until newer weights arrive (asynchronous).
    pub steps_per_env: u64,
}

/// Payload bytes of a weights message with `num_params` parameters and `restore_len` bytes
/// of shard restores.
pub fn weights_payload_len(num_params: usize, restore_len: usize) -> usize {
    WEIGHTS_META_LEN + 4 * num_params + restore_len
}

/// Writes a weights payload; `w` must be exactly [`weights_payload_len`] bytes.
pub fn encode_weights(
    info: &WeightsInfo,
    params: &[f32],
    restore: &[u8],
    w: &mut PayloadWriter<'_>,
) {
    for v in [
        info.learner_epoch,
        info.policy_version,
        info.layout_hash,
        info.config_hash,
        info.steps_per_env,
        params.len() as u64,
        restore.len() as u64,
    ] {
        w.put_u64(v);
    }
    w.put_f32s(params);
    w.put_bytes(restore);
}

/// A validated weights payload, borrowed from the transport's buffer.
#[derive(Debug, Clone, Copy)]
pub struct WeightsView<'a> {
    /// Which policy.
    pub info: WeightsInfo,
    params: &'a [u8],
    restore: &'a [u8],
}

impl<'a> WeightsView<'a> {
    /// Parses and validates a weights payload whose CRC-32 should be `checksum` (length,
    /// finite parameters, config hash), checking checksum and values in one pass.
    pub fn parse(payload: &'a [u8], checksum: u32, config_hash: u64) -> Result<Self, DecodeError> {
        let view =
            Self::layout(payload, config_hash).map_err(|e| checksum_or(payload, checksum, e))?;
        let mut scan = Scan::new();
        scan.skip(&payload[..WEIGHTS_META_LEN]);
        let finite = scan.check(view.params, 4, all_finite_f32);
        scan.skip(view.restore);
        let actual = scan.checksum();
        if actual != checksum {
            return Err(DecodeError::ChecksumMismatch {
                expected: checksum,
                actual,
            });
        }
        if !finite {
            return Err(DecodeError::NonFinite { column: "weights" });
        }
        Ok(view)
    }

    fn layout(payload: &'a [u8], config_hash: u64) -> Result<Self, DecodeError> {
        let truncated = |_| DecodeError::Truncated { what: "weights" };
        let mut r = Reader::new(payload);
        let info = WeightsInfo {
            learner_epoch: r.u64().map_err(truncated)?,
            policy_version: r.u64().map_err(truncated)?,
            layout_hash: r.u64().map_err(truncated)?,
            config_hash: r.u64().map_err(truncated)?,
            steps_per_env: r.u64().map_err(truncated)?,
        };
        let count = r.u64().map_err(truncated)?;
        let restore_len = r.u64().map_err(truncated)?;
        if info.config_hash != config_hash {
            return Err(DecodeError::ConfigMismatch {
                expected: config_hash,
                actual: info.config_hash,
            });
        }
        let expected = count
            .checked_mul(4)
            .and_then(|b| b.checked_add(WEIGHTS_META_LEN as u64))
            .and_then(|b| b.checked_add(restore_len));
        if expected != Some(payload.len() as u64) {
            return Err(DecodeError::Layout(format!(
                "weights declare {count} parameters and {restore_len} bytes of shard restores, payload has {} bytes",
                payload.len()
            )));
        }
        let params = r.take(count as usize * 4).map_err(truncated)?;
        let restore = r.take(r.remaining()).map_err(truncated)?;
        crate::restore::parse_restores(restore)?;
        Ok(Self {
            info,
            params,
            restore,
        })
    }

    /// The shard state these weights carry for actor `actor_id` and the shard size E it was
    /// taken with, if any (a resumed run's first weights; see [`crate::restore`]).
    pub fn restore_for(&self, actor_id: u32) -> Option<(u32, &'a [u8])> {
        crate::restore::parse_restores(self.restore)
            .expect("checked in parse")
            .into_iter()
            .find(|&(id, _, _)| id == actor_id)
            .map(|(_, num_envs, state)| (num_envs, state))
    }

    /// The shard-restore section as received (empty if none).
    pub fn restore_bytes(&self) -> &'a [u8] {
        self.restore
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.params.len() / 4
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Copies the parameters into `out` (length [`WeightsView::len`]).
    pub fn copy_into(&self, out: &mut [f32]) {
        copy_f32s(self.params, out);
    }

    /// The parameters as a new vector.
    pub fn to_vec(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.len()];
        self.copy_into(&mut v);
        v
    }
}
