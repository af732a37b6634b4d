//! Motion of GUs and UAVs in one slot (SPEC §2).
//!
//! GUs take a uniform random step and reflect off the area's edges. UAVs follow their commanded
//! speed and direction under three hard constraints, applied in order and each counted as an
//! [`Interventions`] entry: speed and acceleration limits, the flight box, and the minimum
//! separation d_min.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Where the UAVs are at every reset, q_m(0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UavStart {
    /// At the configuration's `uav_initial_positions_m`, one per UAV (the default; the
    /// paper's three positions).
    #[default]
    Positions,
    /// On a regular grid over the area ([`grid_positions_m`]), so a scenario of 64 UAVs need
    /// not list 64 positions (`deploy/scale/`).
    Grid,
}

/// The altitude of UAVs that start on the grid: the paper's starting altitude (m).
pub const GRID_ALTITUDE_M: f64 = 60.0;

/// `num_uavs` positions on a grid of ⌈√M⌉ columns and ⌈M / columns⌉ rows over an
/// `area_x_m` × `area_y_m` area, each at the centre of its cell at [`GRID_ALTITUDE_M`], row by
/// row from (0, 0).
pub fn grid_positions_m(num_uavs: usize, area_x_m: f64, area_y_m: f64) -> Vec<[f64; 3]> {
    let cols = (num_uavs as f64).sqrt().ceil().max(1.0) as usize;
    let rows = num_uavs.div_ceil(cols).max(1);
    let (dx, dy) = (area_x_m / cols as f64, area_y_m / rows as f64);
    (0..num_uavs)
        .map(|m| {
            let (r, c) = (m / cols, m % cols);
            [
                (c as f64 + 0.5) * dx,
                (r as f64 + 0.5) * dy,
                GRID_ALTITUDE_M,
            ]
        })
        .collect()
}

/// How often the environment had to overrule a commanded move, by kind (SPEC §2).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Interventions {
    /// The commanded speed was outside [0, v_max] and was clipped.
    pub speed_clipped: u64,
    /// The change of speed exceeded a_max·T_s and was clipped.
    pub accel_clipped: u64,
    /// The new position left the box [0, X] × [0, Y] × [h_min, h_max] and was clipped.
    pub box_clipped: u64,
    /// The move came closer than d_min to another UAV and was halved (1–5 times).
    pub separation_halved: u64,
    /// Even five halvings came too close: the UAV stayed where it was.
    pub separation_stopped: u64,
}

impl Interventions {
    /// Adds `other`'s counts to these.
    pub fn add(&mut self, other: &Interventions) {
        self.speed_clipped += other.speed_clipped;
        self.accel_clipped += other.accel_clipped;
        self.box_clipped += other.box_clipped;
        self.separation_halved += other.separation_halved;
        self.separation_stopped += other.separation_stopped;
    }

    /// All interventions of every kind.
    pub fn total(&self) -> u64 {
        self.speed_clipped
            + self.accel_clipped
            + self.box_clipped
            + self.separation_halved
            + self.separation_stopped
    }

    /// Whether the position was changed by the box or a neighbour (so the speed change of this
    /// slot may exceed a_max·T_s).
    pub fn position_overruled(&self) -> bool {
        self.box_clipped + self.separation_halved + self.separation_stopped > 0
    }
}

/// Reflects a coordinate that stepped outside [0, side] back inside (one reflection suffices
/// for a step no longer than the side, which the config guarantees).
#[inline]
fn reflect(coordinate_m: f64, side_m: f64) -> f64 {
    let c = if coordinate_m < 0.0 {
        -coordinate_m
    } else if coordinate_m > side_m {
        2.0 * side_m - coordinate_m
    } else {
        coordinate_m
    };
    // Rounding in 2·side − c can leave c a hair outside.
    c.clamp(0.0, side_m)
}

/// One GU step: distance `step_m` along `heading_rad`, reflected at the edges (SPEC §2).
#[inline]
pub fn gu_step(
    position_m: [f64; 2],
    step_m: f64,
    heading_rad: f64,
    area_x_m: f64,
    area_y_m: f64,
) -> [f64; 2] {
    let (sin, cos) = heading_rad.sin_cos();
    [
        reflect(position_m[0] + step_m * cos, area_x_m),
        reflect(position_m[1] + step_m * sin, area_y_m),
    ]
}

/// The motion limits of the swarm, taken from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    /// Slot length T_s (s).
    pub slot_s: f64,
    /// v_max (m/s).
    pub v_max_mps: f64,
    /// a_max (m/s²).
    pub a_max_mps2: f64,
    /// Box upper corner (X, Y) (m); the lower corner is (0, 0).
    pub area_x_m: f64,
    /// Y (m).
    pub area_y_m: f64,
    /// h_min (m).
    pub h_min_m: f64,
    /// h_max (m).
    pub h_max_m: f64,
    /// d_min (m).
    pub d_min_m: f64,
}

