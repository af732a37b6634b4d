//! The `learner` command: trains MAHPPO-AM (or a baseline) with actors over iceoryx2 shared
//! memory (or in-process actor threads), writing a run directory. See `learner --help`. The
//! binary is [`main`] (a library function, so the whole-loop tests' multi-call binary runs the
//! same code built with the features they need).

use std::ffi::OsString;
use std::fs::File;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::output::resolve_checkpoint;
use crate::ownership::{self, RunLock, ServiceLock};
use crate::train::Progress;
use crate::{Exit, LearnerError, TrainOptions};
use anyhow::{bail, Context, Result};
use clap::{Parser, ValueEnum};
use mahppo::checkpoint::run_dir_of;
#[cfg(feature = "remote")]
use protocol::transport::both::Both;
use protocol::transport::inproc::InProcessHub;
use protocol::transport::ipc::{self, IpcLearner, IpcSettings};
#[cfg(feature = "remote")]
use protocol::transport::zenoh::{self, ZenohLearner, ZenohSettings};
use run_config::RunConfig;
use tokio::sync::watch;
use tracing_subscriber::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Transport {
    /// iceoryx2 shared memory between processes.
    Iceoryx2,
    /// Actor threads in this process.
    Inproc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum AlgoArg {
    Mahppo,
    Hppo,
    Exploration,
}

/// Trains a UAV swarm policy with MAHPPO-AM: gathers trajectory fragments from actors, runs
/// PPO updates, broadcasts weights, checkpoints and writes metrics.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Args {
    /// Run configuration (TOML with [env], [mahppo], [run]; see deploy/default.toml);
    /// repeatable: later files are layered over earlier ones, as `extends` layers (e.g. a
    /// learning configuration, then a scenario: `--config deploy/fast.toml --config
    /// deploy/scale/m10.toml`) [default: the paper's Table 1, or the checkpoint's when
    /// resuming].
    #[arg(long)]
    config: Vec<PathBuf>,
    /// Override one field of the configuration: a dotted path and a TOML value, e.g.
    /// `--set mahppo.learning_rate=3e-4 --set env.num_users=12` (repeatable; applied in order
    /// after --config, before the flags below).
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_override)]
    overrides: Vec<run_config::Override>,
    /// Algorithm.
    #[arg(long, value_enum)]
    algo: Option<AlgoArg>,
    /// Run directory [default: runs/<algo>-s<seed>-<timestamp>, or the resumed run's].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue from a checkpoint directory, or a run directory's newest checkpoint.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Actor processes (or threads with --transport inproc) to start; 0 = wait for external
    /// actors.
    #[arg(long, default_value_t = 2)]
    spawn_actors: usize,
    /// How actors and learner talk.
    #[arg(long, value_enum, default_value_t = Transport::Iceoryx2)]
    transport: Transport,
    /// Total training episodes E_p (when resuming: the new total).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of network initialisation, minibatches and the actors' episodes.
    #[arg(long)]
    seed: Option<u64>,
    /// libtorch threads for the update.
    #[arg(long)]
    threads: Option<usize>,
    /// Accept fragments up to L policy versions old (asynchronous training); 0 = synchronous.
    #[arg(long)]
    max_policy_lag: Option<u64>,
    /// Actors to wait for before the first weights [default: --spawn-actors, at least 1].
    #[arg(long)]
    min_actors: Option<usize>,
    /// iceoryx2 service prefix shared with the actors [default: `swarmrl-<hash of the run
    /// directory>`, one per run; printed for actors started by hand].
    #[arg(long)]
    service: Option<String>,
    /// The actor binary [default: `actor` next to this executable].
    #[arg(long)]
    actor_bin: Option<PathBuf>,
    /// Also serve remote actors over zenoh on this endpoint (e.g. `tcp/0.0.0.0:7447`;
    /// repeatable). Without it there is no network port. Needs a build with the cargo feature
    /// `remote`.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Do not write TensorBoard event files (RUN_DIR/tb/; `tensorboard --logdir runs`).
    #[arg(long)]
    no_tensorboard: bool,
    /// The shared secret remote actors must present [default: RUN_DIR/token, created with
    /// mode 0600 if absent]. Only with --listen.
    #[arg(long, value_name = "FILE")]
    token: Option<PathBuf>,
    /// Serve remote actors over TLS only (`--listen tls/HOST:PORT`): the link is private and
    /// actors pin this learner's certificate (give them a copy of it: `actor --tls FILE`).
    /// Only with --listen.
    #[arg(long)]
    tls: bool,
    /// The learner's TLS certificate (PEM) [default: RUN_DIR/learner-cert.pem, created with
    /// its key, mode 0600, if neither exists]. Only with --tls.
    #[arg(long, value_name = "FILE", requires = "tls")]
    tls_cert: Option<PathBuf>,
    /// The certificate's private key (PEM, mode 0600) [default: RUN_DIR/learner-key.pem].
    /// Only with --tls.
    #[arg(long, value_name = "FILE", requires = "tls")]
    tls_key: Option<PathBuf>,
    /// A further name or address actors may connect to, for a certificate created now
    /// (repeatable) [always: this host's name, `localhost` and every interface address].
    #[arg(long, value_name = "NAME", requires = "tls")]
    tls_name: Vec<String>,
}

