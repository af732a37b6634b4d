//! The learner's transport thread: owns the [`LearnerPort`] (iceoryx2 ports are `!Send`, so
//! the port is opened in this thread), validates everything received through the
//! [`Inbox`], tracks membership on its own clock (so actors are not declared lost while an
//! update runs), and publishes what the training loop asks for.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::inbox::{Accepted, Inbox, InboxCounts};
use crate::membership::{Membership, MembershipEvent};
use protocol::transport::{LearnerPort, TransportError};
use protocol::{Control, Fragment, WeightsInfo};

/// What the training loop asks of the transport thread.
#[derive(Debug)]
pub enum Command {
    /// Publish these weights, with the actors' shard states to restore (empty but in a
    /// resumed run's first weights).
    Publish(WeightsInfo, Arc<Vec<f32>>, Vec<u8>),
    /// Send a control message to every actor.
    Broadcast(Control),
}

/// An alive actor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Member {
    /// The actor id it was given (`--id`), unique within the run.
    pub actor_id: u32,
    /// Its shard size (from its join; 0 if unknown).
    pub num_envs: u32,
}

/// What the transport thread reports.
#[derive(Debug)]
pub enum Event {
    /// A valid fragment of this epoch within the policy window.
    Fragment(Box<Fragment>),
    /// Membership changed; `members` are the alive actors now.
    Membership {
        /// What happened.
        event: MembershipEvent,
        /// Alive actors after it.
        members: Vec<Member>,
    },
    /// The drop counters, on every tick.
    Counts(InboxCounts),
    /// The transport failed; the thread has ended.
    Failed(TransportError),
}

/// Handle on the transport thread.
pub struct PortThread {
    commands: Sender<Command>,
    events: Receiver<Event>,
    thread: Option<JoinHandle<()>>,
}

/// How often the thread does housekeeping and checks for silent actors.
const TICK: Duration = Duration::from_millis(500);
/// How long the port stays open after the last command.
const LINGER: Duration = Duration::from_millis(300);

impl PortThread {
    /// Starts the thread; `open` creates the port inside it.
    pub fn spawn<P, F>(
        open: F,
        config_hash: u64,
        learner_epoch: u64,
        actor_timeout: Duration,
    ) -> Result<Self, TransportError>
    where
        P: LearnerPort,
        F: FnOnce() -> Result<P, TransportError> + Send + 'static,
    {
        let (commands, command_rx) = mpsc::channel::<Command>();
        let (event_tx, events) = mpsc::channel::<Event>();
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), TransportError>>();
        let thread = std::thread::Builder::new()
            .name("learner-transport".into())
            .spawn(move || {
                let port = match open() {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let membership = Membership::new(actor_timeout, config_hash);
                let inbox = Inbox::new(config_hash, learner_epoch, membership);
                if let Err(e) = serve(port, inbox, &command_rx, &event_tx) {
                    let _ = event_tx.send(Event::Failed(e));
                }
            })
            .map_err(|e| TransportError::setup("transport thread", e))?;
        ready_rx.recv().map_err(|_| {
            TransportError::setup("transport thread", "ended before opening the port")
        })??;
        Ok(Self {
            commands,
            events,
            thread: Some(thread),
        })
    }

    /// Sends a command (a no-op if the thread has ended; its failure is an [`Event`]).
    pub fn send(&self, command: Command) {
        let _ = self.commands.send(command);
    }

    /// The next event, waiting up to `timeout`; `None` on timeout.
    pub fn next_event(&self, timeout: Duration) -> Option<Event> {
        match self.events.recv_timeout(timeout) {
            Ok(e) => Some(e),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => Some(Event::Failed(TransportError::receive(
                "events",
                "the transport thread ended",
            ))),
        }
    }

    /// Stops the thread after it has sent every queued command.
    pub fn close(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        // Dropping the sender ends the thread's loop once the queue is empty.
        let (dead, _) = mpsc::channel();
        drop(std::mem::replace(&mut self.commands, dead));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for PortThread {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn members(inbox: &Inbox) -> Vec<Member> {
    let m = inbox.membership();
    m.alive()
        .map(|actor_id| Member {
            actor_id,
            num_envs: m.get(actor_id).map_or(0, |s| s.num_envs),
        })
        .collect()
}

fn serve<P: LearnerPort>(
    mut port: P,
    mut inbox: Inbox,
    commands: &Receiver<Command>,
    events: &Sender<Event>,
) -> Result<(), TransportError> {
    let mut last_tick = Instant::now();
    let mut changes = Vec::new();
    loop {
        loop {
            match commands.try_recv() {
                Ok(Command::Publish(info, params, restore)) => {
                    port.publish_weights(info, &params, &restore)?;
                }
                Ok(Command::Broadcast(control)) => {
                    port.broadcast(&control)?;
                }
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    // Give the last broadcast a moment to be taken before the port goes.
                    let until = Instant::now() + LINGER;
                    while Instant::now() < until {
                        let _ = port.recv(Duration::from_millis(20))?;
                    }
                    return Ok(());
                }
            }
        }
        if let Some(received) = port.recv(Duration::from_millis(20))? {
            let now = Instant::now();
            if let Some(Accepted::Fragment(view)) = inbox.accept(&received, now, &mut changes) {
                // The training loop may be busy updating: hand it an owned copy (M̄ rows are
                // well under a megabyte) and let the transport's sample go.
                let _ = events.send(Event::Fragment(Box::new(view.to_fragment())));
            }
        }
        if last_tick.elapsed() >= TICK {
            last_tick = Instant::now();
            port.maintain()?;
            changes.extend(inbox.check_timeouts(last_tick));
            let _ = events.send(Event::Counts(inbox.counts()));
        }
        if !changes.is_empty() {
            let now_members = members(&inbox);
            for event in &changes {
                // A refused process is told so (it exits with the reason); the others ignore
                // a refusal of another (id, nonce).
                if let MembershipEvent::Refused {
                    actor_id,
                    nonce,
                    why,
                    ..
                } = *event
                {
                    port.broadcast(&Control::Refused {
                        actor_id,
                        nonce,
                        reason: why.to_string(),
                    })?;
                }
            }
            for event in changes.drain(..) {
                let _ = events.send(Event::Membership {
                    event,
                    members: now_members.clone(),
                });
            }
        }
    }
}
