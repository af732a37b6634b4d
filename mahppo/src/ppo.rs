//! The PPO update of Algorithm 1, in one place and in order: values → GAE → flatten →
//! shuffle → minibatches → losses → Adam.
//!
//! Losses (eq. 36–41): per agent m, ratio r_m = exp(log π_m(a_m|s) − log π_m,old(a_m|s)) on the
//! sum of that agent's branch log-probs, clipped surrogate on the shared advantage; HPPO uses
//! one ratio on the joint action (the sum over agents). Entropy bonus ζ, critic MSE.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

use crate::adam::Adam;
use crate::config::{Algo, CriticTarget, Init, MahppoConfig, MahppoConfigError};
use crate::network::Networks;
use crate::policy::{self, allowed_mask, ActionBounds, Sampled};
use crate::weights::{self, LayoutError, WeightsLayout};
use trajectory::distances::{self, Expander};
pub use trajectory::Rollout;
use trajectory::{Batch, Dims, EpisodeRecord, Observations, ALIGNMENT_BYTES};

/// GAE(γ, λ) advantages and critic targets for `rollout` given V of every observation and of
/// every segment's next observation (eq. 35 and GAE).
pub fn advantages(
    rollout: &Rollout,
    values: &[f64],
    next_values: &[f64],
    config: &MahppoConfig,
) -> (Vec<f64>, Vec<f64>) {
    let (gamma, lambda) = (config.gamma, config.gae_lambda);
    let mut adv = vec![0.0; rollout.len()];
    let mut targets = vec![0.0; rollout.len()];
    for (segment, &next) in rollout.segments.iter().zip(next_values) {
        let (mut next_value, mut gae, mut ret) = (next, 0.0, next);
        for t in segment.clone().rev() {
            let nonterminal = 1.0 - f64::from(rollout.transitions.dones[t]);
            let r = f64::from(rollout.transitions.rewards[t]);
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
    /// How much of the critic targets' variance the critic explained before the update,
    /// 1 − Var(target − V) / Var(target) (1 = perfect, ≤ 0 = no better than a constant; NaN
    /// when the targets do not vary).
    pub explained_variance: f64,
}

/// A MAHPPO-AM (or baseline) learner: networks, Adam and the update counter.
#[derive(Debug)]
pub struct Agent {
    pub(crate) config: MahppoConfig,
    dims: Dims,
    pub(crate) vs: VarStore,
    nets: Networks,
    pub(crate) adam: Adam,
    bounds: ActionBounds,
    /// Rebuilds the observations the update reads from what transitions store.
    expander: Expander,
    pub(crate) updates: u64,
    /// Minibatch shuffling.
    pub(crate) rng: Xoshiro256PlusPlus,
    weights_layout: WeightsLayout,
}

impl Agent {
    /// Networks for `env`'s scenario, initialised from `config.seed` alone (any thread, any
    /// order of construction gives the same weights).
    pub fn new(env: &swarm_env::Config, config: MahppoConfig) -> Result<Self, MahppoConfigError> {
        config.validate()?;
        if config.hold_back_margin.is_some() && !env.observation_extras {
            return Err(MahppoConfigError {
                field: "hold_back_margin",
                message: "reads each GU's served share from the observation: needs \
                          env.observation_extras = true"
                    .into(),
            });
        }
        let vs = VarStore::new(Device::Cpu);
        let dims = Dims::of(env);
        let nets = Networks::new(&vs, env, &config);
        let weights_layout = WeightsLayout::of(&vs);
        // libtorch's global RNG is shared by every thread, so initialise from our own.
        initialise(&vs, &weights_layout, &config);
        // Adam's parameter order is the layout order, so checkpoints line up.
        let adam = Adam::new(
            weights::ordered(&vs, &weights_layout),
            config.learning_rate,
            config.adam_beta1,
            config.adam_beta2,
            config.adam_eps,
        );
        Ok(Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(config.seed ^ 0x9e37_79b9_7f4a_7c15),
            bounds: ActionBounds::new(env, &config),
            expander: Expander::of(env),
            config,
            dims,
            vs,
            nets,
            adam,
            updates: 0,
            weights_layout,
        })
    }

    /// The hyperparameters.
    pub fn config(&self) -> &MahppoConfig {
        &self.config
    }

    /// How sampled values become physical actions in this agent's scenario.
    pub fn bounds(&self) -> &ActionBounds {
        &self.bounds
    }

    /// The scenario's dimensions.
    pub fn dims(&self) -> &Dims {
        &self.dims
    }

    /// The networks (for evaluating stored actions in tests and tools).
    pub fn nets(&self) -> &Networks {
        &self.nets
    }

    /// Updates done (the policy version of the current parameters).
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Adam steps taken.
    pub fn adam_steps(&self) -> u64 {
        self.adam.steps
    }

    /// Sets the learning rate of the next update to the schedule's value after
    /// `episodes_done` episodes ([`MahppoConfig::learning_rate_at`]) and returns it.
    pub fn schedule_learning_rate(&mut self, episodes_done: usize) -> f64 {
        let lr = self.config.learning_rate_at(episodes_done);
        self.adam.set_learning_rate(lr);
        lr
    }

    /// Samples joint actions for `obs` (`[B × D]`, f64 from the environment).
    pub fn act<R: rand::Rng + ?Sized>(
        &self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut R,
    ) -> Sampled {
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        self.act_f32(&obs32, deterministic, rng)
    }

    /// [`Agent::act`] on observations already in the networks' f32 (an actor's batch rows).
    pub fn act_f32<R: rand::Rng + ?Sized>(
        &self,
        obs: &[f32],
        deterministic: bool,
        rng: &mut R,
    ) -> Sampled {
        let d = self.nets.layout.observation_len;
        let t = Tensor::from_slice(obs).view([-1, d]);
        policy::sample(&self.nets, &t, &self.bounds, deterministic, rng)
    }

    /// Every parameter, in the layout's order (shallow: they share storage with the networks).
    pub(crate) fn parameters(&self) -> Vec<Tensor> {
        weights::ordered(&self.vs, &self.weights_layout)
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

    /// The whole rollout as tensors for the minibatches, with GAE advantages and critic
    /// targets from V of every observation and of every segment's next observation. The
    /// observations are the rollout's own memory ([`view_observations`]), or with the
    /// observation extras the whole observations rebuilt from it ([`trajectory::distances`]);
    /// the other columns copies.
    fn update_batch<'r>(&self, rollout: &'r Rollout) -> UpdateBatch<'r> {
        let l = self.nets.layout;
        let t_len = rollout.len() as i64;
        let t = &rollout.transitions;
        let (obs, next) = if self.expander.expands() {
            // libtorch's copies start at the alignment the view would have had.
            let whole = |stored: &[f32], positions: &[f64]| {
                Tensor::from_slice(&self.expander.expand(stored, positions))
                    .view([-1, l.observation_len])
            };
            (
                whole(&t.observations, &t.positions),
                whole(&rollout.next_observations, &rollout.next_positions),
            )
        } else {
            (
                view_observations(&t.observations, l.observation_len),
                Tensor::from_slice(&rollout.next_observations).view([-1, l.observation_len]),
            )
        };
        let (batch, _) = self.config.minibatch_plan(rollout.len());
        let (values, next_values) = (self.values(&obs, batch), self.values(&next, batch));
        let to_f64 = |t: Tensor| -> Vec<f64> {
            Vec::<f32>::try_from(t)
                .expect("f32")
                .into_iter()
                .map(f64::from)
                .collect()
        };
        let values = to_f64(values);
        let (adv, targets) = advantages(rollout, &values, &to_f64(next_values), &self.config);
        let f32s = |v: &[f64]| Tensor::from_slice(&v.iter().map(|&a| a as f32).collect::<Vec<_>>());
        UpdateBatch {
            assignments: Tensor::from_slice(
                &t.assignments
                    .iter()
                    .map(|&a| i64::from(a))
                    .collect::<Vec<_>>(),
            )
            .view([t_len, l.num_uavs, l.num_subcarriers]),
            continuous: Tensor::from_slice(&t.continuous).view([
                t_len,
                l.num_uavs,
                l.continuous_len(),
            ]),
            allowed: allowed_mask(&t.start_masks, &t.assignments, &l),
            log_probs_old: Tensor::from_slice(&t.log_probs).view([t_len, l.num_uavs]),
            advantages: f32s(&adv),
            explained_variance: explained_variance(&values, &targets),
            targets: f32s(&targets),
            obs,
            rollout: std::marker::PhantomData,
        }
    }

    /// One PPO update on `rollout` (none for Exploration): ⌊K̄ T / B⌋ minibatch steps of
    /// [`Agent::minibatch_step`], where every loss term (eq. 36–41) is written out.
    pub fn update(&mut self, rollout: &Rollout) -> UpdateStats {
        self.update_unless(rollout, &|| false)
            .expect("an update that nothing stops finishes")
    }

    /// [`Agent::update`], abandoned when `stop()` says so before a minibatch step: the agent
    /// is then exactly as before the call (parameters, Adam's moments, step count and
    /// learning rate, the shuffling RNG, the update count) and the result is `None`. Asked
    /// before every step, so a stop waits for one minibatch step at most (issue 41: Ctrl-C
    /// during a long update).
    pub fn update_unless(
        &mut self,
        rollout: &Rollout,
        stop: &dyn Fn() -> bool,
    ) -> Option<UpdateStats> {
        let c = self.config.clone();
        let t_len = rollout.len() as i64;
        if c.algo == Algo::Exploration || rollout.is_empty() {
            self.updates += 1;
            return Some(UpdateStats::default());
        }
        let all = self.update_batch(rollout);
        // A copy of what the steps change; three copies of the parameters, small beside the
        // update itself (a step alone reads and writes each of them).
        let (before, rng_before) = (self.adam.snapshot(), self.rng.clone());

        let (batch, steps) = c.minibatch_plan(rollout.len());
        let mut order: Vec<i64> = (0..t_len).collect();
        let mut stats = UpdateStats::default();
        let mut cursor = order.len();
        // Adam's step clears the gradients for the next backward; clear any from elsewhere.
        self.adam.zero_grad();
        for _ in 0..steps {
            if stop() {
                self.adam.restore(&before);
                self.rng = rng_before;
                return None;
            }
            if cursor + batch > order.len() {
                order.shuffle(&mut self.rng);
                cursor = 0;
            }
            let mb = all.rows(&Tensor::from_slice(&order[cursor..cursor + batch]));
            cursor += batch;
            self.minibatch_step(&mb, &mut stats);
        }
        stats.average_over(steps);
        stats.explained_variance = all.explained_variance;
        self.updates += 1;
        Some(stats)
    }

    /// One clipped-surrogate step on the minibatch `mb` (eq. 36–41), its statistics added
    /// to `stats`. With micro-batches ([`MahppoConfig::micro_batch_rows`]) each slice of the
    /// minibatch adds its share of the minibatch's mean losses to the gradient (backward per
    /// slice), and Adam steps once on the sum.
    fn minibatch_step(&mut self, mb: &UpdateBatch<'_>, stats: &mut UpdateStats) {
        let c = &self.config;
        let batch = mb.advantages.size()[0];
        let mut mb_adv = mb.advantages.shallow_clone();
        // Normalised over the whole minibatch, micro-batches or not.
        if c.normalize_advantages && batch > 1 {
            mb_adv = (&mb_adv - mb_adv.mean(Kind::Float)) / (mb_adv.std(true) + 1e-8);
        }
        match self.micro_batch_rows(batch as usize) {
            None => self.surrogate_step(mb, &mb_adv, None, stats),
            Some(rows) => {
                for start in (0..batch).step_by(rows) {
                    let len = (rows as i64).min(batch - start);
                    let part = mb.narrow(start, len);
                    let share = len as f64 / batch as f64;
                    self.surrogate_step(&part, &mb_adv.narrow(0, start, len), Some(share), stats);
                }
            }
        }
        self.adam.step(c.max_grad_norm);
    }

    /// The losses of eq. 36–41 on `mb` (advantages `mb_adv`), backward into the gradients and
    /// added to `stats`; as the share `share` of a minibatch's means for a micro-batch.
    fn surrogate_step(
        &self,
        mb: &UpdateBatch<'_>,
        mb_adv: &Tensor,
        share: Option<f64>,
        stats: &mut UpdateStats,
    ) {
        let c = &self.config;
        let (mb_logp_old, mb_targets) = (&mb.log_probs_old, &mb.targets);
        let (new_logp, entropy, new_value) = policy::evaluate(
            &self.nets,
            &mb.obs,
            &mb.assignments,
            &mb.continuous,
            &mb.allowed,
        );
        // Per-agent ratios [B, M] (MAHPPO-AM) or one joint ratio [B, 1] (HPPO).
        let log_ratio = match c.algo {
            Algo::Hppo => (&new_logp - mb_logp_old).sum_dim_intlist(-1, true, Kind::Float),
            _ => &new_logp - mb_logp_old,
        };
        let ratio = log_ratio.exp();
        let mb_adv = mb_adv.unsqueeze(-1);
        let pg_loss_unclipped = -&mb_adv * &ratio;
        let pg_loss_clipped = -&mb_adv * ratio.clamp(1.0 - c.clip_epsilon, 1.0 + c.clip_epsilon);
        let pg_loss = pg_loss_unclipped
            .maximum(&pg_loss_clipped)
            .mean(Kind::Float);
        let v_loss = (&new_value - mb_targets).square().mean(Kind::Float);
        let entropy_loss = entropy.mean(Kind::Float);
        let loss = &pg_loss - c.entropy_coef * &entropy_loss + c.value_coef * &v_loss;

        match share {
            None => loss.backward(),
            Some(share) => (loss * share).backward(),
        }

        let share = share.unwrap_or(1.0);
        tch::no_grad(|| {
            stats.pg_loss += share * pg_loss.double_value(&[]);
            stats.v_loss += share * v_loss.double_value(&[]);
            stats.entropy += share * entropy_loss.double_value(&[]);
            stats.approx_kl += share
                * ((&ratio - 1.0) - &log_ratio)
                    .mean(Kind::Float)
                    .double_value(&[]);
            stats.clip_fraction += share
                * (&ratio - 1.0)
                    .abs()
                    .gt(c.clip_epsilon)
                    .to_kind(Kind::Float)
                    .mean(Kind::Float)
                    .double_value(&[]);
        });
    }

    /// Samples per micro-batch of a minibatch of `batch` (`None`: one pass).
    fn micro_batch_rows(&self, batch: usize) -> Option<usize> {
        self.config
            .micro_batch_rows(batch, self.dims.num_uavs * self.dims.num_users)
    }

    /// V of every row of `obs` without gradients, in slices of a micro-batch when the update's
    /// minibatches of `batch` have them (the whole rollout at once would hold T × M × K × d
    /// floats in the entity network).
    fn values(&self, obs: &Tensor, batch: usize) -> Tensor {
        tch::no_grad(|| match self.micro_batch_rows(batch) {
            None => self.nets.value(obs),
            Some(rows) => {
                let parts: Vec<Tensor> = obs
                    .split(rows as i64, 0)
                    .iter()
                    .map(|part| self.nets.value(part))
                    .collect();
                Tensor::cat(&parts, 0)
            }
        })
    }
}

