//! The wire between swarmrl's actors and its learner: messages, their validation, and two
//! transports behind one seam.
//!
//! # Overview
//! * Every message is a fixed `#[repr(C)]` [`MessageHeader`] (magic, protocol version, kind,
//!   payload length, CRC-32 of the payload) and a payload:
//!   a trajectory [`Fragment`] (actor → learner), policy weights ([`weights`], learner →
//!   actors) or a [`Control`] message (join, heartbeat, leave, refused, shutdown).
//! * [`Outgoing`] writes a message straight into a transport's buffer; [`decode`] validates a
//!   received one (magic, version, kind, lengths, checksum, NaN/∞, ranges, the config hash of
//!   fragments and weights) and
//!   returns a typed [`DecodeError`] instead of ever panicking.
//! * [`transport`] — the [`LearnerPort`](transport::LearnerPort) and
//!   [`ActorPort`](transport::ActorPort) traits with an iceoryx2 shared-memory implementation
//!   between processes and an in-process one for tests and single-process runs.
//!
//! Which actors are members and which messages count is the learner's business
//! (`learner::membership`, `learner::inbox`).
//!
//! # Example
//! ```
//! use protocol::{decode, Control, Message, Outgoing};
//!
//! let config_hash = protocol::stable_hash(b"the run's config");
//! let join = Control::Join { protocol_version: protocol::PROTOCOL_VERSION, config_hash, actor_id: 3, nonce: 7, process_id: 1, num_envs: 4 };
//! let (header, payload) = Outgoing::control(&join).to_vec();
//! match decode(&header, &payload, config_hash).unwrap() {
//!     Message::Control(c) => assert_eq!(c, join),
//!     _ => unreachable!(),
//! }
//! // A join's config hash is checked by the learner's membership, which refuses the actor
//! // and tells it why; fragments and weights of another config are decode errors.
//! ```
#![deny(missing_docs)]

pub mod control;
pub mod error;
pub mod fragment;
pub mod header;
pub mod message;
pub mod restore;
pub mod transport;
pub mod weights;
pub mod wire;

pub use control::Control;
pub use error::{DecodeError, RejectCounts, RejectReason};
pub use fragment::{EpisodeRecord, Fragment, FragmentInfo, FragmentShape, FragmentView};
pub use header::{MessageHeader, MessageKind, MAGIC, PROTOCOL_VERSION};
pub use message::{decode, stable_hash, Message, Outgoing};
pub use restore::ShardRestore;
pub use weights::{WeightsInfo, WeightsView};
