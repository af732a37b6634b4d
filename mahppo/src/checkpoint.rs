//! Checkpoints: networks, Adam moments, update counter, RNG state and the configs, in one
//! directory, written atomically (temp dir + fsync + rename) with a checksum checked on load.
//!
//! Layout of a checkpoint directory:
//! * `tensors.f32` — parameters, then Adam's first moments, then second moments, each in
//!   weights-layout order, little-endian f32;
//! * `checkpoint.json` — [`Manifest`]: format version, layout, counters, RNG, configs, the
//!   CRC-32 and length of `tensors.f32`, and free-form `extra` fields of the caller's;
//! * `model.safetensors` — the networks' parameters again, for PyTorch and other readers
//!   ([`crate::model`]); its CRC-32 is in the manifest. Resuming reads `tensors.f32` only.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::config::MahppoConfig;
use crate::ppo::Agent;

/// Version of the checkpoint format.
pub const CHECKPOINT_FORMAT: u32 = 1;
const TENSORS: &str = "tensors.f32";
const MANIFEST: &str = "checkpoint.json";

/// What `checkpoint.json` holds (JSON, since TOML has no unsigned 64-bit integers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// [`CHECKPOINT_FORMAT`].
    pub format: u32,
    /// Layout hash of the networks.
    pub layout_hash: u64,
    /// Values per tensor group (parameters, m, v each).
    pub num_params: usize,
    /// Updates done.
    pub updates: u64,
    /// Adam steps taken.
    pub adam_steps: u64,
    /// The shuffling RNG.
    pub rng: rand_xoshiro::Xoshiro256PlusPlus,
    /// Hyperparameters.
    pub mahppo: MahppoConfig,
    /// The scenario.
    pub env: swarm_env::Config,
    /// CRC-32 of `tensors.f32`.
    pub tensors_crc32: u32,
    /// Length of `tensors.f32` in bytes.
    pub tensors_len: u64,
    /// The caller's counters (episodes, env steps, ...).
    pub extra: serde_json::Map<String, serde_json::Value>,
    /// CRC-32 of `model.safetensors` (absent in checkpoints written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_crc32: Option<u32>,
}

