//! The transport seam: how a learner and its actors exchange messages.
//!
//! Three implementations with the same semantics:
//! * `ipc` — iceoryx2 shared memory between processes (zero-copy: messages are written into
//!   and read from loaned shared-memory samples);
//! * `zenoh` — zenoh over TCP, for actors on other hosts (authenticated by a shared token;
//!   cargo feature `remote`);
//! * [`inproc`] — channels in one process, deterministic and lossless, for tests and
//!   single-process runs.
//!
//! Semantics all three keep: messages from one actor arrive at the learner in the order sent;
//! weights are "latest wins" and an actor that joins late gets the latest weights; control
//! messages from the learner reach every actor; a send that nobody received says so
//! ([`Delivery::NoReceiver`]) instead of vanishing.

use std::time::Duration;

use crate::control::Control;
use crate::error::DecodeError;
use crate::header::MessageHeader;
use crate::message::{decode, Message, Outgoing};
use crate::weights::WeightsInfo;

pub mod both;
pub mod inproc;
#[cfg(feature = "ipc")]
pub mod ipc;
#[cfg(feature = "remote")]
pub mod zenoh;

/// Environment variable that moves iceoryx2's root directory (see `ipc::default_root`); spawned
/// actors inherit it, actors started by hand need it too.
pub const IPC_ROOT_ENV: &str = "SWARMRL_IPC_ROOT";

/// The default receive spin of the iceoryx2 transport (`IpcSettings::receive_spin`): longer
/// than an actor's turnaround from one fragment to the next when they come back to back (about
/// 60 µs for 256 KB here), short enough that a learner waiting through an actor's collection
/// wastes a few percent of a core. Here, not in `ipc`, because run files default to it.
pub const DEFAULT_RECEIVE_SPIN: Duration = Duration::from_micros(200);

/// The initial largest fragment of the iceoryx2 transport (`IpcSettings::fragment_bytes`,
/// 1 MiB): a run file whose fragments would not fit is refused before it starts.
pub use trajectory::fragment_size::FRAGMENT_BYTES;

/// `--listen` or `--connect` given to a binary built without the cargo feature `remote` (the
/// zenoh transport, off for the main job so that it builds in minutes and opens no port).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{flag} needs the zenoh transport for actors on other hosts, which this {binary} was built \
     without (the cargo feature `remote`): rebuild with `cargo build --release -p learner -p \
     actor --features remote` (deploy/local.sh does when given --listen, \
     deploy/remote-actors.sh and deploy/remote-e2e.sh always do), or leave out {flag} to train \
     on this host over iceoryx2"
)]
pub struct RemoteNotBuilt {
    /// The flag that needs it (`--listen`, `--connect`).
    pub flag: &'static str,
    /// The binary that was asked (`learner`, `actor`).
    pub binary: &'static str,
}

/// Refuses `flag` of `binary` unless the binary was built with the zenoh transport: callers
/// pass their own `cfg!(feature = "remote")` as `built_with_remote` (a crate's feature, not
/// this one's, decides whether its code for remote actors exists).
pub fn require_remote(
    flag: &'static str,
    binary: &'static str,
    built_with_remote: bool,
) -> Result<(), RemoteNotBuilt> {
    if built_with_remote {
        Ok(())
    } else {
        Err(RemoteNotBuilt { flag, binary })
    }
}

/// A received, not yet validated message.
pub trait Received {
    /// Its header.
    fn header(&self) -> &MessageHeader;
    /// Its payload.
    fn payload(&self) -> &[u8];
    /// Validates and parses it (see [`decode`]).
    fn decode(&self, config_hash: u64) -> Result<Message<'_>, DecodeError> {
        decode(self.header(), self.payload(), config_hash)
    }
}

/// What became of a sent message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// It reached this many receivers.
    Delivered {
        /// Receivers that got it.
        receivers: usize,
    },
    /// Nobody received it (no learner, no actors, or a full receiver past the send timeout).
    NoReceiver,
}

impl Delivery {
    fn from_count(receivers: usize) -> Self {
        if receivers == 0 {
            Self::NoReceiver
        } else {
            Self::Delivered { receivers }
        }
    }