impl UpdateStats {
    /// From sums over `steps` minibatch steps to their means.
    fn average_over(&mut self, steps: usize) {
        if steps > 0 {
            let n = steps as f64;
            self.pg_loss /= n;
            self.v_loss /= n;
            self.entropy /= n;
            self.approx_kl /= n;
            self.clip_fraction /= n;
        }
        self.steps = steps;
    }
}

/// 1 − Var(y − ŷ) / Var(y), as CleanRL logs it; NaN when y is constant.
pub fn explained_variance(predicted: &[f64], target: &[f64]) -> f64 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / v.len() as f64
    };
    let var_y = var(&mut target.iter().copied());
    if var_y == 0.0 || target.is_empty() {
        return f64::NAN;
    }
    let var_residual = var(&mut target.iter().zip(predicted).map(|(y, p)| y - p));
    1.0 - var_residual / var_y
}

/// A rollout as the update's tensors (first dimension: the T transitions).
struct UpdateBatch<'r> {
    /// `[T, D]`: for the whole rollout a view of its observations, for a minibatch a copy.
    obs: Tensor,
    /// `[T, M, N]` choices as i64.
    assignments: Tensor,
    /// `[T, M, C]` raw continuous samples.
    continuous: Tensor,
    /// `[T, M, N, K + 1]` options allowed by the stored masks.
    allowed: Tensor,
    /// `[T, M]` behaviour log-probs.
    log_probs_old: Tensor,
    /// `[T]` GAE advantages.
    advantages: Tensor,
    /// `[T]` critic targets.
    targets: Tensor,
    /// 1 − Var(targets − V) / Var(targets) of the critic before the update.
    explained_variance: f64,
    /// The rollout whose observations `obs` may view: the batch must not outlive it.
    rollout: std::marker::PhantomData<&'r Rollout>,
}

