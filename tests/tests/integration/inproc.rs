//! The whole loop in one process over the in-process transport: a learner and two actor
//! threads, a small configuration (M̄ = 256, B = 64, 32-slot episodes), three updates.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::thread;

use learner::train::Progress;
use learner::{Exit, Fault, TrainOptions, TrainSummary, UpdateRecord};
use mahppo::ppo::Agent;
use protocol::transport::inproc::InProcessHub;
use run_config::RunConfig;

fn small_config(episodes: usize) -> RunConfig {
    let mut c = RunConfig::default();
    c.env.slots_per_episode = 32;
    c.mahppo.buffer_size = 256;
    c.mahppo.minibatch_size = 64;
    c.mahppo.reuse = 4;
    c.mahppo.episodes = episodes;
    c.mahppo.seed = 11;
    c.run.envs_per_actor = 2;
    c.run.fragment_steps = Some(16);
    c.run.min_actors = 2;
    c.run.checkpoint_every = 3;
    c.run.heartbeat_ms = 100;
    c.run.actor_timeout_s = 20.0;
    c
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("swarmrl-inproc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Runs a learner and two actor threads to the end; returns the summary and every update.
fn run(config: &RunConfig, out: &Path, resume: Option<&Path>) -> (TrainSummary, Vec<UpdateRecord>) {
    let (summary, records) = run_with(config, out, resume, None);
    (summary.expect("training runs"), records)
}

/// [`run`] with a fault injected, if given.
fn run_with(
    config: &RunConfig,
    out: &Path,
    resume: Option<&Path>,
    fault: Option<Fault>,
) -> (
    Result<TrainSummary, learner::LearnerError>,
    Vec<UpdateRecord>,
) {
    tch::set_num_threads(1);
    let hub = InProcessHub::new();
    // The learner's and the actors' own: an interrupt of the learner alone (the actors end
    // on its shutdown message).
    let stop = Arc::new(AtomicBool::new(false));
    let actors_stop = Arc::new(AtomicBool::new(false));
    let actors: Vec<_> = (0..2u32)
        .map(|id| {
            let mut port = hub.actor();
            let config = config.clone();
            let stop = Arc::clone(&actors_stop);
            thread::spawn(move || {
                let settings = actor::ActorSettings::from_config(&config, id);
                actor::run(&mut port, &config, &settings, &stop).expect("actor runs")
            })
        })
        .collect();
    let opts = TrainOptions {
        config: config.clone(),
        out_dir: out.to_path_buf(),
        resume: resume.map(Path::to_path_buf),
        learner_epoch: rand_epoch(),
        service: "inproc".into(),
        stop,
        progress: Progress::Log,
        run_lock: None,
        tensorboard: true,
        fault,
    };
    let learner_hub = hub.clone();
    let mut records = Vec::new();
    let summary = learner::train(opts, move || Ok(learner_hub.learner()), &mut |r| {
        records.push(r.clone())
    });
    for a in actors {
        let s = a.join().expect("actor thread");
        assert!(matches!(s.exit, actor::Exit::Shutdown(_)), "{s:?}");
        assert_eq!(s.fragments_dropped, 0);
    }
    (summary, records)
}

fn rand_epoch() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn final_weights(config: &RunConfig, checkpoint: &Path) -> Vec<f32> {
    let mut agent = Agent::new(&config.env, config.mahppo.clone()).unwrap();
    mahppo::checkpoint::load(&mut agent, checkpoint).unwrap();
    agent.export_weights()
}

/// Every scalar of the run's TensorBoard event files: tag → (step, value) in file order, and
/// how many event files there are.
fn tb_scalars(run: &Path) -> (std::collections::BTreeMap<String, Vec<(i64, f32)>>, usize) {
    use learner::tensorboard::{read_events, Value, What};
    let mut files: Vec<PathBuf> = std::fs::read_dir(run.join("tb"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let mut scalars = std::collections::BTreeMap::<String, Vec<(i64, f32)>>::new();
    for f in &files {
        for event in read_events(f).unwrap() {
            if let Some(What::Summary(s)) = event.what {
                for v in s.value {
                    if let Some(Value::SimpleValue(x)) = v.value {
                        scalars.entry(v.tag).or_default().push((event.step, x));
                    }
                }
            }
        }
    }
    (scalars, files.len())
}

/// The run's TensorBoard scalars are metrics.csv's and episodes.csv's, each step once.
fn assert_tensorboard_matches_csv(run: &Path) {
    let (scalars, files) = tb_scalars(run);
    assert_eq!(files, 1, "one event file");
    let text = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let rows = csv_rows(&run.join("metrics.csv"));
    let steps: Vec<i64> = rows.iter().map(|r| r[2].parse().unwrap()).collect();
    assert_eq!(header[2], "env_steps");
    let mut tags = 0;
    for (i, column) in header.iter().enumerate() {
        let tag = learner::tensorboard::metric_tag(column);
        // The evaluation columns of updates without an evaluation are NaN and not plotted.
        let want: Vec<(i64, f32)> = rows
            .iter()
            .zip(&steps)
            .map(|(r, &s)| (s, r[i].parse::<f64>().unwrap()))
            .filter(|(_, v)| !(column.starts_with("eval_") && v.is_nan()))
            .map(|(s, v)| (s, v as f32))
            .collect();
        if want.is_empty() {
            assert!(!scalars.contains_key(&tag), "{tag} has values");
            continue;
        }
        tags += 1;
        assert_eq!(scalars[&tag], want, "{tag} ({column})");
    }
    let episodes = csv_rows(&run.join("episodes.csv"));
    let returns: Vec<(i64, f32)> = episodes
        .iter()
        .map(|e| (e[0].parse().unwrap(), e[6].parse::<f64>().unwrap() as f32))
        .collect();
    assert_eq!(scalars["episode/return"], returns);
    assert_eq!(scalars.len(), tags + 3, "{:?}", scalars.keys());
}

/// metrics.csv's last columns: eval_return, eval_return_ci95, eval_final_fairness,
/// eval_energy_kj, eval_s.
const EVAL_COLUMNS: usize = 5;

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

#[test]
fn two_actors_and_a_learner_run_three_on_policy_updates() {
    let config = small_config(24);
    let out = scratch("three");
    let (summary, records) = run(&config, &out, None);
    assert_eq!(summary.exit, Exit::Finished);
    // 2 actors × 2 envs × 64 steps = 256 per update; 8 episodes of 32 slots per update.
    assert_eq!(summary.updates, 3);
    assert_eq!(summary.env_steps, 3 * 256);
    assert_eq!(summary.episodes, 24);
    assert_eq!(records.len(), 3);
    for (i, r) in records.iter().enumerate() {
        let v = i as u64;
        assert_eq!(r.versions, v..=v, "no republication in a fault-free run");
        assert_eq!(r.rows, 256);
        assert_eq!(
            r.used_by_version.iter().collect::<Vec<_>>(),
            vec![(&v, &256)],
            "every transition of update {} came from version {v}",
            i + 1
        );
        assert_eq!(r.episodes.len(), 8);
        assert!(r
            .episodes
            .iter()
            .all(|e| e.policy_version == v && e.record.metrics.slots == 32));
        assert!(!r.non_finite, "NaN in update {}", i + 1);
        assert!(
            r.row.stats.steps == 16 && r.row.stats.v_loss > 0.0,
            "{:?}",
            r.row.stats
        );
    }
    // The files add up: 3 metric rows, 24 episode rows whose returns average to the rows'.
    let metrics = csv_rows(&out.join("metrics.csv"));
    let episodes = csv_rows(&out.join("episodes.csv"));
    assert_eq!(metrics.len(), 3);
    assert_eq!(episodes.len(), 24);
    assert_eq!(metrics[2][2], "768", "env_steps");
    assert_eq!(metrics[2][3], "24", "episodes");
    for (u, row) in metrics.iter().enumerate() {
        let returns: Vec<f64> = episodes
            .iter()
            .filter(|e| e[1] == (u + 1).to_string())
            .map(|e| e[6].parse().unwrap())
            .collect();
        assert_eq!(returns.len(), 8);
        let mean = returns.iter().sum::<f64>() / 8.0;
        let logged: f64 = row[4].parse().unwrap();
        assert!(
            (mean - logged).abs() < 1e-9 * mean.abs().max(1.0),
            "{mean} vs {logged}"
        );
        // Every column but the evaluation's (off here).
        assert!(
            row[..row.len() - EVAL_COLUMNS]
                .iter()
                .all(|f| f != "NaN" && f != "inf"),
            "{row:?}"
        );
        assert!(row[row.len() - EVAL_COLUMNS..].iter().all(|f| f == "NaN"));
    }
    let ids: Vec<u64> = episodes.iter().map(|e| e[0].parse().unwrap()).collect();
    assert_eq!(ids, (0..24).collect::<Vec<_>>());
    assert!(out
        .join("checkpoints/update-000003/checkpoint.json")
        .is_file());
    assert_eq!(summary.checkpoint, out.join("checkpoints/update-000003"));
    assert_eq!(
        RunConfig::from_file(&out.join("config.toml")).unwrap(),
        config,
        "the resolved config is written"
    );
    // A second run of the same config into the same directory is refused.
    let again = learner::train(
        TrainOptions {
            config: config.clone(),
            out_dir: out.clone(),
            resume: None,
            learner_epoch: 1,
            service: "inproc".into(),
            stop: Arc::new(AtomicBool::new(false)),
            progress: Progress::Log,
            run_lock: None,
            tensorboard: true,
            fault: None,
        },
        || Ok(InProcessHub::new().learner()),
        &mut |_| {},
    );
    let err = again.unwrap_err().to_string();
    assert!(err.contains("already holds a run"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn three_updates_then_resume_then_three_more_equals_six_uninterrupted() {
    let straight_out = scratch("straight");
    let (straight, straight_records) = run(&small_config(48), &straight_out, None);
    assert_eq!(straight.updates, 6);

    let split_out = scratch("split");
    let (first, _) = run(&small_config(24), &split_out, None);
    assert_eq!(first.updates, 3);
    assert_tensorboard_matches_csv(&split_out);
    // An event file a crashed learner left (rows beyond the checkpoint in it): the resume
    // writes one file again from the kept rows, so no step appears twice.
    let tb = split_out.join("tb");
    let old = std::fs::read_dir(&tb)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    std::fs::copy(&old, tb.join("events.out.tfevents.1.crashed.1")).unwrap();
    let (second, second_records) = run(&small_config(48), &split_out, Some(&split_out));
    assert_eq!(second.updates, 6);
    assert_eq!(second.episodes, 48);
    assert_eq!(second.env_steps, 6 * 256);

    let a = final_weights(&small_config(48), &straight.checkpoint);
    let b = final_weights(&small_config(48), &second.checkpoint);
    assert_eq!(a.len(), b.len());
    let differing = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "weights after 6 updates differ in {differing} of {}",
        a.len()
    );
    let after_three = final_weights(&small_config(48), &first.checkpoint);
    assert_ne!(after_three, b, "updates 4–6 changed the weights");

    // The same updates happened: versions, returns and losses of updates 4–6 agree.
    for (x, y) in straight_records[3..].iter().zip(&second_records) {
        assert_eq!(x.row.update, y.row.update);
        assert_eq!(x.row.policy_version, y.row.policy_version);
        assert_eq!(x.row.mean_return.to_bits(), y.row.mean_return.to_bits());
        assert_eq!(x.row.stats, y.row.stats);
    }
    // Metrics append: one file with 6 updates and 48 episodes.
    assert_eq!(csv_rows(&split_out.join("metrics.csv")).len(), 6);
    assert_eq!(csv_rows(&split_out.join("episodes.csv")).len(), 48);
    assert_tensorboard_matches_csv(&split_out);
    // And the resumed run's curves are the uninterrupted run's (timings aside).
    let (straight_tb, _) = tb_scalars(&straight_out);
    let (split_tb, _) = tb_scalars(&split_out);
    for (tag, series) in &straight_tb {
        if !tag.starts_with("perf/") {
            assert_eq!(&split_tb[tag], series, "{tag}");
        }
    }

    // Resuming with another scenario is a clear error naming the field.
    let mut other = small_config(60);
    other.env.num_users = 8;
    let err = learner::train(
        TrainOptions {
            config: other,
            out_dir: split_out.clone(),
            resume: Some(split_out.clone()),
            learner_epoch: 2,
            service: "inproc".into(),
            stop: Arc::new(AtomicBool::new(false)),
            progress: Progress::Log,
            run_lock: None,
            tensorboard: true,
            fault: None,
        },
        || Ok(InProcessHub::new().learner()),
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("env.num_users"), "{err}");
    assert!(
        err.contains("fixed-size") && err.contains("entity"),
        "the swarm's size alone: a size-free policy could: {err}"
    );
    let _ = std::fs::remove_dir_all(&straight_out);
    let _ = std::fs::remove_dir_all(&split_out);
}

/// A size-free policy (`network = "entity"`) trained at M3 K9 resumes at M4 K12: the same
/// weights go on learning in the larger swarm (a fine-tune from fresh episodes), and the run's
/// config.toml is the new scenario's. The resume also sets micro-batches (they slice the same
/// update, so a resume may), and the learner's updates run in them.
#[test]
fn a_size_free_policy_resumes_at_another_swarm_size() {
    use mahppo::config::{AssignmentHead, BranchInput, Network};
    let entity = |episodes| {
        let mut c = small_config(episodes);
        c.mahppo.network = Network::Entity;
        c.mahppo.assignment_head = AssignmentHead::Pointer;
        c.mahppo.branch_input = BranchInput::GuAttention;
        c
    };
    let out = scratch("resize");
    let (first, _) = run(&entity(24), &out, None);
    assert_eq!(first.updates, 3);
    let after_three = final_weights(&entity(24), &first.checkpoint);
    let mut bigger = entity(48);
    bigger.env.num_uavs = 4;
    bigger.env.num_users = 12;
    bigger.env.uav_start = swarm_env::UavStart::Grid;
    bigger.env.uav_initial_positions_m = Vec::new();
    bigger.mahppo.micro_batch_pairs = 5 * 4 * 12;
    let (batch, _) = bigger.mahppo.minibatch_plan(bigger.mahppo.buffer_size);
    assert_eq!(bigger.mahppo.micro_batch_rows(batch, 4 * 12), Some(5));
    let (second, records) = run(&bigger, &out, Some(&out));
    assert_eq!((second.exit, second.updates), (Exit::Finished, 6));
    assert_eq!(records.first().map(|r| r.row.update), Some(4));
    let written = RunConfig::from_file(&out.join("config.toml")).unwrap();
    assert_eq!((written.env.num_uavs, written.env.num_users), (4, 12));
    assert_eq!(written.mahppo.micro_batch_pairs, 48 * 5);
    let resumed = final_weights(&bigger, &second.checkpoint);
    assert_eq!(resumed.len(), after_three.len(), "one layout at both sizes");
    assert_ne!(
        resumed, after_three,
        "updates 4–6 trained the weights at M4"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn asynchronous_rounds_use_only_fragments_within_the_policy_lag() {
    let mut config = small_config(40);
    config.run.max_policy_lag = 2;
    let out = scratch("async");
    let (summary, records) = run(&config, &out, None);
    assert_eq!(summary.exit, Exit::Finished);
    assert!(summary.updates >= 3, "{}", summary.updates);
    for (i, r) in records.iter().enumerate() {
        let v = i as u64; // the version current while update i + 1's buffer was gathered
        assert_eq!(r.rows, 256);
        assert_eq!(r.used_by_version.values().sum::<usize>(), 256);
        for &used in r.used_by_version.keys() {
            assert!(
                used <= v && used + 2 >= v,
                "update {} used version {used}, more than 2 behind {v}",
                i + 1
            );
        }
        assert!(!r.non_finite);
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn with_no_actor_the_learner_checkpoints_and_fails_naming_the_service() {
    let mut config = small_config(24);
    config.run.no_actor_timeout_s = 0.5;
    let out = scratch("alone");
    let err = learner::train(
        TrainOptions {
            config,
            out_dir: out.clone(),
            resume: None,
            learner_epoch: 3,
            service: "svc-alone".into(),
            stop: Arc::new(AtomicBool::new(false)),
            progress: Progress::Log,
            run_lock: None,
            tensorboard: true,
            fault: None,
        },
        || Ok(InProcessHub::new().learner()),
        &mut |_| {},
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, learner::LearnerError::NoActors { .. }),
        "{text}"
    );
    assert!(text.contains("no actor alive"), "{text}");
    let learner::LearnerError::NoActors { service, .. } = &err else {
        unreachable!()
    };
    assert_eq!(service, "svc-alone", "the binary's hint names the service");
    assert!(out
        .join("checkpoints/update-000000/checkpoint.json")
        .is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_from_before_the_full_acceleration_default_resumes_only_as_tangential() {
    let mut config = small_config(24);
    config.run.no_actor_timeout_s = 0.5;
    let out = scratch("legacy-energy");
    let train_alone = |config: RunConfig, resume: Option<PathBuf>| {
        learner::train(
            TrainOptions {
                config,
                out_dir: out.clone(),
                resume,
                learner_epoch: 5,
                service: "svc-legacy".into(),
                stop: Arc::new(AtomicBool::new(false)),
                progress: Progress::Log,
                run_lock: None,
                tensorboard: true,
                fault: None,
            },
            || Ok(InProcessHub::new().learner()),
            &mut |_| {},
        )
        .unwrap_err()
    };
    // No actor: the learner writes its update-0 checkpoint and gives up after 0.5 s.
    train_alone(config.clone(), None);
    let ckpt = out.join("checkpoints/update-000000");
    let manifest = ckpt.join("checkpoint.json");
    let mut value: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    value["env"]
        .as_object_mut()
        .unwrap()
        .remove("acceleration_energy")
        .expect("manifests record the reading");
    std::fs::write(&manifest, serde_json::to_string(&value).unwrap()).unwrap();

    // Under today's default ("full") the old run is refused, naming the field.
    let err = train_alone(config.clone(), Some(ckpt.clone()));
    let text = err.to_string();
    assert!(
        matches!(err, learner::LearnerError::Resume { .. }),
        "{text}"
    );
    assert!(text.contains("env.acceleration_energy"), "{text}");
    // Saying "tangential" resumes it (and then finds no actor).
    config.env.acceleration_energy = swarm_env::AccelerationEnergy::Tangential;
    let err = train_alone(config, Some(ckpt));
    assert!(
        matches!(err, learner::LearnerError::NoActors { .. }),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Issue 32: a round that ends mid-episode (64 slots per env against 40-slot episodes, so
/// every checkpoint falls inside episodes) resumes exactly: the checkpoint holds every actor's
/// env shard, the resumed learner's first weights restore them, and 3 + 3 updates are the 6
/// of an uninterrupted run in every metrics.csv column but the wall-clock ones, under the
/// carried fairness too (whose rates span episodes). A checkpoint without the shards (an
/// older learner's) still resumes, from fresh episodes: inexactly.
#[test]
fn a_resume_from_inside_episodes_is_exact() {
    for reset in [
        swarm_env::FairnessReset::Episode,
        swarm_env::FairnessReset::Never,
    ] {
        let mut config = small_config(1000);
        config.env.slots_per_episode = 40;
        config.env.fairness_reset = reset;
        config.run.checkpoint_every = 1;
        let name = reset.name();
        let straight_out = scratch(&format!("exact-straight-{name}"));
        // 4 envs step 64 slots per update: after n updates each has finished ⌊64n / 40⌋
        // episodes, 16 in all after 3 (24 after 4), 36 after 6 (32 after 5).
        let (third, sixth) = (16, 36);
        let (straight, _) = run(&small_config_with(&config, sixth), &straight_out, None);
        assert_eq!((straight.updates, straight.episodes), (6, 36));
        assert!(
            (straight.env_steps / 4) % 40 != 0,
            "the run must end inside episodes to test this"
        );

        let split_out = scratch(&format!("exact-split-{name}"));
        let (first, _) = run(&small_config_with(&config, third), &split_out, None);
        assert_eq!(first.updates, 3);
        let ckpt = split_out.join("checkpoints/update-000003");
        assert!(ckpt.join(learner::shards::SHARDS_FILE).is_file());
        let inexact_out = scratch(&format!("exact-old-{name}"));
        copy_dir(&split_out, &inexact_out);
        let (second, _) = run(
            &small_config_with(&config, sixth),
            &split_out,
            Some(&split_out),
        );
        assert_eq!(second.updates, 6);
        let columns = |dir: &Path| crate::common::learning_columns(dir);
        let (a, b) = (columns(&straight_out), columns(&split_out));
        assert_eq!(a.len(), 7);
        assert!(a[0].len() >= 20, "{:?}", a[0]);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x, y, "{name}: metrics.csv differs (header {:?})", a[0]);
        }
        assert_eq!(
            std::fs::read_to_string(straight_out.join("episodes.csv")).unwrap(),
            std::fs::read_to_string(split_out.join("episodes.csv")).unwrap()
        );

        if reset == swarm_env::FairnessReset::Episode {
            assert_interrupt_during_an_update_resumes_exactly(&config, sixth, &a);
        }

        // The same checkpoint without its shards, as an older learner wrote it: it resumes,
        // and update 4 is another.
        let old = inexact_out.join("checkpoints/update-000003");
        std::fs::remove_file(old.join(learner::shards::SHARDS_FILE)).unwrap();
        let manifest = old.join("checkpoint.json");
        let mut value: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
        value["extra"]
            .as_object_mut()
            .unwrap()
            .remove(learner::shards::SHARDS_KEY)
            .expect("the checkpoint described its shards");
        std::fs::write(&manifest, serde_json::to_string(&value).unwrap()).unwrap();
        for dir in std::fs::read_dir(inexact_out.join("checkpoints")).unwrap() {
            let dir = dir.unwrap().path();
            if dir != old {
                std::fs::remove_dir_all(dir).unwrap();
            }
        }
        let (resumed, _) = run(&small_config_with(&config, sixth), &inexact_out, Some(&old));
        assert!(resumed.updates >= 6);
        let c = columns(&inexact_out);
        assert_eq!(a[..4], c[..4], "updates 1–3 are the checkpoint's");
        assert_ne!(a[4], c[4], "update 4 from fresh episodes is another");
        for dir in [straight_out, split_out, inexact_out] {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// Interrupted while update 5 computes: it is abandoned, the checkpoint of update 4 is
/// written again with the actors' shards of its round (not update 5's round, which the
/// learner had gathered), and the resumed run's metrics are `straight`'s.
fn assert_interrupt_during_an_update_resumes_exactly(
    config: &RunConfig,
    episodes: usize,
    straight: &[Vec<String>],
) {
    let out = scratch("exact-cut");
    let config = small_config_with(config, episodes);
    let (cut, records) = run_with(&config, &out, None, Some(Fault::InterruptDuring(5)));
    let cut = cut.expect("an interrupted run ends cleanly");
    assert_eq!((cut.exit, cut.updates), (Exit::Interrupted, 4));
    assert_eq!(records.len(), 4);
    assert!(cut.checkpoint.ends_with("update-000004"), "{cut:?}");
    assert!(cut.checkpoint.join(learner::shards::SHARDS_FILE).is_file());
    assert_eq!(csv_rows(&out.join("metrics.csv")).len(), 4);
    let (resumed, _) = run(&config, &out, Some(&out));
    assert_eq!(resumed.updates, 6);
    let columns = crate::common::learning_columns(&out);
    assert_eq!(
        straight, columns,
        "a run interrupted during update 5 and resumed differs from the uninterrupted one"
    );
    let _ = std::fs::remove_dir_all(&out);
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// A checkpoint trained with R̄_k reset every episode does not resume with them carried, nor the
/// other way round (issue 31): the reward is another, and the refusal names the field.
#[test]
fn a_checkpoint_of_one_fairness_reset_refuses_to_resume_under_the_other() {
    use swarm_env::FairnessReset;
    for (trained, resumed) in [
        (FairnessReset::Episode, FairnessReset::Never),
        (FairnessReset::Never, FairnessReset::Episode),
    ] {
        let mut config = small_config(24);
        config.run.no_actor_timeout_s = 0.5;
        config.env.fairness_reset = trained;
        let out = scratch(&format!("fairness-reset-{}", trained.name()));
        let train_alone = |config: RunConfig, resume: Option<PathBuf>| {
            learner::train(
                TrainOptions {
                    config,
                    out_dir: out.clone(),
                    resume,
                    learner_epoch: 6,
                    service: format!("svc-reset-{}", trained.name()),
                    stop: Arc::new(AtomicBool::new(false)),
                    progress: Progress::Log,
                    run_lock: None,
                    tensorboard: false,
                    fault: None,
                },
                || Ok(InProcessHub::new().learner()),
                &mut |_| {},
            )
            .unwrap_err()
        };
        // No actor: the learner writes its update-0 checkpoint and gives up after 0.5 s.
        train_alone(config.clone(), None);
        let ckpt = out.join("checkpoints/update-000000");
        let mut other = config.clone();
        other.env.fairness_reset = resumed;
        let err = train_alone(other, Some(ckpt.clone()));
        let text = err.to_string();
        assert!(
            matches!(err, learner::LearnerError::Resume { .. }),
            "{text}"
        );
        assert!(text.contains("env.fairness_reset"), "{text}");
        // Its own mode resumes (and then finds no actor).
        let err = train_alone(config, Some(ckpt));
        assert!(
            matches!(err, learner::LearnerError::NoActors { .. }),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn a_fresh_run_starts_from_the_clone_of_the_reference_and_a_resume_does_not_clone_again() {
    // Exploration takes no gradient step, so the checkpoint's weights are the clone's.
    let mut config = small_config(8);
    config.mahppo.algo = mahppo::config::Algo::Exploration;
    config.mahppo.imitation = mahppo::config::Imitation::HeuristicLoiter;
    config.mahppo.imitation_episodes = 2;
    config.mahppo.imitation_epochs = 2;
    config.mahppo.imitation_rounds = 1;
    let out = scratch("imitation");
    let (first, _) = run(&config, &out, None);
    // The same cloning outside the learner: the same weights, bit for bit.
    tch::set_num_threads(1);
    let mut clone = Agent::new(&config.env, config.mahppo.clone()).unwrap();
    let mut reference = swarm_env::policy::HeuristicPolicy::loiter(&config.env);
    let (stats, returns) =
        mahppo::imitation::clone_reference(&mut clone, &config.env, &mut reference).unwrap();
    assert_eq!(
        final_weights(&config, &first.checkpoint),
        clone.export_weights()
    );
    let untrained = Agent::new(&config.env, config.mahppo.clone()).unwrap();
    assert_ne!(clone.export_weights(), untrained.export_weights());
    // RUN_DIR/imitation.csv: one row per pass, with the round's stepping return.
    let rows = csv_rows(&out.join("imitation.csv"));
    assert_eq!(rows.len(), stats.len());
    assert_eq!(
        rows.iter()
            .map(|r| (r[0].clone(), r[1].clone()))
            .collect::<Vec<_>>(),
        [("0", "1"), ("0", "2"), ("1", "1"), ("1", "2")]
            .map(|(a, b)| (a.to_string(), b.to_string()))
    );
    assert_eq!(rows[0][2].parse::<f64>().unwrap(), returns[0]);
    // A resume continues from the checkpoint: no cloning, no new imitation.csv.
    std::fs::remove_file(out.join("imitation.csv")).unwrap();
    let (second, _) = run(&small_config_with(&config, 16), &out, Some(&out));
    assert!(second.episodes >= 16);
    assert!(!out.join("imitation.csv").exists());
    assert_eq!(
        final_weights(&config, &second.checkpoint),
        clone.export_weights()
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// `config` with E_p = `episodes`.
fn small_config_with(config: &RunConfig, episodes: usize) -> RunConfig {
    let mut c = config.clone();
    c.mahppo.episodes = episodes;
    c
}

/// A checkpoint's policy acting one observation at a time through `swarm_env::Policy`: the
/// evaluation during training recomputed by `swarm_env::evaluate`'s loop instead of the
/// learner's lockstep batch.
struct OneAtATime(Agent);

impl swarm_env::Policy for OneAtATime {
    fn name(&self) -> &str {
        "checkpoint"
    }

    fn reset(&mut self, _seed: u64) {}

    fn act(&mut self, observation: &[f64], action: &mut swarm_env::JointAction) {
        use rand::SeedableRng;
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(0);
        action.clone_from(&self.0.act(observation, true, &mut rng).actions[0]);
    }
}

#[test]
fn evaluation_during_training_changes_no_training_column_and_is_the_checkpoints_mode() {
    let plain_out = scratch("no-eval");
    let (_, plain) = run(&small_config(24), &plain_out, None);
    let mut config = small_config(24);
    config.run.eval_every_updates = 2;
    config.run.eval_episodes = 5;
    config.run.checkpoint_every = 2;
    let eval_out = scratch("eval");
    let (summary, evaluated) = run(&config, &eval_out, None);
    assert_eq!(summary.updates, 3);

    // The training columns are the same bits; only timings and the eval_* columns differ.
    let header = learner::output::MetricsRow::header();
    let names: Vec<&str> = header.split(',').collect();
    let (a, b) = (
        csv_rows(&plain_out.join("metrics.csv")),
        csv_rows(&eval_out.join("metrics.csv")),
    );
    let timing = ["samples_per_s", "gather_s", "update_s", "wall_s", "train_s"];
    let mut compared = 0;
    for (i, name) in names.iter().enumerate() {
        if timing.contains(name) || name.starts_with("eval_") {
            continue;
        }
        compared += 1;
        for (ra, rb) in a.iter().zip(&b) {
            assert_eq!(ra[i], rb[i], "{name}");
        }
    }
    assert_eq!(compared, 23);
    for (x, y) in plain.iter().zip(&evaluated) {
        assert_eq!(x.row.stats, y.row.stats);
        assert_eq!(x.row.eval, None);
    }
    assert_eq!(
        csv_rows(&plain_out.join("episodes.csv")),
        csv_rows(&eval_out.join("episodes.csv"))
    );

    // Update 2 was evaluated, 1 and 3 were not.
    let e: Vec<_> = evaluated.iter().map(|r| r.row.eval).collect();
    assert!(e[0].is_none() && e[2].is_none(), "{e:?}");
    let row = e[1].expect("update 2 is evaluated");
    // The same numbers from update 2's checkpoint, one observation at a time.
    let mut agent = Agent::new(&config.env, config.mahppo.clone()).unwrap();
    mahppo::checkpoint::load(&mut agent, &eval_out.join("checkpoints/update-000002")).unwrap();
    let mut policy = OneAtATime(agent);
    let mut again = Vec::new();
    for i in 0..5u64 {
        // Episode i of the training-evaluation stream, alone.
        let mut env = swarm_env::SwarmEnv::new(config.env.clone()).unwrap();
        let seed = swarm_env::episode_seed(11, swarm_env::TRAINING_EVALUATION_STREAM, i);
        let mut obs = env.reset(seed).to_vec();
        let mut action = swarm_env::JointAction::idle(&config.env);
        loop {
            swarm_env::Policy::act(&mut policy, &obs, &mut action);
            let t = env.step(&action).unwrap();
            if t.done {
                break;
            }
            obs.copy_from_slice(t.observation);
        }
        again.push(env.episode_metrics());
    }
    let n = again.len() as f64;
    let mean_return = again.iter().map(|m| m.episode_return).sum::<f64>() / n;
    let fairness = again.iter().map(|m| m.final_fairness).sum::<f64>() / n;
    let energy = again.iter().map(|m| m.energy_kj).sum::<f64>() / n;
    // f32 networks: a batch of 5 rows and a single row round differently in the last bits
    // (different matmul blocking), which moves the continuous actions by ~1e-8.
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-6 * y.abs().max(1.0);
    assert!(
        close(row.mean_return, mean_return),
        "{row:?} vs {mean_return}"
    );
    assert!(close(row.final_fairness, fairness), "{row:?} vs {fairness}");
    assert!(close(row.energy_kj, energy), "{row:?} vs {energy}");
    assert!(row.return_ci95 > 0.0 && row.seconds > 0.0, "{row:?}");
    // The evaluation's time is in wall_s and not in train_s.
    let last = &evaluated[2].row;
    assert!(
        (last.wall_s - last.train_s - row.seconds).abs() < 1e-6,
        "{} − {} vs {}",
        last.wall_s,
        last.train_s,
        row.seconds
    );
    assert_tensorboard_matches_csv(&eval_out);
    let _ = std::fs::remove_dir_all(&plain_out);
    let _ = std::fs::remove_dir_all(&eval_out);
}

#[test]
fn an_error_after_an_update_leaves_a_checkpoint_of_it_and_the_run_resumes_from_there() {
    // Checkpoints every 3 updates: update 2's would not be written but for the error.
    let out = scratch("fail");
    let (result, records) = run_with(&small_config(48), &out, None, Some(Fault::FailAfter(2)));
    let err = result.unwrap_err();
    assert!(
        matches!(err, learner::LearnerError::Injected { update: 2 }),
        "{err}"
    );
    assert_eq!(records.len(), 2);
    let checkpoint = out.join("checkpoints/update-000002");
    assert!(
        checkpoint.join("checkpoint.json").is_file(),
        "no checkpoint of update 2"
    );
    assert_eq!(csv_rows(&out.join("metrics.csv")).len(), 2);
    // It resumes at update 3 and finishes the run.
    let (summary, more) = run(&small_config(48), &out, Some(&out));
    assert_eq!(summary.updates, 6);
    assert_eq!(more.first().map(|r| r.row.update), Some(3));
    let _ = std::fs::remove_dir_all(&out);
}
