//! The inputs and outputs of reasoning calls, as this crate sees them.

use navi_domain::{AssociationKind, CallCost, Scan, SubGoal, Verdict, View};
use serde::{Deserialize, Serialize};

/// Bounds on request text the service accepts.
pub const MAX_MEMORY_SUMMARY_CHARS: usize = 8_000;
pub const MAX_HISTORY_ENTRIES: usize = 64;
pub const MAX_HISTORY_ENTRY_CHARS: usize = 1_000;

/// One view in a ranking, best first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankedView {
    pub view_index: u32,
    pub score: f32,
    pub reason: String,
}

/// The refined pick among three views.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    pub best_index: u32,
    /// (x, y) in pixels of the chosen view, when the backbone gives a point.
    pub target_point_px: Option<(f32, f32)>,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    pub verdict: Verdict,
    pub rationale: String,
}

/// What a place looks like in words.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Signature {
    pub room_type: String,
    pub room_confidence: f32,
    pub objects: Vec<String>,
    pub description: String,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RankViewsInput {
    pub sub_goal: SubGoal,
    pub scan: Scan,
    pub memory_summary: String,
    pub excluded_views: Vec<u32>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RefineInput {
    pub sub_goal: SubGoal,
    pub views: Vec<View>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct VerifyInput {
    pub sub_goal: SubGoal,
    pub association: AssociationKind,
    pub visit: Option<Scan>,
    pub semantics: Option<Signature>,
    pub history: Vec<String>,
}

/// A reasoning result with what it cost.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply<T> {
    pub value: T,
    pub call: CallCost,
}

/// Per-call switches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CallOptions {
    pub use_cache: bool,
}

impl Default for CallOptions {
    fn default() -> Self {
        CallOptions { use_cache: true }
    }
}
