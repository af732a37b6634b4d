//! The run directory: the resolved configuration, `metrics.csv` (one row per update),
//! `episodes.csv` (one row per finished episode) and `checkpoints/` (the newest K kept).
//!
//! Rows are flushed as they are written, so a crash loses at most the update in progress. On
//! resume, rows written after the checkpoint (by a run that crashed later) are dropped first,
//! so the files read as one uninterrupted run.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::tensorboard::EventWriter;

use crate::gather::GatheredEpisode;
use crate::LearnerError;

/// One row of `metrics.csv`; [`MetricsRow::columns`] names and formats every column, so the
/// header and the rows cannot drift apart.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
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
    /// Their mean of f̂(t) over slots.
    pub mean_fairness: f64,
    /// Their mean UAV altitude (m).
    pub mean_altitude_m: f64,
    /// Their mean UAV speed (m/s).
    pub mean_speed_mps: f64,
    /// Their mean fraction of idle assignment draws.
    pub idle_fraction: f64,
    /// Their mean number of GUs never served in an episode.
    pub unserved_users: f64,
    /// Update statistics.
    pub stats: mahppo::ppo::UpdateStats,
    /// Adam's learning rate in this update.
    pub learning_rate: f64,
    /// Policy lag of the update's transitions (weights versions behind the learner's):
    /// min, mean, max; all 0 when synchronous.
    pub policy_lag: [f64; 3],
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
    /// Seconds of training since the run started (across resumes): `wall_s` without the
    /// evaluations during training.
    pub train_s: f64,
    /// The evaluation during training after this update (`run.eval_every_updates`), or
    /// `None` in the updates between.
    pub eval: Option<EvalRow>,
}

/// The evaluation during training: the mean over its episodes (the policy's mode).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EvalRow {
    /// Mean return.
    pub mean_return: f64,
    /// Half-width of the 95% confidence interval of the mean return (1.96 · std / √n).
    pub return_ci95: f64,
    /// Mean final fairness f̂(T).
    pub final_fairness: f64,
    /// Mean energy (kJ).
    pub energy_kj: f64,
    /// Seconds the evaluation took.
    pub seconds: f64,
}

impl EvalRow {
    /// Of the episodes' metrics (at least one).
    pub fn of(episodes: &[swarm_env::EpisodeMetrics], seconds: f64) -> Self {
        let n = episodes.len() as f64;
        let mean =
            |f: fn(&swarm_env::EpisodeMetrics) -> f64| episodes.iter().map(f).sum::<f64>() / n;
        let mean_return = mean(|e| e.episode_return);
        let var = if episodes.len() > 1 {
            episodes
                .iter()
                .map(|e| (e.episode_return - mean_return).powi(2))
                .sum::<f64>()
                / (n - 1.0)
        } else {
            0.0
        };
        Self {
            mean_return,
            return_ci95: 1.96 * var.sqrt() / n.sqrt(),
            final_fairness: mean(|e| e.final_fairness),
            energy_kj: mean(|e| e.energy_kj),
            seconds,
        }
    }
}

/// One value of a CSV row.
#[derive(Debug, Clone, Copy)]
enum Cell {
    /// A count.
    Count(u64),
    /// A learning quantity, written in full (shortest round-trip form).
    Exact(f64),
    /// A timing or rate, written with this many decimals.
    Fixed(f64, usize),
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Cell::Count(n) => write!(f, "{n}"),
            Cell::Exact(x) => write!(f, "{x}"),
            Cell::Fixed(x, decimals) => write!(f, "{x:.decimals$}"),
        }
    }
}