impl MotionLimits {
    /// The limits of `config`.
    pub fn from_config(config: &crate::Config) -> Self {
        Self {
            slot_s: config.slot_s,
            v_max_mps: config.v_max_mps,
            a_max_mps2: config.a_max_mps2,
            area_x_m: config.area_x_m,
            area_y_m: config.area_y_m,
            h_min_m: config.h_min_m,
            h_max_m: config.h_max_m,
            d_min_m: config.d_min_m,
        }
    }
}

/// A UAV's commanded motion for one slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCommand {
    /// Commanded speed v (m/s).
    pub speed_mps: f64,
    /// Azimuth θ ∈ [0, 2π) (rad).
    pub azimuth_rad: f64,
    /// Polar angle φ from +z, in [π/3, 2π/3] (rad).
    pub polar_rad: f64,
}

/// The speed actually flown: the command clipped to [0, v_max], then its change from
/// `prev_speed_mps` clipped to ±a_max·T_s (SPEC §2 step 1). Counts both interventions.
#[inline]
pub fn limited_speed_mps(
    commanded_mps: f64,
    prev_speed_mps: f64,
    limits: &MotionLimits,
    interventions: &mut Interventions,
) -> f64 {
    let mut speed = commanded_mps;
    if !(0.0..=limits.v_max_mps).contains(&speed) {
        speed = speed.clamp(0.0, limits.v_max_mps);
        interventions.speed_clipped += 1;
    }
    let max_change = limits.a_max_mps2 * limits.slot_s;
    let change = speed - prev_speed_mps;
    if change.abs() > max_change {
        speed = prev_speed_mps + max_change.copysign(change);
        interventions.accel_clipped += 1;
    }
    // prev_speed ≤ v_max always holds for realised speeds, so this stays in range.
    speed.clamp(0.0, limits.v_max_mps)
}

