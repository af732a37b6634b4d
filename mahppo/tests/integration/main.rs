//! One binary for MAHPPO-AM's integration tests: each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

mod checkpoint;
mod entity;
mod gae;
mod imitation;
mod model;
mod policy;
