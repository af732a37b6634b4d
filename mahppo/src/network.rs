//! The networks of SPEC §7: per-UAV actors (a shared trunk and five branches: assignment,
//! power, speed, azimuth, polar) and a centralised critic. The assignment branch ends in one
//! linear output per (subcarrier, option) by default, or, with `assignment_head =
//! "pointer"`, in a pointer-style head that scores every GU with one small network of that
//! GU's features (`PointerHead`).
//!
//! Both architectures produce the same stacked outputs, so sampling and evaluation do not care
//! which one made them: assignment logits `[B, M, N, K + 1]` (the last option is idle) and
//! Gaussian means and log-stds `[B, M, C]` with C = (N + 1) + 3 raw continuous values per UAV:
//! N + 1 power shares (the last unused), then speed, azimuth and polar.

use tch::nn;
use tch::{Kind, Tensor};

use trajectory::Dims;

use crate::config::{Activation, Algo, AssignmentHead, BranchInput, LogStd, MahppoConfig, Network};
use crate::entity::{EntityActor, EntityCritic, EntityScenario};

/// A scenario's [`Dims`] as the i64 sizes tensor shapes are built from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActionLayout {
    /// M, UAVs (one agent each).
    pub num_uavs: i64,
    /// N, subcarriers (assignment heads) per agent.
    pub num_subcarriers: i64,
    /// K, GUs; option K is idle.
    pub num_users: i64,
    /// D, observation length.
    pub observation_len: i64,
}

impl ActionLayout {
    /// The tensor sizes of `dims`.
    pub fn of(dims: &Dims) -> Self {
        Self {
            num_uavs: dims.num_uavs as i64,
            num_subcarriers: dims.num_subcarriers as i64,
            num_users: dims.num_users as i64,
            observation_len: dims.observation_len as i64,
        }
    }

    /// K + 1 options per assignment head.
    pub fn options(&self) -> i64 {
        self.num_users + 1
    }

    /// C = (N + 1) + 3 raw continuous values per agent.
    pub fn continuous_len(&self) -> i64 {
        self.num_subcarriers + 1 + 3
    }
}

pub(crate) fn activate(x: Tensor, activation: Activation) -> Tensor {
    match activation {
        Activation::Tanh => x.tanh(),
        Activation::Relu => x.relu(),
    }
}

/// `groups` independent linear layers applied at once: weight `[G, in, out]`, bias
/// `[G, 1, out]`, input `[G, B, in]` → `[G, B, out]` in one batched matmul. This is how the M
/// per-UAV actors run: M separate networks, one op per layer instead of M (per-op overhead
/// dominates at these sizes).
#[derive(Debug)]
pub(crate) struct GroupLinear {
    weight: Tensor,
    bias: Tensor,
}

impl GroupLinear {
    pub(crate) fn new(path: &nn::Path<'_>, groups: i64, input: i64, output: i64) -> Self {
        // Values are set by the agent's seeded initialisation; zeros until then.
        Self {
            weight: path.var("weight", &[groups, input, output], nn::Init::Const(0.0)),
            bias: path.var("bias", &[groups, 1, output], nn::Init::Const(0.0)),
        }
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        self.bias.baddbmm(x, &self.weight, 1.0, 1.0)
    }
}

/// Linear layers with the hidden activation after each, per group.
#[derive(Debug)]
pub(crate) struct GroupMlp {
    layers: Vec<GroupLinear>,
    activation: Activation,
}

impl GroupMlp {
    pub(crate) fn new(
        path: &nn::Path<'_>,
        groups: i64,
        input: i64,
        widths: &[i64],
        activation: Activation,
    ) -> Self {
        let mut layers = Vec::new();
        let mut inp = input;
        for (i, &w) in widths.iter().enumerate() {
            layers.push(GroupLinear::new(&(path / format!("l{i}")), groups, inp, w));
            inp = w;
        }
        Self { layers, activation }
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = x.shallow_clone();
        for l in &self.layers {
            h = activate(l.forward(&h), self.activation);
        }
        h
    }
}

/// Hidden units of the pointer head's per-GU scoring network.
const POINTER_HIDDEN: i64 = 64;
/// Units of each GU's embedding in the attention summary (`GuAttention`).
const ATTENTION_HIDDEN: i64 = 64;

/// Each (agent, GU) pair's features for the pointer head, gathered from the observation
/// (SPEC §6 layout, [`swarm_env::observation::ObservationLayout`]) as `obs[a] − c · obs[b]` per entry:
/// the GU's (x, y); its offsets from the agent's UAV, then from every other UAV in index
/// order; and with the observation extras its served share and its distance from the
/// agent's UAV, then from every other UAV. The agent's own UAV always comes first, so one
/// network serves every agent.
#[derive(Debug)]
struct GuFeatures {
    minuend: Tensor,
    subtrahend: Tensor,
    coefficient: Tensor,
    /// F, features per pair.
    len: i64,
}

