//! [`SwarmEnv`]: one episode of the UAV swarm MDP (SPEC §6).
//!
//! Order within a slot: GUs move, then UAVs move, then the channel, rates, fairness and energy
//! are computed at the new positions; the reward η(t) = f̂(t) R_c(t) / E(t) (eq. 32) belongs to
//! that slot. `step` allocates nothing: every buffer is sized at construction.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::action::{self, ActionError, JointAction};
use crate::channel::{loss_db_to_gain, AltitudeTerms, Fading};
use crate::config::{Config, ConfigError};
use crate::energy::propulsion_energy_j;
use crate::fairness::{jain_index, FairnessReset};
use crate::mask::AssignmentMask;
use crate::mobility::{self, Interventions, MotionCommand, MotionLimits};
use crate::observation::{write_observation, ObservedState};
use crate::obstruction::{is_obstructed, ObstructedArea};
use crate::rate::{user_rates, Allocation};

/// What happened in the slot just simulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotInfo {
    /// Which slot this was, 1-based (t in the paper).
    pub slot: usize,
    /// R_k(t) of every GU (bit/s/Hz).
    pub user_rates: Vec<f64>,
    /// R_c(t) (bit/s/Hz).
    pub sum_rate: f64,
    /// Jain's fairness f̂(t) on the cumulative rates the reward uses: the episode's, or under
    /// `fairness_reset = "never"` those carried across the env's episodes (SPEC §8).
    pub fairness: f64,
    /// E_m(t) of every UAV (J).
    pub uav_energy_j: Vec<f64>,
    /// E(t) = Σ_m E_m(t) (J).
    pub energy_j: f64,
    /// η(t) = f̂ R_c / E (bit/s/Hz per J).
    pub eta: f64,
    /// The reward, `reward_scale` · η(t) (with `fairness_exponent` β ≠ 1,
    /// `reward_scale` · f̂^β R_c / E).
    pub reward: f64,
    /// What the motion constraints overruled, per UAV.
    pub interventions: Vec<Interventions>,
    /// Whether each GU was inside an obstructed area.
    pub obstructed: Vec<bool>,
}

/// The metrics of one finished episode (SPEC §6).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Slots simulated (T).
    pub slots: usize,
    /// Σ_t r(t).
    pub episode_return: f64,
    /// f̂(T).
    pub final_fairness: f64,
    /// Mean of f̂(t) over the episode.
    pub mean_fairness: f64,
    /// Σ_t E(t) of the swarm (kJ).
    pub energy_kj: f64,
    /// Σ_t R_c(t) (bit/s/Hz summed over slots).
    pub sum_rate: f64,
    /// Σ_t f̂(t) R_c(t) / Σ_t E(t) (bit/Hz/J).
    pub energy_efficiency: f64,
    /// Motion interventions over the episode, by kind, all UAVs.
    pub interventions: Interventions,
    /// Mean UAV altitude h over UAVs and slots (m).
    pub mean_altitude_m: f64,
    /// Mean UAV speed |v| over UAVs and slots (m/s).
    pub mean_speed_mps: f64,
    /// Fraction of the M·N·T subcarrier assignments left idle.
    pub idle_fraction: f64,
    /// GUs that got no rate in the whole episode.
    pub unserved_users: u64,
}

impl EpisodeMetrics {
    /// How many real-valued metrics [`EpisodeMetrics::reals`] lists.
    pub const REALS: usize = 9;
    /// How many counts [`EpisodeMetrics::counts`] lists.
    pub const COUNTS: usize = 6;

    /// The real-valued metrics in one fixed order (the wire's; see
    /// [`EpisodeMetrics::from_parts`]).
    pub fn reals(&self) -> [f64; Self::REALS] {
        [
            self.episode_return,
            self.final_fairness,
            self.mean_fairness,
            self.energy_kj,
            self.sum_rate,
            self.energy_efficiency,
            self.mean_altitude_m,
            self.mean_speed_mps,
            self.idle_fraction,
        ]
    }