impl MetricsRow {
    /// Every column in file order: its name and its value.
    fn columns(&self) -> [(&'static str, Cell); 33] {
        let s = &self.stats;
        let [lag_min, lag_mean, lag_max] = self.policy_lag;
        let e = self.eval.unwrap_or(EvalRow {
            mean_return: f64::NAN,
            return_ci95: f64::NAN,
            final_fairness: f64::NAN,
            energy_kj: f64::NAN,
            seconds: f64::NAN,
        });
        [
            ("update", Cell::Count(self.update)),
            ("policy_version", Cell::Count(self.policy_version)),
            ("env_steps", Cell::Count(self.env_steps)),
            ("episodes", Cell::Count(self.episodes)),
            ("mean_return", Cell::Exact(self.mean_return)),
            ("mean_final_fairness", Cell::Exact(self.mean_final_fairness)),
            ("mean_energy_kj", Cell::Exact(self.mean_energy_kj)),
            ("mean_fairness", Cell::Exact(self.mean_fairness)),
            ("mean_altitude_m", Cell::Exact(self.mean_altitude_m)),
            ("mean_speed_mps", Cell::Exact(self.mean_speed_mps)),
            ("idle_fraction", Cell::Exact(self.idle_fraction)),
            ("unserved_users", Cell::Exact(self.unserved_users)),
            ("pg_loss", Cell::Exact(s.pg_loss)),
            ("v_loss", Cell::Exact(s.v_loss)),
            ("entropy", Cell::Exact(s.entropy)),
            ("approx_kl", Cell::Exact(s.approx_kl)),
            ("clip_fraction", Cell::Exact(s.clip_fraction)),
            ("explained_variance", Cell::Exact(s.explained_variance)),
            ("learning_rate", Cell::Exact(self.learning_rate)),
            ("samples_per_s", Cell::Fixed(self.samples_per_s, 1)),
            ("gather_s", Cell::Fixed(self.gather_s, 3)),
            ("update_s", Cell::Fixed(self.update_s, 3)),
            ("wall_s", Cell::Fixed(self.wall_s, 1)),
            ("actors", Cell::Count(self.actors as u64)),
            ("policy_lag_min", Cell::Exact(lag_min)),
            ("policy_lag_mean", Cell::Exact(lag_mean)),
            ("policy_lag_max", Cell::Exact(lag_max)),
            ("train_s", Cell::Fixed(self.train_s, 1)),
            ("eval_return", Cell::Exact(e.mean_return)),
            ("eval_return_ci95", Cell::Exact(e.return_ci95)),
            ("eval_final_fairness", Cell::Exact(e.final_fairness)),
            ("eval_energy_kj", Cell::Exact(e.energy_kj)),
            ("eval_s", Cell::Fixed(e.seconds, 3)),
        ]
    }

    /// The header line of `metrics.csv`.
    pub fn header() -> String {
        let names: Vec<&str> = Self::default().columns().iter().map(|(n, _)| *n).collect();
        names.join(",")
    }

    fn csv(&self) -> String {
        let values: Vec<String> = self.columns().iter().map(|(_, v)| v.to_string()).collect();
        let line = csv_line(&values);
        line.strip_suffix('\n').unwrap_or(&line).to_string()
    }
}

/// One CSV record, newline-terminated, as the `csv` crate writes it (a cell is quoted only if
/// it needs to be; numbers never do).
fn csv_line<S: AsRef<[u8]>>(cells: &[S]) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(cells)
        .expect("a CSV record writes to memory");
    let bytes = w.into_inner().expect("a CSV writer flushes to memory");
    String::from_utf8(bytes).expect("cells of UTF-8 make a UTF-8 record")
}

/// The records of CSV `text` (the header is the first), each a list of cells; rows of any
/// length are read (the callers decide what a short row means).
fn csv_records(text: &str) -> Result<Vec<csv::StringRecord>, csv::Error> {
    csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes())
        .records()
        .collect()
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

/// An `episodes.csv` row's return, fairness and energy against its episode number.
fn write_episode_scalars(
    w: &mut EventWriter,
    names: &[&str],
    values: &[f64],
) -> Result<(), crate::tensorboard::TensorboardError> {
    let get = |name: &str| names.iter().position(|n| *n == name).map(|i| values[i]);
    let step = get("episode").unwrap_or(0.0) as i64;
    let scalars: Vec<(String, f64)> = crate::tensorboard::EPISODE_TAGS
        .iter()
        .filter_map(|(column, tag)| Some((tag.to_string(), get(column)?)))
        .collect();
    w.scalars(step, &scalars)
}

/// The open run directory.
#[derive(Debug)]
pub struct RunDir {
    /// The file or directory involved.
    pub path: PathBuf,
    metrics: File,
    episodes: File,
    /// `tb/`'s event file, unless TensorBoard output is off.
    tensorboard: Option<EventWriter>,
}

