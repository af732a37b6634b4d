//! The training loop: wait for actors, then per update: publish → gather → update → report →
//! checkpoint, until E_p episodes are done, SIGINT, or no actor is left.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::inbox::InboxCounts;
use crate::membership::MembershipEvent;
use mahppo::checkpoint;
use mahppo::ppo::Agent;
use protocol::transport::{LearnerPort, TransportError};
use protocol::{Control, WeightsInfo};
use run_config::RunConfig;
use serde_json::{json, Map, Value};

use crate::gather::{GatheredEpisode, Round, RoundOutcome};
use crate::output::{resolve_checkpoint, EvalRow, MetricsRow, RunDir};
use crate::ownership::RunLock;
use crate::port::{Command, Event, Member, PortThread};
use crate::shards::{plan_restore, RoundShards, ShardBook, SHARDS_KEY};
use crate::LearnerError;

/// How to show progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// A progress bar on stderr if it is a terminal, log lines otherwise.
    Auto,
    /// Log lines only.
    Log,
}

/// Everything a training run needs besides its transport.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The resolved configuration.
    pub config: RunConfig,
    /// The run directory.
    pub out_dir: PathBuf,
    /// Continue from this checkpoint (or run directory's newest checkpoint).
    pub resume: Option<PathBuf>,
    /// This learner start's epoch (never reused; see `protocol::WeightsInfo`).
    pub learner_epoch: u64,
    /// The service prefix actors must use (for messages).
    pub service: String,
    /// Set to stop: the current round is abandoned, a checkpoint written, actors shut down.
    pub stop: Arc<AtomicBool>,
    /// Progress display.
    pub progress: Progress,
    /// The claim on `out_dir` if the caller already holds it (the binary takes it before it
    /// writes anything there); `None`: [`train`] takes it.
    pub run_lock: Option<Arc<RunLock>>,
    /// Write TensorBoard event files into `RUN_DIR/tb/`.
    pub tensorboard: bool,
    /// Fault injection for tests; `None` in every real run.
    pub fault: Option<Fault>,
}

/// A fault a test injects into a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Fail with [`LearnerError::Injected`] right after this update (after its checkpoint,
    /// if one is due).
    FailAfter(u64),
    /// Set the stop flag during this update, after its first minibatch step: as a Ctrl-C
    /// that arrives while the update computes.
    InterruptDuring(u64),
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// E_p episodes done.
    Finished,
    /// Stopped on request (SIGINT); resumable from the checkpoint.
    Interrupted,
}

/// One update, as the observer sees it.
#[derive(Debug, Clone)]
pub struct UpdateRecord {
    /// Its metrics row.
    pub row: MetricsRow,
    /// The policy versions that had this update's parameters (the round's window).
    pub versions: std::ops::RangeInclusive<u64>,
    /// Rows of the buffer per policy version.
    pub used_by_version: BTreeMap<u64, usize>,
    /// Transitions in the buffer.
    pub rows: usize,
    /// Episodes that finished in the round.
    pub episodes: Vec<GatheredEpisode>,
    /// Whether any value in the buffer or the update statistics is NaN or infinite.
    pub non_finite: bool,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// How it ended.
    pub exit: Exit,
    /// Updates done in total.
    pub updates: u64,
    /// Episodes finished in total.
    pub episodes: u64,
    /// Env slots collected in total.
    pub env_steps: u64,
    /// The last update's metrics.
    pub last: Option<MetricsRow>,
    /// The checkpoint written at the end.
    pub checkpoint: PathBuf,
    /// Fragments and messages dropped by validation.
    pub dropped: InboxCounts,
    /// Valid fragments dropped for being of another policy version.
    pub stale_fragments: u64,
}

/// Counters that persist in checkpoints.
#[derive(Debug, Clone, Copy, Default)]
struct Counters {
    episodes: u64,
    env_steps: u64,
    /// The next policy version to publish.
    version: u64,
    wall_s: f64,
    /// Seconds spent in evaluations during training (part of `wall_s`, not of `train_s`).
    eval_s: f64,
}

impl Counters {
    fn to_extra(self) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("episodes".into(), json!(self.episodes));
        m.insert("env_steps".into(), json!(self.env_steps));
        m.insert("policy_version".into(), json!(self.version));
        m.insert("wall_s".into(), json!(self.wall_s));
        m.insert("eval_s".into(), json!(self.eval_s));
        m
    }

    fn from_extra(extra: &Map<String, Value>, dir: &Path) -> Result<Self, LearnerError> {
        let get = |key: &str| {
            extra.get(key).ok_or_else(|| LearnerError::Resume {
                path: dir.to_path_buf(),
                message: format!(
                    "checkpoint.json has no learner counter `{key}` (not a learner checkpoint?)"
                ),
            })
        };
        let u = |key: &str| -> Result<u64, LearnerError> {
            get(key)?.as_u64().ok_or_else(|| LearnerError::Resume {
                path: dir.to_path_buf(),
                message: format!("learner counter `{key}` is not an unsigned integer"),
            })
        };
        Ok(Self {
            episodes: u("episodes")?,
            env_steps: u("env_steps")?,
            version: u("policy_version")?,
            wall_s: get("wall_s")?.as_f64().unwrap_or(0.0),
            // Checkpoints from before evaluation during training have none.
            eval_s: extra.get("eval_s").and_then(Value::as_f64).unwrap_or(0.0),
        })
    }
}