    /// The counts in one fixed order (the wire's): the interventions by kind, then the
    /// unserved GUs.
    pub fn counts(&self) -> [u64; Self::COUNTS] {
        let i = &self.interventions;
        [
            i.speed_clipped,
            i.accel_clipped,
            i.box_clipped,
            i.separation_halved,
            i.separation_stopped,
            self.unserved_users,
        ]
    }

    /// The metrics of `slots` slots from their [`EpisodeMetrics::reals`] and
    /// [`EpisodeMetrics::counts`].
    pub fn from_parts(
        slots: usize,
        reals: [f64; Self::REALS],
        counts: [u64; Self::COUNTS],
    ) -> Self {
        let [episode_return, final_fairness, mean_fairness, energy_kj, sum_rate, energy_efficiency, mean_altitude_m, mean_speed_mps, idle_fraction] =
            reals;
        let [speed_clipped, accel_clipped, box_clipped, separation_halved, separation_stopped, unserved_users] =
            counts;
        Self {
            slots,
            episode_return,
            final_fairness,
            mean_fairness,
            energy_kj,
            sum_rate,
            energy_efficiency,
            interventions: crate::Interventions {
                speed_clipped,
                accel_clipped,
                box_clipped,
                separation_halved,
                separation_stopped,
            },
            mean_altitude_m,
            mean_speed_mps,
            idle_fraction,
            unserved_users,
        }
    }

    /// The scalar metrics by name, for summaries and CSV.
    pub fn named_values(&self) -> [(&'static str, f64); 16] {
        let i = &self.interventions;
        [
            ("return", self.episode_return),
            ("final_fairness", self.final_fairness),
            ("mean_fairness", self.mean_fairness),
            ("energy_kj", self.energy_kj),
            ("sum_rate", self.sum_rate),
            ("energy_efficiency", self.energy_efficiency),
            ("interventions_total", i.total() as f64),
            ("speed_clipped", i.speed_clipped as f64),
            ("accel_clipped", i.accel_clipped as f64),
            ("box_clipped", i.box_clipped as f64),
            ("separation_halved", i.separation_halved as f64),
            ("separation_stopped", i.separation_stopped as f64),
            ("mean_altitude_m", self.mean_altitude_m),
            ("mean_speed_mps", self.mean_speed_mps),
            ("idle_fraction", self.idle_fraction),
            ("unserved_users", self.unserved_users as f64),
        ]
    }
}

/// The result of one `step`.
#[derive(Debug)]
pub struct Transition<'a> {
    /// The observation after the slot (SPEC §6 layout).
    pub observation: &'a [f64],
    /// r(t).
    pub reward: f64,
    /// Whether this was slot T (the episode is over; call `reset`).
    pub done: bool,
    /// Details of the slot.
    pub info: &'a SlotInfo,
}

/// Why a step could not be taken. Nothing in the environment changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StepError {
    /// The action is invalid.
    #[error("invalid action: {0}")]
    Action(#[from] ActionError),
    /// All T slots of the episode are done; `reset` first.
    #[error("the episode is over after {slots} slots; call reset")]
    EpisodeOver {
        /// T, slots per episode of the evaluated scenario.
        slots: usize,
    },
}

/// Running sums over the current episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
struct EpisodeSums {
    episode_return: f64,
    fairness: f64,
    energy_j: f64,
    sum_rate: f64,
    fair_rate: f64,
    interventions: Interventions,
    /// Σ over slots and UAVs of h (m) and |v| (m/s).
    altitude_m: f64,
    speed_mps: f64,
    /// Idle subcarrier assignments.
    idle: u64,
}

