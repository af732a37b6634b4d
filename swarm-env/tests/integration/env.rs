//! `SwarmEnv`, `VecEnv` and `evaluate` behaviour: determinism, errors, hand-derived slots.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_3, PI};

use swarm_env::action::ActionError;
use swarm_env::channel::FadingModel;
use swarm_env::mask::MaskError;
use swarm_env::{
    episode_seed, evaluate, Config, HeuristicPolicy, JointAction, Policy, RandomPolicy, StepError,
    SwarmEnv, VecEnv,
};

/// Runs one episode with a seeded random policy, recording every observation and info.
fn record_episode(
    config: &Config,
    env_seed: u64,
    policy_seed: u64,
) -> (Vec<Vec<f64>>, Vec<swarm_env::SlotInfo>) {
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let mut policy = RandomPolicy::new(config, policy_seed);
    let mut action = JointAction::idle(config);
    let mut observations = vec![env.reset(env_seed).to_vec()];
    let mut infos = Vec::new();
    loop {
        policy.act(observations.last().unwrap(), &mut action);
        let t = env.step(&action).unwrap();
        observations.push(t.observation.to_vec());
        infos.push(t.info.clone());
        if t.done {
            return (observations, infos);
        }
    }
}

#[test]
fn same_config_and_seed_give_bit_identical_episodes() {
    let config = Config::default();
    let a = record_episode(&config, 42, 7);
    let b = record_episode(&config, 42, 7);
    assert_eq!(a.0.len(), 61);
    // Compare bit patterns, so even −0.0 vs 0.0 or NaN would count.
    let bits = |v: &Vec<Vec<f64>>| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.0), bits(&b.0));
    assert_eq!(a.1, b.1);
    let c = record_episode(&config, 43, 7);
    assert_ne!(bits(&a.0), bits(&c.0));
}

#[test]
fn reset_reuses_nothing_from_the_previous_episode() {
    let config = Config::default();
    let fresh = record_episode(&config, 5, 1);
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let mut policy = RandomPolicy::new(&config, 99);
    let mut action = JointAction::idle(&config);
    env.reset(11);
    for _ in 0..17 {
        policy.act(env.observation(), &mut action);
        env.step(&action).unwrap();
    }
    // Same env object, reset mid-episode, must replay the fresh episode exactly.
    let mut policy = RandomPolicy::new(&config, 1);
    let mut obs = env.reset(5).to_vec();
    assert_eq!(obs, fresh.0[0]);
    for (t, expected) in fresh.1.iter().enumerate() {
        policy.act(&obs, &mut action);
        let tr = env.step(&action).unwrap();
        assert_eq!(tr.info, expected, "slot {}", t + 1);
        obs = tr.observation.to_vec();
    }
}

#[test]
fn observation_layout_and_reset_state() {
    let config = Config::default();
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let obs = env.reset(3).to_vec();
    assert_eq!(obs.len(), 2 * 9 + 6 * 3 + 1);
    // UAVs at q(0) = (375, 375, 60): normalised by X, Y, Z.
    assert_eq!(&obs[18..21], &[0.25, 0.25, 0.6]);
    assert_eq!(&obs[21..24], &[0.75, 0.25, 0.6]);
    assert_eq!(&obs[24..27], &[0.5, 0.75, 0.6]);
    assert!(obs[27..36].iter().all(|&v| v == 0.0), "at rest");
    assert_eq!(obs[36], 0.0);
    for (k, p) in env.user_positions_m().iter().enumerate() {
        assert!((obs[2 * k] - p[0] / 1500.0).abs() < 1e-15);
        assert!((obs[2 * k + 1] - p[1] / 1500.0).abs() < 1e-15);
    }
    assert_eq!(env.obstructed_areas().len(), 2);
    for a in env.obstructed_areas() {
        assert_eq!(a.side_m, 150.0);
        assert!(a.x_min_m >= 0.0 && a.x_min_m + a.side_m <= 1500.0);
        assert!(a.y_min_m >= 0.0 && a.y_min_m + a.side_m <= 1500.0);
    }
    let t = env.step(&JointAction::idle(&config)).unwrap();
    assert_eq!(t.observation[36], 1.0 / 60.0);
    assert_eq!(t.info.slot, 1);
}

#[test]
fn observation_extras_append_served_shares_and_distances() {
    let paper = Config::default();
    let mut config = paper.clone();
    config.observation_extras = true;
    // 2K + 6M + 1 = 37, then K = 9 served shares and M·K = 27 distances.
    assert_eq!(config.observation_len(), 37 + 9 + 27);
    let (with, _) = record_episode(&config, 8, 3);
    let (without, _) = record_episode(&paper, 8, 3);
    let diagonal_m = 1500f64.hypot(1500.0);
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let obs = env.reset(8).to_vec();
    // Before any slot nothing is served: every share is 0.
    assert!(obs[37..46].iter().all(|&s| s == 0.0));
    // UAV 0 at (375, 375, 60), by hand.
    for (k, w) in env.user_positions_m().iter().enumerate() {
        let d = ((375.0 - w[0]).powi(2) + (375.0 - w[1]).powi(2) + 3600.0).sqrt();
        assert!((obs[46 + k] - d / diagonal_m).abs() < 1e-15, "GU {k}");
    }
    let mut cumulative = [0.0f64; 9];
    let mut policy = RandomPolicy::new(&config, 3);
    let mut action = JointAction::idle(&config);
    for (t, (a, b)) in with.iter().zip(&without).enumerate() {
        // The extras change what is seen, never the dynamics: the paper's entries are equal.
        assert_eq!(&a[..37], &b[..], "slot {t}");
        if t == 0 {
            continue;
        }
        policy.act(env.observation(), &mut action);
        let step = env.step(&action).unwrap();
        for (c, r) in cumulative.iter_mut().zip(&step.info.user_rates) {
            *c += r;
        }
        let max = cumulative.iter().fold(0.0f64, |m, &r| m.max(r));
        for k in 0..9 {
            assert!(
                (a[37 + k] - cumulative[k] / max).abs() < 1e-12,
                "slot {t}, GU {k}"
            );
        }
        assert_eq!(a[37..46].iter().fold(0.0f64, |m, &s| m.max(s)), 1.0);
    }
}

