//! All hyperparameters of MAHPPO-AM in one struct (SPEC §7, the paper's Table 1), with the
//! paper's symbols in the doc comments. Derived values are methods, computed in one place.

use serde::{Deserialize, Serialize};

pub mod memory;
pub mod retired;

/// Which algorithm trains (SPEC §7, Sec. IV).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    /// One actor per UAV, per-agent clipped ratio, action masking (the paper's method).
    Mahppo,
    /// One shared actor outputs every UAV's action; one ratio on the joint action.
    Hppo,
    /// The MAHPPO-AM networks collecting experience with no gradient step.
    Exploration,
}

impl Algo {
    /// The name used in configuration files and reports (`mahppo`, `hppo`, `exploration`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Mahppo => "mahppo",
            Self::Hppo => "hppo",
            Self::Exploration => "exploration",
        }
    }
}

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// tanh (default, as CleanRL's continuous PPO).
    Tanh,
    /// ReLU.
    Relu,
}

/// How the Gaussian branches get their standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogStd {
    /// A learned vector per branch, independent of the state (default).
    StateIndependent,
    /// A second linear head on each branch.
    StateDependent,
}

/// What the critic regresses on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticTarget {
    /// Discounted return-to-go, bootstrapped at a truncation (eq. 35, the paper's).
    MonteCarlo,
    /// GAE(λ) return, advantage + value (standard practice beyond the paper; default).
    Gae,
}

/// How the weights start (beyond the paper, which does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// PyTorch's `nn.Linear` default: weights and biases uniform in ±1/√fan_in (default).
    Uniform,
    /// CleanRL's: orthogonal weights with gain √2 in hidden layers, 0.01 on the policy heads
    /// and 1 on the critic's output; biases 0.
    Orthogonal,
}

/// How an actor's assignment logits are computed from its branch (SPEC §7 leaves the head
/// to the implementation; the paper's figure shows one linear output per option).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AssignmentHead {
    #[default]
    /// One linear output per (subcarrier, GU) from the assignment branch (default): option k
    /// is GU k by index, so the network must learn from raw coordinates which GU is near.
    Indexed,
    /// A pointer-style head (beyond the paper): every GU's logit comes from the same small
    /// network of that GU's features (its position, its offsets from each UAV and, with
    /// `env.observation_extras`, its served share and distances) and the agent's branch, so
    /// what is learned for one GU holds for every GU in its situation (two GUs with the same
    /// features get the same logit, whatever their indices); idle keeps its own linear
    /// output. Same mask and log-probabilities as the indexed head.
    Pointer,
}

/// Which networks act and judge (issue 41).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Network {
    #[default]
    /// One actor per UAV over the whole swarm's observation and a critic on it (default,
    /// SPEC §7): every weight shape is tied to the scenario's M and K.
    PerUav,
    /// One actor shared by every UAV, each acting from its own view (itself, the other UAVs
    /// and the GUs as sets, pooled by deep sets and attention), with a set critic
    /// (`mahppo::entity`): no weight shape depends on M or K (N stays fixed), so a policy
    /// trained at one swarm size flies another. Scores GUs pointer-style and reads an
    /// attention summary of them: needs `assignment_head = "pointer"` and `branch_input =
    /// "gu_attention"`, and a state-independent log-std.
    Entity,
}

/// Whether the networks are the paper's per-UAV ones (serde's `skip_serializing_if`).
fn is_per_uav(network: &Network) -> bool {
    *network == Network::PerUav
}

/// Whether a count is zero (serde's `skip_serializing_if`).
fn is_zero(value: &usize) -> bool {
    *value == 0
}

