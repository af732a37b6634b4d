//! Recomputes every value of a reference file in the format of `shared/reference/golden.json`
//! with this crate's own functions and prints the worst error per section.
//!
//! `cargo run -p swarm-env --example check_reference -- FILE`; exits 1 when any value is off by
//! more than 1e-9 (relative, absolute near zero), 2 when the file cannot be used.

use std::process::ExitCode;

use swarm_env::reference::{self, ReferenceFile, TOLERANCE};

fn main() -> ExitCode {
    let mut args = std::env::args().skip(1);
    let (Some(path), None) = (args.next(), args.next()) else {
        eprintln!(
            "usage: check_reference FILE   (a file in the format of shared/reference/golden.json)"
        );
        return ExitCode::from(2);
    };
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) => {
            eprintln!("error: cannot read {path}: {e}");
            return ExitCode::from(2);
        }
    };
    let file: ReferenceFile = match serde_json::from_str(&text) {
        Ok(file) => file,
        Err(e) => {
            eprintln!("error: {path} is not a reference file: {e}");
            return ExitCode::from(2);
        }
    };
    let reports = match reference::check(&file) {
        Ok(reports) => reports,
        Err(e) => {
            eprintln!("error: {path}: {e}");
            return ExitCode::from(2);
        }
    };
    let mut all_pass = true;
    println!(
        "{:<22} {:>7} {:>12}  worst value",
        "section", "values", "worst error"
    );
    for r in &reports {
        all_pass &= r.passes();
        let verdict = if r.passes() { "ok" } else { "FAIL" };
        println!(
            "{:<22} {:>7} {:>12.3e}  {verdict} {}",
            r.section, r.values, r.worst_error, r.worst_value
        );
    }
    if all_pass {
        println!("all values within {TOLERANCE:e}");
        ExitCode::SUCCESS
    } else {
        println!("some values are off by more than {TOLERANCE:e}");
        ExitCode::FAILURE
    }
}
