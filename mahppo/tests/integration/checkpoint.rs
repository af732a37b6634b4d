//! Checkpoint round trip, corruption detection, and exact resume.

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::{Config, VecEnv};

use mahppo::checkpoint::{self, CheckpointError};
use mahppo::config::{Algo, MahppoConfig};
use mahppo::ppo::{collect, Agent};

fn small() -> MahppoConfig {
    MahppoConfig {
        actor_trunk: vec![32, 32],
        branch_width: 16,
        critic_hidden: vec![32],
        buffer_size: 64,
        minibatch_size: 32,
        reuse: 3,
        seed: 11,
        ..MahppoConfig::default()
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("mahppo-ckpt-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `n` collect + update rounds.
fn train(agent: &mut Agent, envs: &mut VecEnv, rng: &mut Xoshiro256PlusPlus, n: usize) {
    for _ in 0..n {
        let rollout = collect(agent, envs, 16, rng);
        agent.update(&rollout);
    }
}

#[test]
fn n_updates_save_load_n_more_equals_2n_uninterrupted() {
    tch::set_num_threads(1);
    let config = Config::default();
    let n = 3;
    // Uninterrupted.
    let mut a = Agent::new(&config, small()).unwrap();
    let mut envs_a = VecEnv::new(&config, 4, 5).unwrap();
    let mut rng_a = Xoshiro256PlusPlus::seed_from_u64(6);
    train(&mut a, &mut envs_a, &mut rng_a, 2 * n);

    // Interrupted: N updates, checkpoint, a fresh process-like agent loads it, N more. The
    // environments and the collection RNG live outside the agent (in the actors) and go on.
    let mut b = Agent::new(&config, small()).unwrap();
    let mut envs_b = VecEnv::new(&config, 4, 5).unwrap();
    let mut rng_b = Xoshiro256PlusPlus::seed_from_u64(6);
    train(&mut b, &mut envs_b, &mut rng_b, n);
    let dir = tmp("resume");
    let mut extra = serde_json::Map::new();
    extra.insert("episodes".into(), 12.into());
    checkpoint::save(&b, &dir, &config, extra).unwrap();
    drop(b);
    let mut c = Agent::new(
        &config,
        MahppoConfig {
            seed: 999,
            ..small()
        },
    )
    .unwrap();
    let manifest = checkpoint::load(&mut c, &dir).unwrap();
    assert_eq!(manifest.updates, n as u64);
    assert_eq!(manifest.extra["episodes"], 12);
    assert_eq!(manifest.env, config);
    train(&mut c, &mut envs_b, &mut rng_b, n);

    assert_eq!(c.updates(), a.updates());
    assert_eq!(c.adam_steps(), a.adam_steps());
    let (wa, wc) = (a.export_weights(), c.export_weights());
    assert!(
        wa.iter().zip(&wc).all(|(x, y)| x.to_bits() == y.to_bits()),
        "weights differ after resume"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_update_stopped_part_way_is_undone_and_the_next_one_is_the_uninterrupted_update() {
    tch::set_num_threads(1);
    let config = Config::default();
    let run = |stop_at: Option<usize>| {
        let mut agent = Agent::new(&config, small()).unwrap();
        let mut envs = VecEnv::new(&config, 4, 5).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
        train(&mut agent, &mut envs, &mut rng, 1);
        let rollout = collect(&agent, &mut envs, 16, &mut rng);
        let before = (agent.export_weights(), agent.adam_steps());
        if let Some(at) = stop_at {
            let asked = std::cell::Cell::new(0);
            let stopped = agent.update_unless(&rollout, &|| {
                asked.set(asked.get() + 1);
                asked.get() > at
            });
            assert!(stopped.is_none(), "the stop was not obeyed");
            assert_eq!(asked.get(), at + 1, "asked once before each step");
            assert_eq!(agent.updates(), 1);
            assert_eq!(agent.adam_steps(), before.1, "Adam's steps undone");
            assert!(
                bits_equal(&agent.export_weights(), &before.0),
                "the parameters are not as before the abandoned update"
            );
        }
        // 64 rows × 3 reuses / 32 = 6 steps: the abandoned update had taken some.
        let stats = agent.update(&rollout);
        assert_eq!(stats.steps, 6);
        (agent.export_weights(), agent.adam_steps(), stats)
    };
    let (straight, steps, stats) = run(None);
    for at in [0, 2, 5] {
        let (after, after_steps, after_stats) = run(Some(at));
        assert_eq!(after_steps, steps);
        // The moments and the shuffling RNG are restored too, or these would differ.
        assert!(bits_equal(&after, &straight), "stopped at step {at}");
        assert_eq!(after_stats.pg_loss.to_bits(), stats.pg_loss.to_bits());
    }
}

fn bits_equal(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn truncated_corrupted_and_foreign_checkpoints_are_clear_errors() {
    tch::set_num_threads(1);
    let config = Config::default();
    let agent = Agent::new(&config, small()).unwrap();
    let dir = tmp("corrupt");
    checkpoint::save(&agent, &dir, &config, Default::default()).unwrap();
    // Saving again over it replaces it atomically.
    checkpoint::save(&agent, &dir, &config, Default::default()).unwrap();
    let mut other = Agent::new(&config, small()).unwrap();
    checkpoint::load(&mut other, &dir).unwrap();

    let tensors = dir.join("tensors.f32");
    let bytes = std::fs::read(&tensors).unwrap();
    std::fs::write(&tensors, &bytes[..bytes.len() - 8]).unwrap();
    let err = checkpoint::load(&mut other, &dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("truncated"), "{err}");

    let mut flipped = bytes.clone();
    flipped[1000] ^= 0x40;
    std::fs::write(&tensors, &flipped).unwrap();
    let err = checkpoint::load(&mut other, &dir).unwrap_err();
    assert!(err.to_string().contains("checksum"), "{err}");

    std::fs::write(&tensors, &bytes).unwrap();
    let mut hppo = Agent::new(
        &config,
        MahppoConfig {
            algo: Algo::Hppo,
            ..small()
        },
    )
    .unwrap();
    let err = checkpoint::load(&mut hppo, &dir).unwrap_err();
    assert!(matches!(err, CheckpointError::Incompatible { .. }), "{err}");

    std::fs::write(dir.join("checkpoint.json"), "{ not json").unwrap();
    let err = checkpoint::load(&mut other, &dir).unwrap_err();
    assert!(err.to_string().contains("checkpoint.json"), "{err}");
    let err = checkpoint::load(&mut other, &dir.join("missing")).unwrap_err();
    assert!(matches!(err, CheckpointError::Io { .. }), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_checkpoint_from_before_the_acceleration_reading_reads_as_tangential() {
    tch::set_num_threads(1);
    let config = Config::default();
    assert_eq!(
        config.acceleration_energy,
        swarm_env::AccelerationEnergy::Full
    );
    let agent = Agent::new(&config, small()).unwrap();
    let dir = tmp("legacy-energy");
    checkpoint::save(&agent, &dir, &config, serde_json::Map::new()).unwrap();
    let fresh = checkpoint::read_manifest(&dir).unwrap();
    assert_eq!(
        fresh.env.acceleration_energy,
        swarm_env::AccelerationEnergy::Full
    );

    // Drop the field, as a manifest written before it existed looks.
    let path = dir.join("checkpoint.json");
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let env = value["env"].as_object_mut().unwrap();
    assert!(env.remove("acceleration_energy").is_some());
    std::fs::write(&path, serde_json::to_string(&value).unwrap()).unwrap();
    let legacy = checkpoint::read_manifest(&dir).unwrap();
    assert_eq!(
        legacy.env.acceleration_energy,
        swarm_env::AccelerationEnergy::Tangential
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A checkpoint that does not fit on the disk fails as an I/O error, leaves no temporary
/// directory (before: its hidden `.update-*.tmp-*` kept the disk full) and the previous
/// checkpoint still loads. Needs root for a small tmpfs; skipped with a message otherwise (a
/// failure under `CI=true`).
#[test]
fn a_checkpoint_on_a_full_disk_leaves_no_temporary_and_the_previous_one_loads() {
    let disk = tmp("full-disk");
    std::fs::create_dir_all(&disk).unwrap();
    let mount = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=6m", "tmpfs"])
        .arg(&disk)
        .output();
    match &mount {
        Ok(out) if out.status.success() => {}
        failed => {
            // Off CI a skip, saying so; under CI=true (root, mount there) a failure.
            let why = match failed {
                Ok(out) => String::from_utf8_lossy(&out.stderr).trim().to_string(),
                Err(e) => e.to_string(),
            };
            let ci = std::env::var("CI").is_ok_and(|v| v == "true");
            assert!(
                !ci,
                "CI=true, but cannot mount a 6 MB tmpfs (needs root and mount): {why}"
            );
            // Straight to stderr, past the test harness's capture, so the skip shows.
            use std::io::Write as _;
            let _ = writeln!(
                std::io::stderr(),
                "skipped (not on CI): cannot mount a tmpfs here (needs root): {why}"
            );
            return;
        }
    }
    let config = Config::default();
    // The paper's networks: about 3.7 MB of tensors (parameters and Adam moments).
    let agent = Agent::new(&config, MahppoConfig::default()).unwrap();
    let ckpts = disk.join("checkpoints");
    let first = ckpts.join("update-000001");
    checkpoint::save(&agent, &first, &config, Default::default()).unwrap();
    let second = checkpoint::save(
        &agent,
        &ckpts.join("update-000002"),
        &config,
        Default::default(),
    );
    let left: Vec<String> = std::fs::read_dir(&ckpts)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let mut fresh = Agent::new(&config, MahppoConfig::default()).unwrap();
    let loaded = checkpoint::load(&mut fresh, &first);
    let _ = std::process::Command::new("umount").arg(&disk).status();
    let _ = std::fs::remove_dir_all(&disk);
    assert!(
        matches!(second, Err(CheckpointError::Io { .. })),
        "{second:?}"
    );
    assert_eq!(left, ["update-000001"], "left behind: {left:?}");
    loaded.unwrap();
    assert_eq!(fresh.export_weights(), agent.export_weights());
}
