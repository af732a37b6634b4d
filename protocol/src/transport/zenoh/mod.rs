//! The zenoh transport (`zenoh`): actors on other hosts, over TCP, authenticated.
//!
//! The learner's session is a zenoh peer that listens on the endpoints it is given
//! ([`ZenohSettings::listen`]); each actor's session is a peer that listens nowhere and
//! connects to them ([`ZenohSettings::connect`]), retrying in the background until the learner
//! listens (and again after a lost link). Nothing is discovered:
//! multicast scouting and gossip are off, so only the endpoints given are ever contacted.
//! Shared memory stays off (zenoh's `shared-memory` feature is not enabled): bytes go over the
//! network even between namespaces of one host.
//!
//! | key expression | direction | payload |
//! |---|---|---|
//! | `{prefix}/up` | actors → learner | fragments, control |
//! | `{prefix}/weights` | learner → actors | weights (latest wins) |
//! | `{prefix}/weights/latest` | queryable of the learner | the latest weights, for late joiners |
//! | `{prefix}/down` | learner → actors | control |
//!
//! Every sample is a message's 24-byte [`MessageHeader`] followed by its payload: the same
//! validated bytes as over iceoryx2 (magic, version, CRC, config hash checked by
//! [`crate::decode`]). Publishers use [`CongestionControl::Block`]: under load a send waits for
//! room instead of being dropped (zenoh's default), at most [`ZenohSettings::send_timeout`]
//! (zenoh's `wait_before_close`), after which zenoh closes the link.
//!
//! **Authentication**: zenoh's user/password authentication with one shared secret, the *token*
//! ([`read_or_create_token`], a file of mode 0600 the learner creates). A peer without it
//! cannot open a session with the learner.
//!
//! A refused peer is named by address in the learner's log, once per host, and a refused
//! actor stops with an error saying why, when the process has [`handshakes::layer`] installed.
//! An actor that has held a session with the learner retries instead: zenoh refuses a
//! reconnection the same way while the learner is still closing the old session.
//!
//! **Delivery**: a send is [`Delivery::NoReceiver`] when no subscriber matches its key
//! expression (zenoh's matching status); otherwise the learner counts the actor sessions
//! connected to it (zenoh says whether any subscriber matched, not how many).

use std::collections::VecDeque;
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ::zenoh::bytes::ZBytes;
use ::zenoh::handlers::FifoChannelHandler;
use ::zenoh::pubsub::{Publisher, Subscriber};
use ::zenoh::qos::CongestionControl;
use ::zenoh::query::Queryable;
use ::zenoh::sample::Sample;
use ::zenoh::{Session, Wait};

pub mod handshakes;
pub mod tls;

pub use tls::ZenohTls;

use super::{ActorPort, Delivery, LearnerPort, Received, TransportError};
use crate::control::Control;
use crate::header::{MessageHeader, HEADER_LEN};
use crate::message::Outgoing;
use crate::weights::WeightsInfo;

/// The user name of zenoh's user/password authentication; the token is the password.
pub const TOKEN_USER: &str = "swarmrl";
/// Bytes of randomness in a token created by [`read_or_create_token`].
const TOKEN_BYTES: usize = 32;
/// How often an actor that has no weights yet asks the learner for the latest.
const WEIGHTS_QUERY_EVERY: Duration = Duration::from_millis(500);

/// Where a zenoh session connects and how it authenticates. Learner and actors must use the
/// same prefix and token.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ZenohSettings {
    /// Key-expression prefix, e.g. `swarmrl-1a2b…` (the run's service name).
    pub prefix: String,
    /// Endpoints the learner listens on (`tcp/0.0.0.0:7447`); empty for an actor.
    pub listen: Vec<String>,
    /// Endpoints an actor connects to (`tcp/HOST:7447`); empty for a learner.
    pub connect: Vec<String>,
    /// The shared secret.
    pub token: String,
    /// How long a send may wait for room on a congested link before zenoh closes it.
    pub send_timeout: Duration,
    /// TLS on every link (`tls/` endpoints), or none (`tcp/` endpoints, in clear).
    pub tls: Option<ZenohTls>,
}

