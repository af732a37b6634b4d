//! The scenario configuration (SPEC §1): every constant of the model is a field here, with the
//! paper's Table 1 as the default.
//!
//! A `Config` comes from TOML ([`Config::from_toml_str`], [`Config::from_file`]); fields left out
//! keep their defaults and unknown fields are an error, so a typo never passes silently.
//! [`Config::validate`] checks every field and names the offending one in its error.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::channel::FadingModel;
use crate::energy::{AccelerationEnergy, Airframe, EnergyReading};
use crate::fairness::FairnessReset;
use crate::mobility::{grid_positions_m, UavStart};

/// The lowest UAV altitude for which the 3GPP TR 36.777 UMi-AV model is defined (m).
pub const UMI_AV_MIN_ALTITUDE_M: f64 = 22.5;
/// The highest UAV altitude for which the 3GPP TR 36.777 UMi-AV model is defined (m).
pub const UMI_AV_MAX_ALTITUDE_M: f64 = 300.0;
/// The largest number of GUs a scenario may have; assignments are carried as `u16` on the wire
/// with `u16::MAX` reserved for "idle".
pub const MAX_USERS: usize = u16::MAX as usize - 1;

/// The most obstructed squares a scenario may have: every reset places each one and every
/// slot tests every GU against each, so far more is surely a typo (and a huge count would
/// exhaust memory instead of failing with the field's name).
pub const MAX_OBSTRUCTIONS: usize = 10_000;

/// Obstructed areas (SPEC §1–3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObstructionConfig {
    /// Number of obstructed squares placed at every reset; default 2 (0 disables obstruction).
    pub count: usize,
    /// Side of each square (m); default 150 **[reading]**.
    pub side_m: f64,
    /// Extra path loss of an obstructed GU over the NLoS loss (dB); default 20 **[reading]**.
    pub extra_loss_db: f64,
}

impl Default for ObstructionConfig {
    fn default() -> Self {
        Self {
            count: 2,
            side_m: 150.0,
            extra_loss_db: 20.0,
        }
    }
}

