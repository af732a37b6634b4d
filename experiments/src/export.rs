//! A deployable policy: the actor networks of a checkpoint as safetensors
//! (`policy.safetensors`, the [`mahppo::model`] format without the critic) and `policy.json`,
//! what an onboard computer needs around them: the observation layout (SPEC §6), how each
//! output becomes an action (SPEC §2, §4, the mask of eq. 33) and a check vector (one
//! observation and the outputs it must produce) to test a port of the forward pass against.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mahppo::model::{self, Part};
use mahppo::ppo::Agent;
use serde::Serialize;
use swarm_env::observation::ObservationLayout;
use tch::Tensor;

use crate::ExperimentError;

/// The file names an export writes.
pub const POLICY_FILE: &str = "policy.safetensors";
/// See [`POLICY_FILE`].
pub const POLICY_JSON: &str = "policy.json";
/// Version of `policy.json`.
pub const POLICY_FORMAT: u32 = 1;

/// One block of the observation vector.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObservationBlock {
    /// What the entries are.
    pub name: &'static str,
    /// First index.
    pub offset: usize,
    /// Entries.
    pub len: usize,
    /// How each entry is computed.
    pub meaning: String,
}

/// How one raw Gaussian output of a UAV becomes part of its action.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContinuousOutput {
    /// Index into the UAV's C means.
    pub index: usize,
    /// The action it sets.
    pub name: String,
    /// The squash from the raw value x to the physical value.
    pub squash: String,
}

/// `policy.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PolicyJson {
    /// [`POLICY_FORMAT`].
    pub format: u32,
    /// The checkpoint exported.
    pub checkpoint: PathBuf,
    /// Updates the policy was trained for.
    pub updates: u64,
    /// Algorithm and network sizes ([`model::ModelMeta`], also in the safetensors metadata).
    pub model: model::ModelMeta,
    /// The scenario the policy was trained on (Table 1 names, SI units).
    pub env: swarm_env::Config,
    /// The hyperparameters it was trained with (how the outputs become actions: azimuth,
    /// squash, hold-back), so `eval --policy DIR` rebuilds it.
    pub mahppo: mahppo::MahppoConfig,
    /// The observation, block by block.
    pub observation: Vec<ObservationBlock>,
    /// Whether no weight's shape depends on M or K (`network = "entity"`): the policy flies
    /// other swarm sizes with the same N and observation layout (`eval --config`). Written
    /// only when true.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub size_free: bool,
    /// What the five branches read.
    pub branches: String,
    /// How the assignment logits `[M, N, K + 1]` become assignments.
    pub assignment: String,
    /// How the means `[M, C]` become powers, speed and heading.
    pub continuous: Vec<ContinuousOutput>,
    /// The deterministic action (what a deployed swarm flies).
    pub deterministic_action: String,
    /// One observation (the first of the evaluation episode with seed 0) and the outputs the
    /// actor gives for it: logits `[M, N, K + 1]`, means `[M, C]`, log-stds `[M, C]`, flat.
    pub check: CheckVector,
}

/// An input and the outputs a correct forward pass produces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckVector {
    /// `[D]`.
    pub observation: Vec<f32>,
    /// `[M · N · (K + 1)]`.
    pub logits: Vec<f32>,
    /// `[M · C]`.
    pub means: Vec<f32>,
    /// `[M · C]`.
    pub log_std: Vec<f32>,
}