/// E_m(t) of one 1 s slot under `acceleration` with the Table 1 airframe (J).
fn slot_energy_j(
    v: [f64; 3],
    v_prev: [f64; 3],
    acceleration: swarm_env::AccelerationEnergy,
) -> f64 {
    swarm_env::energy::propulsion_energy_j(
        &nalgebra::Vector3::from(v),
        &nalgebra::Vector3::from(v_prev),
        1.0,
        &swarm_env::energy::Airframe::default(),
        swarm_env::EnergyReading {
            acceleration,
            descent_recovers_energy: false,
        },
    )
}

#[test]
fn energy_by_hand_under_both_acceleration_readings() {
    use swarm_env::AccelerationEnergy::{Full, Tangential};
    // Hover and straight level flight at 10 m/s have no acceleration: both readings agree
    // (SPEC §5 checks: 70.56 J and 28.90 J, the bottom of the rotary-wing U-curve).
    for reading in [Full, Tangential] {
        let hover = slot_energy_j([0.0; 3], [0.0; 3], reading);
        assert!(
            (hover - 70.560532426638).abs() < 1e-9,
            "{reading:?}: {hover}"
        );
        let cruise = slot_energy_j([10.0, 0.0, 0.0], [10.0, 0.0, 0.0], reading);
        assert!(
            (cruise - 28.900539951845836).abs() < 1e-9,
            "{reading:?}: {cruise}"
        );
    }
    // A 90° turn at 10 m/s: under "full" a^c = (−10, 10, 0) m/s², so m'a^c adds thrust
    // (76.3 J, the independent figure; 76.29953644 from eq. 14–15 by hand); under
    // "tangential" the speed does not change and the turn is free.
    let turn_full = slot_energy_j([0.0, 10.0, 0.0], [10.0, 0.0, 0.0], Full);
    assert!((turn_full - 76.3).abs() < 0.05, "{turn_full}");
    assert!((turn_full - 76.2995364402727).abs() < 1e-9, "{turn_full}");
    let turn_tangential = slot_energy_j([0.0, 10.0, 0.0], [10.0, 0.0, 0.0], Tangential);
    assert!((turn_tangential - 28.900539951845836).abs() < 1e-9);
    // Reversing at 10 m/s: the loophole of the tangential reading (28.9 J, less than
    // hovering) against a 20 m/s² change of velocity under "full".
    let reverse_full = slot_energy_j([-10.0, 0.0, 0.0], [10.0, 0.0, 0.0], Full);
    assert!(
        (reverse_full - 122.72188993648594).abs() < 1e-9,
        "{reverse_full}"
    );
    let reverse_tangential = slot_energy_j([-10.0, 0.0, 0.0], [10.0, 0.0, 0.0], Tangential);
    assert!((reverse_tangential - 28.900539951845836).abs() < 1e-9);
}

#[test]
fn the_acceleration_reading_reaches_the_environment() {
    use swarm_env::AccelerationEnergy::{Full, Tangential};
    // One UAV flying a square at 5 m/s turns every few slots: with the full vector each turn
    // costs more than under the tangential reading, straight slots cost the same.
    let energies = |reading| {
        let mut config = Config::default();
        config.num_uavs = 1;
        config.num_users = 1;
        config.num_subcarriers = 1;
        config.uav_initial_positions_m = vec![[750.0, 750.0, 60.0]];
        config.acceleration_energy = reading;
        let mut env = SwarmEnv::new(config.clone()).unwrap();
        env.reset(3);
        let mut action = JointAction::idle(&config);
        (0..12)
            .map(|t| {
                action.uavs[0].speed_mps = 5.0;
                action.uavs[0].azimuth_rad = std::f64::consts::FRAC_PI_2 * (t / 3) as f64;
                action.uavs[0].polar_rad = std::f64::consts::FRAC_PI_2;
                env.step(&action).unwrap().info.uav_energy_j[0]
            })
            .collect::<Vec<_>>()
    };
    let (full, tangential) = (energies(Full), energies(Tangential));
    for t in 1..12 {
        if t % 3 == 0 {
            assert!(full[t] > tangential[t] + 1.0, "turn at slot {t}: {full:?}");
        } else {
            assert!((full[t] - tangential[t]).abs() < 1e-9, "slot {t}");
        }
    }
    assert_eq!(Config::default().acceleration_energy, Full);
}

#[test]
fn a_hovering_silent_swarm_gets_zero_reward_and_hover_energy() {
    let config = Config::default();
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    env.reset(0);
    let action = JointAction::idle(&config);
    for _ in 0..60 {
        let t = env.step(&action).unwrap();
        assert_eq!(t.reward, 0.0);
        assert_eq!(t.info.fairness, 0.0, "no GU served yet: f̂ = 0");
        for &e in &t.info.uav_energy_j {
            assert!((e - 70.560532426638).abs() < 1e-9, "hover energy {e}");
        }
    }
    assert!(env.is_done());
    let m = env.episode_metrics();
    assert!((m.energy_kj - 3.0 * 60.0 * 70.560532426638 / 1000.0).abs() < 1e-9);
    assert_eq!(m.sum_rate, 0.0);
    assert_eq!(m.interventions.total(), 0);
    // Diagnostics: hovering at q(0)'s 60 m, at rest, every draw idle, nobody served.
    assert!((m.mean_altitude_m - 60.0).abs() < 1e-9);
    assert_eq!(m.mean_speed_mps, 0.0);
    assert_eq!(m.idle_fraction, 1.0);
    assert_eq!(m.unserved_users, 9);
    assert_eq!(
        env.step(&action).unwrap_err(),
        StepError::EpisodeOver { slots: 60 },
        "stepping past T is an error"
    );
}

