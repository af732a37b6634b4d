//! One behavioural suite, run against both transports: ordering per actor, late joiners get
//! the latest weights, several actors, shutdown, no-receiver reporting, fragment round trip.

use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use protocol::transport::both::Both;
use protocol::transport::inproc::InProcessHub;
use protocol::transport::ipc::{IpcActor, IpcLearner, IpcSettings};
use protocol::transport::zenoh::{tls, ZenohActor, ZenohLearner, ZenohSettings, ZenohTls};
use protocol::transport::{ActorPort, Delivery, LearnerPort, Received, TransportError};
use protocol::{Control, Fragment, FragmentInfo, Message, Outgoing, WeightsInfo};
use trajectory::Dims;

const CONFIG_HASH: u64 = 0x5eed_cafe;
const WAIT: Duration = Duration::from_secs(5);

/// Makes the two ends of one transport. Actor ports are made in the thread that uses them
/// (iceoryx2 ports are `!Send`).
trait Harness: Clone + Send + 'static {
    type Learner: LearnerPort;
    type Actor: ActorPort;
    fn learner(&self) -> Self::Learner;
    fn actor(&self, id: u32) -> Self::Actor;
}

#[derive(Clone)]
struct InProc(InProcessHub);

impl Harness for InProc {
    type Learner = protocol::transport::inproc::InProcessLearner;
    type Actor = protocol::transport::inproc::InProcessActor;
    fn learner(&self) -> Self::Learner {
        self.0.learner()
    }
    fn actor(&self, _id: u32) -> Self::Actor {
        self.0.actor()
    }
}

#[derive(Clone)]
struct Ipc(IpcSettings);

impl Harness for Ipc {
    type Learner = IpcLearner;
    type Actor = IpcActor;
    fn learner(&self) -> Self::Learner {
        IpcLearner::new(&self.0).expect("learner port")
    }
    fn actor(&self, id: u32) -> Self::Actor {
        IpcActor::new(&self.0, id).expect("actor port")
    }
}

fn ipc() -> Ipc {
    // Tests run in parallel and share the iceoryx2 namespace: a unique prefix each.
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    Ipc(IpcSettings::new(format!(
        "swarmrl-test/suite-{}-{n}",
        std::process::id()
    )))
}

/// iceoryx2 with receivers that block at once, without the bounded poll.
fn ipc_no_spin() -> Ipc {
    let Ipc(settings) = ipc();
    Ipc(IpcSettings {
        receive_spin: Duration::ZERO,
        ..settings
    })
}

/// zenoh on loopback: the learner listens on a free port, actors connect to it.
#[derive(Clone)]
struct Zenoh(ZenohSettings);

impl Harness for Zenoh {
    type Learner = ZenohLearner;
    type Actor = ZenohActor;
    fn learner(&self) -> Self::Learner {
        ZenohLearner::new(&self.0).expect("zenoh learner")
    }
    fn actor(&self, id: u32) -> Self::Actor {
        ZenohActor::new(&self.0, id).expect("zenoh actor")
    }
}

fn zenoh() -> Zenoh {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let endpoint = crate::common::loopback_endpoint();
    Zenoh(ZenohSettings {
        listen: vec![endpoint.clone()],
        connect: vec![endpoint],
        ..ZenohSettings::new(
            format!("swarmrl-test/suite-{}-{n}", std::process::id()),
            "a-test-token",
        )
    })
}

/// zenoh over TLS on loopback: the learner presents a certificate made for 127.0.0.1, which
/// the actors pin.
fn zenoh_tls() -> Zenoh {
    static FILES: std::sync::OnceLock<ZenohTls> = std::sync::OnceLock::new();
    let files = FILES.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("swarmrl-suite-tls-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let (cert, key) = (dir.join("learner-cert.pem"), dir.join("learner-key.pem"));
        tls::read_or_create_learner_certificate(&cert, &key, &["127.0.0.1".to_string()]).unwrap();
        ZenohTls::learner(cert, key)
    });
    let Zenoh(settings) = zenoh();
    let endpoint = settings.listen[0].replacen("tcp/", "tls/", 1);
    Zenoh(ZenohSettings {
        listen: vec![endpoint.clone()],
        connect: vec![endpoint],
        tls: Some(files.clone()),
        ..settings
    })
}

/// A learner on iceoryx2 and zenoh at once (`Both`): even actor ids come over iceoryx2, odd
/// ones over zenoh.
#[derive(Clone)]
struct Mixed(Ipc, Zenoh);

enum MixedActor {
    Ipc(Box<IpcActor>),
    Zenoh(Box<ZenohActor>),
}

