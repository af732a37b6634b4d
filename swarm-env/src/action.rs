//! The joint action of the swarm for one slot, in physical units, and its validation.
//!
//! Validation rejects what a policy must never produce (SPEC §2, §4): a GU served twice, an
//! unknown GU, a power that is negative, not finite or over budget, a non-finite speed, an angle
//! outside its range. Speeds outside [0, v_max] are *not* errors: the environment enforces the
//! motion limits and counts each intervention (see [`crate::mobility`]).

use std::f64::consts::{FRAC_PI_3, TAU};

use crate::mask::{AssignmentMask, MaskError};
use crate::Config;

/// Relative slack on Σ_n p_{m,n} ≤ p_max, for policies whose power split (p_max · softmax)
/// rounds a few ulps over the budget.
pub const POWER_BUDGET_RELATIVE_TOLERANCE: f64 = 1e-9;

/// One UAV's action for a slot.
#[derive(Debug, Clone, PartialEq)]
pub struct UavAction {
    /// For each of its N subcarriers, the GU served on it (`None` = idle).
    pub assignment: Vec<Option<usize>>,
    /// Transmit power on each subcarrier (W); Σ ≤ p_max. Ignored on idle subcarriers, which
    /// transmit nothing, but still counted in the budget.
    pub power_w: Vec<f64>,
    /// Commanded speed v (m/s); clipped to [0, v_max] and by a_max by the environment.
    pub speed_mps: f64,
    /// Azimuth θ ∈ [0, 2π) (rad).
    pub azimuth_rad: f64,
    /// Polar angle φ ∈ [π/3, 2π/3] from +z (rad).
    pub polar_rad: f64,
}

impl UavAction {
    /// Hover in place, every subcarrier idle.
    pub fn idle(num_subcarriers: usize) -> Self {
        Self {
            assignment: vec![None; num_subcarriers],
            power_w: vec![0.0; num_subcarriers],
            speed_mps: 0.0,
            azimuth_rad: 0.0,
            polar_rad: std::f64::consts::FRAC_PI_2,
        }
    }
}

/// The actions of all M UAVs for one slot.
#[derive(Debug, Clone, PartialEq)]
pub struct JointAction {
    /// One entry per UAV, in index order.
    pub uavs: Vec<UavAction>,
}

impl JointAction {
    /// Every UAV idle and hovering (a valid action for `config`).
    pub fn idle(config: &Config) -> Self {
        Self {
            uavs: vec![UavAction::idle(config.num_subcarriers); config.num_uavs],
        }
    }

    /// The assignment in (m, n) order.
    pub fn assignment(&self) -> impl Iterator<Item = Option<usize>> + '_ {
        self.uavs.iter().flat_map(|u| u.assignment.iter().copied())
    }
}

/// What is wrong with a joint action. Every variant names the UAV (and subcarrier) at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ActionError {
    /// Not one action per UAV.
    #[error("joint action has {got} UAV actions, the scenario has M = {expected}")]
    WrongUavCount {
        /// M.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// An assignment or power vector is not N long.
    #[error("UAV {uav}: `{field}` has {got} entries, expected N = {expected}")]
    WrongSubcarrierCount {
        /// The UAV.
        uav: usize,
        /// `assignment` or `power_w`.
        field: &'static str,
        /// N.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// An assignment names a GU that does not exist or is already served (eq. 17e–f).
    #[error("UAV {uav}, subcarrier {subcarrier}: {source}")]
    Assignment {
        /// The UAV.
        uav: usize,
        /// The subcarrier.
        subcarrier: usize,
        /// What the mask says.
        source: MaskError,
    },
    /// A NaN or infinite number.
    #[error("UAV {uav}: `{field}` is not finite ({value})")]
    NotFinite {
        /// The UAV.
        uav: usize,
        /// The field (`power_w[1]`, `speed_mps`, ...).
        field: String,
        /// The value.
        value: f64,
    },
    /// A negative transmit power.
    #[error("UAV {uav}: power_w[{subcarrier}] = {value} W is negative")]
    NegativePower {
        /// The UAV.
        uav: usize,
        /// The subcarrier.
        subcarrier: usize,
        /// The value.
        value: f64,
    },
    /// The powers of one UAV add up to more than p_max (17g).
    #[error("UAV {uav}: total power {total_w} W exceeds p_max = {p_max_w} W")]
    PowerOverBudget {
        /// The UAV.
        uav: usize,
        /// Σ_n p_{m,n}.
        total_w: f64,
        /// p_max.
        p_max_w: f64,
    },
    /// An azimuth outside [0, 2π).
    #[error("UAV {uav}: azimuth {value} rad is outside [0, 2π)")]
    AzimuthOutOfRange {
        /// The UAV.
        uav: usize,
        /// The value.
        value: f64,
    },
    /// A polar angle outside [π/3, 2π/3].
    #[error("UAV {uav}: polar angle {value} rad is outside [π/3, 2π/3]")]
    PolarOutOfRange {
        /// The UAV.
        uav: usize,
        /// The value.
        value: f64,
    },
}

fn finite(uav: usize, field: impl FnOnce() -> String, value: f64) -> Result<(), ActionError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ActionError::NotFinite {
            uav,
            field: field(),
            value,
        })
    }
}

/// Checks `action` against `config` without changing anything.
pub fn validate(
    action: &JointAction,
    config: &Config,
    mask: &mut AssignmentMask,
) -> Result<(), ActionError> {
    let n_sub = config.num_subcarriers;
    if action.uavs.len() != config.num_uavs {
        return Err(ActionError::WrongUavCount {
            expected: config.num_uavs,
            got: action.uavs.len(),
        });
    }
    mask.clear();
    for (m, uav) in action.uavs.iter().enumerate() {
        for (field, got) in [
            ("assignment", uav.assignment.len()),
            ("power_w", uav.power_w.len()),
        ] {
            if got != n_sub {
                return Err(ActionError::WrongSubcarrierCount {
                    uav: m,
                    field,
                    expected: n_sub,
                    got,
                });
            }
        }
        for (n, &option) in uav.assignment.iter().enumerate() {
            mask.choose(option)
                .map_err(|source| ActionError::Assignment {
                    uav: m,
                    subcarrier: n,
                    source,
                })?;
        }
        let mut total_w = 0.0;
        for (n, &p) in uav.power_w.iter().enumerate() {
            finite(m, || format!("power_w[{n}]"), p)?;
            if p < 0.0 {
                return Err(ActionError::NegativePower {
                    uav: m,
                    subcarrier: n,
                    value: p,
                });
            }
            total_w += p;
        }
        if total_w > config.p_max_w * (1.0 + POWER_BUDGET_RELATIVE_TOLERANCE) {
            return Err(ActionError::PowerOverBudget {
                uav: m,
                total_w,
                p_max_w: config.p_max_w,
            });
        }
        finite(m, || "speed_mps".into(), uav.speed_mps)?;
        finite(m, || "azimuth_rad".into(), uav.azimuth_rad)?;
        finite(m, || "polar_rad".into(), uav.polar_rad)?;
        if !(0.0..TAU).contains(&uav.azimuth_rad) {
            return Err(ActionError::AzimuthOutOfRange {
                uav: m,
                value: uav.azimuth_rad,
            });
        }
        if !(FRAC_PI_3..=2.0 * FRAC_PI_3).contains(&uav.polar_rad) {
            return Err(ActionError::PolarOutOfRange {
                uav: m,
                value: uav.polar_rad,
            });
        }
    }
    Ok(())
}