fn parse_override(arg: &str) -> Result<run_config::Override, String> {
    run_config::Override::parse(arg).map_err(|e| match e {
        run_config::RunConfigError::Override { message, .. } => message,
        other => other.to_string(),
    })
}

/// The configuration, checkpoint and run directory the arguments mean.
fn resolve(args: &Args) -> Result<(RunConfig, Option<PathBuf>, PathBuf)> {
    let checkpoint = args.resume.as_deref().map(resolve_checkpoint).transpose()?;
    let mut config = match (args.config.as_slice(), &checkpoint) {
        // Validated once, below, after the overrides and flags.
        ([_, ..], _) => RunConfig::parse_files(&args.config)?,
        ([], Some(ckpt)) => {
            let manifest = mahppo::checkpoint::read_manifest(ckpt)?;
            let mut c = match run_dir_of(ckpt).map(|r| r.join("config.toml")) {
                Some(p) if p.is_file() => RunConfig::from_file(&p)?,
                _ => RunConfig::default(),
            };
            c.env = manifest.env;
            c.mahppo = manifest.mahppo;
            c
        }
        ([], None) => RunConfig::default(),
    };
    config = config.with_overrides(&args.overrides)?;
    if let Some(algo) = args.algo {
        config.mahppo.algo = match algo {
            AlgoArg::Mahppo => mahppo::Algo::Mahppo,
            AlgoArg::Hppo => mahppo::Algo::Hppo,
            AlgoArg::Exploration => mahppo::Algo::Exploration,
        };
    }
    if let Some(e) = args.episodes {
        config.mahppo.episodes = e;
    }
    if let Some(s) = args.seed {
        config.mahppo.seed = s;
    }
    if let Some(t) = args.threads {
        config.run.learner_threads = t;
    }
    if let Some(l) = args.max_policy_lag {
        config.run.max_policy_lag = l;
    }
    config.run.min_actors = args
        .min_actors
        .unwrap_or(args.spawn_actors.max(config.run.min_actors).max(1));
    let mut origin = if args.config.is_empty() {
        "the configuration".to_string()
    } else {
        RunConfig::describe_files(&args.config)
    };
    if !args.overrides.is_empty() {
        let given: Vec<&str> = args.overrides.iter().map(|o| o.arg.as_str()).collect();
        origin = format!("{origin} with --set {}", given.join(", --set "));
    }
    config.validate(&origin)?;
    let out = match (&args.out, &args.resume, &checkpoint) {
        (Some(out), _, _) => out.clone(),
        (None, Some(given), Some(ckpt)) => run_dir_of(ckpt).unwrap_or_else(|| given.clone()),
        _ => {
            let secs = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)?
                .as_secs();
            PathBuf::from("runs").join(format!(
                "{}-s{}-{}",
                config.mahppo.algo.name(),
                config.mahppo.seed,
                timestamp(secs)
            ))
        }
    };
    Ok((config, checkpoint, out))
}