/// One UAV swarm serving moving GUs, stepped one slot at a time.
#[derive(Debug, Clone)]
pub struct SwarmEnv {
    config: Config,
    limits: MotionLimits,
    fading: Fading,
    noise_w: f64,
    rng: Xoshiro256PlusPlus,
    slot: usize,
    user_positions_m: Vec<[f64; 2]>,
    uav_positions_m: Vec<Vector3<f64>>,
    uav_velocities_mps: Vec<Vector3<f64>>,
    prev_velocities_mps: Vec<Vector3<f64>>,
    areas: Vec<ObstructedArea>,
    /// Row-major M × K linear power gains G_k^m of the current slot.
    gains: Vec<f64>,
    /// R̄_k(t), cumulative rates since the episode start.
    cumulative_rates: Vec<f64>,
    /// R̄_k summed since the env was made: the reward's and the observation's under
    /// `fairness_reset = "never"` (SPEC §8); unused under `"episode"`.
    carried_rates: Vec<f64>,
    assignment: Vec<Option<usize>>,
    power_w: Vec<f64>,
    mask: AssignmentMask,
    observation: Vec<f64>,
    info: SlotInfo,
    sums: EpisodeSums,
}

/// Everything of a [`SwarmEnv`] that changes as it steps (its configuration and what is
/// derived from it are not here): with the same configuration, [`SwarmEnv::restore`] of a
/// [`SwarmEnv::state`] continues bit for bit as the env it was taken from would have.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvState {
    rng: Xoshiro256PlusPlus,
    slot: usize,
    user_positions_m: Vec<[f64; 2]>,
    uav_positions_m: Vec<[f64; 3]>,
    uav_velocities_mps: Vec<[f64; 3]>,
    prev_velocities_mps: Vec<[f64; 3]>,
    areas: Vec<ObstructedArea>,
    gains: Vec<f64>,
    cumulative_rates: Vec<f64>,
    carried_rates: Vec<f64>,
    assignment: Vec<Option<usize>>,
    power_w: Vec<f64>,
    observation: Vec<f64>,
    info: SlotInfo,
    sums: EpisodeSums,
}

/// A state that does not fit this env's configuration.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("env state: {field} has {actual} values, this scenario needs {expected}")]
pub struct RestoreError {
    /// Which part of the state.
    pub field: &'static str,
    /// What the scenario needs.
    pub expected: usize,
    /// What the state holds.
    pub actual: usize,
}

fn to_arrays(v: &[Vector3<f64>]) -> Vec<[f64; 3]> {
    v.iter().map(|q| [q.x, q.y, q.z]).collect()
}

fn to_vectors(v: &[[f64; 3]]) -> Vec<Vector3<f64>> {
    v.iter().map(|q| Vector3::new(q[0], q[1], q[2])).collect()
}

impl SwarmEnv {
    /// The env's dynamic state (SPEC §1–6's positions, velocities, obstruction, cumulative
    /// rates, the episode's sums and the random stream), for an exact resume.
    pub fn state(&self) -> EnvState {
        EnvState {
            rng: self.rng.clone(),
            slot: self.slot,
            user_positions_m: self.user_positions_m.clone(),
            uav_positions_m: to_arrays(&self.uav_positions_m),
            uav_velocities_mps: to_arrays(&self.uav_velocities_mps),
            prev_velocities_mps: to_arrays(&self.prev_velocities_mps),
            areas: self.areas.clone(),
            gains: self.gains.clone(),
            cumulative_rates: self.cumulative_rates.clone(),
            carried_rates: self.carried_rates.clone(),
            assignment: self.assignment.clone(),
            power_w: self.power_w.clone(),
            observation: self.observation.clone(),
            info: self.info.clone(),
            sums: self.sums,
        }
    }

