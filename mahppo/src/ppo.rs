//! The PPO update of Algorithm 1, in one place and in order: values → GAE → flatten →
//! shuffle → minibatches → losses → Adam.
//!
//! Losses (eq. 36–41): per agent m, ratio r_m = exp(log π_m(a_m|s) − log π_m,old(a_m|s)) on the
//! sum of that agent's branch log-probs, clipped surrogate on the shared advantage; HPPO uses
//! one ratio on the joint action (the sum over agents). Entropy bonus ζ, critic MSE.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::mask::AssignmentMask;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::config::{Algo, CriticTarget, MahppoConfig, MahppoConfigError};
use crate::network::{ActionLayout, Networks};
use crate::policy::{self, allowed_mask, ActionBounds, Sampled};
use crate::weights::{self, LayoutError, WeightsLayout};

/// Transitions for one update, grouped in segments of consecutive steps of one environment.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    layout: ActionLayout,
    /// `[T, D]` observations.
    pub obs: Vec<f32>,
    /// `[T, M, N]` choices (K = idle).
    pub assignments: Vec<u16>,
    /// `[T, M, C]` raw continuous samples.
    pub raw: Vec<f32>,
    /// `[T, M]` behaviour log-probs.
    pub log_probs: Vec<f32>,
    /// `[T, M, N, W]` taken-GU bitsets.
    pub masks: Vec<u64>,
    /// `[T]` rewards.
    pub rewards: Vec<f32>,
    /// `[T]` episode-end flags.
    pub dones: Vec<u8>,
    /// Segment bounds `[start, end)` and the observation after each segment's last step.
    pub segments: Vec<(usize, usize, Vec<f32>)>,
}

/// One environment's consecutive steps, in the column layouts of [`Rollout`].
#[derive(Debug, Clone, Copy)]
pub struct Segment<'a> {
    /// `[S, D]`.
    pub obs: &'a [f32],
    /// `[S, M, N]`.
    pub assignments: &'a [u16],
    /// `[S, M, C]`.
    pub raw: &'a [f32],
    /// `[S, M]`.
    pub log_probs: &'a [f32],
    /// `[S, M, N, W]`.
    pub masks: &'a [u64],
    /// `[S]`.
    pub rewards: &'a [f32],
    /// `[S]`.
    pub dones: &'a [u8],
    /// `[D]`, the observation after the last step.
    pub bootstrap_obs: &'a [f32],
}

/// Owned columns of one environment's consecutive steps, in the layouts of [`Segment`], grown
/// one step at a time from batches of several environments (an actor's step, a fragment).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SegmentColumns {
    /// `[S, D]`.
    pub obs: Vec<f32>,
    /// `[S, M, N]`.
    pub assignments: Vec<u16>,
    /// `[S, M, C]`.
    pub raw: Vec<f32>,
    /// `[S, M]`.
    pub log_probs: Vec<f32>,
    /// `[S, M, N, W]`.
    pub masks: Vec<u64>,
    /// `[S]`.
    pub rewards: Vec<f32>,
    /// `[S]`.
    pub dones: Vec<u8>,
}

impl SegmentColumns {
    /// Steps held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Appends row `r` of `batch`, whose columns hold several rows in the same layouts (its
    /// `bootstrap_obs` is not used).
    pub fn push_row(&mut self, batch: &Segment<'_>, r: usize, layout: &ActionLayout) {
        let (d, m, n, c, w) = dims(layout);
        self.obs.extend_from_slice(&batch.obs[r * d..(r + 1) * d]);
        self.assignments
            .extend_from_slice(&batch.assignments[r * m * n..(r + 1) * m * n]);
        self.raw
            .extend_from_slice(&batch.raw[r * m * c..(r + 1) * m * c]);
        self.log_probs
            .extend_from_slice(&batch.log_probs[r * m..(r + 1) * m]);
        self.masks
            .extend_from_slice(&batch.masks[r * m * n * w..(r + 1) * m * n * w]);
        self.rewards.push(batch.rewards[r]);
        self.dones.push(batch.dones[r]);
    }