/// A checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing a file failed.
    #[error("checkpoint {path}: {source}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The manifest does not parse.
    #[error("checkpoint {path}: {message}")]
    Manifest {
        /// The file or directory involved.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The tensors file is truncated or corrupted.
    #[error("checkpoint {path}: {message}")]
    Corrupt {
        /// The file or directory involved.
        path: PathBuf,
        /// What does not match.
        message: String,
    },
    /// The path names no checkpoint.
    #[error("{path} {reason}")]
    NotFound {
        /// The path given.
        path: PathBuf,
        /// Why it is none: it does not exist, or holds no checkpoint.
        reason: &'static str,
    },
    /// The checkpoint is of other networks or another scenario.
    #[error("checkpoint {path} does not fit: {message}")]
    Incompatible {
        /// The directory.
        path: PathBuf,
        /// What differs.
        message: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Parameters in layout order, then Adam's flat first and second moments.
fn tensors_of(agent: &Agent) -> Vec<Tensor> {
    let vars = agent.vs.variables();
    let params = agent
        .weights_layout()
        .entries
        .iter()
        .map(|(n, _)| vars[n].shallow_clone());
    params
        .chain([agent.adam.m.shallow_clone(), agent.adam.v.shallow_clone()])
        .collect()
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let mut f = File::create(path).map_err(io(path))?;
    f.write_all(bytes).map_err(io(path))?;
    f.sync_all().map_err(io(path))
}

/// Writes `agent` to directory `dir` atomically: nothing at `dir` changes until the new
/// checkpoint is complete and on disk. `extra` is stored as given.
pub fn save(
    agent: &Agent,
    dir: &Path,
    env: &swarm_env::Config,
    extra: serde_json::Map<String, serde_json::Value>,
) -> Result<(), CheckpointError> {
    save_with_files(agent, dir, env, extra, &[])
}

/// [`save`], with the caller's `files` (name, bytes) written into the checkpoint directory
/// as part of the same atomic write (e.g. the learner's actor shards); `extra` is where the
/// caller describes them.
pub fn save_with_files(
    agent: &Agent,
    dir: &Path,
    env: &swarm_env::Config,
    extra: serde_json::Map<String, serde_json::Value>,
    files: &[(&str, &[u8])],
) -> Result<(), CheckpointError> {
    let parent = dir
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(io(parent))?;
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = fs::remove_dir_all(&tmp);
    fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    let written = files
        .iter()
        .try_for_each(|(file, bytes)| write_synced(&tmp.join(file), bytes))
        .and_then(|()| write_into(agent, &tmp, env, extra))
        .and_then(|()| replace(&tmp, dir, parent, &name));
    if written.is_err() {
        // A full disk must not stay full because of this attempt; the previous checkpoint at
        // `dir` (if any) is untouched or already back in place.
        let _ = fs::remove_dir_all(&tmp);
    }
    written
}

/// Writes the tensors and the manifest into the fresh directory `tmp`.
fn write_into(
    agent: &Agent,
    tmp: &Path,
    env: &swarm_env::Config,
    extra: serde_json::Map<String, serde_json::Value>,
) -> Result<(), CheckpointError> {
    let mut bytes = Vec::with_capacity(3 * agent.weights_layout().len() * 4);
    for t in tensors_of(agent) {
        let v: Vec<f32> = Vec::try_from(t.detach().contiguous().view(-1)).expect("f32 tensor");
        for x in v {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    let env_json = serde_json::to_string(env).map_err(|e| CheckpointError::Manifest {
        path: tmp.join(crate::model::MODEL_FILE),
        message: e.to_string(),
    })?;
    let model = crate::model::to_bytes(
        agent,
        crate::model::Part::Whole,
        &[("env".to_string(), env_json)].into(),
    );
    let manifest = Manifest {
        format: CHECKPOINT_FORMAT,
        layout_hash: agent.weights_layout().hash(),
        num_params: agent.weights_layout().len(),
        updates: agent.updates,
        adam_steps: agent.adam.steps,
        rng: agent.rng.clone(),
        mahppo: agent.config.clone(),
        env: env.clone(),
        tensors_crc32: crc32fast::hash(&bytes),
        tensors_len: bytes.len() as u64,
        extra,
        model_crc32: Some(crc32fast::hash(&model)),
    };
    write_synced(&tmp.join(TENSORS), &bytes)?;
    write_synced(&tmp.join(crate::model::MODEL_FILE), &model)?;
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| CheckpointError::Manifest {
        path: tmp.join(MANIFEST),
        message: e.to_string(),
    })?;
    write_synced(&tmp.join(MANIFEST), text.as_bytes())
}

/// Moves the complete checkpoint `tmp` to `dir`: the old one aside, the new one in, then the
/// old one deleted.
fn replace(tmp: &Path, dir: &Path, parent: &Path, name: &str) -> Result<(), CheckpointError> {
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    let had_old = dir.exists();
    if had_old {
        fs::rename(dir, &old).map_err(io(dir))?;
    }
    if let Err(e) = fs::rename(tmp, dir) {
        if had_old {
            let _ = fs::rename(&old, dir);
        }
        return Err(io(dir)(e));
    }
    File::open(parent)
        .and_then(|d| d.sync_all())
        .map_err(io(parent))?;
    if had_old {
        fs::remove_dir_all(&old).map_err(io(&old))?;
    }
    Ok(())
}

/// Reads the manifest of the checkpoint in `dir`.
pub fn read_manifest(dir: &Path) -> Result<Manifest, CheckpointError> {
    let path = dir.join(MANIFEST);
    let text = fs::read_to_string(&path).map_err(io(&path))?;
    let bad = |e: serde_json::Error| CheckpointError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    };
    let mut value: serde_json::Value = serde_json::from_str(&text).map_err(bad)?;
    // A checkpoint written before `acceleration_energy` existed was trained under the only
    // reading there was then, "tangential"; reading it as today's default would resume it
    // silently under another energy model (SPEC §5, revised).
    if let Some(env) = value.get_mut("env").and_then(|e| e.as_object_mut()) {
        env.entry("acceleration_energy")
            .or_insert_with(|| serde_json::Value::from("tangential"));
    }
    if let Some(mahppo) = value.get_mut("mahppo") {
        strip_retired(mahppo).map_err(|e| CheckpointError::Manifest {
            path: path.clone(),
            message: e.to_string(),
        })?;
    }
    let manifest: Manifest = serde_json::from_value(value).map_err(bad)?;
    if manifest.format != CHECKPOINT_FORMAT {
        return Err(CheckpointError::Incompatible {
            path: dir.to_path_buf(),
            message: format!(
                "format {} (this build reads {CHECKPOINT_FORMAT})",
                manifest.format
            ),
        });
    }
    Ok(manifest)
}

/// Drops from a `[mahppo]` object read back (a checkpoint's manifest, an exported policy) the
/// retired fields that name the behaviour that remained; any other retired option is an error
/// naming it ([`crate::config::retired`]).
pub fn strip_retired(
    mahppo: &mut serde_json::Value,
) -> Result<(), crate::config::MahppoConfigError> {
    if let Some(fields) = mahppo.as_object_mut() {
        let dropped =
            crate::config::retired::to_drop(fields.iter().map(|(k, v)| (k.as_str(), v.as_str())))?;
        for field in dropped {
            fields.remove(&field);
        }
    }
    Ok(())
}

/// Loads the checkpoint in `dir` into `agent`, which must have the same networks; returns the
/// manifest (for the configs and the caller's `extra`).
pub fn load(agent: &mut Agent, dir: &Path) -> Result<Manifest, CheckpointError> {
    let manifest = read_manifest(dir)?;
    let layout = agent.weights_layout();
    if manifest.layout_hash != layout.hash() || manifest.num_params != layout.len() {
        return Err(CheckpointError::Incompatible {
            path: dir.to_path_buf(),
            message: format!(
                "networks with layout {:#018x} ({} parameters), this agent's are {:#018x} ({})",
                manifest.layout_hash,
                manifest.num_params,
                layout.hash(),
                layout.len()
            ),
        });
    }
    let path = dir.join(TENSORS);
    let bytes = fs::read(&path).map_err(io(&path))?;
    let expected_len = 3 * layout.len() * 4;
    if bytes.len() as u64 != manifest.tensors_len || bytes.len() != expected_len {
        return Err(CheckpointError::Corrupt {
            path,
            message: format!(
                "{} bytes, expected {expected_len} (truncated?)",
                bytes.len()
            ),
        });
    }
    let crc = crc32fast::hash(&bytes);
    if crc != manifest.tensors_crc32 {
        return Err(CheckpointError::Corrupt {
            path,
            message: format!(
                "checksum {crc:#010x}, manifest says {:#010x}",
                manifest.tensors_crc32
            ),
        });
    }
    let values: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut offset = 0;
    tch::no_grad(|| {
        for mut t in tensors_of(agent) {
            let n = t.numel();
            t.copy_(&Tensor::from_slice(&values[offset..offset + n]).view_as(&t));
            offset += n;
        }
    });
    agent.updates = manifest.updates;
    agent.adam.steps = manifest.adam_steps;
    agent.rng = manifest.rng.clone();
    Ok(manifest)
}

/// Checkpoint directories `update-*` under `dir` (a run's `checkpoints/`), oldest first; none
/// if `dir` does not exist.
pub fn list(dir: &Path) -> Result<Vec<PathBuf>, CheckpointError> {
    let mut all: Vec<PathBuf> = match fs::read_dir(dir) {
        Ok(entries) => entries
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("update-"))
                    && p.join(MANIFEST).is_file()
            })
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(io(dir)(e)),
    };
    all.sort();
    Ok(all)
}

