//! `export`: see `experiments::cli::export`.

fn main() -> std::process::ExitCode {
    experiments::cli::export::main(std::env::args_os().collect())
}
