//! The masked hybrid policy (SPEC §7, eq. 33–34): sampling joint actions and re-evaluating
//! stored ones.
//!
//! Sampling runs one forward pass per network, copies the logits and Gaussian parameters out,
//! and draws everything in plain Rust: the mask changes which options are allowed, not the
//! logits, so the nine sequential masked categorical draws need no libtorch calls. Evaluation
//! recomputes the same log-probabilities in libtorch (with gradients) from the stored choices,
//! raw samples and masks; the two agree to 1e-5.
//!
//! The log-probability of a continuous action is that of its raw Gaussian sample; the squash
//! into the physical range ([`squash`]) is part of how the environment reads the action, the
//! same for the old and the new policy, so it cancels in the PPO ratio.

use std::f64::consts::{FRAC_PI_3, PI, TAU};

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_env::mask::AssignmentMask;
use swarm_env::{JointAction, UavAction};
use tch::{Kind, Tensor};

use crate::config::{Azimuth, Idle, MahppoConfig, PowerShares, Squash};
use crate::network::{gaussian_log_prob, ActionLayout, Networks};

/// Logit given to masked-out options in evaluation: finite, so 0 · logit stays 0 in the entropy.
pub const MASKED_LOGIT: f64 = -1e8;

const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_8;

/// What [`sample`] produced for a batch of observations, in the fragment column layouts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sampled {
    /// One physical joint action per observation.
    pub actions: Vec<JointAction>,
    /// `[B, M, N]` choices, K = idle.
    pub assignments: Vec<u16>,
    /// `[B, M, C]` raw continuous samples (before squashing).
    pub continuous: Vec<f32>,
    /// `[B, M]` log-prob of each agent's whole action.
    pub log_probs: Vec<f32>,
    /// `[B, M, N, W]` taken-GU bitsets before each choice.
    pub masks: Vec<u64>,
}

/// How raw samples become physical actions: the ranges they are squashed into and the
/// parametrisation options of [`MahppoConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionBounds {
    /// p_max (W).
    pub p_max_w: f64,
    /// v_max (m/s).
    pub v_max_mps: f64,
    /// Azimuth parametrisation.
    pub azimuth: Azimuth,
    /// Which raw values share the power budget.
    pub power_shares: PowerShares,
    /// Sigmoid/softmax or clipped-linear squashing.
    pub squash: Squash,
    /// When idle is an assignment option.
    pub idle: Idle,
    /// The area X × Y (m), to read positions back from the observation (`toward_served`).
    pub area_m: [f64; 2],
    /// The fairness hold-back margin, if any (`hold_back_margin`).
    pub hold_back_margin: Option<f64>,
}

impl ActionBounds {
    /// The bounds of a `swarm-env` scenario under `config`'s parametrisation.
    pub fn new(env: &swarm_env::Config, config: &MahppoConfig) -> Self {
        Self {
            p_max_w: env.p_max_w,
            v_max_mps: env.v_max_mps,
            azimuth: config.azimuth,
            power_shares: config.power_shares,
            squash: config.action_squash,
            idle: config.idle,
            area_m: [env.area_x_m, env.area_y_m],
            hold_back_margin: config.hold_back_margin,
        }
    }

    /// The raw power shares squashed: N + 1 (the last unused) or N.
    fn shares(&self, n: usize) -> usize {
        match self.power_shares {
            PowerShares::WithIdle => n + 1,
            PowerShares::Subcarriers => n,
        }
    }

