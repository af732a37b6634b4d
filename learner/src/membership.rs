//! Which actors are alive: joins, heartbeats, leaves and silence.
//!
//! The learner feeds every valid message it receives into [`Membership`] and calls
//! [`Membership::check_timeouts`] on its periodic tick; an actor that has sent nothing for the
//! timeout (killed, hung, or cut off) is declared lost and the run goes on with the others. A
//! lost or departed actor that is heard from again rejoins.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use protocol::Control;

/// What the learner knows of one actor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorState {
    /// The process id it reported in its join (0 if it never sent one to this learner).
    pub process_id: u32,
    /// When it was last heard from.
    pub last_seen: Instant,
    /// Whether it counts as alive.
    pub alive: bool,
    /// Fragments received from it.
    pub fragments: u64,
    /// Times it (re)joined.
    pub joins: u64,
    /// Environments it steps, from its join (0 if it never sent one to this learner).
    pub num_envs: u32,
}

/// A change in membership, for the learner to log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MembershipEvent {
    /// A new actor, or one heard from again after being lost or leaving.
    Joined {
        /// The actor id it was given (`--id`), unique within the run.
        actor_id: u32,
        /// Whether it had been a member before.
        rejoined: bool,
    },
    /// An actor said it is leaving.
    Left {
        /// The actor id it was given (`--id`), unique within the run.
        actor_id: u32,
    },
    /// An actor has been silent for longer than the timeout.
    Lost {
        /// The actor id it was given (`--id`), unique within the run.
        actor_id: u32,
        /// How long it has been silent.
        silent_for: Duration,
    },
}

/// The set of actors and their liveness.
#[derive(Debug, Clone)]
pub struct Membership {
    timeout: Duration,
    actors: BTreeMap<u32, ActorState>,
}

impl Membership {
    /// Actors silent for longer than `timeout` are lost.
    pub fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            actors: BTreeMap::new(),
        }
    }

    fn seen(
        &mut self,
        actor_id: u32,
        now: Instant,
        joined: Option<(u32, u32)>,
    ) -> Option<MembershipEvent> {
        let state = self.actors.entry(actor_id).or_insert(ActorState {
            process_id: 0,
            last_seen: now,
            alive: false,
            fragments: 0,
            joins: 0,
            num_envs: 0,
        });
        state.last_seen = now;
        if let Some((pid, num_envs)) = joined {
            state.process_id = pid;
            state.num_envs = num_envs;
        }
        if state.alive {
            return None;
        }
        state.alive = true;
        state.joins += 1;
        Some(MembershipEvent::Joined {
            actor_id,
            rejoined: state.joins > 1,
        })
    }

    /// A valid control message from an actor.
    pub fn on_control(&mut self, control: &Control, now: Instant) -> Option<MembershipEvent> {
        match *control {
            Control::Join {
                actor_id,
                process_id,
                num_envs,
                ..
            } => {
                // A join from an actor we think alive means it restarted: count it as a rejoin.
                if let Some(state) = self.actors.get_mut(&actor_id) {
                    if state.alive && state.process_id != process_id {
                        state.alive = false;
                    }
                }
                self.seen(actor_id, now, Some((process_id, num_envs)))
            }
            Control::Heartbeat { actor_id, .. } => self.seen(actor_id, now, None),
            Control::Leave { actor_id } => {
                let state = self.actors.get_mut(&actor_id)?;
                state.last_seen = now;
                if !state.alive {
                    return None;
                }
                state.alive = false;
                Some(MembershipEvent::Left { actor_id })
            }
            Control::Shutdown { .. } => None,
        }
    }

    /// A valid fragment from an actor (also proof of life; an unknown sender joins).
    pub fn on_fragment(&mut self, actor_id: u32, now: Instant) -> Option<MembershipEvent> {
        let event = self.seen(actor_id, now, None);
        if let Some(state) = self.actors.get_mut(&actor_id) {
            state.fragments += 1;
        }
        event
    }

    /// Declares lost every alive actor silent for longer than the timeout.
    pub fn check_timeouts(&mut self, now: Instant) -> Vec<MembershipEvent> {
        let mut events = Vec::new();
        for (&actor_id, state) in &mut self.actors {
            let silent_for = now.saturating_duration_since(state.last_seen);
            if state.alive && silent_for > self.timeout {
                state.alive = false;
                events.push(MembershipEvent::Lost {
                    actor_id,
                    silent_for,
                });
            }
        }
        events
    }

    /// Ids of the alive actors, ascending.
    pub fn alive(&self) -> impl Iterator<Item = u32> + '_ {
        self.actors
            .iter()
            .filter(|(_, s)| s.alive)
            .map(|(&id, _)| id)
    }

    /// Number of alive actors.
    pub fn alive_count(&self) -> usize {
        self.alive().count()
    }

    /// What is known of `actor_id`.
    pub fn get(&self, actor_id: u32) -> Option<&ActorState> {
        self.actors.get(&actor_id)
    }
}