impl ZenohSettings {
    /// Settings under `prefix` with `token`, no endpoints yet, a 15 s send timeout.
    pub fn new(prefix: impl Into<String>, token: impl Into<String>) -> Self {
        Self {
            prefix: prefix.into(),
            listen: Vec::new(),
            connect: Vec::new(),
            token: token.into(),
            send_timeout: Duration::from_secs(15),
            tls: None,
        }
    }
}

fn setup(what: impl Into<String>, e: impl std::fmt::Display) -> TransportError {
    TransportError::setup(what, e.to_string())
}

/// Reads the token at `path`, creating it (mode 0600, 32 random bytes as hex) if it does not
/// exist. A token file that others may read is refused.
pub fn read_or_create_token(path: &Path) -> Result<String, TransportError> {
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
    {
        Ok(mut file) => {
            let mut random = [0u8; TOKEN_BYTES];
            std::fs::File::open("/dev/urandom")
                .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut random))
                .map_err(|e| setup("randomness for the token (/dev/urandom)", e))?;
            let token: String = random.iter().map(|b| format!("{b:02x}")).collect();
            file.write_all(format!("{token}\n").as_bytes())
                .map_err(|e| setup(format!("token file {}", path.display()), e))?;
            Ok(token)
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => read_token(path),
        Err(e) => Err(setup(format!("token file {}", path.display()), e)),
    }
}

/// Reads the token at `path` (its first line). The file must exist, be readable by its owner
/// only (mode 0600 or stricter) and hold a non-empty token without `:`.
pub fn read_token(path: &Path) -> Result<String, TransportError> {
    let what = || format!("token file {}", path.display());
    let meta = std::fs::metadata(path).map_err(|e| setup(what(), e))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(setup(
            what(),
            format!("may be read by others (mode {mode:o}); `chmod 600` it"),
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| setup(what(), e))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.is_empty() || token.contains(':') {
        return Err(setup(what(), "holds no token (one line, no `:`)"));
    }
    Ok(token)
}

fn json(value: &impl std::fmt::Debug) -> String {
    // Debug of a str/String is a valid JSON5 string for the characters used here (endpoints,
    // paths, hex tokens); anything else is refused by zenoh's parser, naming the key.
    format!("{value:?}")
}

/// The zenoh configuration of a learner (`listen`) or an actor (`connect`).
fn session_config(
    settings: &ZenohSettings,
    dictionary: Option<&Path>,
) -> Result<::zenoh::Config, TransportError> {
    let mut c = ::zenoh::Config::default();
    let learner = dictionary.is_some();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| setup(format!("zenoh setting {key} = {value}"), e))
    };
    // Both peers: a client's open blocks until it is connected (an actor with a wrong token
    // would hang there for ever), a peer's connects in the background and retries.
    set("mode", json(&"peer"))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    let endpoints =
        |list: &[String]| format!("[{}]", list.iter().map(json).collect::<Vec<_>>().join(", "));
    check_endpoints(
        settings,
        if learner {
            &settings.listen
        } else {
            &settings.connect
        },
    )?;
    if let Some(tls) = &settings.tls {
        for (key, value) in tls_settings(tls, learner)? {
            set(key, value)?;
        }
    }
    if learner {
        set("listen/endpoints", endpoints(&settings.listen))?;
        set("listen/exit_on_failure", "true".into())?;
        set("connect/endpoints", "[]".into())?;
    } else {
        set("connect/endpoints", endpoints(&settings.connect))?;
        // Retry for ever in the background; the actor's own no-learner timeout decides.
        set("connect/timeout_ms", "-1".into())?;
        set("connect/exit_on_failure", "false".into())?;
        set("listen/endpoints", "[]".into())?;
    }
    set("transport/auth/usrpwd/user", json(&TOKEN_USER))?;
    set("transport/auth/usrpwd/password", json(&settings.token))?;
    if let Some(path) = dictionary {
        set(
            "transport/auth/usrpwd/dictionary_file",
            json(&path.display().to_string()),
        )?;
    }
    set(
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        settings.send_timeout.as_micros().to_string(),
    )?;
    // Large messages: a fragment (256 KB) is 5 of zenoh's 64 KB batches and weights (1.25 MB)
    // 20. The data queue's 16 batches (zenoh's maximum, default 2) let a fragment be queued
    // without waiting for the link, and a 4 MiB receive buffer reads many batches per call.
    set("transport/link/tx/queue/size/data", "16".into())?;
    set("transport/link/rx/buffer_size", (4usize << 20).to_string())?;
    set("transport/link/tx/queue/batching/enabled", "false".into())?;
    Ok(c)
}