impl GuFeatures {
    fn new(layout: ActionLayout) -> Self {
        let (m_uavs, k_users) = (layout.num_uavs as usize, layout.num_users as usize);
        let with = |extras| swarm_env::observation::ObservationLayout {
            num_users: k_users,
            num_uavs: m_uavs,
            extras,
        };
        // The observation's length says whether the extras are in it (the two lengths differ
        // by K + M·K ≥ 2); anything else is a layout this head does not know.
        let obs = if with(true).len() as i64 == layout.observation_len {
            with(true)
        } else {
            assert_eq!(
                with(false).len() as i64,
                layout.observation_len,
                "the pointer head needs SPEC §6's observation layout"
            );
            with(false)
        };
        let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
        for m in 0..m_uavs {
            let order: Vec<usize> = std::iter::once(m)
                .chain((0..m_uavs).filter(|&j| j != m))
                .collect();
            for k in 0..k_users {
                let mut push = |x: usize, y: Option<usize>| {
                    a.push(x as i64);
                    b.push(y.unwrap_or(0) as i64);
                    c.push(if y.is_some() { 1.0f32 } else { 0.0 });
                };
                push(obs.user(k), None);
                push(obs.user(k) + 1, None);
                for &j in &order {
                    push(obs.user(k), Some(obs.uav_position(j)));
                    push(obs.user(k) + 1, Some(obs.uav_position(j) + 1));
                }
                if obs.extras {
                    push(obs.served_share(k), None);
                    for &j in &order {
                        push(obs.distance(j, k), None);
                    }
                }
            }
        }
        let len = (a.len() / (m_uavs * k_users)) as i64;
        Self {
            minuend: Tensor::from_slice(&a),
            subtrahend: Tensor::from_slice(&b),
            coefficient: Tensor::from_slice(&c),
            len,
        }
    }

    /// `[B, M, K, F]`.
    fn gather(&self, obs: &Tensor, layout: ActionLayout) -> Tensor {
        let b = obs.size()[0];
        let x = obs.index_select(1, &self.minuend)
            - obs.index_select(1, &self.subtrahend) * &self.coefficient;
        x.view([b, layout.num_uavs, layout.num_users, self.len])
    }

    /// The same features per group of `agents` agents, as a [`GroupLinear`] reads them:
    /// `[G, B · agents · K, F]`.
    fn per_group(&self, obs: &Tensor, layout: ActionLayout, groups: i64, agents: i64) -> Tensor {
        let b = obs.size()[0];
        self.gather(obs, layout)
            .view([b, groups, agents * layout.num_users, self.len])
            .permute([1, 0, 2, 3])
            .reshape([groups, b * agents * layout.num_users, self.len])
    }
}

/// `assignment_head = "pointer"`: GU k's logit on subcarrier n is
/// `w_n · tanh(W f_{m,k} + U z_m) + c_n` for the agent's assignment branch z_m and the pair's
/// features f_{m,k}, the same W, U, w for every GU; idle's logits are a linear output of z_m.
#[derive(Debug)]
struct PointerHead {
    /// W: features → hidden, per group (shared by the agents of a group and by every GU).
    gu: GroupLinear,
    /// U: branch → agents × hidden.
    query: GroupLinear,
    /// w, c: hidden → N.
    score: GroupLinear,
    /// Branch → agents × N idle logits.
    idle: GroupLinear,
}

impl PointerHead {
    fn new(
        path: &nn::Path<'_>,
        layout: ActionLayout,
        groups: i64,
        agents: i64,
        width: i64,
        features: i64,
    ) -> Self {
        let n = layout.num_subcarriers;
        Self {
            gu: GroupLinear::new(
                &(path / "assignment_hidden_gu"),
                groups,
                features,
                POINTER_HIDDEN,
            ),
            query: GroupLinear::new(
                &(path / "assignment_hidden_query"),
                groups,
                width,
                agents * POINTER_HIDDEN,
            ),
            score: GroupLinear::new(&(path / "assignment_score"), groups, POINTER_HIDDEN, n),
            idle: GroupLinear::new(&(path / "assignment_idle"), groups, width, agents * n),
        }
    }

    /// Logits `[B, M, N, K + 1]` from the per-GU features `[G, B·A·K, F]`
    /// ([`GuFeatures::per_group`]) and the assignment branch `[G, B, width]`.
    fn forward(&self, f: &Tensor, branch: &Tensor, layout: ActionLayout, agents: i64) -> Tensor {
        let (g, b) = (branch.size()[0], branch.size()[1]);
        let (k, n, h) = (layout.num_users, layout.num_subcarriers, POINTER_HIDDEN);
        let per_gu = self.gu.forward(f).view([g, b, agents, k, h]);
        let per_agent = self.query.forward(branch).view([g, b, agents, 1, h]);
        let hidden = (per_gu + per_agent).tanh().view([g, b * agents * k, h]);
        // [G, B·A·K, N] → [B, G·A, N, K]
        let scores = self
            .score
            .forward(&hidden)
            .view([g, b, agents, k, n])
            .permute([1, 0, 2, 4, 3])
            .reshape([b, g * agents, n, k]);
        let idle = self
            .idle
            .forward(branch)
            .view([g, b, agents, n])
            .permute([1, 0, 2, 3])
            .reshape([b, g * agents, n, 1]);
        Tensor::cat(&[scores, idle], 3)
    }
}

