//! The continuous half of an action (SPEC §7): how a UAV's C = (N + 1) + 3 raw Gaussian
//! values become its N transmit powers, speed, azimuth and polar angle. Each parametrisation
//! is written here once, with everything that must agree with it: the forward map
//! ([`ContinuousMap::squash`], used by sampling), its inverse ([`ContinuousMap::labels`], the
//! targets imitation fits) and its description ([`ContinuousMap::describe`], what `export`
//! writes into `policy.json`).
//!
//! The log-probability of a continuous action is that of its raw samples, so none of this
//! enters the PPO ratio.

use std::f64::consts::{FRAC_PI_3, PI, TAU};

use swarm_env::observation::ObservationLayout;
use swarm_env::UavAction;
use tch::Tensor;

use crate::config::{Azimuth, MahppoConfig, Squash};

/// Where a UAV's azimuth is measured from (`mahppo.azimuth`), with what it needs to know.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AzimuthFrom {
    /// θ = 2π u (`"sigmoid"`, the default): the absolute heading.
    Absolute,
    /// θ = β + π (2u − 1) (`"toward_served"`, beyond the paper): a turn from the bearing β
    /// to the GUs the UAV serves ([`served_bearing_rad`]); `area_m` = (X, Y) scales the
    /// observation's positions back to metres.
    TowardServed {
        /// The area X × Y (m).
        area_m: [f64; 2],
    },
}

impl AzimuthFrom {
    /// The parametrisation of `azimuth` in `env`'s area.
    pub fn of(env: &swarm_env::Config, azimuth: Azimuth) -> Self {
        match azimuth {
            Azimuth::Sigmoid => Self::Absolute,
            Azimuth::TowardServed => Self::TowardServed {
                area_m: [env.area_x_m, env.area_y_m],
            },
        }
    }

    /// Whether [`AzimuthFrom::reference_rad`] reads the observation.
    pub fn reads_observation(&self) -> bool {
        matches!(self, Self::TowardServed { .. })
    }

    /// The angle UAV `m`'s azimuth output turns from, read from one observation row `obs`
    /// (SPEC §6 layout) and the assignment chosen in the same action: 0 for the absolute
    /// heading.
    pub fn reference_rad(
        &self,
        obs: &[f32],
        layout: &ObservationLayout,
        m: usize,
        assignment: &[Option<usize>],
    ) -> f64 {
        match *self {
            Self::Absolute => 0.0,
            Self::TowardServed { area_m } => served_bearing_rad(obs, layout, area_m, m, assignment),
        }
    }

    /// θ ∈ [0, 2π) of the unit value `unit` turned from `reference_rad`.
    fn angle_rad(&self, unit: f64, reference_rad: f64) -> f64 {
        let angle = match self {
            Self::Absolute => TAU * unit,
            Self::TowardServed { .. } => reference_rad + PI * (2.0 * unit - 1.0),
        };
        // σ rounds to exactly 1 for large inputs (2π is the direction 0), and rem_euclid can
        // round up to exactly 2π for tiny negative angles.
        let wrapped = angle.rem_euclid(TAU);
        if wrapped >= TAU {
            0.0
        } else {
            wrapped
        }
    }

    /// The inverse of [`AzimuthFrom::angle_rad`] up to the squash: the angle in [0, 2π) the
    /// output must add to the reference to head `azimuth_rad`.
    fn offset_rad(&self, azimuth_rad: f64, reference_rad: f64) -> f64 {
        match self {
            Self::Absolute => azimuth_rad.rem_euclid(TAU),
            Self::TowardServed { .. } => (azimuth_rad - reference_rad).rem_euclid(TAU),
        }
    }

    /// What the azimuth output `x` (a tensor of raw values) adds to the reference angle under
    /// the sigmoid squash: imitation compares it with [`Labels::azimuth_rad`].
    pub fn offset_tensor(&self, x: &Tensor) -> Tensor {
        match self {
            Self::Absolute => x.sigmoid() * TAU,
            Self::TowardServed { .. } => (x.sigmoid() * 2.0 - 1.0) * PI,
        }
    }

