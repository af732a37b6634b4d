//! The command line of an actor process (`actor --id I --service NAME [--config FILE]
//! [--envs E] [--seed S]`), talking to the learner over iceoryx2 shared memory. Used by the
//! `actor` binary and by `learner actor ...` (how the learner starts actors when no `actor`
//! binary sits next to it).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Parser;
use protocol::transport::ipc::IpcActor;
use run_config::RunConfig;

/// Steps a VecEnv shard with the learner's latest weights and publishes trajectory fragments.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// This actor's id, unique within the run.
    #[arg(long)]
    id: u32,
    /// The run's iceoryx2 service prefix: the learner's `--service`, which a learner waiting for
    /// actors prints (by default one per run directory).
    #[arg(long)]
    service: String,
    /// The run's configuration (the learner writes it to RUN_DIR/config.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Environments in this actor's shard [default: the config's run.envs_per_actor].
    #[arg(long)]
    envs: Option<usize>,
    /// Base seed [default: the config's mahppo.seed].
    #[arg(long)]
    seed: Option<u64>,
}

fn run_cli(args: Args) -> Result<()> {
    let config = match &args.config {
        Some(path) => RunConfig::from_file(path)?,
        None => RunConfig::default(),
    };
    let mut settings = crate::ActorSettings::from_config(&config, args.id);
    if let Some(envs) = args.envs {
        anyhow::ensure!(envs >= 1, "--envs must be ≥ 1, got 0");
        settings.num_envs = envs;
    }
    if let Some(seed) = args.seed {
        settings.seed = seed;
    }
    // Two cores are shared with the learner and other actors: libtorch's thread pool would
    // only contend for them.
    mahppo::runtime::configure(1);
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("installing the signal handler")?;
    }
    let mut port = IpcActor::new(&config.ipc_settings(&args.service), args.id)
        .with_context(|| format!("opening the iceoryx2 services {:?}", args.service))?;
    tracing::info!(
        actor = args.id,
        envs = settings.num_envs,
        service = %args.service,
        "actor started; waiting for the learner"
    );
    let summary = crate::run(&mut port, &config, &settings, &stop)?;
    tracing::info!(
        actor = args.id,
        exit = ?summary.exit,
        fragments = summary.fragments_sent,
        dropped = summary.fragments_dropped,
        slots = summary.slots,
        episodes = summary.episodes,
        "actor stopped"
    );
    Ok(())
}

/// Parses `args` (the first is the program name) and runs the actor; logs go to stderr.
pub fn main(args: impl IntoIterator<Item = std::ffi::OsString>) -> ExitCode {
    let args = match Args::try_parse_from(args) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new("info,iceoryx2_bb_loggers=error")
            }),
        )
        // Colours only on a terminal: actor logs and redirected output stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .init();
    match run_cli(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("actor: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
