//! `swarmrl-tests COMMAND ARGS...`: the workspace's commands in one executable, for the
//! process-level tests (`tests/tests/integration`): `learner`, `actor`, `eval`, `report`,
//! `study-table` and `export`, each exactly its binary's code (`learner::cli::main`, ...). A
//! learner started this way starts its actors as `swarmrl-tests actor ...`.

use std::ffi::OsString;
use std::process::ExitCode;

fn main() -> ExitCode {
    // The command's arguments, its own name first, as its binary would see them.
    let args: Vec<OsString> = std::env::args_os().skip(1).collect();
    let Some(command) = args.first().and_then(|c| c.to_str()).map(str::to_owned) else {
        eprintln!("usage: swarmrl-tests learner|actor|eval|report|study-table|export ARGS...");
        return ExitCode::from(2);
    };
    match command.as_str() {
        "learner" => learner::cli::main(args),
        "actor" => actor::cli::main(args),
        "eval" => experiments::cli::eval::main(args),
        "report" => experiments::cli::report::main(args),
        "study-table" => experiments::cli::study_table::main(args),
        "export" => experiments::cli::export::main(args),
        other => {
            eprintln!("swarmrl-tests: unknown command `{other}`");
            ExitCode::from(2)
        }
    }
}
