//! Little-endian writing into (possibly uninitialised) buffers and bounds-checked reading.
//!
//! The send path writes columns straight into the transport's loaned buffer through
//! [`PayloadWriter`]; nothing is serialised into an intermediate buffer first.

use std::mem::MaybeUninit;

/// Sequential little-endian writer over a buffer of exactly the payload's size.
///
/// Every byte must be written once; [`PayloadWriter::finish`] checks that the whole buffer was
/// filled, which is what makes the buffer initialised.
pub struct PayloadWriter<'a> {
    buf: &'a mut [MaybeUninit<u8>],
    pos: usize,
    // The CRC is computed from the source bytes as they are written, which are in cache,
    // instead of re-reading the (shared, cold) destination afterwards.
    crc: crc32fast::Hasher,
}

impl<'a> PayloadWriter<'a> {
    /// A writer at the start of `buf`.
    pub fn new(buf: &'a mut [MaybeUninit<u8>]) -> Self {
        Self {
            buf,
            pos: 0,
            crc: crc32fast::Hasher::new(),
        }
    }

    /// A writer over an initialised buffer.
    pub fn over_init(buf: &'a mut [u8]) -> Self {
        // SAFETY: `u8` and `MaybeUninit<u8>` have the same layout, and the writer only ever
        // stores initialised bytes, so the slice stays initialised.
        let buf = unsafe { &mut *(buf as *mut [u8] as *mut [MaybeUninit<u8>]) };
        Self::new(buf)
    }

    /// Bytes written so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Appends raw bytes. Panics past the end: the caller sized the buffer from the same
    /// layout, so overrunning it is a bug in this crate, not bad input.
    #[inline]
    pub fn put_bytes(&mut self, bytes: &[u8]) {
        let end = self.pos + bytes.len();
        assert!(
            end <= self.buf.len(),
            "payload writer overrun: {end} > {}",
            self.buf.len()
        );
        // SAFETY: the range is in bounds (checked above), source and destination do not
        // overlap (the source is borrowed immutably while `self.buf` is borrowed mutably), and
        // `MaybeUninit<u8>` has the layout of `u8`.
        unsafe {
            std::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                self.buf.as_mut_ptr().add(self.pos).cast::<u8>(),
                bytes.len(),
            );
        }
        self.pos = end;
        self.crc.update(bytes);
    }

    /// Appends a `u8`.
    pub fn put_u8(&mut self, v: u8) {
        self.put_bytes(&[v]);
    }

    /// Appends a `u16`.
    pub fn put_u16(&mut self, v: u16) {
        self.put_bytes(&v.to_le_bytes());
    }

    /// Appends a `u32`.
    pub fn put_u32(&mut self, v: u32) {
        self.put_bytes(&v.to_le_bytes());
    }

    /// Appends a `u64`.
    pub fn put_u64(&mut self, v: u64) {
        self.put_bytes(&v.to_le_bytes());
    }

    /// Appends an `f64`.
    pub fn put_f64(&mut self, v: f64) {
        self.put_bytes(&v.to_le_bytes());
    }

    /// Appends a column of `f32` as little-endian (one memcpy on little-endian hosts).
    pub fn put_f32s(&mut self, values: &[f32]) {
        self.put_numbers(values, f32::to_le_bytes);
    }

    /// Appends a column of `u16`.
    pub fn put_u16s(&mut self, values: &[u16]) {
        self.put_numbers(values, u16::to_le_bytes);
    }

    /// Appends a column of `u64`.
    pub fn put_u64s(&mut self, values: &[u64]) {
        self.put_numbers(values, u64::to_le_bytes);
    }

    /// Appends a column of `f64`.
    pub fn put_f64s(&mut self, values: &[f64]) {
        self.put_numbers(values, f64::to_le_bytes);
    }

    /// Appends plain numbers (only `f32`, `f64`, `u16`, `u64` are passed: no padding, every byte
    /// initialised) as little-endian: their bytes as they are on a little-endian host.
    fn put_numbers<T: Copy, const N: usize>(&mut self, values: &[T], to_le: fn(T) -> [u8; N]) {
        if cfg!(target_endian = "little") {
            // SAFETY: T is one of f32/u16/u64 (private fn, callers above): no padding, so the
            // byte view of the slice is fully initialised and exactly its size.
            let bytes = unsafe {
                std::slice::from_raw_parts(
                    values.as_ptr().cast::<u8>(),
                    std::mem::size_of_val(values),
                )
            };
            self.put_bytes(bytes);
        } else {
            for &v in values {
                self.put_bytes(&to_le(v));
            }
        }
    }

    /// Checks that the buffer is full and returns it as initialised bytes, with the CRC-32 of
    /// everything written.
    pub fn finish(self) -> (&'a mut [u8], u32) {
        assert_eq!(
            self.pos,
            self.buf.len(),
            "payload writer left {} bytes unwritten",
            self.buf.len() - self.pos
        );
        // SAFETY: every byte in `0..len` was written exactly once by `put_bytes` (positions
        // advance monotonically from 0 and `pos == len`), so the whole slice is initialised.
        let bytes = unsafe { &mut *(self.buf as *mut [MaybeUninit<u8>] as *mut [u8]) };
        (bytes, self.crc.finalize())
    }
}