impl ActorPort for MixedActor {
    type Received = protocol::transport::both::EitherReceived<
        protocol::transport::ipc::IpcReceived,
        protocol::transport::zenoh::ZenohReceived,
    >;
    fn send(&mut self, message: &Outgoing<'_>) -> Result<Delivery, TransportError> {
        match self {
            Self::Ipc(a) => a.send(message),
            Self::Zenoh(a) => a.send(message),
        }
    }
    fn recv(&mut self, timeout: Duration) -> Result<Option<Self::Received>, TransportError> {
        use protocol::transport::both::EitherReceived;
        Ok(match self {
            Self::Ipc(a) => a.recv(timeout)?.map(EitherReceived::First),
            Self::Zenoh(a) => a.recv(timeout)?.map(EitherReceived::Second),
        })
    }
    fn maintain(&mut self) -> Result<(), TransportError> {
        match self {
            Self::Ipc(a) => a.maintain(),
            Self::Zenoh(a) => a.maintain(),
        }
    }
}

impl Harness for Mixed {
    type Learner = Both<IpcLearner, ZenohLearner>;
    type Actor = MixedActor;
    fn learner(&self) -> Self::Learner {
        Both::new(self.0.learner(), self.1.learner())
    }
    fn actor(&self, id: u32) -> Self::Actor {
        if id.is_multiple_of(2) {
            MixedActor::Ipc(Box::new(self.0.actor(id)))
        } else {
            MixedActor::Zenoh(Box::new(self.1.actor(id)))
        }
    }
}

fn mixed() -> Mixed {
    Mixed(ipc(), zenoh())
}

fn inproc() -> InProc {
    InProc(InProcessHub::new())
}

/// Sends `message` until a learner receives it (a new publisher connects within a few sends).
fn send_until_delivered(actor: &mut impl ActorPort, message: &Outgoing<'_>) {
    let deadline = Instant::now() + WAIT;
    while !actor.send(message).unwrap().delivered() {
        assert!(Instant::now() < deadline, "never connected");
        thread::sleep(Duration::from_millis(5));
    }
}

fn heartbeat(actor_id: u32, n: u64) -> Control {
    Control::Heartbeat {
        actor_id,
        nonce: u64::from(actor_id) + 1,
        config_hash: CONFIG_HASH,
        process_id: 1,
        num_envs: 1,
        learner_epoch: 0,
        policy_version: 0,
        fragments_sent: n,
    }
}

/// Receives on the learner until `want` messages arrived or the deadline passed.
fn collect<L: LearnerPort>(learner: &mut L, want: usize) -> Vec<Control> {
    let deadline = Instant::now() + WAIT;
    let mut got = Vec::new();
    while got.len() < want && Instant::now() < deadline {
        if let Some(m) = learner.recv(Duration::from_millis(100)).unwrap() {
            match m.decode(CONFIG_HASH).unwrap() {
                Message::Control(c) => got.push(c),
                other => panic!("unexpected {other:?}"),
            }
        }
    }
    got
}

fn ordering_per_actor<H: Harness>(h: H) {
    let mut learner = h.learner();
    let per_actor = 40u64;
    let actors: Vec<_> = (0..3u32)
        .map(|id| {
            let h = h.clone();
            thread::spawn(move || {
                let mut port = h.actor(id);
                for n in 0..per_actor {
                    // Retry while the learner's subscriber is not yet connected.
                    let deadline = Instant::now() + WAIT;
                    while !port
                        .send(&Outgoing::control(&heartbeat(id, n)))
                        .unwrap()
                        .delivered()
                    {
                        assert!(
                            Instant::now() < deadline,
                            "actor {id} never reached the learner"
                        );
                        thread::sleep(Duration::from_millis(5));
                    }
                }
            })
        })
        .collect();
    let got = collect(&mut learner, 3 * per_actor as usize);
    for a in actors {
        a.join().unwrap();
    }
    assert_eq!(got.len(), 3 * per_actor as usize, "lossless");
    let mut next = [0u64; 3];
    for c in got {
        let Control::Heartbeat {
            actor_id,
            fragments_sent,
            ..
        } = c
        else {
            panic!("{c:?}")
        };
        assert_eq!(
            fragments_sent, next[actor_id as usize],
            "actor {actor_id} out of order"
        );
        next[actor_id as usize] += 1;
    }
}

/// Waits for weights on an actor port; returns their version and parameters.
fn recv_weights<A: ActorPort>(port: &mut A) -> Option<(u64, Vec<f32>)> {
    let deadline = Instant::now() + WAIT;
    while Instant::now() < deadline {
        if let Some(m) = port.recv(Duration::from_millis(100)).unwrap() {
            if let Message::Weights(w) = m.decode(CONFIG_HASH).unwrap() {
                return Some((w.info.policy_version, w.to_vec()));
            }
        }
    }
    None
}

