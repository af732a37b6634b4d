//! Trajectory fragments, actor → learner.
//!
//! A fragment holds `num_steps` consecutive steps of an actor's `num_envs` environments, so
//! `rows = num_steps × num_envs` transitions, row `s · num_envs + e`. Payload layout, all
//! little-endian, no padding:
//!
//! | field | type | count |
//! |---|---|---|
//! | actor id, E, S, D, M, N, K, C, W, episodes | u32 | 10 |
//! | learner epoch, policy version, sequence, config hash, process nonce, shard-state bytes | u64 | 6 |
//! | env ids | u32 | E |
//! | observations (at decision time), stored: all but the extras' distances | f32 | rows × D′ |
//! | positions the distances follow from: UAVs' (x, y, h), GUs' (x, y), m | f64 | rows × P |
//! | assignment choices, K = idle | u16 | rows × M × N |
//! | raw continuous samples (pre-squash) | f32 | rows × M × C |
//! | per-agent log-prob of the whole action | f32 | rows × M |
//! | start masks: taken-GU bitset before the slot's first choice | u64 | rows × W |
//! | rewards | f32 | rows |
//! | dones | u8 | rows |
//! | observations after the last step (next observations), stored | f32 | E × D′ |
//! | their positions | f64 | E × P |
//! | finished episodes | [`EpisodeRecord`] | episodes |
//! | the actor's shard state after these steps (opaque; see [`Fragment::shard_state`]) | u8 | shard-state bytes |
//!
//! D = observation length, M agents (UAVs), N subcarriers, K GUs, C continuous values per
//! agent, W = ⌈K / 64⌉ mask words. With the observation extras D′ = D − M·K and P = 3M + 2K
//! (the learner recomputes the M·K distances, `trajectory::distances`), otherwise D′ = D and
//! P = 0: every column grows linearly in M + K. The mask before each later (m, n) choice is
//! the start mask with the choices before it taken (eq. 33); a fragment whose choices take a
//! GU twice, or one its start mask holds, is refused.

use trajectory::EpisodeMetrics;
pub use trajectory::EpisodeRecord;
use trajectory::{
    AssignmentMask, Batch, ColumnLengthError, ColumnLens, Dims, MaskError, Observations,
    Transitions,
};

use crate::error::DecodeError;
use crate::message::checksum_or;
use crate::wire::{all_finite_f32, all_finite_f64, copy_f32s, PayloadWriter, Reader, Scan};

/// The largest shard state a fragment may carry (a shard of E envs needs a few KiB per env).
pub const MAX_SHARD_STATE_LEN: usize = 64 << 20;
pub use trajectory::fragment_size::{
    FragmentShape, EPISODE_COUNTS, EPISODE_REALS, EPISODE_RECORD_LEN, FRAGMENT_META_LEN,
};

/// Who collected a fragment, with which policy, in which order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct FragmentInfo {
    /// The actor's id.
    pub actor_id: u32,
    /// The learner epoch of the weights it was collected with.
    pub learner_epoch: u64,
    /// The policy version of those weights.
    pub policy_version: u64,
    /// The actor's fragment counter (0, 1, 2, ... per actor process).
    pub sequence: u64,
    /// Hash of the run configuration the actor uses.
    pub config_hash: u64,
    /// The actor process's nonce (from its join): with the id, who sent it.
    pub nonce: u64,
}

/// A fragment with owned columns: what an actor fills and a learner gets from
/// [`FragmentView::to_fragment`]. Column layouts are those of the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Fragment {
    /// Who collected it (actor, sequence) and with which weights (epoch, version, config hash).
    pub info: FragmentInfo,
    /// The scenario's dimensions.
    pub dims: Dims,
    /// E env ids, the shard's env indices.
    pub env_ids: Vec<u32>,
    /// S × E transitions (row s·E + e), the next observations and finished episodes.
    pub batch: Batch,
    /// Empty, or the actor's whole shard state after these steps, encoded by the actor (the
    /// learner keeps it opaque): the last fragment of every collection order carries it, so
    /// a checkpoint can hold the state its round ended in (an exact resume).
    pub shard_state: Vec<u8>,
}

impl Fragment {
    /// An empty fragment of `num_envs` envs with room for `num_steps` steps of `dims`.
    pub fn with_capacity(
        info: FragmentInfo,
        dims: Dims,
        num_envs: usize,
        num_steps: usize,
    ) -> Self {
        Self {
            info,
            dims,
            env_ids: Vec::with_capacity(num_envs),
            batch: Batch::with_capacity(&dims, num_envs, num_steps),
            shard_state: Vec::new(),
        }
    }