/// `YYYYMMDD-HHMMSS` (UTC) of a Unix time.
fn timestamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil-from-days (H. Hinnant).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

fn init_logging(out: &Path, terminal: bool, listening: bool) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let log_path = out.join("learner.log");
    let file = File::options()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    // iceoryx2 warns that it runs without a config file: it is meant to.
    let env = |default: &str| {
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
            tracing_subscriber::EnvFilter::new(format!("{default},iceoryx2_bb_loggers=error"))
        })
    };
    // On a terminal the progress bar shows progress; stderr keeps warnings only.
    let stderr_level = if terminal { "warn" } else { "info" };
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                // Colours only on a terminal: actor logs and redirected output stay plain text.
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                .with_writer(std::io::stderr)
                .with_filter(env(stderr_level)),
        )
        .with(
            tracing_subscriber::fmt::layer()
                .with_ansi(false)
                .with_writer(Mutex::new(file))
                .with_filter(env("info")),
        )
        .with(handshake_log(listening))
        .init();
    Ok(())
}

/// Listening on a network: refused peers are logged by address.
#[cfg(feature = "remote")]
fn handshake_log<S>(listening: bool) -> Option<impl tracing_subscriber::Layer<S>>
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    listening.then(zenoh::handshakes::layer)
}

#[cfg(not(feature = "remote"))]
fn handshake_log(_: bool) -> Option<tracing_subscriber::layer::Identity> {
    None
}

/// How remote actors are served (`--listen`).
#[cfg(feature = "remote")]
type Remote = ZenohSettings;
/// Nothing: `--listen` was refused at the start (see [`protocol::transport::require_remote`]).
#[cfg(not(feature = "remote"))]
type Remote = std::convert::Infallible;

/// Remote actors: the token (created once nothing can refuse the start any more) and the
/// zenoh settings, when `--listen` was given.
#[cfg(feature = "remote")]
fn remote_settings(args: &Args, out: &Path, service: &str) -> Result<Option<Remote>> {
    if args.listen.is_empty() {
        return Ok(None);
    }
    let token_path = args.token.clone().unwrap_or_else(|| out.join("token"));
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let token = zenoh::read_or_create_token(&token_path)?;
    let tls = if args.tls {
        Some(learner_tls(args, out)?)
    } else {
        None
    };
    let (scheme, pin) = match &tls {
        Some(files) => ("tls", format!(" --tls {}", files.certificate.display())),
        None => ("tcp", String::new()),
    };
    eprintln!(
        "learner: remote actors join with `actor --id N --service {service} --connect {scheme}/<this host>:<port> --token {}{pin} --config {}` (ids distinct from the {} spawned here)",
        token_path.display(),
        out.join("config.toml").display(),
        args.spawn_actors
    );
    Ok(Some(ZenohSettings {
        listen: args.listen.clone(),
        tls,
        ..ZenohSettings::new(service.to_string(), token)
    }))
}

/// The learner's TLS certificate and key (`--tls`): read and checked, or created for this
/// host's names and `--tls-name`.
#[cfg(feature = "remote")]
fn learner_tls(args: &Args, out: &Path) -> Result<zenoh::ZenohTls> {
    let certificate = args
        .tls_cert
        .clone()
        .unwrap_or_else(|| out.join(zenoh::tls::CERTIFICATE_FILE));
    let private_key = args
        .tls_key
        .clone()
        .unwrap_or_else(|| out.join(zenoh::tls::PRIVATE_KEY_FILE));
    let mut names = zenoh::tls::local_names();
    for name in &args.tls_name {
        if !names.contains(name) {
            names.push(name.clone());
        }
    }
    match zenoh::tls::read_or_create_learner_certificate(&certificate, &private_key, &names)? {
        Some(names) => tracing::info!(
            certificate = %certificate.display(),
            names = %names.join(", "),
            "TLS: created the learner's certificate; actors connect to one of these names"
        ),
        None => tracing::info!(
            certificate = %certificate.display(),
            "TLS: using the learner's certificate"
        ),
    }
    Ok(zenoh::ZenohTls::learner(certificate, private_key))
}

