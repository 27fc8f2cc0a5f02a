//! Sub-goals and the verdicts of progress verification.

use serde::{Deserialize, Serialize};

/// How a sub-goal is known to be complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CompletionType {
    RoomEnter,
    RoomExit,
    PortalTraverse,
    PortalStop,
    ObjectReach,
    ObjectStop,
    DirectionFollow,
}

/// A direction word of an instruction, relative to the agent's current heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    None,
    Forward,
    Left,
    Right,
    SlightLeft,
    SlightRight,
    Back,
    Up,
    Down,
}

/// One typed step of a decomposed instruction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SubGoal {
    pub index: u32,
    pub text: String,
    pub completion: CompletionType,
    pub entities: Vec<String>,
    pub direction: Direction,
    /// "past", "between", "into", "next to", ... empty when absent.
    pub relation: String,
    /// Ordinal of the entity ("the second door" is 2); None when absent.
    pub ordinal: Option<u32>,
    /// What to look for, phrased for a detector.
    pub visual_query: String,
    pub terminal: bool,
}

/// The verdict of VerifyProgress. Only `Commit` advances the instruction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Commit,
    Intermediate,
    Wrong,
    Uncertain,
}

impl Verdict {
    pub fn advances(self) -> bool {
        matches!(self, Verdict::Commit)
    }
}

/// What one reasoning call cost; recorded with every decision.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CallCost {
    pub backbone: String,
    pub model: String,
    pub prompt_version: String,
    pub latency_ms: u32,
    pub input_tokens: u32,
    pub output_tokens: u32,
    pub cost_usd: f64,
    pub cache_hit: bool,
    /// HTTP requests made, retries and extra rounds included.
    pub attempts: u32,
    /// Requests beyond the first caused by the reply (a repair turn, or the retry
    /// with a larger output budget after a cut).
    #[serde(default)]
    pub extra_rounds: u32,
    /// Tokens of those extra rounds, included in `input_tokens` / `output_tokens`.
    #[serde(default)]
    pub extra_input_tokens: u32,
    #[serde(default)]
    pub extra_output_tokens: u32,
    /// Input tokens served from the provider's prompt cache.
    #[serde(default)]
    pub cached_input_tokens: u32,
}
