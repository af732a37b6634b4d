//! A hand-made reference policy: cover the GUs' k-means clusters, serve the best links.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_3, TAU};

use nalgebra::Vector3;

use super::Policy;
use crate::action::JointAction;
use crate::channel::{loss_db_to_gain, AltitudeTerms};
use crate::mask::AssignmentMask;
use crate::observation::{uav_position_m, user_position_m, ObservationLayout};
use crate::Config;

/// The fairness hold-back of `heuristic-fair` and of `mahppo.hold_back_margin`: the GUs (of
/// `num_users`) whose served share `share(k)` = R̄_k / max R̄ exceeds (1 + `margin`) × the mean
/// share, in index order. They wait this slot so the others catch up (Jain's index, SPEC §4).
pub fn held_back(
    share: impl Fn(usize) -> f64,
    num_users: usize,
    margin: f64,
) -> impl Iterator<Item = usize> {
    let mean = (0..num_users).map(&share).sum::<f64>() / num_users as f64;
    (0..num_users).filter(move |&k| share(k) > (1.0 + margin) * mean)
}

/// Why a heuristic cannot be built for a scenario.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum HeuristicError {
    /// `heuristic-fair` reads the served shares from the observation.
    #[error("heuristic-fair reads each GU's served share from the observation: set env.observation_extras = true")]
    NeedsServedShares,
    /// The hold-back margin must be a finite number ≥ 0.
    #[error("heuristic-fair's hold-back margin must be a finite number ≥ 0, got {0}")]
    Margin(f64),
    /// The text after `heuristic-fair:` is not such a number.
    #[error("the margin after `heuristic-fair:` must be a number ≥ 0, got {0:?}")]
    MarginText(String),
}

/// Speed at which the default airframe flies a metre for the least energy, about 10 m/s
/// (the bottom of the rotary-wing U-curve: 28.9 J/s at 10 m/s against 70.6 J/s hovering).
pub const ENERGY_OPTIMAL_CRUISE_MPS: f64 = 10.0;

/// Lloyd iterations per slot; the clusters are warm-started from the previous slot's.
const LLOYD_ITERATIONS: usize = 8;

/// Spacing of the altitudes tried by the altitude search (m).
const ALTITUDE_STEP_M: f64 = 10.0;

/// Radius of the loitering circle (m): at 10 m/s the heading turns 0.2 rad a slot, a
/// centripetal 2 m/s², so circling costs far less thrust than hovering under either energy
/// reading while staying within 50 m of the centroid.
pub const LOITER_RADIUS_M: f64 = 50.0;

/// `heuristic-fair`'s default hold-back margin: the largest of the study's sweep (findings
/// §12) whose final fairness reaches the 0.95 (0.959 on 500 evaluation episodes).
/// The margin of the best return is larger, about 0.7 (final fairness 0.78).
pub const DEFAULT_HOLD_BACK_MARGIN: f64 = 0.1;

/// The hold-back margin a policy name asks for, as `eval --policy` and the Python package spell
/// it: `heuristic-fair` is [`DEFAULT_HOLD_BACK_MARGIN`], `heuristic-fair:MARGIN` is MARGIN (a
/// finite number ≥ 0, else the error), any other name is `None`.
pub fn fair_margin_of(name: &str) -> Option<Result<f64, HeuristicError>> {
    if name == "heuristic-fair" {
        return Some(Ok(DEFAULT_HOLD_BACK_MARGIN));
    }
    let text = name.strip_prefix("heuristic-fair:")?;
    Some(
        text.parse::<f64>()
            .ok()
            .filter(|m| m.is_finite() && *m >= 0.0)
            .ok_or_else(|| HeuristicError::MarginText(text.to_string())),
    )
}

/// What a UAV does once it is over its centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Hover there (`heuristic`).
    Hover,
    /// Circle it at the cruise speed with this radius (`heuristic-loiter`).
    Loiter { radius_m: f64 },
}

