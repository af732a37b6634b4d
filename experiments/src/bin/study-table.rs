//! `study-table`: see `experiments::cli::study_table`.

fn main() -> std::process::ExitCode {
    experiments::cli::study_table::main(std::env::args_os().collect())
}
