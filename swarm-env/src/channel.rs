//! The air-to-ground channel (SPEC §3): 3GPP TR 36.777 UMi-AV LoS probability and path losses,
//! the mean path loss of eq. 4, obstruction, and small-scale fading.
//!
//! Distances are in metres, the carrier in GHz, losses in dB. The per-altitude terms
//! (log10 h, d0, p1) are computed once per UAV per slot in [`AltitudeTerms`]; the free functions
//! are the same formulas for one link.

use rand::Rng;
use rand_distr::{Distribution, Exp1, StandardNormal};
use serde::{Deserialize, Serialize};

/// Converts dBm to W.
pub fn dbm_to_w(power_dbm: f64) -> f64 {
    10f64.powf((power_dbm - 30.0) / 10.0)
}

/// Converts a loss in dB to the linear power gain 10^(−L/10).
#[inline]
pub fn loss_db_to_gain(loss_db: f64) -> f64 {
    // exp is several times cheaper than powf and this runs M·K times per slot.
    (-loss_db * (std::f64::consts::LN_10 / 10.0)).exp()
}

/// The three path losses of one link (dB).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathLosses {
    /// Free-space loss PL_FS.
    pub free_space_db: f64,
    /// LoS loss, max(PL_FS, UMi-AV LoS).
    pub los_db: f64,
    /// NLoS loss, max(PL_LoS, UMi-AV NLoS).
    pub nlos_db: f64,
}

/// Terms of the UMi-AV model that depend only on the UAV altitude and the carrier.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AltitudeTerms {
    h_m: f64,
    h_sq_m2: f64,
    /// Breakpoint distance d0 = max(294.05 log10 h − 432.94, 18) (m).
    d0_m: f64,
    /// p1 = 233.98 log10 h − 0.95 (m).
    p1_m: f64,
    /// 1 / p1.
    inv_p1: f64,
    /// 20 log10(40π f_c / 3), so PL_FS = this + 20 log10 d3D.
    free_space_const_db: f64,
    /// Slope of the LoS term in log10 d3D: 22.25 − 0.5 log10 h.
    los_slope: f64,
    /// 30.9 + 20 log10 f_c.
    los_const_db: f64,
    /// Slope of the NLoS term in log10 d3D: 43.2 − 7.6 log10 h.
    nlos_slope: f64,
    /// 32.4 + 20 log10 f_c.
    nlos_const_db: f64,
}

impl AltitudeTerms {
    /// The terms for a UAV at altitude `h_m` (m) on carrier `carrier_ghz` (GHz).
    pub fn new(h_m: f64, carrier_ghz: f64) -> Self {
        let log10_h = h_m.log10();
        let log10_fc = carrier_ghz.log10();
        let p1_m = 233.98 * log10_h - 0.95;
        Self {
            h_m,
            h_sq_m2: h_m * h_m,
            d0_m: (294.05 * log10_h - 432.94).max(18.0),
            p1_m,
            inv_p1: 1.0 / p1_m,
            free_space_const_db: 20.0 * (40.0 * std::f64::consts::PI * carrier_ghz / 3.0).log10(),
            los_slope: 22.25 - 0.5 * log10_h,
            los_const_db: 30.9 + 20.0 * log10_fc,
            nlos_slope: 43.2 - 7.6 * log10_h,
            nlos_const_db: 32.4 + 20.0 * log10_fc,
        }
    }

    /// The UAV altitude these terms were made for (m).
    pub fn altitude_m(&self) -> f64 {
        self.h_m
    }

    /// P_LoS at horizontal distance `d2d_m` (SPEC §3, TR 36.777 form **[reading]**).
    #[inline]
    pub fn los_probability(&self, d2d_m: f64) -> f64 {
        if d2d_m <= self.d0_m {
            1.0
        } else {
            let ratio = self.d0_m / d2d_m;
            ratio + (-d2d_m * self.inv_p1).exp() * (1.0 - ratio)
        }
    }