/// `branch_input = "gu_attention"`: agent m's summary of the GUs, Σ_k α_{m,k} e_{m,k}, with
/// e_{m,k} = tanh(W f_{m,k}) for the pointer head's features f_{m,k} and
/// α_{m,k} = softmax_k(q_m · e_{m,k} / √H), q_m a linear function of the trunk's output. The
/// same W for every GU, so the summary does not depend on the GUs' order.
#[derive(Debug)]
struct GuAttention {
    /// W: features → H, per group (`actor.attention_hidden_gu`).
    gu: GroupLinear,
    /// Trunk output → agents × H (`actor.attention_query`). A policy-head gain under the
    /// orthogonal initialisation, so the attention starts near uniform (the GUs' mean).
    query: GroupLinear,
}

impl GuAttention {
    fn new(path: &nn::Path<'_>, groups: i64, agents: i64, trunk: i64, features: i64) -> Self {
        Self {
            gu: GroupLinear::new(
                &(path / "attention_hidden_gu"),
                groups,
                features,
                ATTENTION_HIDDEN,
            ),
            query: GroupLinear::new(
                &(path / "attention_query"),
                groups,
                trunk,
                agents * ATTENTION_HIDDEN,
            ),
        }
    }

    /// The summaries `[G, B, agents · H]` from the per-GU features `[G, B·A·K, F]`
    /// ([`GuFeatures::per_group`]) and the trunk's output `[G, B, trunk]`.
    fn forward(&self, f: &Tensor, trunk: &Tensor, layout: ActionLayout, agents: i64) -> Tensor {
        let (g, b) = (trunk.size()[0], trunk.size()[1]);
        let (k, h) = (layout.num_users, ATTENTION_HIDDEN);
        let embedding = self.gu.forward(f).tanh().view([g, b, agents, k, h]);
        let query = self.query.forward(trunk).view([g, b, agents, 1, h]);
        let weights = ((&embedding * query).sum_dim_intlist(4, true, Kind::Float)
            / (h as f64).sqrt())
        .softmax(3, Kind::Float);
        (embedding * weights)
            .sum_dim_intlist(3, false, Kind::Float)
            .view([g, b, agents * h])
    }
}

/// The assignment branch's output layer (`assignment_head`).
#[derive(Debug)]
enum AssignmentOutput {
    /// One linear output per (subcarrier, option): `actor.assignment`.
    Indexed(GroupLinear),
    /// The pointer-style head: `actor.assignment_*`.
    Pointer(PointerHead),
}

/// Actors as `groups` networks each deciding for `agents` UAVs: MAHPPO-AM has M groups of 1
/// (one actor per UAV), HPPO one group of M (a shared actor whose branches output every UAV's
/// action). Each network is a trunk and five branches of `branch_width` units (assignment,
/// power, speed, azimuth, polar); the five branch layers run as one layer of 5 × width units,
/// which is the same function.
#[derive(Debug)]
pub struct Actor {
    trunk: GroupMlp,
    /// The per-GU features, gathered once per forward for the pointer head and the attention
    /// summary; built when either is configured (they are the only readers).
    features: Option<GuFeatures>,
    /// What the five branches read (`branch_input`).
    input: BranchReads,
    branches: GroupMlp,
    /// The assignment branch's output (`assignment_head`).
    assignment: AssignmentOutput,
    /// The continuous branches' output heads: power, speed, azimuth, polar.
    heads: Vec<GroupLinear>,
    /// The Gaussians' σ (`log_std`).
    log_std: LogStdOutput,
    groups: i64,
    agents: i64,
    width: i64,
    layout: ActionLayout,
}

/// The continuous heads' names, as their variables are named in checkpoints.
const CONTINUOUS_HEADS: [&str; 4] = ["power", "speed", "azimuth", "polar"];

/// Each continuous head's outputs for `agents` UAVs: N + 1 power shares, speed, azimuth,
/// polar angle.
fn continuous_outputs(layout: ActionLayout, agents: i64) -> [i64; 4] {
    [
        agents * (layout.num_subcarriers + 1),
        agents,
        agents,
        agents,
    ]
}

/// The continuous heads (means), and their σ.
fn continuous_heads(
    path: &nn::Path<'_>,
    config: &MahppoConfig,
    layout: ActionLayout,
    (groups, agents, width): (i64, i64, i64),
) -> (Vec<GroupLinear>, LogStdOutput) {
    let outputs = continuous_outputs(layout, agents);
    let heads = CONTINUOUS_HEADS
        .iter()
        .zip(&outputs)
        .map(|(name, &out)| GroupLinear::new(&(path / *name), groups, width, out))
        .collect();
    let log_std = match config.log_std {
        LogStd::StateDependent => LogStdOutput::Heads(
            CONTINUOUS_HEADS
                .iter()
                .zip(&outputs)
                .map(|(name, &out)| {
                    GroupLinear::new(&(path / format!("{name}_log_std")), groups, width, out)
                })
                .collect(),
        ),
        LogStd::StateIndependent => LogStdOutput::Shared(path.var(
            "log_std",
            &[groups, agents, layout.continuous_len()],
            nn::Init::Const(config.initial_log_std),
        )),
    };
    (heads, log_std)
}

/// The Gaussians' log standard deviations (`log_std`).
#[derive(Debug)]
enum LogStdOutput {
    /// One learned vector `[G, agents, C]`, the same in every state (`state_independent`).
    Shared(Tensor),
    /// A linear head on each of the four continuous branches (`state_dependent`).
    Heads(Vec<GroupLinear>),
}

