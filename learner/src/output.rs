//! The run directory: the resolved configuration, `metrics.csv` (one row per update),
//! `episodes.csv` (one row per finished episode) and `checkpoints/` (the newest K kept).
//!
//! Rows are flushed as they are written, so a crash loses at most the update in progress. On
//! resume, rows written after the checkpoint (by a run that crashed later) are dropped first,
//! so the files read as one uninterrupted run.

use std::fs::{self, File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use crate::gather::GatheredEpisode;
use crate::LearnerError;

/// Columns of `metrics.csv`.
pub const METRICS_HEADER: &str = "update,policy_version,env_steps,episodes,mean_return,mean_final_fairness,mean_energy_kj,pg_loss,v_loss,entropy,approx_kl,clip_fraction,samples_per_s,gather_s,update_s,wall_s,actors";

/// One row of `metrics.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricsRow {
    /// Updates done (1 for the first).
    pub update: u64,
    /// Version of the weights the update's data came from.
    pub policy_version: u64,
    /// Env slots collected so far (cumulative).
    pub env_steps: u64,
    /// Episodes finished so far (cumulative).
    pub episodes: u64,
    /// Mean return of the episodes that finished in this update's data (NaN if none).
    pub mean_return: f64,
    /// Their mean final fairness.
    pub mean_final_fairness: f64,
    /// Their mean energy (kJ).
    pub mean_energy_kj: f64,
    /// Update statistics.
    pub stats: mahppo::ppo::UpdateStats,
    /// Slots per second while gathering.
    pub samples_per_s: f64,
    /// Seconds spent gathering.
    pub gather_s: f64,
    /// Seconds spent in the update.
    pub update_s: f64,
    /// Seconds since the run started (across resumes).
    pub wall_s: f64,
    /// Actors alive at the end of gathering.
    pub actors: usize,
}

impl MetricsRow {
    fn csv(&self) -> String {
        let s = &self.stats;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{:.1},{:.3},{:.3},{:.1},{}",
            self.update,
            self.policy_version,
            self.env_steps,
            self.episodes,
            self.mean_return,
            self.mean_final_fairness,
            self.mean_energy_kj,
            s.pg_loss,
            s.v_loss,
            s.entropy,
            s.approx_kl,
            s.clip_fraction,
            self.samples_per_s,
            self.gather_s,
            self.update_s,
            self.wall_s,
            self.actors
        )
    }
}

/// Columns of `episodes.csv` before the metrics.
const EPISODES_KEYS: &str = "episode,update,policy_version,actor_id,env_id,env_episode";

fn episodes_header() -> String {
    let names: Vec<&str> = swarm_env::EpisodeMetrics::default()
        .named_values()
        .iter()
        .map(|(n, _)| *n)
        .collect();
    format!("{EPISODES_KEYS},{}", names.join(","))
}

/// The open run directory.
#[derive(Debug)]
pub struct RunDir {
    /// Its path.
    pub path: PathBuf,
    metrics: File,
    episodes: File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl RunDir {
    /// Creates (or, resuming, reopens) `path`: writes `config.toml`, and opens the CSV files,
    /// keeping only the rows of updates below `keep_updates` and episodes below `keep_episodes`.
    pub fn open(
        path: &Path,
        config_toml: &str,
        keep_updates: u64,
        keep_episodes: u64,
    ) -> Result<Self, LearnerError> {
        fs::create_dir_all(path.join("checkpoints")).map_err(io(path))?;
        let config_path = path.join("config.toml");
        let tmp = path.join(".config.toml.tmp");
        fs::write(&tmp, config_toml).map_err(io(&tmp))?;
        fs::rename(&tmp, &config_path).map_err(io(&config_path))?;
        let metrics = open_csv(&path.join("metrics.csv"), METRICS_HEADER, keep_updates)?;
        let episodes = open_csv(
            &path.join("episodes.csv"),
            &episodes_header(),
            keep_episodes,
        )?;
        Ok(Self {
            path: path.to_path_buf(),
            metrics,
            episodes,
        })
    }

    /// Appends an update's row.
    pub fn write_metrics(&mut self, row: &MetricsRow) -> Result<(), LearnerError> {
        let path = self.path.join("metrics.csv");
        writeln!(self.metrics, "{}", row.csv()).map_err(io(&path))?;
        self.metrics.flush().map_err(io(&path))
    }

    /// Appends episodes numbered from `first` on.
    pub fn write_episodes(
        &mut self,
        first: u64,
        update: u64,
        episodes: &[GatheredEpisode],
    ) -> Result<(), LearnerError> {
        let path = self.path.join("episodes.csv");
        let mut text = String::new();
        for (i, e) in episodes.iter().enumerate() {
            text.push_str(&format!(
                "{},{},{},{},{},{}",
                first + i as u64,
                update,
                e.policy_version,
                e.actor_id,
                e.record.env_id,
                e.record.episode
            ));
            for (_, v) in e.record.metrics.named_values() {
                text.push_str(&format!(",{v}"));
            }
            text.push('\n');
        }
        self.episodes
            .write_all(text.as_bytes())
            .map_err(io(&path))?;
        self.episodes.flush().map_err(io(&path))
    }

    /// `checkpoints/update-NNNNNN`.
    pub fn checkpoint_dir(&self, updates: u64) -> PathBuf {
        self.path
            .join("checkpoints")
            .join(format!("update-{updates:06}"))
    }

    /// Deletes all but the newest `keep` checkpoints.
    pub fn prune_checkpoints(&self, keep: usize) -> Result<(), LearnerError> {
        let dir = self.path.join("checkpoints");
        let mut all = mahppo::checkpoint::list(&dir)?;
        while all.len() > keep {
            let old = all.remove(0);
            fs::remove_dir_all(&old).map_err(io(&old))?;
        }
        Ok(())
    }
}

/// The checkpoint `path` names: a checkpoint directory itself, or a run directory (its newest
/// checkpoint); a path that is neither is a [`LearnerError::Resume`].
pub fn resolve_checkpoint(path: &Path) -> Result<PathBuf, LearnerError> {
    mahppo::checkpoint::resolve(path).map_err(|e| match e {
        mahppo::checkpoint::CheckpointError::NotFound { path, reason } => LearnerError::Resume {
            path,
            message: reason.into(),
        },
        other => other.into(),
    })
}

/// Opens a CSV for appending: creates it with `header`, or keeps the header and the rows whose
/// first field (update number or episode number) is below `keep`.
fn open_csv(path: &Path, header: &str, keep: u64) -> Result<File, LearnerError> {
    if path.exists() {
        let file = File::open(path).map_err(io(path))?;
        let mut kept = String::new();
        for (i, line) in BufReader::new(file).lines().enumerate() {
            let line = line.map_err(io(path))?;
            if i == 0 {
                if line != header {
                    return Err(LearnerError::Resume {
                        path: path.to_path_buf(),
                        message: format!("has other columns than this build writes: {line:?}"),
                    });
                }
                continue;
            }
            let first: Option<u64> = line.split(',').next().and_then(|f| f.parse().ok());
            if first.is_some_and(|n| n < keep) {
                kept.push_str(&line);
                kept.push('\n');
            }
        }
        let tmp = path.with_extension("csv.tmp");
        fs::write(&tmp, format!("{header}\n{kept}")).map_err(io(&tmp))?;
        fs::rename(&tmp, path).map_err(io(path))?;
    } else {
        fs::write(path, format!("{header}\n")).map_err(io(path))?;
    }
    OpenOptions::new().append(true).open(path).map_err(io(path))
}