/// What an actor's five branches read (SPEC §7: the trunk's output).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BranchInput {
    #[default]
    /// The trunk's output (default, the paper's).
    Trunk,
    /// The trunk's output and an attention summary of the GUs (beyond the paper): every GU
    /// gets an embedding from the pointer head's per-GU features (its position, its offsets
    /// from each UAV, own UAV first, and with `env.observation_extras` its served share and
    /// distances); a query from the trunk's output weighs them (softmax over the GUs) and
    /// their weighted sum joins the trunk's output. So the motion branches read, in the UAV's
    /// own frame, where the GUs it attends to are, whatever their indices. Sampling, mask and
    /// log-probabilities are unchanged.
    GuAttention,
}

/// How the raw Gaussian azimuth sample x becomes θ ∈ [0, 2π).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Azimuth {
    /// θ = 2π σ(x) (default): the circle mapped onto an interval, so headings near 0 need a
    /// saturated mean and turning round is a jump.
    Sigmoid,
    /// A turn from the bearing to the GUs the UAV serves (beyond the paper): θ = β + π (2σ(x)
    /// − 1) mod 2π, β the horizontal bearing from the UAV to the centroid of the GUs its
    /// subcarriers are assigned in the same action (to its nearest GU when it serves none;
    /// 0 when it is right above that point), from the positions in the observation. The mode
    /// of an untrained policy flies to its users; circling them is one constant action (a
    /// quarter turn). The raw sample and its log-probability are unchanged.
    TowardServed,
}

/// How raw Gaussian samples are squashed into their physical ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Squash {
    /// Sigmoid and softmax (default): a range's ends are reached only asymptotically.
    Sigmoid,
    /// Clipped Gaussians scaled linearly, as much hybrid-PPO code does: u = clip((x + 1)/2,
    /// 0, 1) per value; powers p_max · u_n, scaled down to p_max when their sum exceeds it.
    /// A reading of the paper (issue 12), not a recommendation.
    Clip,
}

/// A reference policy the actors imitate before the first PPO update (beyond the paper).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Imitation {
    #[default]
    /// None: PPO starts from the initial weights (default, the paper's).
    None,
    /// Behaviour cloning of `heuristic-loiter` (the heuristic that circles its centroid): the
    /// learner records `imitation_episodes` episodes of it and fits the actors to its actions
    /// (cross-entropy on the assignments and power shares, squared error on speed and polar
    /// angle, 1 − cos on the azimuth: the policy's *mode* is fitted, its standard deviations
    /// are left as initialised so PPO still explores) and the critic to its discounted
    /// returns, for `imitation_epochs` passes. Only at a fresh start, never on `--resume`.
    HeuristicLoiter,
}

/// How the learning rate moves over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// The same for every update (default, the paper's).
    Constant,
    /// Linear decay to 0 over the E_p episodes (beyond the paper; CleanRL's `anneal_lr`):
    /// rate · (1 − episodes done / E_p).
    Linear,
}

