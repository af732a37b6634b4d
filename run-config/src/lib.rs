//! The configuration of a run, shared by the learner and every actor: the scenario (`[env]`,
//! SPEC §1–6), the algorithm (`[mahppo]`, SPEC §7) and how the distributed run is organised
//! (`[run]`). One TOML file; every field optional (defaults are the paper's Table 1). A file
//! may build on another (`extends = "attention.toml"`, [`extends`]) and state only what it
//! changes.
//!
//! The learner writes the resolved file into its run directory; actors read that file, and
//! the [`RunConfig::hash`] in every message makes sure they all run the same thing.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// `run.receive_spin_us`'s default: the transports' `DEFAULT_RECEIVE_SPIN` (200 µs; the actor
/// crate's test checks that the two agree).
pub const DEFAULT_RECEIVE_SPIN_US: u64 = 200;

pub mod extends;
pub mod overrides;
pub use overrides::Override;

/// An error and its causes on one line, as every binary prints a refusal: `a: b: c`, except
/// that a cause whose text its parent already ends with (most error types here show their
/// source in their own message) is not repeated.
pub fn error_chain(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        let part = e.to_string();
        if !text.ends_with(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        cause = e.source();
    }
    text
}

/// How the distributed run is organised (beyond the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunSection {
    /// Environments each actor steps (its `VecEnv` shard, E); default 4.
    pub envs_per_actor: usize,
    /// Steps of every env in one fragment (at most). Absent (the default): the most steps up
    /// to [`DEFAULT_FRAGMENT_STEPS`] whose fragment fits the transport's buffer
    /// ([`RunConfig::fragment_steps`]), 64 at the paper's scenario. A value whose fragment
    /// does not fit is refused, naming the largest that does.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fragment_steps: Option<usize>,
    /// Policy versions a fragment may lag behind (0 = synchronous, as the paper); default 0.
    pub max_policy_lag: u64,
    /// Actors the learner waits for before it publishes the first weights; default 1
    /// (`--spawn-actors N` raises it to N).
    pub min_actors: usize,
    /// Write a checkpoint every this many updates (and always at the end); default 10.
    pub checkpoint_every: u64,
    /// Checkpoints kept (the newest); default 3.
    pub keep_checkpoints: usize,
    /// Actor heartbeat period (ms); default 500.
    pub heartbeat_ms: u64,
    /// An actor silent for this long is declared lost (s); default 10.
    pub actor_timeout_s: f64,
    /// With no actor alive for this long the learner checkpoints and exits non-zero (s);
    /// default 60.
    pub no_actor_timeout_s: f64,
    /// An actor that has had no learner for this long (nothing it sends is taken, nothing
    /// arrives) exits non-zero, so no actor outlives its run (s); default 60.
    pub no_learner_timeout_s: f64,
    /// If the actors of a synchronous round deliver nothing for this long, the learner asks
    /// again for what is missing (s); default 15.
    pub stall_timeout_s: f64,
    /// libtorch threads of the learner's update; default 2, as in `deploy/default.toml`: in
    /// synchronous mode the actors are idle during the update, so two cores go to it (actors
    /// always use 1). A run without a config file (`learner --resume` of one) trains as fast
    /// as `local.sh`.
    pub learner_threads: usize,
    /// How long an iceoryx2 receiver polls before it blocks (µs): messages that follow
    /// closely skip a blocked thread's wake-up, at up to this much CPU per wait; 0 blocks at
    /// once. Default 200.
    pub receive_spin_us: u64,
    /// Evaluate the policy every this many updates (0 = never, the default): the mode of the
    /// policy on `eval_episodes` fixed episodes seeded apart from training and from the
    /// `eval` binary's ([`swarm_env::TRAINING_EVALUATION_STREAM`]), written to
    /// `metrics.csv` (`eval_*` columns) and TensorBoard. Between updates, so the training
    /// columns are the same with it and without it; its time is left out of `train_s`.
    pub eval_every_updates: u64,
    /// Episodes of each evaluation during training; default 64.
    pub eval_episodes: usize,
}

/// The largest fragment buffer a run may ask the transports for (1 GiB): one step of every
/// env of an actor must fit, so an absurd `envs_per_actor` is refused before any buffer is
/// sized.
pub const MAX_FRAGMENT_BUFFER_BYTES: usize = 1 << 30;

/// The most steps of a fragment when `fragment_steps` is not set: 64, what the paper's
/// scenario used before fragments sized themselves (a round of 4 envs is then 4 fragments).
pub const DEFAULT_FRAGMENT_STEPS: usize = 64;

/// The largest [`RunSection::receive_spin_us`]: 100 ms, beyond which a spin only burns CPU
/// the actors need.
pub const MAX_RECEIVE_SPIN_US: u64 = 100_000;
/// Most episodes of one evaluation during training (all are stepped together).
pub const MAX_EVAL_EPISODES: usize = 10_000;
/// Most libtorch threads for the update (libtorch takes an `int`; more threads than this are
/// surely a typo on any machine).
pub const MAX_LEARNER_THREADS: usize = 1024;