    /// A raw value onto [0, 1].
    fn unit(&self, x: f32) -> f64 {
        let x = f64::from(x);
        match self.squash {
            Squash::Sigmoid => sigmoid(x),
            Squash::Clip => (0.5 * (x + 1.0)).clamp(0.0, 1.0),
        }
    }
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Squashes one agent's raw continuous values (N + 1 power shares, speed, azimuth, polar) into
/// the physical ranges of SPEC §2/§4. By default: powers p_max · softmax over the N + 1 shares
/// (the last unused, so Σ p ≤ p_max), speed v_max · σ(x) ∈ [0, v_max], azimuth 2π · σ(x)
/// wrapped into [0, 2π), polar π/3 + (π/3) σ(x) ∈ [π/3, 2π/3]; `bounds` holds the
/// alternatives (softmax over N shares, θ = π x mod 2π or a turn π (2σ(x) − 1) from
/// `reference_rad`, clip((x + 1)/2, 0, 1) for σ). `reference_rad` is what a turn starts from:
/// the UAV's current heading under `turn`, the bearing to its served GUs
/// ([`served_bearing_rad`]) under `toward_served`; the other parametrisations ignore it.
pub fn squash(raw: &[f32], bounds: &ActionBounds, reference_rad: f64, uav: &mut UavAction) {
    let n = uav.power_w.len();
    let shares = &raw[..bounds.shares(n)];
    match bounds.squash {
        Squash::Sigmoid => {
            let max = shares
                .iter()
                .fold(f64::NEG_INFINITY, |m, &s| m.max(f64::from(s)));
            let total: f64 = shares.iter().map(|&s| (f64::from(s) - max).exp()).sum();
            for (p, &s) in uav.power_w.iter_mut().zip(shares) {
                *p = bounds.p_max_w * (f64::from(s) - max).exp() / total;
            }
        }
        Squash::Clip => {
            let total: f64 = shares.iter().map(|&s| bounds.unit(s)).sum();
            let scale = bounds.p_max_w / total.max(1.0);
            for (p, &s) in uav.power_w.iter_mut().zip(shares) {
                *p = scale * bounds.unit(s);
            }
        }
    }
    let [speed, azimuth, polar] = [raw[n + 1], raw[n + 2], raw[n + 3]];
    uav.speed_mps = bounds.v_max_mps * bounds.unit(speed);
    // σ rounds to exactly 1 for large inputs; 2π is the same direction as 0.
    uav.azimuth_rad = match bounds.azimuth {
        Azimuth::Sigmoid => TAU * bounds.unit(azimuth),
        Azimuth::Circular => PI * f64::from(azimuth),
        Azimuth::Turn | Azimuth::TowardServed => {
            reference_rad + PI * (2.0 * bounds.unit(azimuth) - 1.0)
        }
    }
    .rem_euclid(TAU);
    // rem_euclid can round up to exactly 2π for tiny negative angles.
    if uav.azimuth_rad >= TAU {
        uav.azimuth_rad = 0.0;
    }
    uav.polar_rad = FRAC_PI_3 + FRAC_PI_3 * bounds.unit(polar);
}

/// Samples (or, with `deterministic`, takes the mode of) the joint action for each row of
/// `obs` (`[B, D]`), with the sequential mask over (m, n) in index order.
pub fn sample<R: Rng + ?Sized>(
    nets: &Networks,
    obs: &Tensor,
    bounds: &ActionBounds,
    deterministic: bool,
    rng: &mut R,
) -> Sampled {
    let heads = Heads::of(nets, obs);
    let layout = nets.layout;
    let (m_agents, n_sub, k) = (
        layout.num_agents as usize,
        layout.num_subcarriers as usize,
        layout.num_users as usize,
    );
    let (b, c_len) = (heads.rows, layout.continuous_len() as usize);
    let words = AssignmentMask::words_for(k);
    let mut out = Sampled {
        actions: Vec::with_capacity(b),
        assignments: Vec::with_capacity(b * m_agents * n_sub),
        continuous: Vec::with_capacity(b * m_agents * c_len),
        log_probs: Vec::with_capacity(b * m_agents),
        masks: Vec::with_capacity(b * m_agents * n_sub * words),
    };
    let rows = ObservationRows::of(obs, layout, bounds);
    let mut mask = AssignmentMask::new(k);
    let mut probs = vec![0.0f64; k + 1];
    for row in 0..b {
        mask.clear();
        if let (Some(margin), Some(o)) = (bounds.hold_back_margin, rows.row(row)) {
            hold_back(o, &rows.layout, margin, &mut mask);
        }
        let mut joint = JointAction {
            uavs: Vec::with_capacity(m_agents),
        };
        for m in 0..m_agents {
            let mut uav = UavAction::idle(n_sub);
            let agent = row * m_agents + m;
            let mut log_prob = choose_assignment(
                &heads,
                agent,
                bounds,
                deterministic,
                (&mut mask, &mut probs),
                rng,
                &mut uav,
                &mut out,
            );
            let c_base = agent * c_len;
            let s_base = (if heads.log_std_rows == 1 { 0 } else { row } * m_agents + m) * c_len;
            let start = out.continuous.len();
            sample_gaussians(
                &heads.mean[c_base..c_base + c_len],
                &heads.log_std[s_base..s_base + c_len],
                deterministic,
                nets.unused_continuous,
                rng,
                &mut out.continuous,
                &mut log_prob,
            );
            let reference_rad = rows.reference_rad(row, m, &uav.assignment, bounds);
            squash(&out.continuous[start..], bounds, reference_rad, &mut uav);
            out.log_probs.push(log_prob as f32);
            joint.uavs.push(uav);
        }
        out.actions.push(joint);
    }
    out
}

/// The policy heads' outputs for a batch of observations, as flat vectors.
struct Heads {
    /// B, the rows of the batch.
    rows: usize,
    /// `[B, M, N, K + 1]` assignment logits.
    logits: Vec<f32>,
    /// `[B, M, C]` Gaussian means.
    mean: Vec<f32>,
    /// `[1 or B, M, C]` log standard deviations.
    log_std: Vec<f32>,
    /// 1 when σ is a parameter shared by every row, B when it is a head.
    log_std_rows: usize,
}

impl Heads {
    fn of(nets: &Networks, obs: &Tensor) -> Self {
        let (logits, mean, log_std) = tch::no_grad(|| nets.policy(obs));
        let flat = |t: Tensor, what: &str| -> Vec<f32> {
            Vec::try_from(t.contiguous().view(-1)).unwrap_or_else(|_| panic!("f32 {what}"))
        };
        let log_std_rows = log_std.size()[0] as usize;
        Self {
            rows: obs.size()[0] as usize,
            logits: flat(logits, "logits"),
            mean: flat(mean, "means"),
            log_std: flat(log_std, "log-stds"),
            log_std_rows,
        }
    }
}

/// Chooses agent `agent`'s (a row's UAV's) subcarrier assignments in index order under the
/// sequential mask, recording the masks and choices in `out`; returns their log-probability.
#[allow(clippy::too_many_arguments)]
fn choose_assignment<R: Rng + ?Sized>(
    heads: &Heads,
    agent: usize,
    bounds: &ActionBounds,
    deterministic: bool,
    (mask, probs): (&mut AssignmentMask, &mut Vec<f64>),
    rng: &mut R,
    uav: &mut UavAction,
    out: &mut Sampled,
) -> f64 {
    let (n_sub, options) = (uav.assignment.len(), probs.len());
    let k = options - 1;
    let mut log_prob = 0.0f64;
    for n in 0..n_sub {
        out.masks.extend_from_slice(mask.taken_bits());
        let base = (agent * n_sub + n) * options;
        let (choice, lp) = choose_option(
            &heads.logits[base..base + options],
            mask,
            idle_allowed(bounds.idle, mask),
            deterministic,
            probs,
            rng,
        );
        log_prob += lp;
        let option = (choice < k).then_some(choice);
        mask.choose(option).expect("chosen among allowed options");
        uav.assignment[n] = option;
        out.assignments.push(choice as u16);
    }
    log_prob
}

/// The observation rows, read back when an option needs them: `azimuth = "turn"` turns from
/// each UAV's current heading (SPEC §6: v_x, v_y over v_max; the scale does not change the
/// angle), `"toward_served"` from the bearing to the GUs it was just assigned, and the
/// hold-back mask reads each GU's served share.
struct ObservationRows {
    values: Option<Vec<f32>>,
    layout: swarm_env::observation::ObservationLayout,
    observation_len: usize,
    relative: bool,
}

impl ObservationRows {
    fn of(obs: &Tensor, layout: ActionLayout, bounds: &ActionBounds) -> Self {
        let relative = matches!(bounds.azimuth, Azimuth::Turn | Azimuth::TowardServed);
        Self {
            values: (relative || bounds.hold_back_margin.is_some())
                .then(|| Vec::try_from(obs.contiguous().view(-1)).expect("f32 observations")),
            layout: swarm_env::observation::ObservationLayout {
                num_users: layout.num_users as usize,
                num_uavs: layout.num_agents as usize,
                extras: false,
            },
            observation_len: layout.observation_len as usize,
            relative,
        }
    }