/// Moves the whole swarm one slot (SPEC §2 steps 1–3).
///
/// `positions_m` and `velocities_mps` hold the previous slot's positions and realised
/// velocities and are overwritten with the new ones; `interventions[m]` receives UAV m's counts
/// for this slot (reset first). UAVs move in index order, each checked against the current
/// position of every other UAV, so the separation d_min holds after every slot.
pub fn move_swarm(
    positions_m: &mut [Vector3<f64>],
    velocities_mps: &mut [Vector3<f64>],
    commands: impl Iterator<Item = MotionCommand>,
    limits: &MotionLimits,
    interventions: &mut [Interventions],
) {
    let d_min_sq = limits.d_min_m * limits.d_min_m;
    for (m, command) in commands.enumerate() {
        let counts = &mut interventions[m];
        *counts = Interventions::default();
        let prev = positions_m[m];
        // Step 1: speed and acceleration.
        let speed = limited_speed_mps(command.speed_mps, velocities_mps[m].norm(), limits, counts);
        let (sin_polar, cos_polar) = command.polar_rad.sin_cos();
        let (sin_az, cos_az) = command.azimuth_rad.sin_cos();
        let velocity = speed * Vector3::new(sin_polar * cos_az, sin_polar * sin_az, cos_polar);
        // Step 2: the flight box.
        let target = prev + velocity * limits.slot_s;
        let clipped = Vector3::new(
            target.x.clamp(0.0, limits.area_x_m),
            target.y.clamp(0.0, limits.area_y_m),
            target.z.clamp(limits.h_min_m, limits.h_max_m),
        );
        if clipped != target {
            counts.box_clipped += 1;
        }
        // Step 3: separation against every other UAV's current position.
        let displacement = clipped - prev;
        let far_enough = |candidate: &Vector3<f64>| {
            positions_m
                .iter()
                .enumerate()
                .all(|(j, other)| j == m || (candidate - other).norm_squared() >= d_min_sq)
        };
        let mut new_position = prev;
        let mut scale = 1.0;
        for halvings in 0..=5 {
            let candidate = prev + displacement * scale;
            if far_enough(&candidate) {
                new_position = candidate;
                if halvings > 0 {
                    counts.separation_halved += 1;
                }
                break;
            }
            if halvings == 5 {
                counts.separation_stopped += 1;
            }
            scale *= 0.5;
        }
        positions_m[m] = new_position;
        // The realised velocity of the move actually made (energy uses it); an unhindered move
        // keeps the commanded vector exactly rather than one rounded through the positions.
        velocities_mps[m] = if counts.position_overruled() {
            (new_position - prev) / limits.slot_s
        } else {
            velocity
        };
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{FRAC_PI_2, PI};

    use super::*;

    fn limits() -> MotionLimits {
        MotionLimits::from_config(&crate::Config::default())
    }

    fn level(speed_mps: f64, azimuth_rad: f64) -> MotionCommand {
        MotionCommand {
            speed_mps,
            azimuth_rad,
            polar_rad: FRAC_PI_2,
        }
    }

    #[test]
    fn gu_reflects_off_every_edge() {
        // 8 m west from x = 3 reflects to x = 5; 8 m north from y = 1497 reflects to 1495.
        let [x, y] = gu_step([3.0, 700.0], 8.0, PI, 1500.0, 1500.0);
        assert!((x - 5.0).abs() < 1e-12 && (y - 700.0).abs() < 1e-9);
        let [x, y] = gu_step([700.0, 1497.0], 8.0, FRAC_PI_2, 1500.0, 1500.0);
        assert!((x - 700.0).abs() < 1e-9 && (y - 1495.0).abs() < 1e-12);
    }

    #[test]
    fn speed_and_acceleration_limits() {
        let l = limits();
        let mut i = Interventions::default();
        assert_eq!(limited_speed_mps(12.0, 10.0, &l, &mut i), 12.0);
        assert_eq!(i.total(), 0);
        assert_eq!(limited_speed_mps(25.0, 18.0, &l, &mut i), 20.0);
        assert_eq!((i.speed_clipped, i.accel_clipped), (1, 0));
        assert_eq!(limited_speed_mps(0.0, 18.0, &l, &mut i), 13.0);
        assert_eq!((i.speed_clipped, i.accel_clipped), (1, 1));
        assert_eq!(limited_speed_mps(-4.0, 2.0, &l, &mut i), 0.0);
        assert_eq!((i.speed_clipped, i.accel_clipped), (2, 1));
    }

    #[test]
    fn the_box_clips_and_the_realised_velocity_follows() {
        let l = limits();
        let mut q = [Vector3::new(1498.0, 700.0, 99.0)];
        let mut v = [Vector3::new(5.0, 0.0, 0.0)];
        let mut i = [Interventions::default()];
        move_swarm(&mut q, &mut v, [level(10.0, 0.0)].into_iter(), &l, &mut i);
        assert_eq!(q[0], Vector3::new(1500.0, 700.0, 99.0));
        assert!((v[0] - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(i[0].box_clipped, 1);
    }

    #[test]
    fn separation_halves_then_stops() {
        let l = limits();
        // UAV 1 is 40 m east of UAV 0; UAV 0 flies 5 m/s east from rest... then 20 m/s.
        let mut q = [
            Vector3::new(100.0, 100.0, 60.0),
            Vector3::new(140.0, 100.0, 60.0),
        ];
        let mut v = [Vector3::new(14.0, 0.0, 0.0), Vector3::zeros()];
        let mut i = [Interventions::default(); 2];
        // 19 m would leave 21 m < 25 m; halved once: 9.5 m leaves 30.5 m.
        move_swarm(
            &mut q,
            &mut v,
            [level(19.0, 0.0), level(0.0, 0.0)].into_iter(),
            &l,
            &mut i,
        );
        assert!((q[0].x - 109.5).abs() < 1e-12);
        assert_eq!((i[0].separation_halved, i[0].separation_stopped), (1, 0));
        assert!((v[0].x - 9.5).abs() < 1e-12);
        // Now 30.5 m apart with UAV 1 flying west at 5 m/s: UAV 0 is checked against UAV 1's
        // old place, UAV 1 against UAV 0's new one.
        let mut v = [Vector3::new(9.5, 0.0, 0.0), Vector3::new(-5.0, 0.0, 0.0)];
        move_swarm(
            &mut q,
            &mut v,
            [level(14.5, 0.0), level(10.0, PI)].into_iter(),
            &l,
            &mut i,
        );
        // UAV 0: 14.5 → 7.25 → 3.625 leaves 26.875 m from x = 140: halved twice.
        assert!((q[0].x - 113.125).abs() < 1e-12);
        assert_eq!(i[0].separation_halved, 1);
        // UAV 1 wants 10 m west (to 130): 16.875 m from 113.125; 5 m → 21.875; 2.5 → 24.375;
        // 1.25 → 25.625 ✓ (three halvings).
        assert!((q[1].x - 138.75).abs() < 1e-12);
        assert!(((q[1] - q[0]).norm() - 25.625).abs() < 1e-12);
        // Head-on with no room: stays, velocity 0.
        let mut q = [
            Vector3::new(100.0, 100.0, 60.0),
            Vector3::new(125.0, 100.0, 60.0),
        ];
        let mut v = [Vector3::new(5.0, 0.0, 0.0), Vector3::zeros()];
        move_swarm(
            &mut q,
            &mut v,
            [level(10.0, 0.0), level(0.0, 0.0)].into_iter(),
            &l,
            &mut i,
        );
        assert_eq!(q[0], Vector3::new(100.0, 100.0, 60.0));
        assert_eq!(v[0], Vector3::zeros());
        assert_eq!(i[0].separation_stopped, 1);
    }
}
