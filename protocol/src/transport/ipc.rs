//! The iceoryx2 transport (service variant `ipc`): zero-copy shared memory between processes.
//!
//! Every process opens the same five services through [`open_services`], so they agree on
//! every setting (iceoryx2 rejects a mismatch as incompatible):
//!
//! | service | pattern | publishers → subscribers | buffer / history | payload |
//! |---|---|---|---|---|
//! | `{prefix}/up` | pub/sub `[u8]` | actors → learner | [`IpcSettings::up_buffer`] / 0, no overflow | fragments, control |
//! | `{prefix}/up-event` | event | actors → learner | | "something was sent" |
//! | `{prefix}/weights` | pub/sub `[u8]` | learner → actors | 1 / 1, latest wins | weights |
//! | `{prefix}/down` | pub/sub `[u8]` | learner → actors | [`DOWN_BUFFER`] / 0 | control |
//! | `{prefix}/down-event` | event | learner → actors | | "something was sent" |
//!
//! Each sample carries a [`MessageHeader`] as its user header. Receivers block on the event
//! service's listener rather than polling (polling collapses on two cores), after a short
//! bounded poll ([`IpcSettings::receive_spin`]) that takes back-to-back messages without a
//! wake-up. A publisher whose
//! subscriber's buffer stays full (a dead or stuck learner) gives up after
//! [`IpcSettings::send_timeout`] instead of blocking forever. iceoryx2 ports are `!Send`: create
//! each endpoint in the thread that uses it. No signal handlers are installed
//! ([`SignalHandlingMode::Disabled`]); binaries handle SIGINT/SIGTERM themselves.
//!
//! iceoryx2 keeps its files under one root directory ([`IpcSettings::root`], by default
//! `/tmp/iceoryx2/`, or [`ROOT_ENV`] when set). Its files are `0600`, so processes of two users
//! cannot share a run; a root directory that belongs to another user (or that others may write
//! to) is refused by [`check_root`] before any node is created, naming the owner and what to do,
//! instead of surfacing as iceoryx2's bare `InternalError` (or, worse, being used silently).

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::{ActorPort, Delivery, LearnerPort, Received, TransportError};
use crate::control::Control;
use crate::header::MessageHeader;
use crate::message::Outgoing;
use crate::weights::WeightsInfo;

/// Suffix of the actors → learner pub/sub service.
pub const UP_SERVICE: &str = "up";
/// Suffix of the actors → learner event service.
pub const UP_EVENT_SERVICE: &str = "up-event";
/// Suffix of the weights service.
pub const WEIGHTS_SERVICE: &str = "weights";
/// Suffix of the learner → actors control service.
pub const DOWN_SERVICE: &str = "down";
/// Suffix of the learner → actors event service.
pub const DOWN_EVENT_SERVICE: &str = "down-event";
/// Buffer of each actor's control subscriber.
pub const DOWN_BUFFER: usize = 8;
/// Learner processes that may be attached at once (a restarted learner may overlap its dead
/// predecessor until that one is cleaned up).
pub const MAX_LEARNERS: usize = 2;
/// How often an actor's publisher looks for new subscribers while its sends are received.
const CONNECTION_REFRESH: Duration = Duration::from_millis(100);
/// Event id the senders notify with.
const SENT_EVENT: usize = 1;
/// Environment variable that moves iceoryx2's root directory (see [`default_root`]); spawned
/// actors inherit it, actors started by hand need it too.
pub const ROOT_ENV: &str = super::IPC_ROOT_ENV;

type Service = ipc::Service;
type PubSub = publish_subscribe::PortFactory<Service, [u8], MessageHeader>;
type Pub = Publisher<Service, [u8], MessageHeader>;
type Sub = Subscriber<Service, [u8], MessageHeader>;

pub use super::DEFAULT_RECEIVE_SPIN;

/// Sizing of the services. Every process of a run must use the same values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcSettings {
    /// Service name prefix, e.g. `swarmrl/run-1`; runs (and tests) with different prefixes
    /// never see each other.
    pub prefix: String,
    /// Actor processes that may be attached at once, spares for restarts included.
    pub max_actors: usize,
    /// Initial largest fragment (bytes); larger ones grow the actor's segment (power of two).
    pub fragment_bytes: usize,
    /// Initial largest weights message (bytes); larger ones grow the segment.
    pub weights_bytes: usize,
    /// Messages the learner's subscriber holds before actors are held back.
    pub up_buffer: usize,
    /// How long a send waits for room in a full subscriber before giving up on it.
    pub send_timeout: Duration,
    /// How long a receive polls before it blocks on the event service. A message that
    /// arrives within it is taken without the wake-up of a blocked thread (tens of
    /// microseconds here, a third of a fragment's latency); the price is up to this much
    /// CPU per wait. Zero blocks at once.
    pub receive_spin: Duration,
    /// iceoryx2's root directory (absolute), where its service, node and shared-memory files
    /// live; see [`default_root`].
    pub root: PathBuf,
}