    /// The first `k` steps as a segment followed by `bootstrap_obs`.
    pub fn prefix<'a>(
        &'a self,
        k: usize,
        bootstrap_obs: &'a [f32],
        layout: &ActionLayout,
    ) -> Segment<'a> {
        let (d, m, n, c, w) = dims(layout);
        Segment {
            obs: &self.obs[..k * d],
            assignments: &self.assignments[..k * m * n],
            raw: &self.raw[..k * m * c],
            log_probs: &self.log_probs[..k * m],
            masks: &self.masks[..k * m * n * w],
            rewards: &self.rewards[..k],
            dones: &self.dones[..k],
            bootstrap_obs,
        }
    }
}

/// D, M, N, C and W (mask words) of `layout`.
fn dims(l: &ActionLayout) -> (usize, usize, usize, usize, usize) {
    (
        l.observation_len as usize,
        l.num_agents as usize,
        l.num_subcarriers as usize,
        l.continuous_len() as usize,
        AssignmentMask::words_for(l.num_users as usize),
    )
}

impl Rollout {
    /// An empty rollout for `layout`.
    pub fn new(layout: ActionLayout) -> Self {
        Self {
            layout,
            obs: Vec::new(),
            assignments: Vec::new(),
            raw: Vec::new(),
            log_probs: Vec::new(),
            masks: Vec::new(),
            rewards: Vec::new(),
            dones: Vec::new(),
            segments: Vec::new(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Appends one environment's consecutive steps. Panics if the slices do not fit the layout
    /// (the caller built them from the same layout).
    pub fn push_segment(&mut self, s: Segment<'_>) {
        let steps = s.rewards.len();
        let (d, m, n, c, w) = dims(&self.layout);
        assert_eq!(s.obs.len(), steps * d, "segment obs");
        assert_eq!(s.assignments.len(), steps * m * n, "segment assignments");
        assert_eq!(s.raw.len(), steps * m * c, "segment raw");
        assert_eq!(s.log_probs.len(), steps * m, "segment log_probs");
        assert_eq!(s.masks.len(), steps * m * n * w, "segment masks");
        assert_eq!(s.dones.len(), steps, "segment dones");
        assert_eq!(s.bootstrap_obs.len(), d, "segment bootstrap");
        let start = self.len();
        self.obs.extend_from_slice(s.obs);
        self.assignments.extend_from_slice(s.assignments);
        self.raw.extend_from_slice(s.raw);
        self.log_probs.extend_from_slice(s.log_probs);
        self.masks.extend_from_slice(s.masks);
        self.rewards.extend_from_slice(s.rewards);
        self.dones.extend_from_slice(s.dones);
        self.segments
            .push((start, start + steps, s.bootstrap_obs.to_vec()));
    }
}

/// GAE(γ, λ) advantages and critic targets for `rollout` given V of every observation and of
/// every segment's bootstrap observation (eq. 35 and GAE).
pub fn advantages(
    rollout: &Rollout,
    values: &[f64],
    bootstrap_values: &[f64],
    config: &MahppoConfig,
) -> (Vec<f64>, Vec<f64>) {
    let (gamma, lambda) = (config.gamma, config.gae_lambda);
    let mut adv = vec![0.0; rollout.len()];
    let mut targets = vec![0.0; rollout.len()];
    for (&(start, end, _), &bootstrap) in rollout.segments.iter().zip(bootstrap_values) {
        let (mut next_value, mut gae, mut ret) = (bootstrap, 0.0, bootstrap);
        for t in (start..end).rev() {
            let nonterminal = 1.0 - f64::from(rollout.dones[t]);
            let r = f64::from(rollout.rewards[t]);
            let delta = r + gamma * next_value * nonterminal - values[t];
            gae = delta + gamma * lambda * nonterminal * gae;
            ret = r + gamma * nonterminal * ret;
            adv[t] = gae;
            targets[t] = match config.critic_target {
                CriticTarget::Gae => gae + values[t],
                CriticTarget::MonteCarlo => ret,
            };
            next_value = values[t];
        }
    }
    (adv, targets)
}

/// Averages over the minibatch steps of one update.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Minibatch steps taken.
    pub steps: usize,
    /// Clipped surrogate loss.
    pub pg_loss: f64,
    /// Critic MSE.
    pub v_loss: f64,
    /// Mean per-agent entropy.
    pub entropy: f64,
    /// Approximate KL, mean of (r − 1) − log r (http://joschu.net/blog/kl-approx.html).
    pub approx_kl: f64,
    /// Fraction of ratios outside [1 − ε, 1 + ε].
    pub clip_fraction: f64,
}

/// A MAHPPO-AM (or baseline) learner: networks, Adam and the update counter.
#[derive(Debug)]
pub struct Agent {
    /// Hyperparameters.
    pub config: MahppoConfig,
    /// The parameters.
    pub vs: VarStore,
    /// The networks.
    pub nets: Networks,
    /// The optimiser.
    pub adam: Adam,
    /// Physical action ranges.
    pub bounds: ActionBounds,
    /// Updates done.
    pub updates: u64,
    /// Minibatch shuffling.
    pub rng: Xoshiro256PlusPlus,
    weights_layout: WeightsLayout,
}

impl Agent {
    /// Networks for `env`'s scenario, initialised from `config.seed` alone (any thread, any
    /// order of construction gives the same weights).
    pub fn new(env: &swarm_env::Config, config: MahppoConfig) -> Result<Self, MahppoConfigError> {
        config.validate()?;
        let vs = VarStore::new(Device::Cpu);
        let layout = ActionLayout::of(env);
        let nets = Networks::new(&vs, layout, &config);
        let weights_layout = WeightsLayout::of(&vs);
        // libtorch's global RNG is shared by every thread, so initialise from our own.
        initialise(&vs, &weights_layout, config.seed, config.initial_log_std);
        // Adam's parameter order is the layout order, so checkpoints line up.
        let vars = vs.variables();
        let params = weights_layout
            .entries
            .iter()
            .map(|(name, _)| vars[name].shallow_clone())
            .collect();
        let adam = Adam::new(
            params,
            config.learning_rate,
            config.adam_beta1,
            config.adam_beta2,
            config.adam_eps,
        );
        Ok(Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15),
            bounds: ActionBounds::of(env),
            config,
            vs,
            nets,
            adam,
            updates: 0,
            weights_layout,
        })
    }