/// The payload ended before a field did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truncated;

/// Sequential little-endian reader with bounds checks.
pub struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    /// A reader over `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }

    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.bytes.len()
    }

    /// The next `n` bytes.
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], Truncated> {
        if n > self.bytes.len() {
            return Err(Truncated);
        }
        let (head, tail) = self.bytes.split_at(n);
        self.bytes = tail;
        Ok(head)
    }

    /// The next `u32`.
    pub fn u32(&mut self) -> Result<u32, Truncated> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    /// The next `u64`.
    pub fn u64(&mut self) -> Result<u64, Truncated> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
}

/// Iterates the little-endian `f32`s of `bytes` (length a multiple of 4).
pub fn f32s(bytes: &[u8]) -> impl ExactSizeIterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
}

/// Copies the little-endian `f32`s of `bytes` into `out` (one memcpy on little-endian hosts).
pub fn copy_f32s(bytes: &[u8], out: &mut [f32]) {
    assert_eq!(bytes.len(), out.len() * 4, "f32 column length");
    #[cfg(target_endian = "little")]
    // SAFETY: `out` is exactly `bytes.len()` bytes long, every bit pattern is a valid `f32`,
    // and the regions cannot overlap (one is borrowed shared, the other exclusively).
    unsafe {
        std::ptr::copy_nonoverlapping(bytes.as_ptr(), out.as_mut_ptr().cast::<u8>(), bytes.len());
    }
    #[cfg(not(target_endian = "little"))]
    for (o, v) in out.iter_mut().zip(f32s(bytes)) {
        *o = v;
    }
}

/// Whether every little-endian `f32` of `bytes` (length a multiple of 4) is finite.
pub fn all_finite_f32(bytes: &[u8]) -> bool {
    // An f32 is not finite exactly when its exponent bits are all ones. A branch-free OR (no
    // early exit) over aligned words lets the compiler vectorise the loop.
    const EXP: u32 = 0x7f80_0000;
    let bad_unaligned = |b: &[u8]| {
        b.chunks_exact(4)
            .any(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) & EXP == EXP)
    };
    // SAFETY: every bit pattern is a valid u32; `align_to` only hands out the aligned middle.
    let (head, words, tail) = unsafe { bytes.align_to::<u32>() };
    if head.len() % 4 != 0 {
        // Not 4-aligned relative to the value grid: take the slow path for all of it.
        return !bad_unaligned(bytes);
    }
    // v = (bits & EXP) ^ EXP is 0 exactly for non-finite values and otherwise at least 2^23
    // and below 2^31, so (v − 1) >> 31 is 1 exactly for non-finite values: pure integer
    // arithmetic, which SSE2 vectorises.
    let mut bad = 0u32;
    for &w in words {
        let v = (u32::from_le(w) & EXP) ^ EXP;
        bad |= v.wrapping_sub(1) >> 31;
    }
    bad == 0 && !bad_unaligned(head) && !bad_unaligned(tail)
}

