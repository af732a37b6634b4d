//! Behaviour cloning of a reference policy before PPO (beyond the paper; issue 12,
//! `mahppo.imitation`).
//!
//! The learned swarms of the study fly straight lines far from their GUs while
//! `heuristic-loiter` circles each cluster's centroid. Cloning the heuristic first asks
//! whether PPO keeps a good positioning once it has one. Two steps, both deterministic given
//! the seed:
//! 1. [`record`]: run episodes stepped by the reference policy (or, in a DAgger round, by the
//!    learner) and keep, per slot, the observation, the reference's assignment for it (with
//!    the sequential mask of eq. 33 before each choice), its continuous action read back into
//!    the policy's squashed coordinates, and the discounted return-to-go.
//! 2. [`imitate`]: fit the actors' *modes* to those actions (cross-entropy on the assignments
//!    and on the power shares, squared error on speed and polar angle in [0, 1], 1 − cos on
//!    the azimuth, since it lives on a circle) and the critic to the returns, with its own
//!    Adam, in minibatches of B. The standard deviations are not fitted: PPO then starts from
//!    the heuristic's behaviour with the configured exploration noise.
//!
//! [`clone_reference`] runs both: the reference's own episodes, then the DAgger rounds.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::mask::AssignmentMask;
use swarm_env::policy::Policy;
use swarm_env::{JointAction, SwarmEnv};
use tch::{Kind, Tensor};

use crate::adam::Adam;
use crate::config::MahppoConfig;
use crate::continuous::{AzimuthFrom, ContinuousMap};
use crate::policy::{allowed_mask, MASKED_LOGIT};
use crate::ppo::Agent;

/// Salt of the reference episodes' seeds, so they are none of the actors' training episodes.
const EPISODE_SEED_SALT: u64 = 0x1a1b_c10e_0000_0001;

/// Smallest share target: the heuristic spends no power on the unused share, and a target
/// of exactly 0 would ask for an infinitely negative logit.
const MIN_SHARE: f64 = 1e-4;

/// Why imitation could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ImitationError {
    /// The scenario is invalid for the environment.
    #[error("imitation: the scenario is invalid: {0}")]
    Scenario(#[from] swarm_env::ConfigError),
    /// The policy stepping a recorded episode produced an action the environment refused.
    #[error("imitation: an action was refused while recording: {0}")]
    Step(#[from] swarm_env::StepError),
}

/// The seed of reference episode `episode` for a run seeded `config_seed` (`mahppo.seed`).
pub fn episode_seed(config_seed: u64, episode: u64) -> u64 {
    swarm_env::vec_env::episode_seed(config_seed ^ EPISODE_SEED_SALT, 0, episode)
}

/// A reference policy's slots, in the layouts [`imitate`] fits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Demonstrations {
    /// `[T, D]` observations.
    pub observations: Vec<f32>,
    /// `[T, M, N]` choices, K = idle.
    pub assignments: Vec<i64>,
    /// `[T, W]` taken-GU bitsets before each slot's first choice (the later ones follow from
    /// the choices, eq. 33: [`allowed_mask`]).
    pub start_masks: Vec<u64>,
    /// `[T, M, N + 1]` power shares p_n / p_max and the unspent share, each at least
    /// [`MIN_SHARE`] and renormalised to sum 1.
    pub power_shares: Vec<f32>,
    /// `[T, M]` speed / v_max ∈ [0, 1].
    pub speed: Vec<f32>,
    /// `[T, M]` the angle the azimuth output must produce: θ, or θ − β (the turn from the
    /// served GUs' bearing) under `azimuth = "toward_served"`.
    pub azimuth_rad: Vec<f32>,
    /// `[T, M]` (φ − π/3) / (π/3) ∈ [0, 1].
    pub polar: Vec<f32>,
    /// `[T]` discounted return-to-go of the policy that stepped (γ of the config).
    pub returns: Vec<f32>,
    /// `[T]` 1 where the reference policy stepped, 0 where the learner did: the critic is
    /// fitted to the reference's returns only.
    pub value_weights: Vec<f32>,
    /// Mean undiscounted episode return of the policy that stepped.
    pub mean_episode_return: f64,
}

