//! Failed zenoh handshakes, told in swarmrl's words and named by address.
//!
//! zenoh refuses a peer without the run's token inside its handshake and says so only in its
//! own debug log, without the peer's address; the refused side sees an error that does not say
//! why. zenoh has no API for failed handshakes, so [`layer`] (a `tracing` layer, installed by
//! the learner and actor binaries) reads zenoh's establishment events:
//! * learner: "Accepting link… L" (the peer's address is L's remote end), then either "New
//!   transport link accepted" or a user/password failure. A failure is paired with the oldest
//!   link still in its handshake, which is exact unless two peers handshake in the same moment.
//!   Each refused host is reported once ([`take_refused_peers`], logged by
//!   [`super::ZenohLearner`]'s housekeeping: a layer cannot log from inside a log event).
//! * actor: "Received a close message (reason GENERIC) in response to an OpenSyn", which is
//!   how the learner's side ends a handshake whose authentication failed
//!   ([`take_refusal`]). zenoh ends a handshake the same way when it arrives while the
//!   learner is still tearing down its previous session with this peer (the transport is
//!   marked closed but not yet removed), which is what happens when an actor reconnects the
//!   moment the learner drops a dead link. The wire cannot tell the two apart, so
//!   [`super::ZenohActor`] decides from its history: a refusal before it ever had a session
//!   is a wrong token (an error, no retry); after one it is that race (retried).
//!
//! * actor over TLS: "Unable to connect to configured peer P! … invalid peer certificate: …",
//!   rustls's verdict on the learner's certificate (not the pinned one, or not made for the
//!   address connected to) ([`take_tls_refusal`]).
//! * learner over TLS: a failed TLS handshake, which zenoh reports with a hint about the open
//!   file limit that does not apply (a peer speaking clear TCP, or one that does not trust this
//!   learner's certificate) ([`take_tls_failures`]).
//!
//! Without the layer both still hold (the peer cannot connect); only the messages are missing.

use std::collections::{HashSet, VecDeque};
use std::fmt::Write as _;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::{Context, Layer};

/// zenoh's module that logs each incoming link before its handshake.
const MANAGER_TARGET: &str = "zenoh_transport::unicast::manager";
/// zenoh's module of the accepting (learner's) side of a handshake.
const ACCEPT_TARGET: &str = "zenoh_transport::unicast::establishment::accept";
/// zenoh's module of the opening (actor's) side of a handshake.
const OPEN_TARGET: &str = "zenoh_transport::unicast::establishment::open";
/// zenoh's module that connects to the configured endpoints (the actor's side).
const CONNECT_TARGET: &str = "zenoh::net::runtime::orchestrator";
/// zenoh's TLS link module (the learner's side of a TLS handshake).
const TLS_TARGET: &str = "zenoh_link_tls::unicast";
/// A link still in its handshake after this long has failed some other way (zenoh's accept
/// timeout is 10 s); it is forgotten.
const PENDING_FOR: Duration = Duration::from_secs(30);

/// What the layer has seen, shared by every session of the process.
#[derive(Default)]
struct Seen {
    /// Remote ends of incoming links in their handshake, oldest first.
    pending: VecDeque<(String, Instant)>,
    /// Hosts already reported as refused.
    reported: HashSet<String>,
    /// Refusals not yet logged: (host, the link's remote end).
    unlogged: Vec<(String, String)>,
    /// The actor side: the learner's address on a link where it ended the handshake, until
    /// taken.
    refused_on: Option<String>,
    /// The actor side over TLS: the endpoint and rustls's verdict on the learner's
    /// certificate, until taken.
    tls_refused: Option<(String, String)>,
    /// The learner side over TLS: failed TLS handshakes not yet taken, and the first one's
    /// message.
    tls_failures: (u64, Option<String>),
}

static SEEN: Mutex<Option<Seen>> = Mutex::new(None);

