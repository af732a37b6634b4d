//! The networks as a [safetensors](https://huggingface.co/docs/safetensors) file that PyTorch
//! (or any safetensors reader) opens without swarmrl: every checkpoint holds one
//! (`model.safetensors`, actor and critic), and a deployable policy is the actor alone.
//!
//! Tensors keep the names of the var store (`actor.trunk.l0.weight`, ...). Each layer is a
//! *group* of G independent linear layers run as one batched matmul: weight `[G, in, out]`
//! (note: transposed against `torch.nn.Linear`), bias `[G, 1, out]`, so a layer is
//! `torch.baddbmm(bias, x, weight)` on `x: [G, B, in]`. The metadata key `swarmrl` holds a
//! JSON [`ModelMeta`]: the sizes, the activation and the layout (names and shapes, in order)
//! needed to rebuild the forward pass ([`network::Actor::forward`](crate::network::Actor)).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::config::{Activation, Algo, AssignmentHead, BranchInput, LogStd, Network};
use crate::ppo::Agent;

/// The file name of the model inside a checkpoint directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// The metadata key of [`ModelMeta`].
pub const META_KEY: &str = "swarmrl";
/// Version of [`ModelMeta`].
pub const MODEL_FORMAT: u32 = 1;

/// Which networks a model file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// Actor and critic (a checkpoint's).
    Whole,
    /// The actor only (a deployable policy).
    Actor,
}

fn is_per_uav(network: &Network) -> bool {
    *network == Network::PerUav
}

/// What a reader needs besides the tensors to run the actor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// [`MODEL_FORMAT`].
    pub format: u32,
    /// `mahppo`, `hppo` or `exploration`.
    pub algo: Algo,
    /// G, actor networks (M for MAHPPO-AM, 1 for HPPO).
    pub groups: i64,
    /// UAVs each actor network decides for (1 for MAHPPO-AM, M for HPPO).
    pub agents_per_group: i64,
    /// N, assignment heads per UAV.
    pub num_subcarriers: i64,
    /// K + 1 options per assignment head (option K is idle).
    pub options: i64,
    /// D, the observation length.
    pub observation_len: i64,
    /// C = (N + 1) + 3 raw Gaussian values per UAV: power shares, speed, azimuth, polar.
    pub continuous_len: i64,
    /// Hidden activation after every trunk and branch layer.
    pub activation: Activation,
    /// Trunk layers (`actor.trunk.l{i}`).
    pub trunk_layers: usize,
    /// Units of each of the five branches (`actor.branches.l0` has 5 × this, split in order
    /// assignment, power, speed, azimuth, polar).
    pub branch_width: i64,
    /// State-independent `actor.log_std`, or `actor.<branch>_log_std` heads.
    pub log_std: LogStd,
    /// `indexed`: `actor.assignment` gives the logits; `pointer`: `actor.assignment_*`
    /// score each GU from its features ([`network`](crate::network)'s `PointerHead`). Files
    /// without the key are `indexed`.
    #[serde(default)]
    pub assignment_head: AssignmentHead,
    /// `trunk`: the branches read the trunk's output; `gu_attention`: also
    /// `actor.attention_*`'s summary of the GUs ([`network`](crate::network)'s `GuAttention`),
    /// so `actor.branches.l0` is wider. Files without the key are `trunk`.
    #[serde(default)]
    pub branch_input: BranchInput,
    /// `per_uav` (files without the key), or `entity`: one actor for every UAV over its
    /// own view ([`entity`](crate::entity)), so the tensors fit any M and K; then
    /// `groups` is 1, `agents_per_group` the M it was exported at, and the trunk and
    /// branches are the entity encoder's, not the per-UAV actor's.
    #[serde(default, skip_serializing_if = "is_per_uav")]
    pub network: Network,
    /// Whether the critic's tensors are in the file.
    pub has_critic: bool,
    /// (name, shape) of every tensor, in the order of the networks' flat weights.
    pub layout: Vec<(String, Vec<i64>)>,
}

/// A model file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Reading or writing failed.
    #[error("model {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Not a model file of this format.
    #[error("model {path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The metadata of `agent`'s networks restricted to `part`.
pub fn meta(agent: &Agent, part: Part) -> ModelMeta {
    let config = agent.config();
    let layout = agent.nets().layout;
    let (groups, agents_per_group) = match (config.network, config.algo) {
        (Network::Entity, _) | (_, Algo::Hppo) => (1, layout.num_uavs),
        (Network::PerUav, Algo::Mahppo | Algo::Exploration) => (layout.num_uavs, 1),
    };
    ModelMeta {
        format: MODEL_FORMAT,
        algo: config.algo,
        groups,
        agents_per_group,
        num_subcarriers: layout.num_subcarriers,
        options: layout.options(),
        observation_len: layout.observation_len,
        continuous_len: layout.continuous_len(),
        activation: config.activation,
        trunk_layers: config.actor_trunk.len(),
        branch_width: config.branch_width,
        log_std: config.log_std,
        assignment_head: config.assignment_head,
        branch_input: config.branch_input,
        network: config.network,
        has_critic: part == Part::Whole,
        layout: agent
            .weights_layout()
            .entries
            .iter()
            .filter(|(name, _)| part == Part::Whole || name.starts_with("actor."))
            .cloned()
            .collect(),
    }
}

