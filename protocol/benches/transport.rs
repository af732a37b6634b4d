//! One-way latency of the two payloads that matter, over iceoryx2, zenoh (loopback TCP),
//! Unix-socket and TCP-socket baselines written for this bench (the same send, read and
//! validation over a plain stream), and the in-process physical reference (write the message
//! into a buffer and read/validate it in the same thread: the same work minus the transfer).
//!
//! `cargo bench -p protocol --bench transport`
//!
//! * `transport_fragment` — a 256 KB fragment, actor → learner, with the learner's default
//!   receive spin and with none (every message then pays a blocked thread's wake-up);
//! * `transport_weights` — 1.25 MB of weights, learner → 2 actors (until both have read it).
//!
//! Latency is measured from just before the send to the moment the receiver has validated the
//! whole message (`decode`: checksum, NaN scan, layout), with both ends' clocks the same
//! `Instant`; the ends are threads of this process with their own iceoryx2 nodes, which go
//! through shared memory exactly as separate processes do.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::unix::net::UnixStream;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use protocol::header::HEADER_LEN;
use protocol::transport::ipc::{IpcActor, IpcLearner, IpcSettings, DEFAULT_RECEIVE_SPIN};
use protocol::transport::zenoh::{ZenohActor, ZenohLearner, ZenohSettings};
use protocol::transport::{ActorPort, LearnerPort, Received};
use protocol::{decode, Fragment, FragmentInfo, Message, MessageHeader, Outgoing, WeightsInfo};
use trajectory::Dims;

const HASH: u64 = 1;
const WEIGHT_PARAMS: usize = 1_250_000 / 4;

fn fragment() -> Fragment {
    // 4 envs × 193 steps of the default scenario: ≈ 256 KB.
    let (num_envs, num_steps) = (4, 193);
    let dims = Dims {
        num_uavs: 3,
        num_subcarriers: 3,
        num_users: 9,
        observation_len: 37,
    };
    let rows = num_envs * num_steps;
    let mut f = Fragment::with_capacity(
        FragmentInfo {
            config_hash: HASH,
            ..Default::default()
        },
        dims,
        num_envs,
        num_steps,
    );
    f.env_ids = vec![0, 1, 2, 3];
    f.batch.transitions.observations = (0..rows * 37).map(|i| (i % 97) as f32 / 97.0).collect();
    f.batch.transitions.assignments = (0..rows * 9).map(|i| (i % 10) as u16).collect();
    f.batch.transitions.continuous = vec![0.3; rows * 21];
    f.batch.transitions.log_probs = vec![-2.0; rows * 3];
    // Each row's nine choices are nine of the ten options (K = 9 is idle): none is held back.
    f.batch.transitions.start_masks = vec![0; rows];
    f.batch.transitions.rewards = vec![0.05; rows];
    f.batch.transitions.dones = vec![0; rows];
    f.batch.next_observations = vec![0.5; 4 * 37];
    f.check_lengths().unwrap();
    f
}

fn weights() -> Vec<f32> {
    (0..WEIGHT_PARAMS)
        .map(|i| (i % 1000) as f32 * 1e-3)
        .collect()
}

fn validate(header: &MessageHeader, payload: &[u8]) {
    match decode(header, payload, HASH).expect("valid message") {
        Message::Fragment(v) => assert!(v.shape.rows() > 0),
        Message::Weights(w) => assert!(!w.is_empty()),
        Message::Control(_) => {}
    }
}

fn prefix() -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "swarmrl-bench/{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// The physical reference: write the message into a buffer, then read and validate it.
fn reference(message: &Outgoing<'_>, iters: u64) -> Duration {
    let mut buf = vec![std::mem::MaybeUninit::<u8>::uninit(); message.payload_len()];
    let start = Instant::now();
    for _ in 0..iters {
        let (header, payload) = message.write(&mut buf);
        validate(&header, payload);
    }
    start.elapsed()
}