/// UAV m flies at the energy-optimal cruise speed towards the centroid of its k-means cluster of
/// GUs (clusters seeded at the UAVs' initial positions, so cluster m stays UAV m's), at the
/// altitude that maximises the expected rate of its cluster under the mean path loss; each slot
/// it serves, over (m, n) in index order, the still-available GU with the best expected SINR,
/// with p_max split equally over its N subcarriers. It sees only the observation, so it knows
/// neither the fading nor the obstructed areas.
///
/// It is correct under both energy readings (SPEC §5) but not indifferent to them: it turns to
/// follow its moving centroid, which costs thrust under `acceleration_energy = "full"` (11.1 kJ
/// per episode over 100 evaluation episodes, against 10.2 kJ under `"tangential"`).
///
/// [`HeuristicPolicy::loiter`] is the same policy except that it never hovers: it circles its
/// centroid at the cruise speed ([`LOITER_RADIUS_M`]), since flying at 10 m/s costs about 40%
/// of hovering's power (issue 12's stronger reference). [`HeuristicPolicy::fair`] circles too,
/// and holds back the GUs served most so far.
#[derive(Debug, Clone)]
pub struct HeuristicPolicy {
    config: Config,
    motion: Motion,
    /// `heuristic-fair`: GUs whose served share exceeds (1 + margin) × the mean wait a slot.
    hold_back_margin: Option<f64>,
    held_back: Vec<bool>,
    layout: ObservationLayout,
    noise_w: f64,
    cruise_speed_mps: f64,
    altitudes_m: Vec<f64>,
    users_m: Vec<[f64; 2]>,
    uavs_m: Vec<Vector3<f64>>,
    centroids_m: Vec<[f64; 2]>,
    cluster_of_user: Vec<usize>,
    expected_gains: Vec<f64>,
    mask: AssignmentMask,
    initialised: bool,
}

impl HeuristicPolicy {
    /// The heuristic for `config`'s scenario at the energy-optimal cruise speed.
    pub fn new(config: &Config) -> Self {
        let mut altitudes_m = Vec::new();
        let mut h = config.h_min_m;
        while h < config.h_max_m {
            altitudes_m.push(h);
            h += ALTITUDE_STEP_M;
        }
        altitudes_m.push(config.h_max_m);
        Self {
            motion: Motion::Hover,
            hold_back_margin: None,
            held_back: vec![false; config.num_users],
            layout: ObservationLayout::new(config),
            noise_w: config.noise_w(),
            cruise_speed_mps: ENERGY_OPTIMAL_CRUISE_MPS.min(config.v_max_mps),
            altitudes_m,
            users_m: vec![[0.0; 2]; config.num_users],
            uavs_m: vec![Vector3::zeros(); config.num_uavs],
            centroids_m: vec![[0.0; 2]; config.num_uavs],
            cluster_of_user: vec![0; config.num_users],
            expected_gains: vec![0.0; config.num_uavs * config.num_users],
            mask: AssignmentMask::new(config.num_users),
            initialised: false,
            config: config.clone(),
        }
    }

    /// The heuristic that circles its centroid instead of hovering (`heuristic-loiter`).
    pub fn loiter(config: &Config) -> Self {
        Self {
            motion: Motion::Loiter {
                radius_m: LOITER_RADIUS_M,
            },
            ..Self::new(config)
        }
    }

    /// `heuristic-loiter` that holds back the GUs served most so far (`heuristic-fair`): a GU
    /// whose served share R̄_k / max R̄ (read from the observation) exceeds (1 + `margin`)
    /// times the mean share is not served this slot, so the others catch up and Jain's index of
    /// the cumulative rates (SPEC §4) rises, at the cost of sum rate. Its subcarrier stays idle
    /// (less co-channel interference for the rest); the power split is unchanged.
    ///
    /// Needs the served shares in the observation (`observation_extras`; they change nothing
    /// else, so the episodes are those of the scenario without them).
    pub fn fair(config: &Config, margin: f64) -> Result<Self, HeuristicError> {
        if !config.observation_extras {
            return Err(HeuristicError::NeedsServedShares);
        }
        if !(margin.is_finite() && margin >= 0.0) {
            return Err(HeuristicError::Margin(margin));
        }
        Ok(Self {
            hold_back_margin: Some(margin),
            ..Self::loiter(config)
        })
    }