impl LogStdOutput {
    /// Log-stds `[1, M, C]` (shared) or `[B, M, C]` (heads) from the five branches' outputs, with
    /// `per_agent` turning a head's `[G, B, A·out]` into `[B, M, out]`.
    fn forward(
        &self,
        branches: &[Tensor],
        per_agent: impl Fn(Tensor, i64) -> Tensor,
        (m, c, n): (i64, i64, i64),
    ) -> Tensor {
        match self {
            Self::Shared(v) => v.view([1, m, c]),
            Self::Heads(heads) => {
                let widths = [n + 1, 1, 1, 1];
                let parts: Vec<Tensor> = heads
                    .iter()
                    .zip(widths)
                    .enumerate()
                    .map(|(i, (h, w))| per_agent(h.forward(&branches[i + 1]), w))
                    .collect();
                Tensor::cat(&parts, 2)
            }
        }
    }
}

/// What the five branches read (`branch_input`).
#[derive(Debug)]
enum BranchReads {
    /// The trunk's output (the paper's).
    Trunk,
    /// The trunk's output and the attention summary of the GUs.
    GuAttention(GuAttention),
}

impl BranchReads {
    /// The summary's width beside the trunk's, for the branches' first layer.
    fn extra_width(&self, agents: i64) -> i64 {
        match self {
            Self::Trunk => 0,
            Self::GuAttention(_) => agents * ATTENTION_HIDDEN,
        }
    }

    /// The branches' input `[G, B, trunk (+ summary)]`.
    fn forward(
        &self,
        trunk: Tensor,
        features: Option<&Tensor>,
        layout: ActionLayout,
        agents: i64,
    ) -> Tensor {
        match self {
            Self::Trunk => trunk,
            Self::GuAttention(attention) => {
                let summary = attention.forward(gu_features(features), &trunk, layout, agents);
                Tensor::cat(&[trunk, summary], 2)
            }
        }
    }
}

/// The per-GU features of a forward pass: [`Actor::new`] builds [`GuFeatures`] whenever a
/// head or the branch input that reads them is configured.
fn gu_features(features: Option<&Tensor>) -> &Tensor {
    features.expect("Actor::new builds GuFeatures for the pointer head and the attention summary")
}

impl AssignmentOutput {
    /// The assignment head of `config.assignment_head` (named `assignment` when indexed).
    fn new(
        path: &nn::Path<'_>,
        config: &MahppoConfig,
        layout: ActionLayout,
        (groups, agents, width): (i64, i64, i64),
        features_len: i64,
    ) -> Self {
        match config.assignment_head {
            AssignmentHead::Indexed => Self::Indexed(GroupLinear::new(
                &(path / "assignment"),
                groups,
                width,
                agents * layout.num_subcarriers * layout.options(),
            )),
            AssignmentHead::Pointer => Self::Pointer(PointerHead::new(
                path,
                layout,
                groups,
                agents,
                width,
                features_len,
            )),
        }
    }
}

impl Actor {
    /// `groups` actors under `path`, each deciding for `agents` UAVs.
    pub fn new(
        path: &nn::Path<'_>,
        layout: ActionLayout,
        config: &MahppoConfig,
        groups: i64,
        agents: i64,
    ) -> Self {
        let trunk = GroupMlp::new(
            &(path / "trunk"),
            groups,
            layout.observation_len,
            &config.actor_trunk,
            config.activation,
        );
        let t = *config.actor_trunk.last().expect("validated: non-empty");
        let width = config.branch_width;
        let features = (config.branch_input == BranchInput::GuAttention
            || config.assignment_head == AssignmentHead::Pointer)
            .then(|| GuFeatures::new(layout));
        let features_len = features.as_ref().map_or(0, |f| f.len);
        let input = match config.branch_input {
            BranchInput::Trunk => BranchReads::Trunk,
            BranchInput::GuAttention => {
                BranchReads::GuAttention(GuAttention::new(path, groups, agents, t, features_len))
            }
        };
        let branches = GroupMlp::new(
            &(path / "branches"),
            groups,
            t + input.extra_width(agents),
            &[5 * width],
            config.activation,
        );
        // Variables are made in this order (assignment, the continuous heads, their σ), which
        // fixes the initialisation a seed gives.
        let assignment =
            AssignmentOutput::new(path, config, layout, (groups, agents, width), features_len);
        let (heads, log_std) = continuous_heads(path, config, layout, (groups, agents, width));
        Self {
            trunk,
            features,
            input,
            branches,
            assignment,
            heads,
            log_std,
            groups,
            agents,
            width,
            layout,
        }
    }