/// Fields of two TOML values that differ, as dotted paths.
fn differing_fields(prefix: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(ta), toml::Value::Table(tb)) => {
            for key in ta.keys().chain(tb.keys().filter(|k| !ta.contains_key(*k))) {
                let path = format!("{prefix}.{key}");
                match (ta.get(key), tb.get(key)) {
                    (Some(x), Some(y)) => differing_fields(&path, x, y, out),
                    _ => out.push(path),
                }
            }
        }
        _ if a != b => out.push(prefix.to_string()),
        _ => {}
    }
}

/// The scenario fields a size-free policy (`network = "entity"`) may change when it resumes:
/// the swarm's size and what scales with it (the scale family's fields, `deploy/scale/`).
const RESIZABLE: [&str; 7] = [
    "env.num_uavs",
    "env.num_users",
    "env.area_x_m",
    "env.area_y_m",
    "env.obstruction.count",
    "env.uav_start",
    "env.uav_initial_positions_m",
];

/// A checkpoint can be resumed with `config` if the scenario and the algorithm are the same
/// (`episodes` may change: it is the new total; so may `micro_batch_pairs`), or, for a size-free policy, if only the
/// swarm's size differs ([`RESIZABLE`]; then `Ok(true)`: a fine-tune at another size, not an
/// exact continuation).
fn check_compatible(
    manifest: &checkpoint::Manifest,
    config: &RunConfig,
    dir: &Path,
) -> Result<bool, LearnerError> {
    let mut theirs = manifest.mahppo.clone();
    theirs.episodes = config.mahppo.episodes;
    // Micro-batches slice the same update (the order of float sums changes, not the
    // algorithm), so a resume may set them: the memory an update needs at a new size.
    theirs.micro_batch_pairs = config.mahppo.micro_batch_pairs;
    let mut diffs = Vec::new();
    let a = toml::Value::try_from(&manifest.env).expect("serialises");
    let b = toml::Value::try_from(&config.env).expect("serialises");
    differing_fields("env", &a, &b, &mut diffs);
    let a = toml::Value::try_from(&theirs).expect("serialises");
    let b = toml::Value::try_from(&config.mahppo).expect("serialises");
    differing_fields("mahppo", &a, &b, &mut diffs);
    if diffs.is_empty() {
        return Ok(false);
    }
    let resized = diffs.iter().all(|d| RESIZABLE.contains(&d.as_str()));
    let size_free = config.mahppo.network == mahppo::config::Network::Entity;
    if resized && size_free {
        return Ok(true);
    }
    Err(LearnerError::Resume {
        path: dir.to_path_buf(),
        message: format!(
            "the checkpoint was trained with another configuration; these differ: {}{}",
            diffs.join(", "),
            if resized {
                " (the swarm's size: the per-UAV networks are fixed-size, only a size-free \
                 policy, mahppo.network = \"entity\", resumes at another size)"
            } else {
                ""
            }
        ),
    })
}

/// Before a fresh run's first weights: behaviour cloning of `mahppo.imitation`'s reference
/// policy (nothing for `none`), each pass's losses in `RUN_DIR/imitation.csv`.
fn imitate_reference(
    agent: &mut Agent,
    cfg: &RunConfig,
    run_dir: &Path,
) -> Result<(), LearnerError> {
    let m = &cfg.mahppo;
    // The reference is chosen here, where the scenario's heuristics are: mahppo's imitation
    // takes any `swarm_env::Policy`.
    let mut reference = match m.imitation {
        mahppo::config::Imitation::None => return Ok(()),
        mahppo::config::Imitation::HeuristicLoiter => {
            swarm_env::policy::HeuristicPolicy::loiter(&cfg.env)
        }
    };
    let t0 = Instant::now();
    tracing::info!(
        reference = swarm_env::Policy::name(&reference),
        episodes = m.imitation_episodes,
        epochs = m.imitation_epochs,
        rounds = m.imitation_rounds,
        "imitation: behaviour cloning before the first update"
    );
    let (stats, returns) = mahppo::imitation::clone_reference(agent, &cfg.env, &mut reference)?;
    let path = run_dir.join("imitation.csv");
    let mut text = String::from(
        "round,epoch,stepping_return,assignment_ce,assignment_accuracy,power_ce,motion_se,azimuth_loss,value_mse\n",
    );
    for s in &stats {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            s.round,
            s.epoch,
            returns[s.round],
            s.assignment_ce,
            s.assignment_accuracy,
            s.power_ce,
            s.motion_se,
            s.azimuth_loss,
            s.value_mse
        ));
    }
    std::fs::write(&path, text).map_err(|source| LearnerError::Io { path, source })?;
    tracing::info!(
        elapsed_s = format!("{:.1}", t0.elapsed().as_secs_f64()),
        stepping_returns = ?returns,
        "imitation done"
    );
    Ok(())
}

