//! One binary for the experiments' integration tests (eval, report, export): each file a module, so a test build links one
//! executable per crate instead of one per file (issue 40: the test build's links).

mod eval;
mod export;
mod report;