    /// E × S and the dimensions.
    pub fn shape(&self) -> FragmentShape {
        FragmentShape {
            num_envs: self.batch.num_envs,
            num_steps: self.batch.steps(),
            dims: self.dims,
        }
    }

    /// Empties every column for `num_envs` envs, keeping the capacity.
    pub fn clear(&mut self, num_envs: usize) {
        self.env_ids.clear();
        self.batch.clear(num_envs);
        self.shard_state.clear();
    }

    /// Checks every column's length against the shape (whole steps of every env).
    pub fn check_lengths(&self) -> Result<(), ColumnLengthError> {
        if self.env_ids.len() != self.batch.num_envs {
            return Err(ColumnLengthError {
                column: "env_ids",
                expected: self.batch.num_envs,
                actual: self.env_ids.len(),
            });
        }
        let steps = self.batch.steps();
        if steps * self.batch.num_envs != self.batch.transitions.len() {
            return Err(ColumnLengthError {
                column: "rewards",
                expected: (steps + 1) * self.batch.num_envs,
                actual: self.batch.transitions.len(),
            });
        }
        self.batch.check(&self.dims, steps)
    }

    /// Payload bytes of this fragment (after [`Fragment::check_lengths`]).
    pub fn payload_len(&self) -> usize {
        self.shape()
            .payload_len(self.batch.episodes.len(), self.shard_state.len())
            .expect("a fragment that exists in memory has a representable size")
    }

    /// Writes the payload; `w` must be exactly [`Fragment::payload_len`] bytes and the columns
    /// must pass [`Fragment::check_lengths`].
    pub fn encode(&self, w: &mut PayloadWriter<'_>) {
        let s = self.shape();
        let d = &s.dims;
        let i = &self.info;
        let wire = |v: usize| u32::try_from(v).expect("fragment dimensions fit in u32");
        w.put_u32(i.actor_id);
        for v in [
            s.num_envs,
            s.num_steps,
            d.observation_len,
            d.num_uavs,
            d.num_subcarriers,
            d.num_users,
            d.continuous_len(),
            d.mask_words(),
            self.batch.episodes.len(),
        ] {
            w.put_u32(wire(v));
        }
        for v in [
            i.learner_epoch,
            i.policy_version,
            i.sequence,
            i.config_hash,
            i.nonce,
            self.shard_state.len() as u64,
        ] {
            w.put_u64(v);
        }
        for &id in &self.env_ids {
            w.put_u32(id);
        }
        let t = &self.batch.transitions;
        w.put_f32s(&t.observations);
        w.put_f64s(&t.positions);
        w.put_u16s(&t.assignments);
        w.put_f32s(&t.continuous);
        w.put_f32s(&t.log_probs);
        w.put_u64s(&t.start_masks);
        w.put_f32s(&t.rewards);
        w.put_bytes(&t.dones);
        w.put_f32s(&self.batch.next_observations);
        w.put_f64s(&self.batch.next_positions);
        for e in &self.batch.episodes {
            encode_episode(e, w);
        }
        w.put_bytes(&self.shard_state);
    }
}

fn encode_episode(e: &EpisodeRecord, w: &mut PayloadWriter<'_>) {
    let m = &e.metrics;
    w.put_u32(e.env_id);
    w.put_u32(m.slots as u32);
    w.put_u64(e.episode);
    for v in m.reals() {
        w.put_f64(v);
    }
    for v in m.counts() {
        w.put_u64(v);
    }
}

/// A validated fragment payload, borrowed from the transport's buffer.
#[derive(Debug, Clone, Copy)]
pub struct FragmentView<'a> {
    /// Who collected it (actor, sequence) and with which weights (epoch, version, config hash).
    pub info: FragmentInfo,
    /// E envs × S steps of the scenario's dimensions.
    pub shape: FragmentShape,
    num_episodes: usize,
    env_ids: &'a [u8],
    observations: &'a [u8],
    positions: &'a [u8],
    assignments: &'a [u8],
    continuous: &'a [u8],
    log_probs: &'a [u8],
    start_masks: &'a [u8],
    rewards: &'a [u8],
    dones: &'a [u8],
    next_observations: &'a [u8],
    next_positions: &'a [u8],
    episodes: &'a [u8],
    shard_state: &'a [u8],
}

