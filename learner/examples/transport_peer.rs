//! A stand-in actor for transport tests and diagnostics: joins a run's iceoryx2 services,
//! waits for weights, then streams small fragments and heartbeats until the learner shuts it
//! down. It rejoins when a new learner epoch appears, as a real actor does.
//!
//! `transport-peer --prefix swarmrl/run --id 0 --config-hash 1234 [--interval-ms 20]`
//!
//! Prints one line per event on stdout (`joined`, `weights epoch=E version=V`, `shutdown`),
//! which the multi-process tests read.

use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use protocol::transport::ipc::{IpcActor, IpcSettings};
use protocol::transport::{ActorPort, Received};
use protocol::{Control, Fragment, FragmentInfo, Message, Outgoing, PROTOCOL_VERSION};
use trajectory::Dims;

const HEARTBEAT_EVERY: Duration = Duration::from_millis(250);

struct Args {
    prefix: String,
    id: u32,
    config_hash: u64,
    interval: Duration,
}

fn parse_args() -> Result<Args> {
    let mut prefix = None;
    let mut id = None;
    let mut config_hash = None;
    let mut interval = Duration::from_millis(20);
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().with_context(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--prefix" => prefix = Some(value),
            "--id" => id = Some(value.parse().with_context(|| format!("--id {value:?}"))?),
            "--config-hash" => {
                config_hash = Some(
                    value
                        .parse()
                        .with_context(|| format!("--config-hash {value:?}"))?,
                )
            }
            "--interval-ms" => {
                interval = Duration::from_millis(
                    value
                        .parse()
                        .with_context(|| format!("--interval-ms {value:?}"))?,
                )
            }
            other => bail!("unknown argument {other:?}"),
        }
    }
    Ok(Args {
        prefix: prefix.context("--prefix is required")?,
        id: id.context("--id is required")?,
        config_hash: config_hash.context("--config-hash is required")?,
        interval,
    })
}

fn say(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

fn fragment(info: FragmentInfo) -> Fragment {
    let (num_envs, num_steps) = (2, 8);
    let dims = Dims {
        num_uavs: 3,
        num_subcarriers: 3,
        num_users: 9,
        observation_len: 37,
    };
    let rows = num_envs * num_steps;
    let mut f = Fragment::with_capacity(info, dims, num_envs, num_steps);
    f.env_ids = vec![0, 1];
    f.batch.transitions.observations = (0..rows * 37).map(|i| (i % 100) as f32 / 100.0).collect();
    f.batch.transitions.assignments = (0..rows * 9).map(|i| (i % 10) as u16).collect();
    f.batch.transitions.continuous = vec![0.5; rows * 21];
    f.batch.transitions.log_probs = vec![-1.0; rows * 3];
    f.batch.transitions.start_masks = vec![0; rows];
    f.batch.transitions.rewards = vec![0.1; rows];
    f.batch.transitions.dones = vec![0; rows];
    f.batch.next_observations = vec![0.5; 2 * 37];
    f
}

fn run(args: Args) -> Result<()> {
    let settings = IpcSettings::new(&args.prefix);
    let mut port = IpcActor::new(&settings, args.id).context("opening the iceoryx2 services")?;
    // This process's identity (as the real actor draws it): the pid and the time suffice.
    let nonce = u64::from(std::process::id()) << 32
        ^ std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
    let join = Control::Join {
        protocol_version: PROTOCOL_VERSION,
        config_hash: args.config_hash,
        actor_id: args.id,
        nonce,
        process_id: std::process::id(),
        num_envs: 2,
    };
    let mut weights: Option<(u64, u64)> = None;
    let mut sequence = 0u64;
    let mut last_heartbeat = Instant::now();
    let mut joined = false;
    loop {
        if !joined {
            joined = port.send(&Outgoing::control(&join))?.delivered();
            if joined {
                say("joined");
            }
        }
        if let Some(received) = port.recv(args.interval)? {
            match received.decode(args.config_hash) {
                Ok(Message::Weights(w)) => {
                    if weights.map(|(epoch, _)| epoch) != Some(w.info.learner_epoch) {
                        // A new learner: join it; fragments of the old epoch are not sent.
                        joined = false;
                    }
                    weights = Some((w.info.learner_epoch, w.info.policy_version));
                    say(&format!(
                        "weights epoch={} version={}",
                        w.info.learner_epoch, w.info.policy_version
                    ));
                }
                Ok(Message::Control(Control::Shutdown { .. })) => {
                    let leave = Control::Leave {
                        actor_id: args.id,
                        nonce,
                    };
                    let _ = port.send(&Outgoing::control(&leave));
                    say("shutdown");
                    return Ok(());
                }
                Ok(Message::Control(Control::Refused {
                    actor_id,
                    nonce: refused,
                    reason,
                })) if actor_id == args.id && refused == nonce => {
                    say("refused");
                    anyhow::bail!("the learner refused this actor: {reason}");
                }
                Ok(Message::Control(Control::Refused { .. })) => {}
                Ok(other) => tracing::warn!(?other, "unexpected message"),
                Err(e) => tracing::warn!(error = %e, "rejected a message"),
            }
        }
        let Some((learner_epoch, policy_version)) = weights else {
            continue;
        };
        if !joined {
            continue;
        }
        let f = fragment(FragmentInfo {
            actor_id: args.id,
            learner_epoch,
            policy_version,
            sequence,
            config_hash: args.config_hash,
            nonce,
        });
        if port.send(&Outgoing::Fragment(&f))?.delivered() {
            sequence += 1;
        } else {
            port.maintain()?;
        }
        if last_heartbeat.elapsed() >= HEARTBEAT_EVERY {
            last_heartbeat = Instant::now();
            let heartbeat = Control::Heartbeat {
                actor_id: args.id,
                nonce,
                config_hash: args.config_hash,
                process_id: std::process::id(),
                num_envs: 2,
                learner_epoch,
                policy_version,
                fragments_sent: sequence,
            };
            port.send(&Outgoing::control(&heartbeat))?;
        }
    }
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    match parse_args().and_then(run) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("transport-peer: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