fn observation_blocks(env: &swarm_env::Config) -> Vec<ObservationBlock> {
    let l = ObservationLayout::new(env);
    let (k, m) = (l.num_users, l.num_uavs);
    let mut blocks = vec![
        ObservationBlock {
            name: "gu_positions",
            offset: l.user(0),
            len: 2 * k,
            meaning: format!("GU k at 2k: x / {} m, y / {} m", env.area_x_m, env.area_y_m),
        },
        ObservationBlock {
            name: "uav_positions",
            offset: l.uav_position(0),
            len: 3 * m,
            meaning: format!(
                "UAV m at 3m: x / {} m, y / {} m, h / {} m",
                env.area_x_m, env.area_y_m, env.ceiling_m
            ),
        },
        ObservationBlock {
            name: "uav_velocities",
            offset: l.uav_velocity(0),
            len: 3 * m,
            meaning: format!(
                "UAV m at 3m: realised v_x, v_y, v_z of the last slot / {} m/s",
                env.v_max_mps
            ),
        },
        ObservationBlock {
            name: "time",
            offset: l.time(),
            len: 1,
            meaning: format!("slots elapsed in the episode / {}", env.slots_per_episode),
        },
    ];
    if l.extras {
        blocks.push(ObservationBlock {
            name: "served_shares",
            offset: l.served_share(0),
            len: k,
            meaning: "GU k: its cumulative rate over the largest GU's (all 0 before any)".into(),
        });
        blocks.push(ObservationBlock {
            name: "distances",
            offset: l.distance(0, 0),
            len: m * k,
            meaning: format!(
                "UAV m, GU k at m·K + k: 3D distance / {:.3} m (the area's diagonal)",
                env.area_x_m.hypot(env.area_y_m)
            ),
        });
    }
    blocks
}

fn continuous_outputs(
    env: &swarm_env::Config,
    config: &mahppo::MahppoConfig,
) -> Vec<ContinuousOutput> {
    mahppo::continuous::ContinuousMap::new(env, config)
        .describe(env.num_subcarriers)
        .into_iter()
        .enumerate()
        .map(|(index, (name, squash))| ContinuousOutput {
            index,
            name,
            squash,
        })
        .collect()
}

/// The actor's outputs for one observation, flat.
fn check_vector(agent: &Agent, env: &swarm_env::Config) -> Result<CheckVector, ExperimentError> {
    let mut sim = swarm_env::SwarmEnv::new(env.clone())?;
    let observation: Vec<f32> = sim.reset(0).iter().map(|&x| x as f32).collect();
    let obs = Tensor::from_slice(&observation).view([1, -1]);
    let (logits, means, log_std) = tch::no_grad(|| agent.nets().policy(&obs));
    let flat =
        |t: Tensor| -> Vec<f32> { Vec::try_from(t.contiguous().view(-1)).expect("f32 outputs") };
    Ok(CheckVector {
        observation,
        logits: flat(logits),
        means: flat(means),
        log_std: flat(log_std),
    })
}

/// Writes the deployable policy of `checkpoint` (a checkpoint or run directory) into `out`;
/// returns what `policy.json` holds.
pub fn export(checkpoint: &Path, out: &Path) -> Result<PolicyJson, ExperimentError> {
    crate::check_output_dir(out)?;
    let dir = mahppo::checkpoint::resolve(checkpoint)?;
    let manifest = mahppo::checkpoint::read_manifest(&dir)?;
    let env = manifest.env.clone();
    let mut agent = Agent::new(&env, manifest.mahppo.clone())?;
    mahppo::checkpoint::load(&mut agent, &dir)?;
    let n = env.num_subcarriers;
    let json = PolicyJson {
        format: POLICY_FORMAT,
        checkpoint: dir.clone(),
        updates: agent.updates(),
        model: model::meta(&agent, Part::Actor),
        env: env.clone(),
        mahppo: manifest.mahppo.clone(),
        observation: observation_blocks(&env),
        size_free: agent.nets().is_size_free(),
        branches: agent.nets().branch_input_description().into(),
        assignment: format!(
            "For UAV m = 0..M-1, then subcarrier n = 0..{}: option k < K serves GU k on that \
             subcarrier, option K idles it. A GU chosen by an earlier (m, n) is not allowed \
             (eq. 33: each GU on at most one subcarrier of one UAV){}; idle always is. \
             Deterministic: the allowed option with the largest logit. Logits: {}.",
            n - 1,
            match manifest.mahppo.hold_back_margin {
                None => String::new(),
                Some(margin) => format!(
                    ", nor, for the whole slot, a GU whose served share (observation extras) \
                     exceeds (1 + {margin}) times the mean of the K served shares"
                ),
            },
            agent.nets().assignment_logits_description(),
        ),
        continuous: continuous_outputs(&env, &manifest.mahppo),
        deterministic_action: "assignments as above; every continuous value from its mean \
             (the log-stds matter only for sampling), squashed as listed"
            .into(),
        check: check_vector(&agent, &env)?,
    };
    std::fs::create_dir_all(out).map_err(ExperimentError::io(out))?;
    let env_json = serde_json::to_string(&env).expect("a Config serialises");
    let bytes = model::to_bytes(
        &agent,
        Part::Actor,
        &BTreeMap::from([("env".into(), env_json)]),
    );
    write_atomic(&out.join(POLICY_FILE), &bytes)?;
    let text = serde_json::to_string_pretty(&json).expect("PolicyJson serialises");
    write_atomic(&out.join(POLICY_JSON), text.as_bytes())?;
    Ok(json)
}

