//! The masked hybrid policy and the update: mask validity, log-prob agreement, action ranges,
//! entropy and KL, learning a known best action, weights round trip, baselines.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::action::validate;
use swarm_env::mask::{check_assignment, AssignmentMask};
use swarm_env::{Config, VecEnv};

use mahppo::config::{Algo, AssignmentHead, BranchInput, LogStd, MahppoConfig};
use mahppo::policy::{allowed_mask, evaluate, Sampled};
use mahppo::ppo::{collect, Agent};
use tch::{Kind, Tensor};

fn small(algo: Algo) -> MahppoConfig {
    MahppoConfig {
        algo,
        actor_trunk: vec![32, 32],
        branch_width: 16,
        critic_hidden: vec![32],
        buffer_size: 64,
        minibatch_size: 32,
        reuse: 4,
        seed: 3,
        ..MahppoConfig::default()
    }
}

fn obs_batch(config: &Config, n: usize, seed: u64) -> Vec<f64> {
    let mut envs = VecEnv::new(config, n, seed).unwrap();
    // A few random steps so UAVs are not all at q(0).
    let agent = Agent::new(config, small(Algo::Mahppo)).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    for _ in 0..5 {
        let s = agent.act(envs.gather_observations(), false, &mut rng);
        envs.step(&s.actions).unwrap();
    }
    envs.gather_observations().to_vec()
}

#[test]
fn ten_thousand_sampled_joint_actions_are_valid() {
    tch::set_num_threads(1);
    let config = Config::default();
    let agent = Agent::new(&config, MahppoConfig::default()).unwrap();
    let obs = obs_batch(&config, 100, 1);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
    let mut mask = AssignmentMask::new(config.num_users);
    let (mut idle, mut served) = (0usize, 0usize);
    for _ in 0..100 {
        let s = agent.act(&obs, false, &mut rng);
        assert_eq!(s.actions.len(), 100);
        for a in &s.actions {
            // eq. 17e–f (no GU twice), 17g (Σp ≤ p_max), angle ranges: the env's own checks.
            assert!(
                check_assignment(a.assignment(), config.num_users, config.num_subcarriers).is_ok()
            );
            validate(a, &config, &mut mask).unwrap();
            for u in &a.uavs {
                assert!((0.0..=config.v_max_mps).contains(&u.speed_mps));
                assert!(u.power_w.iter().sum::<f64>() <= config.p_max_w * (1.0 + 1e-12));
            }
            idle += a.assignment().filter(Option::is_none).count();
            served += a.assignment().filter(Option::is_some).count();
        }
    }
    assert_eq!(idle + served, 10_000 * 9);
    assert!(idle > 0 && served > 0, "both idle and serving are sampled");
}

#[test]
fn sampling_and_evaluation_log_probs_agree() {
    tch::set_num_threads(1);
    for algo in [Algo::Mahppo, Algo::Hppo] {
        let config = Config::default();
        let agent = Agent::new(
            &config,
            MahppoConfig {
                algo,
                ..MahppoConfig::default()
            },
        )
        .unwrap();
        let obs = obs_batch(&config, 64, 4);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let s = agent.act(&obs, false, &mut rng);
        let l = agent.nets().layout;
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        let t_obs = Tensor::from_slice(&obs32).view([64, l.observation_len]);
        let assign = Tensor::from_slice(
            &s.assignments
                .iter()
                .map(|&a| i64::from(a))
                .collect::<Vec<_>>(),
        )
        .view([64, l.num_uavs, l.num_subcarriers]);
        let raw = Tensor::from_slice(&s.continuous).view([64, l.num_uavs, l.continuous_len()]);
        let allowed = allowed_mask(&s.start_masks, &s.assignments, &l);
        let (logp, entropy, value) =
            tch::no_grad(|| evaluate(agent.nets(), &t_obs, &assign, &raw, &allowed));
        let logp: Vec<f32> = Vec::try_from(logp.view(-1)).unwrap();
        for (a, b) in s.log_probs.iter().zip(&logp) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "{algo:?}: sampled {a} vs evaluated {b}"
            );
        }
        assert_eq!(value.size(), vec![64]);
        // KL between identical policies is 0.
        let log_ratio = Tensor::from_slice(&logp) - Tensor::from_slice(&s.log_probs);
        let kl = ((log_ratio.exp() - 1.0) - &log_ratio)
            .mean(Kind::Float)
            .double_value(&[]);
        assert!(kl.abs() < 1e-9, "KL {kl}");
        let entropy: Vec<f32> = Vec::try_from(entropy.view(-1)).unwrap();
        assert!(entropy.iter().all(|&e| e.is_finite()));
    }
}

