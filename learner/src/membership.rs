//! Which actors are members, by identity: joins, heartbeats, leaves and silence.
//!
//! An actor is identified by its id and the nonce its process drew at start; every join and
//! heartbeat claims that identity with the actor's config hash. A claim is refused (and the
//! actor told, see [`MembershipEvent::Refused`]) when the config hash is not the learner's, or
//! when another live process holds the id. A process whose id holder has been silent for a
//! quarter of the timeout takes the id over (a restarted actor). Fragments count only from
//! the member holding their (id, nonce). The learner calls [`Membership::check_timeouts`] on
//! its tick: a member silent for the timeout is lost, and rejoins when heard from again.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use protocol::Control;

/// What the learner knows of one actor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorState {
    /// The process id it reported.
    pub process_id: u32,
    /// Its process's nonce: with the id, its identity.
    pub nonce: u64,
    /// When it was last heard from.
    pub last_seen: Instant,
    /// Whether it counts as alive.
    pub alive: bool,
    /// Fragments received from it.
    pub fragments: u64,
    /// Times it (re)joined.
    pub joins: u64,
    /// Environments it steps.
    pub num_envs: u32,
}

/// Why a claim was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The actor runs another configuration.
    OtherConfig {
        /// The actor's config hash.
        actor_hash: u64,
        /// The learner's.
        learner_hash: u64,
    },
    /// The actor speaks another protocol version.
    OtherProtocol {
        /// The actor's.
        actor_version: u16,
    },
    /// Another live process holds the id.
    IdTaken {
        /// That process's id.
        holder_pid: u32,
    },
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Refusal::OtherConfig {
                actor_hash,
                learner_hash,
            } => write!(
                f,
                "the actor's configuration (hash {actor_hash:#018x}) is not the learner's \
                 ({learner_hash:#018x}); start it with the run's config.toml"
            ),
            Refusal::OtherProtocol { actor_version } => write!(
                f,
                "the actor speaks protocol version {actor_version}, the learner {}",
                protocol::PROTOCOL_VERSION
            ),
            Refusal::IdTaken { holder_pid } => write!(
                f,
                "the actor id is taken by a live process (pid {holder_pid}); give each actor its own --id"
            ),
        }
    }
}

impl Claim {
    /// The claim a join or heartbeat makes (a heartbeat speaks this protocol: decoding
    /// checked its header); `None` for other messages.
    pub fn of(control: &Control) -> Option<Self> {
        match *control {
            Control::Join {
                protocol_version,
                config_hash,
                actor_id,
                nonce,
                process_id,
                num_envs,
            } => Some(Self {
                actor_id,
                nonce,
                config_hash,
                protocol_version,
                process_id,
                num_envs,
            }),
            Control::Heartbeat {
                actor_id,
                nonce,
                config_hash,
                process_id,
                num_envs,
                ..
            } => Some(Self {
                actor_id,
                nonce,
                config_hash,
                protocol_version: protocol::PROTOCOL_VERSION,
                process_id,
                num_envs,
            }),
            _ => None,
        }
    }
}

/// An identity claim: the fields a join or heartbeat carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Claim {
    /// `--id`.
    pub actor_id: u32,
    /// The process's nonce.
    pub nonce: u64,
    /// Its config hash.
    pub config_hash: u64,
    /// Its protocol version.
    pub protocol_version: u16,
    /// Its pid.
    pub process_id: u32,
    /// Its shard size.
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
    /// A claim was refused: the process (id, nonce) is to be told so, and exit.
    Refused {
        /// The id it claimed.
        actor_id: u32,
        /// Its nonce.
        nonce: u64,
        /// Its pid.
        process_id: u32,
        /// Why.
        why: Refusal,
    },
}

/// How long a refused identity is not refused again (its refusal may not have been taken
/// yet; it keeps claiming until it has).
const REFUSE_AGAIN_AFTER: Duration = Duration::from_secs(1);

/// The set of actors and their liveness.
#[derive(Debug, Clone)]
pub struct Membership {
    timeout: Duration,
    config_hash: u64,
    actors: BTreeMap<u32, ActorState>,
    refused: BTreeMap<(u32, u64), Instant>,
    /// When [`Membership::check_timeouts`] last ran: a gap longer than the timeout means the
    /// learner itself was not running (SIGSTOP, a suspended VM), not that the actors fell
    /// silent.
    last_check: Option<Instant>,
}

impl Membership {
    /// Actors silent for longer than `timeout` are lost; claims must carry `config_hash`.
    pub fn new(timeout: Duration, config_hash: u64) -> Self {
        Self {
            timeout,
            config_hash,
            actors: BTreeMap::new(),
            refused: BTreeMap::new(),
            last_check: None,
        }
    }

