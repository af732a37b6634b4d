//! The fixed `#[repr(C)]` header in front of every message.
//!
//! Over iceoryx2 it travels as the sample's user header (its type identity across processes is
//! the pinned `type_name` plus size and alignment); over other transports it is the same struct.

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

/// "SWRL" in ASCII, little-endian: the first field of every message.
pub const MAGIC: u32 = u32::from_le_bytes(*b"SWRL");

/// Version of the wire format. Bump it on every change of a layout in this crate; peers of
/// another version are rejected by [`crate::decode`].
pub const PROTOCOL_VERSION: u16 = 5;

/// What a message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum MessageKind {
    /// Actor → learner: a trajectory fragment ([`crate::fragment`]).
    Fragment = 1,
    /// Learner → actors: policy weights ([`crate::weights`]).
    Weights = 2,
    /// Either way: join, heartbeat, leave, shutdown ([`crate::control`]).
    Control = 3,
}

impl MessageKind {
    /// The kind with wire value `value`, if there is one.
    pub fn from_wire(value: u16) -> Option<Self> {
        match value {
            1 => Some(Self::Fragment),
            2 => Some(Self::Weights),
            3 => Some(Self::Control),
            _ => None,
        }
    }
}

/// The header of a message: identity, kind, payload length and checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(
    feature = "ipc",
    derive(ZeroCopySend),
    type_name("swarmrl::protocol::MessageHeader::v1")
)]
#[repr(C)]
pub struct MessageHeader {
    /// [`MAGIC`].
    pub magic: u32,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u16,
    /// [`MessageKind`] as its wire value.
    pub kind: u16,
    /// Length of the payload in bytes.
    pub payload_len: u64,
    /// CRC-32 (IEEE) of the payload.
    pub checksum: u32,
    /// Zero; keeps the size a multiple of 8 and is checked, so it can carry flags later.
    pub reserved: u32,
}

impl MessageHeader {
    /// The header of a `kind` message whose payload is `payload`.
    pub fn for_payload(kind: MessageKind, payload: &[u8]) -> Self {
        Self::new(kind, payload.len(), checksum(payload))
    }

    /// The header of a `kind` message of `payload_len` bytes with CRC-32 `checksum`.
    pub fn new(kind: MessageKind, payload_len: usize, checksum: u32) -> Self {
        Self {
            magic: MAGIC,
            protocol_version: PROTOCOL_VERSION,
            kind: kind as u16,
            payload_len: payload_len as u64,
            checksum,
            reserved: 0,
        }
    }

    /// The header as 24 little-endian bytes (for byte-stream transports).
    pub fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let mut out = [0u8; HEADER_LEN];
        out[0..4].copy_from_slice(&self.magic.to_le_bytes());
        out[4..6].copy_from_slice(&self.protocol_version.to_le_bytes());
        out[6..8].copy_from_slice(&self.kind.to_le_bytes());
        out[8..16].copy_from_slice(&self.payload_len.to_le_bytes());
        out[16..20].copy_from_slice(&self.checksum.to_le_bytes());
        out[20..24].copy_from_slice(&self.reserved.to_le_bytes());
        out
    }

    /// The header from 24 little-endian bytes. Nothing is validated here; see
    /// [`crate::decode`].
    pub fn from_bytes(bytes: &[u8; HEADER_LEN]) -> Self {
        let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        Self {
            magic: u32_at(0),
            protocol_version: u16::from_le_bytes([bytes[4], bytes[5]]),
            kind: u16::from_le_bytes([bytes[6], bytes[7]]),
            payload_len: u64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes")),
            checksum: u32_at(16),
            reserved: u32_at(20),
        }
    }
}

/// Size of [`MessageHeader`] on the wire.
pub const HEADER_LEN: usize = 24;

/// CRC-32 (IEEE) of `bytes`.
pub fn checksum(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

const _: () = assert!(std::mem::size_of::<MessageHeader>() == HEADER_LEN);