    /// Puts `state` (from [`SwarmEnv::state`] of an env of the same configuration) in place:
    /// the env then continues exactly as that one would. A state of other dimensions is an
    /// error and changes nothing.
    pub fn restore(&mut self, state: EnvState) -> Result<(), RestoreError> {
        let c = &self.config;
        let (m, k, n) = (c.num_uavs, c.num_users, c.num_subcarriers);
        let checks = [
            ("user_positions_m", k, state.user_positions_m.len()),
            ("uav_positions_m", m, state.uav_positions_m.len()),
            ("uav_velocities_mps", m, state.uav_velocities_mps.len()),
            ("prev_velocities_mps", m, state.prev_velocities_mps.len()),
            ("areas", c.obstruction.count, state.areas.len()),
            ("gains", m * k, state.gains.len()),
            ("cumulative_rates", k, state.cumulative_rates.len()),
            ("carried_rates", k, state.carried_rates.len()),
            ("assignment", m * n, state.assignment.len()),
            ("power_w", m * n, state.power_w.len()),
            ("observation", c.observation_len(), state.observation.len()),
            ("info.user_rates", k, state.info.user_rates.len()),
            ("info.uav_energy_j", m, state.info.uav_energy_j.len()),
            ("info.interventions", m, state.info.interventions.len()),
            ("info.obstructed", k, state.info.obstructed.len()),
        ];
        for (field, expected, actual) in checks {
            if expected != actual {
                return Err(RestoreError {
                    field,
                    expected,
                    actual,
                });
            }
        }
        if state.slot > c.slots_per_episode {
            return Err(RestoreError {
                field: "slot",
                expected: c.slots_per_episode,
                actual: state.slot,
            });
        }
        if state.assignment.iter().flatten().any(|&u| u >= k) {
            return Err(RestoreError {
                field: "assignment (a GU index)",
                expected: k,
                actual: k + 1,
            });
        }
        self.rng = state.rng;
        self.slot = state.slot;
        self.user_positions_m = state.user_positions_m;
        self.uav_positions_m = to_vectors(&state.uav_positions_m);
        self.uav_velocities_mps = to_vectors(&state.uav_velocities_mps);
        self.prev_velocities_mps = to_vectors(&state.prev_velocities_mps);
        self.areas = state.areas;
        self.gains = state.gains;
        self.cumulative_rates = state.cumulative_rates;
        self.carried_rates = state.carried_rates;
        self.assignment = state.assignment;
        self.power_w = state.power_w;
        self.observation = state.observation;
        self.info = state.info;
        self.sums = state.sums;
        Ok(())
    }

    /// An environment for `config` (validated here), reset with seed 0.
    pub fn new(config: Config) -> Result<Self, ConfigError> {
        config.validate()?;
        let (m, k, n) = (config.num_uavs, config.num_users, config.num_subcarriers);
        let mut env = Self {
            limits: MotionLimits::from_config(&config),
            fading: Fading::new(config.fading, config.rician_k_factor),
            noise_w: config.noise_w(),
            rng: Xoshiro256PlusPlus::seed_from_u64(0),
            slot: 0,
            user_positions_m: vec![[0.0; 2]; k],
            uav_positions_m: vec![Vector3::zeros(); m],
            uav_velocities_mps: vec![Vector3::zeros(); m],
            prev_velocities_mps: vec![Vector3::zeros(); m],
            areas: Vec::with_capacity(config.obstruction.count),
            gains: vec![0.0; m * k],
            cumulative_rates: vec![0.0; k],
            carried_rates: vec![0.0; k],
            assignment: vec![None; m * n],
            power_w: vec![0.0; m * n],
            mask: AssignmentMask::new(k),
            observation: vec![0.0; config.observation_len()],
            info: SlotInfo {
                slot: 0,
                user_rates: vec![0.0; k],
                sum_rate: 0.0,
                fairness: 0.0,
                uav_energy_j: vec![0.0; m],
                energy_j: 0.0,
                eta: 0.0,
                reward: 0.0,
                interventions: vec![Interventions::default(); m],
                obstructed: vec![false; k],
            },
            sums: EpisodeSums::default(),
            config,
        };
        env.reset(0);
        Ok(env)
    }