    /// What the branches read, in words (`policy.json`'s `branches`).
    pub fn branch_input_description(&self) -> &'static str {
        match self.input {
            BranchReads::Trunk => "actor.branches.l0 reads the trunk's output z_m",
            BranchReads::GuAttention(_) => {
                "actor.branches.l0 reads [z_m, s_m], the trunk's output and the GU summary \
                 s_m = Σ_k α_mk e_mk, e_mk = tanh(attention_hidden_gu(f_mk)), α_m = \
                 softmax_k(attention_query(z_m) · e_mk / √64), f_mk GU k's features (its x, y; \
                 its offsets from UAV m, then from the other UAVs in index order; with the \
                 observation extras its served share and its distances from UAV m, then from \
                 the others)"
            }
        }
    }

    /// Where the assignment logits come from, in words (`policy.json`'s `assignment`).
    pub fn assignment_logits_description(&self) -> &'static str {
        match self.assignment {
            AssignmentOutput::Indexed(_) => "actor.assignment, one output per (subcarrier, option)",
            AssignmentOutput::Pointer(_) => {
                "the pointer head: GU k's logit on subcarrier n is \
                 score_n(tanh(assignment_hidden_gu(f_mk) + assignment_hidden_query(z_m))), \
                 f_mk the GU's features (its x, y; its offsets from UAV m, then from the \
                 other UAVs in index order; with the observation extras its served share \
                 and its distances from UAV m, then from the others); idle's logit is \
                 assignment_idle(z_m)"
            }
        }
    }

    /// Logits `[B, M, N, K + 1]`, means `[B, M, C]`, log-stds `[B or 1, M, C]`.
    pub fn forward(&self, obs: &Tensor) -> (Tensor, Tensor, Tensor) {
        let b = obs.size()[0];
        let (g, a, n, c) = (
            self.groups,
            self.agents,
            self.layout.num_subcarriers,
            self.layout.continuous_len(),
        );
        let m = g * a;
        let x = obs
            .unsqueeze(0)
            .expand([g, b, self.layout.observation_len], false);
        let trunk = self.trunk.forward(&x);
        let f = self
            .features
            .as_ref()
            .map(|features| features.per_group(obs, self.layout, g, a));
        let z = self
            .branches
            .forward(&self.input.forward(trunk, f.as_ref(), self.layout, a));
        // One split (its backward is one cat) rather than five narrows (five zero-filled
        // full-width gradients summed).
        let parts = z.split(self.width, 2);
        let branch = |i: i64| &parts[i as usize];
        // [G, B, A·out] → [B, G·A, out]
        let per_agent = |t: Tensor, out: i64| {
            t.view([g, b, a, out])
                .permute([1, 0, 2, 3])
                .reshape([b, m, out])
        };
        let logits = match &self.assignment {
            AssignmentOutput::Pointer(pointer) => {
                pointer.forward(gu_features(f.as_ref()), branch(0), self.layout, a)
            }
            AssignmentOutput::Indexed(head) => {
                per_agent(head.forward(branch(0)), n * self.layout.options()).view([
                    b,
                    m,
                    n,
                    self.layout.options(),
                ])
            }
        };
        let widths = [n + 1, 1, 1, 1];
        let means: Vec<Tensor> = (1..5)
            .map(|i| per_agent(self.heads[i - 1].forward(branch(i as i64)), widths[i - 1]))
            .collect();
        let mean = Tensor::cat(&means, 2);
        let log_std = self.log_std.forward(&parts, per_agent, (m, c, n));
        (logits, mean, log_std)
    }
}

/// The centralised critic V(s) on the global observation.
#[derive(Debug)]
pub struct Critic {
    hidden: GroupMlp,
    out: GroupLinear,
}

impl Critic {
    /// A critic under `path`.
    pub fn new(path: &nn::Path<'_>, layout: ActionLayout, config: &MahppoConfig) -> Self {
        let hidden = GroupMlp::new(
            &(path / "hidden"),
            1,
            layout.observation_len,
            &config.critic_hidden,
            config.activation,
        );
        let w = *config.critic_hidden.last().expect("validated: non-empty");
        Self {
            hidden,
            out: GroupLinear::new(&(path / "out"), 1, w, 1),
        }
    }

    /// V(s) `[B]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.out
            .forward(&self.hidden.forward(&obs.unsqueeze(0)))
            .view([-1])
    }
}

/// The actor of a configuration (`mahppo.network`).
#[derive(Debug)]
pub enum ActorNet {
    /// M per-UAV actors (MAHPPO-AM, Exploration) or one shared actor (HPPO), run together,
    /// over the whole swarm's observation: fixed to the scenario's M and K.
    PerUav(Actor),
    /// One actor for every UAV, over each UAV's own view: any M and K.
    Entity(EntityActor),
}

/// The critic of a configuration (`mahppo.network`).
#[derive(Debug)]
pub enum CriticNet {
    /// An MLP on the global observation.
    Global(Critic),
    /// The average of the UAVs' states under a set encoder (boxed: it is the larger).
    Entity(Box<EntityCritic>),
}

/// The actors of an algorithm and the critic.
#[derive(Debug)]
pub struct Networks {
    /// The actor(s).
    pub actor: ActorNet,
    /// The critic.
    pub critic: CriticNet,
    /// The action dimensions.
    pub layout: ActionLayout,
}

