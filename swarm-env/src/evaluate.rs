//! Running a policy for whole episodes and summarising the metrics.

use serde::Serialize;

use crate::action::JointAction;
use crate::config::{Config, ConfigError};
use crate::env::{EpisodeMetrics, StepError, SwarmEnv};
use crate::fairness::{carried_fairness_with_ci, CarriedFairness, CARRIED_FAIRNESS_RESAMPLES};
use crate::policy::Policy;
use crate::vec_env::episode_seed;

/// Evaluation episodes draw their seeds from this env-index stream, which no training shard
/// uses (shards number their envs from 0), so evaluation and training never share an episode.
pub const EVALUATION_STREAM: u64 = u64::MAX;

/// The stream of the learner's evaluation during training (`run.eval_every_updates`): apart
/// from every training shard's and from [`EVALUATION_STREAM`], so the episodes a run is
/// watched on during training are never the final evaluation's.
pub const TRAINING_EVALUATION_STREAM: u64 = u64::MAX - 1;

/// Mean, sample standard deviation, minimum and maximum of one metric.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricSummary {
    /// The metric's name (see [`EpisodeMetrics::named_values`]).
    pub name: &'static str,
    /// Mean over episodes.
    pub mean: f64,
    /// Sample standard deviation (n − 1), 0 for one episode.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl MetricSummary {
    /// Summarises `values` (at least one).
    pub fn of(name: &'static str, values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        Self {
            name,
            mean,
            std: var.sqrt(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// Per-episode metrics of an evaluation and their summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// The policy's name.
    pub policy: String,
    /// The seed of the evaluation.
    pub seed: u64,
    /// One entry per episode, in order.
    pub episodes: Vec<EpisodeMetrics>,
    /// One entry per metric, in [`EpisodeMetrics::named_values`] order.
    pub summary: Vec<MetricSummary>,
    /// R̄_k(T) of every GU at the end of each episode, in order.
    pub final_rates: Vec<Vec<f64>>,
    /// `fairness_carried` over the episodes in order (SPEC §8), with its bootstrap interval.
    pub fairness_carried: CarriedFairness,
}

impl Evaluation {
    /// The summary of metric `name`, if there is one.
    pub fn metric(&self, name: &str) -> Option<&MetricSummary> {
        self.summary.iter().find(|s| s.name == name)
    }
}

/// Why an evaluation stopped.
#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    /// The config is not valid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Zero episodes were asked for.
    #[error("evaluation needs at least one episode")]
    NoEpisodes,
    /// The policy produced an action the environment rejects.
    #[error("policy `{policy}` in episode {episode}, slot {slot}: {source}")]
    Step {
        /// The policy.
        policy: String,
        /// Episode index.
        episode: usize,
        /// Slot (1-based) that failed.
        slot: usize,
        /// The environment's error.
        source: StepError,
    },
}

/// Runs `policy` for `episodes` episodes of `config`'s scenario. Episode i uses environment
/// seed `episode_seed(seed, EVALUATION_STREAM, i)` and resets the policy with seed i's mix, so
/// the same arguments always give the same result.
pub fn evaluate(
    policy: &mut dyn Policy,
    config: &Config,
    episodes: usize,
    seed: u64,
) -> Result<Evaluation, EvaluateError> {
    evaluate_observed(policy, config, episodes, seed, &mut |_, _| {})
}

/// [`evaluate`], calling `on_slot(episode, &env)` after every reset (slot 0) and every step,
/// so a caller can record trajectories or show progress without a loop of its own.
pub fn evaluate_observed(
    policy: &mut dyn Policy,
    config: &Config,
    episodes: usize,
    seed: u64,
    on_slot: &mut dyn FnMut(usize, &SwarmEnv),
) -> Result<Evaluation, EvaluateError> {
    if episodes == 0 {
        return Err(EvaluateError::NoEpisodes);
    }
    let mut env = SwarmEnv::new(config.clone())?;
    let mut action = JointAction::idle(config);
    let mut results = Vec::with_capacity(episodes);
    let mut final_rates = Vec::with_capacity(episodes);
    for episode in 0..episodes {
        let env_seed = episode_seed(seed, EVALUATION_STREAM, episode as u64);
        let mut observation = env.reset(env_seed).to_vec();
        policy.reset(env_seed.rotate_left(17) ^ 0x5eed);
        on_slot(episode, &env);
        loop {
            policy.act(&observation, &mut action);
            let slot = env.slot() + 1;
            let t = env.step(&action).map_err(|source| EvaluateError::Step {
                policy: policy.name().to_string(),
                episode,
                slot,
                source,
            })?;
            let done = t.done;
            if !done {
                observation.copy_from_slice(t.observation);
            }
            on_slot(episode, &env);
            if done {
                break;
            }
        }
        results.push(env.episode_metrics());
        final_rates.push(env.cumulative_rates().to_vec());
        tracing::debug!(episode, "evaluation episode done");
    }
    let names = EpisodeMetrics::default()
        .named_values()
        .map(|(name, _)| name);
    let summary = names
        .iter()
        .enumerate()
        .map(|(i, &name)| {
            let values: Vec<f64> = results.iter().map(|e| e.named_values()[i].1).collect();
            MetricSummary::of(name, &values)
        })
        .collect();
    // The bootstrap's own stream: apart from every episode's seed of this evaluation.
    let fairness_carried = carried_fairness_with_ci(
        &final_rates,
        CARRIED_FAIRNESS_RESAMPLES,
        episode_seed(seed, EVALUATION_STREAM, u64::MAX),
    );
    Ok(Evaluation {
        policy: policy.name().to_string(),
        seed,
        episodes: results,
        summary,
        final_rates,
        fairness_carried,
    })
}