impl Demonstrations {
    /// Slots held.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    /// Appends `other`'s slots (DAgger's aggregation).
    pub fn extend(&mut self, other: &Demonstrations) {
        self.observations.extend_from_slice(&other.observations);
        self.assignments.extend_from_slice(&other.assignments);
        self.start_masks.extend_from_slice(&other.start_masks);
        self.power_shares.extend_from_slice(&other.power_shares);
        self.speed.extend_from_slice(&other.speed);
        self.azimuth_rad.extend_from_slice(&other.azimuth_rad);
        self.polar.extend_from_slice(&other.polar);
        self.returns.extend_from_slice(&other.returns);
        self.value_weights.extend_from_slice(&other.value_weights);
    }
}

/// Who steps the environment while the reference policy labels the slots.
pub enum Driver<'a> {
    /// The reference policy itself (behaviour cloning).
    Reference,
    /// The agent's sampled policy, as PPO will act (a DAgger round: the reference labels the
    /// states the learner reaches, so its mistakes are corrected where it makes them).
    Learner(&'a Agent, &'a mut Xoshiro256PlusPlus),
}

/// Runs episodes `first_episode..first_episode + episodes` of `env`'s scenario (seeds from
/// `config.seed`), stepped by `driver`, and records every slot for [`imitate`] with the
/// action `reference` takes on its observation.
pub fn record(
    env: &swarm_env::Config,
    config: &MahppoConfig,
    reference: &mut dyn Policy,
    first_episode: u64,
    episodes: usize,
    mut driver: Driver<'_>,
) -> Result<Demonstrations, ImitationError> {
    let mut sim = SwarmEnv::new(env.clone())?;
    let k = env.num_users;
    let layout = swarm_env::observation::ObservationLayout::new(env);
    let map = ContinuousMap::new(env, config);
    let mut demos = Demonstrations::default();
    let mut action = JointAction::idle(env);
    let start_mask = AssignmentMask::new(k);
    let mut total_return = 0.0;
    for episode in first_episode..first_episode + episodes as u64 {
        let seed = episode_seed(config.seed, episode);
        reference.reset(seed);
        sim.reset(seed);
        let mut rewards = Vec::new();
        loop {
            let obs = sim.observation();
            demos.observations.extend(obs.iter().map(|&x| x as f32));
            reference.act(obs, &mut action);
            // Nothing is held back at a slot's start here; the environment checks the
            // reference's choices against eq. 33 in `step`.
            demos.start_masks.extend_from_slice(start_mask.taken_bits());
            for (m, uav) in action.uavs.iter().enumerate() {
                for &option in &uav.assignment {
                    demos.assignments.push(option.unwrap_or(k) as i64);
                }
                label_continuous(&mut demos, &map, &layout, m, uav);
            }
            let t = match &mut driver {
                Driver::Reference => sim.step(&action)?,
                Driver::Learner(agent, rng) => {
                    let sampled = agent.act(obs, false, *rng);
                    sim.step(&sampled.actions[0])?
                }
            };
            rewards.push(t.reward);
            if t.done {
                break;
            }
        }
        total_return += rewards.iter().sum::<f64>();
        demos
            .returns
            .extend(discounted_returns(&rewards, config.gamma));
    }
    let weight = match driver {
        Driver::Reference => 1.0,
        Driver::Learner(..) => 0.0,
    };
    demos.value_weights = vec![weight; demos.returns.len()];
    demos.mean_episode_return = total_return / episodes.max(1) as f64;
    Ok(demos)
}