#[test]
fn one_slot_matches_a_hand_computation() {
    // One UAV, one GU, no fading, no obstruction, no GU motion: the slot is fully determined.
    let mut config = Config::with_counts(1, 1, 1);
    config.fading = FadingModel::None;
    config.obstruction.count = 0;
    config.gu_max_step_m = 0.0;
    config.uav_initial_positions_m = vec![[750.0, 750.0, 60.0]];
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    env.reset(1);
    let gu = env.user_positions_m()[0];
    let mut action = JointAction::idle(&config);
    action.uavs[0].assignment[0] = Some(0);
    action.uavs[0].power_w[0] = 0.5;
    // From rest, commanded 20 m/s east: the acceleration limit gives 5 m/s.
    action.uavs[0].speed_mps = 20.0;
    action.uavs[0].azimuth_rad = 0.0;
    action.uavs[0].polar_rad = FRAC_PI_2;
    let (info, reward) = {
        let t = env.step(&action).unwrap();
        (t.info.clone(), t.reward)
    };
    let q = env.uav_positions_m()[0];
    assert!((q.x - 755.0).abs() < 1e-12 && q.y == 750.0 && (q.z - 60.0).abs() < 1e-12);
    assert_eq!(info.interventions[0].accel_clipped, 1);
    assert_eq!(info.interventions[0].speed_clipped, 0);

    // Channel by hand (SPEC §3) at the new position.
    let d2d = ((755.0 - gu[0]).powi(2) + (750.0 - gu[1]).powi(2)).sqrt();
    let h: f64 = 60.0;
    let d3d = (d2d * d2d + h * h).sqrt();
    let fs = 20.0 * (40.0 * PI * d3d * 2.0 / 3.0).log10();
    let los = fs.max(30.9 + (22.25 - 0.5 * h.log10()) * d3d.log10() + 20.0 * 2f64.log10());
    let nlos = los.max(32.4 + (43.2 - 7.6 * h.log10()) * d3d.log10() + 20.0 * 2f64.log10());
    let d0 = (294.05 * h.log10() - 432.94).max(18.0);
    let p1 = 233.98 * h.log10() - 0.95;
    let p_los = if d2d <= d0 {
        1.0
    } else {
        d0 / d2d + (-d2d / p1).exp() * (1.0 - d0 / d2d)
    };
    let loss = p_los * los + (1.0 - p_los) * nlos;
    let snr = 0.5 * 10f64.powf(-loss / 10.0) / 10f64.powf((-107.0 - 30.0) / 10.0);
    let rate = (1.0 + snr).log2();
    assert!((info.user_rates[0] / rate - 1.0).abs() < 1e-12);
    assert_eq!(info.fairness, 1.0, "one GU is always fair");
    // Energy: accelerating from rest to 5 m/s level.
    let e = swarm_env::energy::propulsion_energy_j(
        &nalgebra::Vector3::new(5.0, 0.0, 0.0),
        &nalgebra::Vector3::zeros(),
        1.0,
        &config.airframe,
        config.energy_reading(),
    );
    assert!((info.energy_j - e).abs() < 1e-12);
    assert!((reward - rate / e).abs() < 1e-12 * reward);
}

#[test]
fn co_channel_interference_by_hand() {
    use swarm_env::rate::{sinr, user_rates, Allocation};
    // 2 UAVs × 2 subcarriers, 3 GUs; UAV 0 serves GU 0 on n=0 and GU 1 on n=1; UAV 1 serves
    // GU 2 on n=0 and is idle on n=1 (its power there must not interfere).
    let gains = [1e-9, 2e-9, 3e-9, /* UAV 1: */ 4e-9, 5e-9, 6e-9];
    let assignment = [Some(0), Some(1), Some(2), None];
    let power_w = [0.4, 0.6, 0.5, 0.5];
    let noise = 1e-12;
    let a = Allocation {
        assignment: &assignment,
        power_w: &power_w,
        num_subcarriers: 2,
    };
    let g00 = 0.4 * 1e-9 / (0.5 * 4e-9 + noise);
    let g01 = 0.6 * 2e-9 / noise;
    let g10 = 0.5 * 6e-9 / (0.4 * 3e-9 + noise);
    assert!((sinr(&a, &gains, 3, noise, 0, 0).unwrap() / g00 - 1.0).abs() < 1e-14);
    assert!((sinr(&a, &gains, 3, noise, 0, 1).unwrap() / g01 - 1.0).abs() < 1e-14);
    assert!((sinr(&a, &gains, 3, noise, 1, 0).unwrap() / g10 - 1.0).abs() < 1e-14);
    assert_eq!(sinr(&a, &gains, 3, noise, 1, 1), None);
    let mut rates = [0.0; 3];
    let sum = user_rates(&a, &gains, noise, &mut rates);
    let expected = [(1.0 + g00).log2(), (1.0 + g01).log2(), (1.0 + g10).log2()];
    for k in 0..3 {
        assert!((rates[k] / expected[k] - 1.0).abs() < 1e-12);
    }
    assert!((sum / expected.iter().sum::<f64>() - 1.0).abs() < 1e-12);
}

