//! A swarmrl actor: steps a [`VecEnv`] shard with the learner's latest policy and publishes
//! trajectory fragments (SPEC §7, the sampling half of Algorithm 1).
//!
//! The protocol, from the actor's side:
//! * it sends its join (with its shard size) until a learner receives it, and again whenever
//!   weights of a new learner epoch arrive (a restarted learner);
//! * it sends no fragment before it has weights, and every fragment is stamped with the
//!   (epoch, version) of the weights that produced it; weights are swapped only between
//!   fragments;
//! * weights carry a collection order: step every env exactly `steps_per_env` slots, then wait
//!   for the next weights (synchronous training, nothing off-policy); 0 means keep stepping;
//! * on new weights of version v it reseeds its episode stream and its sampling RNG from
//!   (seed, actor id, v), so what it collects is a function of the weights it was sent, not of
//!   how long the process has been running: a restarted actor or a resumed run replays it;
//! * the last fragment of every collection order carries the shard's whole state after it
//!   ([`swarm_env::VecEnvState`]); a resumed run's first weights carry it back, and the actor
//!   restores it before reseeding, so the resumed run continues every unfinished episode
//!   exactly (learner::shards);
//! * a heartbeat every `heartbeat` keeps it a member while it waits;
//! * it stops on the learner's shutdown or when `stop` is set (SIGINT/SIGTERM in the binary),
//!   saying goodbye with a leave.

pub mod cli;

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use mahppo::ppo::Agent;
use protocol::transport::{ActorPort, Received, TransportError};
use protocol::{
    Control, Fragment, FragmentInfo, Message, Outgoing, RejectReason, WeightsInfo, PROTOCOL_VERSION,
};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use run_config::RunConfig;
use swarm_env::VecEnv;

/// What one actor is.
#[derive(Debug, Clone)]
pub struct ActorSettings {
    /// Its id (unique within the run).
    pub actor_id: u32,
    /// E, environments in its shard.
    pub num_envs: usize,
    /// Base of its seeds (the run's seed unless overridden).
    pub seed: u64,
    /// Most steps of every env in one fragment.
    pub fragment_steps: usize,
    /// Heartbeat period.
    pub heartbeat: Duration,
    /// With no learner for this long (nothing sent taken, nothing received), exit.
    pub no_learner_timeout: Duration,
}

impl ActorSettings {
    /// Settings for actor `actor_id` from the run's configuration.
    pub fn from_config(config: &RunConfig, actor_id: u32) -> Self {
        Self {
            actor_id,
            num_envs: config.run.envs_per_actor,
            seed: config.mahppo.seed,
            fragment_steps: config.fragment_steps(),
            heartbeat: Duration::from_millis(config.run.heartbeat_ms),
            no_learner_timeout: Duration::from_secs_f64(config.run.no_learner_timeout_s),
        }
    }
}

/// Why the actor stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    /// The learner shut the run down, for this reason.
    Shutdown(String),
    /// `stop` was set.
    Stopped,
}

/// What the actor did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ActorSummary {
    /// Why it stopped.
    pub exit: Exit,
    /// Fragments a learner received.
    pub fragments_sent: u64,
    /// Fragments nobody received (the learner was gone).
    pub fragments_dropped: u64,
    /// Env slots stepped.
    pub slots: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Weights messages taken.
    pub weights_received: u64,
    /// Messages from the learner that failed validation.
    pub rejected: u64,
}