fn weights(version: u64) -> (WeightsInfo, Vec<f32>) {
    let info = WeightsInfo {
        learner_epoch: 7,
        policy_version: version,
        layout_hash: 11,
        config_hash: CONFIG_HASH,
        steps_per_env: 0,
    };
    (
        info,
        (0..1000).map(|i| i as f32 * 0.5 + version as f32).collect(),
    )
}

fn late_joiner_gets_latest_weights_and_every_actor_gets_shutdown<H: Harness>(h: H) {
    let mut learner = h.learner();
    for v in 1..=3 {
        let (info, params) = weights(v);
        learner.publish_weights(info, &params, &[]).unwrap();
    }
    let (to_main, from_actors) = mpsc::channel();
    let (go_tx, go_rx) = mpsc::channel::<()>();
    let go_rx = std::sync::Arc::new(std::sync::Mutex::new(go_rx));
    let actors: Vec<_> = (0..2u32)
        .map(|id| {
            let (h, to_main, go_rx) = (h.clone(), to_main.clone(), go_rx.clone());
            thread::spawn(move || {
                let mut port = h.actor(id);
                to_main.send(("joined", id, 0)).unwrap();
                let (v, params) =
                    recv_weights(&mut port).expect("latest weights for a late joiner");
                assert_eq!(params, weights(v).1);
                to_main.send(("weights", id, v)).unwrap();
                go_rx.lock().unwrap().recv().unwrap();
                let (v, _) = recv_weights(&mut port).expect("new weights");
                to_main.send(("weights", id, v)).unwrap();
                // Then the shutdown.
                let deadline = Instant::now() + WAIT;
                loop {
                    assert!(Instant::now() < deadline, "no shutdown");
                    if let Some(m) = port.recv(Duration::from_millis(100)).unwrap() {
                        if let Message::Control(Control::Shutdown { reason, .. }) =
                            m.decode(CONFIG_HASH).unwrap()
                        {
                            to_main.send(("shutdown", id, reason.len() as u64)).unwrap();
                            return;
                        }
                    }
                }
            })
        })
        .collect();
    let pump = |learner: &mut H::Learner, want: &str, n: usize| {
        let mut got = Vec::new();
        let deadline = Instant::now() + WAIT;
        while got.len() < n {
            assert!(Instant::now() < deadline, "waiting for {want}");
            learner.maintain().unwrap();
            while let Ok(event) = from_actors.recv_timeout(Duration::from_millis(20)) {
                assert!(
                    want.is_empty() || event.0 == want,
                    "{event:?} while waiting for {want}"
                );
                got.push(event);
            }
        }
        got
    };
    let got = pump(&mut learner, "", 4);
    assert_eq!(got.iter().filter(|e| e.0 == "joined").count(), 2, "{got:?}");
    let first: Vec<_> = got.iter().filter(|e| e.0 == "weights").collect();
    assert_eq!(first.len(), 2);
    assert!(
        first.iter().all(|e| e.2 == 3),
        "late joiners get the latest: {got:?}"
    );
    let (info, params) = weights(4);
    assert_eq!(
        learner.publish_weights(info, &params, &[]).unwrap(),
        Delivery::Delivered { receivers: 2 }
    );
    go_tx.send(()).unwrap();
    go_tx.send(()).unwrap();
    let got = pump(&mut learner, "weights", 2);
    assert!(got.iter().all(|e| e.2 == 4), "{got:?}");
    let shutdown = Control::Shutdown {
        learner_epoch: 7,
        reason: "done".into(),
    };
    assert!(learner.broadcast(&shutdown).unwrap().delivered());
    pump(&mut learner, "shutdown", 2);
    for a in actors {
        a.join().unwrap();
    }
}

fn nobody_listening_is_reported<H: Harness>(h: H) {
    let mut actor = h.actor(0);
    assert_eq!(
        actor.send(&Outgoing::control(&heartbeat(0, 0))).unwrap(),
        Delivery::NoReceiver
    );
    assert!(
        actor.recv(Duration::from_millis(50)).unwrap().is_none(),
        "nothing to receive"
    );
    drop(actor);
    let mut learner = h.learner();
    let (info, params) = weights(1);
    assert_eq!(
        learner.publish_weights(info, &params, &[]).unwrap(),
        Delivery::NoReceiver
    );
    assert!(learner.recv(Duration::from_millis(50)).unwrap().is_none());
}