fn with_seen<T>(f: impl FnOnce(&mut Seen) -> T) -> T {
    let mut guard = SEEN.lock().unwrap_or_else(|p| p.into_inner());
    f(guard.get_or_insert_with(Seen::default))
}

/// The layer that watches zenoh's handshakes; add it to the process's subscriber.
pub fn layer<S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>>() -> impl Layer<S>
{
    Handshakes.with_filter(
        Targets::new()
            .with_target(MANAGER_TARGET, Level::TRACE)
            .with_target(ACCEPT_TARGET, Level::DEBUG)
            .with_target(OPEN_TARGET, Level::ERROR)
            .with_target(CONNECT_TARGET, Level::DEBUG)
            .with_target(TLS_TARGET, Level::WARN),
    )
}

/// The endpoint and rustls's reason, when the learner's certificate was not accepted by this
/// process's TLS session since the last call.
pub fn take_tls_refusal() -> Option<(String, String)> {
    with_seen(|s| s.tls_refused.take())
}

/// How many TLS handshakes with this (learner) process failed since the last call, and the
/// first one's error.
pub fn take_tls_failures() -> (u64, Option<String>) {
    with_seen(|s| std::mem::take(&mut s.tls_failures))
}

/// Hosts refused since the last call, each at most once per process: (host, remote end of
/// the link it came on).
pub fn take_refused_peers() -> Vec<(String, String)> {
    with_seen(|s| std::mem::take(&mut s.unlogged))
}

/// The learner's end (`tcp/HOST:PORT`) of a link on which it ended this process's handshake
/// (as it does for a wrong token) since the last call.
pub fn take_refusal() -> Option<String> {
    with_seen(|s| s.refused_on.take())
}

struct Handshakes;

#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }

    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

/// The host of a locator such as `tcp/10.0.0.2:45678` or `tcp/[::1]:45678`.
fn host_of(locator: &str) -> String {
    let address = locator.split_once('/').map_or(locator, |(_, a)| a);
    let address = address.split('#').next().unwrap_or(address);
    match address.rsplit_once(':') {
        Some((host, port)) if port.chars().all(|c| c.is_ascii_digit()) => host
            .trim_start_matches('[')
            .trim_end_matches(']')
            .to_string(),
        _ => address.to_string(),
    }
}

/// Applies one of zenoh's messages from `target` to what was seen.
fn observe(seen: &mut Seen, target: &str, message: &str, now: Instant) {
    seen.pending
        .retain(|(_, t)| now.duration_since(*t) < PENDING_FOR);
    if target.starts_with(MANAGER_TARGET) {
        // "Accepting link... tcp/LOCAL => tcp/REMOTE"
        if let Some(link) = message.strip_prefix("Accepting link... ") {
            let remote = link.rsplit("=> ").next().unwrap_or(link).trim();
            seen.pending.push_back((remote.to_string(), now));
        }
    } else if target.starts_with(ACCEPT_TARGET) {
        if message.starts_with("New transport link accepted") {
            // The message names the link; without a match the oldest is taken (it finished).
            match seen.pending.iter().position(|(r, _)| message.contains(r)) {
                Some(i) => {
                    seen.pending.remove(i);
                }
                None => {
                    seen.pending.pop_front();
                }
            }
        } else if message.contains("UsrPwd extension") {
            let remote = seen
                .pending
                .pop_front()
                .map_or_else(|| "an unknown address".to_string(), |(r, _)| r);
            let host = host_of(&remote);
            if seen.reported.insert(host.clone()) {
                seen.unlogged.push((host, remote));
            }
        }
    } else if target.starts_with(CONNECT_TARGET) {
        // "Unable to connect to configured peer tls/H:P! Can not create a new TLS link bound
        // to …: invalid peer certificate: UnknownIssuer. Retry in 1s."
        let (Some(rest), Some(at)) = (
            message.strip_prefix("Unable to connect to configured peer "),
            message.find("invalid peer certificate"),
        ) else {
            return;
        };
        let peer = rest.split_once("! ").map_or(rest, |(p, _)| p);
        let reason = &message[at..];
        let reason = reason.rsplit_once(". Retry in").map_or(reason, |(r, _)| r);
        // zenoh's errors end with the source position they were made at.
        let reason = reason.split_once(" at /").map_or(reason, |(r, _)| r);
        seen.tls_refused = Some((peer.to_string(), reason.to_string()));
    } else if target.starts_with(TLS_TARGET)
        && message.contains("Hint: increase the system open file limit")
    {
        let (count, first) = &mut seen.tls_failures;
        *count += 1;
        first.get_or_insert_with(|| {
            message
                .split_once(". Hint:")
                .map_or(message, |(m, _)| m)
                .to_string()
        });
    } else if target.starts_with(OPEN_TARGET)
        && message.contains("(reason GENERIC) in response to an OpenSyn")
    {
        // "... on: TransportLinkUnicast { link: Link { src: tcp/A, dst: tcp/B, ... } ... }"
        let link = message.split_once(" on: ").map_or(message, |(_, l)| l);
        let learner = link
            .split_once("dst: ")
            .and_then(|(_, rest)| rest.split([',', ' ', '}']).next())
            .unwrap_or(link);
        seen.refused_on.get_or_insert(learner.to_string());
    }
}