    /// The map in words, `unit` the squash's formula (for `policy.json`).
    fn describe(&self, unit: &str) -> String {
        match self {
            Self::Absolute => format!("2π · {unit}, wrapped into [0, 2π)"),
            Self::TowardServed { .. } => format!(
                "β + π · (2 · {unit} − 1), wrapped into [0, 2π); β = the horizontal bearing \
                 from the UAV to the centroid of the GUs its subcarriers are assigned (its \
                 nearest GU when none), positions from the observation in metres, 0 when it is \
                 right above it"
            ),
        }
    }
}

/// How a scenario's raw continuous values become physical ones under a configuration's
/// parametrisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousMap {
    /// p_max (W).
    pub p_max_w: f64,
    /// v_max (m/s).
    pub v_max_mps: f64,
    /// Sigmoid/softmax or clipped-linear squashing (`mahppo.action_squash`).
    pub squash: Squash,
    /// Where the azimuth is measured from (`mahppo.azimuth`).
    pub azimuth: AzimuthFrom,
}

/// One UAV's continuous action in the coordinates the policy's outputs are fitted in
/// (imitation's targets): what [`ContinuousMap::squash`] would have to produce.
#[derive(Debug, Clone, PartialEq)]
pub struct Labels {
    /// N + 1 power shares (the last the unspent budget), each ≥ `min_share`, summing to 1.
    pub power_shares: Vec<f32>,
    /// Speed / v_max ∈ [0, 1].
    pub speed: f32,
    /// The azimuth turned from the reference angle, in [0, 2π).
    pub azimuth_rad: f32,
    /// (polar − π/3) / (π/3) ∈ [0, 1].
    pub polar: f32,
}

impl ContinuousMap {
    /// The map of `config`'s parametrisation in `env`'s scenario.
    pub fn new(env: &swarm_env::Config, config: &MahppoConfig) -> Self {
        Self {
            p_max_w: env.p_max_w,
            v_max_mps: env.v_max_mps,
            squash: config.action_squash,
            azimuth: AzimuthFrom::of(env, config.azimuth),
        }
    }

    /// A raw value onto [0, 1].
    fn unit(&self, x: f32) -> f64 {
        let x = f64::from(x);
        match self.squash {
            Squash::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Squash::Clip => (0.5 * (x + 1.0)).clamp(0.0, 1.0),
        }
    }

    /// Squashes one agent's raw continuous values (N + 1 power shares, speed, azimuth, polar)
    /// into the physical ranges of SPEC §2/§4: by default powers p_max · softmax over the
    /// N + 1 shares (the last unused, so Σ p ≤ p_max), speed v_max · σ(x) ∈ [0, v_max],
    /// azimuth 2π · σ(x) wrapped into [0, 2π), polar π/3 + (π/3) σ(x) ∈ [π/3, 2π/3].
    /// `reference_rad` is what a turning azimuth turns from ([`AzimuthFrom::reference_rad`]).
    pub fn squash(&self, raw: &[f32], reference_rad: f64, uav: &mut UavAction) {
        let n = uav.power_w.len();
        let shares = &raw[..n + 1];
        match self.squash {
            Squash::Sigmoid => {
                let max = shares
                    .iter()
                    .fold(f64::NEG_INFINITY, |m, &s| m.max(f64::from(s)));
                let total: f64 = shares.iter().map(|&s| (f64::from(s) - max).exp()).sum();
                for (p, &s) in uav.power_w.iter_mut().zip(shares) {
                    *p = self.p_max_w * (f64::from(s) - max).exp() / total;
                }
            }
            Squash::Clip => {
                let total: f64 = shares.iter().map(|&s| self.unit(s)).sum();
                let scale = self.p_max_w / total.max(1.0);
                for (p, &s) in uav.power_w.iter_mut().zip(shares) {
                    *p = scale * self.unit(s);
                }
            }
        }
        let [speed, azimuth, polar] = [raw[n + 1], raw[n + 2], raw[n + 3]];
        uav.speed_mps = self.v_max_mps * self.unit(speed);
        uav.azimuth_rad = self.azimuth.angle_rad(self.unit(azimuth), reference_rad);
        uav.polar_rad = FRAC_PI_3 + FRAC_PI_3 * self.unit(polar);
    }