/// `observations` (rows × `d`) as a `[rows, d]` tensor over their own memory, without a copy:
/// the update's one read of the rollout's observations. [`Observations`] start at libtorch's
/// own alignment, so the kernels see what a copied tensor would show them (same values, same
/// strides, same alignment) and round the same way.
fn view_observations(observations: &Observations, d: i64) -> Tensor {
    assert!(
        (observations.as_ptr() as usize).is_multiple_of(ALIGNMENT_BYTES),
        "observations aligned for a tensor"
    );
    let rows = observations.len() as i64 / d;
    assert_eq!(
        rows * d,
        observations.len() as i64,
        "whole observations of {d} values"
    );
    // SAFETY: the pointer is valid for rows × d initialised f32s; the tensor is kept in an
    // `UpdateBatch<'r>` that cannot outlive the rollout it borrows from, and nothing writes
    // to it (the update reads it through `value` and `index_select`, which allocate their
    // results).
    unsafe {
        Tensor::from_blob(
            observations.as_ptr().cast::<u8>(),
            &[rows, d],
            &[d, 1],
            Kind::Float,
            Device::Cpu,
        )
    }
}

impl<'r> UpdateBatch<'r> {
    /// The `len` rows from `start` (a micro-batch) of every tensor, as views.
    fn narrow(&self, start: i64, len: i64) -> UpdateBatch<'r> {
        self.map_rows(|t| t.narrow(0, start, len))
    }

    /// The rows `index` (a minibatch) of every tensor.
    fn rows(&self, index: &Tensor) -> UpdateBatch<'r> {
        self.map_rows(|t| t.index_select(0, index))
    }

    /// `pick` applied to every tensor (each's first dimension is the transitions).
    fn map_rows(&self, pick: impl Fn(&Tensor) -> Tensor) -> UpdateBatch<'r> {
        UpdateBatch {
            obs: pick(&self.obs),
            assignments: pick(&self.assignments),
            continuous: pick(&self.continuous),
            allowed: pick(&self.allowed),
            log_probs_old: pick(&self.log_probs_old),
            advantages: pick(&self.advantages),
            targets: pick(&self.targets),
            explained_variance: self.explained_variance,
            rollout: std::marker::PhantomData,
        }
    }
}

