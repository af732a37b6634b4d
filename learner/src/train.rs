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

use crate::gather::{GatheredEpisode, Round};
use crate::output::{resolve_checkpoint, MetricsRow, RunDir};
use crate::port::{Command, Event, Member, PortThread};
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
}

impl Counters {
    fn to_extra(self) -> Map<String, Value> {
        let mut m = Map::new();
        m.insert("episodes".into(), json!(self.episodes));
        m.insert("env_steps".into(), json!(self.env_steps));
        m.insert("policy_version".into(), json!(self.version));
        m.insert("wall_s".into(), json!(self.wall_s));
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

/// A checkpoint can be resumed with `config` if the scenario and the algorithm are the same
/// (`episodes` may change: it is the new total).
fn check_compatible(
    manifest: &checkpoint::Manifest,
    config: &RunConfig,
    dir: &Path,
) -> Result<(), LearnerError> {
    let mut theirs = manifest.mahppo.clone();
    theirs.episodes = config.mahppo.episodes;
    let mut diffs = Vec::new();
    let a = toml::Value::try_from(&manifest.env).expect("serialises");
    let b = toml::Value::try_from(&config.env).expect("serialises");
    differing_fields("env", &a, &b, &mut diffs);
    let a = toml::Value::try_from(&theirs).expect("serialises");
    let b = toml::Value::try_from(&config.mahppo).expect("serialises");
    differing_fields("mahppo", &a, &b, &mut diffs);
    if diffs.is_empty() {
        Ok(())
    } else {
        Err(LearnerError::Resume {
            path: dir.to_path_buf(),
            message: format!(
                "the checkpoint was trained with another configuration; these differ: {}",
                diffs.join(", ")
            ),
        })
    }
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
    agent: Agent,
    port: PortThread,
    run: RunDir,
    counters: Counters,
    members: BTreeMap<u32, u32>,
    started: Instant,
    counts: InboxCounts,
    stale: u64,
    alone_since: Option<Instant>,
}

/// A complete round, the versions that had its parameters, and the seconds it took.
type Gathered = (Round, std::ops::RangeInclusive<u64>, f64);

/// Why gathering stopped early.
enum Interrupt {
    Stop,
    NoActors(f64),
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

    fn publish(&mut self, version: u64, steps_per_env: u64, lag: u64) {
        let info = WeightsInfo {
            learner_epoch: self.opts.learner_epoch,
            policy_version: version,
            layout_hash: self.agent.weights_layout().hash(),
            config_hash: self.opts.config.hash(),
            steps_per_env,
        };
        self.port.send(Command::SetPolicy { version, lag });
        self.port.send(Command::Publish(
            info,
            Arc::new(self.agent.export_weights()),
        ));
    }

    fn wall_s(&self) -> f64 {
        self.counters.wall_s + self.started.elapsed().as_secs_f64()
    }

    fn save_checkpoint(&mut self) -> Result<PathBuf, LearnerError> {
        let dir = self.run.checkpoint_dir(self.agent.updates());
        let mut counters = self.counters;
        counters.wall_s = self.wall_s();
        checkpoint::save(
            &self.agent,
            &dir,
            &self.opts.config.env,
            counters.to_extra(),
        )?;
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

    /// Checks the stop flag and the no-actor timeout.
    fn interrupted(&mut self) -> Option<Interrupt> {
        if self.opts.stop.load(Ordering::Relaxed) {
            return Some(Interrupt::Stop);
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

    /// Gathers one update's buffer. Returns the round, the window of versions with the current
    /// parameters, and the gather time — or why it stopped.
    fn gather(&mut self) -> Result<Result<Gathered, Interrupt>, LearnerError> {
        let c = &self.opts.config;
        let target = c.mahppo.buffer_size;
        let sync = self.sync();
        let start = Instant::now();
        let first = self.counters.version;
        let mut round = Round::new(target);
        let stall = Duration::from_secs_f64(c.run.stall_timeout_s);
        // The current publication: its version, its order, what each actor owes and sent.
        let mut order = 0u64;
        let mut expected: BTreeMap<u32, usize> = BTreeMap::new();
        let mut delivered: BTreeMap<u32, usize> = BTreeMap::new();
        let mut last_progress = Instant::now();
        let mut republish = true;
        loop {
            if republish {
                republish = false;
                let version = self.counters.version;
                if sync {
                    let envs = self.total_envs().max(1);
                    order = round.missing().div_ceil(envs).max(1) as u64;
                    expected = self
                        .members
                        .iter()
                        .map(|(&a, &e)| (a, order as usize * self.envs_of(e)))
                        .collect();
                    delivered.clear();
                    if version > first {
                        tracing::info!(
                            version,
                            missing = round.missing(),
                            steps_per_env = order,
                            "asking the alive actors for the missing transitions"
                        );
                    }
                    self.publish(version, order, version - first);
                } else {
                    self.publish(version, 0, c.run.max_policy_lag);
                }
                last_progress = Instant::now();
            }
            if let Some(i) = self.interrupted() {
                return Ok(Err(i));
            }
            let Some(event) = self.port.next_event(Duration::from_millis(100)) else {
                if last_progress.elapsed() >= stall && !self.members.is_empty() {
                    tracing::warn!(
                        stalled_s = stall.as_secs_f64(),
                        have = round.rows(),
                        target,
                        "no fragment for a while; publishing again"
                    );
                    if sync {
                        self.counters.version += 1;
                    }
                    republish = true;
                }
                continue;
            };
            let version = self.counters.version;
            match self.on_event(event)? {
                Some(Event::Fragment(f)) => {
                    let v = f.info.policy_version;
                    let window_start = if sync {
                        first
                    } else {
                        version.saturating_sub(c.run.max_policy_lag)
                    };
                    if v < window_start || v > version {
                        self.stale += 1;
                        continue;
                    }
                    last_progress = Instant::now();
                    let (actor, rows) = (f.info.actor_id, f.batch.transitions.len());
                    if round.accept(*f) && v == version {
                        *delivered.entry(actor).or_default() += rows;
                    }
                    if round.is_complete() {
                        let gather_s = start.elapsed().as_secs_f64();
                        return Ok(Ok((round, first..=self.counters.version, gather_s)));
                    }
                }
                Some(Event::Membership {
                    event: MembershipEvent::Joined { actor_id, .. },
                    ..
                }) if sync => {
                    // A joiner gets the latest weights and their order.
                    let e = self.envs_of(*self.members.get(&actor_id).unwrap_or(&0));
                    expected.insert(actor_id, order as usize * e);
                    delivered.remove(&actor_id);
                }
                _ => {}
            }
            if sync && !round.is_complete() && !self.members.is_empty() {
                let all_done = self.members.keys().all(|a| {
                    delivered.get(a).copied().unwrap_or(0)
                        >= expected.get(a).copied().unwrap_or(usize::MAX)
                });
                if all_done {
                    self.counters.version += 1;
                    republish = true;
                }
            }
        }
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
    let cfg = &opts.config;
    cfg.validate("the run configuration")
        .map_err(|e| LearnerError::Config(e.to_string()))?;
    let mut agent = Agent::new(&cfg.env, cfg.mahppo.clone())
        .map_err(|e| LearnerError::Config(e.to_string()))?;
    let mut counters = Counters::default();
    if let Some(path) = &opts.resume {
        let dir = resolve_checkpoint(path)?;
        let manifest = checkpoint::read_manifest(&dir)?;
        check_compatible(&manifest, cfg, &dir)?;
        checkpoint::load(&mut agent, &dir)?;
        counters = Counters::from_extra(&manifest.extra, &dir)?;
        tracing::info!(
            checkpoint = %dir.display(),
            updates = agent.updates(),
            episodes = counters.episodes,
            "resuming"
        );
    } else if opts.out_dir.join("metrics.csv").exists() {
        return Err(LearnerError::Config(format!(
            "{} already holds a run; resume it with --resume {0} or choose another --out",
            opts.out_dir.display()
        )));
    }
    mahppo::runtime::configure(cfg.run.learner_threads as i32);
    let run = RunDir::open(
        &opts.out_dir,
        &cfg.to_toml_string(),
        agent.updates() + 1,
        counters.episodes,
    )?;
    let port = PortThread::spawn(
        open,
        cfg.hash(),
        opts.learner_epoch,
        Duration::from_secs_f64(cfg.run.actor_timeout_s),
    )?;
    let total = cfg.mahppo.episodes as u64;
    let reporter = Reporter::new(opts.progress, total, counters.episodes);
    let mut l = Learner {
        opts: &opts,
        agent,
        port,
        run,
        counters,
        members: BTreeMap::new(),
        started: Instant::now(),
        counts: InboxCounts::default(),
        stale: 0,
        alone_since: None,
    };
    tracing::info!(
        out = %l.run.path.display(),
        algo = ?cfg.mahppo.algo,
        buffer = cfg.mahppo.buffer_size,
        episodes = total,
        sync = l.sync(),
        "learner started; waiting for actors"
    );
    let mut last: Option<MetricsRow> = None;
    let mut interrupt = l.wait_for_actors()?;
    while interrupt.is_none() && l.counters.episodes < total {
        let (round, versions, gather_s) = match l.gather()? {
            Ok(g) => g,
            Err(i) => {
                interrupt = Some(i);
                break;
            }
        };
        let outcome = round.finish(*l.agent.dims());
        let t0 = Instant::now();
        let stats = l.agent.update(&outcome.rollout);
        let update_s = t0.elapsed().as_secs_f64();
        let first_episode = l.counters.episodes;
        l.counters.env_steps += outcome.slots as u64;
        l.counters.episodes += outcome.episodes.len() as u64;
        l.counters.version += 1;
        let eps = &outcome.episodes;
        let row = MetricsRow {
            update: l.agent.updates(),
            policy_version: *versions.start(),
            env_steps: l.counters.env_steps,
            episodes: l.counters.episodes,
            mean_return: mean(eps.iter().map(|e| e.record.metrics.episode_return)),
            mean_final_fairness: mean(eps.iter().map(|e| e.record.metrics.final_fairness)),
            mean_energy_kj: mean(eps.iter().map(|e| e.record.metrics.energy_kj)),
            stats,
            samples_per_s: outcome.slots as f64 / gather_s.max(1e-9),
            gather_s,
            update_s,
            wall_s: l.wall_s(),
            actors: l.members.len(),
        };
        l.run.write_episodes(first_episode, row.update, eps)?;
        l.run.write_metrics(&row)?;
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
        observer(&UpdateRecord {
            row,
            versions,
            used_by_version: outcome.used_by_version.clone(),
            rows: t.len(),
            episodes: outcome.episodes.clone(),
            non_finite,
        });
        reporter.update(&row, total);
        last = Some(row);
        if l.agent.updates() % cfg.run.checkpoint_every == 0 {
            l.save_checkpoint()?;
        }
        if l.opts.stop.load(Ordering::Relaxed) {
            interrupt = Some(Interrupt::Stop);
        }
    }
    reporter.finish();
    let checkpoint = l.save_checkpoint()?;
    let summary = |l: &Learner<'_>, exit| TrainSummary {
        exit,
        updates: l.agent.updates(),
        episodes: l.counters.episodes,
        env_steps: l.counters.env_steps,
        last,
        checkpoint: checkpoint.clone(),
        dropped: l.counts,
        stale_fragments: l.stale,
    };
    match interrupt {
        None => {
            l.shut_down("training finished");
            let s = summary(&l, Exit::Finished);
            l.port.close();
            tracing::info!(
                updates = s.updates,
                episodes = s.episodes,
                "training finished"
            );
            Ok(s)
        }
        Some(Interrupt::Stop) => {
            l.shut_down("the learner was interrupted");
            let s = summary(&l, Exit::Interrupted);
            l.port.close();
            tracing::info!(checkpoint = %s.checkpoint.display(), "interrupted; resume with --resume");
            Ok(s)
        }
        Some(Interrupt::NoActors(waited_s)) => {
            l.shut_down("no actors");
            let config = l.run.path.join("config.toml");
            l.port.close();
            Err(LearnerError::NoActors {
                waited_s,
                checkpoint,
                service: opts.service.clone(),
                config,
            })
        }
    }
}