    /// Marks the GUs `heuristic-fair` holds back this slot (none for the other variants).
    fn update_held_back(&mut self, observation: &[f64]) {
        self.held_back.fill(false);
        let Some(margin) = self.hold_back_margin else {
            return;
        };
        let layout = &self.layout;
        let share = |k: usize| observation[layout.served_share(k)];
        for k in held_back(share, self.config.num_users, margin) {
            self.held_back[k] = true;
        }
    }

    fn per_subcarrier_power_w(&self) -> f64 {
        self.config.p_max_w / self.config.num_subcarriers as f64
    }

    /// Lloyd's k-means on the GU positions, warm-started from the current centroids.
    fn update_clusters(&mut self) {
        for _ in 0..LLOYD_ITERATIONS {
            for (k, u) in self.users_m.iter().enumerate() {
                let dist_sq = |c: &[f64; 2]| (c[0] - u[0]).powi(2) + (c[1] - u[1]).powi(2);
                let mut best = 0;
                for (m, c) in self.centroids_m.iter().enumerate() {
                    if dist_sq(c) < dist_sq(&self.centroids_m[best]) {
                        best = m;
                    }
                }
                self.cluster_of_user[k] = best;
            }
            for (m, c) in self.centroids_m.iter_mut().enumerate() {
                let (mut sx, mut sy, mut count) = (0.0, 0.0, 0usize);
                for (u, _) in self
                    .users_m
                    .iter()
                    .zip(&self.cluster_of_user)
                    .filter(|(_, &cl)| cl == m)
                {
                    sx += u[0];
                    sy += u[1];
                    count += 1;
                }
                // An empty cluster keeps its centroid, so its UAV holds position.
                if count > 0 {
                    *c = [sx / count as f64, sy / count as f64];
                }
            }
        }
    }

    /// The altitude from which a UAV at `centroid` best serves cluster `m` on average.
    fn best_altitude_m(&self, m: usize, centroid: [f64; 2], current_m: f64) -> f64 {
        let c = &self.config;
        let p = self.per_subcarrier_power_w();
        let mut best = (current_m, f64::NEG_INFINITY);
        for &h in &self.altitudes_m {
            let terms = AltitudeTerms::new(h, c.carrier_ghz);
            let mut expected_rate = 0.0;
            let mut members = 0;
            for (u, _) in self
                .users_m
                .iter()
                .zip(&self.cluster_of_user)
                .filter(|(_, &cl)| cl == m)
            {
                let d2d = ((u[0] - centroid[0]).powi(2) + (u[1] - centroid[1]).powi(2)).sqrt();
                let gain = loss_db_to_gain(terms.mean_path_loss_db(d2d, false, 0.0));
                expected_rate += (p * gain / self.noise_w).ln_1p();
                members += 1;
            }
            if members > 0 && expected_rate > best.1 {
                best = (h, expected_rate);
            }
        }
        best.0
    }
}

/// Azimuth of the horizontal direction (x, y), in [0, 2π).
fn azimuth_rad(x: f64, y: f64) -> f64 {
    let azimuth = y.atan2(x).rem_euclid(TAU);
    if azimuth < TAU {
        azimuth
    } else {
        0.0
    }
}

/// The polar angle that climbs (or descends) `dz_m` this slot at `speed_mps` as far as
/// φ ∈ [π/3, 2π/3] (30° from the horizontal) allows.
fn polar_for_climb(dz_m: f64, speed_mps: f64, slot_s: f64) -> f64 {
    if speed_mps <= 0.0 {
        return FRAC_PI_2;
    }
    (dz_m / (speed_mps * slot_s))
        .clamp(-0.5, 0.5)
        .acos()
        .clamp(FRAC_PI_3, 2.0 * FRAC_PI_3)
}