#[cfg(not(feature = "remote"))]
fn remote_settings(_: &Args, _: &Path, _: &str) -> Result<Option<Remote>> {
    Ok(None)
}

/// Trains with the local actors over iceoryx2 and the remote ones over zenoh.
#[cfg(feature = "remote")]
fn train_with_remote(
    opts: TrainOptions,
    settings: IpcSettings,
    remote: Remote,
) -> Result<crate::TrainSummary, LearnerError> {
    crate::train(
        opts,
        move || {
            Ok(Both::new(
                IpcLearner::new(&settings)?,
                ZenohLearner::new(&remote)?,
            ))
        },
        &mut |_| {},
    )
}

#[cfg(not(feature = "remote"))]
fn train_with_remote(
    _: TrainOptions,
    _: IpcSettings,
    remote: Remote,
) -> Result<crate::TrainSummary, LearnerError> {
    match remote {}
}

fn learner_epoch() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    nanos ^ (u64::from(std::process::id()) << 40)
}

/// Starts actor `id` as a child process and restarts it if it dies before the run ends.
#[allow(clippy::too_many_arguments)]
async fn supervise_actor(
    id: u32,
    bin: PathBuf,
    prefix: Option<&'static str>,
    service: String,
    config: PathBuf,
    log: PathBuf,
    stop: Arc<AtomicBool>,
    mut done: watch::Receiver<bool>,
) {
    let mut restarts = 0u32;
    let learner_pid = std::process::id() as libc::pid_t;
    loop {
        let stderr = match File::options().create(true).append(true).open(&log) {
            Ok(f) => f,
            Err(e) => {
                tracing::error!(actor = id, log = %log.display(), error = %e, "cannot open the actor's log");
                return;
            }
        };
        let mut command = tokio::process::Command::new(&bin);
        let spawned = command
            .args(prefix)
            .args(["--id", &id.to_string(), "--service", &service])
            .arg("--config")
            .arg(&config)
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(stderr)
            // Its own process group: a Ctrl-C at the terminal reaches only the learner, which
            // checkpoints and then shuts the actors down in order.
            .process_group(0)
            .kill_on_drop(true);
        // SAFETY: the hook only calls async-signal-safe functions (prctl, getppid, _exit).
        let spawned = unsafe { spawned.pre_exec(move || die_with_parent(learner_pid)) }.spawn();
        let mut child = match spawned {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(actor = id, bin = %bin.display(), error = %e, "cannot start the actor");
                return;
            }
        };
        tracing::info!(actor = id, pid = child.id().unwrap_or(0), log = %log.display(), "actor process started");
        tokio::select! {
            status = child.wait() => {
                // A clean exit is the learner's shutdown (or a signal the actor handled).
                let clean = status.as_ref().is_ok_and(|s| s.success());
                if clean || stop.load(Ordering::Relaxed) || *done.borrow() {
                    return;
                }
                restarts += 1;
                tracing::warn!(actor = id, status = ?status.ok(), restarts, "actor process exited during the run; restarting it in 2 s (see its log)");
                if restarts > 10 {
                    tracing::error!(actor = id, "actor keeps dying; not restarting it again");
                    return;
                }
                tokio::time::sleep(Duration::from_secs(2)).await;
            }
            _ = done.changed() => {
                // The learner has shut the run down; give the actor time to leave.
                if tokio::time::timeout(Duration::from_secs(10), child.wait()).await.is_err() {
                    tracing::warn!(actor = id, "actor did not exit after the shutdown; killing it");
                    let _ = child.kill().await;
                }
                return;
            }
        }
    }
}

