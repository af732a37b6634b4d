//! `study-table --row LABEL=EVAL_DIR[+EVAL_DIR...] ... [--columns M,M...]
//! [--versus-paper-exploration] [--out FILE]`
//!
//! Writes the markdown table of labelled evaluations (issue 12's study): every metric of their
//! pooled `episodes.csv` (or those `--columns` names) as mean ± 95% CI, one row per `--row`, in
//! the order given.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::table::{columns, markdown_of, parse_row, Row, COLUMNS};
use anyhow::{Context, Result};
use clap::Parser;

/// Tabulates evaluations as markdown.
#[derive(Debug, Parser)]
#[command(name = "study-table", version, about)]
struct Args {
    /// A row: its label and the evaluation directories (holding episodes.csv) pooled in it.
    #[arg(long = "row", value_parser = parse_row, required = true)]
    rows: Vec<(String, Vec<PathBuf>)>,
    /// Only these metrics, in this order (`episodes.csv` names: return, final_fairness,
    /// mean_fairness, energy_kj, ...), after each row's episode count [default: all].
    #[arg(long, value_delimiter = ',')]
    columns: Vec<String>,
    /// Add each row's distance to the paper's Exploration (19.88 kJ, final fairness 0.98).
    #[arg(long)]
    versus_paper_exploration: bool,
    /// Write here instead of standard output.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn run(args: Args) -> Result<()> {
    let rows = args
        .rows
        .iter()
        .map(|(label, dirs)| Row::read(label, dirs))
        .collect::<Result<Vec<_>, _>>()?;
    let shown = if args.columns.is_empty() {
        COLUMNS.to_vec()
    } else {
        columns(&args.columns).map_err(anyhow::Error::msg)?
    };
    let table = markdown_of(&rows, &shown, args.versus_paper_exploration);
    match args.out {
        Some(path) => std::fs::write(&path, table).with_context(|| path.display().to_string())?,
        None => print!("{table}"),
    }
    Ok(())
}

/// The `study-table` command on `args` (the program's name first, as `std::env::args_os`).
pub fn main(args: Vec<std::ffi::OsString>) -> ExitCode {
    match run(Args::parse_from(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "study-table: error: {}",
                run_config::error_chain(e.as_ref())
            );
            ExitCode::FAILURE
        }
    }
}
