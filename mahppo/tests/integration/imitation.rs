//! Behaviour cloning (`mahppo.imitation`): the recorded demonstrations are the reference
//! policy's own slots, and fitting them makes the deterministic policy act like it.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::mask::AssignmentMask;
use swarm_env::policy::{HeuristicPolicy, Policy};
use swarm_env::{Config, JointAction, SwarmEnv};

use mahppo::config::{Algo, AssignmentHead, BranchInput, Imitation, MahppoConfig};
use mahppo::imitation::{clone_reference, episode_seed, imitate, record, Driver};
use mahppo::ppo::Agent;

fn small() -> MahppoConfig {
    MahppoConfig {
        actor_trunk: vec![64, 64],
        branch_width: 32,
        critic_hidden: vec![64],
        buffer_size: 64,
        minibatch_size: 32,
        seed: 5,
        imitation: Imitation::HeuristicLoiter,
        ..MahppoConfig::default()
    }
}

#[test]
fn demonstrations_are_the_reference_policys_slots() {
    let env = Config::default();
    let cfg = small();
    let mut reference = HeuristicPolicy::loiter(&env);
    let demos = record(&env, &cfg, &mut reference, 0, 2, Driver::Reference).unwrap();
    let (t, m, n, k) = (
        env.slots_per_episode,
        env.num_uavs,
        env.num_subcarriers,
        env.num_users,
    );
    assert_eq!(demos.len(), 2 * t);
    let d = demos.observations.len() / demos.len();

    // Replay both episodes independently and compare slot by slot.
    let mut sim = SwarmEnv::new(env.clone()).unwrap();
    let mut loiter = HeuristicPolicy::loiter(&env);
    let mut action = JointAction::idle(&env);
    let mut mask = AssignmentMask::new(k);
    let words = AssignmentMask::words_for(k);
    let layout = mahppo::network::ActionLayout::of(&trajectory::Dims::of(&env));
    let allowed: Vec<bool> = Vec::try_from(
        mahppo::policy::allowed_mask(&demos.start_masks, &demos.assignments, &layout).view(-1),
    )
    .unwrap();
    let mut episode_returns = 0.0;
    for episode in 0..2 {
        let seed = episode_seed(cfg.seed, episode as u64);
        loiter.reset(seed);
        sim.reset(seed);
        let mut rewards = Vec::new();
        for slot in 0..t {
            let row = episode * t + slot;
            let obs = sim.observation().to_vec();
            let recorded = &demos.observations[row * d..(row + 1) * d];
            assert!(obs.iter().zip(recorded).all(|(&a, &b)| a as f32 == b));
            loiter.act(&obs, &mut action);
            mask.clear();
            // Nothing is held back at the slot's start.
            assert_eq!(
                &demos.start_masks[row * words..(row + 1) * words],
                mask.taken_bits()
            );
            for (u, uav) in action.uavs.iter().enumerate() {
                for (s, &option) in uav.assignment.iter().enumerate() {
                    let head = (row * m + u) * n + s;
                    assert_eq!(demos.assignments[head], option.unwrap_or(k) as i64);
                    // The mask the update replays before each choice is the GUs chosen
                    // before it (eq. 33).
                    let options = &allowed[head * (k + 1)..(head + 1) * (k + 1)];
                    assert!((0..k).all(|g| options[g] == mask.is_available(g)) && options[k]);
                    mask.choose(option).unwrap();
                }
                // Equal power p_max / N on each subcarrier; the unused share gets the floor.
                let shares = &demos.power_shares[(row * m + u) * (n + 1)..][..n + 1];
                let sum: f32 = shares.iter().sum();
                assert!((sum - 1.0).abs() < 1e-6);
                assert!(shares[..n]
                    .iter()
                    .all(|&s| (s - 1.0 / n as f32).abs() < 1e-3));
                assert!(shares[n] < 1e-3);
                // heuristic-loiter always flies at 10 m/s, v_max = 20 m/s.
                assert_eq!(demos.speed[row * m + u], 0.5);
                let az = demos.azimuth_rad[row * m + u];
                assert!((f64::from(az) - uav.azimuth_rad).abs() < 1e-5);
                let polar = f64::from(demos.polar[row * m + u]);
                assert!(
                    (polar * std::f64::consts::FRAC_PI_3 + std::f64::consts::FRAC_PI_3
                        - uav.polar_rad)
                        .abs()
                        < 1e-5
                );
            }
            rewards.push(sim.step(&action).unwrap().reward);
        }
        episode_returns += rewards.iter().sum::<f64>();
        // R_t = r_t + γ R_{t+1}, R_T = r_T.
        let mut ret = 0.0;
        for slot in (0..t).rev() {
            ret = rewards[slot] + cfg.gamma * ret;
            let got = f64::from(demos.returns[episode * t + slot]);
            assert!(
                (got - ret).abs() < 1e-4 * ret.abs().max(1.0),
                "slot {slot}: {got} vs {ret}"
            );
        }
    }
    assert!((demos.mean_episode_return - episode_returns / 2.0).abs() < 1e-9);
}