/// Whether `dir` holds an exported policy ([`POLICY_JSON`] and [`POLICY_FILE`]).
pub fn is_export(dir: &Path) -> bool {
    dir.join(POLICY_JSON).is_file() && dir.join(POLICY_FILE).is_file()
}

/// An exported policy read back: the scenario and hyperparameters it was trained with and
/// its actor's tensors.
#[derive(Debug)]
pub struct Exported {
    /// The scenario it was trained on.
    pub env: swarm_env::Config,
    /// Its hyperparameters.
    pub mahppo: mahppo::MahppoConfig,
    model: model::Model,
    file: PathBuf,
}

impl Exported {
    /// Reads `dir`'s policy.json and policy.safetensors.
    pub fn read(dir: &Path) -> Result<Self, ExperimentError> {
        let path = dir.join(POLICY_JSON);
        let text = std::fs::read_to_string(&path).map_err(ExperimentError::io(&path))?;
        let malformed = |message: String| ExperimentError::Malformed {
            path: path.clone(),
            message,
        };
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| malformed(e.to_string()))?;
        if json["format"].as_u64() != Some(u64::from(POLICY_FORMAT)) {
            return Err(malformed(format!(
                "`format` is {}, this build reads {POLICY_FORMAT}",
                json["format"]
            )));
        }
        let env = serde_json::from_value(json["env"].clone())
            .map_err(|e| malformed(format!("`env`: {e}")))?;
        let mut mahppo = json["mahppo"].clone();
        mahppo::checkpoint::strip_retired(&mut mahppo)
            .map_err(|e| malformed(format!("`mahppo`: {e}")))?;
        let mahppo = serde_json::from_value(mahppo).map_err(|e| {
            malformed(format!(
                "`mahppo`: {e} (exported before policies carried their hyperparameters? \
                 export the checkpoint again)"
            ))
        })?;
        let file = dir.join(POLICY_FILE);
        let model = model::read(&file).map_err(|e| ExperimentError::Malformed {
            path: file.clone(),
            message: e.to_string(),
        })?;
        Ok(Self {
            env,
            mahppo,
            model,
            file,
        })
    }

    /// The policy as an agent on `env` with `mahppo` (its own, or with another hold-back
    /// margin); the critic is untrained (only the actor is exported).
    pub fn agent(
        &self,
        env: &swarm_env::Config,
        mahppo: mahppo::MahppoConfig,
    ) -> Result<Agent, ExperimentError> {
        let mut agent = Agent::new(env, mahppo)?;
        self.model
            .load_actor(&mut agent, &self.file)
            .map_err(|e| ExperimentError::Malformed {
                path: self.file.clone(),
                message: e.to_string(),
            })?;
        Ok(agent)
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ExperimentError> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(ExperimentError::io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(ExperimentError::io(path))
}
