//! One binary for the environment's integration tests: each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

mod config;
mod env;
mod episode_metrics;
mod golden;
mod no_allocation;
mod properties;