/// Under `azimuth = "toward_served"` the azimuth label is the reference's heading less the
/// bearing from the UAV to the centroid of the GUs the reference assigns it (its nearest GU
/// when none), recomputed here from the physical positions.
#[test]
fn toward_served_labels_are_the_turn_from_the_served_gus_bearing() {
    use std::f64::consts::TAU;
    let env = Config::default();
    let cfg = MahppoConfig {
        azimuth: mahppo::config::Azimuth::TowardServed,
        ..small()
    };
    let mut reference = HeuristicPolicy::loiter(&env);
    let demos = record(&env, &cfg, &mut reference, 0, 1, Driver::Reference).unwrap();
    let mut sim = SwarmEnv::new(env.clone()).unwrap();
    let mut loiter = HeuristicPolicy::loiter(&env);
    let mut action = JointAction::idle(&env);
    loiter.reset(episode_seed(cfg.seed, 0));
    sim.reset(episode_seed(cfg.seed, 0));
    let m = env.num_uavs;
    let mut turned = 0;
    for slot in 0..env.slots_per_episode {
        let obs = sim.observation().to_vec();
        loiter.act(&obs, &mut action);
        let gus = sim.user_positions_m().to_vec();
        for (u, uav) in action.uavs.iter().enumerate() {
            let q = sim.uav_positions_m()[u];
            let served: Vec<[f64; 2]> = uav.assignment.iter().flatten().map(|&k| gus[k]).collect();
            let target = if served.is_empty() {
                let d = |g: &&[f64; 2]| (g[0] - q.x).hypot(g[1] - q.y);
                *gus.iter().min_by(|a, b| d(a).total_cmp(&d(b))).unwrap()
            } else {
                let n = served.len() as f64;
                [
                    served.iter().map(|g| g[0]).sum::<f64>() / n,
                    served.iter().map(|g| g[1]).sum::<f64>() / n,
                ]
            };
            let bearing = (target[1] - q.y).atan2(target[0] - q.x);
            let expected = (uav.azimuth_rad - bearing).rem_euclid(TAU);
            let label = f64::from(demos.azimuth_rad[slot * m + u]);
            let gap = (label - expected).abs();
            assert!(
                gap.min(TAU - gap) < 1e-4,
                "slot {slot}, UAV {u}: {label} vs {expected}"
            );
            turned += usize::from((label - uav.azimuth_rad).abs() > 1e-3);
        }
        sim.step(&action).unwrap();
    }
    assert!(
        turned > 0,
        "the labels are turns from the bearing, not the headings"
    );
}

#[test]
fn imitation_makes_the_mode_act_like_the_reference_and_leaves_ppo_untouched() {
    tch::set_num_threads(1);
    let env = Config::default();
    for (algo, head, branch) in [
        (Algo::Mahppo, AssignmentHead::Indexed, BranchInput::Trunk),
        (
            Algo::Mahppo,
            AssignmentHead::Pointer,
            BranchInput::GuAttention,
        ),
        (Algo::Hppo, AssignmentHead::Indexed, BranchInput::Trunk),
    ] {
        let cfg = MahppoConfig {
            algo,
            assignment_head: head,
            branch_input: branch,
            imitation_epochs: 30,
            ..small()
        };
        let mut reference = HeuristicPolicy::loiter(&env);
        let demos = record(&env, &cfg, &mut reference, 0, 4, Driver::Reference).unwrap();
        let mut agent = Agent::new(&env, cfg.clone()).unwrap();
        let obs: Vec<f64> = demos.observations.iter().map(|&x| f64::from(x)).collect();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let agreement = |agent: &Agent, rng: &mut Xoshiro256PlusPlus| {
            let s = agent.act(&obs, true, rng);
            let same = s
                .assignments
                .iter()
                .zip(&demos.assignments)
                .filter(|(&a, &b)| i64::from(a) == b)
                .count();
            let speed_error: f64 = s
                .actions
                .iter()
                .flat_map(|a| a.uavs.iter())
                .map(|u| (u.speed_mps / env.v_max_mps - 0.5).abs())
                .sum::<f64>()
                / (s.actions.len() * env.num_uavs) as f64;
            (same as f64 / demos.assignments.len() as f64, speed_error)
        };
        let (before, _) = agreement(&agent, &mut rng);
        let stats = imitate(&mut agent, &demos, 0);
        assert_eq!(stats.len(), 30);
        let (first, last) = (stats[0], stats[29]);
        assert!(
            last.assignment_ce < 0.5 * first.assignment_ce,
            "{head:?}: {first:?} → {last:?}"
        );
        assert!(
            last.value_mse < 0.5 * first.value_mse,
            "{head:?}: {first:?} → {last:?}"
        );
        assert!(
            last.azimuth_loss < first.azimuth_loss,
            "{head:?}: {first:?} → {last:?}"
        );
        let (after, speed_error) = agreement(&agent, &mut rng);
        assert!(
            after > before + 0.3 && last.assignment_accuracy > 0.7,
            "{algo:?} {head:?}: assignment agreement {before:.3} → {after:.3} ({last:?})"
        );
        assert!(speed_error < 0.05, "{head:?}: speed error {speed_error}");
        // The PPO state is untouched: no update counted, PPO's Adam has taken no step.
        assert_eq!((agent.updates(), agent.adam_steps()), (0, 0));
        // Same seed, same demonstrations: the same weights.
        let mut again = Agent::new(&env, cfg).unwrap();
        imitate(&mut again, &demos, 0);
        assert_eq!(agent.export_weights(), again.export_weights());
    }
}