/// Min, mean and max of `latest` − v over the transitions, `used_by_version` counting them
/// by the weights version v that collected them.
fn policy_lag(latest: u64, used_by_version: &BTreeMap<u64, usize>) -> [f64; 3] {
    let lags = || {
        used_by_version
            .keys()
            .map(|&v| latest.saturating_sub(v) as f64)
    };
    let total: usize = used_by_version.values().sum();
    if total == 0 {
        return [f64::NAN; 3];
    }
    let sum: f64 = used_by_version
        .iter()
        .map(|(&v, &n)| latest.saturating_sub(v) as f64 * n as f64)
        .sum();
    [
        lags().fold(f64::INFINITY, f64::min),
        sum / total as f64,
        lags().fold(f64::NEG_INFINITY, f64::max),
    ]
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Progress on a terminal bar or in log lines.
struct Reporter {
    bar: Option<indicatif::ProgressBar>,
}

impl Reporter {
    fn new(mode: Progress, total: u64, done: u64) -> Self {
        let bar = (mode == Progress::Auto && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} episodes  {msg}  [{elapsed_precise} < {eta_precise}]",
                )
                .expect("a valid template"),
            );
            bar.set_position(done);
            bar
        });
        Self { bar }
    }

    fn update(&self, row: &MetricsRow, total: u64) {
        match &self.bar {
            Some(bar) => {
                bar.set_position(row.episodes.min(total));
                bar.set_message(format!(
                    "update {} return {:.2} fairness {:.3} energy {:.1} kJ",
                    row.update, row.mean_return, row.mean_final_fairness, row.mean_energy_kj
                ));
            }
            None => tracing::info!(
                update = row.update,
                episodes = format!("{}/{total}", row.episodes),
                mean_return = format!("{:.3}", row.mean_return),
                fairness = format!("{:.3}", row.mean_final_fairness),
                energy_kj = format!("{:.2}", row.mean_energy_kj),
                samples_per_s = format!("{:.0}", row.samples_per_s),
                update_s = format!("{:.2}", row.update_s),
                "update done"
            ),
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// The loop's view of the run.
struct Learner<'a> {
    opts: &'a TrainOptions,
    /// Held for the learner's life: no other learner writes this run directory.
    _run_lock: Arc<RunLock>,
    agent: Agent,
    port: PortThread,
    run: RunDir,
    counters: Counters,
    members: BTreeMap<u32, u32>,
    started: Instant,
    counts: InboxCounts,
    stale: u64,
    alone_since: Option<Instant>,
    /// When the loop last checked [`Learner::interrupted`].
    last_turn: Instant,
    /// The actors' shard states, for checkpoints (see [`crate::shards`]).
    shards: ShardBook,
    /// The resumed checkpoint's shards, until the first weights decide whether they restore.
    resumed_shards: Option<Option<RoundShards>>,
    /// The shard states the next publication carries (a resumed run's first weights).
    restore: Vec<u8>,
    /// Fragments taken into rounds by this learner process (for its last log line).
    accepted: u64,
}

/// A complete round: its rollout and episodes, the versions that had its parameters, and the
/// seconds it took.
struct Gathered {
    outcome: RoundOutcome,
    versions: std::ops::RangeInclusive<u64>,
    gather_s: f64,
}

/// Why training stops before E_p episodes.
enum Interrupt {
    /// The stop flag (SIGINT/SIGTERM).
    Stop,
    /// No actor for this many seconds.
    NoActors(f64),
}

/// One round in the making: its window of versions and, in synchronous mode, the collection
/// order in force and what each actor owes and has delivered of it.
struct Collection {
    round: Round,
    /// The round's first version; in synchronous mode every version since has its parameters.
    first: u64,
    started: Instant,
    /// Steps per env of the current publication (synchronous mode).
    order: u64,
    expected: BTreeMap<u32, usize>,
    delivered: BTreeMap<u32, usize>,
    last_progress: Instant,
}

impl Collection {
    fn new(first: u64, target: usize) -> Self {
        Self {
            round: Round::new(target),
            first,
            started: Instant::now(),
            order: 0,
            expected: BTreeMap::new(),
            delivered: BTreeMap::new(),
            last_progress: Instant::now(),
        }
    }

    /// Whether every alive actor has delivered its share of the current order.
    fn all_delivered(&self, members: &BTreeMap<u32, u32>) -> bool {
        !members.is_empty()
            && members.keys().all(|a| {
                self.delivered.get(a).copied().unwrap_or(0)
                    >= self.expected.get(a).copied().unwrap_or(usize::MAX)
            })
    }

    fn finish(self, last_version: u64, dims: trajectory::Dims) -> Gathered {
        Gathered {
            gather_s: self.started.elapsed().as_secs_f64(),
            versions: self.first..=last_version,
            outcome: self.round.finish(dims),
        }
    }
}

impl Learner<'_> {
    fn sync(&self) -> bool {
        self.opts.config.run.max_policy_lag == 0
    }

    fn envs_of(&self, num_envs: u32) -> usize {
        if num_envs == 0 {
            self.opts.config.run.envs_per_actor
        } else {
            num_envs as usize
        }
    }

    fn total_envs(&self) -> usize {
        self.members.values().map(|&e| self.envs_of(e)).sum()
    }

    fn publish(&mut self, version: u64, steps_per_env: u64) {
        let info = WeightsInfo {
            learner_epoch: self.opts.learner_epoch,
            policy_version: version,
            layout_hash: self.agent.weights_layout().hash(),
            config_hash: self.opts.config.hash(),
            steps_per_env,
        };
        self.port.send(Command::Publish(
            info,
            Arc::new(self.agent.export_weights()),
            std::mem::take(&mut self.restore),
        ));
    }

    /// Members by id with their shard sizes.
    fn member_envs(&self) -> BTreeMap<u32, usize> {
        self.members
            .iter()
            .map(|(&a, &e)| (a, self.envs_of(e)))
            .collect()
    }

    /// On a resume, before the first weights: restore the actors' shards with them if they
    /// are the checkpoint's actors, else say why the continuation is not exact.
    fn plan_resume(&mut self) {
        let Some(saved) = self.resumed_shards.take() else {
            return;
        };
        match plan_restore(saved.as_ref(), self.counters.version, &self.member_envs()) {
            Ok(shards) => {
                tracing::info!(
                    actors = shards.len(),
                    "resuming exactly: the first weights restore every actor's env shard as the checkpoint left it"
                );
                self.restore = protocol::restore::encode_restores(&shards);
            }
            Err(why) => tracing::warn!(
                "this continuation is not exact: {why}; the actors start fresh episodes, so the updates from here differ from an uninterrupted run's"
            ),
        }
    }

    fn wall_s(&self) -> f64 {
        self.counters.wall_s + self.started.elapsed().as_secs_f64()
    }

    fn save_checkpoint(&mut self) -> Result<PathBuf, LearnerError> {
        let dir = self.run.checkpoint_dir(self.agent.updates());
        let mut counters = self.counters;
        counters.wall_s = self.wall_s();
        let mut extra = counters.to_extra();
        let shards = self.shards.for_checkpoint(self.counters.version).map(|r| {
            let (bytes, entry) = r.to_file();
            extra.insert(SHARDS_KEY.into(), entry);
            bytes
        });
        let files: Vec<(&str, &[u8])> = shards
            .as_deref()
            .map(|b| vec![(crate::shards::SHARDS_FILE, b)])
            .unwrap_or_default();
        checkpoint::save_with_files(&self.agent, &dir, &self.opts.config.env, extra, &files)?;
        self.run
            .prune_checkpoints(self.opts.config.run.keep_checkpoints)?;
        tracing::info!(path = %dir.display(), updates = self.agent.updates(), "checkpoint written");
        Ok(dir)
    }

    /// Applies a transport event other than a fragment; returns membership changes that matter.
    fn on_event(&mut self, event: Event) -> Result<Option<Event>, LearnerError> {
        match event {
            Event::Membership { event, members } => {
                match event {
                    MembershipEvent::Joined { actor_id, rejoined } => {
                        tracing::info!(actor = actor_id, rejoined, "actor joined")
                    }
                    MembershipEvent::Left { actor_id } => {
                        tracing::info!(actor = actor_id, "actor left")
                    }
                    MembershipEvent::Lost {
                        actor_id,
                        silent_for,
                    } => tracing::warn!(
                        actor = actor_id,
                        silent_s = silent_for.as_secs_f64(),
                        "actor lost (silent); going on with the others"
                    ),
                    MembershipEvent::Refused {
                        actor_id,
                        process_id,
                        why,
                        ..
                    } => tracing::warn!(
                        actor = actor_id,
                        pid = process_id,
                        "refused an actor: {why}"
                    ),
                }
                self.members = members
                    .iter()
                    .map(|&Member { actor_id, num_envs }| (actor_id, num_envs))
                    .collect();
                Ok(Some(Event::Membership { event, members }))
            }
            Event::Counts(c) => {
                self.counts = c;
                Ok(None)
            }
            Event::Failed(e) => Err(LearnerError::Transport(e)),
            Event::Fragment(_) => Ok(Some(event)),
        }
    }

    /// Checks the stop flag and the no-actor timeout. Time alone counts only while the
    /// learner runs: a check more than the timeout after the last one (the process was
    /// stopped) starts the count again.
    fn interrupted(&mut self) -> Option<Interrupt> {
        if self.opts.stop.load(Ordering::Relaxed) {
            return Some(Interrupt::Stop);
        }
        let now = Instant::now();
        let gap = now.saturating_duration_since(self.last_turn).as_secs_f64();
        self.last_turn = now;
        if gap > self.opts.config.run.no_actor_timeout_s && self.alone_since.is_some() {
            self.alone_since = Some(now);
        }
        if self.members.is_empty() {
            let since = *self.alone_since.get_or_insert_with(Instant::now);
            let waited = since.elapsed().as_secs_f64();
            if waited >= self.opts.config.run.no_actor_timeout_s {
                return Some(Interrupt::NoActors(waited));
            }
        } else {
            self.alone_since = None;
        }
        None
    }

    /// Waits until `min_actors` actors have joined.
    fn wait_for_actors(&mut self) -> Result<Option<Interrupt>, LearnerError> {
        let want = self.opts.config.run.min_actors.max(1);
        let start = Instant::now();
        let mut told = false;
        while self.members.len() < want {
            if let Some(i) = self.interrupted() {
                return Ok(Some(i));
            }
            if !told && start.elapsed() >= Duration::from_secs(30) {
                told = true;
                tracing::warn!(
                    "{} of {want} actors joined after 30 s. Start actors with: actor --id <N> --service {} --config {}",
                    self.members.len(),
                    self.opts.service,
                    self.run.path.join("config.toml").display()
                );
            }
            if let Some(e) = self.port.next_event(Duration::from_millis(100)) {
                self.on_event(e)?;
            }
        }
        Ok(None)
    }

    /// Gathers one update's buffer: publishes the current weights, takes fragments until M̄
    /// rows are in, republishes (synchronous mode) when the actors have delivered their order
    /// or the round stalls; `Ok(Err(_))` when training must stop first.
    fn gather(&mut self) -> Result<Result<Gathered, Interrupt>, LearnerError> {
        let c = &self.opts.config;
        let stall = Duration::from_secs_f64(c.run.stall_timeout_s);
        let mut col = Collection::new(self.counters.version, c.mahppo.buffer_size);
        self.publish_order(&mut col);
        loop {
            if let Some(i) = self.interrupted() {
                return Ok(Err(i));
            }
            let before = Instant::now();
            let event = self.port.next_event(Duration::from_millis(100));
            // A wait far longer than asked: the learner was stopped; the round did not stall.
            if before.elapsed() >= stall {
                col.last_progress = Instant::now();
            }
            let Some(event) = event else {
                if col.last_progress.elapsed() >= stall && !self.members.is_empty() {
                    tracing::warn!(
                        stalled_s = stall.as_secs_f64(),
                        have = col.round.rows(),
                        target = c.mahppo.buffer_size,
                        "no fragment for a while; publishing again"
                    );
                    if self.sync() {
                        self.counters.version += 1;
                    }
                    self.publish_order(&mut col);
                }
                continue;
            };
            match self.on_event(event)? {
                Some(Event::Fragment(f)) => {
                    let complete = self.take_fragment(&mut col, *f);
                    if complete {
                        let dims = *self.agent.dims();
                        return Ok(Ok(col.finish(self.counters.version, dims)));
                    }
                }
                Some(Event::Membership {
                    event: MembershipEvent::Joined { actor_id, .. },
                    ..
                }) if self.sync() => {
                    // A joiner gets the latest weights and their order.
                    let e = self.envs_of(*self.members.get(&actor_id).unwrap_or(&0));
                    col.expected.insert(actor_id, col.order as usize * e);
                    col.delivered.remove(&actor_id);
                }
                _ => {}
            }
            if self.sync() && col.all_delivered(&self.members) {
                self.counters.version += 1;
                self.publish_order(&mut col);
            }
        }
    }

    /// Publishes the current version: in synchronous mode with the order of ⌈missing / ΣE⌉
    /// steps per env, each alive actor owing its share; asynchronous actors keep stepping.
    fn publish_order(&mut self, col: &mut Collection) {
        let version = self.counters.version;
        if self.sync() {
            let envs = self.total_envs().max(1);
            col.order = col.round.missing().div_ceil(envs).max(1) as u64;
            col.expected = self
                .members
                .iter()
                .map(|(&a, &e)| (a, col.order as usize * self.envs_of(e)))
                .collect();
            col.delivered.clear();
            if version > col.first {
                tracing::info!(
                    version,
                    missing = col.round.missing(),
                    steps_per_env = col.order,
                    "asking the alive actors for the missing transitions"
                );
            }
            self.publish(version, col.order);
        } else {
            self.publish(version, 0);
        }
        col.last_progress = Instant::now();
    }

    /// Takes a fragment into the round if its policy version is in the round's window — the
    /// one lag check: synchronous, any version since the round began (all have its
    /// parameters); asynchronous, at most `max_policy_lag` behind. Returns whether the round
    /// is complete.
    fn take_fragment(&mut self, col: &mut Collection, mut f: protocol::Fragment) -> bool {
        let (version, v) = (self.counters.version, f.info.policy_version);
        let oldest = if self.sync() {
            col.first
        } else {
            version.saturating_sub(self.opts.config.run.max_policy_lag)
        };
        if v < oldest || v > version {
            self.stale += 1;
            return false;
        }
        col.last_progress = Instant::now();
        let (actor, rows) = (f.info.actor_id, f.batch.transitions.len());
        let (num_envs, shard) = (f.batch.num_envs as u32, std::mem::take(&mut f.shard_state));
        let accepted = col.round.accept(f);
        self.accepted += u64::from(accepted);
        if accepted && v == version {
            *col.delivered.entry(actor).or_default() += rows;
            if !shard.is_empty() {
                self.shards.take(actor, v, num_envs, shard);
            }
        }
        col.round.is_complete()
    }

    fn shut_down(&mut self, reason: &str) {
        self.port.send(Command::Broadcast(Control::Shutdown {
            learner_epoch: self.opts.learner_epoch,
            reason: reason.to_string(),
        }));
    }
}

