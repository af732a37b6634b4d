//! model.safetensors: written with every checkpoint, read back by a plain safetensors reader
//! into the same networks, and the checkpoint stays exact.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::{Config, VecEnv};
use tch::Tensor;

use mahppo::checkpoint;
use mahppo::config::{Algo, AssignmentHead, BranchInput, LogStd, MahppoConfig};
use mahppo::model::{self, Part, MODEL_FILE};
use mahppo::ppo::{collect, Agent};

fn small(algo: Algo) -> MahppoConfig {
    MahppoConfig {
        algo,
        actor_trunk: vec![32, 24],
        branch_width: 16,
        critic_hidden: vec![32],
        buffer_size: 64,
        minibatch_size: 32,
        reuse: 2,
        seed: 5,
        ..MahppoConfig::default()
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("mahppo-model-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn outputs(agent: &Agent, obs: &Tensor) -> Vec<Vec<f32>> {
    let (l, m, s) = tch::no_grad(|| agent.nets().policy(obs));
    let v = tch::no_grad(|| agent.nets().value(obs));
    [l, m, s, v]
        .into_iter()
        .map(|t| Vec::try_from(t.contiguous().view(-1)).unwrap())
        .collect()
}

#[test]
fn a_checkpoints_model_file_holds_the_networks_and_loads_into_fresh_ones() {
    tch::set_num_threads(1);
    let env = Config::default();
    use BranchInput::{GuAttention, Trunk};
    for (algo, log_std, head, branch_input) in [
        (
            Algo::Mahppo,
            LogStd::StateIndependent,
            AssignmentHead::Indexed,
            Trunk,
        ),
        (
            Algo::Hppo,
            LogStd::StateIndependent,
            AssignmentHead::Indexed,
            Trunk,
        ),
        (
            Algo::Mahppo,
            LogStd::StateDependent,
            AssignmentHead::Indexed,
            Trunk,
        ),
        (
            Algo::Mahppo,
            LogStd::StateIndependent,
            AssignmentHead::Pointer,
            Trunk,
        ),
        (
            Algo::Hppo,
            LogStd::StateIndependent,
            AssignmentHead::Pointer,
            GuAttention,
        ),
    ] {
        let config = MahppoConfig {
            log_std,
            assignment_head: head,
            branch_input,
            ..small(algo)
        };
        let mut agent = Agent::new(&env, config.clone()).unwrap();
        // Trained a little, so the weights are no initialisation a fresh agent would share.
        let mut envs = VecEnv::new(&env, 4, 1).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let rollout = collect(&agent, &mut envs, 16, &mut rng);
        agent.update(&rollout);
        let dir = tmp(&format!("{algo:?}-{log_std:?}-{head:?}-{branch_input:?}"));
        checkpoint::save(&agent, &dir, &env, serde_json::Map::new()).unwrap();

        let path = dir.join(MODEL_FILE);
        let bytes = std::fs::read(&path).unwrap();
        let manifest = checkpoint::read_manifest(&dir).unwrap();
        assert_eq!(manifest.model_crc32, Some(crc32fast::hash(&bytes)));
        let m = model::read(&path).unwrap();
        // The metadata describes the networks.
        let (groups, per_group) = if algo == Algo::Hppo { (1, 3) } else { (3, 1) };
        assert_eq!(
            (m.meta.groups, m.meta.agents_per_group),
            (groups, per_group)
        );
        assert_eq!(m.meta.trunk_layers, 2);
        assert_eq!(m.meta.assignment_head, head);
        assert_eq!(m.meta.branch_input, branch_input);
        // The pointer head replaces `actor.assignment` by its four layers.
        let has = |name: &str| m.tensors.contains_key(name);
        assert_eq!(
            has("actor.assignment.weight"),
            head == AssignmentHead::Indexed
        );
        assert_eq!(
            has("actor.assignment_hidden_gu.weight") && has("actor.assignment_idle.weight"),
            head == AssignmentHead::Pointer
        );
        // The attention summary adds its two layers and widens the branch layer by A · 64.
        assert_eq!(
            has("actor.attention_hidden_gu.weight") && has("actor.attention_query.weight"),
            branch_input == GuAttention
        );
        let summary: usize = if branch_input == GuAttention {
            64 * per_group as usize
        } else {
            0
        };
        assert_eq!(
            m.tensors["actor.branches.l0.weight"].0[1],
            24 + summary,
            "the branch layer reads the trunk's 24 units and the summary"
        );
        assert_eq!(m.meta.options, env.num_users as i64 + 1);
        assert_eq!(m.meta.layout, agent.weights_layout().entries);
        assert!(m.meta.has_critic);
        let env_back: Config = serde_json::from_str(&m.metadata["env"]).unwrap();
        assert_eq!(env_back, env);
        // Values are the agent's, tensor by tensor (a plain reader, no swarmrl layout).
        assert_eq!(m.flat_weights(&agent).unwrap(), agent.export_weights());
        // A fresh agent (another seed, so other weights) given the file's tensors computes
        // the same policy and value.
        let mut fresh = Agent::new(
            &env,
            MahppoConfig {
                seed: 99,
                ..config.clone()
            },
        )
        .unwrap();
        let obs = Tensor::from_slice(
            &envs
                .gather_observations()
                .iter()
                .map(|&x| x as f32)
                .collect::<Vec<_>>(),
        )
        .view([4, -1]);
        assert_ne!(outputs(&fresh, &obs), outputs(&agent, &obs));
        let flat = m.flat_weights(&fresh).unwrap();
        fresh
            .import_weights(fresh.weights_layout().hash(), &flat)
            .unwrap();
        assert_eq!(outputs(&fresh, &obs), outputs(&agent, &obs));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn an_actor_only_file_has_no_critic_and_bad_files_are_named_errors() {
    tch::set_num_threads(1);
    let env = Config::default();
    let agent = Agent::new(&env, small(Algo::Mahppo)).unwrap();
    let dir = tmp("actor-only");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("policy.safetensors");
    std::fs::write(
        &path,
        model::to_bytes(&agent, Part::Actor, &Default::default()),
    )
    .unwrap();
    let m = model::read(&path).unwrap();
    assert!(!m.meta.has_critic);
    assert!(
        m.tensors.keys().all(|n| n.starts_with("actor.")),
        "{:?}",
        m.tensors.keys()
    );
    assert!(m.tensors.keys().any(|n| n == "actor.assignment.weight"));
    assert!(m.flat_weights(&agent).is_none(), "no critic to load");

    // Truncated, not safetensors, and a foreign safetensors file: each names the file.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let e = model::read(&path).unwrap_err().to_string();
    assert!(e.contains("policy.safetensors"), "{e}");
    std::fs::write(&path, b"not a model").unwrap();
    let e = model::read(&path).unwrap_err().to_string();
    assert!(e.contains("not a safetensors file"), "{e}");
    let data = [0u8; 8];
    let view =
        safetensors::tensor::TensorView::new(safetensors::tensor::Dtype::F32, vec![2], &data)
            .unwrap();
    let foreign = safetensors::tensor::serialize([("w", view)], &None).unwrap();
    std::fs::write(&path, foreign).unwrap();
    let e = model::read(&path).unwrap_err().to_string();
    assert!(e.contains("not written by swarmrl"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
