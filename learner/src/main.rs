//! `learner`: trains MAHPPO-AM with actors over iceoryx2 shared memory; see `learner::cli`.

fn main() -> std::process::ExitCode {
    learner::cli::main(std::env::args_os().collect())
}
