//! The package's integration tests, one test binary (each file a module): one link
//! and one copy of the dependencies' generic code instead of one per file.
//! `cargo test -p PKG --test integration MODULE::` runs one file's tests.

// The perception tests' tiny stand-in models.
#[path = "../../../../services/perception/tests/integration/common/mod.rs"]
mod common;

mod conformance;
mod crate_graph;
mod decompose_report;
mod localnav_simulator;
mod perception_eval;
mod place_evaluation;
