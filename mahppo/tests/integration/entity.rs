//! The size-free networks (`network = "entity"`, issue 41): no weight shape depends on M or
//! K, weights trained at one swarm size load and act at another, eq. 33 holds there, the
//! outputs follow the GUs when they are renumbered, and an update runs.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::action::validate;
use swarm_env::mask::AssignmentMask;
use swarm_env::{Config, UavStart, VecEnv};
use tch::Tensor;

use mahppo::config::{AssignmentHead, BranchInput, LogStd, MahppoConfig, Network};
use mahppo::policy::{allowed_mask, evaluate};
use mahppo::ppo::{collect, Agent};

fn entity() -> MahppoConfig {
    MahppoConfig {
        network: Network::Entity,
        assignment_head: AssignmentHead::Pointer,
        branch_input: BranchInput::GuAttention,
        actor_trunk: vec![32, 32],
        branch_width: 16,
        critic_hidden: vec![32],
        buffer_size: 64,
        minibatch_size: 32,
        reuse: 2,
        seed: 5,
        ..MahppoConfig::default()
    }
}

/// M UAVs on the grid, 3M GUs, N = 3, the area of the scale family (1500 m · √(M/3)).
fn family(m: usize, extras: bool) -> Config {
    let side = 1500.0 * (m as f64 / 3.0).sqrt();
    let mut c = Config::default();
    (c.num_uavs, c.num_users, c.area_x_m, c.area_y_m) = (m, 3 * m, side, side);
    c.uav_start = UavStart::Grid;
    c.uav_initial_positions_m = Vec::new();
    c.observation_extras = extras;
    c
}

#[test]
fn the_parameters_are_the_same_at_every_swarm_size_and_load_anywhere() {
    tch::set_num_threads(1);
    for extras in [false, true] {
        let small = Agent::new(&family(3, extras), entity()).unwrap();
        let layout = small.weights_layout().clone();
        for env in [
            Config::default(),
            family(1, extras),
            family(10, extras),
            family(30, extras),
            Config::with_counts(10, 100, 3),
        ] {
            let mut env = env;
            env.observation_extras = extras;
            let mut big = Agent::new(&env, entity()).unwrap();
            assert_eq!(
                big.weights_layout(),
                &layout,
                "M{} K{}",
                env.num_users,
                env.num_uavs
            );
            big.import_weights(layout.hash(), &small.export_weights())
                .unwrap();
            assert_eq!(big.export_weights(), small.export_weights());
        }
    }
    // The learner's memory estimate counts these weights exactly.
    for env in [family(3, true), family(30, false)] {
        let agent = Agent::new(&env, entity()).unwrap();
        let dims = mahppo::Dims::of(&env);
        let shape = mahppo::config::memory::NetworkShape {
            observation_len: dims.observation_len,
            num_uavs: dims.num_uavs,
            num_subcarriers: dims.num_subcarriers,
            num_users: dims.num_users,
            transition_bytes: 0,
            rebuilt_values: 0,
        };
        let estimate = mahppo::config::memory::estimate(&entity(), &shape);
        assert_eq!(estimate.parameters, agent.weights_layout().len() as f64);
    }
    // N is fixed: another subcarrier count is another layout, refused.
    let mut n4 = Config::default();
    n4.num_subcarriers = 4;
    let other = Agent::new(&n4, entity()).unwrap();
    let small = Agent::new(&Config::default(), entity()).unwrap();
    assert_ne!(other.weights_layout().hash(), small.weights_layout().hash());
    // The per-UAV networks grow with the swarm.
    let per_uav = |env: &Config| {
        Agent::new(env, MahppoConfig::default())
            .unwrap()
            .weights_layout()
            .len()
    };
    assert!(per_uav(&family(10, false)) > 3 * per_uav(&family(3, false)));
}