#[test]
fn invalid_actions_are_errors_that_change_nothing() {
    let config = Config::default();
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    env.reset(9);
    let valid = {
        let mut a = JointAction::idle(&config);
        a.uavs[0].assignment = vec![Some(0), Some(1), None];
        a.uavs[0].power_w = vec![0.5, 0.5, 0.0];
        a
    };
    env.step(&valid).unwrap();
    let before = (env.observation().to_vec(), env.info().clone(), env.slot());

    type Breaker = fn(&mut JointAction);
    type Expect = fn(&ActionError) -> bool;
    let cases: Vec<(Breaker, Expect)> = vec![
        (
            |a| {
                a.uavs.pop();
            },
            |e| {
                matches!(
                    e,
                    ActionError::WrongUavCount {
                        expected: 3,
                        got: 2
                    }
                )
            },
        ),
        (
            |a| a.uavs[1].assignment.push(None),
            |e| {
                matches!(
                    e,
                    ActionError::WrongSubcarrierCount {
                        uav: 1,
                        field: "assignment",
                        ..
                    }
                )
            },
        ),
        (
            |a| {
                a.uavs[2].power_w.pop();
            },
            |e| {
                matches!(
                    e,
                    ActionError::WrongSubcarrierCount {
                        uav: 2,
                        field: "power_w",
                        ..
                    }
                )
            },
        ),
        (
            |a| a.uavs[1].assignment[2] = Some(0),
            |e| {
                matches!(
                    e,
                    ActionError::Assignment {
                        uav: 1,
                        subcarrier: 2,
                        source: MaskError::AlreadyTaken { user: 0 }
                    }
                )
            },
        ),
        (
            |a| a.uavs[0].assignment[2] = Some(1),
            |e| {
                matches!(
                    e,
                    ActionError::Assignment {
                        uav: 0,
                        subcarrier: 2,
                        ..
                    }
                )
            },
        ),
        (
            |a| a.uavs[2].assignment[0] = Some(9),
            |e| {
                matches!(
                    e,
                    ActionError::Assignment {
                        source: MaskError::NoSuchUser {
                            user: 9,
                            num_users: 9
                        },
                        ..
                    }
                )
            },
        ),
        (
            |a| a.uavs[0].power_w[1] = 0.6,
            |e| matches!(e, ActionError::PowerOverBudget { uav: 0, .. }),
        ),
        (
            |a| a.uavs[1].power_w[0] = -0.1,
            |e| {
                matches!(
                    e,
                    ActionError::NegativePower {
                        uav: 1,
                        subcarrier: 0,
                        ..
                    }
                )
            },
        ),
        (
            |a| a.uavs[1].power_w[2] = f64::NAN,
            |e| matches!(e, ActionError::NotFinite { uav: 1, .. }),
        ),
        (
            |a| a.uavs[2].speed_mps = f64::NAN,
            |e| matches!(e, ActionError::NotFinite { uav: 2, .. }),
        ),
        (
            |a| a.uavs[2].speed_mps = f64::INFINITY,
            |e| matches!(e, ActionError::NotFinite { uav: 2, .. }),
        ),
        (
            |a| a.uavs[0].azimuth_rad = std::f64::consts::TAU,
            |e| matches!(e, ActionError::AzimuthOutOfRange { uav: 0, .. }),
        ),
        (
            |a| a.uavs[0].azimuth_rad = -0.1,
            |e| matches!(e, ActionError::AzimuthOutOfRange { uav: 0, .. }),
        ),
        (
            |a| a.uavs[1].polar_rad = FRAC_PI_3 - 1e-6,
            |e| matches!(e, ActionError::PolarOutOfRange { uav: 1, .. }),
        ),
        (
            |a| a.uavs[1].polar_rad = f64::NAN,
            |e| matches!(e, ActionError::NotFinite { uav: 1, .. }),
        ),
    ];
    for (i, (breaker, expected)) in cases.into_iter().enumerate() {
        let mut action = valid.clone();
        breaker(&mut action);
        match env.step(&action) {
            Err(StepError::Action(e)) => {
                assert!(expected(&e), "case {i}: unexpected error {e:?}");
                assert!(
                    e.to_string().contains("UAV") || e.to_string().contains("joint action"),
                    "{e}"
                );
            }
            other => panic!("case {i}: expected an action error, got {other:?}"),
        }
        assert_eq!(
            before,
            (env.observation().to_vec(), env.info().clone(), env.slot()),
            "case {i} changed the env"
        );
    }
    // Speeds outside [0, v_max] are constraints, not errors: enforced and counted.
    let mut fast = valid.clone();
    fast.uavs[0].speed_mps = 100.0;
    fast.uavs[1].speed_mps = -3.0;
    let t = env.step(&fast).unwrap();
    assert_eq!(t.info.interventions[0].speed_clipped, 1);
    assert_eq!(t.info.interventions[1].speed_clipped, 1);
}

#[test]
fn crowded_skies_trigger_every_kind_of_intervention() {
    let mut config = Config::with_counts(4, 4, 1);
    config.area_x_m = 120.0;
    config.area_y_m = 120.0;
    config.obstruction.side_m = 20.0;
    config.uav_initial_positions_m = vec![
        [30.0, 60.0, 60.0],
        [60.0, 60.0, 60.0],
        [90.0, 60.0, 60.0],
        [60.0, 90.0, 60.0],
    ];
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    env.reset(2);
    let mut action = JointAction::idle(&config);
    // Everyone flies towards the middle at full throttle, then outwards into the walls.
    for t in 0..config.slots_per_episode {
        for (m, uav) in action.uavs.iter_mut().enumerate() {
            let q = env.uav_positions_m()[m];
            let inward = (60.0 - q.y)
                .atan2(60.0 - q.x)
                .rem_euclid(std::f64::consts::TAU);
            let outward = (inward + PI).rem_euclid(std::f64::consts::TAU);
            uav.azimuth_rad = if t < 30 { inward } else { outward };
            uav.speed_mps = 40.0;
            uav.polar_rad = if t % 2 == 0 {
                FRAC_PI_3
            } else {
                2.0 * FRAC_PI_3
            };
        }
        env.step(&action).unwrap();
    }
    let i = env.episode_metrics().interventions;
    assert!(
        i.speed_clipped > 0 && i.accel_clipped > 0 && i.box_clipped > 0,
        "{i:?}"
    );
    assert!(i.separation_halved + i.separation_stopped > 0, "{i:?}");
}

