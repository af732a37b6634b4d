//! Cost at scale (issue 41, part 4): for the paper's networks (`deploy/default.toml`),
//! `deploy/fast.toml` and `deploy/entity.toml`, each layered with every scenario of
//! `deploy/scale/` (m3, m10, m30, m64, dense) as the learner layers `--config` files:
//!
//! * `env/<config>/<scenario>` — one slot of 8 envs stepped with the random policy's actions
//!   (drawn up front): elem/s are env slots/s; times M, agent-steps/s (UAV decisions per
//!   second). The observation layout is the configuration's (`observation_extras`).
//! * `act/<config>/<scenario>` — one slot of 8 envs as an actor steps it: the policy's forward
//!   pass and sampling on their observations, then the env step; elem/s are act slots/s.
//! * `update/<config>/<scenario>` — one whole update (the value pass over the buffer, then
//!   ⌊K̄·M̄/B⌋ minibatch steps) on 2 threads, of a buffer the policy collected from 8 envs.
//!
//! An update whose first run takes longer than `SWARMRL_SCALE_MAX_UPDATE_S` (default 3 s) is
//! not sampled by criterion (10 samples would be minutes); that first timed update is what
//! `target/criterion/scale.json` records for it, marked `"samples": 1`.
//! That file also holds, for every case, the parameter count, the bytes of one step of an
//! actor's envs in a fragment (what the transition store grows by per slot) and the bench
//! process's peak resident memory while the case built its agent, collected its
//! buffer and ran its updates (`VmHWM`, reset before each case through
//! `/proc/self/clear_refs`): the learner's memory, less its fragment buffers.
//! It also records the cores the timed update kept busy (CPU time over wall time: 2 where
//! it is compute-bound on its 2 threads, towards 1 where it is serial).
//! `deploy/scale-cost.sh` runs this bench and writes docs/results/scale/cost.json from it.
//!
//! `SWARMRL_SCALE_CASES=entity/m64,fast/m3` limits the cases (by `config/scenario`);
//! `SWARMRL_SCALE_CONFIGS=name=FILE,...` measures these learning configurations instead of the
//! three (a FILE relative to `deploy/`, or absolute), e.g. an A/B of one option.

use std::time::{Duration, Instant};

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use swarm_env::{JointAction, Policy, RandomPolicy, VecEnv};

use mahppo::ppo::{collect, Agent};
use trajectory::Batch;

mod bench_record;

/// The learning configurations measured, by name.
const CONFIGS: [(&str, &str); 3] = [
    ("paper", "default.toml"),
    ("fast", "fast.toml"),
    ("entity", "entity.toml"),
];

/// The scenarios of `deploy/scale/`, smallest first.
const SCENARIOS: [&str; 5] = ["m3", "m10", "m30", "m64", "dense"];

/// Envs per actor in every case: what the learner's actors step (run.envs_per_actor · 2).
const ENVS: usize = 8;

/// The learning configurations to measure: `SWARMRL_SCALE_CONFIGS` if set, else [`CONFIGS`].
fn configs() -> Vec<(String, String)> {
    match std::env::var("SWARMRL_SCALE_CONFIGS") {
        Ok(list) => {
            list.split(',')
                .map(|entry| {
                    let (name, file) = entry.trim().split_once('=').unwrap_or_else(|| {
                        panic!("SWARMRL_SCALE_CONFIGS: {entry:?} is not name=FILE")
                    });
                    (name.to_owned(), file.to_owned())
                })
                .collect()
        }
        Err(_) => CONFIGS
            .iter()
            .map(|&(name, file)| (name.to_owned(), file.to_owned()))
            .collect(),
    }
}

fn read(config: &str, scenario: &str) -> run_config::RunConfig {
    let files = [
        bench_record::deploy_dir().join(config),
        bench_record::deploy_dir()
            .join("scale")
            .join(format!("{scenario}.toml")),
    ];
    run_config::RunConfig::from_files(&files).expect("a deploy file and a scenario")
}