/// MAHPPO-AM hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MahppoConfig {
    /// Algorithm; default `mahppo`.
    pub algo: Algo,
    /// Shared trunk widths of each actor; default [256, 128].
    pub actor_trunk: Vec<i64>,
    /// Width of each of the five branches; default 64.
    pub branch_width: i64,
    /// Critic widths; default [256, 128, 64].
    pub critic_hidden: Vec<i64>,
    /// Hidden activation; default tanh.
    pub activation: Activation,
    /// Gaussian standard deviation parameterisation; default state-independent.
    pub log_std: LogStd,
    /// Initial log standard deviation of every Gaussian; default −0.5.
    pub initial_log_std: f64,
    /// ε, the ratio clip range; default 0.2.
    pub clip_epsilon: f64,
    /// ζ, the entropy bonus; default 0.001.
    pub entropy_coef: f64,
    /// Weight of the critic's MSE in the joint loss; default 0.5.
    pub value_coef: f64,
    /// γ, discount; default 0.95.
    pub gamma: f64,
    /// λ, GAE parameter; default 0.95.
    pub gae_lambda: f64,
    /// M̄, transitions per update buffer; default 2048.
    pub buffer_size: usize,
    /// B, minibatch size; default 256.
    pub minibatch_size: usize,
    /// K̄, reuse of each buffer; default 20 (⌊K̄ M̄ / B⌋ = 160 minibatch steps).
    pub reuse: usize,
    /// Adam learning rate; default 1e-4.
    pub learning_rate: f64,
    /// Adam β1; default 0.9.
    pub adam_beta1: f64,
    /// Adam β2; default 0.999.
    pub adam_beta2: f64,
    /// Adam ε; default 1e-8.
    pub adam_eps: f64,
    /// E_p, training episodes; default 2000.
    pub episodes: usize,
    /// Normalise advantages per minibatch (beyond the paper); default true.
    pub normalize_advantages: bool,
    /// Clip the global gradient norm to this (beyond the paper; 0 = off); default 0.5.
    pub max_grad_norm: f64,
    /// Critic target; default GAE returns.
    pub critic_target: CriticTarget,
    /// Seed of network initialisation and minibatch shuffling; default 0.
    pub seed: u64,
    /// Weight initialisation; default `uniform`.
    pub init: Init,
    /// Azimuth parametrisation; default `sigmoid` (2π σ(x)).
    pub azimuth: Azimuth,
    /// Squashing of the continuous actions; default `sigmoid`.
    pub action_squash: Squash,
    /// Fairness hold-back (beyond the paper); default none. With a margin, every GU whose
    /// served share R̄_k / max R̄ exceeds (1 + margin) × the mean share is masked out of the
    /// slot's assignment before the first head (as heuristic-fair does), and the mask is
    /// stored with the transition, so log-probabilities stay exact. Reads the served shares
    /// from the observation: needs `env.observation_extras = true`.
    pub hold_back_margin: Option<f64>,
    /// Learning-rate schedule; default `constant`.
    pub lr_schedule: LrSchedule,
    /// The networks; default `per_uav` (the paper's). Not written at the default, so every
    /// configuration without it keeps its hash.
    #[serde(skip_serializing_if = "is_per_uav")]
    pub network: Network,
    /// Micro-batches (issue 41): the most UAV–GU pairs (samples × M × K) one forward and
    /// backward pass of the update holds, the minibatch's gradient summed over its
    /// micro-batches of ⌊pairs / (M K)⌋ samples (at least one) before Adam's step; the
    /// critic's values before the update are computed in the same slices. The same update
    /// up to the order of float sums, with tensors that stay in cache at scale: the entity
    /// network's are samples × M × K × d floats. Default 0: every minibatch in one pass, as
    /// also whenever a micro-batch would hold the whole minibatch (the paper's scenario under
    /// deploy/entity.toml), so those runs are bit for bit what they were. Not written at the
    /// default, so every configuration without it keeps its hash.
    #[serde(skip_serializing_if = "is_zero")]
    pub micro_batch_pairs: usize,
    /// Assignment head; default `indexed` (one output per GU index).
    pub assignment_head: AssignmentHead,
    /// What the five branches read; default `trunk`.
    pub branch_input: BranchInput,
    /// A reference policy to imitate before PPO; default `none`.
    pub imitation: Imitation,
    /// Episodes of the reference policy recorded for imitation; default 200.
    pub imitation_episodes: usize,
    /// Passes over the recorded transitions (minibatches of B) per round; default 20.
    pub imitation_epochs: usize,
    /// DAgger rounds after the reference's own episodes: each adds `imitation_episodes`
    /// episodes stepped by the learner's sampled policy and labelled by the reference, then
    /// fits the aggregate again; default 3.
    pub imitation_rounds: usize,
    /// Adam learning rate of imitation; default 1e-3.
    pub imitation_learning_rate: f64,
}