#[test]
fn masked_options_carry_no_probability_and_no_entropy() {
    tch::set_num_threads(1);
    let config = Config::default();
    let agent = Agent::new(&config, MahppoConfig::default()).unwrap();
    let l = agent.nets().layout;
    let obs = Tensor::zeros([1, l.observation_len], (Kind::Float, tch::Device::Cpu));
    // Every GU taken from the slot's start: only idle is allowed on every head.
    let all_taken = vec![(1u64 << 9) - 1];
    let idle = [9u16; 9];
    let allowed = allowed_mask(&all_taken, &idle, &l);
    let assign = Tensor::full([1, 3, 3], 9, (Kind::Int64, tch::Device::Cpu));
    let raw = Tensor::zeros([1, 3, l.continuous_len()], (Kind::Float, tch::Device::Cpu));
    let (with_mask, entropy_masked, _) =
        tch::no_grad(|| evaluate(agent.nets(), &obs, &assign, &raw, &allowed));
    let free = allowed_mask(&[0u64], &idle, &l);
    let (without, entropy_free, _) =
        tch::no_grad(|| evaluate(agent.nets(), &obs, &assign, &raw, &free));
    // Idle is certain under the full mask, so the discrete part adds 0 to the log-prob and the
    // entropy is the Gaussians' alone, strictly less than with every option open.
    let gaussian_only = (&with_mask - &without).double_value(&[0, 0]);
    assert!(
        gaussian_only > 0.0,
        "masking raises the probability of idle"
    );
    let c = l.continuous_len() as f64;
    let expected_entropy = c * (0.5 + 0.5 * (2.0 * std::f64::consts::PI).ln() - 0.5);
    let e = entropy_masked.double_value(&[0, 0]);
    assert!(
        (e - expected_entropy).abs() < 1e-4,
        "{e} vs {expected_entropy}"
    );
    assert!(entropy_free.double_value(&[0, 0]) > e);
}

#[test]
fn the_policy_learns_a_known_best_action() {
    tch::set_num_threads(1);
    // One UAV, one GU, one subcarrier, one-slot episodes: serving the GU earns a positive
    // reward, idling earns 0. The initial policy serves about half the time.
    let mut config = Config::with_counts(1, 1, 1);
    config.slots_per_episode = 1;
    config.fading = swarm_env::channel::FadingModel::None;
    config.obstruction.count = 0;
    for head in [AssignmentHead::Indexed, AssignmentHead::Pointer] {
        learn_to_serve(&config, head);
    }
}

fn learn_to_serve(config: &Config, head: AssignmentHead) {
    let config = config.clone();
    let agent_config = MahppoConfig {
        learning_rate: 3e-3,
        entropy_coef: 0.0,
        assignment_head: head,
        ..small(Algo::Mahppo)
    };
    let mut agent = Agent::new(&config, agent_config).unwrap();
    let mut envs = VecEnv::new(&config, 16, 0).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let serve_rate = |agent: &Agent, rng: &mut Xoshiro256PlusPlus| {
        let obs = obs_batch(&config, 200, 9);
        let s = agent.act(&obs, false, rng);
        s.assignments.iter().filter(|&&a| a == 0).count() as f64 / 200.0
    };
    let before = serve_rate(&agent, &mut rng);
    assert!(before < 0.8, "starts undecided: {before}");
    let mut after = before;
    for update in 0..300 {
        let rollout = collect(&agent, &mut envs, 4, &mut rng);
        let stats = agent.update(&rollout);
        assert!(stats.v_loss.is_finite() && stats.pg_loss.is_finite());
        if update % 50 == 49 {
            after = serve_rate(&agent, &mut rng);
            if after > 0.9 {
                break;
            }
        }
    }
    assert!(after > 0.9, "{head:?}: P(serve) {before} → {after}");
}