#[test]
fn dagger_rounds_label_the_learners_own_states_with_the_reference() {
    tch::set_num_threads(1);
    let env = Config::default();
    let cfg = MahppoConfig {
        imitation_episodes: 2,
        imitation_epochs: 3,
        imitation_rounds: 2,
        ..small()
    };
    let t = env.slots_per_episode;

    // A learner-stepped round: the reference, replayed over the recorded observations in
    // order, takes exactly the recorded labels; the critic is not fitted there.
    let agent = Agent::new(&env, cfg.clone()).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
    let mut reference = HeuristicPolicy::loiter(&env);
    let demos = record(
        &env,
        &cfg,
        &mut reference,
        2,
        2,
        Driver::Learner(&agent, &mut rng),
    )
    .unwrap();
    assert_eq!(demos.len(), 2 * t);
    assert!(demos.value_weights.iter().all(|&w| w == 0.0));
    let d = demos.observations.len() / demos.len();
    let (m, n, k) = (env.num_uavs, env.num_subcarriers, env.num_users);
    let mut loiter = HeuristicPolicy::loiter(&env);
    let mut action = JointAction::idle(&env);
    let mut sim = SwarmEnv::new(env.clone()).unwrap();
    for episode in 0..2 {
        let seed = episode_seed(cfg.seed, 2 + episode as u64);
        loiter.reset(seed);
        // The first observation is the episode's reset, whoever steps.
        let first = sim.reset(seed).to_vec();
        let row0 = episode * t;
        assert!(first
            .iter()
            .zip(&demos.observations[row0 * d..(row0 + 1) * d])
            .all(|(&a, &b)| a as f32 == b));
        for slot in 0..t {
            let row = row0 + slot;
            let obs: Vec<f64> = demos.observations[row * d..(row + 1) * d]
                .iter()
                .map(|&x| f64::from(x))
                .collect();
            loiter.act(&obs, &mut action);
            let labels: Vec<i64> = action.assignment().map(|o| o.unwrap_or(k) as i64).collect();
            assert_eq!(labels, demos.assignments[row * m * n..(row + 1) * m * n]);
        }
    }
    // The learner's states are not the reference's: the untrained swarm flies elsewhere.
    let mut own = HeuristicPolicy::loiter(&env);
    let theirs = record(&env, &cfg, &mut own, 2, 2, Driver::Reference).unwrap();
    assert_ne!(theirs.observations, demos.observations);
    assert!(theirs.value_weights.iter().all(|&w| w == 1.0));

    // The whole procedure: 1 + 2 rounds of 3 passes; round 0 is the reference's own return.
    let mut agent = Agent::new(&env, cfg.clone()).unwrap();
    let mut reference = HeuristicPolicy::loiter(&env);
    let (stats, returns) = clone_reference(&mut agent, &env, &mut reference).unwrap();
    let rounds: Vec<(usize, usize)> = stats.iter().map(|s| (s.round, s.epoch)).collect();
    assert_eq!(
        rounds,
        [
            (0, 1),
            (0, 2),
            (0, 3),
            (1, 1),
            (1, 2),
            (1, 3),
            (2, 1),
            (2, 2),
            (2, 3)
        ]
    );
    let mut fresh = HeuristicPolicy::loiter(&env);
    let own = record(&env, &cfg, &mut fresh, 0, 2, Driver::Reference).unwrap();
    assert_eq!(returns.len(), 3);
    assert_eq!(returns[0], own.mean_episode_return);
    assert_eq!((agent.updates(), agent.adam_steps()), (0, 0));
}
