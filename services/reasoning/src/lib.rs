//! The reasoning service: Decompose, RankViews, RefineView, VerifyProgress and
//! Describe over a named backbone, either an OpenAI-compatible VLM (real prompts,
//! images as base64 parts, replies read as real models write them and validated,
//! failures sorted by cause (refused, truncated, invalid after one repair), retries,
//! per-backbone concurrency and rate limits, costs, a Redis response cache) or the
//! built-in rule-based backbone `navi-rules`. The crate also holds the VLM emulator
//! that speaks the same protocol (the decomposition report over episode files is in
//! `navi-eval`).
//!
//! It must never hold state that outlives a request beyond the cache (it is
//! stateless and scales by replicas), never log an API key, and never fail a call
//! because Redis is down.

pub mod backbone;
pub mod config;
pub mod emulator;
pub mod error;
pub mod limiter;
pub mod metrics;
pub mod model;
pub mod openai;
pub mod perception;
pub mod prompts;
pub mod reply;
pub mod rules;
pub mod service;

pub use backbone::{Reasoner, Registry};
pub use config::{BackboneConfig, ReasoningConfig};
pub use error::ReasoningError;
pub use service::{evidence_from_config, run, run_with_evidence};