/// Sets every parameter from a seeded RNG in layout order: by default as PyTorch's
/// `nn.Linear` does from its own (weights and biases uniform in ±1/√fan_in), with
/// `init = "orthogonal"` as CleanRL does; log-stds `initial_log_std` either way.
fn initialise(vs: &VarStore, layout: &WeightsLayout, config: &MahppoConfig) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(config.seed);
    let initial_log_std = config.initial_log_std as f32;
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
            let mut values = if name.ends_with("log_std") {
                vec![initial_log_std; n]
            } else {
                match config.init {
                    Init::Uniform => {
                        let prefix = name.rsplit_once('.').map_or(name.as_str(), |(p, _)| p);
                        let fan_in = fan_in.get(prefix).copied();
                        uniform_values(fan_in.unwrap_or(shape[shape.len() - 1]), n, &mut rng)
                    }
                    Init::Orthogonal => orthogonal_values(name, shape, &mut rng),
                }
            };
            // State-dependent log-std heads start at `initial_log_std` for every state, as the
            // state-independent parameter does: the bias at it, the weights 100× smaller
            // (drawn all the same, so every other tensor gets the same values).
            if name.ends_with("_log_std.bias") {
                values.fill(initial_log_std);
            } else if name.ends_with("_log_std.weight") {
                values.iter_mut().for_each(|x| *x *= 0.01);
            }
            let mut t = vars[name].shallow_clone();
            t.copy_(&Tensor::from_slice(&values).view(shape.as_slice()));
        }
    });
}

