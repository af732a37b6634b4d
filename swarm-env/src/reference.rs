//! Checking the crate's formulas against reference values in the format of
//! `shared/reference/golden.json` (SPEC §3–5).
//!
//! Every section is optional, so a file may hold any subset. Each value is compared with the
//! tolerance of `golden.json`: relative 1e-9, absolute 1e-9 near zero, i.e. the reported error
//! of a value is |got − expected| / max(|expected|, 1) and passes at ≤ [`TOLERANCE`].

use nalgebra::Vector3;
use serde::Deserialize;

use crate::channel::{self, AltitudeTerms};
use crate::energy::{propulsion_energy_j, AccelerationEnergy, Airframe, EnergyReading};
use crate::fairness::jain_index;
use crate::rate::{user_rates, Allocation};

/// The pass threshold of a normalised error.
pub const TOLERANCE: f64 = 1e-9;

/// A reference file.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct ReferenceFile {
    /// P_LoS cases.
    #[serde(default)]
    pub los_probability: Vec<LosCase>,
    /// Path-loss cases.
    #[serde(default)]
    pub path_loss_db: Vec<PathLossCase>,
    /// Propulsion-energy cases (default airframe).
    #[serde(default)]
    pub propulsion_energy_j: Vec<EnergyCase>,
    /// Jain's index cases.
    #[serde(default)]
    pub jain: Vec<JainCase>,
    /// Whole first slots: channel, rates, fairness, energy and η.
    #[serde(default)]
    pub slots: Vec<SlotCase>,
}

/// One P_LoS case.
#[derive(Debug, Clone, Deserialize)]
pub struct LosCase {
    /// Horizontal distance (m).
    pub d2d_m: f64,
    /// UAV altitude (m).
    pub h_m: f64,
    /// Expected P_LoS.
    pub p_los: f64,
}

/// One path-loss case.
#[derive(Debug, Clone, Deserialize)]
pub struct PathLossCase {
    /// Horizontal distance (m).
    pub d2d_m: f64,
    /// UAV altitude (m).
    pub h_m: f64,
    /// Carrier (GHz).
    pub fc_ghz: f64,
    /// Expected PL_LoS (dB).
    pub los_db: f64,
    /// Expected PL_NLoS (dB).
    pub nlos_db: f64,
    /// Expected mean loss, eq. 4 (dB).
    pub mean_db: f64,
    /// Expected loss when obstructed (dB).
    pub obstructed_mean_db: f64,
    /// The obstruction's extra loss (dB).
    pub obstruction_extra_db: f64,
}

/// One propulsion-energy case.
#[derive(Debug, Clone, Deserialize)]
pub struct EnergyCase {
    /// Velocity of the slot (m/s).
    pub v: [f64; 3],
    /// Velocity of the previous slot (m/s).
    pub v_prev: [f64; 3],
    /// Slot length (s).
    pub ts_s: f64,
    /// Expected energy with max(v_z, 0) (J).
    pub energy_j: f64,
    /// Expected energy with eq. 15 as printed (J).
    pub energy_j_descent_recovers: f64,
    /// Expected energy with max(v_z, 0) and `acceleration_energy = "full"` (J).
    pub energy_j_full_accel: f64,
}

/// One Jain's-index case.
#[derive(Debug, Clone, Deserialize)]
pub struct JainCase {
    /// The values.
    pub x: Vec<f64>,
    /// Expected index.
    pub jain: f64,
}

/// One slot computed from given positions, allocation and fading.
#[derive(Debug, Clone, Deserialize)]
pub struct SlotCase {
    /// UAV positions [x, y, h] (m).
    pub uav_pos: Vec<[f64; 3]>,
    /// GU positions [x, y] (m).
    pub user_pos: Vec<[f64; 2]>,
    /// M × N GU indices, −1 = idle.
    pub assign_user_by_uav_channel: Vec<Vec<i64>>,
    /// M × N powers (W).
    pub power_w: Vec<Vec<f64>>,
    /// Per GU, 1 = obstructed.
    pub obstructed: Vec<u8>,
    /// M × K fading power gains |h|².
    pub fading_power_gain_by_uav_user: Vec<Vec<f64>>,
    /// Carrier (GHz).
    pub fc_ghz: f64,
    /// Noise power per subcarrier (dBm).
    pub noise_dbm: f64,
    /// Obstruction extra loss (dB).
    pub obstruction_extra_db: f64,
    /// UAV velocities (m/s).
    pub uav_velocity: Vec<[f64; 3]>,
    /// UAV previous velocities (m/s).
    pub uav_velocity_prev: Vec<[f64; 3]>,
    /// Slot length (s).
    pub ts_s: f64,
    /// Expected R_k (bit/s/Hz).
    pub rate_bits_per_hz_by_user: Vec<f64>,
    /// Expected R_c.
    pub sum_rate: f64,
    /// Expected Jain's index of this slot's rates (first slot: cumulative = this slot).
    pub jain_this_slot_only: f64,
    /// Expected E(t) of the swarm (J), `acceleration_energy = "tangential"`.
    pub swarm_energy_j: f64,
    /// Expected η, `"tangential"`.
    pub eta: f64,
    /// Expected E(t) of the swarm (J), `acceleration_energy = "full"`.
    pub swarm_energy_j_full_accel: f64,
    /// Expected η, `"full"`.
    pub eta_full_accel: f64,
}

