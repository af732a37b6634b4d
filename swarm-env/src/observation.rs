//! The observation vector (SPEC §6), global and shared by every actor and the critic.
//!
//! Layout, length 2K + 6M + 1, every entry normalised:
//!
//! | offset          | entries | meaning                                   | range   |
//! |-----------------|---------|-------------------------------------------|---------|
//! | 0               | 2K      | GU k: x/X, y/Y                            | [0, 1]  |
//! | 2K              | 3M      | UAV m: x/X, y/Y, h/Z                      | [0, 1]  |
//! | 2K + 3M         | 3M      | UAV m: v_x, v_y, v_z over v_max           | [−1, 1] |
//! | 2K + 6M         | 1       | t/T, slots elapsed over slots per episode | [0, 1]  |

use nalgebra::Vector3;

use crate::Config;

/// Offsets of the observation's blocks for one scenario size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObservationLayout {
    /// K.
    pub num_users: usize,
    /// M.
    pub num_uavs: usize,
    /// Whether the served shares and distances follow.
    pub extras: bool,
}

impl ObservationLayout {
    /// The layout of `config`'s scenario.
    pub fn new(config: &Config) -> Self {
        Self {
            num_users: config.num_users,
            num_uavs: config.num_uavs,
            extras: config.observation_extras,
        }
    }

    /// 2K + 6M + 1, plus K + M·K with the extras.
    pub fn len(&self) -> usize {
        let paper = 2 * self.num_users + 6 * self.num_uavs + 1;
        if self.extras {
            paper + self.num_users + self.num_uavs * self.num_users
        } else {
            paper
        }
    }

    /// Never empty (there is always the time entry); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Offset of GU k's (x/X, y/Y).
    pub fn user(&self, k: usize) -> usize {
        2 * k
    }

    /// Offset of UAV m's (x/X, y/Y, h/Z).
    pub fn uav_position(&self, m: usize) -> usize {
        2 * self.num_users + 3 * m
    }

    /// Offset of UAV m's velocity over v_max.
    pub fn uav_velocity(&self, m: usize) -> usize {
        2 * self.num_users + 3 * self.num_uavs + 3 * m
    }

    /// Offset of t/T.
    pub fn time(&self) -> usize {
        2 * self.num_users + 6 * self.num_uavs
    }

    /// Offset of GU k's served share (extras only).
    pub fn served_share(&self, k: usize) -> usize {
        self.time() + 1 + k
    }

    /// Offset of the distance of UAV m to GU k (extras only).
    pub fn distance(&self, m: usize, k: usize) -> usize {
        self.time() + 1 + self.num_users + m * self.num_users + k
    }
}

/// The physical state an observation is made from.
pub struct ObservedState<'a> {
    /// GU positions (m).
    pub user_positions_m: &'a [[f64; 2]],
    /// UAV positions (m).
    pub uav_positions_m: &'a [Vector3<f64>],
    /// UAV realised velocities (m/s).
    pub uav_velocities_mps: &'a [Vector3<f64>],
    /// Slots elapsed in the episode.
    pub slot: usize,
    /// R̄_k, the cumulative rates so far (read only with `observation_extras`).
    pub cumulative_rates: &'a [f64],
}

/// Relative widening of the bounds of the entries that are computed rather than clamped (the
/// velocities, the distances): a realised velocity is a difference of positions over T_s, and
/// a distance a square root, each a few roundings past its exact range.
pub const BOUNDS_ROUNDING_MARGIN: f64 = 1e-9;

/// The lowest and highest value of every entry of the observation (SPEC §6, in
/// [`ObservationLayout`] order) over every state the environment can reach: GU and UAV
/// positions inside the area (UAV altitudes in [h_min, h_max]), velocities over v_max in
/// [−1, 1] horizontally and [−cos(π/3), cos(π/3)] vertically (polar angles in [π/3, 2π/3]),
/// t/T and the served shares in [0, 1], distances between the UAV's altitude over the GU and
/// the diagonal of the box over the diagonal of the area. Clamped entries are bounded with
/// [`write_observation`]'s own arithmetic, exactly; computed ones are widened by
/// [`BOUNDS_ROUNDING_MARGIN`].
pub fn observation_bounds(config: &Config) -> (Vec<f64>, Vec<f64>) {
    let layout = ObservationLayout::new(config);
    let (mut low, mut high) = (vec![0.0; layout.len()], vec![0.0; layout.len()]);
    let (inv_x, inv_y, inv_z) = (
        1.0 / config.area_x_m,
        1.0 / config.area_y_m,
        1.0 / config.ceiling_m,
    );
    let widen = |lo: f64, hi: f64| {
        (
            lo - lo.abs() * BOUNDS_ROUNDING_MARGIN,
            hi + hi.abs() * BOUNDS_ROUNDING_MARGIN,
        )
    };
    let mut set = |o: usize, (lo, hi): (f64, f64)| {
        low[o] = lo;
        high[o] = hi;
    };
    for k in 0..layout.num_users {
        let o = layout.user(k);
        set(o, (0.0, config.area_x_m * inv_x));
        set(o + 1, (0.0, config.area_y_m * inv_y));
    }
    let vertical = 0.5;
    for m in 0..layout.num_uavs {
        let o = layout.uav_position(m);
        set(o, (0.0, config.area_x_m * inv_x));
        set(o + 1, (0.0, config.area_y_m * inv_y));
        set(o + 2, (config.h_min_m * inv_z, config.h_max_m * inv_z));
        let o = layout.uav_velocity(m);
        set(o, widen(-1.0, 1.0));
        set(o + 1, widen(-1.0, 1.0));
        set(o + 2, widen(-vertical, vertical));
    }
    set(layout.time(), (0.0, 1.0));
    if layout.extras {
        let inv_diagonal = inverse_diagonal(config);
        let farthest_m = Vector3::new(config.area_x_m, config.area_y_m, config.h_max_m).norm();
        for k in 0..layout.num_users {
            set(layout.served_share(k), (0.0, 1.0));
            for m in 0..layout.num_uavs {
                set(
                    layout.distance(m, k),
                    widen(config.h_min_m * inv_diagonal, farthest_m * inv_diagonal),
                );
            }
        }
    }
    (low, high)
}