    fn row(&self, row: usize) -> Option<&[f32]> {
        let d = self.observation_len;
        self.values.as_ref().map(|v| &v[row * d..(row + 1) * d])
    }

    /// The angle UAV `m`'s azimuth is measured from (0 for the paper's absolute azimuth).
    fn reference_rad(
        &self,
        row: usize,
        m: usize,
        assignment: &[Option<usize>],
        bounds: &ActionBounds,
    ) -> f64 {
        match self.row(row) {
            Some(o) if self.relative => match bounds.azimuth {
                Azimuth::TowardServed => {
                    served_bearing_rad(o, &self.layout, bounds.area_m, m, assignment)
                }
                _ => {
                    let v = self.layout.uav_velocity(m);
                    current_heading_rad(f64::from(o[v]), f64::from(o[v + 1]))
                }
            },
            _ => 0.0,
        }
    }
}

/// The horizontal bearing (rad, from the x axis) from UAV `m` to the centroid of the GUs
/// `assignment` gives its subcarriers, or to its nearest GU when it serves none; 0 when the
/// UAV is right above that point. Positions are read from one observation row `obs` (SPEC §6
/// layout) and scaled back to metres by `area_m` = (X, Y), so the angle is the physical one
/// when X ≠ Y.
pub fn served_bearing_rad(
    obs: &[f32],
    layout: &swarm_env::observation::ObservationLayout,
    area_m: [f64; 2],
    m: usize,
    assignment: &[Option<usize>],
) -> f64 {
    let position = |o: usize| {
        [
            f64::from(obs[o]) * area_m[0],
            f64::from(obs[o + 1]) * area_m[1],
        ]
    };
    let uav = position(layout.uav_position(m));
    let (mut sum, mut count) = ([0.0f64; 2], 0usize);
    // Eq. 33: a GU is on one subcarrier at most, so each counts once.
    for k in assignment.iter().flatten() {
        let g = position(layout.user(*k));
        sum = [sum[0] + g[0], sum[1] + g[1]];
        count += 1;
    }
    let target = if count > 0 {
        [sum[0] / count as f64, sum[1] / count as f64]
    } else {
        let distance2 = |g: [f64; 2]| (g[0] - uav[0]).powi(2) + (g[1] - uav[1]).powi(2);
        (0..layout.num_users)
            .map(|k| position(layout.user(k)))
            .min_by(|a, b| distance2(*a).total_cmp(&distance2(*b)))
            .unwrap_or(uav)
    };
    current_heading_rad(target[0] - uav[0], target[1] - uav[1])
}

/// Marks as taken in `mask` every GU [`swarm_env::policy::held_back`] holds back, its served
/// shares read from one observation row `obs` (`observation_extras` layout): the fairness
/// hold-back of `hold_back_margin`, heuristic-fair's rule.
pub fn hold_back(
    obs: &[f32],
    layout: &swarm_env::observation::ObservationLayout,
    margin: f64,
    mask: &mut AssignmentMask,
) {
    let share = |k: usize| f64::from(obs[layout.served_share(k)]);
    for k in swarm_env::policy::held_back(share, layout.num_users, margin) {
        mask.choose(Some(k)).expect("each GU once, in range");
    }
}

/// The heading atan2(v_y, v_x) of a horizontal velocity, 0 for none.
pub fn current_heading_rad(vx: f64, vy: f64) -> f64 {
    if vx == 0.0 && vy == 0.0 {
        0.0
    } else {
        vy.atan2(vx)
    }
}

/// Whether idle is an option for the next head, given the GUs `mask` says are taken.
fn idle_allowed(idle: Idle, mask: &AssignmentMask) -> bool {
    match idle {
        Idle::Always => true,
        Idle::LastResort => mask.available_count() == 0,
    }
}

/// One assignment head: the option chosen among those `mask` allows (idle, the last, where
/// `idle` says), by its masked softmax or, `deterministic`, its largest logit; and its
/// log-probability. `probs` is scratch of K + 1 entries.
fn choose_option<R: Rng + ?Sized>(
    l: &[f32],
    mask: &AssignmentMask,
    idle: bool,
    deterministic: bool,
    probs: &mut [f64],
    rng: &mut R,
) -> (usize, f64) {
    let options = l.len();
    let k = options - 1;
    let allowed = |o: usize| if o == k { idle } else { mask.is_available(o) };
    let max = (0..options)
        .filter(|&o| allowed(o))
        .fold(f64::NEG_INFINITY, |a, o| a.max(f64::from(l[o])));
    let mut total = 0.0;
    for (o, p) in probs.iter_mut().enumerate() {
        *p = if allowed(o) {
            (f64::from(l[o]) - max).exp()
        } else {
            0.0
        };
        total += *p;
    }
    let choice = if deterministic {
        (0..options)
            .filter(|&o| allowed(o))
            .max_by(|&a, &b| l[a].total_cmp(&l[b]).then(b.cmp(&a)))
            .expect("a free GU or idle is allowed")
    } else {
        let mut u = rng.random::<f64>() * total;
        let mut pick = k;
        for (o, &p) in probs.iter().enumerate() {
            if p > 0.0 {
                pick = o;
                if u < p {
                    break;
                }
                u -= p;
            }
        }
        pick
    };
    (choice, f64::from(l[choice]) - max - total.ln())
}

/// One agent's C raw continuous samples from N(mean, exp(log_std)²) (the means themselves when
/// `deterministic`), appended to `out`; each one's log-density is added to `log_prob` in turn
/// (the order of the sum is part of the recorded log-probability's exact value). The value
/// `unused` (if any) is not part of the action: it takes its mean and adds nothing.
fn sample_gaussians<R: Rng + ?Sized>(
    mean: &[f32],
    log_std: &[f32],
    deterministic: bool,
    unused: Option<usize>,
    rng: &mut R,
    out: &mut Vec<f32>,
    log_prob: &mut f64,
) {
    for (i, (&mu, &ls)) in mean.iter().zip(log_std).enumerate() {
        if unused == Some(i) {
            out.push(mu);
            continue;
        }
        let (mu, ls) = (f64::from(mu), f64::from(ls));
        let x = if deterministic {
            mu as f32
        } else {
            let eps: f64 = StandardNormal.sample(rng);
            (mu + ls.exp() * eps) as f32
        };
        let z = (f64::from(x) - mu) * (-ls).exp();
        *log_prob += -0.5 * z * z - ls - HALF_LOG_2PI;
        out.push(x);
    }
}

/// Expands taken-GU bitsets `[B, M, N, W]` into the allowed-options mask `[B, M, N, K + 1]`
/// (idle where `idle` allows it, as at sampling).
pub fn allowed_mask(masks: &[u64], layout: &ActionLayout, idle: Idle) -> Tensor {
    let k = layout.num_users as usize;
    let words = AssignmentMask::words_for(k);
    let heads = masks.len() / words;
    let mut allowed = Vec::with_capacity(heads * (k + 1));
    for h in 0..heads {
        let bits = &masks[h * words..(h + 1) * words];
        let start = allowed.len();
        allowed.extend((0..k).map(|u| bits[u / 64] & (1 << (u % 64)) == 0));
        let any_free = allowed[start..].iter().any(|&a| a);
        allowed.push(match idle {
            Idle::Always => true,
            Idle::LastResort => !any_free,
        });
    }
    Tensor::from_slice(&allowed).view([
        -1,
        layout.num_agents,
        layout.num_subcarriers,
        layout.options(),
    ])
}

/// Log-prob `[B, M]` and entropy `[B, M]` of stored actions under the current policy, and V(s)
/// `[B]`, with gradients. `assignments` `[B, M, N]` (i64), `raw` `[B, M, C]`, `allowed`
/// `[B, M, N, K + 1]` (bool).
pub fn evaluate(
    nets: &Networks,
    obs: &Tensor,
    assignments: &Tensor,
    raw: &Tensor,
    allowed: &Tensor,
) -> (Tensor, Tensor, Tensor) {
    let (logits, mean, log_std) = nets.policy(obs);
    let masked = logits.masked_fill(&allowed.logical_not(), MASKED_LOGIT);
    let log_p = masked.log_softmax(-1, Kind::Float);
    let chosen = log_p
        .gather(-1, &assignments.unsqueeze(-1), false)
        .squeeze_dim(-1);
    let discrete_log_prob = chosen.sum_dim_intlist(-1, false, Kind::Float);
    let discrete_entropy =
        -(log_p.exp() * &log_p).sum_dim_intlist([-1, -2].as_slice(), false, Kind::Float);
    let log_std = log_std.expand_as(&mean);
    let used = nets.used_continuous();
    let continuous_log_prob = gaussian_log_prob(raw, &mean, &log_std, used.as_ref());
    let mut entropy_terms = &log_std + (0.5 + HALF_LOG_2PI);
    if let Some(used) = &used {
        entropy_terms *= used;
    }
    let continuous_entropy = entropy_terms.sum_dim_intlist(-1, false, Kind::Float);
    let value = nets.value(obs);
    (
        discrete_log_prob + continuous_log_prob,
        discrete_entropy + continuous_entropy,
        value,
    )
}