#[test]
fn weights_round_trip_and_a_mismatched_layout_is_rejected() {
    tch::set_num_threads(1);
    let config = Config::default();
    let a = Agent::new(
        &config,
        MahppoConfig {
            seed: 1,
            ..MahppoConfig::default()
        },
    )
    .unwrap();
    let mut b = Agent::new(
        &config,
        MahppoConfig {
            seed: 2,
            ..MahppoConfig::default()
        },
    )
    .unwrap();
    let wa = a.export_weights();
    assert_ne!(wa, b.export_weights(), "different seeds, different weights");
    // About 311k parameters for 3 actors + critic (the yardstick).
    assert!(
        (300_000..320_000).contains(&wa.len()),
        "{} parameters",
        wa.len()
    );
    b.import_weights(a.weights_layout().hash(), &wa).unwrap();
    assert_eq!(b.export_weights(), wa);
    // Same networks act the same.
    let obs = obs_batch(&config, 4, 3);
    let sa = a.act(&obs, true, &mut Xoshiro256PlusPlus::seed_from_u64(0));
    let sb = b.act(&obs, true, &mut Xoshiro256PlusPlus::seed_from_u64(0));
    assert_eq!(sa, sb);

    let hppo = Agent::new(
        &config,
        MahppoConfig {
            algo: Algo::Hppo,
            ..MahppoConfig::default()
        },
    )
    .unwrap();
    assert_ne!(hppo.weights_layout().hash(), a.weights_layout().hash());
    let err = b
        .import_weights(hppo.weights_layout().hash(), &hppo.export_weights())
        .unwrap_err();
    assert!(err.to_string().contains("another algorithm"), "{err}");
    let err = b
        .import_weights(a.weights_layout().hash(), &wa[1..])
        .unwrap_err();
    assert!(err.to_string().contains("values"), "{err}");
}

#[test]
fn same_seed_same_first_update_and_exploration_never_learns() {
    tch::set_num_threads(1);
    let config = Config::default();
    let run = |algo| {
        let mut agent = Agent::new(&config, small(algo)).unwrap();
        let mut envs = VecEnv::new(&config, 4, 7).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let rollout = collect(&agent, &mut envs, 16, &mut rng);
        let before = agent.export_weights();
        let stats = agent.update(&rollout);
        (before, agent.export_weights(), stats)
    };
    let (b1, a1, s1) = run(Algo::Mahppo);
    let (b2, a2, s2) = run(Algo::Mahppo);
    assert_eq!(b1, b2);
    assert_eq!(a1, a2, "reproducible first update");
    assert_eq!(s1, s2);
    assert_ne!(a1, b1, "the update changed the weights");
    assert_eq!(s1.steps, 4 * 64 / 32);
    let (b, a, s) = run(Algo::Exploration);
    assert_eq!(a, b, "exploration takes no gradient step");
    assert_eq!(s.steps, 0);
    let (b, a, s) = run(Algo::Hppo);
    assert_ne!(a, b);
    assert!(s.approx_kl.is_finite());
}

#[test]
fn both_log_std_parametrisations_start_at_the_initial_log_std() {
    tch::set_num_threads(1);
    let config = Config::default();
    let obs: Vec<f32> = obs_batch(&config, 64, 9)
        .iter()
        .map(|&x| x as f32)
        .collect();
    let obs = Tensor::from_slice(&obs).view([64, config.observation_len() as i64]);
    for log_std in [LogStd::StateIndependent, LogStd::StateDependent] {
        let mahppo = MahppoConfig {
            log_std,
            initial_log_std: -1.25,
            ..small(Algo::Mahppo)
        };
        let agent = Agent::new(&config, mahppo).unwrap();
        let (_, _, ls) = tch::no_grad(|| agent.nets().policy(&obs));
        let ls: Vec<f32> = Vec::try_from(ls.contiguous().view(-1)).unwrap();
        let worst = ls.iter().map(|&x| (x + 1.25).abs()).fold(0.0f32, f32::max);
        // State-dependent: bias at −1.25, weights 1/100 of ±1/√width, |trunk output| ≤ 1.
        assert!(worst < 0.05, "{log_std:?}: log-std {worst} away from −1.25");
    }
}

/// Every parametrisation option beyond the paper, one at a time.
fn option_configs() -> Vec<(&'static str, MahppoConfig)> {
    use mahppo::config::{Azimuth, Init, Squash};
    let base = MahppoConfig::default;
    vec![
        (
            "azimuth = toward_served",
            MahppoConfig {
                azimuth: Azimuth::TowardServed,
                ..base()
            },
        ),
        (
            "action_squash = clip",
            MahppoConfig {
                action_squash: Squash::Clip,
                ..base()
            },
        ),
        (
            "init = orthogonal",
            MahppoConfig {
                init: Init::Orthogonal,
                ..base()
            },
        ),
        (
            "assignment_head = pointer",
            MahppoConfig {
                assignment_head: AssignmentHead::Pointer,
                ..base()
            },
        ),
        (
            "assignment_head = pointer, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                assignment_head: AssignmentHead::Pointer,
                ..base()
            },
        ),
        (
            "branch_input = gu_attention",
            MahppoConfig {
                branch_input: BranchInput::GuAttention,
                ..base()
            },
        ),
        (
            "branch_input = gu_attention, assignment_head = pointer, orthogonal, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                branch_input: BranchInput::GuAttention,
                assignment_head: AssignmentHead::Pointer,
                init: Init::Orthogonal,
                ..base()
            },
        ),
        (
            "network = entity",
            MahppoConfig {
                network: mahppo::config::Network::Entity,
                assignment_head: AssignmentHead::Pointer,
                branch_input: BranchInput::GuAttention,
                ..base()
            },
        ),
        (
            "network = entity, orthogonal, toward_served, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                network: mahppo::config::Network::Entity,
                assignment_head: AssignmentHead::Pointer,
                branch_input: BranchInput::GuAttention,
                init: Init::Orthogonal,
                azimuth: Azimuth::TowardServed,
                ..base()
            },
        ),
        (
            "all, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                azimuth: Azimuth::TowardServed,
                action_squash: Squash::Clip,
                init: Init::Orthogonal,
                ..base()
            },
        ),
    ]
}

