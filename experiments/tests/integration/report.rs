//! The report from real (small) evaluations and a synthetic training run: every figure is
//! written as a valid PNG and SVG, and report.md holds the tables and the comparisons.

use std::path::Path;

use experiments::eval::{self, EvalOptions, PolicyChoice};
use experiments::method::{Kind, Method};
use experiments::report::{write_report, Band, EvalRun, ReportInput, TrainingRun};

fn write_run(dir: &Path, algo: &str, seed: u64, base: f64) {
    std::fs::create_dir_all(dir).unwrap();
    let mut c = run_config::RunConfig::default();
    c.mahppo.algo = if algo == "hppo" {
        mahppo::Algo::Hppo
    } else {
        mahppo::Algo::Mahppo
    };
    c.mahppo.seed = seed;
    std::fs::write(dir.join("config.toml"), c.to_toml_string()).unwrap();
    let mut episodes =
        String::from("episode,update,policy_version,actor_id,env_id,env_episode,return\n");
    for i in 0..300 {
        episodes.push_str(&format!("{i},1,0,0,0,{i},{}\n", base + i as f64 / 100.0));
    }
    std::fs::write(dir.join("episodes.csv"), episodes).unwrap();
    // Evaluated during training after updates 2 and 3 (minutes 0.4 and 0.6 of training).
    std::fs::write(
        dir.join("metrics.csv"),
        format!(
            "update,wall_s,train_s,eval_return\n1,12.5,12.0,NaN\n2,25.0,24.0,{}\n3,37.0,36.0,{}\n",
            base,
            base + 1.0
        ),
    )
    .unwrap();
}

#[test]
fn a_runs_configuration_label_drops_its_seed_suffix() {
    use experiments::report::configuration_label;
    assert_eq!(configuration_label("fast-s1"), "fast");
    assert_eq!(configuration_label("toward-seed12"), "toward");
    assert_eq!(configuration_label("paper"), "paper");
    assert_eq!(configuration_label("paper-s"), "paper-s");
    assert_eq!(configuration_label("runs-small"), "runs-small");
}

