//! `export --policy CHECKPOINT_OR_RUN --out DIR`
//!
//! Writes a checkpoint's actor networks as a deployable policy: `DIR/policy.safetensors` and
//! `DIR/policy.json` (observation layout, action squashes, a check vector); see
//! `crate::export`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

/// Exports a trained policy (the actors only) for deployment.
#[derive(Debug, Parser)]
#[command(name = "export", version, about)]
struct Args {
    /// A checkpoint directory, or a run directory (its newest checkpoint).
    #[arg(long)]
    policy: PathBuf,
    /// Output directory (not a run directory).
    #[arg(long)]
    out: PathBuf,
}

fn run(args: Args) -> Result<()> {
    mahppo::runtime::configure(1);
    let json = crate::export::export(&args.policy, &args.out)?;
    eprintln!(
        "export: {} ({} updates, {}) → {}/{{{}, {}}}",
        json.checkpoint.display(),
        json.updates,
        json.model.algo.name(),
        args.out.display(),
        crate::export::POLICY_FILE,
        crate::export::POLICY_JSON
    );
    Ok(())
}

/// The `export` command on `args` (the program's name first, as `std::env::args_os`).
pub fn main(args: Vec<std::ffi::OsString>) -> ExitCode {
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("export: error: {}", run_config::error_chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
