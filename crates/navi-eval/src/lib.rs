//! `navi-eval`: the evaluation side of Navi, kept out of the agent-side crates.
//!
//! Everything here may read episode files, hold an `Evaluator` client or use the
//! simulator's privileged data (poses, depth, labels, geodesics), and nothing on the
//! agent side may depend on it: the agent-side crates (orchestrator, reasoning,
//! localnav, place, perception, missions) list neither navi-world, navi-sim,
//! navi-episodes nor this crate outside `[dev-dependencies]`, and
//! `tests/integration/crate_graph.rs` reads `cargo metadata` to keep it so.
//!
//! - [`runner`]: runs an episode with the loop (which gets an `Environment` body and
//!   the agent services only), then, after the loop returns, asks the Evaluator for
//!   metrics and files the episode under the failure ladder.
//! - [`sweep`]: sweeps as durable jobs in the store and the [`sweep::Worker`] that
//!   runs them through the runner; [`report`]: a sweep's tables from the store;
//!   [`stats`]: the failure ladder, 95 % intervals and paired tests; [`compare`]:
//!   arms of one sweep or of two compared episode by episode.
//! - [`localnav`], [`place`], [`perception`]: the simulator evaluations and
//!   benchmarks of those services (privileged data chooses targets and measures
//!   outcomes; the services receive RGB only). [`decompose`]: the decomposition
//!   report over a file of R2R-CE episodes.
//! - [`conformance`]: the contract suite an environment adapter runs
//!   (`navi conformance --environment URL`).

pub mod compare;
pub mod conformance;
pub mod decompose;
pub mod localnav;
pub mod perception;
pub mod place;
pub mod profile;
pub mod progress;
pub mod report;
pub mod runner;
pub mod stats;
pub mod sweep;

pub use decompose::{decompose_report, decompose_report_for};