#[test]
fn weights_from_three_uavs_fly_thirty_under_eq_33_with_exact_log_probs() {
    tch::set_num_threads(1);
    let trained = Agent::new(&family(3, true), entity()).unwrap();
    let env = family(30, true);
    let mut agent = Agent::new(&env, entity()).unwrap();
    agent
        .import_weights(trained.weights_layout().hash(), &trained.export_weights())
        .unwrap();
    let mut envs = VecEnv::new(&env, 8, 11).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    let mut mask = AssignmentMask::new(env.num_users);
    let mut served = 0;
    for _ in 0..5 {
        let obs = envs.gather_observations().to_vec();
        let s = agent.act(&obs, false, &mut rng);
        for a in &s.actions {
            // eq. 17e–g and 33: no GU twice, the power budget, the ranges.
            validate(a, &env, &mut mask).unwrap();
            served += a.assignment().filter(Option::is_some).count();
        }
        let l = agent.nets().layout;
        let b = s.actions.len() as i64;
        let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
        let t = Tensor::from_slice(&obs32).view([b, l.observation_len]);
        let assign: Vec<i64> = s.assignments.iter().map(|&a| i64::from(a)).collect();
        let assign = Tensor::from_slice(&assign).view([b, l.num_uavs, l.num_subcarriers]);
        let raw = Tensor::from_slice(&s.continuous).view([b, l.num_uavs, l.continuous_len()]);
        let (logp, _, value) = tch::no_grad(|| {
            evaluate(
                agent.nets(),
                &t,
                &assign,
                &raw,
                &allowed_mask(&s.start_masks, &s.assignments, &l),
            )
        });
        let logp: Vec<f32> = Vec::try_from(logp.view(-1)).unwrap();
        for (x, y) in s.log_probs.iter().zip(&logp) {
            assert!((x - y).abs() <= 1e-5 * y.abs().max(1.0), "{x} vs {y}");
        }
        assert_eq!(value.size(), [b]);
        envs.step(&s.actions).unwrap();
    }
    assert!(served > 0);
}

/// Renumbering the GUs (positions, shares and distances together) renumbers the assignment
/// logits the same way and leaves the continuous means and V(s) as they were.
#[test]
fn renumbered_gus_renumber_the_logits_and_change_nothing_else() {
    tch::set_num_threads(1);
    let env = family(3, true);
    let agent = Agent::new(&env, entity()).unwrap();
    let mut envs = VecEnv::new(&env, 1, 3).unwrap();
    let obs: Vec<f32> = envs
        .gather_observations()
        .iter()
        .map(|&x| x as f32)
        .collect();
    let layout = swarm_env::observation::ObservationLayout::new(&env);
    let k = env.num_users;
    let sigma: Vec<usize> = (0..k).map(|i| (i * 4 + 1) % k).collect();
    let mut renumbered = obs.clone();
    for (to, &from) in sigma.iter().enumerate() {
        for d in 0..2 {
            renumbered[layout.user(to) + d] = obs[layout.user(from) + d];
        }
        renumbered[layout.served_share(to)] = obs[layout.served_share(from)];
        for m in 0..env.num_uavs {
            renumbered[layout.distance(m, to)] = obs[layout.distance(m, from)];
        }
    }
    let run = |o: &[f32]| {
        let t = Tensor::from_slice(o).view([1, -1]);
        tch::no_grad(|| {
            let (logits, mean, _) = agent.nets().policy(&t);
            let v = agent.nets().value(&t);
            let f = |x: Tensor| Vec::<f32>::try_from(x.contiguous().view(-1)).unwrap();
            (f(logits), f(mean), f(v))
        })
    };
    let (l0, m0, v0) = run(&obs);
    let (l1, m1, v1) = run(&renumbered);
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * a.abs().max(1.0);
    let (m, n) = (env.num_uavs, env.num_subcarriers);
    for u in 0..m {
        for s in 0..n {
            let at = |option: usize| (u * n + s) * (k + 1) + option;
            for (to, &from) in sigma.iter().enumerate() {
                assert!(
                    close(l1[at(to)], l0[at(from)]),
                    "UAV {u} subcarrier {s} GU {to}"
                );
            }
            assert!(close(l1[at(k)], l0[at(k)]), "idle");
        }
    }
    assert!(m0.iter().zip(&m1).all(|(a, b)| close(*a, *b)));
    assert!(close(v0[0], v1[0]));
    // Moving one GU changes them.
    let mut moved = obs.clone();
    moved[layout.user(2)] += 0.2;
    assert_ne!(run(&moved).0, l0);
}

