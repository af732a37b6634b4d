//! Rows of transitions in columns.

use std::ops::Range;

use crate::{Dims, Observations};

/// Transitions in eight columns, one row per (env, slot). Row r of every column is the same
/// transition; per-row widths come from [`Dims`]. Every column grows linearly in M + K.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Transitions {
    /// rows × [`Dims::stored_observation_len`] observations at decision time (all of each but
    /// the extras' M·K distances, [`crate::distances`]), aligned so that a tensor can view
    /// them.
    pub observations: Observations,
    /// rows × [`Dims::positions_len`] UAV and GU positions (m) the distances follow from;
    /// empty without the observation extras.
    pub positions: Vec<f64>,
    /// rows × M × N assignment choices, in (m, n) order; K = idle.
    pub assignments: Vec<u16>,
    /// rows × M × C raw continuous samples, before squashing into physical ranges.
    pub continuous: Vec<f32>,
    /// rows × M behaviour log-probs: the sum over one agent's branches.
    pub log_probs: Vec<f32>,
    /// rows × W taken-GU bitsets before the slot's first (m, n) choice (the GUs the fairness
    /// hold-back masks out; zero without it). The mask before each later choice follows from
    /// it and the choices before (eq. 33), so the update replays them when it recomputes
    /// log-probs (`mahppo::policy::allowed_mask`) instead of a transition storing M × N × W.
    pub start_masks: Vec<u64>,
    /// rows rewards r(t) = reward_scale · η(t).
    pub rewards: Vec<f32>,
    /// rows episode-end flags, 0 or 1: the episode ended with this transition.
    pub dones: Vec<u8>,
}

/// Element counts of every column for some number of rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColumnLens {
    /// rows × the stored observation length.
    pub observations: usize,
    /// rows × P.
    pub positions: usize,
    /// rows × M × N.
    pub assignments: usize,
    /// rows × M × C.
    pub continuous: usize,
    /// rows × M.
    pub log_probs: usize,
    /// rows × W.
    pub start_masks: usize,
    /// rows.
    pub rewards: usize,
    /// rows.
    pub dones: usize,
}

impl ColumnLens {
    /// The counts for `rows` rows of `dims`, or `None` if one overflows `usize` (a hostile
    /// header on the wire).
    pub fn of(dims: &Dims, rows: usize) -> Option<Self> {
        let heads = dims.num_uavs.checked_mul(dims.num_subcarriers)?;
        Some(Self {
            observations: rows.checked_mul(dims.stored_observation_len())?,
            positions: rows.checked_mul(dims.positions_len())?,
            assignments: rows.checked_mul(heads)?,
            continuous: rows
                .checked_mul(dims.num_uavs)?
                .checked_mul(dims.continuous_len())?,
            log_probs: rows.checked_mul(dims.num_uavs)?,
            start_masks: rows.checked_mul(dims.mask_words())?,
            rewards: rows,
            dones: rows,
        })
    }