fn sample_fragment(actor_id: u32, sequence: u64) -> Fragment {
    let (num_envs, num_steps) = (2, 3);
    let dims = Dims {
        num_uavs: 2,
        num_subcarriers: 2,
        num_users: 4,
        observation_len: 5,
    };
    let info = FragmentInfo {
        actor_id,
        learner_epoch: 7,
        policy_version: 1,
        sequence,
        config_hash: CONFIG_HASH,
        nonce: u64::from(actor_id) + 1,
    };
    let rows = num_envs * num_steps;
    let mut f = Fragment::with_capacity(info, dims, num_envs, num_steps);
    f.env_ids = vec![0, 1];
    f.batch.transitions.observations = (0..rows * 5).map(|i| i as f32 / 7.0).collect();
    f.batch.transitions.assignments = (0..rows * 4).map(|i| (i % 5) as u16).collect();
    f.batch.transitions.continuous = (0..rows * 12).map(|i| -(i as f32)).collect();
    f.batch.transitions.log_probs = (0..rows * 2).map(|i| -0.1 * i as f32).collect();
    // Each row's four choices are four of the five options (K = 4 is idle): nothing held back.
    f.batch.transitions.start_masks = vec![0; rows];
    f.batch.transitions.rewards = (0..rows).map(|i| i as f32).collect();
    f.batch.transitions.dones = (0..rows).map(|i| u8::from(i == rows - 1)).collect();
    f.batch.next_observations = vec![0.25; 10];
    f.check_lengths().unwrap();
    f
}

fn fragments_arrive_intact<H: Harness>(h: H) {
    let mut learner = h.learner();
    let h2 = h.clone();
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let actor = thread::spawn(move || {
        let mut port = h2.actor(5);
        for seq in 0..4 {
            let f = sample_fragment(5, seq);
            let deadline = Instant::now() + WAIT;
            while !port.send(&Outgoing::Fragment(&f)).unwrap().delivered() {
                assert!(Instant::now() < deadline);
                thread::sleep(Duration::from_millis(5));
            }
        }
        // Stay connected until the learner has read everything: over iceoryx2, samples of a
        // publisher that is gone before the subscriber ever connected to it are lost.
        done_rx.recv_timeout(WAIT).ok();
    });
    let mut seen = 0;
    let deadline = Instant::now() + WAIT;
    while seen < 4 && Instant::now() < deadline {
        if let Some(m) = learner.recv(Duration::from_millis(100)).unwrap() {
            let Message::Fragment(view) = m.decode(CONFIG_HASH).unwrap() else {
                panic!()
            };
            assert_eq!(view.to_fragment(), sample_fragment(5, seen));
            seen += 1;
        }
    }
    done_tx.send(()).unwrap();
    actor.join().unwrap();
    assert_eq!(seen, 4);
}

macro_rules! suite {
    ($module:ident, $make:expr) => {
        mod $module {
            use super::*;
            #[test]
            fn ordering_per_actor_is_kept() {
                ordering_per_actor($make);
            }
            #[test]
            fn late_joiners_get_latest_weights_and_all_get_shutdown() {
                late_joiner_gets_latest_weights_and_every_actor_gets_shutdown($make);
            }
            #[test]
            fn no_receiver_is_reported() {
                nobody_listening_is_reported($make);
            }
            #[test]
            fn fragments_round_trip() {
                fragments_arrive_intact($make);
            }
        }
    };
}

suite!(in_process, inproc());
suite!(iceoryx2, ipc());
suite!(iceoryx2_no_spin, ipc_no_spin());
suite!(zenoh_loopback, zenoh());
suite!(zenoh_tls_loopback, zenoh_tls());
suite!(iceoryx2_and_zenoh, mixed());

/// The receive spin never outlasts the timeout, and a message sent while a receiver spins is
/// taken (here the spin is far longer than the test, so only the poll can take it).
#[test]
fn iceoryx2_receive_spin_is_bounded_by_the_timeout_and_takes_messages() {
    let Ipc(mut settings) = ipc();
    settings.receive_spin = Duration::from_secs(600);
    let mut learner = IpcLearner::new(&settings).unwrap();
    let start = Instant::now();
    assert!(learner.recv(Duration::from_millis(20)).unwrap().is_none());
    assert!(
        start.elapsed() < WAIT,
        "spun for {:?} past a 20 ms timeout",
        start.elapsed()
    );

    let actor_settings = settings.clone();
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let actor = thread::spawn(move || {
        let mut actor = IpcActor::new(&actor_settings, 3).unwrap();
        let message = Outgoing::control(&heartbeat(3, 7));
        send_until_delivered(&mut actor, &message);
        // iceoryx2 drops the samples of a publisher that goes away before the subscriber
        // has mapped its segment: stay until the learner has the message.
        let _ = done_rx.recv_timeout(WAIT * 2);
    });
    let received = learner.recv(WAIT).unwrap();
    let _ = done_tx.send(());
    let received = received.expect("the heartbeat");
    match received.decode(CONFIG_HASH).unwrap() {
        Message::Control(c) => assert_eq!(c, heartbeat(3, 7)),
        _ => panic!("expected the heartbeat"),
    }
    actor.join().unwrap();
}

