//! `report --runs RUN... --evals DIR... [--bands DIR...] [--frontier DIR...] --out DIR [--notes FILE]`: figures (PNG + SVG) and
//! `report.md` from training runs and evaluations.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::report::frontier::FrontierPoint;
use crate::report::{write_report, Band, EvalRun, ReportInput, TrainingRun};
use anyhow::{Context, Result};
use clap::Parser;

/// Draws the paper's Sec. IV figures and tables from training runs and evaluations.
#[derive(Debug, Parser)]
#[command(name = "report", version, about)]
struct Args {
    /// Training run directories (metrics.csv, episodes.csv, config.toml).
    #[arg(long, num_args = 0..)]
    runs: Vec<PathBuf>,
    /// Evaluation directories (written by `eval`).
    #[arg(long, num_args = 0..)]
    evals: Vec<PathBuf>,
    /// Reference evaluations (e.g. heuristic-loiter, heuristic-fair:0.7) drawn as bands of
    /// mean return ± 95% CI in the time-to-heuristic figure.
    #[arg(long, num_args = 0..)]
    bands: Vec<PathBuf>,
    /// Evaluations drawn as the return–fairness frontier: final fairness against return,
    /// both with 95% intervals (heuristic-fair at several margins, learned policies at
    /// several `--hold-back` margins), with a table of which heuristic points are dominated.
    #[arg(long, num_args = 0..)]
    frontier: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Markdown with hand-written findings, put at the top of the report.
    #[arg(long)]
    notes: Option<PathBuf>,
}

fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        !args.runs.is_empty() || !args.evals.is_empty() || !args.frontier.is_empty(),
        "nothing to report: give --runs, --evals and/or --frontier"
    );
    let runs = args
        .runs
        .iter()
        .map(|d| TrainingRun::read(d).with_context(|| format!("training run {}", d.display())))
        .collect::<Result<Vec<_>>>()?;
    let evals = args
        .evals
        .iter()
        .map(|d| EvalRun::read(d).with_context(|| format!("evaluation {}", d.display())))
        .collect::<Result<Vec<_>>>()?;
    let bands = args
        .bands
        .iter()
        .map(|d| Band::read(d).with_context(|| format!("reference {}", d.display())))
        .collect::<Result<Vec<_>>>()?;
    let frontier = args
        .frontier
        .iter()
        .map(|d| {
            FrontierPoint::read(d).with_context(|| format!("frontier evaluation {}", d.display()))
        })
        .collect::<Result<Vec<_>>>()?;
    let notes = args
        .notes
        .as_ref()
        .map(|p| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display())))
        .transpose()?;
    let figures = write_report(
        &ReportInput {
            runs,
            evals,
            bands,
            frontier,
            notes,
        },
        &args.out,
    )?;
    eprintln!(
        "report: {} figures and report.md in {}",
        figures.len(),
        args.out.display()
    );
    Ok(())
}

/// The `report` command on `args` (the program's name first, as `std::env::args_os`).
pub fn main(args: Vec<std::ffi::OsString>) -> ExitCode {
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("report: error: {}", run_config::error_chain(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