/// Trains until E_p episodes are done (or `opts.stop`, or no actors); `open` creates the
/// transport's learner port (in the transport thread); `observer` sees every update.
pub fn train<P, F>(
    opts: TrainOptions,
    open: F,
    observer: &mut dyn FnMut(&UpdateRecord),
) -> Result<TrainSummary, LearnerError>
where
    P: LearnerPort,
    F: FnOnce() -> Result<P, TransportError> + Send + 'static,
{
    let mut l = Learner::start(&opts, open)?;
    let total = opts.config.mahppo.episodes as u64;
    let reporter = Reporter::new(opts.progress, total, l.counters.episodes);
    let mut last: Option<MetricsRow> = None;
    let mut interrupt = None;
    let looped = (|| -> Result<(), LearnerError> {
        interrupt = l.wait_for_actors()?;
        l.plan_resume();
        while interrupt.is_none() && l.counters.episodes < total {
            let gathered = match l.gather()? {
                Ok(g) => g,
                Err(i) => {
                    interrupt = Some(i);
                    break;
                }
            };
            let Some(record) = l.learn(gathered)? else {
                tracing::warn!(
                    update = l.agent.updates() + 1,
                    "interrupted during an update: it is abandoned; the checkpoint is of the update before"
                );
                interrupt = Some(Interrupt::Stop);
                break;
            };
            observer(&record);
            reporter.update(&record.row, total);
            last = Some(record.row);
            if l.agent.updates() % opts.config.run.checkpoint_every == 0 {
                l.save_checkpoint()?;
            }
            if opts.fault == Some(Fault::FailAfter(l.agent.updates())) {
                return Err(LearnerError::Injected {
                    update: l.agent.updates(),
                });
            }
            if opts.stop.load(Ordering::Relaxed) {
                interrupt = Some(Interrupt::Stop);
            }
        }
        Ok(())
    })();
    reporter.finish();
    if let Err(e) = looped {
        l.checkpoint_after_error(&e);
        return Err(e);
    }
    l.stop(interrupt, last)
}