impl Default for MahppoConfig {
    fn default() -> Self {
        Self {
            algo: Algo::Mahppo,
            actor_trunk: vec![256, 128],
            branch_width: 64,
            critic_hidden: vec![256, 128, 64],
            activation: Activation::Tanh,
            log_std: LogStd::StateIndependent,
            initial_log_std: -0.5,
            clip_epsilon: 0.2,
            entropy_coef: 0.001,
            value_coef: 0.5,
            gamma: 0.95,
            gae_lambda: 0.95,
            buffer_size: 2048,
            minibatch_size: 256,
            reuse: 20,
            learning_rate: 1e-4,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_eps: 1e-8,
            episodes: 2000,
            normalize_advantages: true,
            max_grad_norm: 0.5,
            critic_target: CriticTarget::Gae,
            seed: 0,
            init: Init::Uniform,
            azimuth: Azimuth::Sigmoid,
            action_squash: Squash::Sigmoid,
            hold_back_margin: None,
            lr_schedule: LrSchedule::Constant,
            network: Network::PerUav,
            micro_batch_pairs: 0,
            assignment_head: AssignmentHead::Indexed,
            branch_input: BranchInput::Trunk,
            imitation: Imitation::None,
            imitation_episodes: 200,
            imitation_epochs: 20,
            imitation_rounds: 3,
            imitation_learning_rate: 1e-3,
        }
    }
}

/// Widest hidden layer accepted: a 4096 × 4096 layer is 16.8 M weights, 268 MB with its
/// gradient and Adam moments; wider ones are surely typos (and would fail inside libtorch).
pub const MAX_WIDTH: i64 = 4096;
/// Most hidden layers per network.
pub const MAX_LAYERS: usize = 16;
/// Largest update buffer M̄ accepted: about 1.4 GB of transitions in the paper's scenario
/// (≈ 340 bytes each), several times that in the update's tensors.
pub const MAX_BUFFER: usize = 1 << 22;
/// Largest K̄ (each transition used this many times per update).
pub const MAX_REUSE: usize = 1000;
/// Most training episodes E_p.
pub const MAX_EPISODES: usize = 100_000_000;

/// Most reference episodes recorded for imitation (each is T transitions held in memory).
pub const MAX_IMITATION_EPISODES: usize = 100_000;

/// Most DAgger rounds of imitation (each refits on all the slots gathered so far).
pub const MAX_IMITATION_ROUNDS: usize = 100;

/// A hyperparameter that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("mahppo config field `{field}`: {message}")]
pub struct MahppoConfigError {
    /// The field.
    pub field: &'static str,
    /// What is wrong.
    pub message: String,
}

impl MahppoConfig {
    /// ⌊K̄ M̄ / B⌋, minibatch steps per buffer (160 by default).
    pub fn minibatch_steps(&self) -> usize {
        self.minibatch_plan(self.buffer_size).1
    }

    /// The Adam learning rate of an update taken after `episodes_done` of the E_p episodes.
    pub fn learning_rate_at(&self, episodes_done: usize) -> f64 {
        match self.lr_schedule {
            LrSchedule::Constant => self.learning_rate,
            LrSchedule::Linear => {
                let left = 1.0 - episodes_done as f64 / self.episodes as f64;
                self.learning_rate * left.max(0.0)
            }
        }
    }

    /// The minibatch size and the number of minibatch steps of an update over `transitions`
    /// (M̄ in the learner; fewer in small tests): B' = min(B, transitions) and ⌊K̄ · transitions
    /// / B'⌋, so every transition is used K̄ times on average. `transitions` must be ≥ 1.
    pub fn minibatch_plan(&self, transitions: usize) -> (usize, usize) {
        let batch = self.minibatch_size.min(transitions);
        (batch, self.reuse * transitions / batch)
    }

    /// Samples per micro-batch of a minibatch of `batch` samples at `pairs` = M · K UAV–GU
    /// pairs: `None` when the minibatch is one pass (`micro_batch_pairs` 0, or a micro-batch
    /// that would hold all of it).
    pub fn micro_batch_rows(&self, batch: usize, pairs: usize) -> Option<usize> {
        if self.micro_batch_pairs == 0 {
            return None;
        }
        let rows = (self.micro_batch_pairs / pairs.max(1)).max(1);
        (rows < batch).then_some(rows)
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), MahppoConfigError> {
        self.validate_networks()?;
        self.validate_coefficients()?;
        self.validate_batches()?;
        self.validate_imitation()
    }