/// `nn.Linear`'s default: uniform in ±1/√fan_in, the fan-in `in` of the layer's `[G, in, out]`
/// weight for the weight and for its bias.
fn uniform_values(fan_in: i64, n: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    use rand::Rng;
    let bound = 1.0 / (fan_in as f64).sqrt();
    (0..n)
        .map(|_| rng.random_range(-bound..bound) as f32)
        .collect()
}

/// CleanRL's `layer_init`: for each group an orthogonal `[in, out]` weight (QR of a Gaussian
/// matrix, signs fixed by R's diagonal as `torch.nn.init.orthogonal_`), times the gain of the
/// layer's role; biases 0.
fn orthogonal_values(name: &str, shape: &[i64], rng: &mut Xoshiro256PlusPlus) -> Vec<f32> {
    let n = shape.iter().product::<i64>() as usize;
    if name.ends_with(".bias") {
        return vec![0.0; n];
    }
    let (groups, rows, cols) = (shape[0], shape[1], shape[2]);
    let gain = if name.starts_with("critic.out") {
        1.0
    } else if name.contains("trunk") || name.contains("branches") || name.contains("hidden") {
        std::f64::consts::SQRT_2
    } else {
        // The five policy heads (and the state-dependent log-std heads, scaled again above).
        0.01
    };
    let mut values = Vec::with_capacity(n);
    for _ in 0..groups {
        let gaussian: Vec<f32> = (0..rows * cols)
            .map(|_| StandardNormal.sample(rng))
            .collect();
        // QR wants the tall orientation; a wide matrix is the transpose of a tall one.
        let tall = rows >= cols;
        let a = Tensor::from_slice(&gaussian).view([rows, cols]);
        let a = if tall { a } else { a.tr() };
        let (q, r) = Tensor::linalg_qr(&a, "reduced");
        let q = q * r.diagonal(0, 0, 1).sign().unsqueeze(0);
        let q = if tall { q } else { q.tr() };
        let q: Vec<f32> = Vec::try_from((q * gain).contiguous().view(-1)).expect("f32");
        values.extend(q);
    }
    values
}