/// The checks of [`checked_start`] alone: the binary runs them before it creates or spawns
/// anything, so a refused start leaves the run directory as it was.
pub fn preflight(opts: &TrainOptions) -> Result<(), LearnerError> {
    checked_start(opts).map(|_| ())
}

/// Every check that can refuse a start, with nothing written: the configuration, the networks,
/// the checkpoint to resume (read in full, CRC checked, compatible with the configuration) or,
/// for a fresh start, that `out_dir` holds no run yet. Returns the agent and counters to start
/// from.
/// `Some(shards)` when resuming: the checkpoint's actor shards, if it has them.
type ResumedShards = Option<Option<RoundShards>>;

fn checked_start(opts: &TrainOptions) -> Result<(Agent, Counters, ResumedShards), LearnerError> {
    let cfg = &opts.config;
    cfg.validate("the run configuration")?;
    let mut agent = Agent::new(&cfg.env, cfg.mahppo.clone())?;
    let mut counters = Counters::default();
    let mut resumed_shards = None;
    if let Some(path) = &opts.resume {
        let dir = resolve_checkpoint(path)?;
        let manifest = checkpoint::read_manifest(&dir)?;
        let resized = check_compatible(&manifest, cfg, &dir)?;
        checkpoint::load(&mut agent, &dir)?;
        counters = Counters::from_extra(&manifest.extra, &dir)?;
        if resized {
            // The actors' env shards are of the other size: nothing to restore.
            tracing::warn!(
                from = format!("M {} K {}", manifest.env.num_uavs, manifest.env.num_users),
                to = format!("M {} K {}", cfg.env.num_uavs, cfg.env.num_users),
                "resuming a size-free policy at another swarm size: a fine-tune from fresh episodes, not an exact continuation"
            );
        } else {
            resumed_shards = Some(RoundShards::read(&dir, &manifest.extra)?);
        }
        tracing::info!(
            checkpoint = %dir.display(),
            updates = agent.updates(),
            episodes = counters.episodes,
            "resuming"
        );
    } else if opts.out_dir.join("metrics.csv").exists() {
        return Err(LearnerError::RunExists {
            dir: opts.out_dir.clone(),
        });
    }
    Ok((agent, counters, resumed_shards))
}