#[test]
fn every_option_samples_valid_actions_whose_log_probs_evaluate_exactly() {
    tch::set_num_threads(1);
    let config = Config::default();
    let obs = obs_batch(&config, 64, 4);
    let mut mask = AssignmentMask::new(config.num_users);
    for (name, mahppo) in option_configs() {
        // The softmax over N + 1 shares never spends more than the budget.
        let softmax = mahppo.action_squash == mahppo::config::Squash::Sigmoid;
        let agent = Agent::new(&config, mahppo).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let s = agent.act(&obs, false, &mut rng);
        for a in &s.actions {
            validate(a, &config, &mut mask).unwrap_or_else(|e| panic!("{name}: {e}"));
            if softmax {
                for u in &a.uavs {
                    let total: f64 = u.power_w.iter().sum();
                    assert!(total < config.p_max_w, "{name}: Σp = {total}");
                }
            }
        }
        let logp = evaluated_log_probs(&agent, &obs, &s);
        for (a, b) in s.log_probs.iter().zip(&logp) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "{name}: sampled {a} vs evaluated {b}"
            );
        }
    }
}

#[test]
fn squashing_options_by_hand() {
    use mahppo::config::{Azimuth, Squash};
    use mahppo::continuous::{heading_rad, ContinuousMap};
    use std::f64::consts::{FRAC_PI_2, PI};
    let env = Config::default();
    let map = |azimuth, action_squash| {
        ContinuousMap::new(
            &env,
            &MahppoConfig {
                azimuth,
                action_squash,
                ..MahppoConfig::default()
            },
        )
    };
    let mut uav = swarm_env::UavAction::idle(3);
    // Raw: shares (0, 0, 0, 0), speed, azimuth, polar.
    let raw = [0.0f32, 0.0, 0.0, 0.0, 0.0, -0.25, 0.0];
    map(Azimuth::Sigmoid, Squash::Sigmoid).squash(&raw, 0.0, &mut uav);
    assert!(
        uav.power_w.iter().all(|&p| (p - 0.25).abs() < 1e-15),
        "1/(N+1) each"
    );
    assert!((uav.speed_mps - 10.0).abs() < 1e-12);
    // θ = 2π σ(−0.25).
    let sigma = 1.0 / (1.0 + 0.25f64.exp());
    assert!((uav.azimuth_rad - 2.0 * PI * sigma).abs() < 1e-12);
    // Clip: u = clip((x + 1)/2, 0, 1); shares 0.5 each sum to 2 > 1, scaled to p_max.
    let raw = [0.0f32, 0.0, -3.0, 0.0, 3.0, 0.0, -1.0];
    map(Azimuth::Sigmoid, Squash::Clip).squash(&raw, 0.0, &mut uav);
    assert!((uav.power_w[0] - 1.0 / 3.0).abs() < 1e-12 && uav.power_w[2] == 0.0);
    assert_eq!(uav.speed_mps, 20.0, "x = 3 clips to v_max");
    assert!(
        (uav.azimuth_rad - PI).abs() < 1e-12,
        "x = 0 → half the circle"
    );
    assert!((uav.polar_rad - std::f64::consts::FRAC_PI_3).abs() < 1e-12);
    let raw = [-1.0f32, -0.8, -1.0, -1.0, -1.0, 0.5, 0.0];
    map(Azimuth::Sigmoid, Squash::Clip).squash(&raw, 0.0, &mut uav);
    // Shares (0, 0.1, 0, 0): under the budget, kept as they are.
    assert!((uav.power_w[1] - 0.1).abs() < 1e-7 && uav.power_w[0] == 0.0);
    assert_eq!(uav.speed_mps, 0.0);
    assert!((uav.polar_rad - FRAC_PI_2).abs() < 1e-12);
    // A turn from the reference β: θ = β + π (2σ(x) − 1). From 3π/4, x = 0 keeps β, σ(x) =
    // 3/4 turns left by π/2 (to 5π/4), and from 0 a right turn wraps round to 3π/2.
    let turn = map(Azimuth::TowardServed, Squash::Sigmoid);
    let raw = |x: f32| [0.0f32, 0.0, 0.0, 0.0, 0.0, x, 0.0];
    turn.squash(&raw(0.0), 0.75 * PI, &mut uav);
    assert!((uav.azimuth_rad - 0.75 * PI).abs() < 1e-12);
    turn.squash(&raw(3f32.ln()), 0.75 * PI, &mut uav);
    assert!((uav.azimuth_rad - 1.25 * PI).abs() < 1e-6);
    turn.squash(&raw(-(3f32.ln())), 0.0, &mut uav);
    assert!((uav.azimuth_rad - 1.5 * PI).abs() < 1e-6);
    assert!((heading_rad(-1.0, 1.0) - 0.75 * PI).abs() < 1e-12);
    assert!((heading_rad(0.0, -0.5) + FRAC_PI_2).abs() < 1e-12);
    assert_eq!(heading_rad(0.0, 0.0), 0.0);
}