    /// Samples joint actions for `obs` (`[B × D]`, f64 from the environment).
    pub fn act<R: rand::Rng + ?Sized>(
        &self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut R,
    ) -> Sampled {
        let d = self.nets.layout.observation_len;
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        let t = Tensor::from_slice(&obs32).view([-1, d]);
        policy::sample(&self.nets, &t, &self.bounds, deterministic, rng)
    }

    /// The parameter layout (names, shapes, hash).
    pub fn weights_layout(&self) -> &WeightsLayout {
        &self.weights_layout
    }

    /// All parameters as one flat buffer.
    pub fn export_weights(&self) -> Vec<f32> {
        weights::export(&self.vs, &self.weights_layout)
    }

    /// Loads weights exported by an agent with the same layout.
    pub fn import_weights(&mut self, layout_hash: u64, values: &[f32]) -> Result<(), LayoutError> {
        weights::import(&self.vs, &self.weights_layout, layout_hash, values)
    }

    /// One PPO update on `rollout` (none for Exploration): ⌊K̄ T / B⌋ minibatch steps.
    pub fn update(&mut self, rollout: &Rollout) -> UpdateStats {
        let c = self.config.clone();
        let l = self.nets.layout;
        let t_len = rollout.len() as i64;
        if c.algo == Algo::Exploration || rollout.is_empty() {
            self.updates += 1;
            return UpdateStats::default();
        }
        // Values of every observation and bootstrap observation, then GAE on the host.
        let b_obs = Tensor::from_slice(&rollout.obs).view([t_len, l.observation_len]);
        let boot: Vec<f32> = rollout
            .segments
            .iter()
            .flat_map(|(_, _, o)| o.iter().copied())
            .collect();
        let boot = Tensor::from_slice(&boot).view([-1, l.observation_len]);
        let (values, boot_values) =
            tch::no_grad(|| (self.nets.value(&b_obs), self.nets.value(&boot)));
        let to_f64 = |t: Tensor| -> Vec<f64> {
            Vec::<f32>::try_from(t)
                .expect("f32")
                .into_iter()
                .map(f64::from)
                .collect()
        };
        let (adv, targets) = advantages(rollout, &to_f64(values), &to_f64(boot_values), &c);

        // Flattened batch tensors.
        let b_assign = Tensor::from_slice(
            &rollout
                .assignments
                .iter()
                .map(|&a| i64::from(a))
                .collect::<Vec<_>>(),
        )
        .view([t_len, l.num_agents, l.num_subcarriers]);
        let b_raw =
            Tensor::from_slice(&rollout.raw).view([t_len, l.num_agents, l.continuous_len()]);
        let b_allowed = allowed_mask(&rollout.masks, &l);
        let b_logp_old = Tensor::from_slice(&rollout.log_probs).view([t_len, l.num_agents]);
        let b_adv = Tensor::from_slice(&adv.iter().map(|&a| a as f32).collect::<Vec<_>>());
        let b_targets = Tensor::from_slice(&targets.iter().map(|&a| a as f32).collect::<Vec<_>>());

        let (batch, steps) = c.minibatch_plan(rollout.len());
        let mut order: Vec<i64> = (0..t_len).collect();
        let mut stats = UpdateStats::default();
        let mut cursor = order.len();
        // Adam's step clears the gradients for the next backward; clear any from elsewhere.
        self.adam.zero_grad();
        for _ in 0..steps {
            if cursor + batch > order.len() {
                order.shuffle(&mut self.rng);
                cursor = 0;
            }
            let mb_idx = Tensor::from_slice(&order[cursor..cursor + batch]);
            cursor += batch;
            let pick = |t: &Tensor| t.index_select(0, &mb_idx);
            let (mb_obs, mb_assign, mb_raw, mb_allowed) = (
                pick(&b_obs),
                pick(&b_assign),
                pick(&b_raw),
                pick(&b_allowed),
            );
            let (mb_logp_old, mut mb_adv, mb_targets) =
                (pick(&b_logp_old), pick(&b_adv), pick(&b_targets));
            if c.normalize_advantages && batch > 1 {
                mb_adv = (&mb_adv - mb_adv.mean(Kind::Float)) / (mb_adv.std(true) + 1e-8);
            }
            let (new_logp, entropy, new_value) =
                policy::evaluate(&self.nets, &mb_obs, &mb_assign, &mb_raw, &mb_allowed);
            // Per-agent ratios [B, M] (MAHPPO-AM) or one joint ratio [B, 1] (HPPO).
            let log_ratio = match c.algo {
                Algo::Hppo => (&new_logp - &mb_logp_old).sum_dim_intlist(-1, true, Kind::Float),
                _ => &new_logp - &mb_logp_old,
            };
            let ratio = log_ratio.exp();
            let mb_adv = mb_adv.unsqueeze(-1);
            let pg_loss_unclipped = -&mb_adv * &ratio;
            let pg_loss_clipped =
                -&mb_adv * ratio.clamp(1.0 - c.clip_epsilon, 1.0 + c.clip_epsilon);
            let pg_loss = pg_loss_unclipped
                .maximum(&pg_loss_clipped)
                .mean(Kind::Float);
            let v_loss = (&new_value - &mb_targets).square().mean(Kind::Float);
            let entropy_loss = entropy.mean(Kind::Float);
            let loss = &pg_loss - c.entropy_coef * &entropy_loss + c.value_coef * &v_loss;

            loss.backward();
            self.adam.step(c.max_grad_norm);

            tch::no_grad(|| {
                stats.pg_loss += pg_loss.double_value(&[]);
                stats.v_loss += v_loss.double_value(&[]);
                stats.entropy += entropy_loss.double_value(&[]);
                stats.approx_kl += ((&ratio - 1.0) - &log_ratio)
                    .mean(Kind::Float)
                    .double_value(&[]);
                stats.clip_fraction += (&ratio - 1.0)
                    .abs()
                    .gt(c.clip_epsilon)
                    .to_kind(Kind::Float)
                    .mean(Kind::Float)
                    .double_value(&[]);
            });
        }
        if steps > 0 {
            let n = steps as f64;
            stats.pg_loss /= n;
            stats.v_loss /= n;
            stats.entropy /= n;
            stats.approx_kl /= n;
            stats.clip_fraction /= n;
        }
        stats.steps = steps;
        self.updates += 1;
        stats
    }
}