#[test]
fn an_update_runs_at_thirty_uavs_and_bad_combinations_name_the_field() {
    tch::set_num_threads(1);
    let env = family(30, false);
    let mut agent = Agent::new(&env, entity()).unwrap();
    let mut envs = VecEnv::new(&env, 2, 7).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(8);
    let before = agent.export_weights();
    let rollout = collect(&agent, &mut envs, 32, &mut rng);
    let stats = agent.update(&rollout);
    assert_eq!(stats.steps, 4);
    assert!(stats.pg_loss.is_finite() && stats.v_loss.is_finite());
    assert_ne!(agent.export_weights(), before);

    for (field, config) in [
        (
            "assignment_head",
            MahppoConfig {
                assignment_head: AssignmentHead::Indexed,
                ..entity()
            },
        ),
        (
            "branch_input",
            MahppoConfig {
                branch_input: BranchInput::Trunk,
                ..entity()
            },
        ),
        (
            "log_std",
            MahppoConfig {
                log_std: LogStd::StateDependent,
                ..entity()
            },
        ),
    ] {
        let e = config.validate().unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains("entity"), "{e}");
    }
    // Not written at the default: every configuration without it keeps its hash.
    let text = toml::to_string(&MahppoConfig::default()).unwrap();
    assert!(!text.contains("network"));
    assert!(toml::to_string(&entity())
        .unwrap()
        .contains("network = \"entity\""));
}

/// The paper's baselines (SPEC §7) with the size-free networks: the algorithm changes no
/// weight's shape; on the same rollout from the same weights HPPO's one joint ratio trains
/// other weights than MAHPPO-AM's per-UAV ratios, Exploration takes no gradient step; and the
/// HPPO weights trained at M3 fly M10 under eq. 33.
#[test]
fn hppo_and_exploration_train_the_entity_network_and_it_flies_another_size() {
    use mahppo::config::Algo;
    tch::set_num_threads(1);
    let small = family(3, true);
    let with = |algo, env: &Config| Agent::new(env, MahppoConfig { algo, ..entity() }).unwrap();
    let mut mahppo = with(Algo::Mahppo, &small);
    let start = mahppo.export_weights();
    let hash = mahppo.weights_layout().hash();
    let mut envs = VecEnv::new(&small, 2, 21).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(22);
    let rollout = collect(&mahppo, &mut envs, 32, &mut rng);
    let mut trained = Vec::new();
    for algo in [Algo::Hppo, Algo::Exploration] {
        let mut agent = with(algo, &small);
        assert_eq!(agent.weights_layout(), mahppo.weights_layout(), "{algo:?}");
        agent.import_weights(hash, &start).unwrap();
        agent.update(&rollout);
        trained.push(agent.export_weights());
    }
    mahppo.update(&rollout);
    let (hppo, exploration) = (&trained[0], &trained[1]);
    assert_eq!(exploration, &start, "Exploration takes no gradient step");
    assert_ne!(hppo, &start);
    assert_ne!(
        hppo,
        &mahppo.export_weights(),
        "the joint ratio is not the per-UAV ones"
    );

    let env = family(10, true);
    let mut big = with(Algo::Hppo, &env);
    big.import_weights(hash, hppo).unwrap();
    let mut envs = VecEnv::new(&env, 4, 23).unwrap();
    let mut mask = AssignmentMask::new(env.num_users);
    for _ in 0..3 {
        let obs = envs.gather_observations().to_vec();
        let s = big.act(&obs, false, &mut rng);
        for a in &s.actions {
            validate(a, &env, &mut mask).unwrap();
        }
        envs.step(&s.actions).unwrap();
    }
}

