//! `actor --id I --service NAME [--config FILE] [--envs E] [--seed S]`: one actor process of a
//! swarmrl run, talking to the learner over iceoryx2 shared memory (see `actor::cli`).

fn main() -> std::process::ExitCode {
    actor::cli::main(std::env::args_os())
}