#[test]
fn vec_env_matches_single_envs_and_auto_resets() {
    let mut config = Config::default();
    config.slots_per_episode = 5;
    let num_envs = 3;
    let mut vec_env = VecEnv::new(&config, num_envs, 77).unwrap();
    let mut singles: Vec<SwarmEnv> = (0..num_envs)
        .map(|_| SwarmEnv::new(config.clone()).unwrap())
        .collect();
    for (i, env) in singles.iter_mut().enumerate() {
        env.reset(episode_seed(77, i as u64, 0));
    }
    let d = config.observation_len();
    let mut policy = RandomPolicy::new(&config, 3);
    let mut actions = vec![JointAction::idle(&config); num_envs];
    for step in 1..=12 {
        for (i, a) in actions.iter_mut().enumerate() {
            policy.act(vec_env.observation(i), a);
        }
        let finished: Vec<_>;
        let (rewards, dones) = {
            let s = vec_env.step(&actions).unwrap();
            finished = s.finished.to_vec();
            (s.rewards.to_vec(), s.dones.to_vec())
        };
        let obs = vec_env.gather_observations().to_vec();
        assert_eq!(vec_env.rewards(), &rewards[..]);
        assert_eq!(vec_env.dones(), &dones[..]);
        for (i, env) in singles.iter_mut().enumerate() {
            let t = env.step(&actions[i]).unwrap();
            assert_eq!(rewards[i].to_bits(), t.reward.to_bits());
            assert_eq!(dones[i], t.done);
            assert_eq!(dones[i], step % 5 == 0);
            if t.done {
                // The observation after the final slot, kept apart from the reset one.
                assert_eq!(
                    &vec_env.final_observations()[i * d..(i + 1) * d],
                    t.observation,
                    "env {i} step {step}"
                );
                let episode = (step / 5 - 1) as u64;
                let f = finished
                    .iter()
                    .find(|f| f.env_index == i)
                    .expect("reported");
                assert_eq!(f.episode, episode);
                assert_eq!(f.seed, episode_seed(77, i as u64, episode));
                assert_eq!(f.metrics, env.episode_metrics());
                assert_eq!(f.metrics.slots, 5);
                env.reset(episode_seed(77, i as u64, episode + 1));
            }
            assert_eq!(
                &obs[i * d..(i + 1) * d],
                env.observation(),
                "env {i} step {step}"
            );
            assert_eq!(vec_env.observation(i), env.observation());
        }
        assert_eq!(finished.len(), if step % 5 == 0 { num_envs } else { 0 });
    }
    // A bad action anywhere steps nothing.
    let before = vec_env.gather_observations().to_vec();
    actions[1].uavs[0].polar_rad = 0.0;
    let err = vec_env.step(&actions).unwrap_err();
    assert!(err.to_string().starts_with("env 1:"), "{err}");
    assert_eq!(before, vec_env.gather_observations());
    assert!(vec_env.step(&actions[..2]).is_err());
}

#[test]
fn reseed_restarts_fresh_episodes_and_lets_running_ones_finish() {
    let mut config = Config::default();
    config.slots_per_episode = 4;
    let d = config.observation_len();
    let idle = vec![JointAction::idle(&config); 2];
    let mut vec_env = VecEnv::new(&config, 2, 1).unwrap();
    // Both envs at slot 0: reseeding resets them with the new stream's first seeds.
    vec_env.reseed(500);
    let mut fresh = SwarmEnv::new(config.clone()).unwrap();
    assert_eq!(vec_env.observation(1), fresh.reset(episode_seed(500, 1, 0)));
    assert_eq!(
        &vec_env.gather_observations()[d..],
        fresh.reset(episode_seed(500, 1, 0))
    );
    // Mid-episode: the running episodes finish, then the new stream continues at its start.
    vec_env.step(&idle).unwrap();
    vec_env.reseed(900);
    for _ in 0..2 {
        vec_env.step(&idle).unwrap();
    }
    let finished = vec_env.step(&idle).unwrap().finished.to_vec();
    assert_eq!(finished.len(), 2);
    assert_eq!(finished[0].seed, episode_seed(500, 0, 0));
    assert_eq!(finished[0].episode, 0);
    assert_eq!(vec_env.observation(0), fresh.reset(episode_seed(900, 0, 0)));
    assert_eq!(vec_env.episodes(), &[1, 1]);
    // A restarted shard reseeded at an episode boundary replays the same episode.
    let mut restarted = VecEnv::new(&config, 2, 12345).unwrap();
    restarted.reseed(900);
    assert_eq!(
        restarted.gather_observations(),
        vec_env.gather_observations()
    );
}

#[test]
fn episode_seeds_do_not_collide() {
    let mut seen = std::collections::HashSet::new();
    for base in 0..4 {
        for env in 0..16 {
            for episode in 0..64 {
                assert!(seen.insert(episode_seed(base, env, episode)));
            }
        }
    }
}

#[test]
fn evaluation_is_reproducible_and_the_heuristic_beats_random() {
    let config = Config::default();
    let run = |policy: &mut dyn Policy| evaluate(policy, &config, 12, 5).unwrap();
    let h1 = run(&mut HeuristicPolicy::new(&config));
    let h2 = run(&mut HeuristicPolicy::new(&config));
    assert_eq!(h1, h2);
    let r = run(&mut RandomPolicy::new(&config, 0));
    assert_eq!(h1.episodes.len(), 12);
    let mean = |e: &swarm_env::Evaluation, name| e.metric(name).unwrap().mean;
    assert!(
        mean(&h1, "return") > 1.5 * mean(&r, "return"),
        "heuristic {} vs random {}",
        mean(&h1, "return"),
        mean(&r, "return")
    );
    // Cruising near 10 m/s costs less than hovering (70.6 J/s): below 3 × 60 × 70.6 J.
    assert!(mean(&h1, "energy_kj") < 12.7);
    // Circling instead of hovering: never at rest, less energy, more return per joule.
    let loiter = run(&mut HeuristicPolicy::loiter(&config));
    assert_eq!(HeuristicPolicy::loiter(&config).name(), "heuristic-loiter");
    assert!(
        mean(&loiter, "mean_speed_mps") > 9.0,
        "cruising, not hovering"
    );
    assert!(mean(&loiter, "energy_kj") < mean(&h1, "energy_kj"));
    assert!(mean(&loiter, "return") > mean(&h1, "return"));
    let ret = h1.metric("return").unwrap();
    assert!(ret.min <= ret.mean && ret.mean <= ret.max && ret.std > 0.0);
    let by_hand = h1.episodes.iter().map(|e| e.episode_return).sum::<f64>() / 12.0;
    assert!((ret.mean - by_hand).abs() < 1e-12);
    assert!(evaluate(&mut HeuristicPolicy::new(&config), &config, 0, 0).is_err());
}