/// Appends UAV `m`'s continuous targets to `demos`: the inverse of the policy's
/// parametrisation (power shares, speed, azimuth, polar angle in the unit ranges the squash
/// maps from), read against the last observation row recorded.
fn label_continuous(
    demos: &mut Demonstrations,
    map: &ContinuousMap,
    layout: &swarm_env::observation::ObservationLayout,
    m: usize,
    uav: &swarm_env::UavAction,
) {
    // A turn is from the angle the sampler reads off the f32 observation.
    let row = &demos.observations[demos.observations.len() - layout.len()..];
    let reference_rad = map.azimuth.reference_rad(row, layout, m, &uav.assignment);
    let labels = map.labels(uav, reference_rad, MIN_SHARE);
    demos.power_shares.extend_from_slice(&labels.power_shares);
    demos.speed.push(labels.speed);
    demos.azimuth_rad.push(labels.azimuth_rad);
    demos.polar.push(labels.polar);
}

/// Σ γ^j r_{t+j} for every slot of one episode's rewards.
fn discounted_returns(rewards: &[f64], gamma: f64) -> Vec<f32> {
    let mut ret = 0.0;
    let mut returns = vec![0.0f32; rewards.len()];
    for (r, out) in rewards.iter().zip(returns.iter_mut()).rev() {
        ret = r + gamma * ret;
        *out = ret as f32;
    }
    returns
}

/// The losses of one pass over the demonstrations, averaged over its minibatches.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ImitationStats {
    /// Round: 0 on the reference's own episodes, r ≥ 1 after the r-th DAgger aggregation.
    pub round: usize,
    /// Pass (1-based) within the round.
    pub epoch: usize,
    /// Cross-entropy of the reference assignments, summed over the M · N heads.
    pub assignment_ce: f64,
    /// Cross-entropy of the reference power shares, summed over the M UAVs.
    pub power_ce: f64,
    /// Squared error of speed / v_max plus that of the polar angle in [0, 1], over the UAVs.
    pub motion_se: f64,
    /// 1 − cos of the azimuth error, summed over the UAVs.
    pub azimuth_loss: f64,
    /// Critic MSE on the returns.
    pub value_mse: f64,
    /// Fraction of assignment heads whose mode is the reference's choice.
    pub assignment_accuracy: f64,
}

/// The whole of `mahppo.imitation` on `agent`: the reference's own `imitation_episodes`
/// episodes fitted for `imitation_epochs` passes, then `imitation_rounds` DAgger rounds, each
/// adding `imitation_episodes` episodes stepped by the agent's sampled policy and labelled
/// by the reference, and fitting the aggregate again. Returns every pass's losses and the
/// mean return of each round's stepping policy (round 0: the reference's).
pub fn clone_reference(
    agent: &mut Agent,
    env: &swarm_env::Config,
    reference: &mut dyn Policy,
) -> Result<(Vec<ImitationStats>, Vec<f64>), ImitationError> {
    let c = agent.config().clone();
    let episodes = c.imitation_episodes;
    let mut demos = record(env, &c, reference, 0, episodes, Driver::Reference)?;
    let mut returns = vec![demos.mean_episode_return];
    tracing::info!(
        slots = demos.len(),
        reference_return = format!("{:.3}", demos.mean_episode_return),
        "imitation: the reference's episodes recorded; fitting"
    );
    let mut stats = imitate(agent, &demos, 0);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(c.seed ^ EPISODE_SEED_SALT ^ 1);
    for round in 1..=c.imitation_rounds {
        let first = (round * episodes) as u64;
        let more = record(
            env,
            &c,
            reference,
            first,
            episodes,
            Driver::Learner(agent, &mut rng),
        )?;
        tracing::info!(
            round,
            slots = demos.len() + more.len(),
            learner_return = format!("{:.3}", more.mean_episode_return),
            "imitation: DAgger episodes recorded; fitting the aggregate"
        );
        returns.push(more.mean_episode_return);
        demos.extend(&more);
        stats.extend(imitate(agent, &demos, round));
    }
    Ok((stats, returns))
}