impl Networks {
    /// Builds the networks of `config` (`network`, `algo`) for the scenario `env` in `vs`.
    pub fn new(vs: &nn::VarStore, env: &swarm_env::Config, config: &MahppoConfig) -> Self {
        let root = vs.root();
        let layout = ActionLayout::of(&Dims::of(env));
        let (actor, critic) = match config.network {
            Network::PerUav => {
                let (groups, agents) = match config.algo {
                    Algo::Mahppo | Algo::Exploration => (layout.num_uavs, 1),
                    Algo::Hppo => (1, layout.num_uavs),
                };
                (
                    ActorNet::PerUav(Actor::new(
                        &(&root / "actor"),
                        layout,
                        config,
                        groups,
                        agents,
                    )),
                    CriticNet::Global(Critic::new(&(&root / "critic"), layout, config)),
                )
            }
            Network::Entity => {
                // HPPO's joint ratio is the update's; the entity actor is shared either way.
                let scenario = EntityScenario::of(env);
                (
                    ActorNet::Entity(EntityActor::new(&(&root / "actor"), &scenario, config)),
                    CriticNet::Entity(Box::new(EntityCritic::new(
                        &(&root / "critic"),
                        &scenario,
                        config,
                    ))),
                )
            }
        };
        Self {
            actor,
            critic,
            layout,
        }
    }

    /// Every UAV's policy outputs: logits `[B, M, N, K + 1]`, means `[B, M, C]`, log-stds
    /// `[B or 1, M, C]`.
    pub fn policy(&self, obs: &Tensor) -> (Tensor, Tensor, Tensor) {
        match &self.actor {
            ActorNet::PerUav(actor) => actor.forward(obs),
            ActorNet::Entity(actor) => actor.forward(obs),
        }
    }

    /// V(s).
    pub fn value(&self, obs: &Tensor) -> Tensor {
        match &self.critic {
            CriticNet::Global(critic) => critic.forward(obs),
            CriticNet::Entity(critic) => critic.forward(obs),
        }
    }

    /// Whether no weight's shape depends on M or K (`network = "entity"`).
    pub fn is_size_free(&self) -> bool {
        matches!(self.actor, ActorNet::Entity(_))
    }

    /// What the branches read, in words (`policy.json`'s `branches`).
    pub fn branch_input_description(&self) -> &'static str {
        match &self.actor {
            ActorNet::PerUav(actor) => actor.branch_input_description(),
            ActorNet::Entity(_) => {
                "the entity network (mahppo::entity): one actor for every UAV; h_m = \
                 trunk([own_m, mean_j uav(o_mj), Σ_k α_mk e_mk]), own_m = trunk_own(UAV m's \
                 position, velocity, t/T), o_mj UAV j's offset from m and velocity, e_mk = \
                 trunk_gu(GU k's offset from m, position, and with the extras its served share \
                 and distance from m; offsets in units of 1500 m), α_m = \
                 softmax_k(attention_query(own_m) · e_mk / √d); continuous means = \
                 continuous(h_m)"
            }
        }
    }

    /// Where the assignment logits come from, in words (`policy.json`'s `assignment`).
    pub fn assignment_logits_description(&self) -> &'static str {
        match &self.actor {
            ActorNet::PerUav(actor) => actor.assignment_logits_description(),
            ActorNet::Entity(_) => {
                "GU k's logit on subcarrier n is assignment_query(h_m)_n · \
                 assignment_key(e_mk) / √d; idle's is assignment_idle(h_m)"
            }
        }
    }
}

/// Log-density of raw Gaussian samples, summed over the last dim: `[B, M]`.
pub fn gaussian_log_prob(x: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let z = (x - mean) * (-log_std).exp();
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let terms = (z.square() * -0.5) - log_std - half_log_2pi;
    terms.sum_dim_intlist(-1, false, Kind::Float)
}

/// Multiply–adds of one forward pass of every network (the actors and the critic) for one
/// observation, counted from the weight shapes of `layout`: a `[G, in, out]` weight costs
/// G · in · out per row it is applied to. The per-UAV networks apply a layer to one row per
/// observation, except for the per-GU layers of the pointer head and the attention summary
/// (`*_gu`, `assignment_score`), which run on each (agent, GU) pair of their group: M / G · K
/// rows. The entity networks (`mahppo::entity`, recognised by their `actor.trunk_gu` layer)
/// apply every layer to each UAV's view (M rows), the GU layers (`trunk_gu`,
/// `assignment_key`) to each (UAV, GU) pair (M · K), the other-UAV layer to each ordered pair
/// (M · (M − 1)), and the critic's output layer once, to the UAVs' mean; their products
/// without weights are counted too: per encoder (actor's, critic's) the attention's scores
/// and its weighted sum (2 · M · K · d), and the actor's assignment scores (M · N · K · d).
/// Biases, activations, the softmax and the mask are not counted. A training step (forward
/// and backward) is about three forward passes.
pub fn multiply_adds_per_observation(
    layout: &crate::weights::WeightsLayout,
    num_uavs: i64,
    num_users: i64,
) -> f64 {
    let weights = layout
        .entries
        .iter()
        .filter(|(name, shape)| name.ends_with(".weight") && shape.len() == 3);
    let shape_of = |layer: &str| {
        layout
            .entries
            .iter()
            .find(|(name, _)| name == layer)
            .map(|(_, shape)| shape.clone())
    };
    let Some(gu) = shape_of("actor.trunk_gu.weight") else {
        return weights
            .map(|(name, shape)| {
                let (groups, input, output) = (shape[0], shape[1], shape[2]);
                let per_gu = name.contains("_gu.") || name.contains("assignment_score.");
                let rows = if per_gu {
                    num_uavs / groups * num_users
                } else {
                    1
                };
                (groups * rows * input * output) as f64
            })
            .sum();
    };
    let (m, k) = (num_uavs, num_users);
    let layers: i64 = weights
        .map(|(name, shape)| {
            let rows = if name.contains("trunk_gu.") || name.contains("assignment_key.") {
                m * k
            } else if name.contains("trunk_uav.") {
                m * (m - 1)
            } else if name == "critic.out.weight" {
                1
            } else {
                m
            };
            shape[0] * rows * shape[1] * shape[2]
        })
        .sum();
    let d = gu[2];
    let n = shape_of("actor.assignment_idle.weight").map_or(0, |s| s[2]);
    let encoders = if shape_of("critic.trunk_gu.weight").is_some() {
        2
    } else {
        1
    };
    (layers + encoders * 2 * m * k * d + m * n * k * d) as f64
}

