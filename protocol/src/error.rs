//! Why a received message was rejected.

use std::fmt;

/// A message failed validation; it is dropped and counted by [`RejectReason`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// The first field is not [`crate::MAGIC`]: not a swarmrl message.
    #[error("bad magic {actual:#010x} (not a swarmrl message)")]
    BadMagic {
        /// What was there.
        actual: u32,
    },
    /// The sender speaks another protocol version (built from other sources).
    #[error("protocol version {actual}, this process speaks {expected}: rebuild both from the same sources")]
    VersionMismatch {
        /// The protocol version this process speaks.
        expected: u16,
        /// The version in the sender's header.
        actual: u16,
    },
    /// The header's kind is not one of [`crate::MessageKind`].
    #[error("unknown message kind {actual}")]
    UnknownKind {
        /// What was there.
        actual: u16,
    },
    /// The header's reserved field is not zero.
    #[error("reserved header field is {actual}, expected 0")]
    Reserved {
        /// What was there.
        actual: u32,
    },
    /// The header's payload length is not the payload's.
    #[error("header says {declared} payload bytes, got {actual}")]
    LengthMismatch {
        /// From the header.
        declared: u64,
        /// Received.
        actual: u64,
    },
    /// The payload's CRC-32 is not the header's: corrupted in flight or in memory.
    #[error("payload checksum {actual:#010x}, header says {expected:#010x}")]
    ChecksumMismatch {
        /// From the header.
        expected: u32,
        /// Computed.
        actual: u32,
    },
    /// The payload ended inside a field.
    #[error("{what} payload truncated")]
    Truncated {
        /// Which message.
        what: &'static str,
    },
    /// Sizes inside the payload do not fit together.
    #[error("layout: {0}")]
    Layout(String),
    /// A NaN or infinity in a float column.
    #[error("NaN or infinity in `{column}`")]
    NonFinite {
        /// The column.
        column: &'static str,
    },
    /// An integer column holds a value outside its range.
    #[error("`{column}` out of range: {detail}")]
    OutOfRange {
        /// The column.
        column: &'static str,
        /// What was found.
        detail: String,
    },
    /// The sender runs another configuration.
    #[error("config hash {actual:#018x}, this run's is {expected:#018x}: the peer was started with another config")]
    ConfigMismatch {
        /// The hash of this process's run configuration.
        expected: u64,
        /// The hash in the sender's message.
        actual: u64,
    },
    /// A control payload is not valid bincode for [`crate::Control`].
    #[error("control payload: {0}")]
    Control(String),
}

/// The kinds of rejection, for counting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// [`DecodeError::BadMagic`].
    BadMagic,
    /// [`DecodeError::VersionMismatch`].
    Version,
    /// [`DecodeError::UnknownKind`] or [`DecodeError::Reserved`].
    Kind,
    /// [`DecodeError::LengthMismatch`], [`DecodeError::Truncated`], [`DecodeError::Layout`].
    Length,
    /// [`DecodeError::ChecksumMismatch`].
    Checksum,
    /// [`DecodeError::NonFinite`] or [`DecodeError::OutOfRange`].
    Value,
    /// [`DecodeError::ConfigMismatch`].
    Config,
    /// [`DecodeError::Control`].
    Control,
}

impl RejectReason {
    /// Every reason, in counter order.
    pub const ALL: [RejectReason; 8] = [
        Self::BadMagic,
        Self::Version,
        Self::Kind,
        Self::Length,
        Self::Checksum,
        Self::Value,
        Self::Config,
        Self::Control,
    ];
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            Self::BadMagic => "bad_magic",
            Self::Version => "version",
            Self::Kind => "kind",
            Self::Length => "length",
            Self::Checksum => "checksum",
            Self::Value => "value",
            Self::Config => "config",
            Self::Control => "control",
        };
        f.write_str(name)
    }
}

impl DecodeError {
    /// The counter this error goes to.
    pub fn reason(&self) -> RejectReason {
        match self {
            Self::BadMagic { .. } => RejectReason::BadMagic,
            Self::VersionMismatch { .. } => RejectReason::Version,
            Self::UnknownKind { .. } | Self::Reserved { .. } => RejectReason::Kind,
            Self::LengthMismatch { .. } | Self::Truncated { .. } | Self::Layout(_) => {
                RejectReason::Length
            }
            Self::ChecksumMismatch { .. } => RejectReason::Checksum,
            Self::NonFinite { .. } | Self::OutOfRange { .. } => RejectReason::Value,
            Self::ConfigMismatch { .. } => RejectReason::Config,
            Self::Control(_) => RejectReason::Control,
        }
    }
}

/// Counts of rejected messages by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    counts: [u64; RejectReason::ALL.len()],
}

impl RejectCounts {
    /// Counts one rejection.
    pub fn record(&mut self, error: &DecodeError) {
        self.counts[error.reason() as usize] += 1;
    }

    /// Rejections for `reason`.
    pub fn get(&self, reason: RejectReason) -> u64 {
        self.counts[reason as usize]
    }

    /// All rejections.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }
}

impl fmt::Display for RejectCounts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for r in RejectReason::ALL {
            let n = self.get(r);
            if n > 0 {
                write!(f, "{}{r}={n}", if first { "" } else { " " })?;
                first = false;
            }
        }
        if first {
            f.write_str("none")?;
        }
        Ok(())
    }
}