    /// The widths and depths of the networks.
    fn validate_networks(&self) -> Result<(), MahppoConfigError> {
        let bad = |field, message: String| Err(MahppoConfigError { field, message });
        if self.network == Network::Entity {
            let entity = |field, what: &str| {
                bad(
                    field,
                    format!(
                        "network = \"entity\" {what} (deploy/entity.toml has a configuration \
                         for it)"
                    ),
                )
            };
            if self.assignment_head != AssignmentHead::Pointer {
                return entity(
                    "assignment_head",
                    "scores GUs pointer-style: needs assignment_head = \"pointer\"",
                );
            }
            if self.branch_input != BranchInput::GuAttention {
                return entity(
                    "branch_input",
                    "reads an attention summary of the GUs: needs branch_input = \"gu_attention\"",
                );
            }
            if self.log_std != LogStd::StateIndependent {
                return entity(
                    "log_std",
                    "has one log-std per continuous value: needs log_std = \"state_independent\"",
                );
            }
        }
        if self.actor_trunk.is_empty() || self.actor_trunk.iter().any(|&w| w < 1) {
            return bad(
                "actor_trunk",
                format!("needs at least one width ≥ 1, got {:?}", self.actor_trunk),
            );
        }
        if self.critic_hidden.is_empty() || self.critic_hidden.iter().any(|&w| w < 1) {
            return bad(
                "critic_hidden",
                format!("needs at least one width ≥ 1, got {:?}", self.critic_hidden),
            );
        }
        for (field, widths) in [
            ("actor_trunk", &self.actor_trunk),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if widths.len() > MAX_LAYERS || widths.iter().any(|&w| w > MAX_WIDTH) {
                return bad(
                    field,
                    format!(
                        "at most {MAX_LAYERS} layers of at most {MAX_WIDTH} units, got {widths:?}"
                    ),
                );
            }
        }
        if !(1..=MAX_WIDTH).contains(&self.branch_width) {
            return bad(
                "branch_width",
                format!("must be in 1..={MAX_WIDTH}, got {}", self.branch_width),
            );
        }
        Ok(())
    }