/// zenoh's TLS settings of a learner (its certificate and key, checked) or an actor (the
/// learner's certificate, pinned as its own authority).
fn tls_settings(
    tls: &ZenohTls,
    learner: bool,
) -> Result<Vec<(&'static str, String)>, TransportError> {
    let file = |p: &Path| json(&p.display().to_string());
    let mut settings = if learner {
        let key = tls.private_key.as_deref().ok_or_else(|| {
            setup(
                "zenoh learner over TLS",
                "no private key for its certificate",
            )
        })?;
        tls::check_learner_files(&tls.certificate, key)?;
        vec![
            (
                "transport/link/tls/listen_certificate",
                file(&tls.certificate),
            ),
            ("transport/link/tls/listen_private_key", file(key)),
        ]
    } else {
        tls::read_certificates(&tls.certificate)?;
        vec![(
            "transport/link/tls/root_ca_certificate",
            file(&tls.certificate),
        )]
    };
    // The actor checks that the learner's certificate was made for the address it connects
    // to (see `tls`: zenoh also trusts the web's public roots).
    settings.push(("transport/link/tls/verify_name_on_connect", "true".into()));
    settings.push(("transport/link/tls/enable_mtls", "false".into()));
    Ok(settings)
}

/// Every endpoint of a session is `tls/` with TLS and not without it.
fn check_endpoints(settings: &ZenohSettings, endpoints: &[String]) -> Result<(), TransportError> {
    for endpoint in endpoints {
        let is_tls = endpoint.starts_with("tls/");
        match (&settings.tls, is_tls) {
            (Some(_), false) => {
                return Err(setup(
                    format!("zenoh endpoint {endpoint}"),
                    "is not a TLS endpoint, but this session uses TLS (--tls): use \
                     tls/HOST:PORT, or leave TLS off to speak in clear",
                ))
            }
            (None, true) => {
                return Err(setup(
                    format!("zenoh endpoint {endpoint}"),
                    "is a TLS endpoint: it needs TLS on (--tls)",
                ))
            }
            _ => {}
        }
    }
    Ok(())
}

fn check_prefix(prefix: &str) -> Result<(), TransportError> {
    if prefix.is_empty()
        || prefix
            .chars()
            .any(|ch| matches!(ch, '*' | '$' | '#' | '?') || ch.is_whitespace())
        || prefix.starts_with('/')
        || prefix.ends_with('/')
        || prefix.contains("//")
    {
        return Err(setup(
            format!("zenoh key prefix {prefix:?}"),
            "must be a plain key expression (no `*`, `$`, `#`, `?`, spaces or empty chunks)",
        ));
    }
    Ok(())
}

fn key(settings: &ZenohSettings, suffix: &str) -> String {
    format!("{}/{suffix}", settings.prefix)
}

/// A message as one sample: header bytes, then the payload written in place.
fn encode(message: &Outgoing<'_>) -> Vec<u8> {
    let len = message.payload_len();
    let mut bytes = Vec::with_capacity(HEADER_LEN + len);
    bytes.extend_from_slice(&[0u8; HEADER_LEN]);
    let (header, _) = message.write(&mut bytes.spare_capacity_mut()[..len]);
    // SAFETY: `Outgoing::write` initialised all `len` bytes after the header (its
    // `PayloadWriter::finish` asserts it).
    unsafe { bytes.set_len(HEADER_LEN + len) };
    bytes[..HEADER_LEN].copy_from_slice(&header.to_bytes());
    bytes
}

