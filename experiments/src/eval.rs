//! Evaluation of a policy over many episodes: a trained checkpoint (MAHPPO-AM or HPPO),
//! freshly initialised networks (Exploration), or swarm-env's random and heuristic policies.
//!
//! Episode i uses the environment seed `episode_seed(seed, EVALUATION_STREAM, i)` — the
//! stream no training shard uses — so every policy meets the same episodes (a paired
//! comparison) and none of them was seen in training. Learned policies act with the mode of
//! each distribution unless asked to sample.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use mahppo::ppo::Agent;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;
use swarm_env::policy::{HeuristicPolicy, Policy, RandomPolicy};
use swarm_env::{EpisodeMetrics, JointAction, SwarmEnv};

use crate::ExperimentError;

/// Which policy to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyChoice {
    /// A checkpoint directory, a run directory (its newest checkpoint), or a policy written
    /// by `export` (policy.json + policy.safetensors).
    Checkpoint(PathBuf),
    /// MAHPPO-AM networks initialised with the seed, never trained.
    Exploration,
    /// Uniformly random actions.
    Random,
    /// swarm-env's hand-made reference: k-means cluster cover, best-SINR assignment.
    Heuristic,
    /// The same, circling each centroid at the cruise speed instead of hovering.
    HeuristicLoiter,
    /// heuristic-loiter holding back the GUs served most so far: those whose served share
    /// exceeds (1 + `margin`) × the mean share wait (swarm-env's `HeuristicPolicy::fair`).
    HeuristicFair {
        /// The hold-back margin, ≥ 0.
        margin: f64,
    },
}

impl PolicyChoice {
    /// `exploration`, `random`, `heuristic`, `heuristic-loiter`, `heuristic-fair` (margin
    /// [`swarm_env::policy::DEFAULT_HOLD_BACK_MARGIN`]), `heuristic-fair:MARGIN`, or a path.
    pub fn parse(text: &str) -> Result<Self, ExperimentError> {
        Ok(match text {
            "exploration" => Self::Exploration,
            "random" => Self::Random,
            "heuristic" => Self::Heuristic,
            "heuristic-loiter" => Self::HeuristicLoiter,
            _ => match swarm_env::policy::fair_margin_of(text) {
                Some(margin) => Self::HeuristicFair {
                    margin: margin.map_err(|e| ExperimentError::PolicyName {
                        text: text.to_string(),
                        message: e.to_string(),
                    })?,
                },
                None => Self::Checkpoint(PathBuf::from(text)),
            },
        })
    }
}

/// What to evaluate, and how.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The policy.
    pub policy: PolicyChoice,
    /// Number of evaluation episodes.
    pub episodes: usize,
    /// Seed of the evaluation episodes (and of Exploration's networks).
    pub seed: u64,
    /// The scenario [default: the checkpoint's, or Table 1].
    pub env: Option<swarm_env::Config>,
    /// Exploration's hyperparameters (its networks and how their outputs become actions)
    /// [default: the paper's]; the seed is always `seed`.
    pub exploration: Option<mahppo::MahppoConfig>,
    /// Override T, slots per episode.
    pub slots: Option<usize>,
    /// Sample actions instead of taking each distribution's mode.
    pub stochastic: bool,
    /// A learned policy's fairness hold-back margin for this evaluation (`[mahppo]
    /// hold_back_margin`), in place of the one it was trained with [default: its own].
    pub hold_back: Option<f64>,
}

