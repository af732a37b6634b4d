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
}

impl ActorSettings {
    /// Settings for actor `actor_id` from the run's configuration.
    pub fn from_config(config: &RunConfig, actor_id: u32) -> Self {
        Self {
            actor_id,
            num_envs: config.run.envs_per_actor,
            seed: config.mahppo.seed,
            fragment_steps: config.run.fragment_steps,
            heartbeat: Duration::from_millis(config.run.heartbeat_ms),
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

/// Runs the actor on `port` until the learner shuts it down or `stop` is set.
pub fn run<P: ActorPort>(
    port: &mut P,
    config: &RunConfig,
    settings: &ActorSettings,
    stop: &AtomicBool,
) -> Result<ActorSummary, ActorError> {
    let config_hash = config.hash();
    let id = settings.actor_id;
    let mut agent = Agent::new(&config.env, config.mahppo.clone())?;
    let mut envs = VecEnv::new(&config.env, settings.num_envs, settings.seed)?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(settings.seed);
    let mut params = vec![0.0f32; agent.weights_layout().len()];
    let mut summary = ActorSummary {
        exit: Exit::Stopped,
        fragments_sent: 0,
        fragments_dropped: 0,
        slots: 0,
        episodes: 0,
        weights_received: 0,
        rejected: 0,
    };
    let join = Outgoing::control(&Control::Join {
        protocol_version: PROTOCOL_VERSION,
        config_hash,
        actor_id: id,
        process_id: std::process::id(),
        num_envs: settings.num_envs as u32,
    });
    let mut holding: Option<Holding> = None;
    let mut join_pending = true;
    let mut last_join: Option<Instant> = None;
    let mut last_heartbeat = Instant::now();
    let mut learner_unreachable = false;
    let mut warned: BTreeSet<RejectReason> = BTreeSet::new();
    let mut sequence = 0u64;
    let mut fragment = Fragment::with_capacity(
        FragmentInfo::default(),
        *agent.dims(),
        settings.num_envs,
        settings.fragment_steps,
    );

    loop {
        if stop.load(Ordering::Relaxed) {
            let _ = port.send(&Outgoing::control(&Control::Leave { actor_id: id }));
            return Ok(summary);
        }
        let collecting = !join_pending
            && holding
                .as_ref()
                .is_some_and(|h| h.unbounded || h.remaining > 0);
        // Between fragments: take whatever the learner sent; when idle, block for it.
        let mut timeout = if collecting {
            Duration::ZERO
        } else {
            settings.heartbeat.min(Duration::from_millis(100))
        };
        while let Some(received) = port.recv(timeout)? {
            timeout = Duration::ZERO;
            match received.decode(config_hash) {
                Ok(Message::Weights(w)) => {
                    let newer = match &holding {
                        None => true,
                        Some(h) => {
                            h.info.learner_epoch != w.info.learner_epoch
                                || w.info.policy_version > h.info.policy_version
                        }
                    };
                    if !newer {
                        continue;
                    }
                    let new_epoch = holding
                        .as_ref()
                        .is_none_or(|h| h.info.learner_epoch != w.info.learner_epoch);
                    w.copy_into(&mut params);
                    agent
                        .import_weights(w.info.layout_hash, &params)
                        .map_err(|source| ActorError::Weights {
                            epoch: w.info.learner_epoch,
                            version: w.info.policy_version,
                            source,
                        })?;
                    summary.weights_received += 1;
                    if new_epoch && holding.is_some() {
                        tracing::info!(
                            actor = id,
                            epoch = w.info.learner_epoch,
                            "a new learner: joining it"
                        );
                        join_pending = true;
                        last_join = None;
                    }
                    if learner_unreachable {
                        tracing::info!(actor = id, "the learner is back");
                        learner_unreachable = false;
                    }
                    let seed = version_seed(settings.seed, id, w.info.policy_version);
                    envs.reseed(seed);
                    rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed_ac70);
                    tracing::debug!(
                        actor = id,
                        version = w.info.policy_version,
                        steps = w.info.steps_per_env,
                        "new weights"
                    );
                    holding = Some(Holding {
                        info: w.info,
                        remaining: w.info.steps_per_env,
                        unbounded: w.info.steps_per_env == 0,
                    });
                }
                Ok(Message::Control(Control::Shutdown { reason, .. })) => {
                    tracing::info!(actor = id, %reason, "the learner shut the run down");
                    let _ = port.send(&Outgoing::control(&Control::Leave { actor_id: id }));
                    summary.exit = Exit::Shutdown(reason);
                    return Ok(summary);
                }
                Ok(other) => {
                    tracing::warn!(actor = id, kind = ?other_kind(&other), "unexpected message from the learner");
                }
                Err(e) => {
                    summary.rejected += 1;
                    if warned.insert(e.reason()) {
                        tracing::warn!(actor = id, error = %e, "rejected a message from the learner (further ones of this kind are only counted)");
                    }
                }
            }
        }

        if join_pending && last_join.is_none_or(|t| t.elapsed() >= settings.heartbeat) {
            last_join = Some(Instant::now());
            if port.send(&join)?.delivered() {
                join_pending = false;
                tracing::info!(actor = id, "joined the learner");
            } else {
                port.maintain()?;
            }
        }
        if last_heartbeat.elapsed() >= settings.heartbeat {
            last_heartbeat = Instant::now();
            let (learner_epoch, policy_version) = holding
                .as_ref()
                .map_or((0, 0), |h| (h.info.learner_epoch, h.info.policy_version));
            let heartbeat = Outgoing::control(&Control::Heartbeat {
                actor_id: id,
                learner_epoch,
                policy_version,
                fragments_sent: summary.fragments_sent,
            });
            if !port.send(&heartbeat)?.delivered() && !join_pending {
                if !learner_unreachable {
                    tracing::warn!(
                        actor = id,
                        "the learner is unreachable; waiting for a learner to publish weights"
                    );
                    learner_unreachable = true;
                }
                port.maintain()?;
            }
        }
        if !collecting {
            continue;
        }

        let h = holding.as_mut().expect("collecting implies weights");
        let steps = if h.unbounded {
            settings.fragment_steps as u64
        } else {
            h.remaining.min(settings.fragment_steps as u64)
        };
        fragment.info = FragmentInfo {
            actor_id: id,
            learner_epoch: h.info.learner_epoch,
            policy_version: h.info.policy_version,
            sequence,
            config_hash,
        };
        collect_fragment(&agent, &mut envs, steps as usize, &mut rng, &mut fragment)?;
        if !h.unbounded {
            h.remaining -= steps;
        }
        summary.slots += steps * settings.num_envs as u64;
        summary.episodes += fragment.batch.episodes.len() as u64;
        if port.send(&Outgoing::Fragment(&fragment))?.delivered() {
            summary.fragments_sent += 1;
            sequence += 1;
        } else {
            summary.fragments_dropped += 1;
            if !learner_unreachable {
                tracing::warn!(
                    actor = id,
                    "a fragment reached no learner; waiting for a learner to publish weights"
                );
                learner_unreachable = true;
            }
            // Nobody takes this epoch's data any more: wait for new weights.
            h.remaining = 0;
            h.unbounded = false;
            port.maintain()?;
        }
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