#[test]
fn fading_draws_have_unit_mean() {
    use rand::SeedableRng;
    use swarm_env::channel::Fading;
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
    let n = 200_000;
    for (fading, expected_var) in [
        (Fading::new(FadingModel::Rayleigh, 0.0), 1.0),
        // |h|² of Rician K has variance (2K + 1) / (K + 1)².
        (Fading::new(FadingModel::Rician, 4.0), 9.0 / 25.0),
    ] {
        let draws: Vec<f64> = (0..n).map(|_| fading.sample_power_gain(&mut rng)).collect();
        let mean = draws.iter().sum::<f64>() / n as f64;
        let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!((mean - 1.0).abs() < 0.01, "{fading:?} mean {mean}");
        assert!((var - expected_var).abs() < 0.03, "{fading:?} var {var}");
        assert!(draws.iter().all(|&x| x >= 0.0));
    }
    assert_eq!(
        Fading::new(FadingModel::None, 0.0).sample_power_gain(&mut rng),
        1.0
    );
}

#[test]
fn heuristic_fair_holds_back_the_gus_served_most() {
    use swarm_env::policy::HeuristicError;
    let paper = Config::default();
    let mut config = paper.clone();
    config.observation_extras = true;
    // It reads the served shares, so it needs them; its margin is a number ≥ 0.
    assert_eq!(
        HeuristicPolicy::fair(&paper, 0.1).unwrap_err(),
        HeuristicError::NeedsServedShares
    );
    for bad in [-0.1, f64::NAN, f64::INFINITY] {
        assert!(HeuristicPolicy::fair(&config, bad).is_err(), "{bad}");
    }
    let mut fair = HeuristicPolicy::fair(&config, 0.1).unwrap();
    assert_eq!(fair.name(), "heuristic-fair");

    // Shares (1.0, 0.9, then 0.1 × 7): mean 2.6 / 9 = 0.289, so above 1.1 × 0.289 = 0.318 only
    // GUs 0 and 1 wait; the 7 others take 7 of the 9 subcarriers, 2 stay idle and silent.
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let mut obs = env.reset(4).to_vec();
    let layout = swarm_env::observation::ObservationLayout::new(&config);
    let shares = [1.0, 0.9, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1];
    for (k, s) in shares.iter().enumerate() {
        obs[layout.served_share(k)] = *s;
    }
    let mut action = JointAction::idle(&config);
    fair.act(&obs, &mut action);
    let mut served: Vec<usize> = action
        .uavs
        .iter()
        .flat_map(|u| u.assignment.iter().flatten().copied())
        .collect();
    served.sort_unstable();
    assert_eq!(served, (2..9).collect::<Vec<_>>());
    for u in &action.uavs {
        for (a, p) in u.assignment.iter().zip(&u.power_w) {
            assert_eq!(a.is_none(), *p == 0.0);
        }
    }
    // With equal shares nobody waits: it acts as heuristic-loiter, motion included.
    let mut loiter = HeuristicPolicy::loiter(&config);
    let mut expected = JointAction::idle(&config);
    obs[layout.served_share(0)..layout.served_share(0) + 9].fill(0.5);
    let mut fair = HeuristicPolicy::fair(&config, 0.1).unwrap();
    fair.act(&obs, &mut action);
    loiter.act(&obs, &mut expected);
    assert_eq!(action, expected);

    // Over whole episodes: the same episodes as heuristic-loiter's (the extras change nothing
    // else), a margin no share can exceed reproduces it bit for bit, and 0.1 is fairer.
    let run = |policy: &mut dyn Policy, c: &Config| evaluate(policy, c, 10, 7).unwrap();
    let loiter_paper = run(&mut HeuristicPolicy::loiter(&paper), &paper);
    let loiter_extras = run(&mut HeuristicPolicy::loiter(&config), &config);
    assert_eq!(loiter_paper.episodes, loiter_extras.episodes);
    let never = run(&mut HeuristicPolicy::fair(&config, 9.0).unwrap(), &config);
    assert_eq!(never.episodes, loiter_paper.episodes);
    let fair = run(&mut HeuristicPolicy::fair(&config, 0.1).unwrap(), &config);
    let mean = |e: &swarm_env::Evaluation, name| e.metric(name).unwrap().mean;
    assert!(
        mean(&fair, "final_fairness") > mean(&loiter_paper, "final_fairness") + 0.05,
        "fair {} against loiter {}",
        mean(&fair, "final_fairness"),
        mean(&loiter_paper, "final_fairness")
    );
    assert!(mean(&fair, "idle_fraction") > mean(&loiter_paper, "idle_fraction"));
}

/// β (`fairness_exponent`) changes the reward to f̂^β R_c / E and nothing else: two slots of
/// one UAV serving first GU 0 then GU 1, by hand from the slots' own rates and energies.
#[test]
fn the_fairness_exponent_shapes_the_reward_by_hand() {
    let mut config = Config::with_counts(1, 2, 1);
    config.fading = FadingModel::None;
    config.obstruction.count = 0;
    config.uav_initial_positions_m = vec![[750.0, 750.0, 60.0]];
    let mut shaped = config.clone();
    shaped.fairness_exponent = 3.0;
    let (mut plain_env, mut shaped_env) = (
        SwarmEnv::new(config.clone()).unwrap(),
        SwarmEnv::new(shaped).unwrap(),
    );
    plain_env.reset(4);
    shaped_env.reset(4);
    let mut action = JointAction::idle(&config);
    action.uavs[0].power_w[0] = 1.0;
    let mut cumulative = [0.0f64; 2];
    for served in [0, 1] {
        action.uavs[0].assignment[0] = Some(served);
        let (a, reward_1) = {
            let t = plain_env.step(&action).unwrap();
            (t.info.clone(), t.reward)
        };
        let (b, reward_3) = {
            let t = shaped_env.step(&action).unwrap();
            (t.info.clone(), t.reward)
        };
        // The same slot: same rates, energy, fairness and η.
        assert_eq!(a.user_rates, b.user_rates);
        assert_eq!(
            (a.energy_j, a.fairness, a.eta),
            (b.energy_j, b.fairness, b.eta)
        );
        for (c, r) in cumulative.iter_mut().zip(&a.user_rates) {
            *c += r;
        }
        // Jain over the cumulative rates, by hand: (R̄_0 + R̄_1)² / (2 (R̄_0² + R̄_1²)).
        let f = (cumulative[0] + cumulative[1]).powi(2)
            / (2.0 * (cumulative[0].powi(2) + cumulative[1].powi(2)));
        let rate = a.user_rates[served];
        assert!(rate > 0.0 && a.user_rates[1 - served] == 0.0);
        assert!((a.fairness - f).abs() < 1e-12, "{} vs {f}", a.fairness);
        assert!((reward_1 - f * rate / a.energy_j).abs() < 1e-12 * reward_1);
        assert!((reward_3 - f.powi(3) * rate / a.energy_j).abs() < 1e-12 * reward_3);
        if served == 0 {
            assert_eq!(f, 0.5, "one of two GUs served");
        }
    }
    let mut bad = config;
    for beta in [-0.5, f64::NAN, f64::INFINITY] {
        bad.fairness_exponent = beta;
        let message = bad.validate().unwrap_err().to_string();
        assert!(message.contains("fairness_exponent"), "{message}");
    }
}