    /// Starts a new episode: GUs uniform on the area, new obstructed areas, UAVs at q(0) at
    /// rest. The same seed always gives the same episode for the same actions (under
    /// `fairness_reset = "never"` the rewards also depend on the env's earlier episodes).
    pub fn reset(&mut self, seed: u64) -> &[f64] {
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let c = &self.config;
        self.slot = 0;
        for p in &mut self.user_positions_m {
            *p = [
                self.rng.random::<f64>() * c.area_x_m,
                self.rng.random::<f64>() * c.area_y_m,
            ];
        }
        self.areas.clear();
        for _ in 0..c.obstruction.count {
            let area =
                ObstructedArea::random(&mut self.rng, c.obstruction.side_m, c.area_x_m, c.area_y_m);
            self.areas.push(area);
        }
        for (p, q0) in self
            .uav_positions_m
            .iter_mut()
            .zip(c.initial_positions_m().iter())
        {
            *p = Vector3::new(q0[0], q0[1], q0[2]);
        }
        self.uav_velocities_mps.fill(Vector3::zeros());
        self.cumulative_rates.fill(0.0);
        self.sums = EpisodeSums::default();
        update_obstructed(
            &self.areas,
            &self.user_positions_m,
            &mut self.info.obstructed,
        );
        self.info.slot = 0;
        self.info.user_rates.fill(0.0);
        self.info.uav_energy_j.fill(0.0);
        self.info.interventions.fill(Interventions::default());
        (self.info.sum_rate, self.info.fairness, self.info.energy_j) = (0.0, 0.0, 0.0);
        (self.info.eta, self.info.reward) = (0.0, 0.0);
        self.write_observation();
        &self.observation
    }

