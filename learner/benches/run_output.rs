//! What the run directory costs per update, with and without TensorBoard: one metrics row and
//! the paper's 32 episodes per update (M̄ = 2048 transitions of 64-slot episodes), written as
//! the learner writes them after each update. The update itself takes about 1 s.

use criterion::{criterion_group, criterion_main, Criterion};
use learner::gather::GatheredEpisode;
use learner::output::{MetricsRow, RunDir};
use trajectory::EpisodeRecord;

fn row(update: u64) -> MetricsRow {
    MetricsRow {
        update,
        policy_version: update - 1,
        env_steps: update * 2048,
        episodes: update * 32,
        mean_return: 3.5 + update as f64 * 1e-3,
        mean_final_fairness: 0.86,
        mean_energy_kj: 12.9,
        mean_fairness: 0.78,
        mean_altitude_m: 61.2,
        mean_speed_mps: 9.1,
        idle_fraction: 0.18,
        unserved_users: 0.0,
        stats: Default::default(),
        learning_rate: 3e-4,
        policy_lag: [0.0; 3],
        samples_per_s: 4100.0,
        gather_s: 0.5,
        update_s: 1.0,
        wall_s: update as f64 * 1.5,
        actors: 2,
        train_s: update as f64 * 1.5,
        eval: None,
    }
}

fn episodes() -> Vec<GatheredEpisode> {
    (0..32)
        .map(|i| GatheredEpisode {
            actor_id: i % 2,
            policy_version: 0,
            record: EpisodeRecord {
                env_id: i % 4,
                episode: u64::from(i),
                metrics: Default::default(),
            },
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("run_output_per_update");
    for tensorboard in [false, true] {
        let dir = std::env::temp_dir().join(format!(
            "swarmrl-bench-output-{tensorboard}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let mut run = RunDir::open(&dir, "[env]\n", 1, 0, tensorboard).unwrap();
        let eps = episodes();
        let mut update = 0u64;
        let name = if tensorboard {
            "csv+tensorboard"
        } else {
            "csv"
        };
        group.bench_function(name, |b| {
            b.iter(|| {
                update += 1;
                run.write_episodes(update * 32, update, &eps).unwrap();
                run.write_metrics(&row(update)).unwrap();
            })
        });
        drop(run);
        let _ = std::fs::remove_dir_all(&dir);
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
