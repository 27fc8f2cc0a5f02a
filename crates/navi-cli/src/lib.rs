//! The `navi` command's library side: its argument definitions, the in-process
//! cluster the demo and the tests start, sweeps and health checks. The binary
//! (`src/main.rs`) dispatches and prints.

pub mod backtrack_eval;
pub mod cli;
pub mod cluster;
pub mod compare;
pub mod health;
pub mod live;
pub mod missions;
pub mod sweep;