#[cfg(test)]
mod tests {
    use super::{ActionLayout, GuAttention, GuFeatures};
    use swarm_env::observation::ObservationLayout;
    use tch::{nn, Device, Kind, Tensor};

    /// M = 2 UAVs, K = 3 GUs with the extras, as MAHPPO-AM's 2 groups of 1 and HPPO's 1 group
    /// of 2: renumbering the GUs (their positions, shares and distances together) leaves every
    /// agent's summary as it was; moving one GU changes it.
    #[test]
    fn the_multiply_adds_of_the_papers_networks_are_their_layer_shapes_by_hand() {
        let env = swarm_env::Config::default();
        let dims = trajectory::Dims::of(&env);
        let d = dims.observation_len as f64;
        let count = |config: crate::MahppoConfig| {
            let agent = crate::ppo::Agent::new(&env, config).unwrap();
            super::multiply_adds_per_observation(agent.weights_layout(), 3, 9)
        };
        // Each of the 3 actors: trunk d→256→128, five branches 128→5·64, heads 64→3·10
        // (assignment, K + 1 = 10 options per subcarrier), 64→4 (power), 3 × 64→1. The critic:
        // d→256→128→64→1.
        let actor = 256.0 * d + 256.0 * 128.0 + 128.0 * 320.0 + 64.0 * 30.0 + 64.0 * 4.0 + 192.0;
        let critic = 256.0 * d + 256.0 * 128.0 + 128.0 * 64.0 + 64.0;
        assert_eq!(count(crate::MahppoConfig::default()), 3.0 * actor + critic);
        // HPPO: one shared actor whose heads output all three UAVs' actions.
        let hppo = crate::MahppoConfig {
            algo: crate::Algo::Hppo,
            ..Default::default()
        };
        let shared =
            256.0 * d + 256.0 * 128.0 + 128.0 * 320.0 + 64.0 * 90.0 + 64.0 * 12.0 + 3.0 * 192.0;
        assert_eq!(count(hppo), shared + critic);
        // The pointer head: per (UAV, GU) pair a features→64 layer and 64→N scores.
        let pointer = crate::MahppoConfig {
            assignment_head: crate::config::AssignmentHead::Pointer,
            ..Default::default()
        };
        let f = GuFeatures::new(ActionLayout::of(&dims)).len as f64;
        let head = 9.0 * (f * 64.0 + 64.0 * 3.0) + 64.0 * 64.0 + 64.0 * 3.0;
        let plain = 256.0 * d + 256.0 * 128.0 + 128.0 * 320.0 + 64.0 * 4.0 + 192.0;
        assert_eq!(count(pointer), 3.0 * (plain + head) + critic);

        // The entity networks (deploy/entity.toml's shapes: d = 32, trunks [64, 64], critic
        // [64]) at M UAVs and K GUs, by hand: per UAV its own 7 features → d, the M − 1 other
        // UAVs' 6 → d, the K GUs' 4 → d (no extras: offset and position), the attention query d → d and its
        // 2 · K · d products, the trunk 3d → 64 → 64; the actor's heads 64 → 7, 64 → 3 · d,
        // 64 → 3, the keys d → d per GU and the 3 · K · d assignment scores; the critic's
        // encoder again with the trunk 3d → 64, then 64 → 1 once.
        let entity = crate::MahppoConfig {
            network: crate::config::Network::Entity,
            assignment_head: crate::config::AssignmentHead::Pointer,
            branch_input: crate::config::BranchInput::GuAttention,
            actor_trunk: vec![64, 64],
            critic_hidden: vec![64],
            branch_width: 32,
            ..Default::default()
        };
        for (m, k) in [(3, 9), (10, 30)] {
            let mut env = swarm_env::Config::with_counts(m, k, 3);
            env.observation_extras = false;
            let agent = crate::ppo::Agent::new(&env, entity.clone()).unwrap();
            let counted =
                super::multiply_adds_per_observation(agent.weights_layout(), m as i64, k as i64);
            let (m, k, d) = (m as f64, k as f64, 32.0);
            let encoder = |trunk: f64| {
                m * (7.0 * d + (m - 1.0) * 6.0 * d + k * 4.0 * d + d * d + 2.0 * k * d + trunk)
            };
            let actor = encoder(3.0 * d * 64.0 + 64.0 * 64.0)
                + m * (64.0 * 7.0 + 64.0 * 3.0 * d + 64.0 * 3.0 + k * d * d + 3.0 * k * d);
            let critic = encoder(3.0 * d * 64.0) + 64.0;
            assert_eq!(counted, actor + critic, "M{m} K{k}");
        }
    }