/// The actor cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// The scenario cannot be used.
    #[error("scenario: {0}")]
    Scenario(#[from] swarm_env::ConfigError),
    /// The networks' hyperparameters cannot be used.
    #[error("networks: {0}")]
    Networks(#[from] mahppo::config::MahppoConfigError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The learner's weights are for other networks (a bug or a mixed-up run).
    #[error(
        "weights of epoch {epoch} version {version} do not fit this actor's networks: {source}"
    )]
    Weights {
        /// Their epoch.
        epoch: u64,
        /// Their version.
        version: u64,
        /// What does not match.
        #[source]
        source: mahppo::weights::LayoutError,
    },
    /// The policy produced an action the environment refused (a bug).
    #[error("the policy produced an invalid action: {0}")]
    Step(#[source] swarm_env::vec_env::VecStepError),
    /// No learner took anything from this actor or sent it anything for this long.
    #[error("no learner for {waited_s:.0} s (no_learner_timeout_s); is the learner running on this --service?")]
    NoLearner {
        /// How long.
        waited_s: f64,
    },
    /// The learner did not admit this actor.
    #[error("the learner refused this actor: {reason}")]
    Refused {
        /// The learner's reason.
        reason: String,
    },
}

/// A number no other actor process draws: std's per-process random hasher keys (from the
/// OS's entropy) over the pid and the time.
fn process_nonce() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    h.write_u128(now.map_or(0, |d| d.as_nanos()));
    h.finish()
}

/// The seed of everything actor `actor_id` draws while it holds policy version `version`
/// (the same mixing function as the env shards' episode seeds, on other inputs).
pub fn version_seed(base: u64, actor_id: u32, version: u64) -> u64 {
    swarm_env::episode_seed(base, u64::from(actor_id), version)
}

/// The weights the actor collects with, and what is left of their collection order.
struct Holding {
    info: WeightsInfo,
    /// Steps of every env still to take with them (ignored when `unbounded`).
    remaining: u64,
    unbounded: bool,
}

/// The iceoryx2 settings of a run under the service prefix `service`: the transport's sizing
/// with the run's receive spin and largest fragment ([`RunConfig::fragment_buffer_bytes`]). The learner and every actor build theirs here.
pub fn ipc_settings(config: &RunConfig, service: &str) -> protocol::transport::ipc::IpcSettings {
    protocol::transport::ipc::IpcSettings {
        receive_spin: Duration::from_micros(config.run.receive_spin_us),
        fragment_bytes: config.fragment_buffer_bytes(),
        ..protocol::transport::ipc::IpcSettings::new(service)
    }
}

/// Runs the actor on `port` until the learner shuts it down or `stop` is set.
pub fn run<P: ActorPort>(
    port: &mut P,
    config: &RunConfig,
    settings: &ActorSettings,
    stop: &AtomicBool,
) -> Result<ActorSummary, ActorError> {
    let mut actor = ActorLoop::new(port, config, settings)?;
    let mut last_turn = Instant::now();
    loop {
        // A turn that began more than the timeout after the last one means this process was
        // not running (SIGSTOP, a suspended VM): the learner's silence counts from now.
        let now = Instant::now();
        actor.count_silence_after_pause(last_turn, now, settings.no_learner_timeout, "");
        last_turn = now;
        if stop.load(Ordering::Relaxed) {
            actor.leave();
            return Ok(actor.summary);
        }
        if let Some(reason) = actor.take_messages()? {
            actor.leave();
            actor.summary.exit = Exit::Shutdown(reason);
            return Ok(actor.summary);
        }
        actor.keep_joined()?;
        if actor.collecting() {
            actor.collect_and_send()?;
        }
        // A pause can also fall inside this turn (the process stopped in a send or a step):
        // a turn longer than the timeout is not the learner's silence either. (A remote actor
        // stopped 13 s mid-send found its zenoh link gone and, without this, exited at once.)
        let now = Instant::now();
        actor.count_silence_after_pause(
            last_turn,
            now,
            settings.no_learner_timeout,
            " within a turn",
        );
        let alone = actor.last_contact.elapsed();
        if alone > settings.no_learner_timeout {
            tracing::error!(
                actor = actor.id(),
                waited_s = alone.as_secs_f64(),
                "no learner; exiting"
            );
            return Err(ActorError::NoLearner {
                waited_s: alone.as_secs_f64(),
            });
        }
    }
}

