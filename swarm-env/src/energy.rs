//! Propulsion energy of a rotary-wing UAV in one slot (SPEC §5, eq. 14–16).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::config::{check_above, check_at_least, ConfigError};

/// The airframe constants of Table 1 (the paper's ref. 17).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Airframe {
    /// Air density ρ (kg/m³); default 1.225.
    pub air_density_kg_m3: f64,
    /// Rotor disc area A (m²); default 0.79.
    pub rotor_disc_area_m2: f64,
    /// Local blade section drag coefficient δ; default 0.012.
    pub blade_drag_coefficient: f64,
    /// Rotor solidity c_S; default 0.1.
    pub rotor_solidity: f64,
    /// Fuselage equivalent flat plate area S_FP (m²); default 0.01.
    pub fuselage_flat_plate_m2: f64,
    /// Thrust coefficient based on disc area c_T; default 0.3.
    pub thrust_coefficient: f64,
    /// Incremental correction factor of induced power c_f; default 0.13.
    pub induced_power_correction: f64,
    /// UAV mass m' (kg); default 2.
    pub mass_kg: f64,
    /// Gravity acceleration g (m/s²); default 9.8.
    pub gravity_mps2: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Self {
            air_density_kg_m3: 1.225,
            rotor_disc_area_m2: 0.79,
            blade_drag_coefficient: 0.012,
            rotor_solidity: 0.1,
            fuselage_flat_plate_m2: 0.01,
            thrust_coefficient: 0.3,
            induced_power_correction: 0.13,
            mass_kg: 2.0,
            gravity_mps2: 9.8,
        }
    }
}

impl Airframe {
    /// Checks every constant is finite and physical.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_above(
            "airframe.air_density_kg_m3",
            self.air_density_kg_m3,
            0.0,
            "kg/m³",
        )?;
        check_above(
            "airframe.rotor_disc_area_m2",
            self.rotor_disc_area_m2,
            0.0,
            "m²",
        )?;
        check_at_least(
            "airframe.blade_drag_coefficient",
            self.blade_drag_coefficient,
            0.0,
            "",
        )?;
        check_at_least("airframe.rotor_solidity", self.rotor_solidity, 0.0, "")?;
        check_at_least(
            "airframe.fuselage_flat_plate_m2",
            self.fuselage_flat_plate_m2,
            0.0,
            "m²",
        )?;
        check_above(
            "airframe.thrust_coefficient",
            self.thrust_coefficient,
            0.0,
            "",
        )?;
        check_at_least(
            "airframe.induced_power_correction",
            self.induced_power_correction,
            0.0,
            "",
        )?;
        check_above("airframe.mass_kg", self.mass_kg, 0.0, "kg")?;
        check_above("airframe.gravity_mps2", self.gravity_mps2, 0.0, "m/s²")
    }
}

/// Tangential acceleration a^c (SPEC §5): the change of speed over the slot along the current
/// direction of flight (the previous one when the UAV has stopped; zero when it never moved).
pub fn tangential_acceleration_mps2(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
) -> Vector3<f64> {
    let speed = velocity_mps.norm();
    let prev_speed = prev_velocity_mps.norm();
    let direction = if speed > 0.0 {
        velocity_mps / speed
    } else if prev_speed > 0.0 {
        prev_velocity_mps / prev_speed
    } else {
        return Vector3::zeros();
    };
    direction * ((speed - prev_speed) / slot_s)
}

/// Rotor thrust ‖F‖ = ‖m' a^c + ½ ρ S_FP |v| v − m' g⃗‖ with g⃗ = (0, 0, −g) (eq. 14, N).
pub fn thrust_n(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
    airframe: &Airframe,
) -> f64 {
    let a = tangential_acceleration_mps2(velocity_mps, prev_velocity_mps, slot_s);
    let drag = 0.5
        * airframe.air_density_kg_m3
        * airframe.fuselage_flat_plate_m2
        * velocity_mps.norm()
        * velocity_mps;
    let gravity = Vector3::new(0.0, 0.0, -airframe.gravity_mps2);
    (airframe.mass_kg * a + drag - airframe.mass_kg * gravity).norm()
}

/// Propulsion energy of one UAV in one slot, E_m(t) (eq. 15, J).
///
/// `descent_recovers_energy = false` (the default reading) counts the climb term as
/// m' g max(v_z, 0); `true` keeps eq. 15 as printed, m' g v_z, which is negative in descent.
pub fn propulsion_energy_j(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
    airframe: &Airframe,
    descent_recovers_energy: bool,
) -> f64 {
    let Airframe {
        air_density_kg_m3: rho,
        rotor_disc_area_m2: area,
        blade_drag_coefficient: delta,
        rotor_solidity: c_s,
        fuselage_flat_plate_m2: s_fp,
        thrust_coefficient: c_t,
        induced_power_correction: c_f,
        mass_kg: mass,
        gravity_mps2: g,
    } = *airframe;
    let f = thrust_n(velocity_mps, prev_velocity_mps, slot_s, airframe);
    let v_sq = velocity_mps.norm_squared();
    let speed = v_sq.sqrt();
    // Blade profile power: δ/8 (F/(c_T ρ A) + 3|v|²) √(ρ c_S² A F / c_T).
    let profile_w = delta / 8.0
        * (f / (c_t * rho * area) + 3.0 * v_sq)
        * (rho * c_s * c_s * area * f / c_t).sqrt();
    // Climb power m' g |v| sin τ_c = m' g v_z (SPEC §5 [reading] for descent).
    let climb_rate = if descent_recovers_energy {
        velocity_mps.z
    } else {
        velocity_mps.z.max(0.0)
    };
    let climb_w = mass * g * climb_rate;
    // Induced power: (1 + c_f) F (√(F²/(4ρ²A²) + |v|⁴/4) − |v|²/2)^½.
    let induced_velocity_sq =
        (f * f / (4.0 * rho * rho * area * area) + v_sq * v_sq / 4.0).sqrt() - v_sq / 2.0;
    // The difference is ≥ 0 in exact arithmetic; guard the rounding at high speed.
    let induced_w = (1.0 + c_f) * f * induced_velocity_sq.max(0.0).sqrt();
    // Parasite power: ½ ρ S_FP |v|³.
    let parasite_w = 0.5 * rho * s_fp * v_sq * speed;
    slot_s * (profile_w + climb_w + induced_w + parasite_w)
}
