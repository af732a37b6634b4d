//! One binary for the whole loop's integration tests: each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

mod cli_fuzz;
mod common;
mod inproc;
mod multiprocess;
mod zenoh_netns;