/// Micro-batches (`micro_batch_pairs`, issue 41): each slice of a minibatch adds its share of
/// the minibatch's losses to the gradient, so the update is the one-pass update up to the
/// order of float sums, for either ratio (MAHPPO-AM's per UAV, HPPO's joint) and either
/// network, with an uneven last slice; a micro-batch that holds the whole minibatch is the one
/// pass bit for bit. Adam's ε is made large so that its step is proportional to the gradient
/// (at the default ε its first step is ±lr whatever the gradient's size, which would hide a
/// wrong share).
#[test]
fn micro_batches_give_the_one_pass_update_up_to_the_order_of_sums() {
    use mahppo::config::Algo;
    tch::set_num_threads(1);
    let env = family(3, true);
    let pairs = env.num_uavs * env.num_users;
    let per_uav = MahppoConfig {
        actor_trunk: vec![32],
        branch_width: 8,
        critic_hidden: vec![32],
        ..MahppoConfig::default()
    };
    for (name, base) in [
        ("entity, MAHPPO-AM", entity()),
        (
            "entity, HPPO",
            MahppoConfig {
                algo: Algo::Hppo,
                ..entity()
            },
        ),
        ("per-UAV, MAHPPO-AM", per_uav),
    ] {
        let base = MahppoConfig {
            buffer_size: 64,
            minibatch_size: 32,
            reuse: 1,
            learning_rate: 1e-2,
            adam_eps: 1.0,
            ..base
        };
        let rollout = {
            let agent = Agent::new(&env, base.clone()).unwrap();
            let mut envs = VecEnv::new(&env, 2, 7).unwrap();
            collect(
                &agent,
                &mut envs,
                32,
                &mut Xoshiro256PlusPlus::seed_from_u64(8),
            )
        };
        let update = |micro_batch_pairs| {
            let config = MahppoConfig {
                micro_batch_pairs,
                ..base.clone()
            };
            let mut agent = Agent::new(&env, config).unwrap();
            let start = agent.export_weights();
            let stats = agent.update(&rollout);
            let moved: Vec<f32> = agent
                .export_weights()
                .iter()
                .zip(&start)
                .map(|(after, before)| after - before)
                .collect();
            (moved, stats)
        };
        let (whole, whole_stats) = update(0);
        // Slices of 32 samples hold the minibatch: the same pass.
        let (held, held_stats) = update(32 * pairs);
        assert_eq!(held, whole, "{name}");
        assert_eq!(held_stats, whole_stats, "{name}");
        // Slices of 5 samples: 32 = 6 × 5 + 2.
        let (micro, micro_stats) = update(5 * pairs + 3);
        let largest = whole.iter().fold(0f32, |a, d| a.max(d.abs()));
        assert!(
            largest > 1e-4,
            "{name}: the update moves the weights ({largest})"
        );
        let off = micro
            .iter()
            .zip(&whole)
            .fold(0f32, |a, (m, w)| a.max((m - w).abs()));
        assert!(off <= 1e-4 * largest, "{name}: {off} of {largest}");
        let sliced = MahppoConfig {
            micro_batch_pairs: 5 * pairs + 3,
            ..base.clone()
        };
        assert_eq!(sliced.micro_batch_rows(32, pairs), Some(5));
        for (what, a, b) in [
            ("pg_loss", micro_stats.pg_loss, whole_stats.pg_loss),
            ("v_loss", micro_stats.v_loss, whole_stats.v_loss),
            ("entropy", micro_stats.entropy, whole_stats.entropy),
            ("approx_kl", micro_stats.approx_kl, whole_stats.approx_kl),
            (
                "clip_fraction",
                micro_stats.clip_fraction,
                whole_stats.clip_fraction,
            ),
            (
                "explained_variance",
                micro_stats.explained_variance,
                whole_stats.explained_variance,
            ),
        ] {
            // pg_loss is a mean of terms of order 1 that nearly cancel: an absolute floor.
            assert!(
                (a - b).abs() <= 1e-5 * b.abs() + 1e-6,
                "{name}: {what} {a} against {b}"
            );
        }
    }
}