/// The whole scenario. `Default` is the paper's Table 1 as settled in SPEC §1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
#[non_exhaustive]
pub struct Config {
    /// Number of UAVs, M; default 3.
    pub num_uavs: usize,
    /// Number of ground users (GUs), K; default 9.
    pub num_users: usize,
    /// Subcarriers per UAV, N; default 3.
    pub num_subcarriers: usize,
    /// Slots per episode, T; default 60.
    pub slots_per_episode: usize,
    /// Slot length, T_s (s); default 1.
    pub slot_s: f64,
    /// Area side along x, X (m); default 1500.
    pub area_x_m: f64,
    /// Area side along y, Y (m); default 1500.
    pub area_y_m: f64,
    /// Ceiling, Z (m); default 100. Altitudes are normalised by it in the observation.
    pub ceiling_m: f64,
    /// Lowest UAV altitude, h_min (m); default 40.
    pub h_min_m: f64,
    /// Highest UAV altitude, h_max (m); default 100.
    pub h_max_m: f64,
    /// Maximum UAV speed, v_max (m/s); default 20.
    pub v_max_mps: f64,
    /// Maximum UAV acceleration, a_max (m/s²); default 5.
    pub a_max_mps2: f64,
    /// Minimum separation between two UAVs, d_min (m); default 25.
    pub d_min_m: f64,
    /// Largest step of a GU in one slot, d_max (m); default 10.
    pub gu_max_step_m: f64,
    /// Maximum transmit power of one UAV over all its subcarriers, p_max (W); default 1 (30 dBm).
    pub p_max_w: f64,
    /// Carrier frequency, f_c (GHz); default 2.
    pub carrier_ghz: f64,
    /// Noise power of one subcarrier, σ² (dBm); default −107 **[reading]**.
    pub noise_dbm: f64,
    /// Small-scale fading of |h|²: `"none"`, `"rayleigh"` (default) or `"rician"`.
    pub fading: FadingModel,
    /// Rician K-factor (linear power ratio), used when `fading = "rician"`; default 10.
    pub rician_k_factor: f64,
    /// Obstructed areas.
    pub obstruction: ObstructionConfig,
    /// Airframe of every UAV (ρ, A, δ, c_S, S_FP, c_T, c_f, m', g).
    pub airframe: Airframe,
    /// Fixed initial UAV positions q_m(0) as `[x, y, h]` (m), one per UAV **[reading]**;
    /// empty when `uav_start = "grid"`.
    pub uav_initial_positions_m: Vec<[f64; 3]>,
    /// Where the UAVs start (beyond the paper): `"positions"` (default), at
    /// `uav_initial_positions_m`; or `"grid"`, on a regular grid of ⌈√M⌉ columns over the
    /// area at 60 m ([`crate::mobility::grid_positions_m`]), with
    /// `uav_initial_positions_m = []`. At `"positions"` it is left out of the serialised
    /// config, so every configuration without it keeps its hash.
    #[serde(skip_serializing_if = "is_listed")]
    pub uav_start: UavStart,
    /// Which acceleration a^c enters the thrust of eq. 14 (SPEC §5): `"full"` (default),
    /// a^c = q̈, so turning costs thrust; or `"tangential"`, only the change of speed along
    /// the flight direction. The speed-change limit of SPEC §2 is the same under both.
    pub acceleration_energy: AccelerationEnergy,
    /// `true` keeps eq. 15 as printed (descent recovers m'g·v_z); default `false` counts
    /// max(v_z, 0) (SPEC §5 **[reading]**).
    pub descent_recovers_energy: bool,
    /// Factor on the reward η(t) (SPEC §6); default 1.
    pub reward_scale: f64,
    /// β, the exponent of the fairness in the reward (beyond the paper): r(t) =
    /// `reward_scale` · f̂(t)^β R_c(t) / E(t). β = 1, the default, is eq. 32; a larger β pulls
    /// the policy harder towards fairness, 0 drops fairness from the reward. At 1 it is left
    /// out of the serialised config, so every configuration without it keeps its hash.
    #[serde(skip_serializing_if = "is_eq_32")]
    pub fairness_exponent: f64,
    /// When the R̄_k behind the reward's f̂ and the observation start again (SPEC §8):
    /// `"episode"` (default, SPEC §4) or `"never"` (carried across each env's episodes, the
    /// paper's effective reward). Episode metrics are per episode under both. At `"episode"`
    /// it is left out of the serialised config, so every configuration without it keeps its
    /// hash.
    #[serde(skip_serializing_if = "is_per_episode")]
    pub fairness_reset: FairnessReset,
    /// `true` appends K + M·K entries to the observation (beyond the paper; default `false`,
    /// SPEC §6's 2K + 6M + 1): each GU's served share R̄_k / max_j R̄_j and each UAV–GU
    /// distance over the area's diagonal, so a policy can see who is under-served and near.
    pub observation_extras: bool,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            num_uavs: 3,
            num_users: 9,
            num_subcarriers: 3,
            slots_per_episode: 60,
            slot_s: 1.0,
            area_x_m: 1500.0,
            area_y_m: 1500.0,
            ceiling_m: 100.0,
            h_min_m: 40.0,
            h_max_m: 100.0,
            v_max_mps: 20.0,
            a_max_mps2: 5.0,
            d_min_m: 25.0,
            gu_max_step_m: 10.0,
            p_max_w: 1.0,
            carrier_ghz: 2.0,
            noise_dbm: -107.0,
            fading: FadingModel::Rayleigh,
            rician_k_factor: 10.0,
            obstruction: ObstructionConfig::default(),
            airframe: Airframe::default(),
            uav_initial_positions_m: vec![
                [375.0, 375.0, 60.0],
                [1125.0, 375.0, 60.0],
                [750.0, 1125.0, 60.0],
            ],
            uav_start: UavStart::Positions,
            acceleration_energy: AccelerationEnergy::Full,
            descent_recovers_energy: false,
            reward_scale: 1.0,
            fairness_exponent: 1.0,
            fairness_reset: FairnessReset::Episode,
            observation_extras: false,
        }
    }
}

/// Whether β is eq. 32's (serde's `skip_serializing_if`).
fn is_eq_32(fairness_exponent: &f64) -> bool {
    *fairness_exponent == 1.0
}

/// Whether the UAVs start at listed positions, the default (serde's `skip_serializing_if`).
fn is_listed(start: &UavStart) -> bool {
    *start == UavStart::Positions
}

/// Whether R̄_k resets every episode, SPEC §4's default (serde's `skip_serializing_if`).
fn is_per_episode(reset: &FairnessReset) -> bool {
    *reset == FairnessReset::Episode
}

/// Why a configuration could not be loaded or is not valid.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A field holds a value the model cannot use.
    #[error("config field `{field}`: {message}")]
    Invalid {
        /// The offending field, with an index for list entries (`uav_initial_positions_m[2]`).
        field: String,
        /// What is wrong and what was found.
        message: String,
    },
    /// The TOML text does not parse into a `Config` (unknown field, wrong type, syntax).
    #[error("config {origin}: {source}")]
    Parse {
        /// The file it came from, or `<string>`.
        origin: String,
        /// The parser's error, which names the line and field.
        source: Box<toml::de::Error>,
    },
    /// The config file could not be read.
    #[error("config file {path}: {source}")]
    Io {
        /// The file or directory involved.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// `value` must be finite and strictly greater than `min`.
pub(crate) fn check_above(
    field: &str,
    value: f64,
    min: f64,
    unit: &str,
) -> Result<(), ConfigError> {
    if value.is_finite() && value > min {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be finite and > {min} {unit}, got {value}"),
        ))
    }
}

