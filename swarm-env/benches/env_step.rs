//! Environment stepping speed (issue targets: ≥ 300,000 slots/s for the default scenario on one
//! core, no allocation per step).
//!
//! `cargo bench -p swarm-env --bench env_step`. Actions are drawn by the random policy up front
//! (one episode's worth, replayed), so the figures are the environment's cost alone.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use swarm_env::{Config, JointAction, Policy, RandomPolicy, SwarmEnv, VecEnv};

fn episode_of_actions(config: &Config, seed: u64) -> Vec<JointAction> {
    let mut env = SwarmEnv::new(config.clone()).unwrap();
    let mut policy = RandomPolicy::new(config, seed);
    let mut action = JointAction::idle(config);
    let mut actions = Vec::new();
    let mut obs = env.reset(seed).to_vec();
    for _ in 0..config.slots_per_episode {
        policy.act(&obs, &mut action);
        obs.copy_from_slice(env.step(&action).unwrap().observation);
        actions.push(action.clone());
    }
    actions
}

fn bench_single(c: &mut Criterion, name: &str, config: Config) {
    let actions = episode_of_actions(&config, 1);
    let mut env = SwarmEnv::new(config).unwrap();
    let mut group = c.benchmark_group(name);
    group.throughput(Throughput::Elements(1));
    let mut t = 0usize;
    let mut seed = 0;
    group.bench_function("slot", |b| {
        b.iter(|| {
            let done = env.step(black_box(&actions[t])).unwrap().done;
            t += 1;
            if done {
                t = 0;
                seed += 1;
                env.reset(seed);
            }
        })
    });
    group.finish();
}

fn env_step(c: &mut Criterion) {
    bench_single(c, "env_step", Config::default());
}

fn env_step_large(c: &mut Criterion) {
    bench_single(c, "env_step_large", Config::with_counts(10, 100, 10));
    // How the cost grows with M·K (and N = M).
    let mut group = c.benchmark_group("env_step_scaling");
    for (m, k) in [(3, 9), (5, 25), (10, 50), (10, 100), (20, 200)] {
        let config = Config::with_counts(m, k, m);
        let actions = episode_of_actions(&config, 2);
        let mut env = SwarmEnv::new(config).unwrap();
        group.throughput(Throughput::Elements(1));
        let mut t = 0usize;
        group.bench_with_input(BenchmarkId::new("m_times_k", m * k), &(), |b, _| {
            b.iter(|| {
                if env.step(&actions[t]).unwrap().done {
                    env.reset(t as u64);
                }
                t = (t + 1) % actions.len();
            })
        });
    }
    group.finish();
}

fn vec_env_step(c: &mut Criterion) {
    let config = Config::default();
    let num_envs = 64;
    let episode = episode_of_actions(&config, 3);
    let mut vec_env = VecEnv::new(&config, num_envs, 0).unwrap();
    let mut group = c.benchmark_group("vec_env_step");
    group.throughput(Throughput::Elements(num_envs as u64));
    let batches: Vec<Vec<JointAction>> =
        episode.iter().map(|a| vec![a.clone(); num_envs]).collect();
    let mut t = 0usize;
    group.bench_function("64_envs", |b| {
        b.iter(|| {
            vec_env.step(black_box(&batches[t])).unwrap();
            t = (t + 1) % batches.len();
        })
    });
    group.finish();
}

criterion_group!(benches, env_step, vec_env_step, env_step_large);
criterion_main!(benches);