/// In a spawned actor between fork and exec: it gets SIGTERM (and leaves) when the learner
/// dies, however it dies, so no actor outlives its learner; if the learner is already gone,
/// it does not start at all.
fn die_with_parent(learner_pid: libc::pid_t) -> std::io::Result<()> {
    // SAFETY: prctl(PR_SET_PDEATHSIG) and getppid have no memory-safety preconditions.
    if unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    if unsafe { libc::getppid() } != learner_pid {
        return Err(std::io::Error::other(
            "the learner exited before its actor started",
        ));
    }
    Ok(())
}

/// The flags that only make sense together, refused before anything else is read.
fn check_flags(args: &Args) -> Result<()> {
    if args.transport == Transport::Inproc && args.spawn_actors == 0 {
        bail!("--transport inproc runs the actors as threads of the learner: --spawn-actors must be ≥ 1 (external actors need --transport iceoryx2)");
    }
    if args.transport == Transport::Inproc && !args.listen.is_empty() {
        bail!(
            "--listen serves remote actors beside the iceoryx2 ones: it needs --transport iceoryx2"
        );
    }
    if args.listen.is_empty() && args.token.is_some() {
        bail!("--token is the secret of remote actors: it needs --listen");
    }
    if args.listen.is_empty() && args.tls {
        bail!("--tls protects the links of remote actors: it needs --listen tls/HOST:PORT");
    }
    if !args.listen.is_empty() {
        protocol::transport::require_remote("--listen", "learner", cfg!(feature = "remote"))?;
    }
    Ok(())
}

/// Everything that can refuse the start, checked before anything is written to the run
/// directory: the configuration, the checkpoint (read in full), a fresh start into an existing
/// run, a foreign or tamperable iceoryx2 directory (before actors are spawned), another learner
/// on the service, and another learner owning the directory. On success, the locks held.
async fn claim(
    opts: &TrainOptions,
    iceoryx2: bool,
) -> Result<Result<(Option<ServiceLock>, RunLock), LearnerError>> {
    // On a thread of its own, as the training: libtorch work on this (the runtime's) thread
    // first made every later update 2× slower (its thread pool state follows the first
    // thread that used it).
    let checked = {
        let opts = opts.clone();
        tokio::task::spawn_blocking(move || crate::train::preflight(&opts)).await?
    };
    let (config, service, out) = (&opts.config, &opts.service, &opts.out_dir);
    Ok(checked
        .and_then(|()| {
            if iceoryx2 {
                let root = actor::ipc_settings(config, service).root;
                ipc::check_root(&root, ipc::effective_uid())?;
            }
            Ok(())
        })
        .and_then(|()| iceoryx2.then(|| ServiceLock::acquire(service)).transpose())
        .and_then(|service_lock| Ok((service_lock, RunLock::acquire(out)?))))
}

/// `--spawn-actors` actor processes, each supervised (restarted if it dies, stopped at the
/// end); the resolved config is written first, since the actors read it.
fn spawn_actor_processes(
    args: &Args,
    config: &RunConfig,
    out: &Path,
    service: &str,
    stop: &Arc<AtomicBool>,
    done: &watch::Receiver<bool>,
) -> Result<Vec<tokio::task::JoinHandle<()>>> {
    let mut supervisors = Vec::new();
    if args.spawn_actors == 0 {
        return Ok(supervisors);
    }
    let (bin, prefix) = actor_command(args)?;
    // The learner writes the resolved config before it opens the transport, so the actors,
    // which read it, are started once it exists.
    let config_path = out.join("config.toml");
    std::fs::write(&config_path, config.to_toml_string())
        .with_context(|| format!("writing {}", config_path.display()))?;
    for id in 0..args.spawn_actors as u32 {
        supervisors.push(tokio::spawn(supervise_actor(
            id,
            bin.clone(),
            prefix,
            service.to_string(),
            config_path.clone(),
            out.join(format!("actor-{id}.log")),
            Arc::clone(stop),
            done.clone(),
        )));
    }
    Ok(supervisors)
}