/// The inverse imitation fits: the labels of a squashed action squash back to it.
#[test]
fn labels_are_the_inverse_of_the_squash() {
    use mahppo::config::{Azimuth, Squash};
    use mahppo::continuous::ContinuousMap;
    let env = Config::default();
    for azimuth in [Azimuth::Sigmoid, Azimuth::TowardServed] {
        let map = ContinuousMap::new(
            &env,
            &MahppoConfig {
                azimuth,
                action_squash: Squash::Sigmoid,
                ..MahppoConfig::default()
            },
        );
        let raw = [0.3f32, -0.7, 1.1, 0.2, -0.4, 0.9, -1.3];
        let reference_rad = 2.0;
        let mut uav = swarm_env::UavAction::idle(3);
        map.squash(&raw, reference_rad, &mut uav);
        let labels = map.labels(&uav, reference_rad, 1e-6);
        // The softmax of the raw shares, σ of the motion values; the azimuth turned by π·(2σ − 1)
        // (toward_served) or 2πσ (absolute) from the reference.
        let max = raw[..4].iter().fold(f32::MIN, |a, &b| a.max(b));
        let total: f32 = raw[..4].iter().map(|&x| (x - max).exp()).sum();
        for (label, &x) in labels.power_shares.iter().zip(&raw[..4]) {
            assert!(
                (label - (x - max).exp() / total).abs() < 1e-6,
                "{azimuth:?}"
            );
        }
        let sigma = |x: f32| 1.0 / (1.0 + (-x).exp());
        assert!((labels.speed - sigma(raw[4])).abs() < 1e-6);
        assert!((labels.polar - sigma(raw[6])).abs() < 1e-6);
        let offset = match azimuth {
            Azimuth::Sigmoid => std::f32::consts::TAU * sigma(raw[5]),
            Azimuth::TowardServed => std::f32::consts::PI * (2.0 * sigma(raw[5]) - 1.0),
        }
        .rem_euclid(std::f32::consts::TAU);
        assert!((labels.azimuth_rad - offset).abs() < 1e-5, "{azimuth:?}");
    }
}

/// The bearing `azimuth = "toward_served"` turns from, by hand: in metres (the area is not
/// square, so the normalised coordinates would give other angles), to the served GUs'
/// centroid, else to the nearest GU, 0 right above it.
#[test]
fn served_bearing_by_hand() {
    use mahppo::continuous::served_bearing_rad;
    use std::f64::consts::FRAC_PI_2;
    let layout = swarm_env::observation::ObservationLayout {
        num_users: 3,
        num_uavs: 2,
        extras: false,
    };
    let area_m = [1000.0, 500.0];
    let mut obs = vec![0.0f32; layout.len()];
    let mut place = |o: usize, x_m: f64, y_m: f64| {
        obs[o] = (x_m / area_m[0]) as f32;
        obs[o + 1] = (y_m / area_m[1]) as f32;
    };
    place(layout.uav_position(0), 100.0, 100.0);
    place(layout.uav_position(1), 400.0, 100.0);
    place(layout.user(0), 400.0, 100.0); // 300 m east of UAV 0
    place(layout.user(1), 100.0, 350.0); // 250 m north of UAV 0: its nearest
    place(layout.user(2), 900.0, 450.0);
    let bearing =
        |m, assignment: &[Option<usize>]| served_bearing_rad(&obs, &layout, area_m, m, assignment);
    let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-6, "{a} against {b}");
    // GUs 0 and 1 served: their centroid (250, 225) m is (150, 125) m away.
    close(bearing(0, &[Some(0), None, Some(1)]), 125f64.atan2(150.0));
    close(bearing(0, &[Some(2), None, None]), 350f64.atan2(800.0));
    // Serving none: towards the nearest GU, 1, due north.
    close(bearing(0, &[None, None, None]), FRAC_PI_2);
    // UAV 1 is right above GU 0.
    assert_eq!(bearing(1, &[Some(0), None, None]), 0.0);
    // From UAV 1, GU 2's bearing; GU 0 (under it) pulls the centroid to (650, 275).
    close(bearing(1, &[None, Some(2), None]), 350f64.atan2(500.0));
    close(bearing(1, &[Some(0), Some(2), None]), 175f64.atan2(250.0));
}