/// `value` must be finite and at least `min`.
pub(crate) fn check_at_least(
    field: &str,
    value: f64,
    min: f64,
    unit: &str,
) -> Result<(), ConfigError> {
    if value.is_finite() && value >= min {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be finite and >= {min} {unit}, got {value}"),
        ))
    }
}

fn check_count(field: &str, value: usize) -> Result<(), ConfigError> {
    if value >= 1 {
        Ok(())
    } else {
        Err(invalid(field, "must be at least 1, got 0"))
    }
}

impl Config {
    /// The energy model's reading of eq. 14–15 (SPEC §5).
    pub fn energy_reading(&self) -> EnergyReading {
        EnergyReading {
            acceleration: self.acceleration_energy,
            descent_recovers_energy: self.descent_recovers_energy,
        }
    }

    /// Parses TOML text (fields left out keep their defaults) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        Self::parse(text, "<string>")
    }

    /// Reads, parses and validates a TOML file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|source| ConfigError::Parse {
            origin: origin.to_string(),
            source: Box::new(source),
        })?;
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML text (every field, so a run records exactly what it used).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a Config always serialises to TOML")
    }

    /// The default scenario resized to `num_uavs` UAVs, `num_users` GUs and `num_subcarriers`
    /// subcarriers, with the UAVs' initial positions on a regular grid at 60 m (used for the
    /// scaling benchmarks and tests).
    pub fn with_counts(num_uavs: usize, num_users: usize, num_subcarriers: usize) -> Self {
        let mut config = Self {
            num_uavs,
            num_users,
            num_subcarriers,
            ..Self::default()
        };
        config.uav_initial_positions_m =
            grid_positions_m(num_uavs, config.area_x_m, config.area_y_m);
        config
    }

    /// q_m(0) of every UAV: the listed positions, or the grid's (`uav_start`).
    pub fn initial_positions_m(&self) -> std::borrow::Cow<'_, [[f64; 3]]> {
        match self.uav_start {
            UavStart::Positions => std::borrow::Cow::Borrowed(&self.uav_initial_positions_m),
            UavStart::Grid => std::borrow::Cow::Owned(grid_positions_m(
                self.num_uavs,
                self.area_x_m,
                self.area_y_m,
            )),
        }
    }

    /// Noise power of one subcarrier σ² (W).
    pub fn noise_w(&self) -> f64 {
        crate::channel::dbm_to_w(self.noise_dbm)
    }

    /// Length of the observation vector, 2K + 6M + 1 (SPEC §6), plus K + M·K with
    /// `observation_extras`.
    pub fn observation_len(&self) -> usize {
        crate::observation::ObservationLayout::new(self).len()
    }

    /// Checks every field; the error names the first offending one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_count("num_uavs", self.num_uavs)?;
        check_count("num_users", self.num_users)?;
        check_count("num_subcarriers", self.num_subcarriers)?;
        check_count("slots_per_episode", self.slots_per_episode)?;
        if self.num_users > MAX_USERS {
            return Err(invalid(
                "num_users",
                format!("must be at most {MAX_USERS}, got {}", self.num_users),
            ));
        }
        self.validate_area_and_altitudes()?;
        self.validate_motion()?;
        self.validate_radio()?;
        self.validate_obstruction()?;
        self.airframe.validate()?;
        check_above("reward_scale", self.reward_scale, 0.0, "")?;
        check_at_least("fairness_exponent", self.fairness_exponent, 0.0, "")?;
        self.validate_initial_positions()
    }

    /// T_s, the area, and the altitude range inside the UMi-AV model's.
    fn validate_area_and_altitudes(&self) -> Result<(), ConfigError> {
        check_above("slot_s", self.slot_s, 0.0, "s")?;
        check_above("area_x_m", self.area_x_m, 0.0, "m")?;
        check_above("area_y_m", self.area_y_m, 0.0, "m")?;
        check_above("ceiling_m", self.ceiling_m, 0.0, "m")?;
        check_above(
            "h_min_m",
            self.h_min_m,
            UMI_AV_MIN_ALTITUDE_M,
            "m (UMi-AV model range)",
        )?;
        check_above("h_max_m", self.h_max_m, self.h_min_m, "m (h_min_m)")?;
        if self.h_max_m > self.ceiling_m {
            return Err(invalid(
                "h_max_m",
                format!(
                    "must not exceed ceiling_m = {} m, got {}",
                    self.ceiling_m, self.h_max_m
                ),
            ));
        }
        if self.h_max_m > UMI_AV_MAX_ALTITUDE_M {
            return Err(invalid(
                "h_max_m",
                format!(
                    "must be <= {UMI_AV_MAX_ALTITUDE_M} m (UMi-AV model range), got {}",
                    self.h_max_m
                ),
            ));
        }
        Ok(())
    }

    /// UAV speed, acceleration and separation; the GUs' step.
    fn validate_motion(&self) -> Result<(), ConfigError> {
        check_above("v_max_mps", self.v_max_mps, 0.0, "m/s")?;
        check_above("a_max_mps2", self.a_max_mps2, 0.0, "m/s²")?;
        check_at_least("d_min_m", self.d_min_m, 0.0, "m")?;
        check_at_least("gu_max_step_m", self.gu_max_step_m, 0.0, "m")?;
        let min_side = self.area_x_m.min(self.area_y_m);
        if self.gu_max_step_m > min_side {
            return Err(invalid(
                "gu_max_step_m",
                format!(
                    "must not exceed the area's shorter side {min_side} m, got {}",
                    self.gu_max_step_m
                ),
            ));
        }
        Ok(())
    }

    /// Power, carrier, noise and fading.
    fn validate_radio(&self) -> Result<(), ConfigError> {
        check_above("p_max_w", self.p_max_w, 0.0, "W")?;
        check_above("carrier_ghz", self.carrier_ghz, 0.0, "GHz")?;
        if !self.noise_dbm.is_finite() {
            return Err(invalid(
                "noise_dbm",
                format!("must be finite, got {}", self.noise_dbm),
            ));
        }
        check_at_least("rician_k_factor", self.rician_k_factor, 0.0, "")?;
        Ok(())
    }

    /// The obstructed areas: how many, and that they fit.
    fn validate_obstruction(&self) -> Result<(), ConfigError> {
        let min_side = self.area_x_m.min(self.area_y_m);
        if self.obstruction.count > MAX_OBSTRUCTIONS {
            return Err(invalid(
                "obstruction.count",
                format!(
                    "must be at most {MAX_OBSTRUCTIONS}, got {}",
                    self.obstruction.count
                ),
            ));
        }
        check_above("obstruction.side_m", self.obstruction.side_m, 0.0, "m")?;
        if self.obstruction.count > 0 && self.obstruction.side_m > min_side {
            return Err(invalid(
                "obstruction.side_m",
                format!(
                    "must fit inside the area (<= {min_side} m), got {}",
                    self.obstruction.side_m
                ),
            ));
        }
        check_at_least(
            "obstruction.extra_loss_db",
            self.obstruction.extra_loss_db,
            0.0,
            "dB",
        )?;
        Ok(())
    }

    fn validate_initial_positions(&self) -> Result<(), ConfigError> {
        if self.uav_start == UavStart::Grid && !self.uav_initial_positions_m.is_empty() {
            return Err(invalid(
                "uav_initial_positions_m",
                format!(
                    "must be empty (`[]`) with uav_start = \"grid\", which places the UAVs; \
                     got {} positions",
                    self.uav_initial_positions_m.len()
                ),
            ));
        }
        let positions = &*self.initial_positions_m();
        // On the grid the field to change is the start, not a position.
        let name = |m: usize| match self.uav_start {
            UavStart::Positions => format!("uav_initial_positions_m[{m}]"),
            UavStart::Grid => format!("uav_start (grid position {m})"),
        };
        if positions.len() != self.num_uavs {
            return Err(invalid(
                "uav_initial_positions_m",
                format!(
                    "needs one [x, y, h] per UAV (num_uavs = {}), got {}",
                    self.num_uavs,
                    positions.len()
                ),
            ));
        }
        for (m, &[x, y, h]) in positions.iter().enumerate() {
            let field = name(m);
            let inside = (0.0..=self.area_x_m).contains(&x)
                && (0.0..=self.area_y_m).contains(&y)
                && (self.h_min_m..=self.h_max_m).contains(&h);
            if !inside {
                return Err(invalid(
                    field,
                    format!(
                        "[{x}, {y}, {h}] is outside [0, {}] × [0, {}] × [{}, {}] m",
                        self.area_x_m, self.area_y_m, self.h_min_m, self.h_max_m
                    ),
                ));
            }
            for (j, other) in positions.iter().enumerate().take(m) {
                let d = ((x - other[0]).powi(2) + (y - other[1]).powi(2) + (h - other[2]).powi(2))
                    .sqrt();
                if d < self.d_min_m {
                    return Err(invalid(
                        field,
                        format!(
                            "is {d:.3} m from UAV {j}, closer than d_min_m = {} m",
                            self.d_min_m
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}