/// Sets every parameter from a seeded RNG in layout order, as PyTorch's `nn.Linear` default
/// does from its own: weights and biases uniform in ±1/√fan_in; log-stds `initial_log_std`.
fn initialise(vs: &VarStore, layout: &WeightsLayout, seed: u64, initial_log_std: f64) {
    use rand::Rng;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let fan_in: std::collections::HashMap<&str, i64> = layout
        .entries
        .iter()
        .filter_map(|(name, shape)| {
            name.strip_suffix(".weight")
                .map(|prefix| (prefix, shape[1]))
        })
        .collect();
    let vars = vs.variables();
    tch::no_grad(|| {
        for (name, shape) in &layout.entries {
            let n = shape.iter().product::<i64>() as usize;
            let values: Vec<f32> = if name.ends_with("log_std") {
                vec![initial_log_std as f32; n]
            } else {
                let prefix = name.rsplit_once('.').map_or(name.as_str(), |(p, _)| p);
                let bound = 1.0
                    / (fan_in
                        .get(prefix)
                        .copied()
                        .unwrap_or(shape[shape.len() - 1]) as f64)
                        .sqrt();
                (0..n)
                    .map(|_| rng.random_range(-bound..bound) as f32)
                    .collect()
            };
            let mut t = vars[name].shallow_clone();
            t.copy_(&Tensor::from_slice(&values).view(shape.as_slice()));
        }
    });
}

