//! `mahppo.network = "entity"` (issue 41): one actor and one critic for any swarm size. No
//! weight's shape depends on M or K (N stays fixed: it is the number of assignment queries and
//! of power shares), so a policy trained on the paper's 3 UAVs and 9 GUs loads and flies 64
//! UAVs and 192 GUs.
//!
//! Every UAV acts from its own view of the global observation (SPEC §6), gathered by index:
//! * itself: its (x/X, y/Y, h/Z), its velocity over v_max and t/T;
//! * the other UAVs as a set: each one's offset from it and its velocity, embedded by one
//!   layer and averaged (deep sets);
//! * the GUs as a set: each one's offset from it, its (x/X, y/Y) and, with the observation
//!   extras, its served share and its distance from the UAV; embedded by one layer and pooled
//!   by attention with a query from the UAV's own embedding.
//!
//! Offsets and distances are in units of the paper's 1500 m side (a buffer of the scenario,
//! not a weight), so "150 m away" reads the same in every area. The trunk maps the three parts
//! to the UAV's state h_m; the continuous means are a linear head on h_m; the assignment logit
//! of GU k on subcarrier n is q_{m,n} · κ_{m,k} / √d for per-subcarrier queries q_{m,n} of
//! h_m and per-GU keys κ_{m,k} of the GU's embedding (cost M·K·d + M·N·K, not an MLP per
//! (m, n, k)), idle's a linear output of h_m. The outputs are the per-UAV networks' shapes,
//! so sampling, eq. 33's sequential mask and the log-probabilities of stored actions are
//! theirs ([`crate::policy`]). The critic has its own encoder of the same form and averages
//! the UAVs' states before its hidden layers: V(s) of a set.

use tch::nn;
use tch::{Kind, Tensor};

use swarm_env::observation::ObservationLayout;

use crate::config::{Activation, MahppoConfig};
use crate::network::{activate, ActionLayout, GroupLinear, GroupMlp};

/// The paper's area side (m): offsets and distances are read in units of it.
pub const REFERENCE_SIDE_M: f64 = 1500.0;

/// Features of a UAV itself: (x/X, y/Y, h/Z), velocity / v_max, t/T.
const OWN_FEATURES: i64 = 7;
/// Features of another UAV: its offset (Δx, Δy in reference sides, Δh/Z) and velocity.
const UAV_FEATURES: i64 = 6;

/// Entries gathered from the observation as `(obs[a] − c · obs[b]) · scale`, for `rows`
/// entities of `len` features each.
#[derive(Debug)]
struct Gather {
    minuend: Tensor,
    subtrahend: Tensor,
    coefficient: Tensor,
    scale: Tensor,
    len: i64,
}

/// Builds a [`Gather`] feature by feature.
#[derive(Default)]
struct GatherBuilder {
    a: Vec<i64>,
    b: Vec<i64>,
    c: Vec<f32>,
    s: Vec<f32>,
}

impl GatherBuilder {
    /// `obs[a] · scale`.
    fn value(&mut self, a: usize, scale: f64) {
        self.push(a, None, scale);
    }

    /// `(obs[a] − obs[b]) · scale`.
    fn offset(&mut self, a: usize, b: usize, scale: f64) {
        self.push(a, Some(b), scale);
    }

    fn push(&mut self, a: usize, b: Option<usize>, scale: f64) {
        self.a.push(a as i64);
        self.b.push(b.unwrap_or(0) as i64);
        self.c.push(if b.is_some() { 1.0 } else { 0.0 });
        self.s.push(scale as f32);
    }

    fn finish(self, len: i64) -> Gather {
        Gather {
            minuend: Tensor::from_slice(&self.a),
            subtrahend: Tensor::from_slice(&self.b),
            coefficient: Tensor::from_slice(&self.c),
            scale: Tensor::from_slice(&self.s),
            len,
        }
    }
}

impl Gather {
    /// `[B, rows · len]` → `[B, shape..., len]`.
    fn apply(&self, obs: &Tensor, shape: &[i64]) -> Tensor {
        let x = (obs.index_select(1, &self.minuend)
            - obs.index_select(1, &self.subtrahend) * &self.coefficient)
            * &self.scale;
        let mut size = vec![obs.size()[0]];
        size.extend_from_slice(shape);
        size.push(self.len);
        x.view(size.as_slice())
    }
}

/// What an entity network reads of a scenario: its sizes and how its metres compare with the
/// reference side. Built from the scenario, so nothing of it is a weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntityScenario {
    /// The sizes.
    pub layout: ActionLayout,
    /// Whether the observation has the served shares and distances.
    pub extras: bool,
    /// X / 1500 m and Y / 1500 m: a normalised offset times this is in reference sides.
    pub side_scale: [f64; 2],
    /// The area's diagonal over the reference area's (the extras' distances are over the
    /// diagonal).
    pub diagonal_scale: f64,
}