/// Mean, standard deviation, 95% confidence interval of the mean, minimum and maximum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean over the episodes.
    pub mean: f64,
    /// Sample standard deviation (n − 1).
    pub std: f64,
    /// Half-width of the 95% confidence interval of the mean, 1.96 · std / √n (normal
    /// approximation; n = 100 in the paper's experiments).
    pub ci95: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Stat {
    /// Of `values` (at least one).
    pub fn of(values: &[f64]) -> Self {
        let s = swarm_env::MetricSummary::of("", values);
        Self {
            mean: s.mean,
            std: s.std,
            ci95: 1.96 * s.std / (values.len() as f64).sqrt(),
            min: s.min,
            max: s.max,
        }
    }
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// `mahppo`, `hppo` (checkpoints), `exploration`, `random` or `heuristic`.
    pub method: String,
    /// What was evaluated (the checkpoint's path, or the method).
    pub policy: String,
    /// Number of evaluation episodes.
    pub episodes: usize,
    /// The training seed (`[mahppo] seed`).
    pub seed: u64,
    /// T, slots per episode of the evaluated scenario.
    pub slots_per_episode: usize,
    /// Whether actions were sampled.
    pub stochastic: bool,
    /// The scenario evaluated (T included), so a report draws the right area and names the
    /// energy reading.
    pub scenario: swarm_env::Config,
    /// Per metric (see `EpisodeMetrics::named_values`), and the service geometry of
    /// [`crate::service::NAMES`].
    pub metrics: std::collections::BTreeMap<String, Stat>,
    /// `fairness_carried` (SPEC §8): Jain over every GU's cumulative rate summed over the
    /// episodes, the figure the paper's 0.98–0.99 compares with; its 95% interval is a
    /// ± 1.96 bootstrap standard errors (episodes resampled whole), at most 1.
    pub fairness_carried: swarm_env::CarriedFairness,
    /// The `fairness_exponent` β the policy was trained with (1 for the heuristics); the
    /// evaluation itself always scores eq. 32 (β = 1).
    pub trained_fairness_exponent: f64,
    /// The `fairness_reset` the policy was trained with (`episode` for the heuristics); the
    /// evaluation itself always resets R̄_k every episode (SPEC §4) and reports the carried
    /// figure as `fairness_carried`.
    pub trained_fairness_reset: swarm_env::FairnessReset,
    /// The fairness hold-back margin in effect: a learned policy's (its own `[mahppo]
    /// hold_back_margin` or `--hold-back`'s), heuristic-fair's; `null` for the rest.
    pub hold_back_margin: Option<f64>,
}

/// An evaluation's results.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The summary.
    pub summary: Summary,
    /// Every episode's metrics, in order.
    pub episodes: Vec<EpisodeMetrics>,
    /// `trajectories.csv` text.
    pub trajectories: String,
    /// R̄_k(T) of every GU at the end of each episode (`final_rates.csv`).
    pub final_rates: Vec<Vec<f64>>,
}

/// Header of `final_rates.csv`: one row per episode, R̄_k(T) of GU k in column `rate_k`, so
/// evaluations pooled later (several training seeds) can recompute `fairness_carried`.
pub fn final_rates_header(num_users: usize) -> String {
    let mut header = "episode".to_string();
    for k in 0..num_users {
        let _ = write!(header, ",rate_{k}");
    }
    header
}

/// A policy whose every action is kept for the service geometry ([`crate::service`]).
struct Recorded<'a> {
    inner: &'a mut dyn Policy,
    last: std::rc::Rc<std::cell::RefCell<JointAction>>,
}

impl Policy for Recorded<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
    }

    fn act(&mut self, observation: &[f64], action: &mut JointAction) {
        self.inner.act(observation, action);
        self.last.borrow_mut().clone_from(action);
    }
}

/// A learned policy acting through `swarm_env::Policy`.
struct AgentPolicy {
    agent: Agent,
    name: String,
    deterministic: bool,
    rng: Xoshiro256PlusPlus,
}

impl Policy for AgentPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, seed: u64) {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    }

    fn act(&mut self, observation: &[f64], action: &mut JointAction) {
        let sampled = self
            .agent
            .act(observation, self.deterministic, &mut self.rng);
        action.clone_from(&sampled.actions[0]);
    }
}

/// Header of `trajectories.csv`: one row per (episode, slot, object). `kind` is `uav` (with
/// velocity and the slot's propulsion energy), `gu` (with `obstructed` = 1 inside an
/// obstructed area) or `area` (an obstructed square: x, y = its lower corner, `side_m`).
pub const TRAJECTORIES_HEADER: &str =
    "episode,slot,kind,index,x_m,y_m,h_m,vx_mps,vy_mps,vz_mps,energy_j,obstructed,side_m";