/// The actor's state between two turns of its loop.
struct ActorLoop<'a, P> {
    port: &'a mut P,
    settings: &'a ActorSettings,
    config_hash: u64,
    /// Drawn once per process: with the id, this actor's identity to the learner.
    nonce: u64,
    agent: Agent,
    envs: VecEnv,
    /// The sampling RNG, reseeded with every new policy version.
    rng: Xoshiro256PlusPlus,
    /// Scratch for decoding weights.
    params: Vec<f32>,
    summary: ActorSummary,
    holding: Option<Holding>,
    /// A join is owed: at start, and to every new learner epoch.
    join_pending: bool,
    last_join: Option<Instant>,
    last_heartbeat: Instant,
    /// The learner did not receive the last message (warned once until it is back).
    learner_unreachable: bool,
    /// When a learner last took a message of this actor or sent it one.
    last_contact: Instant,
    /// Rejection reasons already logged.
    warned: BTreeSet<RejectReason>,
    /// The next fragment's sequence number.
    sequence: u64,
    /// (learner epoch, fragments of it delivered): what heartbeats report, so that the
    /// learner can reconcile what it received from this process against what was sent.
    sent_of_epoch: (u64, u64),
    fragment: Fragment,
}

impl<'a, P: ActorPort> ActorLoop<'a, P> {
    fn new(
        port: &'a mut P,
        config: &RunConfig,
        settings: &'a ActorSettings,
    ) -> Result<Self, ActorError> {
        let agent = Agent::new(&config.env, config.mahppo.clone())?;
        let envs = VecEnv::new(&config.env, settings.num_envs, settings.seed)?;
        let fragment = Fragment::with_capacity(
            FragmentInfo::default(),
            *agent.dims(),
            settings.num_envs,
            settings.fragment_steps,
        );
        Ok(Self {
            port,
            settings,
            config_hash: config.hash(),
            // From the OS's entropy, not the seed: two processes with one config and id
            // must differ (the seed keeps deciding every episode and sample).
            nonce: process_nonce(),
            params: vec![0.0f32; agent.weights_layout().len()],
            agent,
            envs,
            rng: Xoshiro256PlusPlus::seed_from_u64(settings.seed),
            summary: ActorSummary {
                exit: Exit::Stopped,
                fragments_sent: 0,
                fragments_dropped: 0,
                slots: 0,
                episodes: 0,
                weights_received: 0,
                rejected: 0,
            },
            holding: None,
            join_pending: true,
            last_join: None,
            last_heartbeat: Instant::now(),
            learner_unreachable: false,
            last_contact: Instant::now(),
            warned: BTreeSet::new(),
            sequence: 0,
            sent_of_epoch: (0, 0),
            fragment,
        })
    }

    /// If more than `timeout` passed since `since`, this process was stopped (or blocked)
    /// meanwhile, which is not the learner's silence: it counts from `now`.
    fn count_silence_after_pause(
        &mut self,
        since: Instant,
        now: Instant,
        timeout: Duration,
        when: &str,
    ) {
        let paused = now.saturating_duration_since(since);
        if paused > timeout {
            tracing::info!(
                actor = self.id(),
                paused_s = paused.as_secs_f64(),
                "this actor was paused{when}; the learner's silence counts from now"
            );
            self.last_contact = now;
        }
    }

    fn id(&self) -> u32 {
        self.settings.actor_id
    }

    /// Whether it is joined and holds weights with steps left to take.
    fn collecting(&self) -> bool {
        !self.join_pending
            && self
                .holding
                .as_ref()
                .is_some_and(|h| h.unbounded || h.remaining > 0)
    }

    fn leave(&mut self) {
        let leave = Control::Leave {
            actor_id: self.id(),
            nonce: self.nonce,
        };
        let _ = self.port.send(&Outgoing::control(&leave));
    }