    /// The largest sizes, then every coefficient and rate.
    fn validate_coefficients(&self) -> Result<(), MahppoConfigError> {
        let bad = |field, message: String| Err(MahppoConfigError { field, message });
        for (field, value, max) in [
            ("buffer_size", self.buffer_size, MAX_BUFFER),
            ("reuse", self.reuse, MAX_REUSE),
            ("episodes", self.episodes, MAX_EPISODES),
        ] {
            if value > max {
                return bad(field, format!("must be at most {max}, got {value}"));
            }
        }
        for (field, value, lo, hi) in [
            ("clip_epsilon", self.clip_epsilon, 0.0, 1.0),
            ("gamma", self.gamma, 0.0, 1.0),
            ("gae_lambda", self.gae_lambda, 0.0, 1.0),
            ("adam_beta1", self.adam_beta1, 0.0, 1.0),
            ("adam_beta2", self.adam_beta2, 0.0, 1.0),
        ] {
            if !(value.is_finite() && value > lo && value <= hi) {
                return bad(field, format!("must be in ({lo}, {hi}], got {value}"));
            }
        }
        for (field, value) in [
            ("entropy_coef", self.entropy_coef),
            ("value_coef", self.value_coef),
            ("max_grad_norm", self.max_grad_norm),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return bad(field, format!("must be finite and ≥ 0, got {value}"));
            }
        }
        for (field, value) in [
            ("learning_rate", self.learning_rate),
            ("adam_eps", self.adam_eps),
            ("imitation_learning_rate", self.imitation_learning_rate),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return bad(field, format!("must be finite and > 0, got {value}"));
            }
        }
        if !self.initial_log_std.is_finite() {
            return bad(
                "initial_log_std",
                format!("must be finite, got {}", self.initial_log_std),
            );
        }
        Ok(())
    }

    /// The minibatch against the buffer, and the counts that must be ≥ 1.
    fn validate_batches(&self) -> Result<(), MahppoConfigError> {
        let bad = |field, message: String| Err(MahppoConfigError { field, message });
        if self.minibatch_size == 0 || self.minibatch_size > self.buffer_size {
            return bad(
                "minibatch_size",
                format!(
                    "must be in 1..=buffer_size ({}), got {}",
                    self.buffer_size, self.minibatch_size
                ),
            );
        }
        if self.reuse == 0 {
            return bad("reuse", "must be ≥ 1, got 0".into());
        }
        if self.episodes == 0 {
            return bad("episodes", "must be ≥ 1, got 0".into());
        }
        Ok(())
    }

    /// The hold-back and imitation, which exclude each other.
    fn validate_imitation(&self) -> Result<(), MahppoConfigError> {
        let bad = |field, message: String| Err(MahppoConfigError { field, message });
        if let Some(margin) = self.hold_back_margin {
            if !(margin.is_finite() && margin >= 0.0) {
                return bad(
                    "hold_back_margin",
                    format!("must be finite and ≥ 0, got {margin}"),
                );
            }
            if self.imitation != Imitation::None {
                return bad(
                    "hold_back_margin",
                    "imitation labels are recorded without the hold-back mask; use one or \
                     the other"
                        .into(),
                );
            }
        }
        if self.imitation != Imitation::None {
            for (field, value, max) in [
                (
                    "imitation_episodes",
                    self.imitation_episodes,
                    MAX_IMITATION_EPISODES,
                ),
                ("imitation_epochs", self.imitation_epochs, MAX_REUSE),
            ] {
                if !(1..=max).contains(&value) {
                    return bad(
                        field,
                        format!("must be in 1..={max} with imitation on, got {value}"),
                    );
                }
            }
            if self.imitation_rounds > MAX_IMITATION_ROUNDS {
                return bad(
                    "imitation_rounds",
                    format!(
                        "must be at most {MAX_IMITATION_ROUNDS}, got {}",
                        self.imitation_rounds
                    ),
                );
            }
            if self.action_squash != Squash::Sigmoid {
                return bad(
                    "imitation",
                    "fits the policy through its sigmoid and softmax squashing; it needs \
                     action_squash = \"sigmoid\""
                        .into(),
                );
            }
        }

        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{Algo, MahppoConfig};

    #[test]
    fn the_paper_takes_160_minibatch_steps_per_buffer() {
        let c = MahppoConfig::default();
        // ⌊K̄ M̄ / B⌋ = ⌊20 · 2048 / 256⌋ (SPEC §7).
        assert_eq!(c.minibatch_steps(), 160);
        assert_eq!(c.minibatch_plan(2048), (256, 160));
        // A buffer smaller than B is one minibatch, used K̄ times.
        assert_eq!(c.minibatch_plan(100), (100, 20));
        assert_eq!(c.minibatch_plan(300), (256, 23));
    }

    #[test]
    fn micro_batches_split_a_minibatch_by_uav_gu_pairs() {
        let whole = MahppoConfig::default();
        assert_eq!(whole.micro_batch_rows(512, 12_288), None);
        let c = MahppoConfig {
            micro_batch_pairs: 16_384,
            ..MahppoConfig::default()
        };
        // The paper's 3 × 9 pairs: 606 samples a pass hold a minibatch of 512, so one pass.
        assert_eq!(c.micro_batch_rows(512, 27), None);
        // M10 K100: 16 samples; M64 K192: 1 (never none).
        assert_eq!(c.micro_batch_rows(512, 1000), Some(16));
        assert_eq!(c.micro_batch_rows(512, 64 * 192), Some(1));
        assert_eq!(c.micro_batch_rows(512, 100_000), Some(1));
        // Not written at its default, so older configurations keep their hash.
        let written =
            |c: &MahppoConfig| serde_json::to_value(c).unwrap()["micro_batch_pairs"].clone();
        assert_eq!(written(&whole), serde_json::Value::Null);
        assert_eq!(written(&c), 16_384);
    }

    #[test]
    fn the_linear_schedule_decays_to_zero_over_the_episodes() {
        let constant = MahppoConfig::default();
        assert_eq!(constant.learning_rate_at(1500), 1e-4);
        let linear = MahppoConfig {
            lr_schedule: super::LrSchedule::Linear,
            episodes: 2000,
            ..MahppoConfig::default()
        };
        assert_eq!(linear.learning_rate_at(0), 1e-4);
        assert!((linear.learning_rate_at(500) - 0.75e-4).abs() < 1e-18);
        // A run extended past E_p by hand learns no further rather than going negative.
        assert_eq!(linear.learning_rate_at(2500), 0.0);
    }

    #[test]
    fn sizes_beyond_the_bounds_are_named_errors() {
        let field = |c: MahppoConfig| c.validate().unwrap_err().field;
        let huge = MahppoConfig {
            buffer_size: 100_000_000_000,
            ..MahppoConfig::default()
        };
        assert_eq!(field(huge), "buffer_size");
        let wide = MahppoConfig {
            actor_trunk: vec![256, 1 << 30],
            ..MahppoConfig::default()
        };
        assert_eq!(field(wide), "actor_trunk");
        let deep = MahppoConfig {
            critic_hidden: vec![8; 17],
            ..MahppoConfig::default()
        };
        assert_eq!(field(deep), "critic_hidden");
        let branch = MahppoConfig {
            branch_width: 5000,
            ..MahppoConfig::default()
        };
        assert_eq!(field(branch), "branch_width");
        let reuse = MahppoConfig {
            reuse: 1001,
            ..MahppoConfig::default()
        };
        assert_eq!(field(reuse), "reuse");
        let episodes = MahppoConfig {
            episodes: usize::MAX,
            ..MahppoConfig::default()
        };
        assert_eq!(field(episodes), "episodes");
        // At the bounds: accepted.
        let edge = MahppoConfig {
            buffer_size: super::MAX_BUFFER,
            actor_trunk: vec![super::MAX_WIDTH],
            ..MahppoConfig::default()
        };
        edge.validate().unwrap();
    }

    #[test]
    fn imitation_settings_are_checked_only_when_imitation_is_on() {
        let field = |c: MahppoConfig| c.validate().unwrap_err().field;
        let off = MahppoConfig {
            imitation_epochs: 0,
            ..MahppoConfig::default()
        };
        off.validate().unwrap();
        let on = MahppoConfig {
            imitation: super::Imitation::HeuristicLoiter,
            ..MahppoConfig::default()
        };
        on.validate().unwrap();
        let no_epochs = MahppoConfig {
            imitation_epochs: 0,
            ..on.clone()
        };
        assert_eq!(field(no_epochs), "imitation_epochs");
        let no_episodes = MahppoConfig {
            imitation_episodes: 0,
            ..on.clone()
        };
        assert_eq!(field(no_episodes), "imitation_episodes");
        let rounds = MahppoConfig {
            imitation_rounds: 101,
            ..on.clone()
        };
        assert_eq!(field(rounds), "imitation_rounds");
        let clip = MahppoConfig {
            action_squash: super::Squash::Clip,
            ..on.clone()
        };
        assert_eq!(field(clip), "imitation");
        let lr = MahppoConfig {
            imitation_learning_rate: f64::NAN,
            ..on
        };
        assert_eq!(field(lr), "imitation_learning_rate");
    }

    #[test]
    fn algo_names_are_the_config_file_spellings() {
        for algo in [Algo::Mahppo, Algo::Hppo, Algo::Exploration] {
            assert_eq!(serde_json::to_value(algo).unwrap(), algo.name());
        }
    }
}
