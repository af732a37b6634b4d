//! One binary for the learner's integration tests: each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

mod cli;
mod membership;
mod ownership;
mod reconciliation;
mod transport_multiprocess;
