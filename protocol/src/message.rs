//! Encoding outgoing messages and decoding received ones.

use std::mem::MaybeUninit;

use crate::control::Control;
use crate::error::DecodeError;
use crate::fragment::{Fragment, FragmentView};
use crate::header::{checksum, MessageHeader, MessageKind, MAGIC, PROTOCOL_VERSION};
use crate::weights::{encode_weights, weights_payload_len, WeightsInfo, WeightsView};
use crate::wire::PayloadWriter;

/// A message to send, borrowed from its owner; transports write it straight into their buffer.
#[derive(Debug, Clone)]
pub enum Outgoing<'a> {
    /// A trajectory fragment (its columns must match its shape).
    Fragment(&'a Fragment),
    /// Policy weights.
    Weights {
        /// Which policy.
        info: WeightsInfo,
        /// The flat parameters.
        params: &'a [f32],
        /// The actors' shard states to restore ([`crate::restore`]; empty but in a resumed
        /// run's first weights).
        restore: &'a [u8],
    },
    /// A control message, already encoded (control messages are small).
    Control(Vec<u8>),
}

impl<'a> Outgoing<'a> {
    /// A control message.
    pub fn control(control: &Control) -> Outgoing<'static> {
        Outgoing::Control(control.to_bytes())
    }

    /// The header's kind.
    pub fn kind(&self) -> MessageKind {
        match self {
            Self::Fragment(_) => MessageKind::Fragment,
            Self::Weights { .. } => MessageKind::Weights,
            Self::Control(_) => MessageKind::Control,
        }
    }

    /// Payload bytes.
    pub fn payload_len(&self) -> usize {
        match self {
            Self::Fragment(f) => f.payload_len(),
            Self::Weights {
                params, restore, ..
            } => weights_payload_len(params.len(), restore.len()),
            Self::Control(bytes) => bytes.len(),
        }
    }

    /// Writes the payload into `buf` (exactly [`Outgoing::payload_len`] bytes) and returns the
    /// header for it (with the checksum of what was written).
    pub fn write<'b>(&self, buf: &'b mut [MaybeUninit<u8>]) -> (MessageHeader, &'b mut [u8]) {
        let mut w = PayloadWriter::new(buf);
        match self {
            Self::Fragment(f) => f.encode(&mut w),
            Self::Weights {
                info,
                params,
                restore,
            } => encode_weights(info, params, restore, &mut w),
            Self::Control(bytes) => w.put_bytes(bytes),
        }
        let (payload, crc) = w.finish();
        (MessageHeader::new(self.kind(), payload.len(), crc), payload)
    }

    /// The message as a header and an owned payload (for copying transports).
    pub fn to_vec(&self) -> (MessageHeader, Vec<u8>) {
        let mut payload = Vec::with_capacity(self.payload_len());
        let (header, _) = self.write(&mut payload.spare_capacity_mut()[..self.payload_len()]);
        // SAFETY: `write` initialised exactly `payload_len` bytes of the spare capacity
        // (PayloadWriter::finish asserts the buffer was filled).
        unsafe { payload.set_len(self.payload_len()) };
        (header, payload)
    }
}

/// A received message that passed validation.
// A fragment view is a few borrowed slices and its shape, returned once per message: boxing
// it would allocate per fragment to save a copy of some 300 bytes.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Message<'a> {
    /// A trajectory fragment.
    Fragment(FragmentView<'a>),
    /// Policy weights.
    Weights(WeightsView<'a>),
    /// A control message.
    Control(Control),
}

/// Validates a received header and payload against this process's protocol version and the
/// run's `config_hash`, and parses it. Never panics on any input.
pub fn decode<'a>(
    header: &MessageHeader,
    payload: &'a [u8],
    config_hash: u64,
) -> Result<Message<'a>, DecodeError> {
    if header.magic != MAGIC {
        return Err(DecodeError::BadMagic {
            actual: header.magic,
        });
    }
    if header.protocol_version != PROTOCOL_VERSION {
        return Err(DecodeError::VersionMismatch {
            expected: PROTOCOL_VERSION,
            actual: header.protocol_version,
        });
    }
    let kind = MessageKind::from_wire(header.kind).ok_or(DecodeError::UnknownKind {
        actual: header.kind,
    })?;
    if header.reserved != 0 {
        return Err(DecodeError::Reserved {
            actual: header.reserved,
        });
    }
    if header.payload_len != payload.len() as u64 {
        return Err(DecodeError::LengthMismatch {
            declared: header.payload_len,
            actual: payload.len() as u64,
        });
    }
    // Fragments and weights verify the checksum in the same pass as their values.
    Ok(match kind {
        MessageKind::Fragment => {
            Message::Fragment(FragmentView::parse(payload, header.checksum, config_hash)?)
        }
        MessageKind::Weights => {
            Message::Weights(WeightsView::parse(payload, header.checksum, config_hash)?)
        }
        MessageKind::Control => {
            verify_checksum(payload, header.checksum)?;
            Message::Control(Control::parse(payload)?)
        }
    })
}

/// Checks the CRC-32 of a whole payload.
pub(crate) fn verify_checksum(payload: &[u8], expected: u32) -> Result<(), DecodeError> {
    let actual = checksum(payload);
    if actual == expected {
        Ok(())
    } else {
        Err(DecodeError::ChecksumMismatch { expected, actual })
    }
}

/// Reports `error` unless the payload is corrupted, in which case that is the error: a flipped
/// bit must read as a checksum failure, whatever field it landed in.
pub(crate) fn checksum_or(payload: &[u8], expected: u32, error: DecodeError) -> DecodeError {
    verify_checksum(payload, expected).err().unwrap_or(error)
}

/// A 64-bit FNV-1a hash of `bytes` (the `fnv` crate's), stable across processes, builds and
/// platforms, as the config and layout hashes are.
pub fn stable_hash(bytes: &[u8]) -> u64 {
    let mut h = fnv::FnvHasher::default();
    std::hash::Hasher::write(&mut h, bytes);
    std::hash::Hasher::finish(&h)
}
