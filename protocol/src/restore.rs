//! The actors' shard states a resumed run's first weights carry (an exact resume): one entry
//! per actor, `actor id (u32), E (u32), length (u64), state bytes`, little-endian, in the
//! weights payload after the parameters. The states are the actors' own encoding (see
//! [`crate::Fragment::shard_state`]); the learner only stores and returns them.

use crate::error::DecodeError;
use crate::wire::Reader;

/// One actor's shard state to restore.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardRestore {
    /// The actor it belongs to.
    pub actor_id: u32,
    /// Its shard size E when the state was taken.
    pub num_envs: u32,
    /// The state, as that actor encoded it.
    pub state: Vec<u8>,
}

/// The bytes of `shards` as a weights message carries them.
pub fn encode_restores(shards: &[ShardRestore]) -> Vec<u8> {
    let mut out = Vec::with_capacity(shards.iter().map(|s| 16 + s.state.len()).sum());
    for s in shards {
        out.extend_from_slice(&s.actor_id.to_le_bytes());
        out.extend_from_slice(&s.num_envs.to_le_bytes());
        out.extend_from_slice(&(s.state.len() as u64).to_le_bytes());
        out.extend_from_slice(&s.state);
    }
    out
}

/// One entry of a restore section, borrowed: actor id, shard size E, state.
pub type RestoreEntry<'a> = (u32, u32, &'a [u8]);

/// The entries of a restore section; an error if it is not a sequence of whole entries.
pub fn parse_restores(bytes: &[u8]) -> Result<Vec<RestoreEntry<'_>>, DecodeError> {
    let bad = |_| DecodeError::Truncated {
        what: "weights' shard restores",
    };
    let mut r = Reader::new(bytes);
    let mut entries = Vec::new();
    while r.remaining() > 0 {
        let actor_id = r.u32().map_err(bad)?;
        let num_envs = r.u32().map_err(bad)?;
        let len = r.u64().map_err(bad)?;
        let len = usize::try_from(len).map_err(|_| DecodeError::Truncated {
            what: "weights' shard restores",
        })?;
        entries.push((actor_id, num_envs, r.take(len).map_err(bad)?));
    }
    Ok(entries)
}