fn record_slot(out: &mut String, episode: usize, env: &SwarmEnv) {
    let slot = env.slot();
    let info = env.info();
    let f = |x: f64, decimals: usize| format!("{x:.decimals$}");
    let key = |kind: &str, i: usize| {
        [
            episode.to_string(),
            slot.to_string(),
            kind.to_string(),
            i.to_string(),
        ]
    };
    for (m, (q, v)) in env
        .uav_positions_m()
        .iter()
        .zip(env.uav_velocities_mps())
        .enumerate()
    {
        let e = if slot == 0 { 0.0 } else { info.uav_energy_j[m] };
        let cells = [
            f(q.x, 3),
            f(q.y, 3),
            f(q.z, 3),
            f(v.x, 4),
            f(v.y, 4),
            f(v.z, 4),
            f(e, 3),
            String::new(),
            String::new(),
        ];
        out.push_str(&csv_record(key("uav", m).into_iter().chain(cells)));
    }
    for (k, p) in env.user_positions_m().iter().enumerate() {
        let obstructed = env
            .obstructed_areas()
            .iter()
            .any(|a| a.contains(p[0], p[1]));
        let mut cells = vec![f(p[0], 3), f(p[1], 3)];
        cells.extend(std::iter::repeat_n(String::new(), 5));
        cells.extend([u8::from(obstructed).to_string(), String::new()]);
        out.push_str(&csv_record(key("gu", k).into_iter().chain(cells)));
    }
    if slot == 0 {
        for (i, a) in env.obstructed_areas().iter().enumerate() {
            let mut cells = vec![f(a.x_min_m, 3), f(a.y_min_m, 3)];
            cells.extend(std::iter::repeat_n(String::new(), 6));
            cells.push(f(a.side_m, 3));
            out.push_str(&csv_record(key("area", i).into_iter().chain(cells)));
        }
    }
}

/// One CSV record, newline-terminated, as the `csv` crate writes it.
fn csv_record<S: AsRef<[u8]>>(cells: impl IntoIterator<Item = S>) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(cells)
        .expect("a CSV record writes to memory");
    String::from_utf8(w.into_inner().expect("a CSV writer flushes to memory"))
        .expect("cells of UTF-8 make a UTF-8 record")
}

/// What is evaluated: the policy, its scenario and its names.
struct Subject {
    policy: Box<dyn Policy>,
    scenario: swarm_env::Config,
    /// `mahppo`, `hppo`, `exploration`, `random`, `heuristic`, `heuristic-loiter` or
    /// `heuristic-fair`.
    method: String,
    /// The checkpoint's path, or the method.
    label: String,
    /// The fairness hold-back in effect (see [`Summary::hold_back_margin`]).
    hold_back_margin: Option<f64>,
}

/// Builds the policy and its scenario.
fn policy_of(opts: &EvalOptions) -> Result<Subject, ExperimentError> {
    let deterministic = !opts.stochastic;
    let learned = matches!(
        opts.policy,
        PolicyChoice::Checkpoint(_) | PolicyChoice::Exploration
    );
    if let (false, Some(margin)) = (learned, opts.hold_back) {
        return Err(ExperimentError::PolicyName {
            text: format!("{:?} with a hold-back of {margin}", opts.policy),
            message: "the hold-back masks a learned policy's assignment (a checkpoint or \
                      exploration); the heuristic that holds back is heuristic-fair:MARGIN"
                .into(),
        });
    }
    match &opts.policy {
        PolicyChoice::Checkpoint(path) => checkpoint_subject(opts, path, deterministic),
        PolicyChoice::Exploration => exploration_subject(opts, deterministic),
        PolicyChoice::Random => {
            let env = opts.env.clone().unwrap_or_default();
            let p = RandomPolicy::new(&env, opts.seed);
            Ok(Subject {
                policy: Box::new(p),
                scenario: env,
                method: "random".into(),
                label: "random".into(),
                hold_back_margin: None,
            })
        }
        PolicyChoice::Heuristic | PolicyChoice::HeuristicLoiter => {
            let env = opts.env.clone().unwrap_or_default();
            let p = match opts.policy {
                PolicyChoice::HeuristicLoiter => HeuristicPolicy::loiter(&env),
                _ => HeuristicPolicy::new(&env),
            };
            let name = p.name().to_string();
            Ok(Subject {
                policy: Box::new(p),
                scenario: env,
                method: name.clone(),
                label: name,
                hold_back_margin: None,
            })
        }
        PolicyChoice::HeuristicFair { margin } => {
            // The served shares it reads are an observation extra; they change nothing else,
            // so these are the same episodes as every other policy's.
            let mut env = opts.env.clone().unwrap_or_default();
            env.observation_extras = true;
            let p =
                HeuristicPolicy::fair(&env, *margin).map_err(|e| ExperimentError::PolicyName {
                    text: format!("heuristic-fair:{margin}"),
                    message: e.to_string(),
                })?;
            Ok(Subject {
                policy: Box::new(p),
                scenario: env,
                method: "heuristic-fair".into(),
                label: format!("heuristic-fair:{margin}"),
                hold_back_margin: Some(*margin),
            })
        }
    }
}