/// Whether criterion was asked to measure (`cargo bench` passes `--bench`); without it
/// (`cargo test --benches`, the tests' smoke run) every benchmark runs once, untimed.
fn measuring() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Whether to run `case`: those of `SWARMRL_SCALE_CASES` if set; otherwise all of them when
/// measuring, and the m3 ones in a smoke run (the large updates would take the tests minutes).
fn selected(case: &str) -> bool {
    match std::env::var("SWARMRL_SCALE_CASES") {
        Ok(list) => list.split(',').any(|c| c.trim() == case),
        Err(_) => measuring() || case.ends_with("/m3"),
    }
}

fn max_sampled_update() -> Duration {
    let seconds = std::env::var("SWARMRL_SCALE_MAX_UPDATE_S")
        .ok()
        .map(|s| {
            s.parse::<f64>()
                .unwrap_or_else(|e| panic!("SWARMRL_SCALE_MAX_UPDATE_S={s:?}: {e}"))
        })
        .unwrap_or(3.0);
    Duration::from_secs_f64(seconds)
}

/// A field of `/proc/self/status` in bytes (`VmHWM`, `VmRSS`), where Linux has it.
fn status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// Returns freed memory to the system and resets `VmHWM` to the current resident set
/// (Linux ≥ 4.0), so each case's peak is its own; returns that resident set.
fn reset_peak_memory() -> Option<u64> {
    // SAFETY: malloc_trim only releases the allocator's free memory.
    unsafe { libc::malloc_trim(0) };
    let _ = std::fs::write("/proc/self/clear_refs", "5");
    status_bytes("VmRSS:")
}

/// This process's CPU time so far (user + system, every thread), in seconds.
fn cpu_s() -> f64 {
    // SAFETY: getrusage writes into the zeroed struct we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(usage.ru_utime) + s(usage.ru_stime)
}

/// The machine's CPU time so far, all cores, from /proc/stat: (stolen by the hypervisor,
/// in total), in clock ticks. A virtual machine whose host is busy runs slower by the stolen
/// share, so each case records it beside its times.
fn cpu_ticks() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: Vec<u64> = stat
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .map(|t| t.parse().ok())
        .collect::<Option<_>>()?;
    // user nice system idle iowait irq softirq steal ...; guest time is inside user.
    Some((*ticks.get(7)?, ticks.iter().take(8).sum()))
}

/// The stolen share of the machine's CPU time since `start` (from [`cpu_ticks`]).
fn steal_since(start: Option<(u64, u64)>) -> Option<f64> {
    let ((s0, t0), (s1, t1)) = (start?, cpu_ticks()?);
    (t1 > t0).then(|| (s1 - s0) as f64 / (t1 - t0) as f64)
}

/// One slot's actions for every env, an episode of them, from the random policy.
fn random_actions(env: &swarm_env::Config, envs: &mut VecEnv) -> Vec<Vec<JointAction>> {
    let mut policies: Vec<RandomPolicy> = (0..ENVS)
        .map(|e| RandomPolicy::new(env, e as u64))
        .collect();
    let mut slots = Vec::new();
    for _ in 0..env.slots_per_episode {
        let mut actions = vec![JointAction::idle(env); ENVS];
        for (e, (policy, action)) in policies.iter_mut().zip(&mut actions).enumerate() {
            policy.act(envs.observation(e), action);
        }
        envs.step(&actions)
            .expect("the random policy's actions are valid");
        slots.push(actions);
    }
    slots
}

fn env_slots(c: &mut Criterion, name: &str, env: &swarm_env::Config) {
    let mut envs = VecEnv::new(env, ENVS, 0).unwrap();
    let slots = random_actions(env, &mut envs);
    let mut envs = VecEnv::new(env, ENVS, 0).unwrap();
    let mut group = c.benchmark_group("env");
    group.throughput(Throughput::Elements(ENVS as u64));
    let mut t = 0;
    group.bench_function(name, |b| {
        b.iter(|| {
            // Episodes end on the same slot in every env; the VecEnv resets them.
            envs.step(black_box(&slots[t])).unwrap();
            t = (t + 1) % slots.len();
        })
    });
    group.finish();
}