impl EntityScenario {
    /// The scenario `env` as an entity network reads it.
    pub fn of(env: &swarm_env::Config) -> Self {
        let dims = trajectory::Dims::of(env);
        Self {
            layout: ActionLayout::of(&dims),
            extras: env.observation_extras,
            side_scale: [
                env.area_x_m / REFERENCE_SIDE_M,
                env.area_y_m / REFERENCE_SIDE_M,
            ],
            diagonal_scale: env.area_x_m.hypot(env.area_y_m)
                / (REFERENCE_SIDE_M * std::f64::consts::SQRT_2),
        }
    }

    fn observation(&self) -> ObservationLayout {
        ObservationLayout {
            num_users: self.layout.num_users as usize,
            num_uavs: self.layout.num_uavs as usize,
            extras: self.extras,
        }
    }

    /// Features per GU: offset (2), position (2), and with the extras share and distance.
    fn gu_features(extras: bool) -> i64 {
        if extras {
            6
        } else {
            4
        }
    }
}

/// The index tables of one scenario: every UAV's own features, the other UAVs' and the GUs'.
#[derive(Debug)]
struct Views {
    own: Gather,
    uavs: Gather,
    gus: Gather,
    m: i64,
    k: i64,
}

impl Views {
    fn new(s: &EntityScenario) -> Self {
        let obs = s.observation();
        let (m_uavs, k_users) = (obs.num_uavs, obs.num_users);
        let [sx, sy] = s.side_scale;
        let mut own = GatherBuilder::default();
        let mut uavs = GatherBuilder::default();
        let mut gus = GatherBuilder::default();
        for m in 0..m_uavs {
            let p = obs.uav_position(m);
            for i in 0..3 {
                own.value(p + i, 1.0);
            }
            for i in 0..3 {
                own.value(obs.uav_velocity(m) + i, 1.0);
            }
            own.value(obs.time(), 1.0);
            for j in (0..m_uavs).filter(|&j| j != m) {
                let q = obs.uav_position(j);
                uavs.offset(q, p, sx);
                uavs.offset(q + 1, p + 1, sy);
                uavs.offset(q + 2, p + 2, 1.0);
                for i in 0..3 {
                    uavs.value(obs.uav_velocity(j) + i, 1.0);
                }
            }
            for k in 0..k_users {
                let u = obs.user(k);
                gus.offset(u, p, sx);
                gus.offset(u + 1, p + 1, sy);
                gus.value(u, 1.0);
                gus.value(u + 1, 1.0);
                if obs.extras {
                    gus.value(obs.served_share(k), 1.0);
                    gus.value(obs.distance(m, k), s.diagonal_scale);
                }
            }
        }
        Self {
            own: own.finish(OWN_FEATURES),
            uavs: uavs.finish(UAV_FEATURES),
            gus: gus.finish(EntityScenario::gu_features(obs.extras)),
            m: m_uavs as i64,
            k: k_users as i64,
        }
    }
}

/// A single linear layer applied to the last dimension of any tensor.
fn linear(layer: &GroupLinear, x: &Tensor) -> Tensor {
    let mut size = x.size();
    let input = size.pop().expect("a feature dimension");
    let out = layer.forward(&x.reshape([1, -1, input]));
    size.push(out.size()[2]);
    out.view(size.as_slice())
}

/// One UAV's state from its own view: h_m `[B, M, t]`, and the GUs' embeddings e_{m,k}
/// `[B, M, K, d]` (the keys of the assignment read them).
#[derive(Debug)]
struct Encoder {
    own: GroupLinear,
    uav: GroupLinear,
    gu: GroupLinear,
    query: GroupLinear,
    trunk: GroupMlp,
    activation: Activation,
    width: i64,
}

impl Encoder {
    fn new(path: &nn::Path<'_>, config: &MahppoConfig, extras: bool, widths: &[i64]) -> Self {
        let d = config.branch_width;
        let gu_len = EntityScenario::gu_features(extras);
        Self {
            own: GroupLinear::new(&(path / "trunk_own"), 1, OWN_FEATURES, d),
            uav: GroupLinear::new(&(path / "trunk_uav"), 1, UAV_FEATURES, d),
            gu: GroupLinear::new(&(path / "trunk_gu"), 1, gu_len, d),
            // A policy-head gain under the orthogonal initialisation: the attention starts
            // near uniform (the GUs' mean).
            query: GroupLinear::new(&(path / "attention_query"), 1, d, d),
            trunk: GroupMlp::new(&(path / "trunk"), 1, 3 * d, widths, config.activation),
            activation: config.activation,
            width: d,
        }
    }