/// The scenario to evaluate a policy trained on `trained` with `network` in: `--config`'s,
/// or the policy's own. The per-UAV networks are fixed-size (one per UAV, over the whole
/// swarm's observation), so a scenario of another size, or with another observation layout,
/// is refused naming both; the entity networks fly any M and K (N and the observation layout
/// stay).
fn scenario_of(
    opts: &EvalOptions,
    trained: &swarm_env::Config,
    network: mahppo::config::Network,
    policy: &Path,
) -> Result<swarm_env::Config, ExperimentError> {
    let Some(env) = &opts.env else {
        return Ok(trained.clone());
    };
    if network == mahppo::config::Network::Entity {
        let layout = |c: &swarm_env::Config| (c.num_subcarriers, c.observation_extras);
        if layout(env) != layout(trained) {
            return Err(ExperimentError::Malformed {
                path: policy.to_path_buf(),
                message: format!(
                    "this size-free policy flies any M and K, but not another N or observation \
                     layout: trained with N = {} and observation_extras = {}, the --config \
                     scenario has N = {} and observation_extras = {}",
                    trained.num_subcarriers,
                    trained.observation_extras,
                    env.num_subcarriers,
                    env.observation_extras
                ),
            });
        }
        return Ok(env.clone());
    }
    let size = |c: &swarm_env::Config| {
        format!(
            "M = {}, K = {}, N = {}{}",
            c.num_uavs,
            c.num_users,
            c.num_subcarriers,
            if c.observation_extras {
                " with the observation extras"
            } else {
                ""
            }
        )
    };
    if size(env) != size(trained) {
        return Err(ExperimentError::Malformed {
            path: policy.to_path_buf(),
            message: format!(
                "this policy's networks are fixed-size (one per UAV over the whole swarm's \
                 observation): trained at {}, it cannot fly the --config scenario's {}; \
                 evaluate it at its own size",
                size(trained),
                size(env)
            ),
        });
    }
    Ok(env.clone())
}

/// A checkpoint's (or an export's) policy, with the hold-back if one is asked for.
fn checkpoint_subject(
    opts: &EvalOptions,
    path: &Path,
    deterministic: bool,
) -> Result<Subject, ExperimentError> {
    if crate::export::is_export(path) {
        let exported = crate::export::Exported::read(path)?;
        let env = scenario_of(opts, &exported.env, exported.mahppo.network, path)?;
        let mut mahppo = exported.mahppo.clone();
        if opts.hold_back.is_some() {
            mahppo.hold_back_margin = opts.hold_back;
        }
        let agent = exported.agent(&env, mahppo)?;
        Ok(learned_subject(
            agent,
            env,
            deterministic,
            path,
            opts.hold_back,
        ))
    } else {
        let dir = mahppo::checkpoint::resolve(path)?;
        let manifest = mahppo::checkpoint::read_manifest(&dir)?;
        let env = scenario_of(opts, &manifest.env, manifest.mahppo.network, &dir)?;
        let mut mahppo = manifest.mahppo.clone();
        if opts.hold_back.is_some() {
            mahppo.hold_back_margin = opts.hold_back;
        }
        let mut agent = Agent::new(&env, mahppo)?;
        mahppo::checkpoint::load(&mut agent, &dir)?;
        Ok(learned_subject(
            agent,
            env,
            deterministic,
            &dir,
            opts.hold_back,
        ))
    }
}