/// `fairness_reset = "never"` (SPEC §8) carries R̄_k into the next episode for the reward's f̂
/// and the observation, and for nothing else: two episodes of two slots, one UAV serving GU 0
/// through the first and GU 1 through the second, against the same env under `"episode"`, the
/// rewards by hand from the slots' own rates and energies.
#[test]
fn never_resetting_the_fairness_carries_the_rates_into_the_next_episode_by_hand() {
    use swarm_env::FairnessReset;
    let mut config = Config::with_counts(1, 2, 1);
    config.fading = FadingModel::None;
    config.obstruction.count = 0;
    config.slots_per_episode = 2;
    config.observation_extras = true;
    config.uav_initial_positions_m = vec![[750.0, 750.0, 60.0]];
    let mut carried = config.clone();
    carried.fairness_reset = FairnessReset::Never;
    let mut per_episode_env = SwarmEnv::new(config.clone()).unwrap();
    let mut carried_env = SwarmEnv::new(carried).unwrap();
    // Each GU's served share R̄_k / max R̄ in the observation (after 2K + 6M + 1 entries).
    let shares = |obs: &[f64]| obs[2 * 2 + 6 + 1..2 * 2 + 6 + 1 + 2].to_vec();
    let mut action = JointAction::idle(&config);
    action.uavs[0].power_w[0] = 1.0;
    let mut totals = [0.0f64; 2];
    for (episode, served) in [(0u64, 0usize), (1, 1)] {
        let a_obs = per_episode_env.reset(10 + episode).to_vec();
        let b_obs = carried_env.reset(10 + episode).to_vec();
        if episode == 0 {
            assert_eq!(a_obs, b_obs, "nothing carried yet");
        } else {
            assert_eq!(
                shares(&a_obs),
                vec![0.0, 0.0],
                "a new episode under \"episode\""
            );
            assert_eq!(shares(&b_obs), vec![1.0, 0.0], "GU 0's episode carried");
        }
        let mut episode_totals = [0.0f64; 2];
        action.uavs[0].assignment[0] = Some(served);
        for _ in 0..2 {
            let (a, reward_a) = {
                let t = per_episode_env.step(&action).unwrap();
                (t.info.clone(), t.reward)
            };
            let (b, reward_b) = {
                let t = carried_env.step(&action).unwrap();
                (t.info.clone(), t.reward)
            };
            assert_eq!((&a.user_rates, a.energy_j), (&b.user_rates, b.energy_j));
            let rate = a.user_rates[served];
            assert!(rate > 0.0 && a.user_rates[1 - served] == 0.0);
            totals[served] += rate;
            episode_totals[served] += rate;
            let jain = |x: [f64; 2]| (x[0] + x[1]).powi(2) / (2.0 * (x[0].powi(2) + x[1].powi(2)));
            // "episode": one GU served this episode, f̂ = 1/2 throughout.
            assert_eq!(jain(episode_totals), 0.5);
            assert!(
                (a.fairness - 0.5).abs() < 1e-12
                    && (reward_a - 0.5 * rate / a.energy_j).abs() < 1e-12 * reward_a
            );
            // "never": Jain over the rates of both episodes so far.
            let f = jain(totals);
            assert!((b.fairness - f).abs() < 1e-12, "{} vs {f}", b.fairness);
            assert!((reward_b - f * rate / b.energy_j).abs() < 1e-12 * reward_b);
            assert!((b.eta - f * rate / b.energy_j).abs() < 1e-12 * reward_b);
            if episode == 1 {
                assert!(f > 0.5, "GU 1's service evens the carried rates out: {f}");
            }
        }
        // The episode's metrics are per episode under both; only the return differs.
        let (ma, mb) = (
            per_episode_env.episode_metrics(),
            carried_env.episode_metrics(),
        );
        assert_eq!(ma.final_fairness, 0.5);
        assert_eq!(
            (
                ma.final_fairness,
                ma.mean_fairness,
                ma.energy_efficiency,
                ma.energy_kj,
                ma.sum_rate
            ),
            (
                mb.final_fairness,
                mb.mean_fairness,
                mb.energy_efficiency,
                mb.energy_kj,
                mb.sum_rate
            )
        );
        assert_eq!(
            per_episode_env.cumulative_rates(),
            carried_env.cumulative_rates()
        );
        if episode == 1 {
            assert!(mb.episode_return > ma.episode_return);
        } else {
            assert_eq!(mb.episode_return, ma.episode_return);
        }
    }
}

