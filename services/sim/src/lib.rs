//! `navi-sim`: the built-in indoor simulator as a service.
//!
//! Two contracts, deliberately separate: the agent-facing `navi.v1.Environment`
//! (RGB frames, the instruction, action counters: nothing else), and the
//! evaluator-side `navi.v1.Evaluator` (metrics, the true trajectory, a top-down map).
//! The built-in benchmark's episodes are generated from seeds in the R2R-CE format;
//! R2R-CE files on disk are read by the same loader, and episodes whose scene the
//! built-in simulator cannot build (Matterport3D) are refused with a clear error.
//!
//! It must never put a pose, depth, label map or geodesic distance into an
//! Environment response.

pub mod benchmark;
pub mod config;
pub mod oracle;
pub mod service;
pub mod sessions;

pub use config::SimConfig;
pub use service::{Sim, SimService, run, run_with_oracle};
