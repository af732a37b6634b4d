//! The masked hybrid policy (SPEC §7, eq. 33–34): sampling joint actions and re-evaluating
//! stored ones.
//!
//! Sampling runs one forward pass per network, copies the logits and Gaussian parameters out,
//! and draws everything in plain Rust: the mask changes which options are allowed, not the
//! logits, so the nine sequential masked categorical draws need no libtorch calls. Evaluation
//! recomputes the same log-probabilities in libtorch (with gradients) from the stored choices,
//! raw samples and each slot's starting mask; the two agree to 1e-5. The mask before every
//! later choice follows from that start and the choices before it (eq. 33), so a transition
//! stores W words for the slot, not M × N × W ([`allowed_mask`] replays them).
//!
//! The log-probability of a continuous action is that of its raw Gaussian sample; the squash
//! into the physical range ([`crate::continuous`]) is part of how the environment reads the
//! action, the same for the old and the new policy, so it cancels in the PPO ratio.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_env::mask::AssignmentMask;
use swarm_env::{JointAction, UavAction};
use tch::{Kind, Tensor};

use crate::config::MahppoConfig;
use crate::continuous::ContinuousMap;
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
    /// `[B, W]` taken-GU bitsets before each slot's first choice: the GUs the fairness
    /// hold-back masks out, zero without it.
    pub start_masks: Vec<u64>,
}

/// How raw samples become physical actions (the continuous parametrisation) and which GUs the
/// fairness hold-back masks out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionBounds {
    /// The continuous parametrisation.
    pub continuous: ContinuousMap,
    /// The fairness hold-back margin, if any (`hold_back_margin`).
    pub hold_back_margin: Option<f64>,
}