/// A learner that stops reading (dead or stuck) must not block an actor forever: once the
/// learner's buffer is full, a send gives up after the send timeout and says nobody got it.
#[test]
fn iceoryx2_full_learner_buffer_times_out_instead_of_blocking() {
    let Ipc(mut settings) = ipc();
    settings.up_buffer = 2;
    settings.send_timeout = Duration::from_millis(150);
    let mut learner = IpcLearner::new(&settings).unwrap();
    let mut actor = IpcActor::new(&settings, 0).unwrap();
    let message = Outgoing::control(&heartbeat(0, 0));
    send_until_delivered(&mut actor, &message);
    // The learner reads once (so it is connected), then stops reading.
    assert!(learner.recv(WAIT).unwrap().is_some());
    for _ in 0..2 {
        assert!(actor.send(&message).unwrap().delivered(), "fits the buffer");
    }
    let start = Instant::now();
    let third = actor.send(&message).unwrap();
    let waited = start.elapsed();
    assert_eq!(third, Delivery::NoReceiver);
    assert!(
        waited >= Duration::from_millis(150),
        "waited {waited:?} before giving up"
    );
    assert!(
        waited < Duration::from_secs(2),
        "waited {waited:?}: blocked"
    );
    // Once the learner reads again, sends are delivered again.
    assert!(learner.recv(WAIT).unwrap().is_some());
    assert!(actor.send(&message).unwrap().delivered());
}

/// A signal that interrupts a receiver's wait (SIGCHLD of an exiting actor, SIGCONT after a
/// pause, SIGWINCH) is no transport failure: the wait goes on, and the message sent after the
/// signals is received. (A learner died of `receive failed (wait): InterruptSignal` when its
/// actors exited during a wait.)
#[test]
fn iceoryx2_a_wait_interrupted_by_signals_goes_on_and_receives() {
    extern "C" fn ignore(_: libc::c_int) {}
    // SAFETY: a handler that does nothing, for SIGUSR2, which nothing else in this process
    // uses; without SA_RESTART, so the signal interrupts the blocking wait (EINTR).
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = ignore as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::sigemptyset(&mut action.sa_mask);
        action.sa_flags = 0;
        assert_eq!(
            libc::sigaction(libc::SIGUSR2, &action, std::ptr::null_mut()),
            0
        );
    }
    let Ipc(mut settings) = ipc();
    settings.receive_spin = Duration::ZERO;
    let mut learner = IpcLearner::new(&settings).unwrap();
    // SAFETY: pthread_self has no preconditions.
    let receiving_thread = unsafe { libc::pthread_self() };
    let (done_tx, done_rx) = mpsc::channel::<()>();
    let (signalled_tx, signalled_rx) = mpsc::channel::<usize>();
    let actor = thread::spawn(move || {
        // Signals while the learner waits and nothing has been sent yet.
        let mut delivered = 0;
        for _ in 0..5 {
            thread::sleep(Duration::from_millis(40));
            // SAFETY: the receiving thread is alive: it waits for the message sent below.
            if unsafe { libc::pthread_kill(receiving_thread, libc::SIGUSR2) } == 0 {
                delivered += 1;
            }
        }
        signalled_tx.send(delivered).unwrap();
        let mut actor = IpcActor::new(&settings, 3).unwrap();
        let message = Outgoing::control(&heartbeat(3, 7));
        send_until_delivered(&mut actor, &message);
        // Stay until the learner has the message (see the receive-spin test).
        let _ = done_rx.recv_timeout(WAIT * 2);
    });
    let received = learner
        .recv(WAIT)
        .expect("an interrupted wait is not an error");
    let _ = done_tx.send(());
    assert_eq!(signalled_rx.recv().unwrap(), 5, "every signal was sent");
    match received
        .expect("the heartbeat")
        .decode(CONFIG_HASH)
        .unwrap()
    {
        Message::Control(c) => assert_eq!(c, heartbeat(3, 7)),
        _ => panic!("expected the heartbeat"),
    }
    actor.join().unwrap();
}
