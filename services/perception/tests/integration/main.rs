//! The package's integration tests, one test binary (each file a module): one link
//! and one copy of the dependencies' generic code instead of one per file.
//! `cargo test -p PKG --test integration MODULE::` runs one file's tests.

mod common;

mod grounding_dino;
mod model;
mod phrases;
mod service;
mod shipped;