impl IpcSettings {
    /// Default sizing under `prefix`: 16 actors, 1 MiB fragments, 2 MiB weights, 32 queued
    /// messages, 2 s send timeout, 200 µs receive spin, [`default_root`].
    pub fn new(prefix: impl Into<String>) -> Self {
        Self {
            root: default_root(),
            prefix: prefix.into(),
            max_actors: 16,
            fragment_bytes: super::FRAGMENT_BYTES,
            weights_bytes: 2 << 20,
            up_buffer: 32,
            send_timeout: Duration::from_secs(2),
            receive_spin: DEFAULT_RECEIVE_SPIN,
        }
    }
}

fn setup_error(what: impl Into<String>, source: impl Into<super::Cause>) -> TransportError {
    TransportError::setup(what, source)
}

/// iceoryx2's root directory: [`ROOT_ENV`] when it is set and not empty, otherwise the one of
/// iceoryx2's global configuration (`/tmp/iceoryx2/` unless a config file says otherwise).
pub fn default_root() -> PathBuf {
    match std::env::var_os(ROOT_ENV) {
        Some(root) if !root.is_empty() => PathBuf::from(root),
        _ => PathBuf::from(Config::global_config().global.root_path().to_string()),
    }
}

/// This process's effective user id.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// Checks that `root`, iceoryx2's root directory, is safe for user `uid` to use: absent (then
/// iceoryx2 creates it, owned by this user), or a directory owned by `uid` that neither its
/// group nor others may write to. Anything else is another user's (their files are `0600`, so
/// joining fails anyway) or could be tampered with by one.
pub fn check_root(root: &std::path::Path, uid: u32) -> Result<(), TransportError> {
    if !root.is_absolute() {
        return Err(TransportError::UnsafeRoot {
            root: root.to_path_buf(),
            reason: "not an absolute path".into(),
        });
    }
    let meta = match std::fs::symlink_metadata(root) {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            return Err(TransportError::UnsafeRoot {
                root: root.to_path_buf(),
                reason: format!("cannot be inspected ({e})"),
            })
        }
    };
    let reason = if meta.file_type().is_symlink() {
        Some("is a symbolic link".to_string())
    } else if !meta.is_dir() {
        Some("is not a directory".to_string())
    } else if meta.uid() != uid {
        Some(format!(
            "belongs to another user (uid {}), not to this one (uid {uid}): it holds another \
             user's iceoryx2 services, which this user cannot join",
            meta.uid()
        ))
    } else if meta.permissions().mode() & 0o022 != 0 {
        Some(format!(
            "may be written by its group or others (mode {:o})",
            meta.permissions().mode() & 0o7777
        ))
    } else {
        None
    };
    match reason {
        None => Ok(()),
        Some(reason) => Err(TransportError::UnsafeRoot {
            root: root.to_path_buf(),
            reason,
        }),
    }
}

/// The five services of a run.
pub struct Services {
    up: PubSub,
    up_event: event::PortFactory<Service>,
    weights: PubSub,
    down: PubSub,
    down_event: event::PortFactory<Service>,
}

fn service_name(settings: &IpcSettings, suffix: &str) -> Result<ServiceName, TransportError> {
    let name = format!("{}/{suffix}", settings.prefix);
    name.as_str()
        .try_into()
        .map_err(|e| setup_error(format!("service name {name:?}"), format!("{e:?}")))
}