/// `agent`'s networks (`part` of them) as safetensors bytes, with [`ModelMeta`] and the
/// given extra metadata entries.
pub fn to_bytes(agent: &Agent, part: Part, extra: &BTreeMap<String, String>) -> Vec<u8> {
    let meta = meta(agent, part);
    let vars = agent.vs.variables();
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = meta
        .layout
        .iter()
        .map(|(name, shape)| {
            let values: Vec<f32> =
                Vec::try_from(vars[name].detach().contiguous().view(-1)).expect("an f32 parameter");
            let bytes = values.iter().flat_map(|x| x.to_le_bytes()).collect();
            (
                name.clone(),
                shape.iter().map(|&d| d as usize).collect(),
                bytes,
            )
        })
        .collect();
    let views = data.iter().map(|(name, shape, bytes)| {
        let view = TensorView::new(Dtype::F32, shape.clone(), bytes)
            .expect("shape and byte length agree by construction");
        (name.as_str(), view)
    });
    let mut metadata: HashMap<String, String> =
        extra.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    metadata.insert(
        META_KEY.to_string(),
        serde_json::to_string(&meta).expect("ModelMeta serialises"),
    );
    safetensors::tensor::serialize(views, &Some(metadata))
        .expect("f32 tensors with consistent shapes serialise")
}

/// A model file read back: its metadata and its tensors (shape, values) by name.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// The [`ModelMeta`].
    pub meta: ModelMeta,
    /// Every metadata entry, [`META_KEY`] included.
    pub metadata: BTreeMap<String, String>,
    /// Tensors by name: shape and values.
    pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
}

/// Reads a model file, checking that it is one of [`MODEL_FORMAT`] and that its tensors are
/// the ones its layout lists.
pub fn read(path: &Path) -> Result<Model, ModelError> {
    let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |message: String| ModelError::Format {
        path: path.to_path_buf(),
        message,
    };
    let (_, header) = SafeTensors::read_metadata(&bytes)
        .map_err(|e| bad(format!("not a safetensors file ({e:?})")))?;
    let metadata: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let meta_text = metadata
        .get(META_KEY)
        .ok_or_else(|| bad(format!("no `{META_KEY}` metadata (not written by swarmrl)")))?;
    let meta: ModelMeta =
        serde_json::from_str(meta_text).map_err(|e| bad(format!("metadata `{META_KEY}`: {e}")))?;
    if meta.format != MODEL_FORMAT {
        return Err(bad(format!(
            "format {} (this build reads {MODEL_FORMAT})",
            meta.format
        )));
    }
    let file = SafeTensors::deserialize(&bytes)
        .map_err(|e| bad(format!("not a safetensors file ({e:?})")))?;
    let mut tensors = BTreeMap::new();
    for (name, shape) in &meta.layout {
        let view = file
            .tensor(name)
            .map_err(|_| bad(format!("tensor `{name}` of the layout is missing")))?;
        let expected: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
        if view.dtype() != Dtype::F32 || view.shape() != expected.as_slice() {
            return Err(bad(format!(
                "tensor `{name}` is {:?} {:?}, the layout says F32 {expected:?}",
                view.dtype(),
                view.shape()
            )));
        }
        let values = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        tensors.insert(name.clone(), (expected, values));
    }
    if file.names().len() != meta.layout.len() {
        return Err(bad(format!(
            "{} tensors, the layout lists {}",
            file.names().len(),
            meta.layout.len()
        )));
    }
    Ok(Model {
        meta,
        metadata,
        tensors,
    })
}

impl Model {
    /// Loads the file's actor into `agent` (an actor-only policy or a whole model), leaving
    /// every tensor the file lacks as it is; only critic tensors may be missing. The agent
    /// must have been built with the hyperparameters the file was written from.
    pub fn load_actor(&self, agent: &mut Agent, path: &Path) -> Result<(), ModelError> {
        let bad = |message: String| ModelError::Format {
            path: path.to_path_buf(),
            message,
        };
        let current = agent.export_weights();
        let mut flat = Vec::with_capacity(current.len());
        for (name, shape) in &agent.weights_layout().entries {
            let n = shape.iter().product::<i64>() as usize;
            match self.tensors.get(name) {
                Some((s, values)) if s.iter().map(|&d| d as i64).eq(shape.iter().copied()) => {
                    flat.extend_from_slice(values)
                }
                Some((s, _)) => {
                    return Err(bad(format!(
                        "tensor `{name}` is {s:?}, these networks have {shape:?} (trained with \
                         other hyperparameters?)"
                    )))
                }
                None if name.starts_with("critic.") => {
                    flat.extend_from_slice(&current[flat.len()..flat.len() + n])
                }
                None => return Err(bad(format!("tensor `{name}` of the actor is missing"))),
            }
        }
        let hash = agent.weights_layout().hash();
        agent
            .import_weights(hash, &flat)
            .map_err(|e| bad(e.to_string()))
    }

    /// The parameters as the flat buffer of `agent`'s weights layout (for
    /// [`Agent::import_weights`]); `None` if the file lacks a tensor the agent has (an
    /// actor-only file, or other networks).
    pub fn flat_weights(&self, agent: &Agent) -> Option<Vec<f32>> {
        let mut flat = Vec::with_capacity(agent.weights_layout().len());
        for (name, shape) in &agent.weights_layout().entries {
            let (s, values) = self.tensors.get(name)?;
            if s.iter().map(|&d| d as i64).ne(shape.iter().copied()) {
                return None;
            }
            flat.extend_from_slice(values);
        }
        Some(flat)
    }
}