/// The checkpoint `path` names: a checkpoint directory itself, or a run directory (its newest
/// checkpoint under `checkpoints/`).
pub fn resolve(path: &Path) -> Result<PathBuf, CheckpointError> {
    if path.join(MANIFEST).is_file() {
        return Ok(path.to_path_buf());
    }
    if !path.exists() {
        return Err(CheckpointError::NotFound {
            path: path.to_path_buf(),
            reason: "does not exist",
        });
    }
    list(&path.join("checkpoints"))?
        .pop()
        .ok_or_else(|| CheckpointError::NotFound {
            path: path.to_path_buf(),
            reason: "is neither a checkpoint (no checkpoint.json) nor a run directory with checkpoints/update-*",
        })
}

/// Whether `dir` is a training run's directory (it has `checkpoints/`, `metrics.csv` or the
/// learner's `run.lock`): only the learner that owns it writes there.
pub fn is_run_dir(dir: &Path) -> bool {
    dir.join("checkpoints").is_dir()
        || dir.join("metrics.csv").is_file()
        || dir.join("run.lock").is_file()
}

/// The run directory a checkpoint belongs to (`RUN/checkpoints/update-N` → `RUN`).
pub fn run_dir_of(checkpoint: &Path) -> Option<PathBuf> {
    let parent = checkpoint.parent()?;
    (parent.file_name()? == "checkpoints").then(|| parent.parent().map(Path::to_path_buf))?
}