/// Opens (or creates) every service of the run with the settings all processes share.
pub fn open_services(
    node: &Node<Service>,
    settings: &IpcSettings,
) -> Result<Services, TransportError> {
    let publishers = settings.max_actors + MAX_LEARNERS;
    let pub_sub = |suffix: &str,
                   max_publishers: usize,
                   max_subscribers: usize,
                   buffer: usize,
                   history: usize,
                   overflow: bool| {
        let name = service_name(settings, suffix)?;
        node.service_builder(&name)
            .publish_subscribe::<[u8]>()
            .user_header::<MessageHeader>()
            .max_publishers(max_publishers)
            .max_subscribers(max_subscribers)
            .max_nodes(publishers + 2)
            .subscriber_max_buffer_size(buffer)
            .history_size(history)
            .enable_safe_overflow(overflow)
            .open_or_create()
            .map_err(|e| setup_error(format!("service {name}"), e))
    };
    let event = |suffix: &str, max_notifiers: usize, max_listeners: usize| {
        let name = service_name(settings, suffix)?;
        node.service_builder(&name)
            .event()
            .max_notifiers(max_notifiers)
            .max_listeners(max_listeners)
            .max_nodes(publishers + 2)
            .open_or_create()
            .map_err(|e| setup_error(format!("service {name}"), e))
    };
    Ok(Services {
        // Lossless towards the learner: a full buffer holds the actor back, never overwrites.
        up: pub_sub(
            UP_SERVICE,
            publishers,
            MAX_LEARNERS,
            settings.up_buffer,
            0,
            false,
        )?,
        up_event: event(UP_EVENT_SERVICE, publishers, MAX_LEARNERS)?,
        // Latest wins, and a late subscriber gets the last sample as history.
        weights: pub_sub(WEIGHTS_SERVICE, MAX_LEARNERS, publishers, 1, 1, true)?,
        down: pub_sub(DOWN_SERVICE, MAX_LEARNERS, publishers, DOWN_BUFFER, 0, true)?,
        down_event: event(DOWN_EVENT_SERVICE, MAX_LEARNERS, publishers)?,
    })
}

fn create_node(name: &str, settings: &IpcSettings) -> Result<Node<Service>, TransportError> {
    let node_name: NodeName = name
        .try_into()
        .map_err(|e| setup_error(format!("node name {name:?}"), format!("{e:?}")))?;
    check_root(&settings.root, effective_uid())?;
    let mut root = settings.root.to_string_lossy().into_owned();
    if !root.ends_with('/') {
        root.push('/');
    }
    let root_path = Path::new(root.as_bytes()).map_err(|e| {
        setup_error(
            format!("iceoryx2 root directory {}", settings.root.display()),
            format!("{e:?}"),
        )
    })?;
    let mut config = Config::global_config().clone();
    config.global.set_root_path(&root_path);
    NodeBuilder::new()
        .name(&node_name)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Service>()
        .map_err(|e| setup_error("iceoryx2 node", e))
}

fn publisher(
    factory: &PubSub,
    initial_bytes: usize,
    send_timeout: Duration,
    what: &str,
) -> Result<Pub, TransportError> {
    factory
        .publisher_builder()
        .initial_max_slice_len(initial_bytes)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .set_backpressure_handler(move |info: &BackpressureInfo| {
            if info.elapsed_time >= send_timeout {
                BackpressureAction::DiscardData
            } else {
                // Yield the core to the receiver instead of spinning (two cores).
                std::thread::sleep(Duration::from_micros(200));
                BackpressureAction::Retry
            }
        })
        .create()
        .map_err(|e| setup_error(what, e))
}

fn subscriber(factory: &PubSub, buffer: usize, what: &str) -> Result<Sub, TransportError> {
    factory
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| setup_error(what, e))
}

fn notifier(
    factory: &event::PortFactory<Service>,
    what: &str,
) -> Result<Notifier<Service>, TransportError> {
    factory
        .notifier_builder()
        .default_event_id(EventId::new(SENT_EVENT))
        .create()
        .map_err(|e| setup_error(what, e))
}

fn listener(
    factory: &event::PortFactory<Service>,
    what: &str,
) -> Result<Listener<Service>, TransportError> {
    factory
        .listener_builder()
        .create()
        .map_err(|e| setup_error(what, e))
}

/// Writes `message` into a loaned sample and sends it (no intermediate copy of the payload).
fn send_message(
    publisher: &Pub,
    notifier: &Notifier<Service>,
    message: &Outgoing<'_>,
) -> Result<Delivery, TransportError> {
    let len = message.payload_len();
    let mut sample = publisher
        .loan_slice_uninit(len)
        .map_err(|e| TransportError::send(format!("loan of {len} bytes"), e))?;
    let (header, _) = message.write(sample.payload_mut());
    *sample.user_header_mut() = header;
    // SAFETY: `Outgoing::write` filled every byte of the payload (`PayloadWriter::finish`
    // asserts it), and the user header was written just above.
    let sample = unsafe { sample.assume_init() };
    let receivers = sample
        .send()
        .map_err(|e| TransportError::send("sample", e))?;
    if receivers > 0 {
        notifier
            .notify()
            .map_err(|e| TransportError::send("notify", e))?;
    }
    Ok(Delivery::from_count(receivers))
}

