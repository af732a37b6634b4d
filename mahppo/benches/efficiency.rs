//! The update's efficiency (issue 33): FLOP per update counted from the layer shapes
//! ([`mahppo::network::multiply_adds_per_observation`]), the rate an update achieves, and the
//! machine's own peak measured in the same run (a large libtorch `matmul` on the same
//! threads), for the paper's configuration (`deploy/default.toml`), `deploy/toward.toml` and
//! `deploy/fast.toml`.
//!
//! `cargo bench -p mahppo --bench efficiency`; the counted FLOP also go to
//! `target/criterion/efficiency-flop.json`, beside criterion's estimates (what
//! docs/results/fast.md quotes, from its committed copy in docs/results/fast/bench/).
//!
//! Every benchmark's throughput is in FLOP, so criterion's "elem/s" reads as FLOP/s:
//! * `update/<config>` — a whole update (⌊K̄·M̄/B⌋ minibatch steps) on 2 threads, counted as
//!   3 forward passes (forward + backward) of B observations per step; the value pass over
//!   the buffer and the elementwise ops are not counted;
//! * `peak/matmul_<n>/<threads>` — one n × n × n `f32` matmul, 2n³ FLOP.

mod bench_record;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::VecEnv;

use mahppo::ppo::{collect, Agent};

/// The side of the square `f32` matmul that measures the machine's peak.
const MATMUL_N: i64 = 1024;

/// The deploy files measured, by name.
const CONFIGS: [(&str, &str); 3] = [
    ("paper", "default.toml"),
    ("toward", "toward.toml"),
    ("fast", "fast.toml"),
];

fn read(file: &str) -> run_config::RunConfig {
    run_config::RunConfig::from_file(&bench_record::deploy_dir().join(file)).expect("a deploy file")
}

/// FLOP of one update of `agent`, counted from its layer shapes.
fn update_flop(agent: &Agent, config: &mahppo::MahppoConfig) -> f64 {
    let dims = agent.dims();
    let macs = mahppo::network::multiply_adds_per_observation(
        agent.weights_layout(),
        dims.num_uavs as i64,
        dims.num_users as i64,
    );
    let steps = (config.reuse * config.buffer_size / config.minibatch_size) as f64;
    3.0 * 2.0 * macs * config.minibatch_size as f64 * steps
}

fn update(c: &mut Criterion) {
    let mut group = c.benchmark_group("update");
    group.sample_size(10);
    mahppo::runtime::configure(2);
    let mut counted = serde_json::Map::new();
    for (name, file) in CONFIGS {
        let config = read(file);
        let mut agent = Agent::new(&config.env, config.mahppo.clone()).unwrap();
        let flop = update_flop(&agent, &config.mahppo);
        eprintln!(
            "{name}: {:.2} GFLOP per update ({} minibatch steps of B = {})",
            flop / 1e9,
            config.mahppo.reuse * config.mahppo.buffer_size / config.mahppo.minibatch_size,
            config.mahppo.minibatch_size
        );
        counted.insert(
            name.to_string(),
            serde_json::json!({
                "gflop_per_update": flop / 1e9,
                "minibatch_steps": config.mahppo.reuse * config.mahppo.buffer_size
                    / config.mahppo.minibatch_size,
                "minibatch_size": config.mahppo.minibatch_size,
                "buffer_size": config.mahppo.buffer_size,
            }),
        );
        // M̄ transitions from 8 envs, as the actors collect them.
        let envs_count = 8;
        let mut envs = VecEnv::new(&config.env, envs_count, 0).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
        let rollout = collect(
            &agent,
            &mut envs,
            config.mahppo.buffer_size / envs_count,
            &mut rng,
        );
        group.throughput(Throughput::Elements(flop as u64));
        group.bench_function(BenchmarkId::new(name, "2_threads"), |b| {
            b.iter(|| agent.update(&rollout))
        });
    }
    group.finish();
    counted.insert(
        "matmul".to_string(),
        serde_json::json!({ "n": MATMUL_N, "gflop": 2.0 * (MATMUL_N as f64).powi(3) / 1e9 }),
    );
    // Beside criterion's estimates, so a results page can quote both from files.
    bench_record::write_beside_criterion(
        "efficiency-flop.json",
        serde_json::Value::Object(counted),
    );
}

fn peak(c: &mut Criterion) {
    let mut group = c.benchmark_group("peak");
    group.sample_size(20);
    let n = MATMUL_N;
    let a = tch::Tensor::randn([n, n], (tch::Kind::Float, tch::Device::Cpu));
    let b = tch::Tensor::randn([n, n], (tch::Kind::Float, tch::Device::Cpu));
    for threads in [1, 2] {
        mahppo::runtime::configure(threads);
        group.throughput(Throughput::Elements(2 * (n * n * n) as u64));
        group.bench_function(
            BenchmarkId::new(format!("matmul_{n}"), format!("{threads}_threads")),
            |bench| bench.iter(|| a.matmul(&b)),
        );
    }
    group.finish();
}

criterion_group!(benches, peak, update);
criterion_main!(benches);
