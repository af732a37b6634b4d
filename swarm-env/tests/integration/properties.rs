//! Property tests over random seeds and actions (SPEC §2–6 invariants).

use std::f64::consts::{FRAC_PI_3, TAU};

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::mask::{check_assignment, AssignmentMask};
use swarm_env::{Config, JointAction, SwarmEnv};

/// A random valid action, with speeds drawn from [−v_max, 2 v_max] so that the speed, the
/// acceleration, the box and the separation limits all get exercised.
fn random_action(
    config: &Config,
    rng: &mut Xoshiro256PlusPlus,
    idle_bias: f64,
    action: &mut JointAction,
) {
    let mut mask = AssignmentMask::new(config.num_users);
    for uav in &mut action.uavs {
        for (n, slot) in uav.assignment.iter_mut().enumerate() {
            let available: Vec<usize> = mask.available().collect();
            let choice = if available.is_empty() || rng.random::<f64>() < idle_bias {
                None
            } else {
                Some(available[rng.random_range(0..available.len())])
            };
            mask.choose(choice).unwrap();
            *slot = choice;
            uav.power_w[n] = rng.random::<f64>();
        }
        let total: f64 = uav.power_w.iter().sum::<f64>() + rng.random::<f64>();
        for p in &mut uav.power_w {
            *p *= config.p_max_w / total;
        }
        uav.speed_mps = rng.random_range(-config.v_max_mps..=2.0 * config.v_max_mps);
        uav.azimuth_rad = rng.random_range(0.0..TAU);
        uav.polar_rad = rng.random_range(FRAC_PI_3..=2.0 * FRAC_PI_3);
    }
}

fn scenario(choice: u8) -> Config {
    match choice % 3 {
        0 => Config::default(),
        1 => {
            // A crowded sky: 6 UAVs in a small area, so separation and box limits bite.
            let mut c = Config::with_counts(6, 12, 2);
            c.area_x_m = 200.0;
            c.area_y_m = 200.0;
            c.obstruction.side_m = 50.0;
            c.uav_initial_positions_m = (0..6)
                .map(|m| [30.0 + 30.0 * m as f64, 100.0, 50.0 + 5.0 * m as f64])
                .collect();
            c
        }
        _ => {
            let mut c = Config::with_counts(4, 5, 3);
            c.fading = swarm_env::channel::FadingModel::Rician;
            c
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, .. ProptestConfig::default() })]

    /// The bounds the Python env's observation space declares (issue 42): every entry of every
    /// observation inside them, with and without the extras, the box and separation limits
    /// biting in the crowded scenario.
    #[test]
    fn every_observation_lies_inside_the_declared_bounds(
        env_seed in any::<u64>(),
        action_seed in any::<u64>(),
        which in any::<u8>(),
        extras in any::<bool>(),
    ) {
        let mut config = scenario(which);
        config.observation_extras = extras;
        let (low, high) = swarm_env::observation::observation_bounds(&config);
        let mut env = SwarmEnv::new(config.clone()).unwrap();
        prop_assert_eq!(low.len(), env.observation().len());
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(action_seed);
        let mut action = JointAction::idle(&config);
        let inside = |obs: &[f64]| {
            obs.iter().enumerate().find(|&(i, x)| !(low[i]..=high[i]).contains(x))
                .map(|(i, x)| format!("entry {i} = {x} outside [{}, {}]", low[i], high[i]))
        };
        let first = env.reset(env_seed).to_vec();
        prop_assert_eq!(inside(&first), None);
        for _ in 0..config.slots_per_episode {
            random_action(&config, &mut rng, 0.2, &mut action);
            let tr = env.step(&action).unwrap();
            prop_assert_eq!(inside(tr.observation), None);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn physical_invariants_hold_in_every_slot(
        env_seed in any::<u64>(),
        action_seed in any::<u64>(),
        which in any::<u8>(),
        idle_bias in 0.0f64..0.6,
    ) {
        let config = scenario(which);
        let mut env = SwarmEnv::new(config.clone()).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(action_seed);
        let mut action = JointAction::idle(&config);
        env.reset(env_seed);
        let dv_max = config.a_max_mps2 * config.slot_s;
        let mut prev_speeds = vec![0.0; config.num_uavs];
        let mut total_energy = 0.0;
        for t in 1..=config.slots_per_episode {
            random_action(&config, &mut rng, idle_bias, &mut action);
            prop_assert!(check_assignment(action.assignment(), config.num_users, config.num_subcarriers).is_ok());
            let tr = env.step(&action).unwrap();
            prop_assert_eq!(tr.done, t == config.slots_per_episode);
            prop_assert!(tr.reward.is_finite(), "reward {} at slot {}", tr.reward, t);
            prop_assert!((0.0..=1.0).contains(&tr.info.fairness));
            for &e in &tr.info.uav_energy_j {
                prop_assert!(e > 0.0 && e.is_finite(), "energy {}", e);
                total_energy += e;
            }
            prop_assert!(tr.observation.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)));
            let positions = env.uav_positions_m();
            for (m, q) in positions.iter().enumerate() {
                prop_assert!((0.0..=config.area_x_m).contains(&q.x));
                prop_assert!((0.0..=config.area_y_m).contains(&q.y));
                prop_assert!((config.h_min_m..=config.h_max_m).contains(&q.z));
                for other in &positions[..m] {
                    let d = (q - other).norm();
                    prop_assert!(d >= config.d_min_m * (1.0 - 1e-12), "separation {} m at slot {}", d, t);
                }
                let speed = env.uav_velocities_mps()[m].norm();
                prop_assert!(speed <= config.v_max_mps * (1.0 + 1e-12), "speed {}", speed);
                let i = &env.info().interventions[m];
                if !i.position_overruled() {
                    prop_assert!((speed - prev_speeds[m]).abs() <= dv_max * (1.0 + 1e-9) + 1e-12,
                        "UAV {} speed {} -> {} at slot {}", m, prev_speeds[m], speed, t);
                }
                prev_speeds[m] = speed;
            }
            for p in env.user_positions_m() {
                prop_assert!((0.0..=config.area_x_m).contains(&p[0]) && (0.0..=config.area_y_m).contains(&p[1]));
            }
        }
        let metrics = env.episode_metrics();
        prop_assert!((metrics.energy_kj - total_energy / 1000.0).abs() < 1e-9 * total_energy);
        prop_assert!(metrics.energy_efficiency.is_finite() && metrics.energy_efficiency >= 0.0);
    }

    #[test]
    fn every_assignment_built_with_the_mask_satisfies_eq_17e_f(
        seed in any::<u64>(),
        num_users in 1usize..150,
        num_uavs in 1usize..8,
        num_subcarriers in 1usize..12,
    ) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut mask = AssignmentMask::new(num_users);
        let mut allowed = vec![false; num_users + 1];
        let mut assignment = Vec::new();
        for _ in 0..num_uavs * num_subcarriers {
            mask.write_allowed(&mut allowed);
            prop_assert!(allowed[num_users], "idle is always allowed");
            let options: Vec<Option<usize>> = (0..=num_users)
                .filter(|&i| allowed[i])
                .map(|i| (i < num_users).then_some(i))
                .collect();
            prop_assert_eq!(options.len(), mask.available_count() + 1);
            let choice = options[rng.random_range(0..options.len())];
            mask.choose(choice).unwrap();
            assignment.push(choice);
        }
        // No GU twice in the slot, and the independent checker agrees.
        let mut seen = vec![false; num_users];
        for &k in assignment.iter().flatten() {
            prop_assert!(!seen[k], "GU {} twice", k);
            seen[k] = true;
        }
        prop_assert!(check_assignment(assignment.iter().copied(), num_users, num_subcarriers).is_ok());
        // Taking a GU already taken is refused.
        if let Some(&Some(k)) = assignment.iter().find(|a| a.is_some()) {
            prop_assert!(mask.choose(Some(k)).is_err());
            prop_assert!(!mask.is_available(k));
        }
    }
}