/// The scalars of a `metrics.csv` row: (tag, value) of every column, and the env steps.
fn metric_scalars(names: &[&str], values: &[f64]) -> (i64, Vec<(String, f64)>) {
    let mut step = 0;
    let scalars = names
        .iter()
        .zip(values)
        .filter_map(|(name, &v)| {
            if *name == "env_steps" {
                step = v as i64;
            }
            // An update without an evaluation has nothing to plot there.
            (!(name.starts_with("eval_") && v.is_nan()))
                .then(|| (crate::tensorboard::metric_tag(name), v))
        })
        .collect();
    (step, scalars)
}

/// Writes the rows of a CSV file (header first) through `row(names, values)`; cells that are
/// not numbers count as NaN.
fn replay_csv(
    path: &Path,
    mut row: impl FnMut(&[&str], &[f64]) -> Result<(), LearnerError>,
) -> Result<(), LearnerError> {
    let text = fs::read_to_string(path).map_err(io(path))?;
    let records = csv_records(&text).map_err(|e| LearnerError::Resume {
        path: path.to_path_buf(),
        message: format!("is not CSV: {e}"),
    })?;
    let Some((header, rows)) = records.split_first() else {
        return Ok(());
    };
    let names: Vec<&str> = header.iter().collect();
    for record in rows {
        let values: Vec<f64> = record
            .iter()
            .map(|c| c.parse().unwrap_or(f64::NAN))
            .collect();
        row(&names, &values)?;
    }
    Ok(())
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
    ///
    /// With `tensorboard`, `tb/` gets a fresh event file holding the kept rows and the
    /// configuration (a resume replaces the old files, so no step is there twice).
    pub fn open(
        path: &Path,
        config_toml: &str,
        keep_updates: u64,
        keep_episodes: u64,
        tensorboard: bool,
    ) -> Result<Self, LearnerError> {
        fs::create_dir_all(path.join("checkpoints")).map_err(io(path))?;
        sweep_temporaries(path)?;
        let config_path = path.join("config.toml");
        let tmp = path.join(".config.toml.tmp");
        fs::write(&tmp, config_toml).map_err(io(&tmp))?;
        fs::rename(&tmp, &config_path).map_err(io(&config_path))?;
        let metrics = open_csv(
            &path.join("metrics.csv"),
            &MetricsRow::header(),
            keep_updates,
        )?;
        let episodes = open_csv(
            &path.join("episodes.csv"),
            &episodes_header(),
            keep_episodes,
        )?;
        let mut run = Self {
            path: path.to_path_buf(),
            metrics,
            episodes,
            tensorboard: None,
        };
        if tensorboard {
            let mut w = EventWriter::create(&path.join(crate::tensorboard::TB_DIR))?;
            // Indented four spaces: TensorBoard's text plugin renders markdown.
            let config_md: String = config_toml.lines().map(|l| format!("    {l}\n")).collect();
            w.text(0, "config", &config_md)?;
            replay_csv(&path.join("metrics.csv"), |names, values| {
                let (step, scalars) = metric_scalars(names, values);
                Ok(w.scalars(step, &scalars)?)
            })?;
            replay_csv(&path.join("episodes.csv"), |names, values| {
                Ok(write_episode_scalars(&mut w, names, values)?)
            })?;
            w.flush()?;
            run.tensorboard = Some(w);
        }
        Ok(run)
    }

    /// Appends an update's row.
    pub fn write_metrics(&mut self, row: &MetricsRow) -> Result<(), LearnerError> {
        let path = self.path.join("metrics.csv");
        // One write of the whole row: a crash leaves it complete or torn at the end, and a
        // torn last row is dropped on resume.
        let line = format!("{}\n", row.csv());
        self.metrics.write_all(line.as_bytes()).map_err(io(&path))?;
        self.metrics.flush().map_err(io(&path))?;
        if let Some(w) = &mut self.tensorboard {
            // The values as the CSV holds them, so both say the same.
            let columns = row.columns();
            let names: Vec<&str> = columns.iter().map(|(n, _)| *n).collect();
            let values: Vec<f64> = columns
                .iter()
                .map(|(_, c)| c.to_string().parse().unwrap_or(f64::NAN))
                .collect();
            let (step, scalars) = metric_scalars(&names, &values);
            w.scalars(step, &scalars)?;
            w.flush()?;
        }
        Ok(())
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
            let mut cells: Vec<String> = [
                first + i as u64,
                update,
                e.policy_version,
                u64::from(e.actor_id),
                u64::from(e.record.env_id),
                e.record.episode,
            ]
            .iter()
            .map(u64::to_string)
            .collect();
            cells.extend(
                e.record
                    .metrics
                    .named_values()
                    .iter()
                    .map(|(_, v)| v.to_string()),
            );
            text.push_str(&csv_line(&cells));
        }
        self.episodes
            .write_all(text.as_bytes())
            .map_err(io(&path))?;
        self.episodes.flush().map_err(io(&path))?;
        if let Some(w) = &mut self.tensorboard {
            // From the metrics themselves (the CSV's shortest round-trip text parses back to
            // the same values), not by parsing the rows just written.
            for (i, e) in episodes.iter().enumerate() {
                let (names, values): (Vec<&str>, Vec<f64>) =
                    std::iter::once(("episode", (first + i as u64) as f64))
                        .chain(e.record.metrics.named_values())
                        .unzip();
                write_episode_scalars(w, &names, &values)?;
            }
            // Flushed with the update's metrics.
        }
        Ok(())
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

/// Removes what an interrupted write left (a crash or a full disk): checkpoint directories
/// being written or replaced (`checkpoints/.update-*.tmp-*`, `.old-*`) and temporary files
/// (`.config.toml.tmp`, `*.csv.tmp`). Only the run's owner calls it, so none is in use.
fn sweep_temporaries(run: &Path) -> Result<(), LearnerError> {
    for dir in [run.to_path_buf(), run.join("checkpoints")] {
        for entry in fs::read_dir(&dir).map_err(io(&dir))? {
            let entry = entry.map_err(io(&dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let stale = (name.starts_with('.')
                && (name.contains(".tmp") || name.contains(".old-")))
                || name.ends_with(".csv.tmp");
            if !stale {
                continue;
            }
            let p = entry.path();
            tracing::info!(path = %p.display(), "removing what an interrupted write left");
            let removed = if p.is_dir() {
                fs::remove_dir_all(&p)
            } else {
                fs::remove_file(&p)
            };
            removed.map_err(io(&p))?;
        }
    }
    Ok(())
}

/// Opens a CSV for appending: creates it with `header`, or keeps the header and the rows whose
/// first field (update number or episode number) is below `keep`. A torn last row (a crash or a
/// full disk mid-write: no final newline, or too few cells) is dropped. A file of an earlier
/// build whose columns are all among `header`'s is carried over column by column, the new
/// columns `NaN`; any other header is refused.
fn open_csv(path: &Path, header: &str, keep: u64) -> Result<File, LearnerError> {
    if path.exists() {
        let text = fs::read_to_string(path).map_err(io(path))?;
        let kept = kept_rows(&text, header, keep).map_err(|message| LearnerError::Resume {
            path: path.to_path_buf(),
            message,
        })?;
        let tmp = path.with_extension("csv.tmp");
        fs::write(&tmp, format!("{}{kept}", header_line(header))).map_err(io(&tmp))?;
        fs::rename(&tmp, path).map_err(io(path))?;
    } else {
        fs::write(path, header_line(header)).map_err(io(path))?;
    }
    OpenOptions::new().append(true).open(path).map_err(io(path))
}

/// The header line of a CSV file whose columns are `header` (names joined by commas).
fn header_line(header: &str) -> String {
    csv_line(&header.split(',').collect::<Vec<_>>())
}

/// The rows of CSV `text` to keep under `header` (see [`open_csv`]), newline-terminated.
fn kept_rows(text: &str, header: &str, keep: u64) -> Result<String, String> {
    // What follows the last newline is empty, or a torn row: never complete.
    let complete = text.rfind('\n').map_or("", |end| &text[..=end]);
    let records = csv_records(complete).map_err(|e| format!("is not CSV: {e}"))?;
    let Some((old_header, rows)) = records.split_first() else {
        return Ok(String::new());
    };
    let new: Vec<&str> = header.split(',').collect();
    let position: Vec<usize> = old_header
        .iter()
        .map(|name| new.iter().position(|n| *n == name))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            let old: Vec<&str> = old_header.iter().collect();
            format!(
                "has other columns than this build writes: {:?}",
                old.join(",")
            )
        })?;
    let mut kept = String::new();
    for cells in rows {
        let first: Option<u64> = cells.get(0).and_then(|c| c.parse().ok());
        if cells.len() != old_header.len() || first.is_none_or(|n| n >= keep) {
            continue;
        }
        let mut out = vec!["NaN"; new.len()];
        for (cell, &p) in cells.iter().zip(&position) {
            out[p] = cell;
        }
        kept.push_str(&csv_line(&out));
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::{kept_rows, EvalRow, MetricsRow};

    #[test]
    fn resumed_csvs_drop_torn_and_later_rows_and_carry_old_columns_over() {
        let header = "update,a,b";
        // Rows 1 and 2 kept, 3 is after the checkpoint, the last is torn (no newline).
        let text = "update,a,b\n1,0.5,x\n2,0.25,y\n3,1,z\n4,0.1";
        assert_eq!(kept_rows(text, header, 3).unwrap(), "1,0.5,x\n2,0.25,y\n");
        // Torn with its newline but too few cells.
        assert_eq!(kept_rows("update,a,b\n1,0.5\n", header, 9).unwrap(), "");
        // An earlier build without `a`: carried over, `a` NaN.
        assert_eq!(
            kept_rows("update,b\n1,x\n", header, 9).unwrap(),
            "1,NaN,x\n"
        );
        let err = kept_rows("update,c\n1,x\n", header, 9).unwrap_err();
        assert!(err.contains("other columns"), "{err}");
        assert_eq!(kept_rows("", header, 9).unwrap(), "");
    }

    #[test]
    fn the_metrics_header_and_a_row_come_from_one_table() {
        // The columns the report and earlier runs read, in order (the first seven as before
        // the diagnostics, so scripts reading `episodes` as column 4 keep working).
        assert_eq!(
            MetricsRow::header(),
            "update,policy_version,env_steps,episodes,mean_return,mean_final_fairness,\
             mean_energy_kj,mean_fairness,mean_altitude_m,mean_speed_mps,idle_fraction,\
             unserved_users,pg_loss,v_loss,entropy,approx_kl,clip_fraction,explained_variance,\
             learning_rate,samples_per_s,gather_s,update_s,wall_s,actors,policy_lag_min,\
             policy_lag_mean,policy_lag_max,train_s,eval_return,eval_return_ci95,\
             eval_final_fairness,eval_energy_kj,eval_s"
        );
        let row = MetricsRow {
            update: 3,
            policy_version: 2,
            env_steps: 6144,
            episodes: 96,
            mean_return: 3.25,
            mean_final_fairness: 0.5,
            mean_energy_kj: f64::NAN,
            mean_fairness: 0.75,
            mean_altitude_m: 44.5,
            mean_speed_mps: 9.5,
            idle_fraction: 0.125,
            unserved_users: 1.5,
            stats: mahppo::ppo::UpdateStats {
                steps: 160,
                pg_loss: -0.01,
                v_loss: 0.2,
                entropy: 11.5,
                approx_kl: 0.0125,
                clip_fraction: 0.25,
                explained_variance: 0.5,
            },
            learning_rate: 1e-4,
            policy_lag: [0.0, 0.5, 1.0],
            samples_per_s: 43210.26,
            gather_s: 0.12345,
            update_s: 1.0,
            wall_s: 61.04,
            actors: 2,
            train_s: 58.96,
            eval: None,
        };
        assert_eq!(
            row.csv(),
            "3,2,6144,96,3.25,0.5,NaN,0.75,44.5,9.5,0.125,1.5,-0.01,0.2,11.5,0.0125,0.25,0.5,\
             0.0001,43210.3,0.123,1.000,61.0,2,0,0.5,1,59.0,NaN,NaN,NaN,NaN,NaN"
        );
        let evaluated = MetricsRow {
            eval: Some(EvalRow {
                mean_return: 12.5,
                return_ci95: 0.75,
                final_fairness: 0.625,
                energy_kj: 7.25,
                seconds: 0.5,
            }),
            ..row
        };
        assert!(
            evaluated
                .csv()
                .ends_with(",59.0,12.5,0.75,0.625,7.25,0.500"),
            "{}",
            evaluated.csv()
        );
        assert_eq!(
            row.csv().split(',').count(),
            MetricsRow::header().split(',').count()
        );
    }
}