/// (speed, azimuth, polar) straight to `target`, at most `cruise_mps`, stopping on it.
fn fly_to(q: Vector3<f64>, target: Vector3<f64>, cruise_mps: f64, slot_s: f64) -> (f64, f64, f64) {
    let delta = target - q;
    let distance_m = delta.norm();
    if distance_m < 1e-6 {
        return (0.0, 0.0, FRAC_PI_2);
    }
    let speed = cruise_mps.min(distance_m / slot_s);
    // The UAV cannot fly steeper than 30° from the horizontal (φ ∈ [π/3, 2π/3]).
    let polar = (delta.z / distance_m)
        .acos()
        .clamp(FRAC_PI_3, 2.0 * FRAC_PI_3);
    (speed, azimuth_rad(delta.x, delta.y), polar)
}

/// (speed, azimuth, polar) of a UAV circling `target` counter-clockwise at `cruise_mps` on a
/// circle of `radius_m`: the heading blends the tangent with the radial direction by the
/// distance off the circle, so far away it flies in, inside it spirals out.
fn circle(
    q: Vector3<f64>,
    target: Vector3<f64>,
    radius_m: f64,
    cruise_mps: f64,
    slot_s: f64,
) -> (f64, f64, f64) {
    let (dx, dy) = (target.x - q.x, target.y - q.y);
    let d = dx.hypot(dy);
    let polar = polar_for_climb(target.z - q.z, cruise_mps, slot_s);
    if d < 1e-6 {
        // On the centre: leave along x, the circle takes over next slot.
        return (cruise_mps, 0.0, polar);
    }
    let inward = (dx / d, dy / d);
    let tangent = (inward.1, -inward.0);
    let pull = ((d - radius_m) / radius_m).clamp(-1.0, 4.0);
    let heading = (tangent.0 + pull * inward.0, tangent.1 + pull * inward.1);
    (cruise_mps, azimuth_rad(heading.0, heading.1), polar)
}

impl Policy for HeuristicPolicy {
    fn name(&self) -> &str {
        match self.motion {
            Motion::Hover => "heuristic",
            Motion::Loiter { .. } if self.hold_back_margin.is_some() => "heuristic-fair",
            Motion::Loiter { .. } => "heuristic-loiter",
        }
    }

    fn reset(&mut self, _seed: u64) {
        self.initialised = false;
    }

