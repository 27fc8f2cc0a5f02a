//! The package's integration tests, one test binary (each file a module): one link
//! and one copy of the dependencies' generic code instead of one per file.
//! `cargo test -p PKG --test integration MODULE::` runs one file's tests.

mod common;
mod missions_common;
mod procs;

mod backtrack;
mod demo;
mod deploy_config;
mod health;
mod missions;
mod missions_api;
mod missions_cli;
mod perception;
mod processes;
mod resume;
mod sweep_kill;
mod telemetry;
mod worker_follow;
