//! The binaries' commands, as library functions taking their arguments: `eval`, `export`,
//! `report` and `study-table` are thin mains over these, and so is the whole-loop tests'
//! multi-call binary (`swarmrl-tests`), which runs them built with the features it needs.

pub mod eval;
pub mod export;
pub mod report;
pub mod study_table;