    fn act(&mut self, observation: &[f64], action: &mut JointAction) {
        let c = &self.config;
        for k in 0..c.num_users {
            self.users_m[k] = user_position_m(c, observation, k);
        }
        for m in 0..c.num_uavs {
            self.uavs_m[m] = uav_position_m(c, observation, m);
        }
        if !self.initialised || observation[self.layout.time()] == 0.0 {
            for (centroid, q) in self.centroids_m.iter_mut().zip(&self.uavs_m) {
                *centroid = [q.x, q.y];
            }
            self.initialised = true;
        }
        self.update_clusters();
        self.update_held_back(observation);

        // Motion: towards (centroid, best altitude) at the cruise speed.
        for m in 0..self.config.num_uavs {
            let q = self.uavs_m[m];
            let centroid = self.centroids_m[m];
            let h = self.best_altitude_m(m, centroid, q.z);
            let target = Vector3::new(centroid[0], centroid[1], h);
            let uav = &mut action.uavs[m];
            (uav.speed_mps, uav.azimuth_rad, uav.polar_rad) = match self.motion {
                Motion::Hover => fly_to(q, target, self.cruise_speed_mps, self.config.slot_s),
                Motion::Loiter { radius_m } => circle(
                    q,
                    target,
                    radius_m,
                    self.cruise_speed_mps,
                    self.config.slot_s,
                ),
            };
        }

        // Assignment: greedy best expected SINR, (m, n) in index order, under the mask.
        let c = &self.config;
        let (k_users, n_sub) = (c.num_users, c.num_subcarriers);
        for (m, q) in self.uavs_m.iter().enumerate() {
            let terms = AltitudeTerms::new(q.z, c.carrier_ghz);
            for (k, u) in self.users_m.iter().enumerate() {
                let d2d = ((q.x - u[0]).powi(2) + (q.y - u[1]).powi(2)).sqrt();
                self.expected_gains[m * k_users + k] =
                    loss_db_to_gain(terms.mean_path_loss_db(d2d, false, 0.0));
            }
        }
        let p = c.p_max_w / n_sub as f64;
        self.mask.clear();
        for m in 0..c.num_uavs {
            for n in 0..n_sub {
                let mut best: Option<(usize, f64)> = None;
                for k in self.mask.available().filter(|&k| !self.held_back[k]) {
                    let interference_w: f64 = (0..m)
                        .filter_map(|j| {
                            action.uavs[j].assignment[n]
                                .map(|_| p * self.expected_gains[j * k_users + k])
                        })
                        .sum();
                    let sinr =
                        p * self.expected_gains[m * k_users + k] / (interference_w + self.noise_w);
                    if best.is_none_or(|(_, s)| sinr > s) {
                        best = Some((k, sinr));
                    }
                }
                let choice = best.map(|(k, _)| k);
                self.mask
                    .choose(choice)
                    .expect("chosen among available GUs");
                let uav = &mut action.uavs[m];
                uav.assignment[n] = choice;
                uav.power_w[n] = if choice.is_some() { p } else { 0.0 };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI};

    use nalgebra::Vector3;

    use super::{circle, fair_margin_of, fly_to, HeuristicError, DEFAULT_HOLD_BACK_MARGIN};

    #[test]
    fn fair_margin_of_reads_the_policy_names_and_refuses_bad_margins() {
        assert_eq!(
            fair_margin_of("heuristic-fair").unwrap().unwrap(),
            DEFAULT_HOLD_BACK_MARGIN
        );
        assert_eq!(fair_margin_of("heuristic-fair:0.7").unwrap().unwrap(), 0.7);
        assert!(fair_margin_of("heuristic-loiter").is_none());
        for bad in ["", "x", "-1", "nan", "inf"] {
            let e = fair_margin_of(&format!("heuristic-fair:{bad}"))
                .unwrap()
                .unwrap_err();
            assert!(
                matches!(e, HeuristicError::MarginText(ref t) if t == bad),
                "{e}"
            );
        }
    }

    #[test]
    fn loitering_flies_the_tangent_on_the_circle_and_heads_in_from_afar() {
        let centre = Vector3::new(100.0, 100.0, 60.0);
        // On the circle east of the centre: counter-clockwise is due north (π/2), level.
        let (v, az, polar) = circle(Vector3::new(150.0, 100.0, 60.0), centre, 50.0, 10.0, 1.0);
        assert_eq!(v, 10.0);
        assert!((az - FRAC_PI_2).abs() < 1e-12 && (polar - FRAC_PI_2).abs() < 1e-12);
        // 250 m east (pull clamped to 4): mostly west, a little north: atan2(1, −4).
        let (_, az, _) = circle(Vector3::new(350.0, 100.0, 60.0), centre, 50.0, 10.0, 1.0);
        assert!((az - 1f64.atan2(-4.0)).abs() < 1e-12);
        // On the centre itself it leaves along x; 20 m below its altitude it climbs at 30°.
        let (_, az, polar) = circle(Vector3::new(100.0, 100.0, 40.0), centre, 50.0, 10.0, 1.0);
        assert!(az == 0.0 && (polar - PI / 3.0).abs() < 1e-12);
        // The hovering heuristic stops on its target.
        assert_eq!(fly_to(centre, centre, 10.0, 1.0).0, 0.0);
    }
}