/// A connected byte stream: one end written by the sender, the other read by a receiver.
trait StreamPair: Read + Write + Send + Sized + 'static {
    fn pair() -> (Self, Self);
}

impl StreamPair for UnixStream {
    fn pair() -> (Self, Self) {
        UnixStream::pair().unwrap()
    }
}

impl StreamPair for TcpStream {
    /// Loopback TCP without Nagle's delay, as a plain-socket transport would use it.
    fn pair() -> (Self, Self) {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let w = TcpStream::connect(listener.local_addr().unwrap()).unwrap();
        let (r, _) = listener.accept().unwrap();
        w.set_nodelay(true).unwrap();
        r.set_nodelay(true).unwrap();
        (w, r)
    }
}

/// Socket baseline (Unix or TCP): header bytes + payload over a stream, read into a reused
/// buffer and validated.
fn socket<S: StreamPair>(message: &Outgoing<'_>, receivers: usize, iters: u64) -> Duration {
    let (done_tx, done_rx) = mpsc::channel::<Instant>();
    let mut writers = Vec::new();
    let mut readers = Vec::new();
    for _ in 0..receivers {
        let (w, mut r) = S::pair();
        writers.push(w);
        let done_tx = done_tx.clone();
        readers.push(thread::spawn(move || {
            let mut head = [0u8; HEADER_LEN];
            let mut payload = Vec::new();
            while r.read_exact(&mut head).is_ok() {
                let header = MessageHeader::from_bytes(&head);
                payload.resize(header.payload_len as usize, 0);
                r.read_exact(&mut payload).unwrap();
                validate(&header, &payload);
                done_tx.send(Instant::now()).unwrap();
            }
        }));
    }
    // The sender encodes into its own buffer (a socket cannot be written in place), then writes.
    let mut buf = vec![std::mem::MaybeUninit::<u8>::uninit(); message.payload_len()];
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        let start = Instant::now();
        let (header, payload) = message.write(&mut buf);
        for w in &mut writers {
            w.write_all(&header.to_bytes()).unwrap();
            w.write_all(payload).unwrap();
        }
        let mut last = start;
        for _ in 0..receivers {
            last = last.max(done_rx.recv().unwrap());
        }
        total += last - start;
    }
    drop(writers);
    for r in readers {
        r.join().unwrap();
    }
    total
}

/// iceoryx2, actor → learner: the bench thread is the actor, a thread is the learner. Set up
/// once per benchmark, so the measurement is the steady state of a long-running actor (warm
/// shared-memory chunks), not the first touch of fresh segments.
struct FragmentFixture<A> {
    actor: A,
    done_rx: mpsc::Receiver<Instant>,
    learner: Option<thread::JoinHandle<()>>,
}

impl<A: ActorPort> FragmentFixture<A> {
    fn new<L: LearnerPort>(
        fragment: &Fragment,
        make_learner: impl FnOnce() -> L + Send + 'static,
        make_actor: impl FnOnce() -> A,
    ) -> Self {
        let (done_tx, done_rx) = mpsc::channel::<Instant>();
        let (ready_tx, ready_rx) = mpsc::channel::<()>();
        let learner = thread::spawn(move || {
            let mut port = make_learner();
            ready_tx.send(()).unwrap();
            let mut idle_since = Instant::now();
            while idle_since.elapsed() < Duration::from_secs(1) {
                if let Some(m) = port.recv(Duration::from_millis(100)).unwrap() {
                    validate(m.header(), m.payload());
                    done_tx.send(Instant::now()).unwrap();
                    idle_since = Instant::now();
                }
            }
        });
        ready_rx.recv().unwrap();
        let mut actor = make_actor();
        let message = Outgoing::Fragment(fragment);
        while !actor.send(&message).unwrap().delivered() {
            thread::sleep(Duration::from_millis(1));
        }
        done_rx.recv().unwrap();
        Self {
            actor,
            done_rx,
            learner: Some(learner),
        }
    }