/// `count` actors as threads of this process, on `hub`'s in-process transport.
fn spawn_actor_threads(
    hub: &InProcessHub,
    count: usize,
    config: &RunConfig,
    stop: &Arc<AtomicBool>,
) -> Vec<std::thread::JoinHandle<()>> {
    (0..count as u32)
        .map(|id| {
            let mut port = hub.actor();
            let (config, stop) = (config.clone(), Arc::clone(stop));
            std::thread::spawn(move || {
                let settings = actor::ActorSettings::from_config(&config, id);
                if let Err(e) = actor::run(&mut port, &config, &settings, &stop) {
                    tracing::error!(actor = id, error = %e, "actor thread failed");
                }
            })
        })
        .collect()
}

async fn run(args: Args) -> Result<ExitCode> {
    check_flags(&args)?;
    let (config, checkpoint, out) = resolve(&args)?;
    let service = args
        .service
        .clone()
        .unwrap_or_else(|| ownership::default_service(&out));
    let stop = Arc::new(AtomicBool::new(false));
    let mut opts = TrainOptions {
        config: config.clone(),
        out_dir: out.clone(),
        resume: checkpoint,
        learner_epoch: learner_epoch(),
        service: service.clone(),
        stop: Arc::clone(&stop),
        progress: Progress::Auto,
        run_lock: None,
        tensorboard: !args.no_tensorboard,
        fault: None,
    };
    let iceoryx2 = args.transport == Transport::Iceoryx2;
    let _service_lock = match claim(&opts, iceoryx2).await? {
        Ok((service_lock, run_lock)) => {
            opts.run_lock = Some(Arc::new(run_lock));
            service_lock
        }
        Err(e) => return report(Err(e), &out),
    };
    let terminal = std::io::stderr().is_terminal();
    init_logging(&out, terminal, !args.listen.is_empty())?;
    handle_signals(Arc::clone(&stop));
    if iceoryx2 && args.spawn_actors == 0 {
        eprintln!(
            "learner: waiting for actors; start each with `actor --id N --service {service} --config {}`",
            out.join("config.toml").display()
        );
    }
    let remote = remote_settings(&args, &out, &service)?;
    let (done_tx, done_rx) = watch::channel(false);
    let mut supervisors = Vec::new();
    let mut threads = Vec::new();
    let result = match args.transport {
        Transport::Iceoryx2 => {
            supervisors = spawn_actor_processes(&args, &config, &out, &service, &stop, &done_rx)?;
            let settings = actor::ipc_settings(&config, &service);
            tokio::task::spawn_blocking(move || match remote {
                None => crate::train(opts, move || IpcLearner::new(&settings), &mut |_| {}),
                Some(remote) => train_with_remote(opts, settings, remote),
            })
            .await?
        }
        Transport::Inproc => {
            let hub = InProcessHub::new();
            threads = spawn_actor_threads(&hub, args.spawn_actors, &config, &stop);
            tokio::task::spawn_blocking(move || {
                crate::train(opts, move || Ok(hub.learner()), &mut |_| {})
            })
            .await?
        }
    };
    let _ = done_tx.send(true);
    for s in supervisors {
        let _ = s.await;
    }
    for t in threads {
        let _ = t.join();
    }
    report(result, &out)
}

/// Signals this close together are one request to stop (see [`handle_signals`]).
const SAME_SIGNAL: std::time::Duration = std::time::Duration::from_millis(500);

/// SIGINT / SIGTERM set `stop` (the run checkpoints and ends); a second one exits at once,
/// unless it comes within [`SAME_SIGNAL`] of the first: `timeout -s INT` and `kill -INT -PGID`
/// deliver one interrupt to the process and again to its process group, which is one request.
fn handle_signals(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut int), Ok(mut term)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
        ) else {
            tracing::error!("cannot install signal handlers");
            return;
        };
        let mut first: Option<std::time::Instant> = None;
        loop {
            tokio::select! { _ = int.recv() => {}, _ = term.recv() => {} }
            if first.is_some_and(|t| t.elapsed() < SAME_SIGNAL) {
                continue;
            }
            first.get_or_insert_with(std::time::Instant::now);
            if stop.swap(true, Ordering::Relaxed) {
                eprintln!("learner: second interrupt, exiting now");
                std::process::exit(130);
            }
            tracing::warn!("interrupted: abandoning the current round, writing a checkpoint (interrupt again to exit at once)");
        }
    });
}