impl Default for RunSection {
    fn default() -> Self {
        Self {
            envs_per_actor: 4,
            fragment_steps: None,
            max_policy_lag: 0,
            min_actors: 1,
            checkpoint_every: 10,
            keep_checkpoints: 3,
            heartbeat_ms: 500,
            actor_timeout_s: 10.0,
            no_actor_timeout_s: 60.0,
            no_learner_timeout_s: 60.0,
            stall_timeout_s: 15.0,
            learner_threads: 2,
            receive_spin_us: DEFAULT_RECEIVE_SPIN_US,
            eval_every_updates: 0,
            eval_episodes: 64,
        }
    }
}

/// The whole run configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// The scenario.
    pub env: swarm_env::Config,
    /// The algorithm's hyperparameters.
    pub mahppo: mahppo_config::MahppoConfig,
    /// The distributed run.
    pub run: RunSection,
}

/// A run configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for a run configuration.
    #[error("{origin}: {message}")]
    Parse {
        /// The file it came from (or a description such as `the configuration`).
        origin: String,
        /// The parser's message (it names the line and the key).
        message: String,
    },
    /// A `--set KEY=VALUE` override that cannot be applied.
    #[error("--set {arg}: {message}")]
    Override {
        /// The override as given.
        arg: String,
        /// What is wrong (names the key).
        message: String,
    },
    /// A chain of run files that `extends` each other cannot be resolved.
    #[error("{chain}: {message}")]
    Extends {
        /// The files, the extending one first (`a.toml → b.toml`).
        chain: String,
        /// What is wrong.
        message: String,
    },
    /// A field holds a value that cannot be used.
    #[error("{origin}: [{section}] {message}")]
    Invalid {
        /// The file it came from (or a description such as `the configuration`).
        origin: String,
        /// `env`, `mahppo` or `run`.
        section: &'static str,
        /// What is wrong (names the field).
        message: String,
    },
}

