//! End-to-end sampling throughput: env slots per second into the learner, with 1 and 2 actor
//! threads over the in-process transport, the paper's scenario and M̄ = 2048. The algorithm is
//! Exploration (no gradient step), so the time is publish → step → fragments → gather → buffer.
//! (The iceoryx2 figures between processes come from a run's metrics.csv: `samples_per_s`.)

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use learner::train::Progress;
use learner::TrainOptions;
use protocol::transport::inproc::InProcessHub;
use run_config::RunConfig;

const ROUNDS: usize = 4;

/// Runs ROUNDS rounds of 2048 slots with `actors` actor threads; returns slots and the time.
fn rounds(actors: u32) -> (u64, Duration) {
    let mut config = RunConfig::default();
    config.mahppo.algo = mahppo::Algo::Exploration;
    // 34 episodes (of 60 slots) finish per 2048-slot round with 8 envs.
    config.mahppo.episodes = 34 * ROUNDS - 10;
    config.run.envs_per_actor = 8 / actors as usize;
    config.run.min_actors = actors as usize;
    let hub = InProcessHub::new();
    let stop = Arc::new(AtomicBool::new(false));
    let threads: Vec<_> = (0..actors)
        .map(|id| {
            let mut port = hub.actor();
            let (config, stop) = (config.clone(), Arc::clone(&stop));
            std::thread::spawn(move || {
                let s = actor::ActorSettings::from_config(&config, id);
                actor::run(&mut port, &config, &s, &stop).unwrap();
            })
        })
        .collect();
    let out = std::env::temp_dir().join(format!("swarmrl-bench-e2e-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let opts = TrainOptions {
        config,
        out_dir: out.clone(),
        resume: None,
        learner_epoch: 1,
        service: "bench".into(),
        stop,
        progress: Progress::Log,
        run_lock: None,
        tensorboard: true,
        fault: None,
    };
    let mut gather = Duration::ZERO;
    let learner_hub = hub.clone();
    let start = Instant::now();
    let summary = learner::train(opts, move || Ok(learner_hub.learner()), &mut |r| {
        gather += Duration::from_secs_f64(r.row.gather_s)
    })
    .unwrap();
    let _ = start;
    for t in threads {
        t.join().unwrap();
    }
    let _ = std::fs::remove_dir_all(&out);
    (summary.env_steps, gather)
}

fn end_to_end(c: &mut Criterion) {
    mahppo::runtime::configure(1);
    let mut group = c.benchmark_group("end_to_end_sampling");
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(100));
    group.measurement_time(Duration::from_secs(5));
    for actors in [1u32, 2] {
        let (slots, _) = rounds(actors);
        group.throughput(Throughput::Elements(slots));
        group.bench_function(format!("{actors}_actor_threads"), |b| {
            // Time only the rounds (gathering), not process-level setup.
            b.iter_custom(|iters| (0..iters).map(|_| rounds(actors).1).sum())
        });
    }
    group.finish();
}

criterion_group!(benches, end_to_end);
criterion_main!(benches);