/// `azimuth = "toward_served"` in the sampler: every UAV's mode heading is the bearing to
/// the centroid of the GUs its own action assigns (recomputed here in f64 from the physical
/// positions), turned by π (2σ(mean) − 1).
#[test]
fn toward_served_azimuth_turns_from_the_bearing_to_the_served_gus() {
    use mahppo::config::Azimuth;
    use std::f64::consts::{PI, TAU};
    use swarm_env::observation::{uav_position_m, user_position_m};
    tch::set_num_threads(1);
    let mut config = Config::default();
    config.area_x_m = 1200.0; // not square: the bearing is in metres
    let obs = obs_batch(&config, 8, 7);
    let agent = Agent::new(
        &config,
        MahppoConfig {
            azimuth: Azimuth::TowardServed,
            ..small(Algo::Mahppo)
        },
    )
    .unwrap();
    let d = swarm_env::observation::ObservationLayout::new(&config).len();
    let s = agent.act(&obs, true, &mut Xoshiro256PlusPlus::seed_from_u64(0));
    let c = config.num_subcarriers + 4;
    let mut served = 0;
    for (row, action) in s.actions.iter().enumerate() {
        let o = &obs[row * d..(row + 1) * d];
        for (m, uav) in action.uavs.iter().enumerate() {
            let q = uav_position_m(&config, o, m);
            let gus: Vec<[f64; 2]> = uav
                .assignment
                .iter()
                .flatten()
                .map(|&k| user_position_m(&config, o, k))
                .collect();
            let target = if gus.is_empty() {
                (0..config.num_users)
                    .map(|k| user_position_m(&config, o, k))
                    .min_by(|a, b| {
                        let d = |g: &[f64; 2]| (g[0] - q.x).hypot(g[1] - q.y);
                        d(a).total_cmp(&d(b))
                    })
                    .unwrap()
            } else {
                served += 1;
                let n = gus.len() as f64;
                [
                    gus.iter().map(|g| g[0]).sum::<f64>() / n,
                    gus.iter().map(|g| g[1]).sum::<f64>() / n,
                ]
            };
            let bearing = (target[1] - q.y).atan2(target[0] - q.x);
            let x = f64::from(
                s.continuous[(row * config.num_uavs + m) * c + config.num_subcarriers + 2],
            );
            let expected = (bearing + PI * (2.0 / (1.0 + (-x).exp()) - 1.0)).rem_euclid(TAU);
            let gap = (uav.azimuth_rad - expected).abs();
            assert!(
                gap.min(TAU - gap) < 1e-4,
                "row {row}, UAV {m}: {} against {expected}",
                uav.azimuth_rad
            );
        }
    }
    assert!(served > 0, "the mode serves some GUs");
}

#[test]
fn orthogonal_initialisation_has_cleanrl_gains() {
    let config = Config::default();
    let agent = Agent::new(
        &config,
        MahppoConfig {
            init: mahppo::config::Init::Orthogonal,
            ..MahppoConfig::default()
        },
    )
    .unwrap();
    let layout = agent.weights_layout().clone();
    let weights = agent.export_weights();
    let mut offset = 0;
    let mut seen = 0;
    for (name, shape) in &layout.entries {
        let n = shape.iter().product::<i64>() as usize;
        let values = &weights[offset..offset + n];
        offset += n;
        if name.ends_with(".bias") && !name.contains("log_std") {
            assert!(values.iter().all(|&v| v == 0.0), "{name}");
            continue;
        }
        let gain = match name.as_str() {
            "actor.trunk.l0.weight" | "critic.hidden.l1.weight" => 2f64.sqrt(),
            "actor.speed.weight" => 0.01,
            "critic.out.weight" => 1.0,
            _ => continue,
        };
        seen += 1;
        // Group 0's [in, out] matrix W: the smaller Gram matrix (W Wᵀ or Wᵀ W) is gain² I.
        let (rows, cols) = (shape[1] as usize, shape[2] as usize);
        let w = |i: usize, j: usize| f64::from(values[i * cols + j]);
        let small = rows.min(cols);
        for a in 0..small {
            for b in 0..small {
                let dot: f64 = if rows <= cols {
                    (0..cols).map(|j| w(a, j) * w(b, j)).sum()
                } else {
                    (0..rows).map(|i| w(i, a) * w(i, b)).sum()
                };
                let expected = if a == b { gain * gain } else { 0.0 };
                assert!(
                    (dot - expected).abs() < 1e-4 * gain * gain,
                    "{name} ({a}, {b}): {dot}"
                );
            }
        }
    }
    assert_eq!(seen, 4);
}