/// A received sample.
#[derive(Debug, Clone)]
pub struct ZenohReceived {
    header: MessageHeader,
    bytes: SampleBytes,
}

/// A sample's bytes: zenoh's own buffer when it is one contiguous slice (no copy; a large
/// message reassembled from its fragments usually is), else a copy made contiguous.
#[derive(Debug, Clone)]
enum SampleBytes {
    Zenoh(ZBytes),
    Copied(Arc<Vec<u8>>),
}

impl SampleBytes {
    fn as_slice(&self) -> &[u8] {
        match self {
            // One slice, checked when it was taken.
            Self::Zenoh(z) => z.slices().next().unwrap_or(&[]),
            Self::Copied(v) => v,
        }
    }
}

impl ZenohReceived {
    fn from_bytes(bytes: SampleBytes) -> Self {
        // A sample shorter than a header gets an all-zero header, which decode rejects.
        let header = bytes
            .as_slice()
            .get(..HEADER_LEN)
            .map(|h| MessageHeader::from_bytes(h.try_into().expect("HEADER_LEN bytes")))
            .unwrap_or_default();
        Self { header, bytes }
    }

    fn from_sample(sample: &Sample) -> Self {
        let payload = sample.payload();
        let bytes = if payload.slices().count() <= 1 {
            SampleBytes::Zenoh(payload.clone())
        } else {
            SampleBytes::Copied(Arc::new(payload.to_bytes().into_owned()))
        };
        Self::from_bytes(bytes)
    }
}

impl Received for ZenohReceived {
    fn header(&self) -> &MessageHeader {
        &self.header
    }

    fn payload(&self) -> &[u8] {
        self.bytes.as_slice().get(HEADER_LEN..).unwrap_or(&[])
    }
}

/// Puts `bytes` if any subscriber matches; `receivers` counts them (zenoh's matching status
/// says only whether any does).
fn publish(
    publisher: &Publisher<'static>,
    bytes: Vec<u8>,
    receivers: impl FnOnce() -> usize,
) -> Result<Delivery, TransportError> {
    let matching = publisher
        .matching_status()
        .wait()
        .map_err(|e| TransportError::send("matching status", e.to_string()))?
        .matching();
    if !matching {
        return Ok(Delivery::NoReceiver);
    }
    publisher
        .put(ZBytes::from(bytes))
        .wait()
        .map_err(|e| TransportError::send("put", e.to_string()))?;
    Ok(Delivery::Delivered {
        receivers: receivers().max(1),
    })
}

fn publisher(
    session: &Session,
    key: String,
    what: &str,
) -> Result<Publisher<'static>, TransportError> {
    session
        .declare_publisher(key)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| setup(what, e))
}

/// The learner's end over zenoh.
pub struct ZenohLearner {
    // Entities before the session: they are undeclared first.
    up: Subscriber<FifoChannelHandler<Sample>>,
    weights: Publisher<'static>,
    down: Publisher<'static>,
    _latest_queryable: Queryable<()>,
    latest: Arc<Mutex<Option<ZBytes>>>,
    session: Session,
    /// Failed TLS handshakes so far (the first is logged).
    tls_failures: u64,
}

/// The user/password dictionary zenoh reads at open (once: `UsrPwdAuthenticator::from_config`):
/// a 0600 file removed as soon as the session is open, so a learner killed later leaves none.
struct Dictionary(PathBuf);