    #[test]
    fn the_attention_summary_depends_on_where_the_gus_are_not_on_their_order() {
        let obs_layout = ObservationLayout {
            num_users: 3,
            num_uavs: 2,
            extras: true,
        };
        let layout = ActionLayout {
            num_uavs: 2,
            num_subcarriers: 1,
            num_users: 3,
            observation_len: obs_layout.len() as i64,
        };
        let obs: Vec<f32> = (0..obs_layout.len())
            .map(|i| (i * 37 % 17) as f32 / 17.0)
            .collect();
        // GU k of the renumbered observation is GU σ(k) of the original.
        let sigma = [2, 0, 1];
        let mut renumbered = obs.clone();
        for (k, &from) in sigma.iter().enumerate() {
            for d in 0..2 {
                renumbered[obs_layout.user(k) + d] = obs[obs_layout.user(from) + d];
            }
            renumbered[obs_layout.served_share(k)] = obs[obs_layout.served_share(from)];
            for j in 0..2 {
                renumbered[obs_layout.distance(j, k)] = obs[obs_layout.distance(j, from)];
            }
        }
        assert_ne!(renumbered, obs);
        let mut moved = obs.clone();
        moved[obs_layout.user(1)] += 0.3;
        tch::manual_seed(3);
        for (groups, agents) in [(2, 1), (1, 2)] {
            let vs = nn::VarStore::new(Device::Cpu);
            let features = GuFeatures::new(layout);
            let attention = GuAttention::new(&vs.root(), groups, agents, 8, features.len);
            tch::no_grad(|| {
                for (_, mut v) in vs.variables() {
                    v.copy_(&Tensor::randn(v.size(), (Kind::Float, Device::Cpu)));
                }
            });
            let trunk = Tensor::randn([groups, 1, 8], (Kind::Float, Device::Cpu));
            let summary = |o: &[f32]| {
                let o = Tensor::from_slice(o).view([1, -1]);
                let f = features.per_group(&o, layout, groups, agents);
                let s = attention.forward(&f, &trunk, layout, agents);
                assert_eq!(s.size(), [groups, 1, agents * super::ATTENTION_HIDDEN]);
                Vec::<f32>::try_from(s.contiguous().view(-1)).unwrap()
            };
            let gap = |a: Vec<f32>, b: Vec<f32>| {
                a.iter()
                    .zip(&b)
                    .map(|(x, y)| (x - y).abs())
                    .fold(0.0f32, f32::max)
            };
            let original = summary(&obs);
            assert!(gap(summary(&renumbered), original.clone()) < 1e-5);
            assert!(gap(summary(&moved), original) > 1e-3);
        }
    }

    /// M = 2 UAVs, K = 2 GUs: every feature written out by hand from the SPEC §6 layout.
    #[test]
    fn gu_features_are_the_gus_position_offsets_share_and_distances_own_uav_first() {
        let layout = |observation_len| ActionLayout {
            num_uavs: 2,
            num_subcarriers: 1,
            num_users: 2,
            observation_len,
        };
        // GU 0 (0.1, 0.2), GU 1 (0.3, 0.4); UAV 0 (0.5, 0.6, h), UAV 1 (0.7, 0.9, h);
        // velocities, t/T; then the extras: shares (0.25, 1), distances d[m][k].
        let paper = [
            0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.05, 0.7, 0.9, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5,
        ];
        let extras = [0.25, 1.0, 0.11, 0.12, 0.21, 0.22];
        let features = |obs: &[f32]| -> Vec<f32> {
            let f = GuFeatures::new(layout(obs.len() as i64));
            let t = f.gather(
                &Tensor::from_slice(obs).view([1, -1]),
                layout(obs.len() as i64),
            );
            assert_eq!(t.size()[..3], [1, 2, 2]);
            Vec::try_from(t.contiguous().view(-1)).unwrap()
        };
        let close = |got: Vec<f32>, expected: Vec<f32>| {
            assert_eq!(got.len(), expected.len());
            for (i, (a, b)) in got.iter().zip(&expected).enumerate() {
                assert!((a - b).abs() < 1e-6, "feature {i}: {a} against {b}");
            }
        };
        close(
            features(&paper),
            vec![
                // UAV 0: GU 0 then GU 1: (x, y), offsets from UAV 0, then from UAV 1.
                0.1, 0.2, -0.4, -0.4, -0.6, -0.7, //
                0.3, 0.4, -0.2, -0.2, -0.4, -0.5, //
                // UAV 1: its own offsets first.
                0.1, 0.2, -0.6, -0.7, -0.4, -0.4, //
                0.3, 0.4, -0.4, -0.5, -0.2, -0.2,
            ],
        );
        let with_extras: Vec<f32> = paper.iter().chain(&extras).copied().collect();
        close(
            features(&with_extras),
            vec![
                0.1, 0.2, -0.4, -0.4, -0.6, -0.7, 0.25, 0.11, 0.21, //
                0.3, 0.4, -0.2, -0.2, -0.4, -0.5, 1.0, 0.12, 0.22, //
                0.1, 0.2, -0.6, -0.7, -0.4, -0.4, 0.25, 0.21, 0.11, //
                0.3, 0.4, -0.4, -0.5, -0.2, -0.2, 1.0, 0.22, 0.12,
            ],
        );
    }
}