/// Drops from `doc`'s `[mahppo]` table the retired fields that name the behaviour that
/// remained (runs written before issue 30 have them); returns whether it dropped any. Any
/// other retired option is an error naming it ([`mahppo_config::retired`]).
pub(crate) fn strip_retired(
    doc: &mut toml::Table,
) -> Result<bool, mahppo_config::MahppoConfigError> {
    let Some(mahppo) = doc.get_mut("mahppo").and_then(|m| m.as_table_mut()) else {
        return Ok(false);
    };
    let dropped =
        mahppo_config::retired::to_drop(mahppo.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
    for field in &dropped {
        mahppo.remove(field);
    }
    Ok(!dropped.is_empty())
}

fn retired_error(origin: &str, e: mahppo_config::MahppoConfigError) -> RunConfigError {
    RunConfigError::Invalid {
        origin: origin.to_string(),
        section: "mahppo",
        message: e.to_string(),
    }
}

impl RunConfig {
    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, RunConfigError> {
        let config = Self::parse_toml_str(text, origin)?;
        config.validate(origin)?;
        Ok(config)
    }

    /// Parses TOML text without [`RunConfig::validate`] (for overrides to apply before it).
    pub fn parse_toml_str(text: &str, origin: &str) -> Result<Self, RunConfigError> {
        let parse = |e: toml::de::Error| RunConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        };
        let mut table: toml::Table = toml::from_str(text).map_err(parse)?;
        if !strip_retired(&mut table).map_err(|e| retired_error(origin, e))? {
            // Parsed from its text, so that an error names the line.
            return toml::from_str(text).map_err(parse);
        }
        RunConfig::deserialize(toml::Value::Table(table)).map_err(|e| RunConfigError::Parse {
            origin: origin.to_string(),
            message: e.to_string().trim_end().to_string(),
        })
    }

    /// Reads, parses and validates a file.
    pub fn from_file(path: &Path) -> Result<Self, RunConfigError> {
        let config = Self::parse_file(path)?;
        config.validate(&path.display().to_string())?;
        Ok(config)
    }

    /// Reads and parses a file without [`RunConfig::validate`], with the files it
    /// `extends` (see [`extends`]).
    pub fn parse_file(path: &Path) -> Result<Self, RunConfigError> {
        let (mut table, chain) = extends::resolve(path)?;
        strip_retired(&mut table).map_err(|e| retired_error(&extends::describe(&chain), e))?;
        if chain.len() == 1 {
            // Parsed from its text, so that an error names the line.
            let text = std::fs::read_to_string(path).map_err(|source| RunConfigError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            return Self::parse_toml_str(&text, &path.display().to_string());
        }
        RunConfig::deserialize(toml::Value::Table(table)).map_err(|e| RunConfigError::Parse {
            origin: extends::describe(&chain),
            message: e.to_string().trim_end().to_string(),
        })
    }

    /// Reads and parses `paths` layered in order (each over the ones before, as `extends`
    /// layers; see [`extends`]) without [`RunConfig::validate`]; none: the defaults.
    pub fn parse_files(paths: &[PathBuf]) -> Result<Self, RunConfigError> {
        match paths {
            [] => Ok(Self::default()),
            [one] => Self::parse_file(one),
            _ => {
                let (mut table, _) = extends::resolve_layers(paths)?;
                let origin = extends::describe_layers(paths);
                strip_retired(&mut table).map_err(|e| retired_error(&origin, e))?;
                RunConfig::deserialize(toml::Value::Table(table)).map_err(|e| {
                    RunConfigError::Parse {
                        origin,
                        message: e.to_string().trim_end().to_string(),
                    }
                })
            }
        }
    }

    /// [`RunConfig::parse_files`], then [`RunConfig::validate`].
    pub fn from_files(paths: &[PathBuf]) -> Result<Self, RunConfigError> {
        let config = Self::parse_files(paths)?;
        config.validate(&Self::describe_files(paths))?;
        Ok(config)
    }

    /// How `paths` read in errors: `a.toml + b.toml` (`the defaults` for none).
    pub fn describe_files(paths: &[PathBuf]) -> String {
        if paths.is_empty() {
            "the defaults".into()
        } else {
            extends::describe_layers(paths)
        }
    }

    /// Checks every section; the error names the file, section and field.
    pub fn validate(&self, origin: &str) -> Result<(), RunConfigError> {
        let invalid = |section, message: String| RunConfigError::Invalid {
            origin: origin.to_string(),
            section,
            message,
        };
        self.env
            .validate()
            .map_err(|e| invalid("env", e.to_string()))?;
        self.mahppo
            .validate()
            .map_err(|e| invalid("mahppo", e.to_string()))?;
        if self.mahppo.hold_back_margin.is_some() && !self.env.observation_extras {
            return Err(invalid(
                "mahppo",
                "field `hold_back_margin` reads each GU's served share from the observation: \
                 needs env.observation_extras = true"
                    .into(),
            ));
        }
        self.check_memory(origin, mahppo_config::memory::memory_limit_bytes())?;
        self.validate_run(origin)
    }

    /// Checks `[run]`: counts, timeouts, bounds, then that a fragment fits the transport's
    /// buffer.
    fn validate_run(&self, origin: &str) -> Result<(), RunConfigError> {
        let r = &self.run;
        let run = |field: &str, why: &str, value: String| RunConfigError::Invalid {
            origin: origin.to_string(),
            section: "run",
            message: format!("field `{field}` {why}, got {value}"),
        };
        for (field, value) in [
            ("envs_per_actor", r.envs_per_actor),
            ("fragment_steps", r.fragment_steps.unwrap_or(1)),
            ("keep_checkpoints", r.keep_checkpoints),
            ("learner_threads", r.learner_threads),
            ("eval_episodes", r.eval_episodes),
        ] {
            if value == 0 {
                return Err(run(field, "must be ≥ 1", value.to_string()));
            }
        }
        if r.checkpoint_every == 0 {
            return Err(run("checkpoint_every", "must be ≥ 1", "0".into()));
        }
        if r.heartbeat_ms == 0 {
            return Err(run("heartbeat_ms", "must be ≥ 1", "0".into()));
        }
        for (field, value) in [
            ("actor_timeout_s", r.actor_timeout_s),
            ("no_actor_timeout_s", r.no_actor_timeout_s),
            ("no_learner_timeout_s", r.no_learner_timeout_s),
            ("stall_timeout_s", r.stall_timeout_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(run(field, "must be finite and > 0", value.to_string()));
            }
        }
        if r.learner_threads > MAX_LEARNER_THREADS {
            return Err(run(
                "learner_threads",
                &format!("must be at most {MAX_LEARNER_THREADS}"),
                r.learner_threads.to_string(),
            ));
        }
        if r.eval_episodes > MAX_EVAL_EPISODES {
            return Err(run(
                "eval_episodes",
                &format!(
                    "must be at most {MAX_EVAL_EPISODES} (every episode is an environment in \
                     memory; the eval binary evaluates more)"
                ),
                r.eval_episodes.to_string(),
            ));
        }
        if r.receive_spin_us > MAX_RECEIVE_SPIN_US {
            return Err(run(
                "receive_spin_us",
                &format!("must be at most {MAX_RECEIVE_SPIN_US} (100 ms)"),
                r.receive_spin_us.to_string(),
            ));
        }
        if r.actor_timeout_s * 1000.0 <= 2.0 * r.heartbeat_ms as f64 {
            return Err(run(
                "actor_timeout_s",
                "must exceed two heartbeat periods",
                r.actor_timeout_s.to_string(),
            ));
        }
        self.validate_fragment_fits(origin)
    }

    /// One step of every env must make a fragment the transports can size a buffer for
    /// ([`MAX_FRAGMENT_BUFFER_BYTES`]), and a set `fragment_steps` must fit the buffer
    /// ([`RunConfig::fragment_buffer_bytes`]).
    fn validate_fragment_fits(&self, origin: &str) -> Result<(), RunConfigError> {
        let r = &self.run;
        let one_step = self.fragment_bytes(1);
        if one_step > MAX_FRAGMENT_BUFFER_BYTES {
            return Err(RunConfigError::Invalid {
                origin: origin.to_string(),
                section: "run",
                message: format!(
                    "field `envs_per_actor` makes one step's fragment larger than the \
                     transports' largest buffer of {MAX_FRAGMENT_BUFFER_BYTES} bytes (1 GiB), \
                     got {} ({} bytes)",
                    r.envs_per_actor,
                    if one_step == usize::MAX {
                        "more than 2^64".to_string()
                    } else {
                        one_step.to_string()
                    }
                ),
            });
        }
        let Some(steps) = r.fragment_steps else {
            return Ok(());
        };
        let (bytes, buffer) = (self.fragment_bytes(steps), self.fragment_buffer_bytes());
        if bytes <= buffer {
            return Ok(());
        }
        Err(RunConfigError::Invalid {
            origin: origin.to_string(),
            section: "run",
            message: format!(
                "field `fragment_steps` makes fragments larger than the transport's buffer of \
                 {buffer} bytes ({}), got {steps} ({bytes} bytes with {} envs); the largest \
                 that fits is {} (or leave it out: it then sizes itself)",
                if buffer == trajectory::fragment_size::FRAGMENT_BYTES {
                    "1 MiB"
                } else {
                    "one step of every env"
                },
                r.envs_per_actor,
                self.largest_fitting_steps(steps),
            ),
        })
    }

    /// Bytes of the largest fragment of `steps` steps of every env of an actor: the last of
    /// a collection order, with the episodes that can finish in it and the shard state it
    /// carries (`usize::MAX` if that overflows).
    pub fn fragment_bytes(&self, steps: usize) -> usize {
        let envs = self.run.envs_per_actor;
        let shape = self.fragment_shape(envs, steps);
        let most_episodes = envs.saturating_mul(steps / self.env.slots_per_episode.max(1) + 1);
        let shard_state = swarm_env::VecEnvState::max_bytes(&self.env, envs).unwrap_or(usize::MAX);
        shape
            .payload_len(most_episodes, shard_state)
            .unwrap_or(usize::MAX)
    }

    /// The largest fragment the transports are sized for in this run: 1 MiB
    /// ([`trajectory::fragment_size::FRAGMENT_BYTES`]), or one step of every env where that
    /// is larger (large scenarios), so that every scenario has fragments that fit. Every
    /// process of a run derives the same value from the configuration.
    pub fn fragment_buffer_bytes(&self) -> usize {
        self.fragment_bytes(1)
            .max(trajectory::fragment_size::FRAGMENT_BYTES)
    }

    /// Steps of every env in one fragment: `run.fragment_steps` if set, otherwise the most
    /// up to [`DEFAULT_FRAGMENT_STEPS`] that fit [`RunConfig::fragment_buffer_bytes`].
    pub fn fragment_steps(&self) -> usize {
        self.run
            .fragment_steps
            .unwrap_or_else(|| self.largest_fitting_steps(DEFAULT_FRAGMENT_STEPS))
    }

    /// The most steps up to `at_most` whose fragment fits the buffer (at least 1: one step
    /// always does). The size grows with the steps, so a bisection finds it.
    fn largest_fitting_steps(&self, at_most: usize) -> usize {
        let buffer = self.fragment_buffer_bytes();
        let (mut fits, mut too_many) = (1usize, at_most.saturating_add(1));
        while too_many - fits > 1 {
            let mid = fits + (too_many - fits) / 2;
            if self.fragment_bytes(mid) <= buffer {
                fits = mid;
            } else {
                too_many = mid;
            }
        }
        fits
    }

    /// The learner's estimated peak memory ([`mahppo_config::memory::estimate`]) for this
    /// scenario and these hyperparameters.
    pub fn memory_estimate(&self) -> mahppo_config::memory::MemoryEstimate {
        let one_row = self
            .fragment_shape(1, 1)
            .payload_len(0, 0)
            .unwrap_or(usize::MAX);
        let dims = trajectory::Dims::of(&self.env);
        let shape = mahppo_config::memory::NetworkShape {
            observation_len: dims.observation_len,
            num_uavs: dims.num_uavs,
            num_subcarriers: dims.num_subcarriers,
            num_users: dims.num_users,
            transition_bytes: one_row,
            rebuilt_values: dims.observation_len - dims.stored_observation_len(),
        };
        mahppo_config::memory::estimate(&self.mahppo, &shape)
    }

    /// Refuses a configuration whose [`RunConfig::memory_estimate`] exceeds `limit_bytes`
    /// (the machine's memory; `None`: unknown, nothing refused), naming the field behind the
    /// largest part, before anything is allocated.
    pub fn check_memory(
        &self,
        origin: &str,
        limit_bytes: Option<f64>,
    ) -> Result<(), RunConfigError> {
        use mahppo_config::memory::gib;
        let Some(limit) = limit_bytes else {
            return Ok(());
        };
        let e = self.memory_estimate();
        if e.total_bytes() <= limit {
            return Ok(());
        }
        Err(RunConfigError::Invalid {
            origin: origin.to_string(),
            section: "mahppo",
            message: format!(
                "field `{}`: the learner would need about {:.1} GiB (update buffer {:.1}, \
                 minibatch activations {:.1}, {:.0} network parameters with their optimiser \
                 state {:.1}), more than this machine's {:.1} GiB of memory",
                e.dominant_field(&self.mahppo),
                gib(e.total_bytes()),
                gib(e.buffer_bytes),
                gib(e.activation_bytes),
                e.parameters,
                gib(e.parameter_bytes),
                gib(limit),
            ),
        })
    }

    /// The resolved configuration as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a RunConfig always serialises to TOML")
    }

    /// The hash every message carries: the scenario and the algorithm, without `episodes`
    /// (a stopping rule, which `--resume --episodes` may change while actors keep running).
    pub fn hash(&self) -> u64 {
        let mut hashed = self.clone();
        hashed.mahppo.episodes = 1;
        hashed.run = RunSection::default();
        let text = toml::to_string(&hashed).expect("a RunConfig always serialises to TOML");
        // FNV-1a: stable across processes, builds and platforms (std's hasher is not).
        let mut h = fnv::FnvHasher::default();
        std::hash::Hasher::write(&mut h, text.as_bytes());
        std::hash::Hasher::finish(&h)
    }

    /// The shape of a fragment of `steps` steps from `num_envs` envs of this scenario.
    pub fn fragment_shape(&self, num_envs: usize, steps: usize) -> trajectory::FragmentShape {
        trajectory::FragmentShape {
            num_envs,
            num_steps: steps,
            dims: trajectory::Dims::of(&self.env),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mahppo_config::MahppoConfig;

    #[test]
    fn empty_file_is_the_paper_default_and_round_trips() {
        let c = RunConfig::from_toml_str("", "x.toml").unwrap();
        assert_eq!(c, RunConfig::default());
        assert_eq!(c.env.num_uavs, 3);
        assert_eq!(c.mahppo.buffer_size, 2048);
        let again = RunConfig::from_toml_str(&c.to_toml_string(), "y.toml").unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn a_configuration_larger_than_the_machine_is_refused_naming_its_largest_part() {
        const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
        let paper = RunConfig::default();
        // The paper's run needs a few hundred MB: accepted on a 1 GiB machine.
        paper.check_memory("p.toml", Some(GIB)).unwrap();
        assert!(paper.memory_estimate().total_bytes() < 0.5 * GIB);
        paper.check_memory("p.toml", None).unwrap();
        let refused = |c: &RunConfig, limit: f64| {
            c.check_memory("big.toml", Some(limit))
                .unwrap_err()
                .to_string()
        };
        // The largest buffer the fixed bound allows: about 4.3 GB of transitions.
        let buffer = RunConfig {
            mahppo: MahppoConfig {
                buffer_size: mahppo_config::MAX_BUFFER,
                ..MahppoConfig::default()
            },
            ..RunConfig::default()
        };
        buffer.validate("big.toml").unwrap();
        let err = refused(&buffer, 2.0 * GIB);
        assert!(
            err.starts_with("big.toml: [mahppo] field `buffer_size`")
                && err.contains("more than this machine's 2.0 GiB"),
            "{err}"
        );
        // 16 layers of 4096 units per UAV: 2.4 G parameters in 3 actors and the critic.
        let wide = RunConfig {
            mahppo: MahppoConfig {
                actor_trunk: vec![mahppo_config::MAX_WIDTH; 16],
                ..MahppoConfig::default()
            },
            ..RunConfig::default()
        };
        let err = refused(&wide, 16.0 * GIB);
        assert!(err.contains("field `actor_trunk`"), "{err}");
        let err = refused(
            &RunConfig {
                mahppo: MahppoConfig {
                    minibatch_size: mahppo_config::MAX_BUFFER,
                    critic_hidden: vec![mahppo_config::MAX_WIDTH; 2],
                    buffer_size: mahppo_config::MAX_BUFFER,
                    ..MahppoConfig::default()
                },
                ..RunConfig::default()
            },
            8.0 * GIB,
        );
        assert!(err.contains("field `minibatch_size`"), "{err}");
    }

    #[test]
    fn the_hold_back_without_observed_served_shares_is_refused_naming_the_file() {
        let text = "[mahppo]\nhold_back_margin = 1.0\n";
        let e = RunConfig::from_toml_str(text, "fair.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("fair.toml: [mahppo] field `hold_back_margin`")
                && e.contains("env.observation_extras = true"),
            "{e}"
        );
        let ok = format!("[env]\nobservation_extras = true\n{text}");
        let c = RunConfig::from_toml_str(&ok, "fair.toml").unwrap();
        assert_eq!(c.mahppo.hold_back_margin, Some(1.0));
        // It round-trips through the file the learner writes into its run directory.
        let again = RunConfig::from_toml_str(&c.to_toml_string(), "config.toml").unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn an_error_chain_shows_each_cause_once() {
        let e = RunConfig::from_file(Path::new("/")).unwrap_err();
        let line = error_chain(&e);
        // "cannot read /: Is a directory (os error 21)", not the OS's words twice.
        assert!(line.starts_with("cannot read /: "), "{line}");
        let os = std::io::Error::from_raw_os_error(21).to_string();
        assert_eq!(line.matches(os.as_str()).count(), 1, "{line}");
        #[derive(Debug, thiserror::Error)]
        #[error("outer")]
        struct Outer(#[source] std::io::Error);
        let line = error_chain(&Outer(std::io::Error::other("inner")));
        assert_eq!(line, "outer: inner");
    }

    #[test]
    fn more_learner_threads_than_libtorch_takes_are_refused() {
        // Before: libtorch's set_num_threads failed inside a panic (found by the CLI fuzz).
        let e = RunConfig::from_toml_str("[run]\nlearner_threads = 4294967296\n", "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("learner_threads") && e.contains("at most 1024"),
            "{e}"
        );
        RunConfig::from_toml_str("[run]\nlearner_threads = 1024\n", "t.toml").unwrap();
    }

    #[test]
    fn errors_name_file_section_and_field() {
        let e = RunConfig::from_toml_str("[run]\nenvs_per_actor = 0\n", "a.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "a.toml: [run] field `envs_per_actor` must be ≥ 1, got 0"
        );
        let e = RunConfig::from_toml_str("[mahppo]\ngamma = 2.0\n", "b.toml").unwrap_err();
        assert!(e.to_string().starts_with("b.toml: [mahppo]"), "{e}");
        assert!(e.to_string().contains("gamma"), "{e}");
        let e = RunConfig::from_toml_str("[env]\nnum_uavs = 0\n", "c.toml").unwrap_err();
        assert!(e.to_string().contains("num_uavs"), "{e}");
        let e = RunConfig::from_toml_str("[run]\nbogus = 1\n", "d.toml").unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
        let e = RunConfig::from_toml_str("[run]\nfragment_steps = 100000\n", "e.toml").unwrap_err();
        assert!(e.to_string().contains("1 MiB"), "{e}");
        assert!(e.to_string().contains("the largest that fits is "), "{e}");
        // Fragments size themselves, but one step of every env must still fit a buffer.
        let e = RunConfig::from_toml_str("[run]\nenvs_per_actor = 100000000\n", "g.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("field `envs_per_actor`") && e.contains("1 GiB"),
            "{e}"
        );
        let e =
            RunConfig::from_toml_str("[run]\nreceive_spin_us = 100001\n", "f.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml: [run] field `receive_spin_us` must be at most 100000 (100 ms), got 100001"
        );
    }

    #[test]
    fn deploy_default_toml_is_the_paper_configuration() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/default.toml");
        let file = RunConfig::from_file(&path).unwrap();
        // Every field, [run] included: the code's defaults are the file's.
        assert_eq!(file, RunConfig::default());
        assert_eq!(file.run.learner_threads, 2);
    }

    fn scale_file(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../deploy/scale/{name}.toml"))
    }

    #[test]
    fn the_scale_family_keeps_the_papers_densities_and_m3_is_the_paper() {
        let paper = RunConfig::default();
        let m3 = RunConfig::from_file(&scale_file("m3")).unwrap();
        assert_eq!(m3.env, paper.env);
        assert_eq!(
            m3.hash(),
            paper.hash(),
            "m3.toml is default.toml's scenario"
        );
        for m in [10usize, 30, 64] {
            let c = RunConfig::from_file(&scale_file(&format!("m{m}"))).unwrap();
            let e = &c.env;
            assert_eq!((e.num_uavs, e.num_users, e.num_subcarriers), (m, 3 * m, 3));
            let side = 1500.0 * (m as f64 / 3.0).sqrt();
            assert!(
                (e.area_x_m - side).abs() < 1e-3 && e.area_y_m == e.area_x_m,
                "m{m}"
            );
            // Obstructed areas per square metre as the paper's 2 in 1500 m × 1500 m.
            let count = (2.0 * m as f64 / 3.0).round() as usize;
            assert_eq!(e.obstruction.count, count, "m{m}");
            assert_eq!(e.obstruction.side_m, paper.env.obstruction.side_m);
            assert_eq!(e.uav_start, swarm_env::UavStart::Grid);
            let q0 = e.initial_positions_m();
            assert_eq!(q0.len(), m);
            // Everything else is the paper's.
            let mut rest = e.clone();
            (rest.num_uavs, rest.num_users, rest.area_x_m, rest.area_y_m) = (3, 9, 1500.0, 1500.0);
            rest.obstruction.count = 2;
            rest.uav_start = swarm_env::UavStart::Positions;
            rest.uav_initial_positions_m = paper.env.uav_initial_positions_m.clone();
            assert_eq!(rest, paper.env, "m{m} changes only the family's fields");
        }
        let dense = RunConfig::from_file(&scale_file("dense")).unwrap().env;
        assert_eq!(
            (dense.num_uavs, dense.num_users, dense.num_subcarriers),
            (10, 100, 10)
        );
        assert_eq!((dense.area_x_m, dense.obstruction.count), (1500.0, 2));
        // Scenario files hold only [env], so they compose with any learning configuration.
        for name in ["m3", "m10", "m30", "m64", "dense"] {
            let text = std::fs::read_to_string(scale_file(name)).unwrap();
            let table: toml::Table = text.parse().unwrap();
            assert_eq!(table.keys().collect::<Vec<_>>(), ["env"], "{name}");
        }
    }

    /// deploy/entity.toml's micro-batches: every scenario up to dense in one pass (so its
    /// published runs, at m3, m10 and dense, are the same update bit for bit), m30 and m64 in
    /// slices of at most 2^19 UAV–GU pairs.
    #[test]
    fn entity_toml_slices_its_updates_only_beyond_dense() {
        let entity = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/entity.toml");
        for (name, rows) in [
            ("m3", None),
            ("m10", None),
            ("dense", None),
            ("m30", Some(194)),
            ("m64", Some(42)),
        ] {
            let c = RunConfig::from_files(&[entity.clone(), scale_file(name)]).unwrap();
            let (batch, _) = c.mahppo.minibatch_plan(c.mahppo.buffer_size);
            let pairs = c.env.num_uavs * c.env.num_users;
            assert_eq!(c.mahppo.micro_batch_rows(batch, pairs), rows, "{name}");
            if let Some(rows) = rows {
                assert!(rows * pairs <= 1 << 19, "{name}");
            }
        }
    }

    #[test]
    fn config_files_layer_in_order_over_each_other() {
        let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let layered =
            RunConfig::from_files(&[deploy.join("fast.toml"), scale_file("m10")]).unwrap();
        let fast = RunConfig::from_file(&deploy.join("fast.toml")).unwrap();
        let m10 = RunConfig::from_file(&scale_file("m10")).unwrap();
        assert_eq!(layered.mahppo, fast.mahppo);
        assert_eq!(layered.run, fast.run);
        // The scenario's fields over the learning configuration's [env] options (fast.toml's
        // observation extras stay).
        let mut want = m10.env.clone();
        want.observation_extras = fast.env.observation_extras;
        assert!(want.observation_extras);
        assert_eq!(layered.env, want);
        // The later file wins; an error names the layers.
        let dir = std::env::temp_dir().join(format!("swarmrl-layers-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("a.toml"), "[env]\nnum_users = 12\n").unwrap();
        std::fs::write(
            dir.join("b.toml"),
            "[env]\nnum_users = 20\nslots_per_episode = 30\n",
        )
        .unwrap();
        std::fs::write(dir.join("bad.toml"), "[env]\nnum_userz = 1\n").unwrap();
        let ab = RunConfig::from_files(&[dir.join("a.toml"), dir.join("b.toml")]).unwrap();
        assert_eq!((ab.env.num_users, ab.env.slots_per_episode), (20, 30));
        let ba = RunConfig::from_files(&[dir.join("b.toml"), dir.join("a.toml")]).unwrap();
        assert_eq!((ba.env.num_users, ba.env.slots_per_episode), (12, 30));
        let e = RunConfig::from_files(&[dir.join("a.toml"), dir.join("bad.toml")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml + ") && e.contains("bad.toml") && e.contains("num_userz"));
        assert_eq!(RunConfig::from_files(&[]).unwrap(), RunConfig::default());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn fragments_size_themselves_at_every_scale_and_a_set_value_that_cannot_fit_names_the_largest()
    {
        let fast = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/fast.toml");
        let names = ["m3", "m10", "m30", "m64", "dense"];
        let mut scenarios: Vec<(String, RunConfig)> = names
            .iter()
            .map(|n| (n.to_string(), RunConfig::from_file(&scale_file(n)).unwrap()))
            .collect();
        // With the observation extras (K + M·K more entries) of fast.toml.
        scenarios.extend(names.iter().map(|n| {
            let c = RunConfig::parse_files(&[fast.clone(), scale_file(n)]).unwrap();
            (format!("fast.toml + {n}"), c)
        }));
        let largest = RunConfig {
            env: swarm_env::Config::with_counts(64, 1024, 16),
            ..RunConfig::default()
        };
        scenarios.push(("M64 K1024 N16".into(), largest));
        for (name, c) in &scenarios {
            c.validate_run(name).unwrap();
            let steps = c.fragment_steps();
            let buffer = c.fragment_buffer_bytes();
            assert!(
                (1..=DEFAULT_FRAGMENT_STEPS).contains(&steps),
                "{name}: {steps}"
            );
            assert!(c.fragment_bytes(steps) <= buffer, "{name}");
            if steps < DEFAULT_FRAGMENT_STEPS {
                assert!(c.fragment_bytes(steps + 1) > buffer, "{name}: not the most");
            }
            // A set value one past what fits is refused, naming what fits.
            let mut set = c.clone();
            set.run.fragment_steps = Some(c.largest_fitting_steps(100_000) + 1);
            let e = set.validate_run(name).unwrap_err().to_string();
            assert!(
                e.contains("field `fragment_steps`")
                    && e.contains(&format!(
                        "the largest that fits is {}",
                        c.largest_fitting_steps(100_000)
                    )),
                "{name}: {e}"
            );
            set.run.fragment_steps = Some(c.largest_fitting_steps(100_000));
            set.validate_run(name).unwrap();
        }
        // The paper's scenario keeps its 64 steps, the others fewer, the largest one step
        // in a buffer sized for it.
        let steps: Vec<usize> = scenarios.iter().map(|(_, c)| c.fragment_steps()).collect();
        // m3 m10 m30 m64 dense, then the same with fast.toml's extras, then the largest; what
        // docs/architecture.md quotes.
        assert_eq!(steps, [64, 64, 64, 24, 64, 64, 64, 39, 2, 56, 1]);
        assert_eq!(scenarios[0].1.fragment_steps(), 64);
        assert_eq!(scenarios[0].1.fragment_buffer_bytes(), 1 << 20);
        let big = &scenarios[10].1;
        assert_eq!(big.fragment_steps(), 1);
        assert!(big.fragment_buffer_bytes() > 1 << 20);
    }

    #[test]
    fn deploy_tuned_toml_is_the_paper_with_options_beyond_it() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/tuned.toml");
        let tuned = RunConfig::from_file(&path).unwrap();
        let paper = RunConfig::default();
        // The scenario is the paper's but for what the policy observes; the run is
        // deploy/default.toml's; only the study's [mahppo] options and E_p differ.
        let mut env = paper.env.clone();
        env.observation_extras = tuned.env.observation_extras;
        assert_eq!(tuned.env, env);
        assert_eq!(tuned.run, paper.run);
        assert_ne!(tuned.mahppo, paper.mahppo);
        let options = mahppo_config::MahppoConfig {
            init: tuned.mahppo.init,
            azimuth: tuned.mahppo.azimuth,
            action_squash: tuned.mahppo.action_squash,
            lr_schedule: tuned.mahppo.lr_schedule,
            gamma: tuned.mahppo.gamma,
            episodes: tuned.mahppo.episodes,
            ..paper.mahppo.clone()
        };
        assert_eq!(
            tuned.mahppo, options,
            "only the study's options and E_p differ"
        );
    }

    #[test]
    fn deploy_pointer_toml_is_the_tuned_one_with_the_pointer_head() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let tuned = RunConfig::from_file(&dir.join("tuned.toml")).unwrap();
        let pointer = RunConfig::from_file(&dir.join("pointer.toml")).unwrap();
        assert_eq!(
            pointer.mahppo.assignment_head,
            mahppo_config::AssignmentHead::Pointer
        );
        let mut expected = tuned.clone();
        expected.mahppo.assignment_head = mahppo_config::AssignmentHead::Pointer;
        assert_eq!(pointer, expected);
    }

    #[test]
    fn deploy_attention_toml_is_the_pointer_one_with_the_gu_attention() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let pointer = RunConfig::from_file(&dir.join("pointer.toml")).unwrap();
        let attention = RunConfig::from_file(&dir.join("attention.toml")).unwrap();
        let mut expected = pointer.clone();
        expected.mahppo.branch_input = mahppo_config::BranchInput::GuAttention;
        assert_eq!(attention, expected);
    }

    #[test]
    fn deploy_imitation_toml_is_the_attention_one_started_from_a_clone() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let attention = RunConfig::from_file(&dir.join("attention.toml")).unwrap();
        let imitation = RunConfig::from_file(&dir.join("imitation.toml")).unwrap();
        let mut expected = attention.clone();
        expected.mahppo.imitation = mahppo_config::Imitation::HeuristicLoiter;
        expected.mahppo.initial_log_std = -1.5;
        expected.mahppo.episodes = 10_000;
        assert_eq!(imitation, expected);
    }

    #[test]
    fn deploy_toward_toml_is_the_attention_one_turning_towards_the_served_gus() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
        let attention = RunConfig::from_file(&dir.join("attention.toml")).unwrap();
        let toward = RunConfig::from_file(&dir.join("toward.toml")).unwrap();
        let mut expected = attention.clone();
        expected.mahppo.azimuth = mahppo_config::Azimuth::TowardServed;
        assert_eq!(toward, expected);
    }

    #[test]
    fn hash_ignores_episodes_and_run_section_but_not_the_scenario() {
        let a = RunConfig::default();
        let mut b = a.clone();
        b.mahppo.episodes = 4000;
        b.run.checkpoint_every = 1;
        assert_eq!(a.hash(), b.hash());
        b.env.num_users = 10;
        assert_ne!(a.hash(), b.hash());
        let mut c = a.clone();
        c.mahppo.algo = mahppo_config::Algo::Hppo;
        assert_ne!(a.hash(), c.hash());
        // β is in the hash; at eq. 32's 1 it is not written, so older hashes stand.
        let mut d = a.clone();
        d.env.fairness_exponent = 2.0;
        assert_ne!(a.hash(), d.hash());
        d.env.fairness_exponent = 1.0;
        assert_eq!(a.hash(), d.hash());
    }
}
