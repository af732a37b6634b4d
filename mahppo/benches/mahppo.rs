//! Update and inference speed of the paper-sized networks (3 actors + critic, ~311k
//! parameters), against the PyTorch yardstick.
//!
//! `cargo bench -p mahppo --bench mahppo`
//!
//! * `update/minibatch_step/{1,2}_threads` — one B = 256 minibatch step (forward, loss,
//!   backward, clip, Adam);
//! * `update/full_buffer/{1,2}_threads` — a whole update on M̄ = 2048 transitions (160
//!   minibatch steps);
//! * `act/batch_{1,8,32}` — sampling joint actions for 1, 8, 32 observations.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::{Config, VecEnv};

use mahppo::config::MahppoConfig;
use mahppo::ppo::{collect, Agent};

fn update(c: &mut Criterion) {
    let config = Config::default();
    let mut group = c.benchmark_group("update");
    group.sample_size(10);
    for threads in [1, 2] {
        mahppo::runtime::configure(threads);
        // reuse 1 and one minibatch: a single minibatch step per `update` call.
        let agent_config = MahppoConfig {
            buffer_size: 256,
            minibatch_size: 256,
            reuse: 1,
            ..MahppoConfig::default()
        };
        let mut agent = Agent::new(&config, agent_config).unwrap();
        let mut envs = VecEnv::new(&config, 8, 0).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let rollout = collect(&agent, &mut envs, 32, &mut rng);
        group.throughput(Throughput::Elements(1));
        group.bench_function(
            BenchmarkId::new("minibatch_step", format!("{threads}_threads")),
            |b| b.iter(|| agent.update(&rollout)),
        );
    }
    for threads in [1, 2] {
        mahppo::runtime::configure(threads);
        let mut agent = Agent::new(&config, MahppoConfig::default()).unwrap();
        let mut envs = VecEnv::new(&config, 8, 0).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let rollout = collect(&agent, &mut envs, 256, &mut rng);
        group.throughput(Throughput::Elements(rollout.len() as u64));
        group.bench_function(
            BenchmarkId::new("full_buffer", format!("2048_transitions_{threads}_threads")),
            |b| b.iter(|| agent.update(&rollout)),
        );
    }
    group.finish();
}

fn act(c: &mut Criterion) {
    mahppo::runtime::configure(1);
    let config = Config::default();
    let agent = Agent::new(&config, MahppoConfig::default()).unwrap();
    let mut group = c.benchmark_group("act");
    for batch in [1usize, 8, 32] {
        let mut envs = VecEnv::new(&config, batch, 1).unwrap();
        let obs = envs.gather_observations().to_vec();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        group.throughput(Throughput::Elements(batch as u64));
        group.bench_function(BenchmarkId::new("batch", batch), |b| {
            b.iter(|| agent.act(&obs, false, &mut rng))
        });
    }
    group.finish();
}

criterion_group!(benches, update, act);
criterion_main!(benches);