/// The worst error of one section.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionReport {
    /// Section name, as in the file.
    pub section: &'static str,
    /// Values compared.
    pub values: usize,
    /// Largest normalised error, 0 when the section is empty.
    pub worst_error: f64,
    /// Which value it was (`case 3: nlos_db`).
    pub worst_value: String,
}

impl SectionReport {
    /// Whether the section is within [`TOLERANCE`].
    pub fn passes(&self) -> bool {
        self.worst_error <= TOLERANCE
    }
}

/// A slot case whose shapes do not fit together.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("slots case {case}: {message}")]
pub struct ShapeError {
    /// Case index.
    pub case: usize,
    /// What does not fit.
    pub message: String,
}

/// Normalised error |got − expected| / max(|expected|, 1); NaN counts as infinitely wrong.
pub fn normalised_error(got: f64, expected: f64) -> f64 {
    let e = (got - expected).abs() / expected.abs().max(1.0);
    if e.is_nan() {
        f64::INFINITY
    } else {
        e
    }
}

struct Tracker {
    report: SectionReport,
}

impl Tracker {
    fn new(section: &'static str) -> Self {
        Self {
            report: SectionReport {
                section,
                values: 0,
                worst_error: 0.0,
                worst_value: String::new(),
            },
        }
    }

    fn compare(&mut self, case: usize, what: &str, got: f64, expected: f64) {
        let e = normalised_error(got, expected);
        self.report.values += 1;
        if e > self.report.worst_error || self.report.worst_value.is_empty() {
            self.report.worst_error = e;
            self.report.worst_value =
                format!("case {case}: {what} (got {got}, expected {expected})");
        }
    }
}

