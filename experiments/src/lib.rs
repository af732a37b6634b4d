//! Experiments on trained and reference policies, apart from training: [`eval`] runs a policy
//! (a checkpoint, Exploration's untrained networks, swarm-env's random or heuristic policy) over
//! evaluation episodes no training run sees, and [`report`] turns training runs and evaluations
//! into the figures and tables of the paper's Section IV; [`table`] tabulates labelled
//! evaluations for the learning study; [`service`] measures who serves whom from how far;
//! [`export`] writes a checkpoint's actor as a deployable
//! policy.
//!
//! Binaries: `eval` (`cargo run --release -p experiments --bin eval -- --help`), `report`,
//! `study-table` and `export`.
#![deny(missing_docs)]

pub mod cli;
pub mod eval;
pub mod export;
pub mod method;
pub mod report;
pub mod service;
pub mod table;

use std::path::PathBuf;

/// An evaluation or a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file holds something other than what this build writes.
    #[error("{path}: {message}")]
    Malformed {
        /// The file or directory involved.
        path: PathBuf,
        /// What does not fit.
        message: String,
    },
    /// The checkpoint cannot be found or loaded.
    #[error(transparent)]
    Checkpoint(#[from] mahppo::checkpoint::CheckpointError),
    /// The scenario is not valid.
    #[error("scenario: {0}")]
    Scenario(#[from] swarm_env::ConfigError),
    /// The networks' hyperparameters are not valid.
    #[error("networks: {0}")]
    Networks(#[from] mahppo::config::MahppoConfigError),
    /// A run's configuration file cannot be used.
    #[error(transparent)]
    RunConfig(#[from] run_config::RunConfigError),
    /// An output directory that is a training run's (its files are the learner's).
    #[error("{path} is a training run directory; write evaluations and reports elsewhere, e.g. {}", path.join("eval").display())]
    IntoRunDirectory {
        /// The directory refused.
        path: PathBuf,
    },
    /// `--policy` names no policy this build knows.
    #[error("policy {text:?}: {message}")]
    PolicyName {
        /// The text given.
        text: String,
        /// What is wrong with it.
        message: String,
    },
    /// An evaluation of no episodes.
    #[error("episodes must be ≥ 1, got 0")]
    NoEpisodes,
    /// The evaluation loop stopped (an invalid action of the policy: a bug of that policy).
    #[error(transparent)]
    Evaluate(#[from] swarm_env::evaluate::EvaluateError),
    /// A figure could not be drawn.
    #[error("drawing the {figure}: {message}")]
    Draw {
        /// Which figure.
        figure: &'static str,
        /// The drawing backend's error.
        message: String,
    },
}

/// Refuses `out` if it is a training run's directory.
pub fn check_output_dir(out: &std::path::Path) -> Result<(), ExperimentError> {
    if mahppo::checkpoint::is_run_dir(out) {
        return Err(ExperimentError::IntoRunDirectory {
            path: out.to_path_buf(),
        });
    }
    Ok(())
}

impl ExperimentError {
    /// Maps an I/O error on `path`.
    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