/// Writes the normalised observation of `state` into `out` (length
/// [`ObservationLayout::len`]).
pub fn write_observation(config: &Config, state: &ObservedState<'_>, out: &mut [f64]) {
    let layout = ObservationLayout::new(config);
    debug_assert_eq!(out.len(), layout.len());
    let (inv_x, inv_y, inv_z) = (
        1.0 / config.area_x_m,
        1.0 / config.area_y_m,
        1.0 / config.ceiling_m,
    );
    for (k, p) in state.user_positions_m.iter().enumerate() {
        let o = layout.user(k);
        out[o] = p[0] * inv_x;
        out[o + 1] = p[1] * inv_y;
    }
    let inv_v = 1.0 / config.v_max_mps;
    for m in 0..layout.num_uavs {
        let (p, v) = (state.uav_positions_m[m], state.uav_velocities_mps[m]);
        let o = layout.uav_position(m);
        out[o] = p.x * inv_x;
        out[o + 1] = p.y * inv_y;
        out[o + 2] = p.z * inv_z;
        let o = layout.uav_velocity(m);
        out[o] = v.x * inv_v;
        out[o + 1] = v.y * inv_v;
        out[o + 2] = v.z * inv_v;
    }
    out[layout.time()] = state.slot as f64 / config.slots_per_episode as f64;
    if layout.extras {
        write_extras(config, &layout, state, out);
    }
}

fn write_extras(
    config: &Config,
    layout: &ObservationLayout,
    state: &ObservedState<'_>,
    out: &mut [f64],
) {
    let max_rate = state.cumulative_rates.iter().fold(0.0f64, |a, &r| a.max(r));
    for (k, &r) in state.cumulative_rates.iter().enumerate() {
        out[layout.served_share(k)] = if max_rate > 0.0 { r / max_rate } else { 0.0 };
    }
    let inv_diagonal = inverse_diagonal(config);
    for (m, q) in state.uav_positions_m.iter().enumerate() {
        for (k, w) in state.user_positions_m.iter().enumerate() {
            out[layout.distance(m, k)] = distance_entry([q.x, q.y, q.z], *w, inv_diagonal);
        }
    }
}

/// 1 / the area's diagonal (1/m): what the extras' distances are divided by.
pub fn inverse_diagonal(config: &Config) -> f64 {
    1.0 / config.area_x_m.hypot(config.area_y_m)
}

/// The extras' entry for the distance of a UAV at `uav_m` (x, y, h) to a GU at `user_m`
/// (x, y, on the ground), over the diagonal. One function for the environment and for the
/// learner, which recomputes the entries from stored positions instead of receiving them
/// (`trajectory::distances`), so both round the same way.
#[inline]
pub fn distance_entry(uav_m: [f64; 3], user_m: [f64; 2], inverse_diagonal: f64) -> f64 {
    let distance_m = Vector3::new(uav_m[0] - user_m[0], uav_m[1] - user_m[1], uav_m[2]).norm();
    distance_m * inverse_diagonal
}

/// Reads GU k's position (m) back from an observation.
pub fn user_position_m(config: &Config, observation: &[f64], k: usize) -> [f64; 2] {
    let o = ObservationLayout::new(config).user(k);
    [
        observation[o] * config.area_x_m,
        observation[o + 1] * config.area_y_m,
    ]
}

/// Reads UAV m's position (m) back from an observation.
pub fn uav_position_m(config: &Config, observation: &[f64], m: usize) -> Vector3<f64> {
    let o = ObservationLayout::new(config).uav_position(m);
    Vector3::new(
        observation[o] * config.area_x_m,
        observation[o + 1] * config.area_y_m,
        observation[o + 2] * config.ceiling_m,
    )
}

/// Reads UAV m's velocity (m/s) back from an observation.
pub fn uav_velocity_mps(config: &Config, observation: &[f64], m: usize) -> Vector3<f64> {
    let o = ObservationLayout::new(config).uav_velocity(m);
    Vector3::new(observation[o], observation[o + 1], observation[o + 2]) * config.v_max_mps
}