#[test]
fn the_report_has_every_figure_and_table() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut runs = Vec::new();
    for (algo, seed, base) in [("mahppo", 0, 5.0), ("mahppo", 1, 5.5), ("hppo", 0, 3.0)] {
        let d = dir.join(format!("{algo}-{seed}"));
        write_run(&d, algo, seed, base);
        runs.push(TrainingRun::read(&d).unwrap());
    }
    assert_eq!(runs[0].returns.len(), 300);
    assert_eq!(runs[2].method, Method::of(Kind::Hppo));
    assert_eq!(runs[1].eval_curve, vec![(24.0, 5.5), (36.0, 6.5)]);

    // A checkpoint of untrained MAHPPO-AM networks stands in for a trained one.
    let env = swarm_env::Config::default();
    let agent = mahppo::ppo::Agent::new(&env, mahppo::MahppoConfig::default()).unwrap();
    let ckpt = dir.join("ckpt");
    mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();
    let mut evals = Vec::new();
    for (name, policy, slots) in [
        ("mahppo", PolicyChoice::Checkpoint(ckpt.clone()), None),
        (
            "mahppo-T40",
            PolicyChoice::Checkpoint(ckpt.clone()),
            Some(40),
        ),
        ("random", PolicyChoice::Random, None),
        ("heuristic", PolicyChoice::Heuristic, None),
    ] {
        let e = eval::evaluate(&EvalOptions {
            policy,
            episodes: 3,
            seed: 0,
            env: None,
            exploration: None,
            slots,
            stochastic: false,
            hold_back: None,
        })
        .unwrap();
        let out = dir.join("eval").join(name);
        eval::write(&e, &out).unwrap();
        evals.push(EvalRun::read(&out).unwrap());
    }
    let sampled = eval::evaluate(&EvalOptions {
        policy: PolicyChoice::Checkpoint(ckpt.clone()),
        episodes: 3,
        seed: 0,
        env: None,
        exploration: None,
        slots: None,
        stochastic: true,
        hold_back: None,
    })
    .unwrap();
    eval::write(&sampled, &dir.join("eval/sampled")).unwrap();
    evals.push(EvalRun::read(&dir.join("eval/sampled")).unwrap());
    assert_eq!(
        evals.last().unwrap().method,
        Method {
            kind: Kind::Mahppo,
            sampled: true
        }
    );
    let out = dir.join("report");
    let band = Band::read(&dir.join("eval/heuristic")).unwrap();
    assert_eq!(band.label, "heuristic");
    let figures = write_report(
        &ReportInput {
            runs,
            evals,
            bands: vec![band],
            frontier: Vec::new(),
            notes: Some("We found things.".into()),
        },
        &out,
    )
    .unwrap();
    for f in [
        "training_return",
        "time_to_heuristic",
        "hist_return",
        "hist_energy",
        "cdf_fairness",
        "cdf_energy_efficiency",
        "trajectory_top",
        "trajectory_3d",
    ] {
        assert!(
            figures.iter().any(|x| x == f),
            "{f} missing from {figures:?}"
        );
        let png = std::fs::read(out.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{f}.png");
        assert!(
            png.len() > 10_000,
            "{f}.png is {} bytes: nearly empty",
            png.len()
        );
        let svg = std::fs::read_to_string(out.join(format!("{f}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("<text"),
            "{f}.svg has no labels"
        );
    }
    let svg = std::fs::read_to_string(out.join("time_to_heuristic.svg")).unwrap();
    for label in [
        "heuristic (mean ± 95% CI)",
        "mahppo-0 (seed 0)",
        "hppo-0 (seed 0)",
    ] {
        assert!(svg.contains(label), "time_to_heuristic.svg lacks {label:?}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Findings\n\nWe found things.",
        "| MAHPPO-AM | 4.60 |",
        "| HPPO | 2.82 | — |",
        "| Heuristic | — |",
        "the heuristic (",
        "| 40 | ",
        "| MAHPPO-AM (sampled) | 60 |",
        // Sampled right after its method, before the baselines.
        "(sampled) | 60 |",
        "| 60 | ",
        "![Training curves (Fig. 3)](training_return.png)",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    let every = md.split("## Evaluation, every metric").nth(1).unwrap();
    let pos = |name: &str| every.find(&format!("| {name} | ")).unwrap();
    assert!(pos("MAHPPO-AM") < pos("MAHPPO-AM (sampled)"));
    assert!(pos("MAHPPO-AM (sampled)") < pos("Random"));
    assert!(pos("Random") < pos("Heuristic"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_trajectory_figures_draw_the_evaluated_scenarios_area() {
    let dir = std::env::temp_dir().join(format!("swarmrl-report-area-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut env = swarm_env::Config::default();
    env.area_x_m = 3000.0;
    env.area_y_m = 3000.0;
    env.slots_per_episode = 10;
    let e = eval::evaluate(&EvalOptions {
        policy: PolicyChoice::Heuristic,
        episodes: 1,
        seed: 0,
        env: Some(env.clone()),
        exploration: None,
        slots: None,
        stochastic: false,
        hold_back: None,
    })
    .unwrap();
    assert_eq!(e.summary.scenario, env);
    eval::write(&e, &dir.join("eval")).unwrap();
    let evals = vec![EvalRun::read(&dir.join("eval")).unwrap()];
    assert_eq!(evals[0].scenario.area_x_m, 3000.0);
    let out = dir.join("report");
    write_report(
        &ReportInput {
            runs: Vec::new(),
            evals,
            bands: Vec::new(),
            frontier: Vec::new(),
            notes: None,
        },
        &out,
    )
    .unwrap();
    // Table 1's area is 1500 m: an axis that reaches 2500 m is the evaluated one.
    let svg = std::fs::read_to_string(out.join("trajectory_top.svg")).unwrap();
    let label = |value: &str| svg.lines().any(|l| l.trim() == value);
    assert!(label("2500.0") && label("3000.0"), "no axis to 3000 m");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The frontier from real (small) evaluations: heuristic-fair at two margins, heuristic-loiter,
/// and one learned checkpoint (observation extras, as the hold-back needs) with and without a
/// hold-back. Each point carries its evaluation's numbers; the learned ones make one line;
/// the figure and the table are written.
#[test]
fn the_frontier_draws_every_evaluation_and_says_which_heuristic_points_are_dominated() {
    use experiments::report::frontier::{dominance, FrontierPoint};
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-frontier-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut env = swarm_env::Config::default();
    env.observation_extras = true;
    env.fairness_exponent = 2.0;
    let agent = mahppo::ppo::Agent::new(&env, mahppo::MahppoConfig::default()).unwrap();
    let ckpt = dir.join("beta2/checkpoints/update-000007");
    mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();
    let mut points = Vec::new();
    let mut summaries = Vec::new();
    for (name, policy, hold_back) in [
        (
            "fair-0.1",
            PolicyChoice::HeuristicFair { margin: 0.1 },
            None,
        ),
        (
            "fair-0.7",
            PolicyChoice::HeuristicFair { margin: 0.7 },
            None,
        ),
        ("loiter", PolicyChoice::HeuristicLoiter, None),
        ("learned", PolicyChoice::Checkpoint(ckpt.clone()), None),
        (
            "learned-hb0.1",
            PolicyChoice::Checkpoint(ckpt.clone()),
            Some(0.1),
        ),
    ] {
        let e = eval::evaluate(&EvalOptions {
            policy,
            episodes: 3,
            seed: 0,
            env: None,
            exploration: None,
            slots: Some(20),
            stochastic: false,
            hold_back,
        })
        .unwrap();
        let out = dir.join("eval").join(name);
        eval::write(&e, &out).unwrap();
        points.push(FrontierPoint::read(&out).unwrap());
        summaries.push(e.summary);
    }
    // As summary.json has them (its decimal text is within an ulp of the f64).
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-300);
    for (p, s) in points.iter().zip(&summaries) {
        assert!(close(p.ret.mean, s.metrics["return"].mean));
        assert!(close(p.ret.ci95, s.metrics["return"].ci95));
        assert!(close(p.fairness.mean, s.metrics["final_fairness"].mean));
        assert!(close(p.energy_kj.mean, s.metrics["energy_kj"].mean));
        assert_eq!(p.episodes, 3);
    }
    assert_eq!(
        points.iter().map(|p| p.hold_back).collect::<Vec<_>>(),
        vec![Some(0.1), Some(0.7), None, None, Some(0.1)]
    );
    assert!(points[..3]
        .iter()
        .all(|p| p.heuristic && p.series == "heuristics"));
    assert!(!points[3].heuristic && points[3].series == points[4].series);
    assert_eq!((points[0].trained_beta, points[3].trained_beta), (1.0, 2.0));
    assert_eq!(points[3].name(), "beta2 (trained β = 2)");
    assert_eq!(dominance(&points).len(), 3);

    let out = dir.join("report");
    let figures = write_report(
        &ReportInput {
            runs: Vec::new(),
            evals: Vec::new(),
            bands: Vec::new(),
            frontier: points,
            notes: None,
        },
        &out,
    )
    .unwrap();
    assert_eq!(figures, vec!["frontier".to_string()]);
    let png = std::fs::read(out.join("frontier.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let svg = std::fs::read_to_string(out.join("frontier.svg")).unwrap();
    for label in [
        "beta2 (trained β = 2)",
        "heuristic-fair at its margins",
        "hb 0.1",
        "loiter",
    ] {
        assert!(svg.contains(label), "frontier.svg lacks {label:?}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for needle in [
        "## Return–fairness frontier",
        "| heuristic-fair:0.1 | 1 | 0.1 | 3 |",
        "| beta2 (trained β = 2) | 2 | 0.1 | 3 |",
        "| beta2 (trained β = 2) | 2 | — | 3 |",
        "heuristic points dominated.",
        "![Return against final fairness",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle:?}:\n{md}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