/// The untrained policy (Exploration's mode), with the hold-back if one is asked for.
fn exploration_subject(
    opts: &EvalOptions,
    deterministic: bool,
) -> Result<Subject, ExperimentError> {
    let env = opts.env.clone().unwrap_or_default();
    let mut config = mahppo::MahppoConfig {
        seed: opts.seed,
        ..opts.exploration.clone().unwrap_or_default()
    };
    if opts.hold_back.is_some() {
        config.hold_back_margin = opts.hold_back;
    }
    let agent = Agent::new(&env, config)?;
    let policy = AgentPolicy {
        agent,
        name: "exploration".into(),
        deterministic,
        rng: Xoshiro256PlusPlus::seed_from_u64(0),
    };
    Ok(Subject {
        policy: Box::new(policy),
        scenario: env,
        method: "exploration".into(),
        label: with_hold_back("exploration".into(), opts.hold_back),
        hold_back_margin: opts.hold_back,
    })
}

/// A trained agent (a checkpoint's or an export's) as the policy evaluated, labelled with
/// where it came from.
fn learned_subject(
    agent: Agent,
    scenario: swarm_env::Config,
    deterministic: bool,
    from: &Path,
    hold_back: Option<f64>,
) -> Subject {
    let method = agent.config().algo.name().to_string();
    let hold_back_margin = agent.config().hold_back_margin;
    Subject {
        policy: Box::new(AgentPolicy {
            agent,
            name: method.clone(),
            deterministic,
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
        }),
        scenario,
        method,
        label: with_hold_back(from.display().to_string(), hold_back),
        hold_back_margin,
    }
}

/// `label`, and the hold-back margin when the evaluation sets one.
fn with_hold_back(label: String, hold_back: Option<f64>) -> String {
    match hold_back {
        None => label,
        Some(margin) => format!("{label} with hold_back_margin = {margin}"),
    }
}

/// Sets the scenario to evaluate on the paper's scale, returning what the policy was trained
/// with: returns are eq. 32's for every policy (β only shaped the training), and every
/// evaluation resets R̄_k each episode (the primary metric, SPEC §4; the carried figure is
/// fairness_carried).
fn on_the_paper_scale(env_config: &mut swarm_env::Config) -> (f64, swarm_env::FairnessReset) {
    let trained_fairness_exponent = env_config.fairness_exponent;
    if trained_fairness_exponent != 1.0 {
        tracing::info!(
            trained_fairness_exponent,
            "the policy was trained with fairness_exponent β ≠ 1; its return is evaluated under eq. 32 (β = 1)"
        );
        env_config.fairness_exponent = 1.0;
    }
    let trained_fairness_reset = env_config.fairness_reset;
    if trained_fairness_reset != swarm_env::FairnessReset::Episode {
        tracing::info!(
            trained_fairness_reset = trained_fairness_reset.name(),
            "the policy was trained with R̄_k carried across episodes; it is evaluated with the per-episode reset (SPEC §4), fairness_carried pools the episodes"
        );
        env_config.fairness_reset = swarm_env::FairnessReset::Episode;
    }
    (trained_fairness_exponent, trained_fairness_reset)
}

/// Statistics of every episode metric and, for summary.json only, the service geometry.
fn metric_stats(
    episodes: &[EpisodeMetrics],
    geometry: &[crate::service::ServiceGeometry],
) -> std::collections::BTreeMap<String, Stat> {
    let names = EpisodeMetrics::default().named_values().map(|(n, _)| n);
    let mut metrics: std::collections::BTreeMap<String, Stat> = names
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let values: Vec<f64> = episodes.iter().map(|e| e.named_values()[i].1).collect();
            (name.to_string(), Stat::of(&values))
        })
        .collect();
    for (i, name) in crate::service::NAMES.iter().enumerate() {
        let values: Vec<f64> = geometry.iter().map(|g| g.values()[i]).collect();
        metrics.insert(name.to_string(), Stat::of(&values));
    }
    metrics
}