/// Reclaims the shared-memory resources of processes that died without cleaning up.
fn reclaim_dead_nodes(node: &Node<Service>) {
    let cleanup = node.try_cleanup_dead_nodes();
    if cleanup.cleanups > 0 {
        tracing::info!(
            cleanups = cleanup.cleanups,
            "reclaimed the resources of dead processes"
        );
    }
}

/// A received sample, read in place from shared memory.
pub struct IpcReceived(Sample<Service, [u8], MessageHeader>);

impl Received for IpcReceived {
    fn header(&self) -> &MessageHeader {
        self.0.user_header()
    }

    fn payload(&self) -> &[u8] {
        self.0.payload()
    }
}

fn receive(subscriber: &Sub) -> Result<Option<IpcReceived>, TransportError> {
    subscriber
        .receive()
        .map(|s| s.map(IpcReceived))
        .map_err(|e| TransportError::receive("sample", e))
}

/// Polls `try_receive` for up to `spin`, then waits on `listener` until `timeout`, checking
/// `try_receive` before each wait; a wait interrupted by a signal is waited again. (A message taken while polling leaves its event pending:
/// the next wait returns at once and finds nothing, which only costs a loop.)
fn receive_blocking(
    listener: &Listener<Service>,
    timeout: Duration,
    spin: Duration,
    mut try_receive: impl FnMut() -> Result<Option<IpcReceived>, TransportError>,
) -> Result<Option<IpcReceived>, TransportError> {
    let start = Instant::now();
    let deadline = start + timeout;
    let spin_until = start + spin.min(timeout);
    loop {
        if let Some(received) = try_receive()? {
            return Ok(Some(received));
        }
        let now = Instant::now();
        if now >= deadline {
            return Ok(None);
        }
        if now < spin_until {
            std::hint::spin_loop();
            continue;
        }
        match wait_for_event(listener, deadline - now) {
            Ok(()) => {}
            // A signal reached this thread during the wait (SIGCHLD of an exiting actor,
            // SIGCONT after a pause, SIGWINCH, ...): not a failure of the transport. Look
            // again until the deadline; SIGINT and SIGTERM are the binaries' own flags.
            Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(TransportError::receive("wait", e)),
        }
    }
}

/// The shortest wait handed to iceoryx2. Its listener waits on a socket's `SO_RCVTIMEO`, whole
/// microseconds, where 0 means *no* timeout: a wait of under 1 µs (what is left of a deadline
/// that has all but passed) would block until the next event, which over zenoh-only runs never
/// comes, and the learner's port thread would hang.
const MIN_WAIT: Duration = Duration::from_micros(1);

/// Waits up to `timeout` (at least [`MIN_WAIT`]) for `listener`'s next event.
fn wait_for_event(
    listener: &Listener<Service>,
    timeout: Duration,
) -> Result<(), ListenerWaitError> {
    listener
        .timed_wait(|_| {}, timeout.max(MIN_WAIT))
        .map(|_| ())
}

/// The learner's end over iceoryx2.
pub struct IpcLearner {
    node: Node<Service>,
    // Ports before services: they must be dropped first.
    up: Sub,
    up_listener: Listener<Service>,
    weights: Pub,
    down: Pub,
    down_notifier: Notifier<Service>,
    receive_spin: Duration,
    _services: Services,
}

impl IpcLearner {
    /// Opens the run's services under `settings.prefix` as the learner.
    pub fn new(settings: &IpcSettings) -> Result<Self, TransportError> {
        let node = create_node("swarmrl-learner", settings)?;
        let services = open_services(&node, settings)?;
        Ok(Self {
            up: subscriber(&services.up, settings.up_buffer, "learner subscriber")?,
            up_listener: listener(&services.up_event, "learner listener")?,
            weights: publisher(
                &services.weights,
                settings.weights_bytes,
                settings.send_timeout,
                "weights publisher",
            )?,
            down: publisher(
                &services.down,
                4096,
                settings.send_timeout,
                "control publisher",
            )?,
            down_notifier: notifier(&services.down_event, "control notifier")?,
            receive_spin: settings.receive_spin,
            _services: services,
            node,
        })
    }
}

impl LearnerPort for IpcLearner {
    type Received = IpcReceived;

    fn publish_weights(
        &mut self,
        info: WeightsInfo,
        params: &[f32],
        restore: &[u8],
    ) -> Result<Delivery, TransportError> {
        // Connect subscribers that appeared since the last tick before sending.
        self.weights
            .update_connections()
            .map_err(|e| TransportError::send("update connections", format!("{e:?}")))?;
        send_message(
            &self.weights,
            &self.down_notifier,
            &Outgoing::Weights {
                info,
                params,
                restore,
            },
        )
    }