#[test]
fn the_linear_schedule_reaches_adam() {
    let config = Config::default();
    let mut agent = Agent::new(
        &config,
        MahppoConfig {
            lr_schedule: mahppo::config::LrSchedule::Linear,
            episodes: 100,
            ..small(Algo::Mahppo)
        },
    )
    .unwrap();
    assert_eq!(agent.schedule_learning_rate(75), 0.25e-4);
    // At rate 0 an update changes no weight.
    assert_eq!(agent.schedule_learning_rate(100), 0.0);
    let before = agent.export_weights();
    let mut envs = VecEnv::new(&config, 2, 1).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let rollout = collect(&agent, &mut envs, 32, &mut rng);
    agent.update(&rollout);
    assert_eq!(agent.export_weights(), before);
}

/// The log-probabilities the update's `evaluate` gives the 64 sampled actions `s` of `obs`.
fn evaluated_log_probs(agent: &Agent, obs: &[f64], s: &Sampled) -> Vec<f32> {
    let l = agent.nets().layout;
    let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
    let t_obs = Tensor::from_slice(&obs32).view([64, l.observation_len]);
    let assign: Vec<i64> = s.assignments.iter().map(|&a| i64::from(a)).collect();
    let assign = Tensor::from_slice(&assign).view([64, l.num_uavs, l.num_subcarriers]);
    let raw = Tensor::from_slice(&s.continuous).view([64, l.num_uavs, l.continuous_len()]);
    let allowed = allowed_mask(&s.start_masks, &s.assignments, &l);
    let (logp, _, _) = tch::no_grad(|| evaluate(agent.nets(), &t_obs, &assign, &raw, &allowed));
    Vec::try_from(logp.view(-1)).unwrap()
}

#[test]
fn the_pointer_head_scores_every_gu_with_one_network() {
    tch::set_num_threads(1);
    for extras in [false, true] {
        let mut config = Config::default();
        config.observation_extras = extras;
        let layout = swarm_env::observation::ObservationLayout::new(&config);
        let mut obs = obs_batch(&config, 8, 6);
        // GU 5 where GU 2 is, in every row: same position, so the same offsets and distances,
        // and the same served share.
        let d = config.observation_len();
        for row in obs.chunks_mut(d) {
            for i in 0..2 {
                row[layout.user(5) + i] = row[layout.user(2) + i];
            }
            if extras {
                row[layout.served_share(5)] = row[layout.served_share(2)];
                for m in 0..config.num_uavs {
                    row[layout.distance(m, 5)] = row[layout.distance(m, 2)];
                }
            }
        }
        let obs_t = Tensor::from_slice(&obs.iter().map(|&x| x as f32).collect::<Vec<_>>())
            .view([8, d as i64]);
        for algo in [Algo::Mahppo, Algo::Hppo] {
            for (head, same) in [
                (AssignmentHead::Pointer, true),
                (AssignmentHead::Indexed, false),
            ] {
                let agent = Agent::new(
                    &config,
                    MahppoConfig {
                        algo,
                        assignment_head: head,
                        ..MahppoConfig::default()
                    },
                )
                .unwrap();
                let (logits, _, _) = tch::no_grad(|| agent.nets().policy(&obs_t));
                assert_eq!(logits.size(), [8, 3, 3, 10]);
                let gap = f64::try_from(
                    (logits.select(3, 2) - logits.select(3, 5))
                        .abs()
                        .max()
                        .to_kind(Kind::Double),
                )
                .unwrap();
                let scale = f64::try_from(logits.abs().max().to_kind(Kind::Double)).unwrap();
                let what = format!("{head:?} {algo:?} extras={extras}: gap {gap}, scale {scale}");
                if same {
                    assert!(gap <= 1e-6 * scale.max(1.0), "{what}");
                } else {
                    assert!(gap > 1e-3 * scale, "{what}");
                }
            }
        }
    }
}

