//! Episodes in the R2R-CE format, the VLN-CE metrics, and R2R-style instruction
//! generation from a semantic route description.
//!
//! This crate is evaluator-side and data-only: it knows positions and goals, so its
//! episode types must never be handed to the agent. The agent sees only the
//! instruction text (through the Environment contract).

pub mod route;