    /// Takes whatever the learner sent (between fragments; when idle, blocks for it up to
    /// the heartbeat period). Returns the reason if the learner shut the run down.
    fn take_messages(&mut self) -> Result<Option<String>, ActorError> {
        let mut timeout = if self.collecting() {
            Duration::ZERO
        } else {
            self.settings.heartbeat.min(Duration::from_millis(100))
        };
        let (id, config_hash) = (self.id(), self.config_hash);
        while let Some(received) = self.port.recv(timeout)? {
            timeout = Duration::ZERO;
            self.last_contact = Instant::now();
            match received.decode(config_hash) {
                Ok(Message::Weights(w)) => {
                    w.copy_into(&mut self.params);
                    let restore = w.restore_for(id).map(|(e, state)| (e, state.to_vec()));
                    self.on_weights(w.info, restore)?;
                }
                Ok(Message::Control(Control::Shutdown { reason, .. })) => {
                    tracing::info!(actor = id, %reason, "the learner shut the run down");
                    return Ok(Some(reason));
                }
                Ok(Message::Control(Control::Refused {
                    actor_id,
                    nonce,
                    reason,
                })) => {
                    if actor_id == id && nonce == self.nonce {
                        tracing::error!(actor = id, %reason, "the learner refused this actor");
                        return Err(ActorError::Refused { reason });
                    }
                }
                Ok(other) => {
                    tracing::warn!(actor = id, kind = ?other_kind(&other), "unexpected message from the learner");
                }
                Err(e) => {
                    self.summary.rejected += 1;
                    if self.warned.insert(e.reason()) {
                        tracing::warn!(actor = id, error = %e, "rejected a message from the learner (further ones of this kind are only counted)");
                    }
                }
            }
        }
        Ok(None)
    }

