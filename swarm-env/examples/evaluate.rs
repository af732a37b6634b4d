//! Evaluates a non-learning policy and prints a JSON summary.
//!
//! `cargo run --release -p swarm-env --example evaluate -- --policy heuristic|random
//!  --episodes 100 --seed 0 [--config FILE]`

use std::io::Write;
use std::process::ExitCode;

use serde_json::json;
use swarm_env::{evaluate, Config, HeuristicPolicy, Policy, RandomPolicy};

const USAGE: &str =
    "usage: evaluate --policy heuristic|random [--episodes N (100)] [--seed S (0)] [--config FILE]";

struct Args {
    policy: String,
    episodes: usize,
    seed: u64,
    config: Option<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        policy: String::new(),
        episodes: 100,
        seed: 0,
        config: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--policy" => args.policy = value()?,
            "--episodes" => {
                let v = value()?;
                args.episodes =
                    v.parse().ok().filter(|&n| n > 0).ok_or_else(|| {
                        format!("--episodes must be a whole number ≥ 1, got {v:?}")
                    })?;
            }
            "--seed" => {
                let v = value()?;
                args.seed = v
                    .parse()
                    .map_err(|_| format!("--seed must be a whole number ≥ 0, got {v:?}"))?;
            }
            "--config" => args.config = Some(value()?),
            "-h" | "--help" => return Err(String::new()),
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if args.policy.is_empty() {
        return Err("--policy is required".into());
    }
    Ok(args)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(args) => args,
        Err(e) => {
            if !e.is_empty() {
                eprintln!("error: {e}");
            }
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    let config = match &args.config {
        Some(path) => match Config::from_file(path) {
            Ok(config) => config,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        },
        None => Config::default(),
    };
    let mut policy: Box<dyn Policy> = match args.policy.as_str() {
        "heuristic" => Box::new(HeuristicPolicy::new(&config)),
        "random" => Box::new(RandomPolicy::new(&config, args.seed)),
        other => {
            eprintln!("error: unknown policy {other:?} (heuristic or random)\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let started = std::time::Instant::now();
    let evaluation = match evaluate(policy.as_mut(), &config, args.episodes, args.seed) {
        Ok(evaluation) => evaluation,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let metrics: serde_json::Map<String, serde_json::Value> = evaluation
        .summary
        .iter()
        .map(|s| {
            (
                s.name.to_string(),
                json!({ "mean": s.mean, "std": s.std, "min": s.min, "max": s.max }),
            )
        })
        .collect();
    let summary = json!({
        "policy": evaluation.policy,
        "episodes": evaluation.episodes.len(),
        "seed": evaluation.seed,
        "slots_per_episode": config.slots_per_episode,
        "seconds": started.elapsed().as_secs_f64(),
        "metrics": metrics,
    });
    let text = serde_json::to_string_pretty(&summary).expect("JSON values serialise");
    // A closed pipe (`| head`) is not an error worth a panic.
    let _ = writeln!(std::io::stdout(), "{text}");
    ExitCode::SUCCESS
}
