//! Evaluation: agrees with swarm-env's own evaluator, is reproducible, writes complete files.

use experiments::eval::{self, EvalOptions, PolicyChoice};

fn opts(policy: PolicyChoice) -> EvalOptions {
    EvalOptions {
        policy,
        episodes: 4,
        seed: 3,
        env: None,
        exploration: None,
        slots: Some(12),
        stochastic: false,
        hold_back: None,
    }
}

#[test]
fn heuristic_and_random_match_swarm_env_evaluate() {
    let mut config = swarm_env::Config::default();
    config.slots_per_episode = 12;
    for (choice, mut policy) in [
        (
            PolicyChoice::Heuristic,
            Box::new(swarm_env::HeuristicPolicy::new(&config)) as Box<dyn swarm_env::Policy>,
        ),
        (
            PolicyChoice::Random,
            Box::new(swarm_env::RandomPolicy::new(&config, 3)),
        ),
        (
            PolicyChoice::parse("heuristic-loiter").unwrap(),
            Box::new(swarm_env::HeuristicPolicy::loiter(&config)),
        ),
    ] {
        let ours = eval::evaluate(&opts(choice)).unwrap();
        let theirs = swarm_env::evaluate(policy.as_mut(), &config, 4, 3).unwrap();
        for s in &theirs.summary {
            let o = ours.summary.metrics[s.name];
            assert_eq!(o.mean.to_bits(), s.mean.to_bits(), "{}", s.name);
            assert_eq!(o.max.to_bits(), s.max.to_bits(), "{}", s.name);
        }
    }
}

