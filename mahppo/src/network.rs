//! The networks of SPEC §7: per-UAV actors (a shared trunk and five branches: assignment,
//! power, speed, azimuth, polar) and a centralised critic.
//!
//! Both architectures produce the same stacked outputs, so sampling and evaluation do not care
//! which one made them: assignment logits `[B, M, N, K + 1]` (the last option is idle) and
//! Gaussian means and log-stds `[B, M, C]` with C = (N + 1) + 3 raw continuous values per UAV:
//! N + 1 power shares (the last unused), then speed, azimuth and polar.

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::config::{Activation, Algo, LogStd, MahppoConfig};

/// The action dimensions of one scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActionLayout {
    /// M, agents.
    pub num_agents: i64,
    /// N, subcarriers (assignment heads) per agent.
    pub num_subcarriers: i64,
    /// K, GUs; option K is idle.
    pub num_users: i64,
    /// D, observation length.
    pub observation_len: i64,
}

impl ActionLayout {
    /// The layout of a `swarm-env` scenario.
    pub fn of(config: &swarm_env::Config) -> Self {
        Self {
            num_agents: config.num_uavs as i64,
            num_subcarriers: config.num_subcarriers as i64,
            num_users: config.num_users as i64,
            observation_len: config.observation_len() as i64,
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

fn activate(x: Tensor, activation: Activation) -> Tensor {
    match activation {
        Activation::Tanh => x.tanh(),
        Activation::Relu => x.relu(),
    }
}

/// A stack of linear layers with the hidden activation after each.
#[derive(Debug)]
struct Mlp {
    layers: Vec<nn::Linear>,
    activation: Activation,
}

impl Mlp {
    fn new(path: &nn::Path<'_>, input: i64, widths: &[i64], activation: Activation) -> Self {
        let mut layers = Vec::new();
        let mut inp = input;
        for (i, &w) in widths.iter().enumerate() {
            layers.push(nn::linear(
                path / format!("l{i}"),
                inp,
                w,
                Default::default(),
            ));
            inp = w;
        }
        Self { layers, activation }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let mut h = x.shallow_clone();
        for l in &self.layers {
            h = activate(l.forward(&h), self.activation);
        }
        h
    }
}

/// One branch: 64 units then its output head(s).
#[derive(Debug)]
struct Branch {
    hidden: Mlp,
    mean: nn::Linear,
    /// State-dependent log-std head, if configured.
    log_std_head: Option<nn::Linear>,
}

impl Branch {
    fn new(
        path: &nn::Path<'_>,
        input: i64,
        config: &MahppoConfig,
        outputs: i64,
        gaussian: bool,
    ) -> Self {
        let hidden = Mlp::new(
            &(path / "hidden"),
            input,
            &[config.branch_width],
            config.activation,
        );
        let mean = nn::linear(
            path / "out",
            config.branch_width,
            outputs,
            Default::default(),
        );
        let log_std_head = (gaussian && config.log_std == LogStd::StateDependent).then(|| {
            nn::linear(
                path / "log_std",
                config.branch_width,
                outputs,
                Default::default(),
            )
        });
        Self {
            hidden,
            mean,
            log_std_head,
        }
    }
}

/// An actor for `agents` UAVs at once: 1 for MAHPPO-AM's per-UAV actors, M for HPPO's shared
/// actor (whose branches output every UAV's action).
#[derive(Debug)]
pub struct Actor {
    trunk: Mlp,
    assignment: Branch,
    power: Branch,
    speed: Branch,
    azimuth: Branch,
    polar: Branch,
    /// State-independent log-stds `[agents, C]`.
    log_std: Option<Tensor>,
    agents: i64,
    layout: ActionLayout,
}

impl Actor {
    /// An actor under `path` deciding for `agents` UAVs.
    pub fn new(
        path: &nn::Path<'_>,
        layout: ActionLayout,
        config: &MahppoConfig,
        agents: i64,
    ) -> Self {
        let trunk = Mlp::new(
            &(path / "trunk"),
            layout.observation_len,
            &config.actor_trunk,
            config.activation,
        );
        let t = *config.actor_trunk.last().expect("validated: non-empty");
        let n = layout.num_subcarriers;
        let log_std = (config.log_std == LogStd::StateIndependent).then(|| {
            path.var(
                "log_std",
                &[agents, layout.continuous_len()],
                nn::Init::Const(config.initial_log_std),
            )
        });
        Self {
            assignment: Branch::new(
                &(path / "assignment"),
                t,
                config,
                agents * n * layout.options(),
                false,
            ),
            power: Branch::new(&(path / "power"), t, config, agents * (n + 1), true),
            speed: Branch::new(&(path / "speed"), t, config, agents, true),
            azimuth: Branch::new(&(path / "azimuth"), t, config, agents, true),
            polar: Branch::new(&(path / "polar"), t, config, agents, true),
            trunk,
            log_std,
            agents,
            layout,
        }
    }

    /// Logits `[B, agents, N, K + 1]`, means `[B, agents, C]`, log-stds `[B or 1, agents, C]`.
    pub fn forward(&self, obs: &Tensor) -> (Tensor, Tensor, Tensor) {
        let b = obs.size()[0];
        let (a, n, c) = (
            self.agents,
            self.layout.num_subcarriers,
            self.layout.continuous_len(),
        );
        let h = self.trunk.forward(obs);
        let run = |branch: &Branch| {
            let z = branch.hidden.forward(&h);
            let mean = branch.mean.forward(&z);
            let log_std = branch.log_std_head.as_ref().map(|head| head.forward(&z));
            (mean, log_std)
        };
        let (logits, _) = run(&self.assignment);
        let logits = logits.view([b, a, n, self.layout.options()]);
        let parts = [&self.power, &self.speed, &self.azimuth, &self.polar].map(run);
        let widths = [n + 1, 1, 1, 1];
        let means: Vec<Tensor> = parts
            .iter()
            .zip(widths)
            .map(|((m, _), w)| m.view([b, a, w]))
            .collect();
        let mean = Tensor::cat(&means, 2);
        let log_std = match &self.log_std {
            Some(v) => v.view([1, a, c]),
            None => {
                let stds: Vec<Tensor> = parts
                    .iter()
                    .zip(widths)
                    .map(|((_, s), w)| s.as_ref().expect("state-dependent head").view([b, a, w]))
                    .collect();
                Tensor::cat(&stds, 2)
            }
        };
        (logits, mean, log_std)
    }
}

/// The centralised critic V(s) on the global observation.
#[derive(Debug)]
pub struct Critic {
    hidden: Mlp,
    out: nn::Linear,
}

impl Critic {
    /// A critic under `path`.
    pub fn new(path: &nn::Path<'_>, layout: ActionLayout, config: &MahppoConfig) -> Self {
        let hidden = Mlp::new(
            &(path / "hidden"),
            layout.observation_len,
            &config.critic_hidden,
            config.activation,
        );
        let w = *config.critic_hidden.last().expect("validated: non-empty");
        Self {
            hidden,
            out: nn::linear(path / "out", w, 1, Default::default()),
        }
    }

    /// V(s) `[B]`.
    pub fn forward(&self, obs: &Tensor) -> Tensor {
        self.out.forward(&self.hidden.forward(obs)).squeeze_dim(1)
    }
}

/// The actors of an algorithm and the critic.
#[derive(Debug)]
pub struct Networks {
    /// One per UAV (MAHPPO-AM, Exploration) or one shared (HPPO).
    pub actors: Vec<Actor>,
    /// The critic.
    pub critic: Critic,
    /// The action dimensions.
    pub layout: ActionLayout,
}

impl Networks {
    /// Builds the networks of `config.algo` in `vs`.
    pub fn new(vs: &nn::VarStore, layout: ActionLayout, config: &MahppoConfig) -> Self {
        let root = vs.root();
        let actors = match config.algo {
            Algo::Mahppo | Algo::Exploration => (0..layout.num_agents)
                .map(|m| Actor::new(&(&root / format!("actor{m}")), layout, config, 1))
                .collect(),
            Algo::Hppo => vec![Actor::new(
                &(&root / "actor"),
                layout,
                config,
                layout.num_agents,
            )],
        };
        Self {
            actors,
            critic: Critic::new(&(&root / "critic"), layout, config),
            layout,
        }
    }

    /// Every actor's outputs stacked over agents: logits `[B, M, N, K + 1]`, means
    /// `[B, M, C]`, log-stds `[B or 1, M, C]`. One forward pass per network.
    pub fn policy(&self, obs: &Tensor) -> (Tensor, Tensor, Tensor) {
        if self.actors.len() == 1 {
            return self.actors[0].forward(obs);
        }
        let outs: Vec<_> = self.actors.iter().map(|a| a.forward(obs)).collect();
        let cat = |i: usize| {
            let parts: Vec<&Tensor> = outs
                .iter()
                .map(|o| match i {
                    0 => &o.0,
                    1 => &o.1,
                    _ => &o.2,
                })
                .collect();
            Tensor::cat(&parts, 1)
        };
        (cat(0), cat(1), cat(2))
    }

    /// V(s).
    pub fn value(&self, obs: &Tensor) -> Tensor {
        self.critic.forward(obs)
    }
}

/// Log-density of raw Gaussian samples, summed over the last dim: `[B, M]`.
pub fn gaussian_log_prob(x: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let z = (x - mean) * (-log_std).exp();
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    ((z.square() * -0.5) - log_std - half_log_2pi).sum_dim_intlist(-1, false, Kind::Float)
}