/// Steps `envs` for `steps` slots with `agent`'s stochastic policy and returns the rollout
/// (one segment per env) — the single-process path, also used by tests and benches.
pub fn collect(
    agent: &Agent,
    envs: &mut swarm_env::VecEnv,
    steps: usize,
    rng: &mut Xoshiro256PlusPlus,
) -> Rollout {
    let l = agent.nets.layout;
    let d = l.observation_len as usize;
    let mut per_env = vec![SegmentColumns::default(); envs.num_envs()];
    for _ in 0..steps {
        let obs: Vec<f32> = envs.observations().iter().map(|&x| x as f32).collect();
        let sampled = agent.act(envs.observations(), false, rng);
        let step = envs
            .step(&sampled.actions)
            .expect("the policy's actions are valid");
        let rewards: Vec<f32> = step.rewards.iter().map(|&r| r as f32).collect();
        let dones: Vec<u8> = step.dones.iter().map(|&x| u8::from(x)).collect();
        let batch = Segment {
            obs: &obs,
            assignments: &sampled.assignments,
            raw: &sampled.raw,
            log_probs: &sampled.log_probs,
            masks: &sampled.masks,
            rewards: &rewards,
            dones: &dones,
            bootstrap_obs: &[],
        };
        for (i, cols) in per_env.iter_mut().enumerate() {
            cols.push_row(&batch, i, &l);
        }
    }
    let mut rollout = Rollout::new(l);
    let obs = envs.observations();
    for (i, cols) in per_env.iter().enumerate() {
        let bootstrap: Vec<f32> = obs[i * d..(i + 1) * d].iter().map(|&x| x as f32).collect();
        rollout.push_segment(cols.prefix(cols.len(), &bootstrap, &l));
    }
    rollout
}