/// Whether every little-endian `f64` of `bytes` (length a multiple of 8) is finite.
pub fn all_finite_f64(bytes: &[u8]) -> bool {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    bytes
        .chunks_exact(8)
        .all(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")) & EXP != EXP)
}

/// Bytes checked per step of a fused checksum-and-validate pass: small enough to stay in L1
/// between the two reads of each block.
pub const SCAN_BLOCK: usize = 16 * 1024;

/// CRC-32 and validation of a received payload in one pass over memory.
pub struct Scan {
    crc: crc32fast::Hasher,
}

impl Default for Scan {
    fn default() -> Self {
        Self::new()
    }
}

impl Scan {
    /// A scan at the start of a payload.
    pub fn new() -> Self {
        Self {
            crc: crc32fast::Hasher::new(),
        }
    }

    /// Feeds `bytes` to the checksum without checking values.
    pub fn skip(&mut self, bytes: &[u8]) {
        self.crc.update(bytes);
    }

    /// Feeds `bytes` to the checksum block by block, calling `check` on each block while it is
    /// in cache; returns whether every block passed. `bytes` is split on multiples of `unit`.
    pub fn check(
        &mut self,
        bytes: &[u8],
        unit: usize,
        mut check: impl FnMut(&[u8]) -> bool,
    ) -> bool {
        let block = SCAN_BLOCK - SCAN_BLOCK % unit;
        let mut ok = true;
        for chunk in bytes.chunks(block) {
            self.crc.update(chunk);
            ok &= check(chunk);
        }
        ok
    }

    /// The CRC-32 of everything fed.
    pub fn checksum(self) -> u32 {
        self.crc.finalize()
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn naive_all_finite(bytes: &[u8]) -> bool {
        f32s(bytes).all(f32::is_finite)
    }

    proptest! {
        /// The vectorised scan agrees with the obvious one, at any alignment, with NaN, ±∞,
        /// subnormals and ordinary values mixed in.
        #[test]
        fn finite_scan_matches_naive(
            offset in 0usize..4,
            values in proptest::collection::vec(
                prop_oneof![
                    any::<f32>(),
                    Just(f32::NAN),
                    Just(f32::INFINITY),
                    Just(f32::NEG_INFINITY),
                    Just(f32::MIN_POSITIVE / 2.0),
                    Just(-0.0f32),
                ],
                0..300,
            ),
        ) {
            let mut bytes = vec![0u8; offset];
            for v in &values {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
            let column = &bytes[offset..];
            prop_assert_eq!(all_finite_f32(column), naive_all_finite(column));
        }
    }

    #[test]
    fn writer_checksum_equals_checksum_of_the_bytes() {
        let mut buf = vec![MaybeUninit::uninit(); 4 + 8 + 3 * 4];
        let mut w = PayloadWriter::new(&mut buf);
        w.put_u32(7);
        w.put_u64(u64::MAX);
        w.put_f32s(&[1.0, f32::MIN, -0.0]);
        let (bytes, crc) = w.finish();
        assert_eq!(crc, crate::header::checksum(bytes));
        assert_eq!(&bytes[..4], &7u32.to_le_bytes());
    }

    #[test]
    #[should_panic(expected = "unwritten")]
    fn an_unfilled_buffer_is_a_bug_caught_at_finish() {
        let mut buf = vec![MaybeUninit::uninit(); 8];
        let mut w = PayloadWriter::new(&mut buf);
        w.put_u32(1);
        let _ = w.finish();
    }
}