#[test]
fn checkpoint_evaluation_is_reproducible_and_files_are_complete() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let env = swarm_env::Config::default();
    let config = mahppo::MahppoConfig {
        algo: mahppo::Algo::Hppo,
        seed: 5,
        ..Default::default()
    };
    let agent = mahppo::ppo::Agent::new(&env, config).unwrap();
    let ckpt = dir.join("run/checkpoints/update-000000");
    mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();

    // The run directory resolves to its newest checkpoint.
    let a = eval::evaluate(&opts(PolicyChoice::Checkpoint(dir.join("run")))).unwrap();
    let b = eval::evaluate(&opts(PolicyChoice::Checkpoint(ckpt.clone()))).unwrap();
    assert_eq!(a.summary.method, "hppo");
    assert_eq!(
        a.episodes, b.episodes,
        "deterministic evaluation repeats exactly"
    );
    assert_eq!(a.summary.slots_per_episode, 12);
    let stochastic = eval::evaluate(&EvalOptions {
        stochastic: true,
        hold_back: None,
        ..opts(PolicyChoice::Checkpoint(ckpt))
    })
    .unwrap();
    assert_ne!(
        stochastic.episodes, a.episodes,
        "sampling differs from the mode"
    );

    let out = dir.join("eval");
    eval::write(&a, &out).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "return",
        "final_fairness",
        "mean_fairness",
        "energy_kj",
        "energy_efficiency",
        "sum_rate",
        "speed_clipped",
        "separation_stopped",
        "served_by_nearest_uav",
        "served_distance_m",
        "gu_nearest_uav_distance_m",
    ] {
        let m = &summary["metrics"][key];
        for field in ["mean", "std", "ci95", "min", "max"] {
            assert!(m[field].is_number(), "{key}.{field}: {m}");
        }
    }
    // The service geometry: a share, and distances inside the 1500 m square's diagonal.
    let mean = |key: &str| summary["metrics"][key]["mean"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&mean("served_by_nearest_uav")));
    for key in ["served_distance_m", "gu_nearest_uav_distance_m"] {
        assert!(mean(key) > 0.0 && mean(key) < 1500.0 * 2f64.sqrt(), "{key}");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("episodes.csv"))
            .unwrap()
            .lines()
            .count(),
        1 + 4
    );
    // Per episode: 13 states (reset + 12 slots) × (3 UAVs + 9 GUs) + 2 obstructed areas.
    let traj = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    assert_eq!(traj.lines().count(), 1 + 4 * (13 * 12 + 2));
    let uav_rows = traj.lines().filter(|l| l.contains(",uav,")).count();
    assert_eq!(uav_rows, 4 * 13 * 3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_episodes_and_a_missing_checkpoint_are_clear_errors() {
    let e = eval::evaluate(&EvalOptions {
        episodes: 0,
        ..opts(PolicyChoice::Random)
    })
    .unwrap_err();
    assert!(matches!(e, experiments::ExperimentError::NoEpisodes), "{e}");
    assert_eq!(e.to_string(), "episodes must be ≥ 1, got 0");
    let e = eval::evaluate(&opts(PolicyChoice::parse("/nonexistent/ckpt").unwrap())).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/ckpt"), "{e}");
}

/// A fixed-size policy (the committed fast.toml seed 0, trained at M3 K9 N3) asked to fly
/// a scenario of the scale family is refused naming both sizes; at its own size, with another
/// field changed, it is evaluated.
#[test]
fn a_fixed_size_policy_is_refused_at_another_swarm_size_naming_both() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let policy =
        PolicyChoice::parse(root.join("docs/results/policies/fast-s0").to_str().unwrap()).unwrap();
    let layers = |scenario: &str| {
        run_config::RunConfig::from_files(&[
            root.join("deploy/fast.toml"),
            root.join(format!("deploy/scale/{scenario}.toml")),
        ])
        .unwrap()
        .env
    };
    for (scenario, asked) in [
        ("m10", "M = 10, K = 30, N = 3"),
        ("dense", "M = 10, K = 100, N = 10"),
    ] {
        let e = eval::evaluate(&EvalOptions {
            env: Some(layers(scenario)),
            ..opts(policy.clone())
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("fixed-size")
                && e.contains("trained at M = 3, K = 9, N = 3 with the observation extras")
                && e.contains(asked),
            "{scenario}: {e}"
        );
    }
    let mut own = layers("m3");
    own.fading = swarm_env::channel::FadingModel::None;
    let evaluation = eval::evaluate(&EvalOptions {
        env: Some(own),
        episodes: 1,
        ..opts(policy)
    })
    .unwrap();
    assert_eq!(evaluation.episodes.len(), 1);
}

#[test]
fn evaluations_and_reports_never_write_into_a_run_directory() {
    let dir = std::env::temp_dir().join(format!("swarmrl-eval-into-run-{}", std::process::id()));
    let run = dir.join("run");
    std::fs::create_dir_all(run.join("checkpoints")).unwrap();
    std::fs::write(run.join("episodes.csv"), "the run's own rows\n").unwrap();
    let e = eval::evaluate(&opts(PolicyChoice::Random)).unwrap();
    let err = eval::write(&e, &run).unwrap_err();
    assert!(
        matches!(err, experiments::ExperimentError::IntoRunDirectory { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("training run directory"), "{err}");
    // Before: the run's episodes.csv was replaced by evaluation rows.
    assert_eq!(
        std::fs::read_to_string(run.join("episodes.csv")).unwrap(),
        "the run's own rows\n"
    );
    assert!(!run.join("summary.json").exists());
    let input = experiments::report::ReportInput {
        runs: Vec::new(),
        evals: Vec::new(),
        bands: Vec::new(),
        frontier: Vec::new(),
        notes: None,
    };
    let err = experiments::report::write_report(&input, &run).unwrap_err();
    assert!(
        matches!(err, experiments::ExperimentError::IntoRunDirectory { .. }),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn heuristic_fair_and_the_hold_back_are_evaluated_on_the_same_episodes() {
    tch::set_num_threads(1);
    let parse = PolicyChoice::parse;
    assert_eq!(
        parse("heuristic-fair").unwrap(),
        PolicyChoice::HeuristicFair {
            margin: swarm_env::policy::DEFAULT_HOLD_BACK_MARGIN
        }
    );
    assert_eq!(
        parse("heuristic-fair:0.7").unwrap(),
        PolicyChoice::HeuristicFair { margin: 0.7 }
    );
    for bad in ["heuristic-fair:", "heuristic-fair:x", "heuristic-fair:-1"] {
        let e = parse(bad).unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("≥ 0"), "{e}");
    }

    // heuristic-fair is swarm-env's policy on the scenario with the served shares observed.
    let mut config = swarm_env::Config::default();
    config.slots_per_episode = 12;
    config.observation_extras = true;
    let ours = eval::evaluate(&opts(parse("heuristic-fair:0.3").unwrap())).unwrap();
    let mut policy = swarm_env::HeuristicPolicy::fair(&config, 0.3).unwrap();
    let theirs = swarm_env::evaluate(&mut policy, &config, 4, 3).unwrap();
    for s in &theirs.summary {
        assert_eq!(
            ours.summary.metrics[s.name].mean.to_bits(),
            s.mean.to_bits()
        );
    }
    assert_eq!(ours.summary.method, "heuristic-fair");
    assert!(ours.summary.scenario.observation_extras);
    // The same episodes as heuristic-loiter's: with nobody held back it is heuristic-loiter.
    let never = eval::evaluate(&opts(parse("heuristic-fair:9").unwrap())).unwrap();
    let loiter = eval::evaluate(&opts(PolicyChoice::HeuristicLoiter)).unwrap();
    assert_eq!(never.episodes, loiter.episodes);

    // The hold-back is for learned policies only; on them it masks the GUs served most.
    let e = eval::evaluate(&EvalOptions {
        hold_back: Some(0.1),
        ..opts(PolicyChoice::HeuristicLoiter)
    })
    .unwrap_err();
    assert!(e.to_string().contains("heuristic-fair:MARGIN"), "{e}");
    let exploration = |hold_back| {
        eval::evaluate(&EvalOptions {
            env: Some(config.clone()),
            hold_back,
            ..opts(PolicyChoice::Exploration)
        })
        .unwrap()
    };
    let (free, held) = (exploration(None), exploration(Some(0.0)));
    let mean = |e: &eval::Evaluation, name: &str| e.summary.metrics[name].mean;
    assert!(mean(&held, "idle_fraction") > mean(&free, "idle_fraction"));
    assert!(
        mean(&held, "final_fairness") > mean(&free, "final_fairness"),
        "held {} against free {}",
        mean(&held, "final_fairness"),
        mean(&free, "final_fairness")
    );
    assert_eq!(held.summary.policy, "exploration with hold_back_margin = 0");
    // Without the served shares in the observation it cannot hold back: a named error.
    let e = eval::evaluate(&EvalOptions {
        hold_back: Some(0.1),
        ..opts(PolicyChoice::Exploration)
    })
    .unwrap_err();
    assert!(e.to_string().contains("hold_back_margin"), "{e}");
}

/// `fairness_carried` (SPEC §8) is in summary.json, computed from final_rates.csv's R̄_k(T)
/// rows; evaluations pooled by the report recompute it over all their episodes, and pooling
/// one written before final_rates.csv existed gives none rather than a wrong one.
#[test]
fn the_carried_fairness_is_written_and_pooled_from_the_final_rates() {
    let dir = std::env::temp_dir().join(format!("swarmrl-eval-carried-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut written = Vec::new();
    for seed in [3, 4] {
        let e = eval::evaluate(&EvalOptions {
            seed,
            ..opts(PolicyChoice::Random)
        })
        .unwrap();
        let out = dir.join(format!("random-{seed}"));
        eval::write(&e, &out).unwrap();
        written.push(out);
    }
    // Each GU's column summed over the episodes of both files, then Jain, by hand.
    let rows = |d: &std::path::Path| -> Vec<Vec<f64>> {
        let text = std::fs::read_to_string(d.join("final_rates.csv")).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap();
        assert_eq!(header.split(',').count(), 1 + 9, "{header}");
        lines
            .map(|l| l.split(',').skip(1).map(|c| c.parse().unwrap()).collect())
            .collect()
    };
    let jain = |rows: &[Vec<f64>]| {
        let totals: Vec<f64> = (0..9).map(|k| rows.iter().map(|r| r[k]).sum()).collect();
        let sum: f64 = totals.iter().sum();
        sum * sum / (9.0 * totals.iter().map(|t| t * t).sum::<f64>())
    };
    let (a, b) = (rows(&written[0]), rows(&written[1]));
    assert_eq!(a.len(), 4);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(written[0].join("summary.json")).unwrap())
            .unwrap();
    let c = &summary["fairness_carried"];
    let value = c["value"].as_f64().unwrap();
    assert!((value - jain(&a)).abs() < 1e-12, "{c}");
    assert!(c["ci95_low"].as_f64().unwrap() <= value && value <= c["ci95_high"].as_f64().unwrap());
    assert_eq!(c["resamples"], 1000);

    let runs: Vec<_> = written
        .iter()
        .map(|d| experiments::report::EvalRun::read(d).unwrap())
        .collect();
    let pooled = experiments::report::EvalRun::pool(&[&runs[0], &runs[1]]);
    let (v, lo, hi) = pooled.carried_fairness().unwrap();
    assert!((v - jain(&[a, b].concat())).abs() < 1e-12);
    assert!(lo <= v && v <= hi);

    std::fs::remove_file(written[1].join("final_rates.csv")).unwrap();
    let older = experiments::report::EvalRun::read(&written[1]).unwrap();
    assert!(older.final_rates.is_none());
    assert!(experiments::report::EvalRun::pool(&[&runs[0], &older])
        .carried_fairness()
        .is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A policy trained under another fairness exponent β is scored under eq. 32 (β = 1), like
/// every other: the same networks saved with β = 4 and with β = 1 earn the same episodes, and
/// summary.json says which β trained it.
#[test]
fn a_policy_trained_under_another_fairness_exponent_is_scored_under_eq_32() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-eval-beta-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut evaluations = Vec::new();
    for beta in [1.0, 4.0] {
        let mut env = swarm_env::Config::default();
        env.fairness_exponent = beta;
        let config = mahppo::MahppoConfig {
            seed: 5,
            ..Default::default()
        };
        let agent = mahppo::ppo::Agent::new(&env, config).unwrap();
        let ckpt = dir.join(format!("beta-{beta}/checkpoints/update-000000"));
        mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();
        evaluations.push(eval::evaluate(&opts(PolicyChoice::Checkpoint(ckpt))).unwrap());
    }
    let (plain, shaped) = (&evaluations[0], &evaluations[1]);
    assert_eq!(plain.episodes, shaped.episodes);
    assert_eq!(
        (
            plain.summary.trained_fairness_exponent,
            shaped.summary.trained_fairness_exponent
        ),
        (1.0, 4.0)
    );
    assert_eq!(shaped.summary.scenario.fairness_exponent, 1.0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A policy trained with R̄_k carried across episodes is evaluated with the per-episode reset
/// (SPEC §4), like every other: the same networks saved under "never" and under "episode" earn
/// the same episodes, and summary.json says how it was trained and which hold-back was in
/// effect.
#[test]
fn a_policy_trained_without_the_fairness_reset_is_evaluated_with_it() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-eval-reset-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut evaluations = Vec::new();
    for reset in [
        swarm_env::FairnessReset::Episode,
        swarm_env::FairnessReset::Never,
    ] {
        let mut env = swarm_env::Config::default();
        env.fairness_reset = reset;
        env.observation_extras = true;
        let config = mahppo::MahppoConfig {
            seed: 5,
            hold_back_margin: Some(0.3),
            ..Default::default()
        };
        let agent = mahppo::ppo::Agent::new(&env, config).unwrap();
        let ckpt = dir.join(format!("{}/checkpoints/update-000000", reset.name()));
        mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();
        evaluations.push(eval::evaluate(&opts(PolicyChoice::Checkpoint(ckpt))).unwrap());
    }
    let (episode, never) = (&evaluations[0], &evaluations[1]);
    assert_eq!(episode.episodes, never.episodes);
    assert_eq!(
        (
            episode.summary.trained_fairness_reset,
            never.summary.trained_fairness_reset
        ),
        (
            swarm_env::FairnessReset::Episode,
            swarm_env::FairnessReset::Never
        )
    );
    assert_eq!(
        never.summary.scenario.fairness_reset,
        swarm_env::FairnessReset::Episode
    );
    assert_eq!(
        never.summary.hold_back_margin,
        Some(0.3),
        "the policy's own margin"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