    /// Whether anybody received it.
    pub fn delivered(&self) -> bool {
        matches!(self, Self::Delivered { .. })
    }
}

/// The underlying error of a transport failure: iceoryx2's own error where it implements
/// `Error`, its debug text where it does not.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// The transport failed (not a bad message: those are [`DecodeError`]s).
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// A node, service or port could not be created or opened.
    #[error("cannot set up {what}: {source}")]
    Setup {
        /// Which part (`service swarmrl/x/up`, `publisher`, ...).
        what: String,
        /// Why.
        #[source]
        source: Cause,
    },
    /// iceoryx2's root directory may not be used by this user (see `ipc::check_root`).
    #[error(
        "iceoryx2 directory {}: {reason}. Every process of a run must use a directory that \
         only its user can write: set {} to one (e.g. /tmp/iceoryx2-$USER) for the learner \
         and each actor, or run as the directory's owner",
        root.display(),
        IPC_ROOT_ENV
    )]
    UnsafeRoot {
        /// The directory.
        root: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Sending failed.
    #[error("send failed ({what}): {source}")]
    Send {
        /// The step that failed (`loan of 262144 bytes`, `notify`, ...).
        what: String,
        /// Why.
        #[source]
        source: Cause,
    },
    /// Receiving or waiting failed.
    #[error("receive failed ({what}): {source}")]
    Receive {
        /// The step that failed.
        what: String,
        /// Why.
        #[source]
        source: Cause,
    },
}

impl TransportError {
    /// A [`TransportError::Setup`] of `what`.
    pub fn setup(what: impl Into<String>, source: impl Into<Cause>) -> Self {
        Self::Setup {
            what: what.into(),
            source: source.into(),
        }
    }

    /// A [`TransportError::Send`] in step `what`.
    pub fn send(what: impl Into<String>, source: impl Into<Cause>) -> Self {
        Self::Send {
            what: what.into(),
            source: source.into(),
        }
    }

    /// A [`TransportError::Receive`] in step `what`.
    pub fn receive(what: impl Into<String>, source: impl Into<Cause>) -> Self {
        Self::Receive {
            what: what.into(),
            source: source.into(),
        }
    }
}

/// The learner's end.
pub trait LearnerPort {
    /// A received message.
    type Received: Received;

    /// Publishes weights (with `restore`, the actors' shard states a resumed run's first
    /// weights carry, else empty); only the latest are kept, and actors that join later get
    /// them.
    fn publish_weights(
        &mut self,
        info: WeightsInfo,
        params: &[f32],
        restore: &[u8],
    ) -> Result<Delivery, TransportError>;

    /// Sends a control message (shutdown) to every actor connected now.
    fn broadcast(&mut self, control: &Control) -> Result<Delivery, TransportError>;

    /// The next message from any actor, waiting up to `timeout` (blocking, not polling).
    fn recv(&mut self, timeout: Duration) -> Result<Option<Self::Received>, TransportError>;

    /// Housekeeping, to be called about once a second: lets late joiners see the latest
    /// weights and reclaims the resources of dead processes.
    fn maintain(&mut self) -> Result<(), TransportError>;
}

/// An actor's end.
pub trait ActorPort {
    /// A received message.
    type Received: Received;

    /// Sends a fragment or control message to the learner.
    fn send(&mut self, message: &Outgoing<'_>) -> Result<Delivery, TransportError>;

    /// The next message from the learner, waiting up to `timeout`: pending control messages
    /// first, then the latest weights not yet received.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Self::Received>, TransportError>;

    /// Housekeeping after a failed send (reclaims the resources of a dead learner).
    fn maintain(&mut self) -> Result<(), TransportError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_build_without_remote_refuses_the_flag_and_says_how_to_rebuild() {
        assert_eq!(require_remote("--listen", "learner", true), Ok(()));
        let e = require_remote("--connect", "actor", false).unwrap_err();
        let text = e.to_string();
        assert!(
            text.starts_with("--connect needs the zenoh transport"),
            "{text}"
        );
        assert!(
            text.contains("which this actor was built without"),
            "{text}"
        );
        assert!(text.contains("--features remote"), "{text}");
    }
}
