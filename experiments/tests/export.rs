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