fn v3(v: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

/// Recomputes every value of `file` with this crate and reports the worst error per section.
pub fn check(file: &ReferenceFile) -> Result<Vec<SectionReport>, ShapeError> {
    let airframe = Airframe::default();
    let mut reports = Vec::new();

    let mut t = Tracker::new("los_probability");
    for (i, c) in file.los_probability.iter().enumerate() {
        t.compare(
            i,
            "p_los",
            channel::los_probability(c.d2d_m, c.h_m),
            c.p_los,
        );
    }
    reports.push(t.report);

    let mut t = Tracker::new("path_loss_db");
    for (i, c) in file.path_loss_db.iter().enumerate() {
        let losses = channel::path_losses(c.d2d_m, c.h_m, c.fc_ghz);
        t.compare(i, "los_db", losses.los_db, c.los_db);
        t.compare(i, "nlos_db", losses.nlos_db, c.nlos_db);
        let mean =
            channel::mean_path_loss_db(c.d2d_m, c.h_m, c.fc_ghz, false, c.obstruction_extra_db);
        t.compare(i, "mean_db", mean, c.mean_db);
        let obstructed =
            channel::mean_path_loss_db(c.d2d_m, c.h_m, c.fc_ghz, true, c.obstruction_extra_db);
        t.compare(i, "obstructed_mean_db", obstructed, c.obstructed_mean_db);
    }
    reports.push(t.report);

    let mut t = Tracker::new("propulsion_energy_j");
    for (i, c) in file.propulsion_energy_j.iter().enumerate() {
        let (v, v_prev) = (v3(&c.v), v3(&c.v_prev));
        let energy = |acceleration, descent_recovers_energy| {
            let reading = EnergyReading {
                acceleration,
                descent_recovers_energy,
            };
            propulsion_energy_j(&v, &v_prev, c.ts_s, &airframe, reading)
        };
        t.compare(
            i,
            "energy_j",
            energy(AccelerationEnergy::Tangential, false),
            c.energy_j,
        );
        t.compare(
            i,
            "energy_j_descent_recovers",
            energy(AccelerationEnergy::Tangential, true),
            c.energy_j_descent_recovers,
        );
        t.compare(
            i,
            "energy_j_full_accel",
            energy(AccelerationEnergy::Full, false),
            c.energy_j_full_accel,
        );
    }
    reports.push(t.report);

    let mut t = Tracker::new("jain");
    for (i, c) in file.jain.iter().enumerate() {
        t.compare(i, "jain", jain_index(&c.x), c.jain);
    }
    reports.push(t.report);

    let mut t = Tracker::new("slots");
    for (i, c) in file.slots.iter().enumerate() {
        check_slot(i, c, &airframe, &mut t)?;
    }
    reports.push(t.report);
    Ok(reports)
}

/// Checks that the lists of slot case `i` fit together; returns (M, K, N).
fn slot_shape(i: usize, c: &SlotCase) -> Result<(usize, usize, usize), ShapeError> {
    let shape = |message: String| ShapeError { case: i, message };
    let (m_uavs, k_users) = (c.uav_pos.len(), c.user_pos.len());
    let n_sub = c.assign_user_by_uav_channel.first().map_or(0, Vec::len);
    let rows_ok = |rows: &[Vec<f64>], width: usize| {
        rows.len() == m_uavs && rows.iter().all(|r| r.len() == width)
    };
    if c.assign_user_by_uav_channel.len() != m_uavs
        || c.assign_user_by_uav_channel
            .iter()
            .any(|r| r.len() != n_sub)
        || !rows_ok(&c.power_w, n_sub)
    {
        return Err(shape(format!(
            "assignment and power must both be {m_uavs} × {n_sub}"
        )));
    }
    if !rows_ok(&c.fading_power_gain_by_uav_user, k_users) || c.obstructed.len() != k_users {
        return Err(shape(format!(
            "fading must be {m_uavs} × {k_users} and obstructed {k_users} long"
        )));
    }
    if c.uav_velocity.len() != m_uavs
        || c.uav_velocity_prev.len() != m_uavs
        || c.rate_bits_per_hz_by_user.len() != k_users
    {
        return Err(shape("velocity and rate lists do not match M and K".into()));
    }
    Ok((m_uavs, k_users, n_sub))
}

fn check_slot(
    i: usize,
    c: &SlotCase,
    airframe: &Airframe,
    t: &mut Tracker,
) -> Result<(), ShapeError> {
    let shape = |message: String| ShapeError { case: i, message };
    let (m_uavs, k_users, n_sub) = slot_shape(i, c)?;
    let mut assignment = Vec::with_capacity(m_uavs * n_sub);
    for (m, row) in c.assign_user_by_uav_channel.iter().enumerate() {
        for (n, &u) in row.iter().enumerate() {
            assignment.push(match u {
                -1 => None,
                u if u >= 0 && (u as usize) < k_users => Some(u as usize),
                u => {
                    return Err(shape(format!(
                        "assignment[{m}][{n}] = {u} is not a GU or -1"
                    )))
                }
            });
        }
    }
    let power_w: Vec<f64> = c.power_w.iter().flatten().copied().collect();
    let mut gains = vec![0.0; m_uavs * k_users];
    for (m, q) in c.uav_pos.iter().enumerate() {
        let terms = AltitudeTerms::new(q[2], c.fc_ghz);
        for (k, u) in c.user_pos.iter().enumerate() {
            let d2d = ((q[0] - u[0]).powi(2) + (q[1] - u[1]).powi(2)).sqrt();
            let loss = terms.mean_path_loss_db(d2d, c.obstructed[k] != 0, c.obstruction_extra_db);
            gains[m * k_users + k] =
                c.fading_power_gain_by_uav_user[m][k] * channel::loss_db_to_gain(loss);
        }
    }
    let allocation = Allocation {
        assignment: &assignment,
        power_w: &power_w,
        num_subcarriers: n_sub,
    };
    let mut rates = vec![0.0; k_users];
    let sum_rate = user_rates(
        &allocation,
        &gains,
        channel::dbm_to_w(c.noise_dbm),
        &mut rates,
    );
    for (k, (&got, &expected)) in rates.iter().zip(&c.rate_bits_per_hz_by_user).enumerate() {
        t.compare(i, &format!("rate_bits_per_hz_by_user[{k}]"), got, expected);
    }
    t.compare(i, "sum_rate", sum_rate, c.sum_rate);
    let fairness = jain_index(&rates);
    t.compare(i, "jain_this_slot_only", fairness, c.jain_this_slot_only);
    let swarm_energy_j = |acceleration| -> f64 {
        let reading = EnergyReading {
            acceleration,
            descent_recovers_energy: false,
        };
        c.uav_velocity
            .iter()
            .zip(&c.uav_velocity_prev)
            .map(|(v, vp)| propulsion_energy_j(&v3(v), &v3(vp), c.ts_s, airframe, reading))
            .sum()
    };
    let tangential_j = swarm_energy_j(AccelerationEnergy::Tangential);
    t.compare(i, "swarm_energy_j", tangential_j, c.swarm_energy_j);
    t.compare(i, "eta", fairness * sum_rate / tangential_j, c.eta);
    let full_j = swarm_energy_j(AccelerationEnergy::Full);
    t.compare(
        i,
        "swarm_energy_j_full_accel",
        full_j,
        c.swarm_energy_j_full_accel,
    );
    t.compare(
        i,
        "eta_full_accel",
        fairness * sum_rate / full_j,
        c.eta_full_accel,
    );
    Ok(())
}