impl<S: Subscriber> Layer<S> for Handshakes {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let mut message = Message::default();
        event.record(&mut message);
        let target = event.metadata().target();
        with_seen(|s| observe(s, target, &message.0, Instant::now()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FAILED: &str = "UsrPwd extension - Recv OpenSyn. Invalid password.";

    #[test]
    fn hosts_of_locators() {
        assert_eq!(host_of("tcp/10.213.4.2:45678"), "10.213.4.2");
        assert_eq!(host_of("tcp/[::1]:7447"), "::1");
        assert_eq!(host_of("an unknown address"), "an unknown address");
    }

    #[test]
    fn a_failed_handshake_names_its_host_once() {
        let mut s = Seen::default();
        let t = Instant::now();
        let accept = |s: &mut Seen, remote: &str| {
            let m = format!("Accepting link... tcp/10.0.0.1:7447 => tcp/{remote}");
            observe(s, MANAGER_TARGET, &m, t);
        };
        // A good peer, then an intruder retrying three times from new ports.
        accept(&mut s, "10.0.0.2:40000");
        observe(
            &mut s,
            ACCEPT_TARGET,
            "New transport link accepted from 1a to 2b: Link { src: tcp/10.0.0.1:7447, dst: tcp/10.0.0.2:40000 }",
            t,
        );
        for port in [50000, 50001, 50002] {
            accept(&mut s, &format!("10.0.0.9:{port}"));
            observe(&mut s, ACCEPT_TARGET, FAILED, t);
        }
        assert_eq!(
            std::mem::take(&mut s.unlogged),
            vec![("10.0.0.9".to_string(), "tcp/10.0.0.9:50000".to_string())]
        );
        assert!(s.pending.is_empty(), "{:?}", s.pending);
        // Another host is reported too; an unrelated message changes nothing.
        accept(&mut s, "10.0.0.7:1234");
        observe(&mut s, ACCEPT_TARGET, "something else", t);
        observe(&mut s, ACCEPT_TARGET, FAILED, t);
        assert_eq!(s.unlogged.len(), 1);
        assert_eq!(s.unlogged[0].0, "10.0.0.7");
        assert_eq!(s.refused_on, None);
    }

    #[test]
    fn stale_links_are_forgotten() {
        let mut s = Seen::default();
        let t = Instant::now();
        observe(
            &mut s,
            MANAGER_TARGET,
            "Accepting link... tcp/a:1 => tcp/10.0.0.3:9",
            t,
        );
        // Pending at first, and still just before its time runs out ...
        assert_eq!(s.pending.len(), 1);
        assert_eq!(s.pending[0].0, "tcp/10.0.0.3:9");
        observe(
            &mut s,
            ACCEPT_TARGET,
            "",
            t + PENDING_FOR - Duration::from_millis(1),
        );
        assert_eq!(s.pending.len(), 1, "forgotten before PENDING_FOR");
        // ... forgotten once it has: a refusal then names no stale link.
        observe(&mut s, ACCEPT_TARGET, "", t + PENDING_FOR);
        assert!(s.pending.is_empty(), "{:?}", s.pending);
        observe(&mut s, ACCEPT_TARGET, FAILED, t + PENDING_FOR);
        assert_eq!(s.unlogged[0].1, "an unknown address");
    }

    #[test]
    fn tls_verdicts_are_read_from_zenohs_messages() {
        let mut s = Seen::default();
        let t = Instant::now();
        // A refused certificate, in the actor's connect loop; other connect failures are not.
        observe(
            &mut s,
            CONNECT_TARGET,
            "Unable to connect to configured peer tcp/10.0.0.1:7447! Connection refused. Retry in 1s.",
            t,
        );
        assert_eq!(s.tls_refused, None);
        observe(
            &mut s,
            CONNECT_TARGET,
            "Unable to connect to configured peer tls/10.0.0.1:7447! Can not create a new TLS \
             link bound to IpAddress(V4(Ipv4Addr([10, 0, 0, 1]))): invalid peer certificate: \
             UnknownIssuer. Retry in 1s.",
            t,
        );
        assert_eq!(
            s.tls_refused.take(),
            Some((
                "tls/10.0.0.1:7447".to_string(),
                "invalid peer certificate: UnknownIssuer".to_string()
            ))
        );
        // The learner's failed handshakes: counted, the first one kept, zenoh's hint cut.
        for _ in 0..3 {
            observe(
                &mut s,
                TLS_TARGET,
                "received corrupt message of type InvalidContentType. Hint: increase the \
                 system open file limit.",
                t,
            );
        }
        assert_eq!(
            std::mem::take(&mut s.tls_failures),
            (
                3,
                Some("received corrupt message of type InvalidContentType".to_string())
            )
        );
    }

    #[test]
    fn the_actor_side_sees_the_learner_end_its_handshake() {
        let mut s = Seen::default();
        let t = Instant::now();
        observe(
            &mut s,
            OPEN_TARGET,
            "Received a close message (reason MAX_LINKS) in response to an OpenSyn on: x",
            t,
        );
        assert_eq!(s.refused_on, None);
        observe(
            &mut s,
            OPEN_TARGET,
            "Received a close message (reason GENERIC) in response to an OpenSyn on: \
             TransportLinkUnicast { link: Link { src: tcp/10.0.0.2:5, dst: tcp/10.0.0.1:7447, \
             mtu: 65160 }, config: .. }",
            t,
        );
        assert_eq!(s.refused_on.as_deref(), Some("tcp/10.0.0.1:7447"));
        // The first refusal is kept until taken; a later one is seen again after that.
        observe(
            &mut s,
            OPEN_TARGET,
            "Received a close message (reason GENERIC) in response to an OpenSyn on: \
             TransportLinkUnicast { link: Link { src: tcp/10.0.0.2:6, dst: tcp/10.0.0.8:7447 } }",
            t,
        );
        assert_eq!(s.refused_on.take().as_deref(), Some("tcp/10.0.0.1:7447"));
        observe(
            &mut s,
            OPEN_TARGET,
            "Received a close message (reason GENERIC) in response to an OpenSyn on: \
             TransportLinkUnicast { link: Link { src: tcp/10.0.0.2:7, dst: tcp/10.0.0.8:7447 } }",
            t,
        );
        assert_eq!(s.refused_on.as_deref(), Some("tcp/10.0.0.8:7447"));
    }
}
