//! `eval`: see `experiments::cli::eval`.

fn main() -> std::process::ExitCode {
    experiments::cli::eval::main(std::env::args_os().collect())
}