    /// The inverse of [`ContinuousMap::squash`] for a physical action `uav` (imitation's
    /// targets): the power shares with every share floored at `min_share` (the softmax
    /// cannot reach 0) and renormalised, speed and polar in [0, 1], the azimuth as the turn
    /// from `reference_rad` when it is measured from one.
    pub fn labels(&self, uav: &UavAction, reference_rad: f64, min_share: f64) -> Labels {
        let spent: f64 = uav.power_w.iter().sum();
        let mut targets: Vec<f64> = uav.power_w.iter().map(|p| p / self.p_max_w).collect();
        targets.push((1.0 - spent / self.p_max_w).max(0.0));
        let floored: Vec<f64> = targets.iter().map(|t| t.max(min_share)).collect();
        let total: f64 = floored.iter().sum();
        Labels {
            power_shares: floored.iter().map(|t| (t / total) as f32).collect(),
            speed: (uav.speed_mps / self.v_max_mps).clamp(0.0, 1.0) as f32,
            azimuth_rad: self.azimuth.offset_rad(uav.azimuth_rad, reference_rad) as f32,
            polar: ((uav.polar_rad - FRAC_PI_3) / FRAC_PI_3).clamp(0.0, 1.0) as f32,
        }
    }

    /// Every raw value of an agent with `n` subcarriers, in order: its name and how it becomes
    /// the physical value (`policy.json`'s `continuous`).
    pub fn describe(&self, n: usize) -> Vec<(String, String)> {
        let unit = match self.squash {
            Squash::Sigmoid => "σ(x)",
            Squash::Clip => "clip((x + 1) / 2, 0, 1)",
        };
        let power = match self.squash {
            Squash::Sigmoid => format!("p_n = {} W · softmax(x_0 .. x_{n})[n]", self.p_max_w),
            Squash::Clip => format!(
                "p_n = {} W · u_n / max(1, Σ u), u = {unit} over x_0 .. x_{n}",
                self.p_max_w
            ),
        };
        let mut out: Vec<(String, String)> = (0..n)
            .map(|i| (format!("power_w[{i}] (subcarrier {i})"), power.clone()))
            .collect();
        out.push((
            "unspent power share (enters the softmax only)".into(),
            String::new(),
        ));
        out.push((
            "speed_mps".into(),
            format!("{} m/s · {unit}", self.v_max_mps),
        ));
        out.push(("azimuth_rad".into(), self.azimuth.describe(unit)));
        out.push((
            "polar_rad".into(),
            format!("π/3 + π/3 · {unit} ∈ [π/3, 2π/3]"),
        ));
        out
    }
}

/// The horizontal bearing (rad, from the x axis) from UAV `m` to the centroid of the GUs
/// `assignment` gives its subcarriers, or to its nearest GU when it serves none; 0 when the
/// UAV is right above that point. Positions are read from one observation row `obs` (SPEC §6
/// layout) and scaled back to metres by `area_m` = (X, Y), so the angle is the physical one
/// when X ≠ Y.
pub fn served_bearing_rad(
    obs: &[f32],
    layout: &ObservationLayout,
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
    heading_rad(target[0] - uav[0], target[1] - uav[1])
}

/// The heading atan2(y, x) of a horizontal vector, 0 for none.
pub fn heading_rad(x: f64, y: f64) -> f64 {
    if x == 0.0 && y == 0.0 {
        0.0
    } else {
        y.atan2(x)
    }
}