/// The header's counts that follow from the dimensions (C, W) must be theirs, and the shard
/// state within [`MAX_SHARD_STATE_LEN`].
fn check_derived_counts(
    dims: &Dims,
    continuous_len: u32,
    mask_words: u32,
    shard_state_len: u64,
) -> Result<(), DecodeError> {
    if continuous_len as usize != dims.continuous_len() {
        return Err(DecodeError::Layout(format!(
            "fragment declares {continuous_len} continuous values per agent for N = {}, expected {}",
            dims.num_subcarriers,
            dims.continuous_len()
        )));
    }
    if mask_words as usize != dims.mask_words() {
        return Err(DecodeError::Layout(format!(
            "fragment declares {mask_words} mask words for K = {}, expected {}",
            dims.num_users,
            dims.mask_words()
        )));
    }
    if shard_state_len > MAX_SHARD_STATE_LEN as u64 {
        return Err(DecodeError::Layout(format!(
            "fragment declares {shard_state_len} bytes of shard state, at most {MAX_SHARD_STATE_LEN}"
        )));
    }
    Ok(())
}

/// A column of f32: checksum and finiteness in one pass.
fn f32_column(scan: &mut Scan, bytes: &[u8], column: &'static str) -> Option<DecodeError> {
    (!scan.check(bytes, 4, all_finite_f32)).then_some(DecodeError::NonFinite { column })
}

/// A column of f64: checksum and finiteness in one pass.
fn f64_column(scan: &mut Scan, bytes: &[u8], column: &'static str) -> Option<DecodeError> {
    (!scan.check(bytes, 8, all_finite_f64)).then_some(DecodeError::NonFinite { column })
}

/// The done flags: each 0 or 1.
fn scan_dones(scan: &mut Scan, bytes: &[u8]) -> Option<DecodeError> {
    (!scan.check(bytes, 1, |b| b.iter().all(|&d| d <= 1))).then(|| DecodeError::OutOfRange {
        column: "dones",
        detail: "a flag other than 0 or 1".into(),
    })
}

fn truncated(_: crate::wire::Truncated) -> DecodeError {
    DecodeError::Truncated { what: "fragment" }
}

impl<'a> FragmentView<'a> {
    /// Parses and validates a fragment payload whose CRC-32 should be `checksum`: sizes
    /// consistent with the declared shape, all floats finite, choices and flags in range, the
    /// config hash equal to `config_hash`. The checksum and the values are checked in one pass
    /// over memory; a corrupted payload always reports [`DecodeError::ChecksumMismatch`].
    pub fn parse(payload: &'a [u8], checksum: u32, config_hash: u64) -> Result<Self, DecodeError> {
        let view =
            Self::layout(payload, config_hash).map_err(|e| checksum_or(payload, checksum, e))?;
        let mut scan = Scan::new();
        let value_error = view.scan(&payload[..FRAGMENT_META_LEN], &mut scan);
        let actual = scan.checksum();
        if actual != checksum {
            return Err(DecodeError::ChecksumMismatch {
                expected: checksum,
                actual,
            });
        }
        match value_error {
            Some(e) => Err(e),
            None => Ok(view),
        }
    }

    /// Reads the fixed part and slices the columns, checking sizes.
    fn layout(payload: &'a [u8], config_hash: u64) -> Result<Self, DecodeError> {
        let mut r = Reader::new(payload);
        let mut u = [0u32; 10];
        for v in &mut u {
            *v = r.u32().map_err(truncated)?;
        }
        let [actor_id, num_envs, num_steps, observation_len, num_uavs, num_subcarriers, num_users, continuous_len, mask_words, num_episodes] =
            u;
        let info = FragmentInfo {
            actor_id,
            learner_epoch: r.u64().map_err(truncated)?,
            policy_version: r.u64().map_err(truncated)?,
            sequence: r.u64().map_err(truncated)?,
            config_hash: r.u64().map_err(truncated)?,
            nonce: r.u64().map_err(truncated)?,
        };
        let shard_state_len = r.u64().map_err(truncated)?;
        if info.config_hash != config_hash {
            return Err(DecodeError::ConfigMismatch {
                expected: config_hash,
                actual: info.config_hash,
            });
        }
        let dims = Dims {
            num_uavs: num_uavs as usize,
            num_subcarriers: num_subcarriers as usize,
            num_users: num_users as usize,
            observation_len: observation_len as usize,
        };
        let shape = FragmentShape {
            num_envs: num_envs as usize,
            num_steps: num_steps as usize,
            dims,
        };
        check_derived_counts(&dims, continuous_len, mask_words, shard_state_len)?;
        let num_episodes = num_episodes as usize;
        let shard_state_len = shard_state_len as usize;
        let expected = shape
            .payload_len(num_episodes, shard_state_len)
            .ok_or_else(|| DecodeError::Layout("fragment dimensions overflow".into()))?;
        if expected != payload.len() {
            return Err(DecodeError::Layout(format!(
                "fragment of shape {shape:?} with {num_episodes} episodes needs {expected} bytes, payload has {}",
                payload.len()
            )));
        }
        let c = ColumnLens::of(&dims, shape.rows()).expect("payload_len succeeded");
        let mut take = |n: usize| r.take(n).map_err(truncated);
        Ok(Self {
            info,
            shape,
            num_episodes,
            env_ids: take(shape.num_envs * 4)?,
            observations: take(c.observations * 4)?,
            positions: take(c.positions * 8)?,
            assignments: take(c.assignments * 2)?,
            continuous: take(c.continuous * 4)?,
            log_probs: take(c.log_probs * 4)?,
            start_masks: take(c.start_masks * 8)?,
            rewards: take(c.rewards * 4)?,
            dones: take(c.dones)?,
            next_observations: take(shape.num_envs * dims.stored_observation_len() * 4)?,
            next_positions: take(shape.num_envs * dims.positions_len() * 8)?,
            episodes: take(num_episodes * EPISODE_RECORD_LEN)?,
            shard_state: take(shard_state_len)?,
        })
    }

