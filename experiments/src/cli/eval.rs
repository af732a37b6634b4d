//! `eval --policy CKPT|exploration|random|heuristic|heuristic-loiter|heuristic-fair[:MARGIN] --episodes 100 --seed 0 --out DIR
//! [--config FILE] [--slots T] [--stochastic] [--hold-back MARGIN]`: evaluates a policy on episodes no training
//! run uses and writes DIR/summary.json, DIR/episodes.csv and DIR/trajectories.csv.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::eval::{self, EvalOptions, PolicyChoice};
use anyhow::Result;
use clap::Parser;
use run_config::RunConfig;

/// Evaluates a trained checkpoint or a reference policy.
#[derive(Debug, Parser)]
#[command(name = "eval", version, about)]
struct Args {
    /// A checkpoint (or run directory: its newest checkpoint), or `exploration`, `random`,
    /// `heuristic`, `heuristic-loiter`, `heuristic-fair` or `heuristic-fair:MARGIN`
    /// (heuristic-loiter holding back every GU served more than (1 + MARGIN) × the mean
    /// share; MARGIN defaults to 0.1).
    #[arg(long)]
    policy: String,
    /// Evaluation episodes, 1 to 1,000,000 (each keeps its metrics and trajectory in memory).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    episodes: u32,
    /// Seed of the evaluation episodes (and of the exploration networks).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// A run configuration whose [env] is the scenario [default: the checkpoint's, or Table 1]
    /// and whose [mahppo] builds Exploration's networks; repeatable: later files are layered
    /// over earlier ones (e.g. `--config deploy/scale/m10.toml`).
    #[arg(long)]
    config: Vec<PathBuf>,
    /// T, slots per episode (overrides the scenario's).
    #[arg(long)]
    slots: Option<usize>,
    /// Sample actions instead of taking each distribution's mode.
    #[arg(long)]
    stochastic: bool,
    /// A learned policy's fairness hold-back for this evaluation: GUs served more than
    /// (1 + MARGIN) × the mean share are masked out of each slot's assignment (`[mahppo]
    /// hold_back_margin`; needs the observation extras) [default: the policy's own].
    #[arg(long, value_name = "MARGIN")]
    hold_back: Option<f64>,
}

fn run(args: Args) -> Result<()> {
    let config = if args.config.is_empty() {
        None
    } else {
        Some(RunConfig::from_files(&args.config)?)
    };
    let env = config.as_ref().map(|c| c.env.clone());
    let exploration = config.map(|c| c.mahppo);
    // Refused before the evaluation runs, not after.
    crate::check_output_dir(&args.out)?;
    mahppo::runtime::configure(1);
    let opts = EvalOptions {
        policy: PolicyChoice::parse(&args.policy)?,
        episodes: args.episodes as usize,
        seed: args.seed,
        env,
        exploration,
        slots: args.slots,
        stochastic: args.stochastic,
        hold_back: args.hold_back,
    };
    let evaluation = eval::evaluate(&opts)?;
    eval::write(&evaluation, &args.out)?;
    let m = &evaluation.summary.metrics;
    eprintln!(
        "eval: {} over {} episodes (T = {}): return {:.3} ± {:.3}, final fairness {:.4}, energy {:.2} kJ, energy efficiency {:.4}; wrote {}",
        evaluation.summary.method,
        args.episodes,
        evaluation.summary.slots_per_episode,
        m["return"].mean,
        m["return"].ci95,
        m["final_fairness"].mean,
        m["energy_kj"].mean,
        m["energy_efficiency"].mean,
        args.out.display()
    );
    Ok(())
}

/// The `eval` command on `args` (the program's name first, as `std::env::args_os`).
pub fn main(args: Vec<std::ffi::OsString>) -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        // Colours only on a terminal: actor logs and redirected output stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .init();
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("eval: error: {}", run_config::error_chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
