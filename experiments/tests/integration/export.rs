//! export: the actor of a checkpoint as policy.safetensors + policy.json, whose check vector is
//! what the networks compute and whose layout is the scenario's.

use experiments::export::{self, POLICY_FILE, POLICY_JSON};
use tch::Tensor;

#[test]
fn an_export_holds_the_actor_its_layout_and_a_check_vector_the_networks_reproduce() {
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-export-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut env = swarm_env::Config::default();
    env.observation_extras = true;
    let config = mahppo::MahppoConfig {
        actor_trunk: vec![32, 32],
        branch_width: 16,
        critic_hidden: vec![16],
        seed: 8,
        ..Default::default()
    };
    let agent = mahppo::ppo::Agent::new(&env, config).unwrap();
    let run = dir.join("run");
    mahppo::checkpoint::save(
        &agent,
        &run.join("checkpoints/update-000003"),
        &env,
        Default::default(),
    )
    .unwrap();

    // Into the run directory: refused.
    let e = export::export(&run, &run).unwrap_err();
    assert!(e.to_string().contains("training run directory"), "{e}");

    let out = dir.join("policy");
    let json = export::export(&run, &out).unwrap();
    let text = std::fs::read_to_string(out.join(POLICY_JSON)).unwrap();
    let back: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(back["format"], 1);
    assert!(json.checkpoint.ends_with("update-000003"));

    // The observation blocks tile the observation exactly, in order.
    let mut next = 0;
    for b in &json.observation {
        assert_eq!(b.offset, next, "{}", b.name);
        next += b.len;
    }
    assert_eq!(next, env.observation_len());
    assert_eq!(json.observation.len(), 6, "with the extras");
    // One continuous description per raw Gaussian value.
    let c = env.num_subcarriers + 4;
    assert_eq!(json.continuous.len(), c);
    assert!(json.continuous[c - 3]
        .squash
        .starts_with(&format!("{} m/s", env.v_max_mps)));

    // The check vector is the first observation of the evaluation episode with seed 0, and
    // the networks' outputs for it.
    let mut sim = swarm_env::SwarmEnv::new(env.clone()).unwrap();
    let obs: Vec<f32> = sim.reset(0).iter().map(|&x| x as f32).collect();
    assert_eq!(json.check.observation, obs);
    let (logits, means, log_std) = agent.nets().policy(&Tensor::from_slice(&obs).view([1, -1]));
    let flat = |t: Tensor| Vec::<f32>::try_from(t.contiguous().view(-1)).unwrap();
    assert_eq!(json.check.logits, flat(logits));
    assert_eq!(json.check.means, flat(means));
    assert_eq!(json.check.log_std, flat(log_std));
    let (m, n, k) = (env.num_uavs, env.num_subcarriers, env.num_users);
    assert_eq!(json.check.logits.len(), m * n * (k + 1));

    // The safetensors file: the actor's tensors only, equal to the agent's.
    let model = mahppo::model::read(&out.join(POLICY_FILE)).unwrap();
    assert!(!model.meta.has_critic);
    let actor: Vec<f32> = agent
        .weights_layout()
        .entries
        .iter()
        .zip(agent.weights_layout().entries.iter().scan(0, |o, (_, s)| {
            let start = *o;
            *o += s.iter().product::<i64>() as usize;
            Some(start)
        }))
        .filter(|((name, _), _)| name.starts_with("actor."))
        .flat_map(|((_, s), start)| {
            let len = s.iter().product::<i64>() as usize;
            agent.export_weights()[start..start + len].to_vec()
        })
        .collect();
    let from_file: Vec<f32> = model
        .meta
        .layout
        .iter()
        .flat_map(|(name, _)| model.tensors[name].1.clone())
        .collect();
    assert_eq!(from_file, actor);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_of_an_export_is_eval_of_its_checkpoint_episode_for_episode() {
    use experiments::eval::{evaluate, EvalOptions, PolicyChoice};
    tch::set_num_threads(1);
    let dir = std::env::temp_dir().join(format!("swarmrl-export-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut env = swarm_env::Config::default();
    env.observation_extras = true;
    env.slots_per_episode = 12;
    // Options that change how outputs become actions, so a lost hyperparameter shows.
    let config = mahppo::MahppoConfig {
        actor_trunk: vec![32, 32],
        branch_width: 16,
        critic_hidden: vec![16],
        assignment_head: mahppo::config::AssignmentHead::Pointer,
        branch_input: mahppo::config::BranchInput::GuAttention,
        azimuth: mahppo::config::Azimuth::TowardServed,
        seed: 5,
        ..Default::default()
    };
    let agent = mahppo::ppo::Agent::new(&env, config).unwrap();
    let ckpt = dir.join("ckpt");
    mahppo::checkpoint::save(&agent, &ckpt, &env, Default::default()).unwrap();
    let out = dir.join("policy");
    export::export(&ckpt, &out).unwrap();
    let run = |policy: &std::path::Path, hold_back: Option<f64>| {
        evaluate(&EvalOptions {
            policy: PolicyChoice::Checkpoint(policy.to_path_buf()),
            episodes: 3,
            seed: 4,
            env: None,
            exploration: None,
            slots: None,
            stochastic: false,
            hold_back,
        })
        .unwrap()
    };
    for hold_back in [None, Some(0.2)] {
        let (a, b) = (run(&ckpt, hold_back), run(&out, hold_back));
        assert_eq!(a.summary.scenario, b.summary.scenario);
        assert_eq!(a.episodes, b.episodes, "hold-back {hold_back:?}");
        assert_eq!(a.trajectories, b.trajectories);
    }
    assert_ne!(run(&out, None).episodes, run(&out, Some(0.2)).episodes);

    // An export from before the hyperparameters were written is refused, saying what to do.
    let path = out.join(POLICY_JSON);
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    json.as_object_mut().unwrap().remove("mahppo");
    std::fs::write(&path, json.to_string()).unwrap();
    let err = evaluate(&EvalOptions {
        policy: PolicyChoice::Checkpoint(out.clone()),
        episodes: 1,
        seed: 0,
        env: None,
        exploration: None,
        slots: None,
        stochastic: false,
        hold_back: None,
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("export the checkpoint again"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// docs/results/policies/fast-s0, the first seed of deploy/fast.toml, evaluated on the first
/// episodes of its published 500-episode evaluation (`eval --episodes 500 --seed 7`):
/// episode i's seed depends on i only, so these are the published episodes.
#[test]
fn a_published_policy_reproduces_its_published_evaluation() {
    use experiments::eval::{evaluate, EvalOptions, PolicyChoice};
    tch::set_num_threads(1);
    let docs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/results");
    let evaluation = evaluate(&EvalOptions {
        policy: PolicyChoice::Checkpoint(docs.join("policies/fast-s0")),
        episodes: 4,
        seed: 7,
        env: None,
        exploration: None,
        slots: None,
        stochastic: false,
        hold_back: None,
    })
    .unwrap();
    let published =
        std::fs::read_to_string(docs.join("fast/evals/fast-s0-seed7-500/episodes.csv")).unwrap();
    let mut lines = published.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (row, mine) in lines.zip(&evaluation.episodes) {
        let cells: Vec<f64> = row.split(',').map(|c| c.parse().unwrap()).collect();
        for (name, value) in [
            ("return", mine.episode_return),
            ("final_fairness", mine.final_fairness),
            ("energy_kj", mine.energy_kj),
        ] {
            let want = cells[at(name)];
            assert!(
                (value - want).abs() <= 1e-9 * want.abs().max(1.0),
                "episode {}: {name} {value} against the published {want}",
                cells[0]
            );
        }
    }
    assert_eq!(evaluation.episodes.len(), 4);
}