#[test]
fn hold_back_masks_the_gus_served_most_and_log_probs_stay_exact() {
    tch::set_num_threads(1);
    let mut config = Config::default();
    config.observation_extras = true;
    let layout = swarm_env::observation::ObservationLayout::new(&config);
    let (k, d) = (config.num_users, config.observation_len());
    let obs = obs_batch(&config, 64, 9);
    // Held back, recomputed from the f32 observation the sampler reads.
    let held = |row: &[f64], margin: f64| -> Vec<bool> {
        let share: Vec<f64> = (0..k)
            .map(|g| f64::from(row[layout.served_share(g)] as f32))
            .collect();
        let mean = share.iter().sum::<f64>() / k as f64;
        share.iter().map(|&s| s > (1.0 + margin) * mean).collect()
    };
    let hold = |margin| MahppoConfig {
        hold_back_margin: Some(margin),
        ..small(Algo::Mahppo)
    };
    let mut rows_holding = 0;
    for (name, mahppo) in [
        ("margin 0.1", hold(0.1)),
        ("margin 0", hold(0.0)),
        (
            "margin 0.1, pointer, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                assignment_head: AssignmentHead::Pointer,
                ..hold(0.1)
            },
        ),
    ] {
        let margin = mahppo.hold_back_margin.unwrap();
        let agent = Agent::new(&config, mahppo).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let s = agent.act(&obs, false, &mut rng);
        let words = AssignmentMask::words_for(k);
        let heads = config.num_uavs * config.num_subcarriers;
        let mut mask = AssignmentMask::new(k);
        let l = agent.nets().layout;
        let allowed: Vec<bool> =
            Vec::try_from(allowed_mask(&s.start_masks, &s.assignments, &l).view(-1)).unwrap();
        for (r, a) in s.actions.iter().enumerate() {
            validate(a, &config, &mut mask).unwrap_or_else(|e| panic!("{name}: {e}"));
            let held = held(&obs[r * d..(r + 1) * d], margin);
            rows_holding += usize::from(held.iter().any(|&h| h));
            let served: Vec<usize> = a.assignment().flatten().collect();
            for (g, &h) in held.iter().enumerate() {
                assert!(
                    !(h && served.contains(&g)),
                    "{name}: row {r} serves held GU {g}"
                );
            }
            // The stored start mask is exactly the held-back set.
            let first = &s.start_masks[r * words..(r + 1) * words];
            for (g, &h) in held.iter().enumerate() {
                assert_eq!(first[g / 64] & (1 << (g % 64)) != 0, h, "{name}: row {r}");
            }
            // The update's mask before every head is the held-back set with the GUs chosen
            // before that head taken (eq. 33): replayed here through the environment's mask.
            let mut replay = AssignmentMask::new(k);
            for g in (0..k).filter(|&g| held[g]) {
                replay.choose(Some(g)).unwrap();
            }
            for head in 0..heads {
                let row = &allowed[((r * heads + head) * (k + 1))..][..k + 1];
                for (g, &open) in row[..k].iter().enumerate() {
                    assert_eq!(open, replay.is_available(g), "{name}: row {r} head {head}");
                }
                assert!(row[k], "idle is always allowed");
                let choice = usize::from(s.assignments[r * heads + head]);
                replay.choose((choice < k).then_some(choice)).unwrap();
            }
        }
        let logp = evaluated_log_probs(&agent, &obs, &s);
        for (a, b) in s.log_probs.iter().zip(&logp) {
            assert!(
                (a - b).abs() <= 1e-5 * b.abs().max(1.0),
                "{name}: sampled {a} vs evaluated {b}"
            );
        }
    }
    assert!(rows_holding > 64, "the observations must hold some GU back");

    // A margin no share can exceed (max share 1, mean ≥ 1/K) changes nothing.
    let never = Agent::new(&config, hold(9.0)).unwrap();
    let none = Agent::new(&config, small(Algo::Mahppo)).unwrap();
    let mut r1 = Xoshiro256PlusPlus::seed_from_u64(4);
    let mut r2 = Xoshiro256PlusPlus::seed_from_u64(4);
    let (a, b) = (
        never.act(&obs, false, &mut r1),
        none.act(&obs, false, &mut r2),
    );
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.start_masks, b.start_masks);

    // It reads the served shares, so it needs them; the margin is a number ≥ 0.
    let e = Agent::new(&Config::default(), hold(0.1)).unwrap_err();
    assert_eq!(e.field, "hold_back_margin");
    for bad in [-0.5, f64::NAN] {
        assert_eq!(hold(bad).validate().unwrap_err().field, "hold_back_margin");
    }
    let with_imitation = MahppoConfig {
        imitation: mahppo::config::Imitation::HeuristicLoiter,
        ..hold(0.1)
    };
    assert_eq!(
        with_imitation.validate().unwrap_err().field,
        "hold_back_margin"
    );
}