/// Steps every env of `envs` `steps` times with `agent`'s stochastic policy and writes the
/// transitions into `batch` (rows step-major: row s·E + e), the observations after the last
/// step and the episodes that finished. What an actor does between two fragments.
pub fn collect_batch(
    agent: &Agent,
    envs: &mut swarm_env::VecEnv,
    steps: usize,
    rng: &mut Xoshiro256PlusPlus,
    batch: &mut Batch,
) -> Result<(), swarm_env::vec_env::VecStepError> {
    let num_envs = envs.num_envs();
    let dims = *agent.dims();
    batch.clear(num_envs);
    // With the observation extras the batch stores each observation without its distances
    // (and the positions they follow from), so the policy acts on a copy of the whole ones;
    // otherwise on the batch's rows, each observation copied once from the env.
    let mut whole = Vec::with_capacity(if dims.has_distances() {
        num_envs * dims.observation_len
    } else {
        0
    });
    for _ in 0..steps {
        let t = &mut batch.transitions;
        let start = t.observations.len();
        whole.clear();
        for env in envs.envs() {
            distances::store(env, &dims, &mut t.observations, &mut t.positions);
            if dims.has_distances() {
                whole.extend(env.observation().iter().map(|&x| x as f32));
            }
        }
        let acting = if dims.has_distances() {
            &whole[..]
        } else {
            &t.observations[start..]
        };
        let sampled = agent.act_f32(acting, false, rng);
        let step = envs.step(&sampled.actions)?;
        let t = &mut batch.transitions;
        t.assignments.extend_from_slice(&sampled.assignments);
        t.continuous.extend_from_slice(&sampled.continuous);
        t.log_probs.extend_from_slice(&sampled.log_probs);
        t.start_masks.extend_from_slice(&sampled.start_masks);
        t.rewards.extend(step.rewards.iter().map(|&r| r as f32));
        t.dones.extend(step.dones.iter().map(|&d| u8::from(d)));
        batch
            .episodes
            .extend(step.finished.iter().map(|f| EpisodeRecord {
                env_id: f.env_index as u32,
                episode: f.episode,
                metrics: f.metrics,
            }));
    }
    for env in envs.envs() {
        distances::store(
            env,
            &dims,
            &mut batch.next_observations,
            &mut batch.next_positions,
        );
    }
    Ok(())
}

/// Steps `envs` for `steps` slots with `agent`'s stochastic policy and returns the rollout
/// (one segment per env) — the single-process path, also used by tests and benches.
pub fn collect(
    agent: &Agent,
    envs: &mut swarm_env::VecEnv,
    steps: usize,
    rng: &mut Xoshiro256PlusPlus,
) -> Rollout {
    let dims = *agent.dims();
    let mut batch = Batch::with_capacity(&dims, envs.num_envs(), steps);
    collect_batch(agent, envs, steps, rng, &mut batch).expect("the policy's actions are valid");
    Rollout::from_runs(dims, &[vec![&batch]], usize::MAX).0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_observation_tensor_is_the_columns_memory_with_its_values() {
        let values: Vec<f32> = (0..3 * 37).map(|i| i as f32 / 7.0).collect();
        let column = Observations::from(values.as_slice());
        let t = view_observations(&column, 37);
        assert_eq!(t.size(), [3, 37]);
        assert_eq!(t.data_ptr() as usize, column.as_ptr() as usize, "no copy");
        let back = Vec::<f32>::try_from(t.view(-1)).unwrap();
        assert_eq!(back, values);
        // A tensor libtorch allocates for the same values starts at the same alignment.
        let owned = Tensor::from_slice(&values);
        assert!((owned.data_ptr() as usize).is_multiple_of(ALIGNMENT_BYTES));
    }
}