impl<'a> Learner<'a> {
    /// Validates the configuration, resumes the checkpoint if asked, opens the run directory
    /// and the transport thread.
    fn start<P, F>(opts: &'a TrainOptions, open: F) -> Result<Self, LearnerError>
    where
        P: LearnerPort,
        F: FnOnce() -> Result<P, TransportError> + Send + 'static,
    {
        let cfg = &opts.config;
        let (mut agent, counters, resumed_shards) = checked_start(opts)?;
        let run_lock = match &opts.run_lock {
            Some(lock) if lock.dir() == opts.out_dir => Arc::clone(lock),
            _ => Arc::new(RunLock::acquire(&opts.out_dir)?),
        };
        mahppo::runtime::configure(cfg.run.learner_threads as i32);
        let run = RunDir::open(
            &opts.out_dir,
            &cfg.to_toml_string(),
            agent.updates() + 1,
            counters.episodes,
            opts.tensorboard,
        )?;
        let port = PortThread::spawn(
            open,
            cfg.hash(),
            opts.learner_epoch,
            Duration::from_secs_f64(cfg.run.actor_timeout_s),
        )?;
        // After the transport is up: the actors' joins and heartbeats are then delivered while
        // imitation runs, so they do not give up on the learner (no_learner_timeout_s).
        if opts.resume.is_none() {
            imitate_reference(&mut agent, cfg, &run.path)?;
        }
        tracing::info!(
            out = %run.path.display(),
            service = %opts.service,
            algo = ?cfg.mahppo.algo,
            buffer = cfg.mahppo.buffer_size,
            episodes = cfg.mahppo.episodes,
            sync = cfg.run.max_policy_lag == 0,
            "learner started; waiting for actors"
        );
        // Whole, so a log alone says what ran (the same text is RUN_DIR/config.toml).
        tracing::info!(
            "resolved configuration (config hash {:016x}):\n{}",
            cfg.hash(),
            cfg.to_toml_string().trim_end()
        );
        Ok(Self {
            opts,
            _run_lock: run_lock,
            agent,
            port,
            run,
            counters,
            members: BTreeMap::new(),
            started: Instant::now(),
            counts: InboxCounts::default(),
            stale: 0,
            alone_since: None,
            last_turn: Instant::now(),
            shards: ShardBook::default(),
            resumed_shards,
            restore: Vec::new(),
            accepted: 0,
        })
    }

    /// Runs the update on a gathered round and writes its metrics and episodes; `None` when
    /// the stop flag was set during the update, which is then undone (the agent is as after
    /// the update before, and the round's end is not taken as the shards to checkpoint).
    fn learn(&mut self, g: Gathered) -> Result<Option<UpdateRecord>, LearnerError> {
        let outcome = g.outcome;
        let learning_rate = self
            .agent
            .schedule_learning_rate(self.counters.episodes as usize);
        let policy_lag = policy_lag(self.counters.version, &outcome.used_by_version);
        let t0 = Instant::now();
        let Some(stats) = self.update(&outcome.rollout) else {
            return Ok(None);
        };
        let update_s = t0.elapsed().as_secs_f64();
        if self.sync() {
            // The round's end: the actors' shards a checkpoint of this update holds.
            let members = self.member_envs();
            self.shards.close_round(self.counters.version, &members);
        }
        let eval = self.evaluate_if_due()?;
        let first_episode = self.counters.episodes;
        let wall_s = self.wall_s();
        self.counters.env_steps += outcome.slots as u64;
        self.counters.episodes += outcome.episodes.len() as u64;
        self.counters.version += 1;
        let eps = &outcome.episodes;
        let row = MetricsRow {
            update: self.agent.updates(),
            policy_version: *g.versions.start(),
            env_steps: self.counters.env_steps,
            episodes: self.counters.episodes,
            mean_return: mean(eps.iter().map(|e| e.record.metrics.episode_return)),
            mean_final_fairness: mean(eps.iter().map(|e| e.record.metrics.final_fairness)),
            mean_energy_kj: mean(eps.iter().map(|e| e.record.metrics.energy_kj)),
            mean_fairness: mean(eps.iter().map(|e| e.record.metrics.mean_fairness)),
            mean_altitude_m: mean(eps.iter().map(|e| e.record.metrics.mean_altitude_m)),
            mean_speed_mps: mean(eps.iter().map(|e| e.record.metrics.mean_speed_mps)),
            idle_fraction: mean(eps.iter().map(|e| e.record.metrics.idle_fraction)),
            unserved_users: mean(eps.iter().map(|e| e.record.metrics.unserved_users as f64)),
            stats,
            learning_rate,
            policy_lag,
            samples_per_s: outcome.slots as f64 / g.gather_s.max(1e-9),
            gather_s: g.gather_s,
            update_s,
            wall_s,
            actors: self.members.len(),
            // The same instant as wall_s: two reads of the clock differed by a few µs, and
            // train_s + eval_s ≠ wall_s (the in-process test caught 1.05 µs in CI).
            train_s: wall_s - self.counters.eval_s,
            eval,
        };
        self.run.write_episodes(first_episode, row.update, eps)?;
        self.run.write_metrics(&row)?;
        let t = &outcome.rollout.transitions;
        let non_finite = !(t
            .observations
            .iter()
            .chain(&t.continuous)
            .chain(&t.log_probs)
            .chain(&t.rewards))
        .all(|x| x.is_finite())
            || ![stats.pg_loss, stats.v_loss, stats.entropy, stats.approx_kl]
                .iter()
                .all(|x| x.is_finite());
        if non_finite {
            tracing::error!(update = row.update, "NaN or infinity in the update");
        }
        Ok(Some(UpdateRecord {
            row,
            versions: g.versions,
            used_by_version: outcome.used_by_version,
            rows: t.len(),
            episodes: outcome.episodes,
            non_finite,
        }))
    }

    /// The PPO update, abandoned (and undone) when the stop flag is set before one of its
    /// minibatch steps, so an interrupt waits for one step, not the whole update.
    fn update(&mut self, rollout: &trajectory::Rollout) -> Option<mahppo::ppo::UpdateStats> {
        let stop = Arc::clone(&self.opts.stop);
        let inject = self.opts.fault == Some(Fault::InterruptDuring(self.agent.updates() + 1));
        let asked = std::cell::Cell::new(0u32);
        self.agent.update_unless(rollout, &|| {
            asked.set(asked.get() + 1);
            if inject && asked.get() == 2 {
                stop.store(true, Ordering::Relaxed);
            }
            stop.load(Ordering::Relaxed)
        })
    }

    /// The evaluation during training, when this update is one of every
    /// `run.eval_every_updates`: the updated policy's mode on `run.eval_episodes` fixed
    /// episodes (`mahppo::evaluation`). It reads the agent only and draws from no training
    /// stream, so the training columns are the same with it and without it.
    fn evaluate_if_due(&mut self) -> Result<Option<EvalRow>, LearnerError> {
        let every = self.opts.config.run.eval_every_updates;
        if every == 0 || !self.agent.updates().is_multiple_of(every) {
            return Ok(None);
        }
        let t0 = Instant::now();
        // Scored under eq. 32 (β = 1) with R̄_k reset every episode (SPEC §4) whatever
        // fairness_exponent and fairness_reset train, as `eval` scores, so the curve is
        // comparable with the heuristics' and with other runs'.
        let mut scenario = self.opts.config.env.clone();
        scenario.fairness_exponent = 1.0;
        scenario.fairness_reset = swarm_env::FairnessReset::Episode;
        let episodes = mahppo::evaluation::evaluate(
            &self.agent,
            &scenario,
            self.opts.config.run.eval_episodes,
            self.opts.config.mahppo.seed,
            swarm_env::TRAINING_EVALUATION_STREAM,
        )
        .map_err(LearnerError::Evaluation)?;
        let seconds = t0.elapsed().as_secs_f64();
        self.counters.eval_s += seconds;
        let row = EvalRow::of(&episodes, seconds);
        tracing::info!(
            update = self.agent.updates(),
            eval_return = format!("{:.3} ± {:.3}", row.mean_return, row.return_ci95),
            eval_final_fairness = format!("{:.3}", row.final_fairness),
            eval_energy_kj = format!("{:.2}", row.energy_kj),
            seconds = format!("{seconds:.2}"),
            "evaluated"
        );
        Ok(Some(row))
    }

    /// On an error exit: a checkpoint of the last completed update if the newest one is older
    /// (so an error never loses finished work), and the actors told to stop. A failure here
    /// is logged; the original error is what the run ends with.
    fn checkpoint_after_error(&mut self, error: &LearnerError) {
        let updates = self.agent.updates();
        if updates > 0 && !self.run.checkpoint_dir(updates).is_dir() {
            match self.save_checkpoint() {
                Ok(dir) => tracing::error!(
                    checkpoint = %dir.display(),
                    "{}; the last completed update is checkpointed (resume with --resume)",
                    run_config::error_chain(error)
                ),
                Err(e) => tracing::error!(
                    "{}; writing a checkpoint of update {updates} failed too: {}",
                    run_config::error_chain(error),
                    run_config::error_chain(&e)
                ),
            }
        }
        self.shut_down("the learner stopped on an error");
    }

    /// Writes the final checkpoint, shuts the actors down and says how the run ended.
    fn stop(
        mut self,
        interrupt: Option<Interrupt>,
        last: Option<MetricsRow>,
    ) -> Result<TrainSummary, LearnerError> {
        let checkpoint = self.save_checkpoint()?;
        let c = &self.counts;
        tracing::info!(
            accepted = self.accepted,
            stale = self.stale,
            rejected = c.rejected.total(),
            other_epoch = c.other_epoch,
            not_member = c.not_member,
            actor_processes = c.reconciled.processes,
            sent_by_actors = c.reconciled.sent,
            received_of_them = c.reconciled.received,
            surplus = c.reconciled.surplus,
            missing = c.reconciled.missing,
            "fragments of this learner process"
        );
        let reason = match interrupt {
            None => "training finished",
            Some(Interrupt::Stop) => "the learner was interrupted",
            Some(Interrupt::NoActors(_)) => "no actors",
        };
        self.shut_down(reason);
        let summary = TrainSummary {
            exit: match interrupt {
                Some(Interrupt::Stop) => Exit::Interrupted,
                _ => Exit::Finished,
            },
            updates: self.agent.updates(),
            episodes: self.counters.episodes,
            env_steps: self.counters.env_steps,
            last,
            checkpoint,
            dropped: self.counts,
            stale_fragments: self.stale,
        };
        let config = self.run.path.join("config.toml");
        self.port.close();
        match interrupt {
            None => {
                tracing::info!(
                    updates = summary.updates,
                    episodes = summary.episodes,
                    "training finished"
                );
                Ok(summary)
            }
            Some(Interrupt::Stop) => {
                tracing::info!(checkpoint = %summary.checkpoint.display(), "interrupted; resume with --resume");
                Ok(summary)
            }
            Some(Interrupt::NoActors(waited_s)) => Err(LearnerError::NoActors {
                waited_s,
                checkpoint: summary.checkpoint,
                service: self.opts.service.clone(),
                config,
            }),
        }
    }
}
