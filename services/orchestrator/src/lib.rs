//! The orchestrator: the Navi-Agent loop (decompose, select a target, move by point
//! tracking, associate, verify, explore) over the service cluster, and the sink that
//! commits its cycles to the store. Scoring finished episodes is evaluation-side:
//! the runner lives in navi-eval.
//!
//! The loop talks to a body only through the [`Body`] trait, whose simulator
//! implementation holds an `Environment` client and nothing else: the loop has no way
//! to reach the Evaluator, a pose or a depth value.

pub mod agent;
pub mod body;
pub mod graph;
pub mod ground;
pub mod jpeg;
pub mod metrics;
pub mod plan;
pub mod record;

pub use agent::{AgentConfig, AgentError, EpisodeOutcome, Services, run_episode, run_episode_with};
pub use body::{Body, EnvironmentBody};