impl ActionBounds {
    /// The bounds of a `swarm-env` scenario under `config`'s parametrisation.
    pub fn new(env: &swarm_env::Config, config: &MahppoConfig) -> Self {
        Self {
            continuous: ContinuousMap::new(env, config),
            hold_back_margin: config.hold_back_margin,
        }
    }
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
    let (m_uavs, n_sub, k) = (
        layout.num_uavs as usize,
        layout.num_subcarriers as usize,
        layout.num_users as usize,
    );
    let (b, c_len) = (heads.rows, layout.continuous_len() as usize);
    let words = AssignmentMask::words_for(k);
    let mut out = Sampled {
        actions: Vec::with_capacity(b),
        assignments: Vec::with_capacity(b * m_uavs * n_sub),
        continuous: Vec::with_capacity(b * m_uavs * c_len),
        log_probs: Vec::with_capacity(b * m_uavs),
        start_masks: Vec::with_capacity(b * words),
    };
    let rows = ObservationRows::of(obs, layout, bounds);
    let mut mask = AssignmentMask::new(k);
    let mut probs = vec![0.0f64; k + 1];
    for row in 0..b {
        mask.clear();
        if let (Some(margin), Some(o)) = (bounds.hold_back_margin, rows.row(row)) {
            hold_back(o, &rows.layout, margin, &mut mask);
        }
        out.start_masks.extend_from_slice(mask.taken_bits());
        let mut joint = JointAction {
            uavs: Vec::with_capacity(m_uavs),
        };
        for m in 0..m_uavs {
            let mut uav = UavAction::idle(n_sub);
            let agent = row * m_uavs + m;
            let mut log_prob = choose_assignment(
                &heads,
                agent,
                deterministic,
                (&mut mask, &mut probs),
                rng,
                &mut uav,
                &mut out,
            );
            let c_base = agent * c_len;
            let s_base = (if heads.log_std_rows == 1 { 0 } else { row } * m_uavs + m) * c_len;
            let start = out.continuous.len();
            sample_gaussians(
                &heads.mean[c_base..c_base + c_len],
                &heads.log_std[s_base..s_base + c_len],
                deterministic,
                rng,
                &mut out.continuous,
                &mut log_prob,
            );
            let reference_rad = rows.reference_rad(row, m, &uav.assignment, bounds);
            bounds
                .continuous
                .squash(&out.continuous[start..], reference_rad, &mut uav);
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
/// sequential mask, recording the choices in `out`; returns their log-probability.
#[allow(clippy::too_many_arguments)]
fn choose_assignment<R: Rng + ?Sized>(
    heads: &Heads,
    agent: usize,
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
        let base = (agent * n_sub + n) * options;
        let (choice, lp) = choose_option(
            &heads.logits[base..base + options],
            mask,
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

/// The observation rows, read back when an option needs them: `azimuth = "toward_served"`
/// turns from the bearing to the GUs just assigned, and the hold-back mask reads each GU's
/// served share.
struct ObservationRows {
    values: Option<Vec<f32>>,
    layout: swarm_env::observation::ObservationLayout,
    observation_len: usize,
}

impl ObservationRows {
    fn of(obs: &Tensor, layout: ActionLayout, bounds: &ActionBounds) -> Self {
        let read =
            bounds.continuous.azimuth.reads_observation() || bounds.hold_back_margin.is_some();
        Self {
            values: read
                .then(|| Vec::try_from(obs.contiguous().view(-1)).expect("f32 observations")),
            layout: swarm_env::observation::ObservationLayout {
                num_users: layout.num_users as usize,
                num_uavs: layout.num_uavs as usize,
                extras: false,
            },
            observation_len: layout.observation_len as usize,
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
        self.row(row).map_or(0.0, |o| {
            bounds
                .continuous
                .azimuth
                .reference_rad(o, &self.layout, m, assignment)
        })
    }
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

/// One assignment head: the option chosen among those `mask` allows (and idle, the last, which
/// is always allowed: eq. 34), by its masked softmax or, `deterministic`, its largest logit; and its
/// log-probability. `probs` is scratch of K + 1 entries.
fn choose_option<R: Rng + ?Sized>(
    l: &[f32],
    mask: &AssignmentMask,
    deterministic: bool,
    probs: &mut [f64],
    rng: &mut R,
) -> (usize, f64) {
    let options = l.len();
    let k = options - 1;
    let allowed = |o: usize| o == k || mask.is_available(o);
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
fn sample_gaussians<R: Rng + ?Sized>(
    mean: &[f32],
    log_std: &[f32],
    deterministic: bool,
    rng: &mut R,
    out: &mut Vec<f32>,
    log_prob: &mut f64,
) {
    for (&mu, &ls) in mean.iter().zip(log_std) {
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

/// The allowed-options mask `[B, M, N, K + 1]` of stored slots (idle always allowed, as at
/// sampling): each slot's starting bitset `start_masks` `[B, W]` with every GU chosen before
/// a head (`assignments` `[B, M, N]`, in (m, n) order, K = idle) masked out, as the sequential
/// mask of eq. 33 did when the choices were sampled.
pub fn allowed_mask<A: Copy + Into<i64>>(
    start_masks: &[u64],
    assignments: &[A],
    layout: &ActionLayout,
) -> Tensor {
    let k = layout.num_users as usize;
    let words = AssignmentMask::words_for(k);
    let heads = (layout.num_uavs * layout.num_subcarriers) as usize;
    let rows = start_masks.len() / words;
    assert_eq!(
        assignments.len(),
        rows * heads,
        "one choice per head of each slot"
    );
    let mut allowed = vec![false; rows * heads * (k + 1)];
    let mut mask = AssignmentMask::new(k);
    let mut options = allowed.chunks_exact_mut(k + 1);
    for (start, choices) in start_masks
        .chunks_exact(words)
        .zip(assignments.chunks_exact(heads))
    {
        mask.set_taken_bits(start);
        for (&choice, out) in choices.iter().zip(&mut options) {
            mask.write_allowed(out);
            let choice: i64 = choice.into();
            if let Some(user) = usize::try_from(choice).ok().filter(|&u| u < k) {
                // A GU already taken stays taken (the update then gives it no probability).
                let _ = mask.choose(Some(user));
            }
        }
    }
    Tensor::from_slice(&allowed).view([
        -1,
        layout.num_uavs,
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
    let continuous_log_prob = gaussian_log_prob(raw, &mean, &log_std);
    let entropy_terms = &log_std + (0.5 + HALF_LOG_2PI);
    let continuous_entropy = entropy_terms.sum_dim_intlist(-1, false, Kind::Float);
    let value = nets.value(obs);
    (
        discrete_log_prob + continuous_log_prob,
        discrete_entropy + continuous_entropy,
        value,
    )
}