    /// Simulates one slot under `action` (SPEC §6 order). An invalid action is an error and
    /// changes nothing.
    pub fn step(&mut self, action: &JointAction) -> Result<Transition<'_>, StepError> {
        self.check(action)?;
        self.advance(action);
        Ok(self.transition())
    }

    /// Checks `action` as `step` would, without stepping.
    pub fn check(&mut self, action: &JointAction) -> Result<(), StepError> {
        if self.slot >= self.config.slots_per_episode {
            return Err(StepError::EpisodeOver {
                slots: self.config.slots_per_episode,
            });
        }
        action::validate(action, &self.config, &mut self.mask)?;
        Ok(())
    }

    /// The transition of the last slot simulated.
    pub(crate) fn transition(&self) -> Transition<'_> {
        Transition {
            observation: &self.observation,
            reward: self.info.reward,
            done: self.is_done(),
            info: &self.info,
        }
    }

    /// Steps a checked action, in SPEC §6's order: GUs move, UAVs move, then the channel, rates,
    /// fairness and energy at the new positions.
    pub(crate) fn advance(&mut self, action: &JointAction) {
        self.slot += 1;
        self.move_users();
        self.move_uavs(action);
        self.draw_channel();
        self.score(action);
        self.write_observation();
    }

    /// GUs move (uniform step, reflected at the edges); which are obstructed follows.
    fn move_users(&mut self) {
        let c = &self.config;
        for p in &mut self.user_positions_m {
            let step_m = self.rng.random::<f64>() * c.gu_max_step_m;
            let heading = self.rng.random::<f64>() * std::f64::consts::TAU;
            *p = mobility::gu_step(*p, step_m, heading, c.area_x_m, c.area_y_m);
        }
        update_obstructed(
            &self.areas,
            &self.user_positions_m,
            &mut self.info.obstructed,
        );
    }

    /// UAVs move under the hard constraints (SPEC §2); the velocities before are kept for the
    /// energy.
    fn move_uavs(&mut self, action: &JointAction) {
        self.prev_velocities_mps
            .copy_from_slice(&self.uav_velocities_mps);
        let commands = action.uavs.iter().map(|u| MotionCommand {
            speed_mps: u.speed_mps,
            azimuth_rad: u.azimuth_rad,
            polar_rad: u.polar_rad,
        });
        mobility::move_swarm(
            &mut self.uav_positions_m,
            &mut self.uav_velocities_mps,
            commands,
            &self.limits,
            &mut self.info.interventions,
        );
    }

    /// Channel gains at the new positions, fading drawn per pair (SPEC §3).
    fn draw_channel(&mut self) {
        let c = &self.config;
        let k_users = c.num_users;
        let extra_db = c.obstruction.extra_loss_db;
        for (m, q) in self.uav_positions_m.iter().enumerate() {
            let terms = AltitudeTerms::new(q.z, c.carrier_ghz);
            let row = &mut self.gains[m * k_users..(m + 1) * k_users];
            for (k, gain) in row.iter_mut().enumerate() {
                let [x, y] = self.user_positions_m[k];
                let d2d_m = ((q.x - x).powi(2) + (q.y - y).powi(2)).sqrt();
                let loss_db = terms.mean_path_loss_db(d2d_m, self.info.obstructed[k], extra_db);
                let fading = self.fading.sample_power_gain(&mut self.rng);
                *gain = fading * loss_db_to_gain(loss_db);
            }
        }
    }

    /// Rates, cumulative fairness, energy and the reward of the slot (SPEC §4–6), into `info`
    /// and the episode sums.
    fn score(&mut self, action: &JointAction) {
        let c = &self.config;
        for (m, uav) in action.uavs.iter().enumerate() {
            let n = c.num_subcarriers;
            self.assignment[m * n..(m + 1) * n].copy_from_slice(&uav.assignment);
            self.power_w[m * n..(m + 1) * n].copy_from_slice(&uav.power_w);
        }
        let allocation = Allocation {
            assignment: &self.assignment,
            power_w: &self.power_w,
            num_subcarriers: c.num_subcarriers,
        };
        let sum_rate = user_rates(
            &allocation,
            &self.gains,
            self.noise_w,
            &mut self.info.user_rates,
        );
        for (total, r) in self.cumulative_rates.iter_mut().zip(&self.info.user_rates) {
            *total += r;
        }
        let episode_fairness = jain_index(&self.cumulative_rates);
        let fairness = match c.fairness_reset {
            FairnessReset::Episode => episode_fairness,
            FairnessReset::Never => {
                for (total, r) in self.carried_rates.iter_mut().zip(&self.info.user_rates) {
                    *total += r;
                }
                jain_index(&self.carried_rates)
            }
        };
        let mut energy_j = 0.0;
        for m in 0..c.num_uavs {
            let e = propulsion_energy_j(
                &self.uav_velocities_mps[m],
                &self.prev_velocities_mps[m],
                c.slot_s,
                &c.airframe,
                c.energy_reading(),
            );
            self.info.uav_energy_j[m] = e;
            energy_j += e;
        }
        let eta = fairness * sum_rate / energy_j;
        // β = 1 takes eq. 32's own product, so the default reward keeps its every bit.
        let shaped = if c.fairness_exponent == 1.0 {
            eta
        } else {
            fairness.powf(c.fairness_exponent) * sum_rate / energy_j
        };
        let reward = c.reward_scale * shaped;

        let info = &mut self.info;
        info.slot = self.slot;
        info.sum_rate = sum_rate;
        info.fairness = fairness;
        info.energy_j = energy_j;
        info.eta = eta;
        info.reward = reward;

        let sums = &mut self.sums;
        sums.episode_return += reward;
        // The episode's metrics are per episode under either reset.
        sums.fairness += episode_fairness;
        sums.energy_j += energy_j;
        sums.sum_rate += sum_rate;
        sums.fair_rate += episode_fairness * sum_rate;
        for i in &info.interventions {
            sums.interventions.add(i);
        }
        for (q, v) in self.uav_positions_m.iter().zip(&self.uav_velocities_mps) {
            sums.altitude_m += q.z;
            sums.speed_mps += v.norm();
        }
        sums.idle += action.assignment().filter(Option::is_none).count() as u64;
    }

    fn write_observation(&mut self) {
        let state = ObservedState {
            user_positions_m: &self.user_positions_m,
            uav_positions_m: &self.uav_positions_m,
            uav_velocities_mps: &self.uav_velocities_mps,
            slot: self.slot,
            cumulative_rates: match self.config.fairness_reset {
                FairnessReset::Episode => &self.cumulative_rates,
                FairnessReset::Never => &self.carried_rates,
            },
        };
        write_observation(&self.config, &state, &mut self.observation);
    }

    /// R̄_k(t) of every GU: its rate summed since the episode started (SPEC §4).
    pub fn cumulative_rates(&self) -> &[f64] {
        &self.cumulative_rates
    }

    /// Whether all T slots are done.
    pub fn is_done(&self) -> bool {
        self.slot >= self.config.slots_per_episode
    }

    /// The metrics of the episode so far (of the whole episode once it is done).
    pub fn episode_metrics(&self) -> EpisodeMetrics {
        let (s, c) = (&self.sums, &self.config);
        let slots = self.slot;
        let per = |sum: f64, count: usize| if count > 0 { sum / count as f64 } else { 0.0 };
        EpisodeMetrics {
            slots,
            episode_return: s.episode_return,
            final_fairness: jain_index(&self.cumulative_rates),
            mean_fairness: if slots > 0 {
                s.fairness / slots as f64
            } else {
                0.0
            },
            energy_kj: s.energy_j / 1000.0,
            sum_rate: s.sum_rate,
            energy_efficiency: if s.energy_j != 0.0 {
                s.fair_rate / s.energy_j
            } else {
                0.0
            },
            interventions: s.interventions,
            mean_altitude_m: per(s.altitude_m, slots * c.num_uavs),
            mean_speed_mps: per(s.speed_mps, slots * c.num_uavs),
            idle_fraction: per(s.idle as f64, slots * c.num_uavs * c.num_subcarriers),
            unserved_users: self.cumulative_rates.iter().filter(|&&r| r == 0.0).count() as u64,
        }
    }

    /// The scenario.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Slots done in this episode.
    pub fn slot(&self) -> usize {
        self.slot
    }

    /// The current observation.
    pub fn observation(&self) -> &[f64] {
        &self.observation
    }

    /// The last slot's details.
    pub fn info(&self) -> &SlotInfo {
        &self.info
    }

    /// GU positions (m).
    pub fn user_positions_m(&self) -> &[[f64; 2]] {
        &self.user_positions_m
    }

    /// UAV positions (m).
    pub fn uav_positions_m(&self) -> &[Vector3<f64>] {
        &self.uav_positions_m
    }

    /// Appends every UAV's (x, y, h) then every GU's (x, y), in metres: what the extras'
    /// distances of [`Self::observation`] are computed from, stored with a transition in
    /// their place (`trajectory::distances`).
    pub fn extend_positions_m(&self, out: &mut Vec<f64>) {
        for p in &self.uav_positions_m {
            out.extend_from_slice(&[p.x, p.y, p.z]);
        }
        for w in &self.user_positions_m {
            out.extend_from_slice(w);
        }
    }

    /// UAV realised velocities of the last slot (m/s).
    pub fn uav_velocities_mps(&self) -> &[Vector3<f64>] {
        &self.uav_velocities_mps
    }

    /// This episode's obstructed areas.
    pub fn obstructed_areas(&self) -> &[ObstructedArea] {
        &self.areas
    }

    /// Row-major M × K power gains G_k^m of the last slot.
    pub fn gains(&self) -> &[f64] {
        &self.gains
    }
}

/// Marks each GU inside any obstructed area.
fn update_obstructed(areas: &[ObstructedArea], users_m: &[[f64; 2]], obstructed: &mut [bool]) {
    for (flag, p) in obstructed.iter_mut().zip(users_m) {
        *flag = is_obstructed(areas, p[0], p[1]);
    }
}