    /// Weights (already decoded into `params`): newer ones are imported, restore the shard
    /// state they carry for this actor (a resumed run's first weights), and reseed the episode
    /// stream and the sampling RNG from (seed, actor id, version); a new learner epoch is
    /// joined.
    fn on_weights(
        &mut self,
        info: WeightsInfo,
        restore: Option<(u32, Vec<u8>)>,
    ) -> Result<(), ActorError> {
        let id = self.id();
        let (newer, new_epoch) = match &self.holding {
            None => (true, true),
            Some(h) => {
                let other_epoch = h.info.learner_epoch != info.learner_epoch;
                (
                    other_epoch || info.policy_version > h.info.policy_version,
                    other_epoch,
                )
            }
        };
        if !newer {
            return Ok(());
        }
        self.agent
            .import_weights(info.layout_hash, &self.params)
            .map_err(|source| ActorError::Weights {
                epoch: info.learner_epoch,
                version: info.policy_version,
                source,
            })?;
        self.summary.weights_received += 1;
        if new_epoch && self.holding.is_some() {
            tracing::info!(
                actor = id,
                epoch = info.learner_epoch,
                "a new learner: joining it"
            );
            self.join_pending = true;
            self.last_join = None;
        }
        if self.learner_unreachable {
            tracing::info!(actor = id, "the learner is back");
            self.learner_unreachable = false;
        }
        if let Some((num_envs, bytes)) = restore {
            self.restore_shard(num_envs, &bytes);
        }
        let seed = version_seed(self.settings.seed, id, info.policy_version);
        self.envs.reseed(seed);
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed_ac70);
        tracing::debug!(
            actor = id,
            version = info.policy_version,
            steps = info.steps_per_env,
            "new weights"
        );
        self.holding = Some(Holding {
            info,
            remaining: info.steps_per_env,
            unbounded: info.steps_per_env == 0,
        });
        Ok(())
    }

    /// Puts the shard state the learner sent back in place; one that does not fit this shard
    /// is logged and the shard goes on as it is (the run is then not exact, nothing else).
    fn restore_shard(&mut self, num_envs: u32, bytes: &[u8]) {
        let id = self.id();
        let restored = if num_envs as usize != self.settings.num_envs {
            Err(format!(
                "it is of {num_envs} envs, this actor steps {}",
                self.settings.num_envs
            ))
        } else {
            swarm_env::VecEnvState::from_bytes(bytes)
                .map_err(|e| e.to_string())
                .and_then(|state| self.envs.restore(state).map_err(|e| e.to_string()))
        };
        match restored {
            Ok(()) => tracing::info!(actor = id, "restored the env shard of the checkpoint"),
            Err(why) => tracing::warn!(
                actor = id,
                "the checkpoint's env shard does not fit ({why}); starting fresh episodes"
            ),
        }
    }

    /// Sends the owed join (every heartbeat period until a learner takes it) and the
    /// heartbeat that keeps this actor a member while it waits.
    fn keep_joined(&mut self) -> Result<(), ActorError> {
        let id = self.id();
        let period = self.settings.heartbeat;
        if self.join_pending && self.last_join.is_none_or(|t| t.elapsed() >= period) {
            self.last_join = Some(Instant::now());
            let join = Control::Join {
                protocol_version: PROTOCOL_VERSION,
                config_hash: self.config_hash,
                actor_id: id,
                nonce: self.nonce,
                process_id: std::process::id(),
                num_envs: self.settings.num_envs as u32,
            };
            if self.port.send(&Outgoing::control(&join))?.delivered() {
                self.last_contact = Instant::now();
                self.join_pending = false;
                tracing::info!(actor = id, "joined the learner");
            } else {
                self.port.maintain()?;
            }
        }
        if self.last_heartbeat.elapsed() >= period {
            self.last_heartbeat = Instant::now();
            let (learner_epoch, policy_version) = self
                .holding
                .as_ref()
                .map_or((0, 0), |h| (h.info.learner_epoch, h.info.policy_version));
            let heartbeat = Control::Heartbeat {
                actor_id: id,
                nonce: self.nonce,
                config_hash: self.config_hash,
                process_id: std::process::id(),
                num_envs: self.settings.num_envs as u32,
                learner_epoch,
                policy_version,
                fragments_sent: match self.sent_of_epoch {
                    (epoch, sent) if epoch == learner_epoch => sent,
                    _ => 0,
                },
            };
            let delivered = self.port.send(&Outgoing::control(&heartbeat))?.delivered();
            if delivered {
                self.last_contact = Instant::now();
            } else if !self.join_pending {
                self.unreachable("the learner is unreachable");
                self.port.maintain()?;
            }
        }
        Ok(())
    }

    fn unreachable(&mut self, what: &str) {
        if !self.learner_unreachable {
            tracing::warn!(
                actor = self.id(),
                "{what}; waiting for a learner to publish weights"
            );
            self.learner_unreachable = true;
        }
    }

    /// Steps the shard for the next fragment of the current order and sends it.
    fn collect_and_send(&mut self) -> Result<(), ActorError> {
        let h = self.holding.as_mut().expect("collecting implies weights");
        let steps = if h.unbounded {
            self.settings.fragment_steps as u64
        } else {
            h.remaining.min(self.settings.fragment_steps as u64)
        };
        self.fragment.info = FragmentInfo {
            actor_id: self.settings.actor_id,
            learner_epoch: h.info.learner_epoch,
            policy_version: h.info.policy_version,
            sequence: self.sequence,
            config_hash: self.config_hash,
            nonce: self.nonce,
        };
        if !h.unbounded {
            h.remaining -= steps;
        }
        let last_of_order = !h.unbounded && h.remaining == 0;
        collect_fragment(
            &self.agent,
            &mut self.envs,
            steps as usize,
            &mut self.rng,
            &mut self.fragment,
        )?;
        if last_of_order {
            // The round may end here: the learner keeps this for its checkpoint.
            self.fragment.shard_state = self.envs.state().to_bytes();
        }
        self.summary.slots += steps * self.settings.num_envs as u64;
        self.summary.episodes += self.fragment.batch.episodes.len() as u64;
        if self
            .port
            .send(&Outgoing::Fragment(&self.fragment))?
            .delivered()
        {
            self.last_contact = Instant::now();
            self.summary.fragments_sent += 1;
            let epoch = self.fragment.info.learner_epoch;
            if self.sent_of_epoch.0 != epoch {
                self.sent_of_epoch = (epoch, 0);
            }
            self.sent_of_epoch.1 += 1;
            self.sequence += 1;
        } else {
            self.summary.fragments_dropped += 1;
            self.unreachable("a fragment reached no learner");
            // Nobody takes this epoch's data any more: wait for new weights.
            if let Some(h) = self.holding.as_mut() {
                h.remaining = 0;
                h.unbounded = false;
            }
            self.port.maintain()?;
        }
        Ok(())
    }
}