    /// The free-space, LoS and NLoS losses at horizontal distance `d2d_m`.
    #[inline]
    pub fn path_losses(&self, d2d_m: f64) -> PathLosses {
        // log10 d3D = ½ log10(d2D² + h²): one logarithm, no square root.
        let log10_d3d = (0.5 * std::f64::consts::LOG10_E) * (d2d_m * d2d_m + self.h_sq_m2).ln();
        let free_space_db = self.free_space_const_db + 20.0 * log10_d3d;
        let los_db = free_space_db.max(self.los_const_db + self.los_slope * log10_d3d);
        let nlos_db = los_db.max(self.nlos_const_db + self.nlos_slope * log10_d3d);
        PathLosses {
            free_space_db,
            los_db,
            nlos_db,
        }
    }

    /// Mean path loss L (eq. 4); an obstructed GU gets PL_NLoS + `obstruction_extra_db`.
    #[inline]
    pub fn mean_path_loss_db(
        &self,
        d2d_m: f64,
        obstructed: bool,
        obstruction_extra_db: f64,
    ) -> f64 {
        let losses = self.path_losses(d2d_m);
        if obstructed {
            losses.nlos_db + obstruction_extra_db
        } else {
            let p_los = self.los_probability(d2d_m);
            p_los * losses.los_db + (1.0 - p_los) * losses.nlos_db
        }
    }
}

/// P_LoS of one link: UAV at altitude `h_m`, GU at horizontal distance `d2d_m`.
pub fn los_probability(d2d_m: f64, h_m: f64) -> f64 {
    // The LoS probability does not depend on the carrier; any valid one will do.
    AltitudeTerms::new(h_m, 1.0).los_probability(d2d_m)
}

/// The free-space, LoS and NLoS losses of one link (dB).
pub fn path_losses(d2d_m: f64, h_m: f64, carrier_ghz: f64) -> PathLosses {
    AltitudeTerms::new(h_m, carrier_ghz).path_losses(d2d_m)
}

/// Mean path loss of one link (eq. 4, dB), with obstruction.
pub fn mean_path_loss_db(
    d2d_m: f64,
    h_m: f64,
    carrier_ghz: f64,
    obstructed: bool,
    obstruction_extra_db: f64,
) -> f64 {
    AltitudeTerms::new(h_m, carrier_ghz).mean_path_loss_db(d2d_m, obstructed, obstruction_extra_db)
}

/// Small-scale fading of the power gain |h|², drawn i.i.d. per UAV–GU pair per slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FadingModel {
    /// No fading: |h|² = 1.
    None,
    /// Rayleigh fading: |h|² ~ Exp(1).
    Rayleigh,
    /// Rician fading with the config's K-factor; E|h|² = 1.
    Rician,
}

/// A fading model ready to draw, with its parameters resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fading {
    /// |h|² = 1.
    None,
    /// |h|² ~ Exp(1).
    Rayleigh,
    /// h = √(K/(K+1)) + √(1/(K+1))·CN(0, 1).
    Rician {
        /// √(K/(K+1)), the line-of-sight amplitude.
        los_amplitude: f64,
        /// √(1/(2(K+1))), the standard deviation of each scattered component.
        scatter_std: f64,
    },
}

impl Fading {
    /// Resolves `model` with the Rician K-factor `k_factor` (linear).
    pub fn new(model: FadingModel, k_factor: f64) -> Self {
        match model {
            FadingModel::None => Fading::None,
            FadingModel::Rayleigh => Fading::Rayleigh,
            FadingModel::Rician => Fading::Rician {
                los_amplitude: (k_factor / (k_factor + 1.0)).sqrt(),
                scatter_std: (0.5 / (k_factor + 1.0)).sqrt(),
            },
        }
    }

    /// Draws one power gain |h|² (mean 1).
    #[inline]
    pub fn sample_power_gain<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        match *self {
            Fading::None => 1.0,
            Fading::Rayleigh => Exp1.sample(rng),
            Fading::Rician {
                los_amplitude,
                scatter_std,
            } => {
                let re: f64 = StandardNormal.sample(rng);
                let im: f64 = StandardNormal.sample(rng);
                let re = los_amplitude + scatter_std * re;
                let im = scatter_std * im;
                re * re + im * im
            }
        }
    }
}
