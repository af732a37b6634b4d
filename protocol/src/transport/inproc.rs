//! The in-process transport: a hub of queues behind one mutex, lossless and deterministic.
//!
//! ```
//! use std::time::Duration;
//! use protocol::transport::{inproc::InProcessHub, ActorPort, LearnerPort, Received};
//! use protocol::{Message, WeightsInfo};
//!
//! let hub = InProcessHub::new();
//! let mut learner = hub.learner();
//! learner.publish_weights(WeightsInfo::default(), &[1.0, 2.0], &[]).unwrap();
//! let mut actor = hub.actor(); // joins late, still gets the latest weights
//! let got = actor.recv(Duration::from_secs(1)).unwrap().unwrap();
//! let Message::Weights(w) = got.decode(0).unwrap() else { panic!() };
//! assert_eq!(w.to_vec(), vec![1.0, 2.0]);
//! ```

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use super::{ActorPort, Delivery, LearnerPort, Received, TransportError};
use crate::control::Control;
use crate::header::MessageHeader;
use crate::message::Outgoing;
use crate::weights::WeightsInfo;

/// A message held by the hub.
#[derive(Debug, Clone)]
pub struct RawMessage {
    header: MessageHeader,
    payload: Vec<u8>,
}

impl RawMessage {
    fn from_outgoing(message: &Outgoing<'_>) -> Self {
        let (header, payload) = message.to_vec();
        Self { header, payload }
    }
}

/// A message received from the hub (weights are shared between actors, not copied).
#[derive(Debug, Clone)]
pub enum InProcessReceived {
    /// A message for this receiver alone.
    Owned(RawMessage),
    /// The latest weights, shared.
    Shared(Arc<RawMessage>),
}

impl Received for InProcessReceived {
    fn header(&self) -> &MessageHeader {
        match self {
            Self::Owned(m) => &m.header,
            Self::Shared(m) => &m.header,
        }
    }

    fn payload(&self) -> &[u8] {
        match self {
            Self::Owned(m) => &m.payload,
            Self::Shared(m) => &m.payload,
        }
    }
}

#[derive(Debug, Default)]
struct ActorQueue {
    control: VecDeque<RawMessage>,
    weights_seen: u64,
}

#[derive(Debug, Default)]
struct State {
    learners: usize,
    up: VecDeque<RawMessage>,
    weights: Option<Arc<RawMessage>>,
    weights_serial: u64,
    actors: BTreeMap<u64, ActorQueue>,
    next_actor: u64,
}

#[derive(Debug, Default)]
struct Shared {
    state: Mutex<State>,
    to_learner: Condvar,
    to_actors: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic in another thread while holding the lock leaves the queues consistent (every
        // mutation is a single push or pop), so a poisoned lock is still usable.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Connects one learner and any number of actors in one process. Cloning gives another handle
/// on the same hub.
#[derive(Debug, Clone, Default)]
pub struct InProcessHub {
    shared: Arc<Shared>,
}

impl InProcessHub {
    /// An empty hub.
    pub fn new() -> Self {
        Self::default()
    }

    /// The learner's port (the hub has at most one learner at a time in practice; several
    /// would share one queue).
    pub fn learner(&self) -> InProcessLearner {
        self.shared.lock().learners += 1;
        InProcessLearner {
            shared: Arc::clone(&self.shared),
        }
    }

    /// A new actor's port.
    pub fn actor(&self) -> InProcessActor {
        let mut state = self.shared.lock();
        let id = state.next_actor;
        state.next_actor += 1;
        state.actors.insert(id, ActorQueue::default());
        InProcessActor {
            shared: Arc::clone(&self.shared),
            id,
        }
    }
}

/// The learner's end of an [`InProcessHub`].
#[derive(Debug)]
pub struct InProcessLearner {
    shared: Arc<Shared>,
}

impl Drop for InProcessLearner {
    fn drop(&mut self) {
        self.shared.lock().learners -= 1;
    }
}

/// Waits on `cv` until `ready` holds or `timeout` passes; returns the guard.
fn wait_until<'a>(
    cv: &Condvar,
    mut guard: MutexGuard<'a, State>,
    timeout: Duration,
    mut ready: impl FnMut(&mut State) -> bool,
) -> MutexGuard<'a, State> {
    let deadline = Instant::now() + timeout;
    while !ready(&mut guard) {
        let now = Instant::now();
        if now >= deadline {
            break;
        }
        guard = cv
            .wait_timeout(guard, deadline - now)
            .unwrap_or_else(|e| e.into_inner())
            .0;
    }
    guard
}

impl LearnerPort for InProcessLearner {
    type Received = InProcessReceived;

    fn publish_weights(
        &mut self,
        info: WeightsInfo,
        params: &[f32],
        restore: &[u8],
    ) -> Result<Delivery, TransportError> {
        let message = Arc::new(RawMessage::from_outgoing(&Outgoing::Weights {
            info,
            params,
            restore,
        }));
        let mut state = self.shared.lock();
        state.weights = Some(message);
        state.weights_serial += 1;
        let receivers = state.actors.len();
        drop(state);
        self.shared.to_actors.notify_all();
        Ok(Delivery::from_count(receivers))
    }

    fn broadcast(&mut self, control: &Control) -> Result<Delivery, TransportError> {
        let message = RawMessage::from_outgoing(&Outgoing::control(control));
        let mut state = self.shared.lock();
        for queue in state.actors.values_mut() {
            queue.control.push_back(message.clone());
        }
        let receivers = state.actors.len();
        drop(state);
        self.shared.to_actors.notify_all();
        Ok(Delivery::from_count(receivers))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<InProcessReceived>, TransportError> {
        let guard = self.shared.lock();
        let mut guard = wait_until(&self.shared.to_learner, guard, timeout, |s| {
            !s.up.is_empty()
        });
        Ok(guard.up.pop_front().map(InProcessReceived::Owned))
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}

/// An actor's end of an [`InProcessHub`].
#[derive(Debug)]
pub struct InProcessActor {
    shared: Arc<Shared>,
    id: u64,
}

impl Drop for InProcessActor {
    fn drop(&mut self) {
        self.shared.lock().actors.remove(&self.id);
    }
}

impl ActorPort for InProcessActor {
    type Received = InProcessReceived;

    fn send(&mut self, message: &Outgoing<'_>) -> Result<Delivery, TransportError> {
        let raw = RawMessage::from_outgoing(message);
        let mut state = self.shared.lock();
        if state.learners == 0 {
            return Ok(Delivery::NoReceiver);
        }
        state.up.push_back(raw);
        let receivers = state.learners;
        drop(state);
        self.shared.to_learner.notify_all();
        Ok(Delivery::from_count(receivers))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<InProcessReceived>, TransportError> {
        let id = self.id;
        let guard = self.shared.lock();
        let mut guard = wait_until(&self.shared.to_actors, guard, timeout, |s| {
            let serial = s.weights_serial;
            let queue = s.actors.get(&id).expect("registered until dropped");
            !queue.control.is_empty() || queue.weights_seen < serial
        });
        let state = &mut *guard;
        let queue = state.actors.get_mut(&id).expect("registered until dropped");
        if let Some(control) = queue.control.pop_front() {
            return Ok(Some(InProcessReceived::Owned(control)));
        }
        if queue.weights_seen < state.weights_serial {
            queue.weights_seen = state.weights_serial;
            return Ok(state.weights.clone().map(InProcessReceived::Shared));
        }
        Ok(None)
    }

    fn maintain(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
}