fn other_kind(m: &Message<'_>) -> &'static str {
    match m {
        Message::Fragment(_) => "fragment",
        Message::Weights(_) => "weights",
        Message::Control(_) => "control",
    }
}

/// Steps every env of `envs` `steps` times with `agent`'s stochastic policy and writes the
/// transitions into `fragment` (rows step-major: row s·E + e), keeping its `info`.
pub fn collect_fragment(
    agent: &Agent,
    envs: &mut VecEnv,
    steps: usize,
    rng: &mut Xoshiro256PlusPlus,
    fragment: &mut Fragment,
) -> Result<(), ActorError> {
    fragment.clear(envs.num_envs());
    fragment.env_ids.extend(0..envs.num_envs() as u32);
    mahppo::ppo::collect_batch(agent, envs, steps, rng, &mut fragment.batch)
        .map_err(ActorError::Step)?;
    debug_assert!(fragment.check_lengths().is_ok());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::transport::inproc::InProcessReceived;
    use protocol::transport::Delivery;

    /// A port with no learner behind it whose first send takes `stall` (the process stopped
    /// in the middle of a turn).
    struct StallingPort {
        stall: Option<Duration>,
    }

    impl ActorPort for StallingPort {
        type Received = InProcessReceived;
        fn send(&mut self, _: &protocol::Outgoing<'_>) -> Result<Delivery, TransportError> {
            if let Some(stall) = self.stall.take() {
                std::thread::sleep(stall);
            }
            Ok(Delivery::NoReceiver)
        }
        fn recv(&mut self, timeout: Duration) -> Result<Option<InProcessReceived>, TransportError> {
            std::thread::sleep(timeout.min(Duration::from_millis(20)));
            Ok(None)
        }
        fn maintain(&mut self) -> Result<(), TransportError> {
            Ok(())
        }
    }

    #[test]
    fn a_pause_inside_a_turn_is_not_the_learners_silence() {
        let config = RunConfig::from_toml_str(
            "[env]\nslots_per_episode = 8\n[mahppo]\nactor_trunk = [8]\nbranch_width = 4\n\
             critic_hidden = [8]\nbuffer_size = 16\nminibatch_size = 8\n[run]\n\
             envs_per_actor = 1\nfragment_steps = 8\nheartbeat_ms = 50\n\
             no_learner_timeout_s = 1.0\n",
            "test.toml",
        )
        .unwrap();
        let settings = ActorSettings::from_config(&config, 3);
        let mut port = StallingPort {
            stall: Some(Duration::from_millis(1500)),
        };
        let stop = AtomicBool::new(false);
        let err = run(&mut port, &config, &settings, &stop).unwrap_err();
        // The 1.5 s stall is not counted: the actor gives up after 1 s of silence after it.
        let ActorError::NoLearner { waited_s } = err else {
            panic!("{err}")
        };
        assert!(
            (1.0..1.4).contains(&waited_s),
            "the silence counted was {waited_s} s"
        );
    }

    #[test]
    fn the_receive_spin_reaches_the_transport_settings_and_defaults_to_the_transports() {
        let c = RunConfig::from_toml_str("[run]\nreceive_spin_us = 0\n", "x.toml").unwrap();
        let s = ipc_settings(&c, "swarmrl/x");
        assert_eq!(s.receive_spin, Duration::ZERO);
        assert_eq!(s.prefix, "swarmrl/x");
        let d = ipc_settings(&RunConfig::default(), "swarmrl/y");
        assert_eq!(d.receive_spin, protocol::transport::DEFAULT_RECEIVE_SPIN);
        assert_eq!(
            d.fragment_bytes,
            protocol::transport::ipc::IpcSettings::new("").fragment_bytes
        );
    }
}