    fn run(&mut self, fragment: &Fragment, iters: u64) -> Duration {
        let message = Outgoing::Fragment(fragment);
        let mut total = Duration::ZERO;
        for _ in 0..iters {
            let start = Instant::now();
            assert!(self.actor.send(&message).unwrap().delivered());
            total += self.done_rx.recv().unwrap() - start;
        }
        total
    }
}

impl<A> Drop for FragmentFixture<A> {
    fn drop(&mut self) {
        if let Some(l) = self.learner.take() {
            l.join().unwrap();
        }
    }
}

/// Learner → 2 actors: the bench thread is the learner. `receivers` is what the transport
/// reports for a send to both (iceoryx2 counts subscribers, zenoh the connected actor sessions).
fn weights_to_two<L, A>(
    params: &[f32],
    iters: u64,
    mut learner: L,
    make_actor: impl Fn(u32) -> A + Clone + Send + 'static,
    receivers: usize,
) -> Duration
where
    L: LearnerPort,
    A: ActorPort,
{
    // (actor, version, when): an actor may receive a version twice (zenoh's actor also asks
    // for the latest weights when it connects), so each actor is counted once per version.
    let (done_tx, done_rx) = mpsc::channel::<(usize, u64, Instant)>();
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let stop_rx = std::sync::Arc::new(std::sync::Mutex::new(stop_rx));
    let actors: Vec<_> = (0..2)
        .map(|id| {
            let (make_actor, done_tx, stop_rx) =
                (make_actor.clone(), done_tx.clone(), stop_rx.clone());
            thread::spawn(move || {
                let mut port = make_actor(id);
                loop {
                    if let Some(m) = port.recv(Duration::from_millis(50)).unwrap() {
                        // One decode validates the whole message (as `validate` does) and
                        // gives the version.
                        let Ok(Message::Weights(w)) = m.decode(HASH) else {
                            panic!("a valid weights message")
                        };
                        done_tx
                            .send((id as usize, w.info.policy_version, Instant::now()))
                            .unwrap();
                    } else if stop_rx.lock().unwrap().try_recv().is_ok() {
                        return;
                    }
                }
            })
        })
        .collect();
    let info = |v| WeightsInfo {
        learner_epoch: 1,
        policy_version: v,
        layout_hash: 2,
        config_hash: HASH,
        steps_per_env: 0,
    };
    // Warm up until both actors are connected and have received.
    let mut version = 0;
    let mut seen = [false; 2];
    while !seen.iter().all(|&s| s) {
        version += 1;
        learner.maintain().unwrap();
        learner.publish_weights(info(version), params, &[]).unwrap();
        while let Ok((id, v, _)) = done_rx.recv_timeout(Duration::from_millis(20)) {
            if v == version {
                seen[id] = true;
            }
        }
        seen = if seen.iter().all(|&s| s) {
            seen
        } else {
            [false; 2]
        };
    }
    while done_rx.try_recv().is_ok() {}
    let mut total = Duration::ZERO;
    for _ in 0..iters {
        version += 1;
        let start = Instant::now();
        let delivery = learner.publish_weights(info(version), params, &[]).unwrap();
        assert_eq!(
            delivery,
            protocol::transport::Delivery::Delivered { receivers }
        );
        let mut last = start;
        let mut got = [false; 2];
        while !got.iter().all(|&g| g) {
            let (id, v, at) = done_rx.recv().unwrap();
            if v == version && !got[id] {
                got[id] = true;
                last = last.max(at);
            }
        }
        total += last - start;
    }
    stop_tx.send(()).unwrap();
    stop_tx.send(()).unwrap();
    for a in actors {
        a.join().unwrap();
    }
    total
}

/// zenoh on loopback TCP at a free port.
fn zenoh_settings() -> ZenohSettings {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    ZenohSettings {
        listen: vec![endpoint.clone()],
        connect: vec![endpoint],
        ..ZenohSettings::new(prefix(), "bench-token")
    }
}