    fn broadcast(&mut self, control: &Control) -> Result<Delivery, TransportError> {
        self.down
            .update_connections()
            .map_err(|e| TransportError::send("update connections", format!("{e:?}")))?;
        send_message(&self.down, &self.down_notifier, &Outgoing::control(control))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<IpcReceived>, TransportError> {
        receive_blocking(&self.up_listener, timeout, self.receive_spin, || {
            receive(&self.up)
        })
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        reclaim_dead_nodes(&self.node);
        // A late-joining actor only gets the weights history once the publisher has seen it.
        self.weights
            .update_connections()
            .map_err(|e| TransportError::send("update connections", format!("{e:?}")))?;
        self.down
            .update_connections()
            .map_err(|e| TransportError::send("update connections", format!("{e:?}")))?;
        Ok(())
    }
}

/// An actor's end over iceoryx2.
pub struct IpcActor {
    node: Node<Service>,
    /// When the publisher last looked for (new) subscribers; a miss forces a look.
    connections_checked: Option<Instant>,
    up: Pub,
    up_notifier: Notifier<Service>,
    weights: Sub,
    down: Sub,
    down_listener: Listener<Service>,
    receive_spin: Duration,
    _services: Services,
}

impl IpcActor {
    /// Opens the run's services under `settings.prefix` as actor `actor_id`.
    pub fn new(settings: &IpcSettings, actor_id: u32) -> Result<Self, TransportError> {
        let node = create_node(&format!("swarmrl-actor-{actor_id}"), settings)?;
        let services = open_services(&node, settings)?;
        Ok(Self {
            connections_checked: None,
            up: publisher(
                &services.up,
                settings.fragment_bytes,
                settings.send_timeout,
                "actor publisher",
            )?,
            up_notifier: notifier(&services.up_event, "actor notifier")?,
            weights: subscriber(&services.weights, 1, "weights subscriber")?,
            down: subscriber(&services.down, DOWN_BUFFER, "control subscriber")?,
            down_listener: listener(&services.down_event, "actor listener")?,
            receive_spin: settings.receive_spin,
            _services: services,
            node,
        })
    }
}

impl ActorPort for IpcActor {
    type Received = IpcReceived;

    fn send(&mut self, message: &Outgoing<'_>) -> Result<Delivery, TransportError> {
        // Looking for new subscribers (a restarted learner) costs a scan of the service's
        // dynamic state: do it every CONNECTION_REFRESH, and after any send nobody received.
        if self
            .connections_checked
            .is_none_or(|t| t.elapsed() >= CONNECTION_REFRESH)
        {
            self.up
                .update_connections()
                .map_err(|e| TransportError::send("update connections", format!("{e:?}")))?;
            self.connections_checked = Some(Instant::now());
        }
        let delivery = send_message(&self.up, &self.up_notifier, message)?;
        if !delivery.delivered() {
            self.connections_checked = None;
        }
        Ok(delivery)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<IpcReceived>, TransportError> {
        let (down, weights) = (&self.down, &self.weights);
        receive_blocking(
            &self.down_listener,
            timeout,
            self.receive_spin,
            || match receive(down)? {
                Some(control) => Ok(Some(control)),
                None => receive(weights),
            },
        )
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        reclaim_dead_nodes(&self.node);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wait shorter than a microsecond returns (after about a microsecond) instead of
    /// blocking until an event that never comes.
    #[test]
    fn a_wait_of_under_a_microsecond_times_out() {
        let (done, finished) = std::sync::mpsc::channel();
        // iceoryx2's ports stay on the thread that made them; a regression hangs only it.
        std::thread::spawn(move || {
            let root =
                std::env::temp_dir().join(format!("swarmrl-ipc-wait-{}", std::process::id()));
            std::fs::create_dir_all(&root).unwrap();
            std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
            let settings = IpcSettings {
                root: root.clone(),
                ..IpcSettings::new(format!("swarmrl-test/wait-{}", std::process::id()))
            };
            let learner = IpcLearner::new(&settings).unwrap();
            for nanos in [1, 999] {
                wait_for_event(&learner.up_listener, Duration::from_nanos(nanos)).unwrap();
            }
            drop(learner);
            let _ = std::fs::remove_dir_all(&root);
            done.send(()).unwrap();
        });
        finished
            .recv_timeout(Duration::from_secs(20))
            .expect("a sub-microsecond wait returned");
    }
}
