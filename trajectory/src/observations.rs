//! The observation column, stored so that the update's tensor can be a view of it.

use std::fmt;
use std::ops::{Deref, DerefMut};

/// The alignment of libtorch's own CPU tensors (c10's `gAlignment`). The update views the
/// rollout's observations as a tensor in place; at the alignment of a tensor libtorch would
/// have allocated, its matrix kernels take the same paths and round the same way (MKL's
/// results may depend on the alignment of their inputs).
pub const ALIGNMENT_BYTES: usize = 64;

const PER_BLOCK: usize = ALIGNMENT_BYTES / std::mem::size_of::<f32>();

#[derive(Clone, Copy, Default)]
#[repr(C, align(64))]
struct Block([f32; PER_BLOCK]);

const _: () = assert!(std::mem::size_of::<Block>() == ALIGNMENT_BYTES);
const _: () = assert!(std::mem::align_of::<Block>() == ALIGNMENT_BYTES);

/// rows × D observation values, contiguous, starting on an [`ALIGNMENT_BYTES`] boundary: a
/// growable `[f32]` (it dereferences to one) whose first value is aligned like a libtorch
/// tensor's.
#[derive(Clone, Default)]
pub struct Observations {
    /// Whole blocks; the values past `len` are unused.
    blocks: Vec<Block>,
    len: usize,
}

impl Observations {
    /// An empty column with room for `values` values.
    pub fn with_capacity(values: usize) -> Self {
        Self {
            blocks: Vec::with_capacity(values.div_ceil(PER_BLOCK)),
            len: 0,
        }
    }

    /// `len` zeros (to be overwritten in place, e.g. by a decoder).
    pub fn zeros(len: usize) -> Self {
        let mut column = Self::with_capacity(len);
        column.grow_to(len);
        column
    }

    /// The values, as a slice.
    pub fn as_slice(&self) -> &[f32] {
        // SAFETY: `blocks` holds `blocks.len() * PER_BLOCK` initialised f32s in one
        // allocation (`Block` is `repr(C)` over `[f32; PER_BLOCK]`, no padding: size checked
        // above), and `len` never exceeds that.
        unsafe { std::slice::from_raw_parts(self.blocks.as_ptr().cast::<f32>(), self.len) }
    }

    /// The values, as a mutable slice.
    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        // SAFETY: as in `as_slice`, with the unique borrow of `self`.
        unsafe { std::slice::from_raw_parts_mut(self.blocks.as_mut_ptr().cast::<f32>(), self.len) }
    }

    /// Empties the column, keeping its capacity.
    pub fn clear(&mut self) {
        self.blocks.clear();
        self.len = 0;
    }

    /// Appends `values`.
    pub fn extend_from_slice(&mut self, values: &[f32]) {
        let start = self.len;
        self.grow_to(start + values.len());
        self.as_mut_slice()[start..].copy_from_slice(values);
    }

    /// Appends one value.
    pub fn push(&mut self, value: f32) {
        let i = self.len;
        if i == self.blocks.len() * PER_BLOCK {
            self.blocks.push(Block::default());
        }
        self.blocks[i / PER_BLOCK].0[i % PER_BLOCK] = value;
        self.len += 1;
    }

    /// Grows to `len` (≥ the current length) values, the new ones zero.
    fn grow_to(&mut self, len: usize) {
        self.blocks
            .resize(len.div_ceil(PER_BLOCK), Block::default());
        self.len = len;
    }
}

impl Deref for Observations {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        self.as_slice()
    }
}

impl DerefMut for Observations {
    fn deref_mut(&mut self) -> &mut [f32] {
        self.as_mut_slice()
    }
}

impl Extend<f32> for Observations {
    fn extend<I: IntoIterator<Item = f32>>(&mut self, values: I) {
        let values = values.into_iter();
        let wanted = (self.len + values.size_hint().0).div_ceil(PER_BLOCK);
        self.blocks
            .reserve(wanted.saturating_sub(self.blocks.len()));
        for v in values {
            self.push(v);
        }
    }
}

impl FromIterator<f32> for Observations {
    fn from_iter<I: IntoIterator<Item = f32>>(values: I) -> Self {
        let mut column = Self::default();
        column.extend(values);
        column
    }
}

impl From<&[f32]> for Observations {
    fn from(values: &[f32]) -> Self {
        let mut column = Self::with_capacity(values.len());
        column.extend_from_slice(values);
        column
    }
}

impl From<Vec<f32>> for Observations {
    /// Copies `values` (a `Vec`'s allocation is not aligned for a tensor).
    fn from(values: Vec<f32>) -> Self {
        Self::from(values.as_slice())
    }
}

impl PartialEq for Observations {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<const N: usize> PartialEq<[f32; N]> for Observations {
    fn eq(&self, other: &[f32; N]) -> bool {
        self.as_slice() == other
    }
}

impl PartialEq<Observations> for Vec<f32> {
    fn eq(&self, other: &Observations) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl fmt::Debug for Observations {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_slice().fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn aligned(column: &Observations) -> bool {
        (column.as_ptr() as usize).is_multiple_of(ALIGNMENT_BYTES)
    }

    #[test]
    fn it_holds_what_was_appended_at_any_length_and_stays_aligned() {
        let mut column = Observations::default();
        let mut expected = Vec::new();
        // Lengths that end inside, at and past block boundaries.
        for (i, n) in [1usize, 15, 16, 17, 3, 40, 0, 100].into_iter().enumerate() {
            let values: Vec<f32> = (0..n).map(|j| (i * 1000 + j) as f32).collect();
            if i % 2 == 0 {
                column.extend_from_slice(&values);
            } else {
                column.extend(values.iter().copied());
            }
            expected.extend_from_slice(&values);
            assert_eq!(column.as_slice(), expected.as_slice());
            assert!(aligned(&column), "after {n} more values");
        }
        assert_eq!(column.len(), 1 + 15 + 16 + 17 + 3 + 40 + 100);
    }

    #[test]
    fn an_iterator_without_a_length_is_still_taken_whole() {
        // `filter` reports a lower bound of 0.
        let column: Observations = (0..50)
            .map(|i| i as f32)
            .filter(|v| v % 3.0 == 0.0)
            .collect();
        let expected: Vec<f32> = (0..50)
            .map(|i| i as f32)
            .filter(|v| v % 3.0 == 0.0)
            .collect();
        assert_eq!(column.as_slice(), expected.as_slice());
    }

    #[test]
    fn clearing_keeps_capacity() {
        let mut column = Observations::from(&[7.0f32; 40][..]);
        let capacity = column.blocks.capacity();
        column.clear();
        assert!(column.is_empty());
        column.extend_from_slice(&[1.0, 2.0]);
        assert_eq!(column, [1.0, 2.0]);
        assert_eq!(column.blocks.capacity(), capacity);
        assert!(aligned(&column));
    }

    #[test]
    fn zeros_are_writable_in_place() {
        let mut column = Observations::zeros(20);
        assert_eq!(column.len(), 20);
        column[19] = 3.5;
        assert_eq!(column[19], 3.5);
        assert!(column[..19].iter().all(|&v| v == 0.0));
        assert!(aligned(&column));
    }
}
