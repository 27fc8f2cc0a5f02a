//! The `navi` command's library side: the in-process cluster the demo and the tests
//! start. The binary (`src/main.rs`) parses arguments and prints.

pub mod cluster;
pub mod sweep;
