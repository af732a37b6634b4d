//! One binary for the protocol's integration tests: each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

#[path = "../common/mod.rs"]
mod common;
mod ipc_root;
mod messages;
mod transport_suite;