/// The declared bounds by hand at the paper's scenario (1500 m square, ceiling 100 m,
/// h ∈ [40, 100] m): tight, not merely containing.
#[test]
fn the_declared_bounds_at_the_papers_scenario_by_hand() {
    let mut config = Config::default();
    config.observation_extras = true;
    let (low, high) = swarm_env::observation::observation_bounds(&config);
    let layout = swarm_env::observation::ObservationLayout::new(&config);
    let margin = swarm_env::observation::BOUNDS_ROUNDING_MARGIN;
    let close = |a: f64, b: f64| (a - b).abs() <= 4.0 * margin * b.abs().max(1.0);
    assert_eq!((low[layout.user(8)], high[layout.user(8) + 1]), (0.0, 1.0));
    let o = layout.uav_position(2);
    assert_eq!(
        (low[o], high[o], low[o + 1], high[o + 1]),
        (0.0, 1.0, 0.0, 1.0)
    );
    assert_eq!((low[o + 2], high[o + 2]), (0.4, 1.0));
    let o = layout.uav_velocity(1);
    assert!(close(low[o], -1.0) && close(high[o + 1], 1.0) && high[o] >= 1.0);
    assert!(close(low[o + 2], -0.5) && close(high[o + 2], 0.5) && high[o + 2] >= 0.5);
    assert_eq!((low[layout.time()], high[layout.time()]), (0.0, 1.0));
    assert_eq!(
        (low[layout.served_share(3)], high[layout.served_share(3)]),
        (0.0, 1.0)
    );
    let diagonal = 1500.0 * 2f64.sqrt();
    let d = layout.distance(2, 8);
    assert!(close(low[d], 40.0 / diagonal), "{}", low[d]);
    assert!(close(
        high[d],
        (2.0 * 1500.0f64.powi(2) + 100.0f64.powi(2)).sqrt() / diagonal
    ));
    assert_eq!(low.len(), layout.len());
}