    /// Feeds every byte, in payload order, to `scan` and checks the values on the way; returns
    /// the first value error.
    fn scan(&self, meta: &[u8], scan: &mut Scan) -> Option<DecodeError> {
        scan.skip(meta);
        scan.skip(self.env_ids);
        // Every check runs (the checksum needs every byte); the first error is the one kept.
        let column_errors = [
            f32_column(scan, self.observations, "observations"),
            f64_column(scan, self.positions, "positions"),
            self.scan_choices(scan),
            f32_column(scan, self.continuous, "continuous"),
            f32_column(scan, self.log_probs, "log_probs"),
            self.scan_start_masks(scan),
            f32_column(scan, self.rewards, "rewards"),
            scan_dones(scan, self.dones),
            f32_column(scan, self.next_observations, "next_observations"),
            f64_column(scan, self.next_positions, "next_positions"),
        ];
        scan.skip(self.episodes);
        scan.skip(self.shard_state);
        column_errors
            .into_iter()
            .flatten()
            .chain(self.check_eq33())
            .chain(self.episodes_error())
            .next()
    }

    /// The assignment column: every choice at most K (K = idle).
    fn scan_choices(&self, scan: &mut Scan) -> Option<DecodeError> {
        let k = self.shape.dims.num_users as u32;
        let choices_ok = |b: &[u8]| {
            b.chunks_exact(2)
                .all(|c| u32::from(u16::from_le_bytes([c[0], c[1]])) <= k)
        };
        (!scan.check(self.assignments, 2, choices_ok)).then(|| DecodeError::OutOfRange {
            column: "assignments",
            detail: format!("a choice above K = {k} (K = idle)"),
        })
    }

    /// The start masks: no bit at or above K (it would name a GU that does not exist).
    fn scan_start_masks(&self, scan: &mut Scan) -> Option<DecodeError> {
        let k = self.shape.dims.num_users as u32;
        let words = self.shape.dims.mask_words();
        let tail_bits = k % 64;
        let mut word_index = 0usize;
        let masks_ok = |b: &[u8]| {
            let mut ok = true;
            for w in b.chunks_exact(8) {
                let last = word_index % words == words - 1;
                word_index += 1;
                if last
                    && tail_bits != 0
                    && u64::from_le_bytes(w.try_into().expect("8 bytes")) >> tail_bits != 0
                {
                    ok = false;
                }
            }
            ok
        };
        (!scan.check(self.start_masks, 8, masks_ok)).then(|| DecodeError::OutOfRange {
            column: "start_masks",
            detail: format!("bits at or above K = {k} set"),
        })
    }

    /// A finished episode whose metrics are not all finite, as an error.
    fn episodes_error(&self) -> Option<DecodeError> {
        (0..self.num_episodes)
            .any(|e| {
                self.episode(e)
                    .metrics
                    .reals()
                    .iter()
                    .any(|v| !v.is_finite())
            })
            .then_some(DecodeError::NonFinite { column: "episodes" })
    }