    fn forward(&self, obs: &Tensor, views: &Views) -> (Tensor, Tensor) {
        let (b, m, k, d) = (obs.size()[0], views.m, views.k, self.width);
        let act = |t: Tensor| activate(t, self.activation);
        let own = act(linear(&self.own, &views.own.apply(obs, &[m])));
        // The other UAVs, averaged; none (M = 1) averages to zero.
        let others = if m > 1 {
            act(linear(&self.uav, &views.uavs.apply(obs, &[m, m - 1]))).mean_dim(
                2,
                false,
                Kind::Float,
            )
        } else {
            Tensor::zeros([b, m, d], (Kind::Float, obs.device()))
        };
        let gus = act(linear(&self.gu, &views.gus.apply(obs, &[m, k])));
        let query = linear(&self.query, &own).unsqueeze(2);
        let weights = ((&gus * query).sum_dim_intlist(3, true, Kind::Float) / (d as f64).sqrt())
            .softmax(2, Kind::Float);
        let summary = (&gus * weights).sum_dim_intlist(2, false, Kind::Float);
        let input = Tensor::cat(&[own, others, summary], 2).view([1, b * m, 3 * d]);
        let h = self.trunk.forward(&input);
        let t = h.size()[2];
        (h.view([b, m, t]), gus)
    }
}

/// The entity actor: one set of weights for every UAV.
#[derive(Debug)]
pub struct EntityActor {
    encoder: Encoder,
    /// h_m → the C continuous means.
    continuous: GroupLinear,
    /// h_m → N queries of d.
    assignment_query: GroupLinear,
    /// e_{m,k} → its key.
    assignment_key: GroupLinear,
    /// h_m → N idle logits.
    assignment_idle: GroupLinear,
    /// One learned log-std per continuous value, the same for every UAV and state.
    log_std: Tensor,
    views: Views,
    layout: ActionLayout,
}

impl EntityActor {
    /// The actor under `path` for `scenario` (only its index tables depend on the scenario).
    pub fn new(path: &nn::Path<'_>, scenario: &EntityScenario, config: &MahppoConfig) -> Self {
        let layout = scenario.layout;
        let (n, c, d) = (
            layout.num_subcarriers,
            layout.continuous_len(),
            config.branch_width,
        );
        let encoder = Encoder::new(path, config, scenario.extras, &config.actor_trunk);
        let t = *config.actor_trunk.last().expect("validated: non-empty");
        Self {
            encoder,
            continuous: GroupLinear::new(&(path / "continuous"), 1, t, c),
            assignment_query: GroupLinear::new(&(path / "assignment_query"), 1, t, n * d),
            assignment_key: GroupLinear::new(&(path / "assignment_key"), 1, d, d),
            assignment_idle: GroupLinear::new(&(path / "assignment_idle"), 1, t, n),
            log_std: path.var(
                "log_std",
                &[1, 1, c],
                nn::Init::Const(config.initial_log_std),
            ),
            views: Views::new(scenario),
            layout,
        }
    }

    /// Logits `[B, M, N, K + 1]`, means `[B, M, C]`, log-stds `[1, M, C]`.
    pub fn forward(&self, obs: &Tensor) -> (Tensor, Tensor, Tensor) {
        let (h, gus) = self.encoder.forward(obs, &self.views);
        let (b, m, n, d) = (
            obs.size()[0],
            self.layout.num_uavs,
            self.layout.num_subcarriers,
            self.encoder.width,
        );
        let queries = linear(&self.assignment_query, &h).view([b, m, n, d]);
        let keys = linear(&self.assignment_key, &gus);
        let scores = queries.matmul(&keys.transpose(2, 3)) / (d as f64).sqrt();
        let idle = linear(&self.assignment_idle, &h).unsqueeze(3);
        let logits = Tensor::cat(&[scores, idle], 3);
        let mean = linear(&self.continuous, &h);
        let log_std = self
            .log_std
            .expand([1, m, self.layout.continuous_len()], false);
        (logits, mean, log_std)
    }
}

/// The entity critic: V(s) from the average of every UAV's state under its own encoder.
#[derive(Debug)]
pub struct EntityCritic {
    encoder: Encoder,
    out: GroupLinear,
    views: Views,
}

impl EntityCritic {
    /// The critic under `path` for `scenario`.
    pub fn new(path: &nn::Path<'_>, scenario: &EntityScenario, config: &MahppoConfig) -> Self {
        let encoder = Encoder::new(path, config, scenario.extras, &config.critic_hidden);
        let w = *config.critic_hidden.last().expect("validated: non-empty");
        Self {
            encoder,
            out: GroupLinear::new(&(path / "out"), 1, w, 1),
            views: Views::new(scenario),
        }
    }

    /// V(s) `[B]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        let (h, _) = self.encoder.forward(obs, &self.views);
        let pooled = h.mean_dim(1, false, Kind::Float);
        linear(&self.out, &pooled).view([-1])
    }
}
