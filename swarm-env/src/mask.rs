//! The action mask of eq. 33–34: which GUs may still be assigned in the current slot.
//!
//! Assignments are made sequentially over (UAV m, subcarrier n) in index order. A GU already
//! taken by any (m', n') earlier in the slot is masked out (eq. 17e–f: a GU is served at most
//! once in the whole swarm per slot); idle is always allowed. The policy samples with it, the
//! environment validates with it, and the masks are stored as bitsets with each transition.

/// Availability of the K GUs during the sequential assignment of one slot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssignmentMask {
    num_users: usize,
    /// Bit k set = GU k already taken in this slot.
    taken: Vec<u64>,
}

/// Why an assignment choice is not allowed by the mask.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MaskError {
    /// The GU index is not below K.
    #[error("GU {user} does not exist (K = {num_users})")]
    NoSuchUser {
        /// The index given.
        user: usize,
        /// K.
        num_users: usize,
    },
    /// The GU was already assigned in this slot.
    #[error("GU {user} is already served in this slot")]
    AlreadyTaken {
        /// The GU.
        user: usize,
    },
}

impl AssignmentMask {
    /// Number of u64 words of a mask over `num_users` GUs.
    pub fn words_for(num_users: usize) -> usize {
        num_users.div_ceil(64)
    }

    /// A fresh mask for a slot: every GU available.
    pub fn new(num_users: usize) -> Self {
        Self {
            num_users,
            taken: vec![0; Self::words_for(num_users)],
        }
    }

    /// Makes every GU available again (start of a new slot).
    pub fn clear(&mut self) {
        self.taken.fill(0);
    }

    /// K.
    pub fn num_users(&self) -> usize {
        self.num_users
    }

    /// Whether GU `user` may still be chosen.
    #[inline]
    pub fn is_available(&self, user: usize) -> bool {
        user < self.num_users && self.taken[user / 64] & (1 << (user % 64)) == 0
    }

    /// Whether the choice `option` (a GU or idle = `None`) is allowed now.
    #[inline]
    pub fn allows(&self, option: Option<usize>) -> bool {
        option.is_none_or(|user| self.is_available(user))
    }

    /// Records the choice `option`; idle never changes the mask.
    pub fn choose(&mut self, option: Option<usize>) -> Result<(), MaskError> {
        let Some(user) = option else { return Ok(()) };
        if user >= self.num_users {
            return Err(MaskError::NoSuchUser {
                user,
                num_users: self.num_users,
            });
        }
        if !self.is_available(user) {
            return Err(MaskError::AlreadyTaken { user });
        }
        self.taken[user / 64] |= 1 << (user % 64);
        Ok(())
    }

    /// Number of GUs still available (idle not counted).
    pub fn available_count(&self) -> usize {
        self.num_users
            - self
                .taken
                .iter()
                .map(|w| w.count_ones() as usize)
                .sum::<usize>()
    }

    /// The GUs still available, in index order.
    pub fn available(&self) -> impl Iterator<Item = usize> + '_ {
        (0..self.num_users).filter(|&k| self.is_available(k))
    }

    /// The allowed options as K + 1 flags, the last being idle (always `true`): the layout of
    /// the policy's assignment logits.
    pub fn write_allowed(&self, out: &mut [bool]) {
        assert_eq!(
            out.len(),
            self.num_users + 1,
            "mask row needs K + 1 entries"
        );
        for (k, slot) in out[..self.num_users].iter_mut().enumerate() {
            *slot = self.is_available(k);
        }
        out[self.num_users] = true;
    }

    /// The taken-GU bitset (bit k of word k/64 = GU k taken), for storing with a transition.
    pub fn taken_bits(&self) -> &[u64] {
        &self.taken
    }

    /// Takes exactly the GUs of a stored bitset ([`Self::taken_bits`] of a mask over as many
    /// GUs): replaying a stored slot from its start. Panics on another word count.
    pub fn set_taken_bits(&mut self, bits: &[u64]) {
        self.taken.copy_from_slice(bits);
    }
}

/// Checks a whole slot's assignment (row-major M × N, `None` = idle) against eq. 17e–f by
/// replaying it through the mask in (m, n) order. On failure, returns the (m, n) at fault.
pub fn check_assignment(
    assignment: impl IntoIterator<Item = Option<usize>>,
    num_users: usize,
    num_subcarriers: usize,
) -> Result<(), (usize, usize, MaskError)> {
    let mut mask = AssignmentMask::new(num_users);
    for (i, option) in assignment.into_iter().enumerate() {
        mask.choose(option)
            .map_err(|e| (i / num_subcarriers, i % num_subcarriers, e))?;
    }
    Ok(())
}