/// Runs the evaluation.
pub fn evaluate(opts: &EvalOptions) -> Result<Evaluation, ExperimentError> {
    if opts.episodes == 0 {
        return Err(ExperimentError::NoEpisodes);
    }
    let Subject {
        mut policy,
        scenario: mut env_config,
        method,
        label,
        hold_back_margin,
    } = policy_of(opts)?;
    if let Some(t) = opts.slots {
        env_config.slots_per_episode = t;
    }
    let (trained_fairness_exponent, trained_fairness_reset) = on_the_paper_scale(&mut env_config);
    env_config.validate()?;
    let mut trajectories = csv_record(TRAJECTORIES_HEADER.split(','));
    let total = opts.episodes;
    let last = std::rc::Rc::new(std::cell::RefCell::new(JointAction::idle(&env_config)));
    let mut geometry = vec![crate::service::ServiceGeometry::default(); total];
    let mut on_slot = |episode: usize, env: &SwarmEnv| {
        record_slot(&mut trajectories, episode, env);
        if env.slot() > 0 {
            geometry[episode].record(&last.borrow(), env);
        }
        if env.is_done() && (episode + 1).is_multiple_of(25) {
            tracing::info!(episode = episode + 1, of = total, "evaluating");
        }
    };
    let mut recorded = Recorded {
        inner: policy.as_mut(),
        last: last.clone(),
    };
    let evaluation = swarm_env::evaluate_observed(
        &mut recorded,
        &env_config,
        opts.episodes,
        opts.seed,
        &mut on_slot,
    )?;
    let episodes = evaluation.episodes;
    let (fairness_carried, final_rates) = (evaluation.fairness_carried, evaluation.final_rates);
    let metrics = metric_stats(&episodes, &geometry);
    Ok(Evaluation {
        summary: Summary {
            method,
            policy: label,
            episodes: opts.episodes,
            seed: opts.seed,
            slots_per_episode: env_config.slots_per_episode,
            stochastic: opts.stochastic,
            scenario: env_config.clone(),
            metrics,
            fairness_carried,
            trained_fairness_exponent,
            trained_fairness_reset,
            hold_back_margin,
        },
        episodes,
        trajectories,
        final_rates,
    })
}

/// Writes `summary.json`, `episodes.csv`, `final_rates.csv` and `trajectories.csv` into `dir`.
pub fn write(evaluation: &Evaluation, dir: &Path) -> Result<(), ExperimentError> {
    crate::check_output_dir(dir)?;
    let io = |path: PathBuf| move |source| ExperimentError::Io { path, source };
    std::fs::create_dir_all(dir).map_err(io(dir.to_path_buf()))?;
    let summary = serde_json::to_string_pretty(&evaluation.summary).expect("serialises");
    let p = dir.join("summary.json");
    std::fs::write(&p, summary + "\n").map_err(io(p.clone()))?;
    let names = EpisodeMetrics::default().named_values().map(|(n, _)| n);
    let mut csv = csv_record(std::iter::once("episode").chain(names));
    for (i, e) in evaluation.episodes.iter().enumerate() {
        let values = e.named_values().map(|(_, v)| v.to_string());
        csv.push_str(&csv_record(std::iter::once(i.to_string()).chain(values)));
    }
    let p = dir.join("episodes.csv");
    std::fs::write(&p, csv).map_err(io(p.clone()))?;
    let header = final_rates_header(evaluation.summary.scenario.num_users);
    let mut csv = csv_record(header.split(','));
    for (i, rates) in evaluation.final_rates.iter().enumerate() {
        let values = rates.iter().map(f64::to_string);
        csv.push_str(&csv_record(std::iter::once(i.to_string()).chain(values)));
    }
    let p = dir.join("final_rates.csv");
    std::fs::write(&p, csv).map_err(io(p.clone()))?;
    let p = dir.join("trajectories.csv");
    std::fs::write(&p, &evaluation.trajectories).map_err(io(p.clone()))
}