/// Fits `agent`'s actors and critic to `demos` for `config.imitation_epochs` passes; returns
/// each pass's losses (labelled `round`). Leaves the PPO optimiser and the update count
/// untouched.
pub fn imitate(agent: &mut Agent, demos: &Demonstrations, round: usize) -> Vec<ImitationStats> {
    let c = agent.config().clone();
    if demos.is_empty() {
        return Vec::new();
    }
    let targets = Targets::of(demos, agent);
    let mut adam = Adam::new(
        agent.parameters(),
        c.imitation_learning_rate,
        c.adam_beta1,
        c.adam_beta2,
        c.adam_eps,
    );
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(c.seed ^ EPISODE_SEED_SALT);
    let batch = c.minibatch_size.min(demos.len());
    let steps_per_epoch = demos.len() / batch;
    let mut order: Vec<i64> = (0..demos.len() as i64).collect();
    let mut all_stats = Vec::with_capacity(c.imitation_epochs);
    adam.zero_grad();
    for epoch in 1..=c.imitation_epochs {
        order.shuffle(&mut rng);
        let mut stats = ImitationStats {
            round,
            epoch,
            ..ImitationStats::default()
        };
        for step in 0..steps_per_epoch {
            let idx = Tensor::from_slice(&order[step * batch..(step + 1) * batch]);
            let losses = targets.losses(agent, &idx, agent.bounds().continuous.azimuth);
            let loss = &losses.assignment_ce
                + &losses.power_ce
                + &losses.motion_se
                + &losses.azimuth_loss
                + c.value_coef * &losses.value_mse;
            loss.backward();
            adam.step(c.max_grad_norm);
            tch::no_grad(|| stats.add(&losses));
        }
        stats.average_over(steps_per_epoch.max(1));
        tracing::info!(
            round,
            epoch,
            of = c.imitation_epochs,
            assignment_ce = format!("{:.4}", stats.assignment_ce),
            assignment_accuracy = format!("{:.3}", stats.assignment_accuracy),
            power_ce = format!("{:.4}", stats.power_ce),
            motion_se = format!("{:.4}", stats.motion_se),
            azimuth_loss = format!("{:.4}", stats.azimuth_loss),
            value_mse = format!("{:.4}", stats.value_mse),
            "imitation pass done"
        );
        all_stats.push(stats);
    }
    all_stats
}

/// The demonstrations as tensors: what the clone is fitted to.
struct Targets {
    obs: Tensor,
    assignments: Tensor,
    /// The options the mask allowed at each choice.
    allowed: Tensor,
    power: Tensor,
    shares: i64,
    speed: Tensor,
    azimuth: Tensor,
    polar: Tensor,
    returns: Tensor,
    value_weights: Tensor,
}

/// One minibatch's losses (each a scalar tensor), and the log-probabilities and choices
/// behind the assignment accuracy.
struct Losses {
    assignment_ce: Tensor,
    power_ce: Tensor,
    motion_se: Tensor,
    azimuth_loss: Tensor,
    value_mse: Tensor,
    log_p: Tensor,
    choice: Tensor,
}

impl Targets {
    fn of(demos: &Demonstrations, agent: &Agent) -> Self {
        let layout = agent.nets().layout;
        let (m, n, d) = (
            layout.num_uavs,
            layout.num_subcarriers,
            layout.observation_len,
        );
        let t_len = demos.len() as i64;
        let shares = (demos.power_shares.len() as i64) / (t_len * m);
        let assignments = Tensor::from_slice(&demos.assignments).view([t_len, m, n]);
        let allowed = allowed_mask(&demos.start_masks, &demos.assignments, &layout);
        Self {
            obs: Tensor::from_slice(&demos.observations).view([t_len, d]),
            assignments,
            allowed,
            power: Tensor::from_slice(&demos.power_shares).view([t_len, m, shares]),
            shares,
            speed: Tensor::from_slice(&demos.speed).view([t_len, m]),
            azimuth: Tensor::from_slice(&demos.azimuth_rad).view([t_len, m]),
            polar: Tensor::from_slice(&demos.polar).view([t_len, m]),
            returns: Tensor::from_slice(&demos.returns),
            value_weights: Tensor::from_slice(&demos.value_weights),
        }
    }

