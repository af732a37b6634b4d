//! `report`: see `experiments::cli::report`.

fn main() -> std::process::ExitCode {
    experiments::cli::report::main(std::env::args_os().collect())
}
