//! Episodes in the R2R-CE format, the VLN-CE metrics, and R2R-style instruction
//! generation from a semantic route description.
//!
//! This crate is evaluator-side and data-only: it knows positions and goals, so its
//! episode types must never be handed to the agent. The agent sees only the
//! instruction text (through the Environment contract).
//!
//! - [`format`](mod@format): serde types, readers, writers and validation for R2R-CE episode and
//!   ground-truth files; Habitat yaw/quaternion helpers.
//! - [`metrics`]: NE, success, oracle success, SPL, nDTW, SDTW per episode and their
//!   aggregates.
//! - [`instruction`]: deterministic R2R-style English instructions from a
//!   [`route::Route`].

pub mod error;
pub mod format;
pub mod instruction;
pub mod metrics;
pub mod route;

pub use error::{EpisodesError, Result};