    /// `(column name, count)` in column order.
    pub fn named(&self) -> [(&'static str, usize); 8] {
        [
            ("observations", self.observations),
            ("positions", self.positions),
            ("assignments", self.assignments),
            ("continuous", self.continuous),
            ("log_probs", self.log_probs),
            ("start_masks", self.start_masks),
            ("rewards", self.rewards),
            ("dones", self.dones),
        ]
    }
}

/// A column's length does not match the dimensions.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("column `{column}` has {actual} entries, its dimensions need {expected}")]
pub struct ColumnLengthError {
    /// The column.
    pub column: &'static str,
    /// Entries the dimensions need.
    pub expected: usize,
    /// Entries present.
    pub actual: usize,
}

impl Transitions {
    /// Empty columns with room for `rows` rows of `dims`.
    pub fn with_capacity(dims: &Dims, rows: usize) -> Self {
        let c = ColumnLens::of(dims, rows).expect("a buffer that fits in memory");
        Self {
            observations: Observations::with_capacity(c.observations),
            positions: Vec::with_capacity(c.positions),
            assignments: Vec::with_capacity(c.assignments),
            continuous: Vec::with_capacity(c.continuous),
            log_probs: Vec::with_capacity(c.log_probs),
            start_masks: Vec::with_capacity(c.start_masks),
            rewards: Vec::with_capacity(c.rewards),
            dones: Vec::with_capacity(c.dones),
        }
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether no row is held.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Empties every column, keeping the capacity.
    pub fn clear(&mut self) {
        self.observations.clear();
        self.positions.clear();
        self.assignments.clear();
        self.continuous.clear();
        self.log_probs.clear();
        self.start_masks.clear();
        self.rewards.clear();
        self.dones.clear();
    }

    /// Element counts of every column, in column order.
    pub fn lens(&self) -> [(&'static str, usize); 8] {
        [
            ("observations", self.observations.len()),
            ("positions", self.positions.len()),
            ("assignments", self.assignments.len()),
            ("continuous", self.continuous.len()),
            ("log_probs", self.log_probs.len()),
            ("start_masks", self.start_masks.len()),
            ("rewards", self.rewards.len()),
            ("dones", self.dones.len()),
        ]
    }

    /// Checks that every column holds exactly `rows` rows of `dims`.
    pub fn check(&self, dims: &Dims, rows: usize) -> Result<(), ColumnLengthError> {
        let expected = ColumnLens::of(dims, rows).ok_or(ColumnLengthError {
            column: "rows",
            expected: usize::MAX,
            actual: rows,
        })?;
        for ((column, want), (_, got)) in expected.named().into_iter().zip(self.lens()) {
            if want != got {
                return Err(ColumnLengthError {
                    column,
                    expected: want,
                    actual: got,
                });
            }
        }
        Ok(())
    }

    /// Appends rows `rows` of `from` (same `dims`), in order.
    pub fn extend_rows(&mut self, from: &Transitions, rows: Range<usize>, dims: &Dims) {
        let w = RowWidths::of(dims);
        let span = |width: usize| rows.start * width..rows.end * width;
        self.observations
            .extend_from_slice(&from.observations[span(w.observations)]);
        self.positions
            .extend_from_slice(&from.positions[span(w.positions)]);
        self.assignments
            .extend_from_slice(&from.assignments[span(w.assignments)]);
        self.continuous
            .extend_from_slice(&from.continuous[span(w.continuous)]);
        self.log_probs
            .extend_from_slice(&from.log_probs[span(w.log_probs)]);
        self.start_masks
            .extend_from_slice(&from.start_masks[span(w.start_masks)]);
        self.rewards.extend_from_slice(&from.rewards[rows.clone()]);
        self.dones.extend_from_slice(&from.dones[rows]);
    }

    /// Appends row `row` of `from`.
    pub fn push_row(&mut self, from: &Transitions, row: usize, dims: &Dims) {
        self.extend_rows(from, row..row + 1, dims);
    }

    /// The stored observation of row `row` ([`Dims::stored_observation_len`] values).
    pub fn observation(&self, row: usize, dims: &Dims) -> &[f32] {
        let d = dims.stored_observation_len();
        &self.observations[row * d..(row + 1) * d]
    }

    /// The positions stored with row `row` ([`Dims::positions_len`] values).
    pub fn positions(&self, row: usize, dims: &Dims) -> &[f64] {
        let p = dims.positions_len();
        &self.positions[row * p..(row + 1) * p]
    }
}

/// Elements of one row in every column.
struct RowWidths {
    observations: usize,
    positions: usize,
    assignments: usize,
    continuous: usize,
    log_probs: usize,
    start_masks: usize,
}

impl RowWidths {
    fn of(dims: &Dims) -> Self {
        Self {
            observations: dims.stored_observation_len(),
            positions: dims.positions_len(),
            assignments: dims.heads(),
            continuous: dims.num_uavs * dims.continuous_len(),
            log_probs: dims.num_uavs,
            start_masks: dims.mask_words(),
        }
    }
}