/// The executable actors are started as: `--actor-bin`, the `actor` binary next to this one
/// (only when this one is the `learner` binary: beside another program, such as the tests'
/// multi-call binary, an `actor` may be of another build), or this executable in its actor
/// mode (`learner actor ...`, what `cargo run -p learner` has, since it builds no actor binary).
fn actor_command(args: &Args) -> Result<(PathBuf, Option<&'static str>)> {
    let own = std::env::current_exe()?;
    match &args.actor_bin {
        Some(b) if b.is_file() => Ok((b.clone(), None)),
        Some(b) => bail!(
            "--actor-bin {}: no such file; build it with cargo build --release -p actor",
            b.display()
        ),
        None => {
            let next_to = own
                .parent()
                .context("the learner's executable has no directory")?
                .join("actor");
            let is_learner = own.file_stem().is_some_and(|n| n == "learner");
            if is_learner && next_to.is_file() {
                Ok((next_to, None))
            } else {
                tracing::info!(
                    "no actor binary next to the learner; starting actors as `learner actor ...`"
                );
                Ok((own, Some("actor")))
            }
        }
    }
}

/// Says how the run ended, with the hints a person at the command line needs.
fn report(result: Result<crate::TrainSummary, LearnerError>, out: &Path) -> Result<ExitCode> {
    match result {
        Ok(summary) => {
            let last = summary.last.map_or(String::new(), |r| {
                format!(
                    "; last update: mean return {:.3}, fairness {:.3}, energy {:.2} kJ",
                    r.mean_return, r.mean_final_fairness, r.mean_energy_kj
                )
            });
            eprintln!(
                "learner: {} after {} updates, {} episodes, {} env steps{last}. Run directory: {}",
                match summary.exit {
                    Exit::Finished => "finished",
                    Exit::Interrupted => "interrupted",
                },
                summary.updates,
                summary.episodes,
                summary.env_steps,
                out.display()
            );
            Ok(ExitCode::SUCCESS)
        }
        Err(e @ LearnerError::NoActors { .. }) => {
            let LearnerError::NoActors {
                checkpoint,
                service,
                config,
                ..
            } = &e
            else {
                unreachable!()
            };
            tracing::error!("{e}");
            eprintln!(
                "learner: error: {e}. Start actors with `actor --id 0 --service {service} --config {}` \
                 (or run `learner --spawn-actors N`), then `--resume {}`",
                config.display(),
                checkpoint.display()
            );
            Ok(ExitCode::from(3))
        }
        Err(LearnerError::RunExists { dir }) => {
            bail!(
                "{} already holds a run; resume it with --resume {0} or choose another --out",
                dir.display()
            )
        }
        Err(e) => Err(e.into()),
    }
}

/// The `learner` command on `args` (the program's name first, as `std::env::args_os`).
pub fn main(args: Vec<OsString>) -> ExitCode {
    crate::configure_allocator();
    // `learner actor ...` is an actor process (see `supervise_actor`).
    if args.get(1).is_some_and(|a| a == "actor") {
        return actor::cli::main(args.into_iter().skip(1));
    }
    let args = Args::parse_from(args);
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("learner: error: cannot start the tokio runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(args)) {
        Ok(code) => code,
        Err(e) => {
            let message = run_config::error_chain(e.as_ref());
            tracing::error!("{message}");
            eprintln!("learner: error: {message}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn timestamps_are_utc_calendar_dates() {
        assert_eq!(super::timestamp(0), "19700101-000000");
        assert_eq!(super::timestamp(1_781_398_861), "20260614-010101");
    }
}