    /// The first row whose choices break eq. 33 (a GU taken twice in the slot, or one its
    /// start mask already holds), as an error; none if every row keeps it. Choices above K
    /// are left to the range check.
    fn check_eq33(&self) -> Option<DecodeError> {
        let dims = &self.shape.dims;
        let (words, heads) = (dims.mask_words(), dims.heads());
        if words == 0 || heads == 0 {
            return None;
        }
        let mut mask = AssignmentMask::new(dims.num_users);
        let mut start = vec![0u64; words];
        let rows = self
            .start_masks
            .chunks_exact(8 * words)
            .zip(self.assignments.chunks_exact(2 * heads));
        for (row, (start_bytes, choices)) in rows.enumerate() {
            for (word, bytes) in start.iter_mut().zip(start_bytes.chunks_exact(8)) {
                *word = u64::from_le_bytes(bytes.try_into().expect("8 bytes"));
            }
            mask.set_taken_bits(&start);
            for (head, c) in choices.chunks_exact(2).enumerate() {
                let user = usize::from(u16::from_le_bytes([c[0], c[1]]));
                // Idle (K) and choices above it are no GU: `choose` answers NoSuchUser and
                // leaves the mask, and the range check reports those above K.
                if let Err(MaskError::AlreadyTaken { user }) = mask.choose(Some(user)) {
                    let (m, n) = (head / dims.num_subcarriers, head % dims.num_subcarriers);
                    return Some(DecodeError::OutOfRange {
                        column: "assignments",
                        detail: format!(
                            "row {row}: UAV {m}, subcarrier {n} chooses GU {user}, already taken \
                             in its slot (eq. 33)"
                        ),
                    });
                }
            }
        }
        None
    }

    /// The shard state it carries (empty if none; see [`Fragment::shard_state`]).
    pub fn shard_state(&self) -> &'a [u8] {
        self.shard_state
    }

    /// The number of finished episodes.
    pub fn num_episodes(&self) -> usize {
        self.num_episodes
    }

    /// Finished episode `i` (< [`FragmentView::num_episodes`]).
    pub fn episode(&self, i: usize) -> EpisodeRecord {
        let bytes = &self.episodes[i * EPISODE_RECORD_LEN..(i + 1) * EPISODE_RECORD_LEN];
        read_episode(&mut Reader::new(bytes)).expect("record length checked in parse")
    }

    /// Copies the rows of stored observations into `out`.
    pub fn copy_observations(&self, out: &mut [f32]) {
        copy_f32s(self.observations, out);
    }

    /// Copies everything into an owned [`Fragment`].
    pub fn to_fragment(&self) -> Fragment {
        let f32_col = |bytes: &[u8]| {
            let mut v = vec![0.0f32; bytes.len() / 4];
            copy_f32s(bytes, &mut v);
            v
        };
        let f64_col = |bytes: &[u8]| -> Vec<f64> {
            bytes
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
                .collect()
        };
        let mut observations = Observations::zeros(self.observations.len() / 4);
        copy_f32s(self.observations, &mut observations);
        let transitions = Transitions {
            observations,
            assignments: self
                .assignments
                .chunks_exact(2)
                .map(|c| u16::from_le_bytes([c[0], c[1]]))
                .collect(),
            continuous: f32_col(self.continuous),
            log_probs: f32_col(self.log_probs),
            positions: f64_col(self.positions),
            start_masks: self
                .start_masks
                .chunks_exact(8)
                .map(|c| u64::from_le_bytes(c.try_into().expect("8")))
                .collect(),
            rewards: f32_col(self.rewards),
            dones: self.dones.to_vec(),
        };
        Fragment {
            info: self.info,
            dims: self.shape.dims,
            env_ids: self
                .env_ids
                .chunks_exact(4)
                .map(|c| u32::from_le_bytes(c.try_into().expect("4")))
                .collect(),
            batch: Batch {
                num_envs: self.shape.num_envs,
                transitions,
                next_observations: f32_col(self.next_observations),
                next_positions: f64_col(self.next_positions),
                episodes: (0..self.num_episodes).map(|i| self.episode(i)).collect(),
            },
            shard_state: self.shard_state.to_vec(),
        }
    }
}

fn read_episode(r: &mut Reader<'_>) -> Result<EpisodeRecord, crate::wire::Truncated> {
    let env_id = r.u32()?;
    let slots = r.u32()? as usize;
    let episode = r.u64()?;
    let mut reals = [0.0; EPISODE_REALS];
    for v in &mut reals {
        *v = f64::from_bits(r.u64()?);
    }
    let mut counts = [0u64; EPISODE_COUNTS];
    for v in &mut counts {
        *v = r.u64()?;
    }
    Ok(EpisodeRecord {
        env_id,
        episode,
        metrics: EpisodeMetrics::from_parts(slots, reals, counts),
    })
}