/// `fairness_carried` pools each GU's cumulative rate over the episodes (SPEC §8), by hand;
/// the per-episode metrics are untouched by it (each episode's final fairness is still Jain's
/// index of that episode's own R̄_k(T)).
#[test]
fn carried_fairness_pools_the_episodes_by_hand() {
    use swarm_env::{carried_fairness, carried_fairness_with_ci};
    // Three episodes that each served one GU alone: 1/3 each, perfectly fair pooled.
    let one_each = vec![
        vec![2.0, 0.0, 0.0],
        vec![0.0, 2.0, 0.0],
        vec![0.0, 0.0, 2.0],
    ];
    assert!((carried_fairness(&one_each) - 1.0).abs() < 1e-15);
    // Totals (3, 1): 4² / (2 · (9 + 1)) = 0.8.
    let two = vec![vec![2.0, 1.0], vec![1.0, 0.0]];
    assert!((carried_fairness(&two) - 0.8).abs() < 1e-15);
    assert_eq!(carried_fairness(&[]), 0.0);
    // Identical episodes: every replicate is the value itself.
    let same = vec![vec![1.0, 3.0]; 5];
    let ci = carried_fairness_with_ci(&same, 200, 1);
    assert!(ci.std_error < 1e-12 && ci.resamples == 200, "{ci:?}");
    assert!((ci.ci95_high - ci.ci95_low).abs() < 1e-12 && (ci.value - 0.8).abs() < 1e-12);
    // Replicates of the three one-GU episodes are fair only when they draw all three (6 of 27
    // draws): a spread below the value, an interval up to Jain's bound of 1.
    let ci = carried_fairness_with_ci(&one_each, 500, 9);
    assert!(ci.std_error > 0.1, "{ci:?}");
    assert_eq!(ci.ci95_high, 1.0);
    assert!(
        (ci.ci95_low - (1.0 - 1.96 * ci.std_error)).abs() < 1e-15,
        "{ci:?}"
    );
    assert_eq!(ci, carried_fairness_with_ci(&one_each, 500, 9));

    let config = Config::default();
    let e = evaluate(&mut RandomPolicy::new(&config, 3), &config, 6, 2).unwrap();
    assert_eq!(e.final_rates.len(), 6);
    for (m, rates) in e.episodes.iter().zip(&e.final_rates) {
        assert_eq!(
            m.final_fairness.to_bits(),
            swarm_env::fairness::jain_index(rates).to_bits()
        );
    }
    assert_eq!(e.fairness_carried.value, carried_fairness(&e.final_rates));
    let per_episode = e.metric("final_fairness").unwrap().mean;
    assert!(
        e.fairness_carried.value > per_episode,
        "pooling evens the GUs out: {} vs {per_episode}",
        e.fairness_carried.value
    );
    let ci = e.fairness_carried;
    assert!(
        ci.ci95_low <= ci.value && ci.value <= ci.ci95_high,
        "{ci:?}"
    );
}

/// A shard's state, taken mid-episode (100 slots of 60-slot episodes, so every env is 40 slots
/// into its second) and carried through bincode as a checkpoint carries it, restored into a
/// shard of another seed: from there the two step bit for bit alike, through a reseed and
/// episode ends, under "never" (carried rates) too. A state of another shard size or
/// scenario is refused and changes nothing.
#[test]
fn a_restored_shard_continues_exactly_as_the_one_it_was_taken_from() {
    use swarm_env::{FairnessReset, VecEnvState, VecRestoreError};
    for reset in [FairnessReset::Episode, FairnessReset::Never] {
        let mut config = Config::default();
        config.fairness_reset = reset;
        config.observation_extras = true;
        let num_envs = 3;
        let mut original = VecEnv::new(&config, num_envs, 77).unwrap();
        let mut policy = RandomPolicy::new(&config, 3);
        let mut actions = vec![JointAction::idle(&config); num_envs];
        let act = |env: &VecEnv, policy: &mut RandomPolicy, actions: &mut [JointAction]| {
            for (i, a) in actions.iter_mut().enumerate() {
                policy.act(env.observation(i), a);
            }
        };
        for _ in 0..100 {
            act(&original, &mut policy, &mut actions);
            original.step(&actions).unwrap();
        }
        let bytes =
            bincode::serde::encode_to_vec(original.state(), bincode::config::standard()).unwrap();
        let (state, _): (VecEnvState, usize) =
            bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
        assert_eq!(state, original.state());
        assert_eq!(state.num_envs(), num_envs);
        let mut restored = VecEnv::new(&config, num_envs, 12345).unwrap();
        assert_ne!(
            restored.gather_observations(),
            original.gather_observations()
        );
        restored.restore(state.clone()).unwrap();
        assert_eq!(
            restored.gather_observations(),
            original.gather_observations()
        );
        assert_eq!(restored.episodes(), original.episodes());
        // The policy's stream is the caller's: one copy drives both.
        let mut twin = policy.clone();
        let mut twin_actions = actions.clone();
        original.reseed(900);
        restored.reseed(900);
        let mut finished = 0;
        for step in 0..130 {
            act(&original, &mut policy, &mut actions);
            act(&restored, &mut twin, &mut twin_actions);
            assert_eq!(actions, twin_actions);
            let a = original.step(&actions).unwrap();
            let (ar, ad, af) = (a.rewards.to_vec(), a.dones.to_vec(), a.finished.to_vec());
            let b = restored.step(&twin_actions).unwrap();
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&ar), bits(b.rewards), "step {step}");
            assert_eq!(ad, b.dones);
            assert_eq!(af, b.finished);
            let ao = original.gather_observations().to_vec();
            assert_eq!(
                bits(&ao),
                bits(restored.gather_observations()),
                "step {step}"
            );
            finished += af.len();
        }
        assert_eq!(finished, 2 * num_envs, "two episode ends per env crossed");
        assert_eq!(restored.state(), original.state());

        // Another shard size, another scenario: refused, the shard as it was.
        let mut other = VecEnv::new(&config, 2, 1).unwrap();
        let before = other.state();
        assert_eq!(
            other.restore(state.clone()).unwrap_err(),
            VecRestoreError::NumEnvs {
                expected: 2,
                actual: 3
            }
        );
        assert_eq!(other.state(), before);
        let mut fewer_users = config.clone();
        fewer_users.num_users = 6;
        let mut other = VecEnv::new(&fewer_users, num_envs, 1).unwrap();
        let before = other.state();
        let message = other.restore(state).unwrap_err().to_string();
        assert!(
            message.contains("env 0") && message.contains("user_positions_m"),
            "{message}"
        );
        assert_eq!(other.state(), before);
    }
}