impl Dictionary {
    fn write(token: &str) -> Result<Self, TransportError> {
        static NEXT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path =
            std::env::temp_dir().join(format!("swarmrl-zenoh-users-{}-{n}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)
            .map_err(|e| setup(format!("zenoh user dictionary {}", path.display()), e))?;
        file.write_all(format!("{TOKEN_USER}:{token}\n").as_bytes())
            .map_err(|e| setup(format!("zenoh user dictionary {}", path.display()), e))?;
        Ok(Self(path))
    }
}

impl Drop for Dictionary {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

impl ZenohLearner {
    /// Opens a session listening on `settings.listen` and declares the learner's entities.
    pub fn new(settings: &ZenohSettings) -> Result<Self, TransportError> {
        check_prefix(&settings.prefix)?;
        if settings.listen.is_empty() {
            return Err(setup("zenoh learner", "no endpoint to listen on"));
        }
        let dictionary = Dictionary::write(&settings.token)?;
        let config = session_config(settings, Some(&dictionary.0))?;
        let session = ::zenoh::open(config).wait().map_err(|e| {
            setup(
                format!("zenoh session listening on {}", settings.listen.join(", ")),
                e,
            )
        })?;
        drop(dictionary);
        let up = session
            .declare_subscriber(key(settings, "up"))
            .wait()
            .map_err(|e| setup("zenoh subscriber (up)", e))?;
        let weights = publisher(
            &session,
            key(settings, "weights"),
            "zenoh weights publisher",
        )?;
        let down = publisher(&session, key(settings, "down"), "zenoh control publisher")?;
        let latest: Arc<Mutex<Option<ZBytes>>> = Arc::default();
        let latest_key = key(settings, "weights/latest");
        let answer = Arc::clone(&latest);
        let reply_key = latest_key.clone();
        let queryable = session
            .declare_queryable(latest_key)
            .callback(move |query| {
                let latest = answer.lock().expect("latest weights lock").clone();
                if let Some(bytes) = latest {
                    if let Err(e) = query.reply(reply_key.clone(), bytes).wait() {
                        tracing::warn!(error = %e, "cannot answer a late joiner's weights query");
                    }
                }
            })
            .wait()
            .map_err(|e| setup("zenoh queryable (weights/latest)", e))?;
        tracing::info!(
            listen = %settings.listen.join(", "),
            prefix = %settings.prefix,
            "zenoh: listening for remote actors"
        );
        Ok(Self {
            up,
            weights,
            down,
            _latest_queryable: queryable,
            latest,
            session,
            tls_failures: 0,
        })
    }
}

impl ZenohLearner {
    /// Sessions connected to the learner's: the actors (each subscribes to weights and control).
    fn actor_sessions(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }
}

impl Drop for ZenohLearner {
    fn drop(&mut self) {
        if self.tls_failures > 1 {
            tracing::info!(
                failed = self.tls_failures,
                "zenoh: TLS handshakes that failed during the run"
            );
        }
        let _ = self.session.close().wait();
    }
}

impl LearnerPort for ZenohLearner {
    type Received = ZenohReceived;

    fn publish_weights(
        &mut self,
        info: WeightsInfo,
        params: &[f32],
        restore: &[u8],
    ) -> Result<Delivery, TransportError> {
        let bytes = encode(&Outgoing::Weights {
            info,
            params,
            restore,
        });
        *self.latest.lock().expect("latest weights lock") = Some(ZBytes::from(bytes.clone()));
        publish(&self.weights, bytes, || self.actor_sessions())
    }

    fn broadcast(&mut self, control: &Control) -> Result<Delivery, TransportError> {
        publish(&self.down, encode(&Outgoing::control(control)), || {
            self.actor_sessions()
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<ZenohReceived>, TransportError> {
        let sample = self
            .up
            .recv_timeout(timeout)
            .map_err(|e| TransportError::receive("zenoh up", e.to_string()))?;
        Ok(sample.as_ref().map(ZenohReceived::from_sample))
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        for (host, remote) in handshakes::take_refused_peers() {
            tracing::warn!(
                peer = %remote,
                "zenoh: refused a peer at {host}: it does not hold this run's token (its further attempts are not logged)"
            );
        }
        let (failed, first) = handshakes::take_tls_failures();
        if failed > 0 {
            self.tls_failures += failed;
            if self.tls_failures == failed {
                tracing::warn!(
                    error = first.as_deref().unwrap_or("unknown"),
                    "zenoh: a TLS handshake with a peer failed: a peer speaking clear TCP (tcp/ \
                     instead of tls/), or one that does not trust this learner's certificate \
                     (zenoh's hint about the open file limit does not apply; further failures \
                     are counted in the log of the learner's exit)"
                );
            }
        }
        Ok(())
    }
}

/// What an actor's callbacks hand to its port.
enum Inbound {
    Control(ZenohReceived),
    Weights(ZenohReceived),
}

/// An actor's end over zenoh.
pub struct ZenohActor {
    up: Publisher<'static>,
    _weights: Subscriber<()>,
    _down: Subscriber<()>,
    inbound: mpsc::Receiver<Inbound>,
    inbound_tx: mpsc::Sender<Inbound>,
    controls: VecDeque<ZenohReceived>,
    latest_weights: Option<ZenohReceived>,
    have_weights: bool,
    last_query: Option<Instant>,
    latest_key: String,
    /// The learner's endpoints, for messages.
    connect: Vec<String>,
    /// This session has been connected to a learner's (a send matched its subscriber or a
    /// message arrived): a refused handshake after that is the learner still tearing down
    /// the old session, not a wrong token (see [`handshakes`]).
    had_session: bool,
    /// A retried refusal was logged since the last delivered send.
    warned_refusal: bool,
    /// The learner's certificate this actor pins, with TLS.
    pinned: Option<PathBuf>,
    session: Session,
}

impl ZenohActor {
    /// Opens a client session towards `settings.connect` (it keeps retrying in the background
    /// until the learner listens) and declares the actor's entities.
    pub fn new(settings: &ZenohSettings, actor_id: u32) -> Result<Self, TransportError> {
        check_prefix(&settings.prefix)?;
        if settings.connect.is_empty() {
            return Err(setup(
                format!("zenoh actor {actor_id}"),
                "no endpoint to connect to",
            ));
        }
        let config = session_config(settings, None)?;
        let session = ::zenoh::open(config).wait().map_err(|e| {
            setup(
                format!("zenoh session towards {}", settings.connect.join(", ")),
                e,
            )
        })?;
        let up = publisher(&session, key(settings, "up"), "zenoh actor publisher")?;
        let (tx, inbound) = mpsc::channel();
        let weights_tx = tx.clone();
        let weights = session
            .declare_subscriber(key(settings, "weights"))
            .callback(move |s| {
                let _ = weights_tx.send(Inbound::Weights(ZenohReceived::from_sample(&s)));
            })
            .wait()
            .map_err(|e| setup("zenoh weights subscriber", e))?;
        let down_tx = tx.clone();
        let down = session
            .declare_subscriber(key(settings, "down"))
            .callback(move |s| {
                let _ = down_tx.send(Inbound::Control(ZenohReceived::from_sample(&s)));
            })
            .wait()
            .map_err(|e| setup("zenoh control subscriber", e))?;
        Ok(Self {
            up,
            _weights: weights,
            _down: down,
            inbound,
            inbound_tx: tx,
            controls: VecDeque::new(),
            latest_weights: None,
            have_weights: false,
            last_query: None,
            latest_key: key(settings, "weights/latest"),
            connect: settings.connect.clone(),
            had_session: false,
            warned_refusal: false,
            pinned: settings.tls.as_ref().map(|t| t.certificate.clone()),
            session,
        })
    }

    /// Until the first weights arrive, asks the learner's queryable for the latest (a late
    /// joiner missed their publication); the answer arrives like a publication.
    fn query_latest_weights(&mut self) {
        if self.have_weights
            || self
                .last_query
                .is_some_and(|t| t.elapsed() < WEIGHTS_QUERY_EVERY)
        {
            return;
        }
        self.last_query = Some(Instant::now());
        let tx = self.inbound_tx.clone();
        let asked = self
            .session
            .get(self.latest_key.as_str())
            .callback(move |reply| {
                if let Ok(sample) = reply.result() {
                    let _ = tx.send(Inbound::Weights(ZenohReceived::from_sample(sample)));
                }
            })
            .wait();
        if let Err(e) = asked {
            tracing::debug!(error = %e, "zenoh: weights query not sent");
        }
    }

    fn file(&mut self, inbound: Inbound) {
        self.had_session = true;
        match inbound {
            Inbound::Control(c) => self.controls.push_back(c),
            Inbound::Weights(w) => {
                self.have_weights = true;
                self.latest_weights = Some(w);
            }
        }
    }

    fn take(&mut self) -> Option<ZenohReceived> {
        self.controls
            .pop_front()
            .or_else(|| self.latest_weights.take())
    }
}

impl ZenohActor {
    /// The learner at `endpoint` presented a certificate this actor does not accept: an error
    /// before this actor ever had a session, a warning (once) after one.
    fn tls_refused(&mut self, endpoint: &str, reason: &str) -> Result<(), TransportError> {
        let pinned = self
            .pinned
            .as_deref()
            .map_or_else(|| "(none)".to_string(), |p| p.display().to_string());
        if !self.had_session && self.session.info().peers_zid().wait().next().is_none() {
            return Err(setup(
                format!("zenoh session towards {endpoint}"),
                format!(
                    "the learner's TLS certificate was refused ({reason}): --tls {pinned} must \
                     be a copy of that learner's RUN_DIR/{}, and the actor must connect to a \
                     name or address the certificate was made for (the learner logs them when \
                     it creates it)",
                    tls::CERTIFICATE_FILE
                ),
            ));
        }
        if !self.warned_refusal {
            self.warned_refusal = true;
            tracing::warn!(
                learner = %endpoint,
                pinned = %pinned,
                reason,
                "zenoh: the learner now presents a certificate this actor does not pin; \
                 retrying until the no-learner timeout"
            );
        }
        Ok(())
    }
}

impl Drop for ZenohActor {
    fn drop(&mut self) {
        let _ = self.session.close().wait();
    }
}

impl ActorPort for ZenohActor {
    type Received = ZenohReceived;

    fn send(&mut self, message: &Outgoing<'_>) -> Result<Delivery, TransportError> {
        let delivery = publish(&self.up, encode(message), || 1)?;
        if delivery.delivered() {
            self.had_session = true;
            self.warned_refusal = false;
        }
        Ok(delivery)
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<ZenohReceived>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.query_latest_weights();
            while let Ok(inbound) = self.inbound.try_recv() {
                self.file(inbound);
            }
            if let Some(m) = self.take() {
                return Ok(Some(m));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Wake up for the next weights query while none have arrived.
            let wait = if self.have_weights {
                deadline - now
            } else {
                (deadline - now).min(WEIGHTS_QUERY_EVERY)
            };
            match self.inbound.recv_timeout(wait) {
                Ok(inbound) => self.file(inbound),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    return Err(TransportError::receive(
                        "zenoh inbound",
                        "the session's callbacks are gone",
                    ))
                }
            }
        }
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        if let Some((endpoint, reason)) = handshakes::take_tls_refusal() {
            self.tls_refused(&endpoint, &reason)?;
        }
        let Some(link) = handshakes::take_refusal() else {
            return Ok(());
        };
        if !self.had_session && self.session.info().peers_zid().wait().next().is_none() {
            return Err(setup(
                format!("zenoh session towards {}", self.connect.join(", ")),
                format!(
                    "the learner at {link} ended the handshake (zenoh reason GENERIC), as it \
                     does for a peer without the run's token: --token must name a copy of the \
                     learner's RUN_DIR/token"
                ),
            ));
        }
        // Held a session before: the learner is still closing it (or a new learner with
        // another token took over; then the actor's no-learner timeout ends it).
        if !self.warned_refusal {
            self.warned_refusal = true;
            tracing::warn!(
                learner = %link,
                "zenoh: the learner ended a reconnection handshake; this actor held a session \
                 with it before, so it is taken as the learner still closing the old one (a \
                 learner with another token would end it the same way); retrying"
            );
        }
        Ok(())
    }
}
