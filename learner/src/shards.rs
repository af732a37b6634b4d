//! The actors' env shards in checkpoints: what makes a resume exact (issue 32).
//!
//! A round of synchronous training usually ends in the middle of episodes (256 slots per env
//! against 60-slot episodes), so a resumed run whose actors started fresh episodes would see
//! other episodes than the uninterrupted run. Instead:
//! * an actor's last fragment of every collection order carries its whole shard state after
//!   that order (`swarm_env::VecEnvState`, opaque here);
//! * when a round completes and every member's latest state is of the round's last policy
//!   version (each actor finished its order), those states are the round's end ([`ShardBook`]);
//! * the checkpoint of the update on that round stores them ([`SHARDS_FILE`], described in
//!   `checkpoint.json`'s `actor_shards`);
//! * a resumed learner whose actors are the same (ids and shard sizes) sends each its state
//!   with the first weights ([`plan_restore`]); the actor restores it before it reseeds for
//!   those weights, exactly as the uninterrupted actor would have gone on. Otherwise the run
//!   continues from fresh episodes, and the learner says why it is not exact.

use std::collections::BTreeMap;
use std::path::Path;

use protocol::restore::{encode_restores, parse_restores};
use protocol::ShardRestore;
use serde_json::{json, Value};

use crate::LearnerError;

/// The file in a checkpoint directory with the actors' shard states (the format of
/// `protocol::restore`).
pub const SHARDS_FILE: &str = "actor_shards.bin";
/// The key of `checkpoint.json`'s `extra` that describes [`SHARDS_FILE`].
pub const SHARDS_KEY: &str = "actor_shards";

/// Every actor's shard state at the end of one round.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RoundShards {
    /// The policy version whose collection order ended the round.
    pub version: u64,
    /// One per actor, by id.
    pub shards: Vec<ShardRestore>,
}

impl RoundShards {
    /// The bytes of [`SHARDS_FILE`] and the `extra` entry that describes them.
    pub fn to_file(&self) -> (Vec<u8>, Value) {
        let bytes = encode_restores(&self.shards);
        let actors: Vec<Value> = self
            .shards
            .iter()
            .map(|s| json!({ "actor_id": s.actor_id, "num_envs": s.num_envs }))
            .collect();
        let entry = json!({
            "file": SHARDS_FILE,
            "policy_version": self.version,
            "bytes": bytes.len(),
            "crc32": crc32fast::hash(&bytes),
            "actors": actors,
        });
        (bytes, entry)
    }

    /// The shards a checkpoint in `dir` holds, if its `extra` describes some; the file must be
    /// there and match its description.
    pub fn read(
        dir: &Path,
        extra: &serde_json::Map<String, Value>,
    ) -> Result<Option<Self>, LearnerError> {
        let Some(entry) = extra.get(SHARDS_KEY) else {
            return Ok(None);
        };
        let path = dir.join(SHARDS_FILE);
        let bad = |message: String| LearnerError::Resume {
            path: path.clone(),
            message,
        };
        let (Some(version), Some(len), Some(crc)) = (
            entry["policy_version"].as_u64(),
            entry["bytes"].as_u64(),
            entry["crc32"].as_u64(),
        ) else {
            return Err(bad(format!(
                "checkpoint.json's `{SHARDS_KEY}` needs policy_version, bytes and crc32"
            )));
        };
        let bytes = std::fs::read(&path).map_err(|e| {
            bad(format!(
                "{e} (the checkpoint says it holds the actors' shards)"
            ))
        })?;
        if bytes.len() as u64 != len || u64::from(crc32fast::hash(&bytes)) != crc {
            return Err(bad(format!(
                "{} bytes with checksum {:#010x}, checkpoint.json says {len} bytes, {crc:#010x} (truncated or changed?)",
                bytes.len(),
                crc32fast::hash(&bytes)
            )));
        }
        let shards = parse_restores(&bytes)
            .map_err(|e| bad(e.to_string()))?
            .into_iter()
            .map(|(actor_id, num_envs, state)| ShardRestore {
                actor_id,
                num_envs,
                state: state.to_vec(),
            })
            .collect();
        Ok(Some(Self { version, shards }))
    }
}

/// The actors' latest shard states, and those of the last completed round.
#[derive(Debug, Default)]
pub struct ShardBook {
    /// Per actor: the policy version of the order, its shard size and the state.
    latest: BTreeMap<u32, (u64, u32, Vec<u8>)>,
    round: Option<RoundShards>,
}

impl ShardBook {
    /// A fragment of actor `actor_id` collected with `version` carried `state` (of `num_envs`
    /// envs) after its order.
    pub fn take(&mut self, actor_id: u32, version: u64, num_envs: u32, state: Vec<u8>) {
        self.latest.insert(actor_id, (version, num_envs, state));
    }

    /// A round ended with `version`'s order, among `members` (id → shard size): its states are
    /// the round's end if every member's latest is of that version and size; otherwise the
    /// round has none (the next checkpoint is not exact).
    pub fn close_round(&mut self, version: u64, members: &BTreeMap<u32, usize>) {
        let mut shards = Vec::with_capacity(members.len());
        for (&actor_id, &num_envs) in members {
            match self.latest.get(&actor_id) {
                Some((v, e, state)) if *v == version && *e as usize == num_envs => {
                    shards.push(ShardRestore {
                        actor_id,
                        num_envs: *e,
                        state: state.clone(),
                    })
                }
                _ => {
                    self.round = None;
                    return;
                }
            }
        }
        self.round = (!shards.is_empty()).then_some(RoundShards { version, shards });
    }