    /// The losses on the rows `idx`: cross-entropy of the assignments and power shares,
    /// squared error of speed and polar angle, 1 − cos of the azimuth error, and the
    /// critic's weighted squared error against the returns.
    fn losses(&self, agent: &Agent, idx: &Tensor, azimuth: AzimuthFrom) -> Losses {
        let n = agent.nets().layout.num_subcarriers;
        let mb_obs = self.obs.index_select(0, idx);
        let (logits, mean, _) = agent.nets().policy(&mb_obs);
        let mb_allowed = self.allowed.index_select(0, idx);
        let choice = self.assignments.index_select(0, idx);
        let log_p = logits
            .masked_fill(&mb_allowed.logical_not(), MASKED_LOGIT)
            .log_softmax(-1, Kind::Float);
        let chosen = log_p
            .gather(-1, &choice.unsqueeze(-1), false)
            .squeeze_dim(-1);
        let assignment_ce = -chosen
            .sum_dim_intlist([-1, -2].as_slice(), false, Kind::Float)
            .mean(Kind::Float);
        let share_log_p = mean.narrow(-1, 0, self.shares).log_softmax(-1, Kind::Float);
        let power_ce = -(self.power.index_select(0, idx) * share_log_p)
            .sum_dim_intlist([-1, -2].as_slice(), false, Kind::Float)
            .mean(Kind::Float);
        let sq = |x: Tensor, target: &Tensor| {
            (x - target.index_select(0, idx))
                .square()
                .sum_dim_intlist(-1, false, Kind::Float)
                .mean(Kind::Float)
        };
        let motion_se = sq(mean.select(-1, n + 1).sigmoid(), &self.speed)
            + sq(mean.select(-1, n + 3).sigmoid(), &self.polar);
        let azimuth_error =
            azimuth.offset_tensor(&mean.select(-1, n + 2)) - self.azimuth.index_select(0, idx);
        let azimuth_loss = (azimuth_error.cos().neg() + 1.0)
            .sum_dim_intlist(-1, false, Kind::Float)
            .mean(Kind::Float);
        let w = self.value_weights.index_select(0, idx);
        let value_mse =
            ((agent.nets().value(&mb_obs) - self.returns.index_select(0, idx)).square() * &w)
                .sum(Kind::Float)
                / w.sum(Kind::Float).clamp_min(1.0);
        Losses {
            assignment_ce,
            power_ce,
            motion_se,
            azimuth_loss,
            value_mse,
            log_p,
            choice,
        }
    }
}

impl ImitationStats {
    /// Adds a minibatch's losses and assignment accuracy (the mode's agreement).
    fn add(&mut self, l: &Losses) {
        self.assignment_ce += l.assignment_ce.double_value(&[]);
        self.power_ce += l.power_ce.double_value(&[]);
        self.motion_se += l.motion_se.double_value(&[]);
        self.azimuth_loss += l.azimuth_loss.double_value(&[]);
        self.value_mse += l.value_mse.double_value(&[]);
        let mode = l.log_p.argmax(-1, false);
        self.assignment_accuracy += mode
            .eq_tensor(&l.choice)
            .to_kind(Kind::Float)
            .mean(Kind::Float)
            .double_value(&[]);
    }

    /// Divides the sums of [`ImitationStats::add`] by the `steps` minibatches.
    fn average_over(&mut self, steps: usize) {
        let k = steps as f64;
        for v in [
            &mut self.assignment_ce,
            &mut self.power_ce,
            &mut self.motion_se,
            &mut self.azimuth_loss,
            &mut self.value_mse,
            &mut self.assignment_accuracy,
        ] {
            *v /= k;
        }
    }
}
