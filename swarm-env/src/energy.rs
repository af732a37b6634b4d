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

/// Which acceleration a^c enters the thrust of eq. 14 (SPEC §5, config `acceleration_energy`).
///
/// The paper states both: the sentence before eq. 14 keeps only the component along the
/// velocity, the definition under it is a^c ≝ q̈. Only the full vector reproduces the paper's
/// energies (SPEC §5 **[reading, revised]**), so it is the default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AccelerationEnergy {
    /// a^c = q̈ = (v(t) − v(t−1)) / T_s: turning at constant speed costs thrust.
    #[default]
    Full,
    /// a^c = ((|v(t)| − |v(t−1)|) / T_s) · û: only changes of speed cost thrust, turning is free.
    Tangential,
}

impl AccelerationEnergy {
    /// The name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Full => "full",
            Self::Tangential => "tangential",
        }
    }
}

/// Tangential acceleration (SPEC §5 `"tangential"`): the change of speed over the slot along the
/// current direction of flight (the previous one when the UAV has stopped; zero when it never
/// moved), m/s².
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

/// The acceleration a^c of eq. 14 under `reading` (m/s²).
pub fn acceleration_mps2(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
    reading: AccelerationEnergy,
) -> Vector3<f64> {
    match reading {
        AccelerationEnergy::Full => (velocity_mps - prev_velocity_mps) / slot_s,
        AccelerationEnergy::Tangential => {
            tangential_acceleration_mps2(velocity_mps, prev_velocity_mps, slot_s)
        }
    }
}

/// How eq. 14–15 are read (SPEC §5): the two config switches of the energy model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EnergyReading {
    /// Which acceleration enters the thrust.
    pub acceleration: AccelerationEnergy,
    /// `true` keeps eq. 15's climb term as printed, m' g v_z (negative in descent); `false`
    /// counts m' g max(v_z, 0).
    pub descent_recovers_energy: bool,
}

/// Rotor thrust ‖F‖ = ‖m' a^c + ½ ρ S_FP |v| v − m' g⃗‖ with g⃗ = (0, 0, −g) (eq. 14, N).
pub fn thrust_n(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
    airframe: &Airframe,
    acceleration: AccelerationEnergy,
) -> f64 {
    let a = acceleration_mps2(velocity_mps, prev_velocity_mps, slot_s, acceleration);
    let drag = 0.5
        * airframe.air_density_kg_m3
        * airframe.fuselage_flat_plate_m2
        * velocity_mps.norm()
        * velocity_mps;
    let gravity = Vector3::new(0.0, 0.0, -airframe.gravity_mps2);
    (airframe.mass_kg * a + drag - airframe.mass_kg * gravity).norm()
}

/// Propulsion energy of one UAV in one slot, E_m(t) (eq. 15, J), under `reading`.
pub fn propulsion_energy_j(
    velocity_mps: &Vector3<f64>,
    prev_velocity_mps: &Vector3<f64>,
    slot_s: f64,
    airframe: &Airframe,
    reading: EnergyReading,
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
    let f = thrust_n(
        velocity_mps,
        prev_velocity_mps,
        slot_s,
        airframe,
        reading.acceleration,
    );
    let v_sq = velocity_mps.norm_squared();
    let speed = v_sq.sqrt();
    // Blade profile power: δ/8 (F/(c_T ρ A) + 3|v|²) √(ρ c_S² A F / c_T).
    let profile_w = delta / 8.0
        * (f / (c_t * rho * area) + 3.0 * v_sq)
        * (rho * c_s * c_s * area * f / c_t).sqrt();
    // Climb power m' g |v| sin τ_c = m' g v_z (SPEC §5 [reading] for descent).
    let climb_rate = if reading.descent_recovers_energy {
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