    /// The states a checkpoint taken when `next_version` is the next policy version to
    /// publish holds: the last round's, if the learner has not moved on since.
    pub fn for_checkpoint(&self, next_version: u64) -> Option<&RoundShards> {
        self.round
            .as_ref()
            .filter(|r| r.version.checked_add(1) == Some(next_version))
    }
}

/// What a resumed run restores: the checkpoint's shards if the actors are the same ones
/// (`members`: id → shard size) and the run goes on where they stopped (`next_version`);
/// otherwise `Err` with why the continuation is not exact.
pub fn plan_restore(
    saved: Option<&RoundShards>,
    next_version: u64,
    members: &BTreeMap<u32, usize>,
) -> Result<Vec<ShardRestore>, String> {
    let Some(saved) = saved else {
        return Err(
            "the checkpoint holds no actors' env shards (it was written by a learner \
                    before exact resume, or its last round did not end with every actor's \
                    collection order)"
                .into(),
        );
    };
    if saved.version + 1 != next_version {
        return Err(format!(
            "the checkpoint's shards end policy version {}, the run goes on at {next_version}",
            saved.version
        ));
    }
    let theirs: BTreeMap<u32, usize> = saved
        .shards
        .iter()
        .map(|s| (s.actor_id, s.num_envs as usize))
        .collect();
    if &theirs != members {
        let list = |m: &BTreeMap<u32, usize>| {
            m.iter()
                .map(|(id, e)| format!("{id} (E = {e})"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        return Err(format!(
            "the checkpoint's shards are of actors {}, this run has {}",
            list(&theirs),
            list(members)
        ));
    }
    Ok(saved.shards.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn members(m: &[(u32, usize)]) -> BTreeMap<u32, usize> {
        m.iter().copied().collect()
    }

    #[test]
    fn a_round_has_shards_only_if_every_member_ended_its_order_of_the_last_version() {
        let mut book = ShardBook::default();
        book.take(0, 7, 4, vec![1]);
        book.take(1, 6, 4, vec![2]);
        let two = members(&[(0, 4), (1, 4)]);
        book.close_round(7, &two);
        assert!(
            book.for_checkpoint(8).is_none(),
            "actor 1's state is of version 6"
        );
        book.take(1, 7, 4, vec![3]);
        book.close_round(7, &two);
        let round = book.for_checkpoint(8).expect("both of version 7");
        assert_eq!(
            round
                .shards
                .iter()
                .map(|s| s.state.clone())
                .collect::<Vec<_>>(),
            vec![vec![1], vec![3]]
        );
        assert!(book.for_checkpoint(9).is_none(), "the learner moved on");
        // Another shard size than the member's: none.
        book.close_round(7, &members(&[(0, 4), (1, 8)]));
        assert!(book.for_checkpoint(8).is_none());
    }

    #[test]
    fn a_restore_needs_the_same_actors_and_the_next_version() {
        let saved = RoundShards {
            version: 4,
            shards: vec![
                ShardRestore {
                    actor_id: 0,
                    num_envs: 4,
                    state: vec![9],
                },
                ShardRestore {
                    actor_id: 1,
                    num_envs: 4,
                    state: vec![8],
                },
            ],
        };
        let two = members(&[(0, 4), (1, 4)]);
        assert_eq!(plan_restore(Some(&saved), 5, &two).unwrap(), saved.shards);
        let why = plan_restore(Some(&saved), 5, &members(&[(0, 4)])).unwrap_err();
        assert!(
            why.contains("0 (E = 4), 1 (E = 4)") && why.contains("this run has 0 (E = 4)"),
            "{why}"
        );
        assert!(plan_restore(Some(&saved), 5, &members(&[(0, 4), (1, 2)])).is_err());
        assert!(plan_restore(Some(&saved), 6, &two)
            .unwrap_err()
            .contains("version 4"));
        assert!(plan_restore(None, 5, &two)
            .unwrap_err()
            .contains("no actors' env shards"));
    }

    #[test]
    fn the_shards_file_round_trips_and_a_changed_one_is_refused() {
        let dir = std::env::temp_dir().join(format!("swarmrl-shards-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let saved = RoundShards {
            version: 11,
            shards: vec![ShardRestore {
                actor_id: 3,
                num_envs: 2,
                state: vec![1, 2, 3],
            }],
        };
        let (bytes, entry) = saved.to_file();
        std::fs::write(dir.join(SHARDS_FILE), &bytes).unwrap();
        let mut extra = serde_json::Map::new();
        assert_eq!(RoundShards::read(&dir, &extra).unwrap(), None);
        extra.insert(SHARDS_KEY.into(), entry);
        assert_eq!(RoundShards::read(&dir, &extra).unwrap(), Some(saved));
        let mut changed = bytes.clone();
        changed[16] ^= 1;
        std::fs::write(dir.join(SHARDS_FILE), &changed).unwrap();
        let err = RoundShards::read(&dir, &extra).unwrap_err().to_string();
        assert!(
            err.contains(SHARDS_FILE) && err.contains("checksum"),
            "{err}"
        );
        std::fs::remove_file(dir.join(SHARDS_FILE)).unwrap();
        let err = RoundShards::read(&dir, &extra).unwrap_err().to_string();
        assert!(err.contains(SHARDS_FILE), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