fn transport_fragment(c: &mut Criterion) {
    let f = fragment();
    let message = Outgoing::Fragment(&f);
    let mut group = c.benchmark_group("transport_fragment");
    group.throughput(Throughput::Bytes(message.payload_len() as u64));
    group.bench_function(BenchmarkId::new("reference_write_read", "256KB"), |b| {
        b.iter_custom(|n| reference(&message, n))
    });
    // With the default receive spin, and blocking at once (every message pays the wake-up).
    for (name, spin) in [
        ("iceoryx2", DEFAULT_RECEIVE_SPIN),
        ("iceoryx2_no_spin", Duration::ZERO),
    ] {
        let settings = IpcSettings {
            receive_spin: spin,
            ..IpcSettings::new(prefix())
        };
        let learner_settings = settings.clone();
        let mut fixture = FragmentFixture::new(
            &f,
            move || IpcLearner::new(&learner_settings).unwrap(),
            || IpcActor::new(&settings, 0).unwrap(),
        );
        group.bench_function(BenchmarkId::new(name, "256KB"), |b| {
            b.iter_custom(|n| fixture.run(&f, n))
        });
    }
    let settings = zenoh_settings();
    let learner_settings = settings.clone();
    let mut fixture = FragmentFixture::new(
        &f,
        move || ZenohLearner::new(&learner_settings).unwrap(),
        || ZenohActor::new(&settings, 0).unwrap(),
    );
    group.bench_function(BenchmarkId::new("zenoh_tcp", "256KB"), |b| {
        b.iter_custom(|n| fixture.run(&f, n))
    });
    drop(fixture);
    group.bench_function(BenchmarkId::new("unix_socket", "256KB"), |b| {
        b.iter_custom(|n| socket::<UnixStream>(&message, 1, n))
    });
    group.bench_function(BenchmarkId::new("tcp_socket", "256KB"), |b| {
        b.iter_custom(|n| socket::<TcpStream>(&message, 1, n))
    });
    group.finish();
}

fn transport_weights(c: &mut Criterion) {
    let params = weights();
    let info = WeightsInfo {
        learner_epoch: 1,
        policy_version: 1,
        layout_hash: 2,
        config_hash: HASH,
        steps_per_env: 0,
    };
    let message = Outgoing::Weights {
        info,
        params: &params,
        restore: &[],
    };
    let mut group = c.benchmark_group("transport_weights");
    group.throughput(Throughput::Bytes(message.payload_len() as u64));
    group.bench_function(BenchmarkId::new("reference_write_read", "1.25MB"), |b| {
        b.iter_custom(|n| reference(&message, n))
    });
    group.bench_function(BenchmarkId::new("iceoryx2_2_actors", "1.25MB"), |b| {
        b.iter_custom(|n| {
            let settings = IpcSettings::new(prefix());
            let learner = IpcLearner::new(&settings).unwrap();
            weights_to_two(
                &params,
                n,
                learner,
                move |id| IpcActor::new(&settings, id).unwrap(),
                2,
            )
        })
    });
    group.bench_function(BenchmarkId::new("zenoh_tcp_2_actors", "1.25MB"), |b| {
        b.iter_custom(|n| {
            let settings = zenoh_settings();
            let learner = ZenohLearner::new(&settings).unwrap();
            weights_to_two(
                &params,
                n,
                learner,
                move |id| ZenohActor::new(&settings, id).unwrap(),
                2,
            )
        })
    });
    group.bench_function(BenchmarkId::new("unix_socket_2_actors", "1.25MB"), |b| {
        b.iter_custom(|n| socket::<UnixStream>(&message, 2, n))
    });
    group.bench_function(BenchmarkId::new("tcp_socket_2_actors", "1.25MB"), |b| {
        b.iter_custom(|n| socket::<TcpStream>(&message, 2, n))
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(Duration::from_secs(4));
    targets = transport_fragment, transport_weights
}
criterion_main!(benches);