    fn refuse(&mut self, claim: &Claim, why: Refusal, now: Instant) -> Option<MembershipEvent> {
        let key = (claim.actor_id, claim.nonce);
        if self
            .refused
            .get(&key)
            .is_some_and(|&t| now.saturating_duration_since(t) < REFUSE_AGAIN_AFTER)
        {
            return None;
        }
        self.refused.insert(key, now);
        Some(MembershipEvent::Refused {
            actor_id: claim.actor_id,
            nonce: claim.nonce,
            process_id: claim.process_id,
            why,
        })
    }

    /// A join or heartbeat: admits, refreshes, lets a restarted process take its id over, or
    /// refuses (see the module docs).
    pub fn on_claim(&mut self, claim: &Claim, now: Instant) -> Option<MembershipEvent> {
        if claim.protocol_version != protocol::PROTOCOL_VERSION {
            let why = Refusal::OtherProtocol {
                actor_version: claim.protocol_version,
            };
            return self.refuse(claim, why, now);
        }
        if claim.config_hash != self.config_hash {
            let why = Refusal::OtherConfig {
                actor_hash: claim.config_hash,
                learner_hash: self.config_hash,
            };
            return self.refuse(claim, why, now);
        }
        let takeover_after = self.timeout / 4;
        let Some(state) = self.actors.get_mut(&claim.actor_id) else {
            self.actors.insert(
                claim.actor_id,
                ActorState {
                    process_id: claim.process_id,
                    nonce: claim.nonce,
                    last_seen: now,
                    alive: true,
                    fragments: 0,
                    joins: 1,
                    num_envs: claim.num_envs,
                },
            );
            return Some(MembershipEvent::Joined {
                actor_id: claim.actor_id,
                rejoined: false,
            });
        };
        let silent = now.saturating_duration_since(state.last_seen);
        if state.nonce != claim.nonce && state.alive && silent <= takeover_after {
            let why = Refusal::IdTaken {
                holder_pid: state.process_id,
            };
            return self.refuse(claim, why, now);
        }
        let restarted = state.nonce != claim.nonce;
        state.nonce = claim.nonce;
        state.process_id = claim.process_id;
        state.num_envs = claim.num_envs;
        state.last_seen = now;
        if state.alive && !restarted {
            return None;
        }
        state.alive = true;
        state.joins += 1;
        Some(MembershipEvent::Joined {
            actor_id: claim.actor_id,
            rejoined: true,
        })
    }

    /// A valid control message from an actor.
    pub fn on_control(&mut self, control: &Control, now: Instant) -> Option<MembershipEvent> {
        match *control {
            Control::Join { .. } | Control::Heartbeat { .. } => {
                let claim = Claim::of(control).expect("joins and heartbeats claim");
                self.on_claim(&claim, now)
            }
            Control::Leave { actor_id, nonce } => {
                let state = self.actors.get_mut(&actor_id)?;
                if state.nonce != nonce || !state.alive {
                    return None;
                }
                state.last_seen = now;
                state.alive = false;
                Some(MembershipEvent::Left { actor_id })
            }
            Control::Shutdown { .. } | Control::Refused { .. } => None,
        }
    }

    /// A valid fragment from (id, nonce): `false` (drop it) unless that is the identity of a
    /// member; a lost member is heard from again and rejoins.
    pub fn on_fragment(
        &mut self,
        actor_id: u32,
        nonce: u64,
        now: Instant,
    ) -> (bool, Option<MembershipEvent>) {
        let Some(state) = self.actors.get_mut(&actor_id) else {
            return (false, None);
        };
        if state.nonce != nonce {
            return (false, None);
        }
        state.last_seen = now;
        state.fragments += 1;
        if state.alive {
            return (true, None);
        }
        state.alive = true;
        state.joins += 1;
        (
            true,
            Some(MembershipEvent::Joined {
                actor_id,
                rejoined: true,
            }),
        )
    }

    /// Declares lost every alive actor silent for longer than the timeout. Silence is counted
    /// only while the learner runs: if this check comes more than the timeout after the last
    /// one, the learner was paused (its clock ran, nobody listened), and every alive actor's
    /// silence starts again from now.
    pub fn check_timeouts(&mut self, now: Instant) -> Vec<MembershipEvent> {
        let paused = self
            .last_check
            .is_some_and(|last| now.saturating_duration_since(last) > self.timeout);
        self.last_check = Some(now);
        if paused {
            tracing::info!(
                timeout_s = self.timeout.as_secs_f64(),
                "the learner was paused for longer than actor_timeout_s; actors' silence counts from now"
            );
            for state in self.actors.values_mut().filter(|s| s.alive) {
                state.last_seen = now;
            }
            return Vec::new();
        }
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