fn act_slots(c: &mut Criterion, name: &str, agent: &Agent, env: &swarm_env::Config) {
    let mut envs = VecEnv::new(env, ENVS, 0).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    let mut batch = Batch::with_capacity(agent.dims(), ENVS, 1);
    let mut group = c.benchmark_group("act");
    group.throughput(Throughput::Elements(ENVS as u64));
    group.bench_function(name, |b| {
        b.iter(|| mahppo::ppo::collect_batch(agent, &mut envs, 1, &mut rng, &mut batch).unwrap())
    });
    group.finish();
}

fn scale(c: &mut Criterion) {
    mahppo::runtime::configure(2);
    let cap = max_sampled_update();
    let mut record = serde_json::Map::new();
    for (config_name, file) in configs() {
        for scenario in SCENARIOS {
            let name = format!("{config_name}/{scenario}");
            if !selected(&name) {
                continue;
            }
            let mut config = read(&file, scenario);
            if !measuring() {
                // The smoke run: one minibatch step on one minibatch, the code paths only.
                config.mahppo.buffer_size = config.mahppo.minibatch_size.max(ENVS);
                config.mahppo.reuse = 1;
            }
            let env = &config.env;
            let ticks_at_start = cpu_ticks();
            env_slots(c, &name, env);
            let rss_at_start = reset_peak_memory();
            let mut agent = Agent::new(env, config.mahppo.clone()).unwrap();
            act_slots(c, &name, &agent, env);
            let mut envs = VecEnv::new(env, ENVS, 0).unwrap();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(0);
            let rollout = collect(
                &agent,
                &mut envs,
                config.mahppo.buffer_size / ENVS,
                &mut rng,
            );
            // The first update, timed: libtorch's first allocations are in it, which is
            // noise beside an update long enough not to be sampled (the rest are sampled).
            let (start, cpu_start) = (Instant::now(), cpu_s());
            agent.update(&rollout);
            let once = start.elapsed();
            // 2 on 2 threads when the update is compute-bound; towards 1 where it is serial.
            let cores_busy = (cpu_s() - cpu_start) / once.as_secs_f64();
            let sampled = once <= cap;
            if sampled {
                let mut group = c.benchmark_group("update");
                group.sample_size(10);
                group.bench_function(BenchmarkId::from_parameter(&name), |b| {
                    b.iter(|| agent.update(&rollout))
                });
                group.finish();
            } else {
                eprintln!(
                    "update/{name}: {:.1} s, over {:.0} s: one timed update, not sampled",
                    once.as_secs_f64(),
                    cap.as_secs_f64()
                );
            }
            record.insert(
                name.clone(),
                serde_json::json!({
                    "config": &file,
                    "scenario": scenario,
                    "num_uavs": env.num_uavs,
                    "num_users": env.num_users,
                    "num_subcarriers": env.num_subcarriers,
                    "parameters": agent.export_weights().len(),
                    "observation_len": agent.dims().observation_len,
                    "envs_per_actor": config.run.envs_per_actor,
                    "fragment_bytes_per_step": config.fragment_bytes(1),
                    "buffer_size": config.mahppo.buffer_size,
                    "minibatch_steps": config.mahppo.reuse * config.mahppo.buffer_size
                        / config.mahppo.minibatch_size,
                    "micro_batch_rows": config.mahppo.micro_batch_rows(
                        config.mahppo.minibatch_size,
                        env.num_uavs * env.num_users,
                    ),
                    "update_s_once": once.as_secs_f64(),
                    "update_cores_busy": cores_busy,
                    "samples": if sampled { 10 } else { 1 },
                    "rss_at_start_bytes": rss_at_start,
                    "peak_rss_bytes": status_bytes("VmHWM:"),
                    "cpu_steal_fraction": steal_since(ticks_at_start),
                }),
            );
        }
    }
    if !measuring() {
        return;
    }
    bench_record::write_beside_criterion("scale.json", serde_json::Value::Object(record));
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = scale
}
criterion_main!(benches);

/// The learner's allocator (learner/src/lib.rs), so the updates here cost what they cost there.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;
