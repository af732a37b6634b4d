//! The command line of an actor process (`actor --id I --service NAME [--config FILE]
//! [--envs E] [--seed S] [--connect ENDPOINT --token FILE [--tls FILE]]`), talking to the learner over
//! iceoryx2 shared memory, or over zenoh to a learner on another host. Used by the
//! `actor` binary and by `learner actor ...` (how the learner starts actors when no `actor`
//! binary sits next to it).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Parser;
use protocol::transport::ipc::IpcActor;
#[cfg(feature = "remote")]
use protocol::transport::zenoh::{self, ZenohActor, ZenohSettings};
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
    /// The run's configuration (the learner writes it to RUN_DIR/config.toml); repeatable:
    /// later files are layered over earlier ones, as the learner's `--config`.
    #[arg(long)]
    config: Vec<PathBuf>,
    /// Environments in this actor's shard [default: the config's run.envs_per_actor].
    #[arg(long)]
    envs: Option<usize>,
    /// Base seed [default: the config's mahppo.seed].
    #[arg(long)]
    seed: Option<u64>,
    /// Join a learner on another host over zenoh at this endpoint (its `--listen`, e.g.
    /// `tcp/HOST:7447`; repeatable) instead of over iceoryx2 on this one. Needs a build with
    /// the cargo feature `remote`.
    #[arg(long, value_name = "ENDPOINT", requires = "token")]
    connect: Vec<String>,
    /// The learner's shared secret (its RUN_DIR/token, copied here with mode 0600).
    #[arg(long, value_name = "FILE")]
    token: Option<PathBuf>,
    /// Over TLS (`--connect tls/HOST:PORT`, a learner started with `--tls`): the learner's
    /// certificate, which this actor pins (a copy of its RUN_DIR/learner-cert.pem).
    #[arg(long, value_name = "FILE", requires = "connect")]
    tls: Option<PathBuf>,
}

fn run_cli(args: Args) -> Result<()> {
    if !args.connect.is_empty() {
        protocol::transport::require_remote("--connect", "actor", cfg!(feature = "remote"))?;
    }
    let mut config = RunConfig::from_files(&args.config)?;
    if let Some(envs) = args.envs {
        anyhow::ensure!(envs >= 1, "--envs must be ≥ 1, got 0");
        // The shard's size bounds its fragments: checked as the config's own value is.
        config.run.envs_per_actor = envs;
        config
            .validate("the configuration")
            .with_context(|| format!("--envs {envs}"))?;
    }
    let mut settings = crate::ActorSettings::from_config(&config, args.id);
    if let Some(envs) = args.envs {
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
    let summary = if args.connect.is_empty() {
        anyhow::ensure!(
            args.token.is_none(),
            "--token is the secret of a remote learner: it needs --connect"
        );
        let mut port = IpcActor::new(&crate::ipc_settings(&config, &args.service), args.id)
            .with_context(|| format!("opening the iceoryx2 services {:?}", args.service))?;
        tracing::info!(
            actor = args.id,
            envs = settings.num_envs,
            service = %args.service,
            "actor started; waiting for the learner"
        );
        crate::run(&mut port, &config, &settings, &stop)?
    } else {
        run_remote(&args, &config, &settings, &stop)?
    };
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

/// The actor over zenoh to a learner on another host (`--connect`).
#[cfg(feature = "remote")]
fn run_remote(
    args: &Args,
    config: &RunConfig,
    settings: &crate::ActorSettings,
    stop: &AtomicBool,
) -> Result<crate::ActorSummary> {
    let token_path = args
        .token
        .as_deref()
        .expect("clap: --connect requires --token");
    let token = zenoh::read_token(token_path)?;
    let remote = ZenohSettings {
        connect: args.connect.clone(),
        tls: args.tls.as_deref().map(zenoh::ZenohTls::actor),
        ..ZenohSettings::new(args.service.clone(), token)
    };
    let mut port = ZenohActor::new(&remote, args.id)
        .with_context(|| format!("connecting to {}", args.connect.join(", ")))?;
    tracing::info!(
        actor = args.id,
        envs = settings.num_envs,
        service = %args.service,
        connect = %args.connect.join(", "),
        "actor started over zenoh; waiting for the learner"
    );
    match crate::run(&mut port, config, settings, stop) {
        Ok(summary) => Ok(summary),
        // Without the handshake log (or for an old learner) a wrong token looks like this.
        Err(e @ crate::ActorError::NoLearner { .. }) => {
            Err(anyhow::Error::new(e).context(format!(
                "over zenoh to {} (a learner that is not listening there, a --token that is \
                     not its RUN_DIR/token, or clear TCP to a learner that serves TLS only, \
                     looks the same from here)",
                args.connect.join(", ")
            )))
        }
        Err(e) => Err(e.into()),
    }
}

/// Never called: [`run_cli`] refused `--connect` already (see [`protocol::transport::require_remote`]).
#[cfg(not(feature = "remote"))]
fn run_remote(
    _: &Args,
    _: &RunConfig,
    _: &crate::ActorSettings,
    _: &AtomicBool,
) -> Result<crate::ActorSummary> {
    Err(protocol::transport::RemoteNotBuilt {
        flag: "--connect",
        binary: "actor",
    }
    .into())
}

/// Over zenoh: a learner that refuses this actor's token is told apart from no learner.
#[cfg(feature = "remote")]
fn handshake_log<S>(args: &Args) -> Option<impl tracing_subscriber::Layer<S>>
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    (!args.connect.is_empty()).then(zenoh::handshakes::layer)
}

#[cfg(not(feature = "remote"))]
fn handshake_log(_: &Args) -> Option<tracing_subscriber::layer::Identity> {
    None
}

/// Parses `args` (the first is the program name) and runs the actor; logs go to stderr.
pub fn main(args: impl IntoIterator<Item = std::ffi::OsString>) -> ExitCode {
    let args = match Args::try_parse_from(args) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    use tracing_subscriber::prelude::*;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,iceoryx2_bb_loggers=error"));
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                // Colours only on a terminal: actor logs and redirected output stay plain text.
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_writer(std::io::stderr)
                .with_filter(filter),
        )
        .with(handshake_log(&args))
        .init();
    match run_cli(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let message = run_config::error_chain(e.as_ref());
            tracing::error!("{message}");
            eprintln!("actor: error: {message}");
            ExitCode::FAILURE
        }
    }
}
