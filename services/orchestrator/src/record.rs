//! What one select-move-verify cycle leaves behind, for the store: the loop hands a
//! [`CycleRecord`] to a [`CycleSink`] after every cycle, and the sink commits it in
//! one transaction. A resumed episode restarts from the last committed record: the
//! body is restored by replaying every committed action, the loop state from the
//! record's snapshot.

use navi_domain::Action;

/// An anchor created in this cycle.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct AnchorRecord {
    pub anchor_id: String,
    /// The visit's six views, JPEG.
    pub views_jpeg: Vec<Vec<u8>>,
    /// Scene description (semantic signature) when the reasoning service gave one.
    pub description: String,
    /// The anchor's canonical visit descriptor (protobuf `VisitDescriptor` bytes), which
    /// association needs when the episode is resumed.
    #[serde(default)]
    pub descriptor: Vec<u8>,
}

/// An edge traversed (and stored) in this cycle.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct EdgeRecord {
    pub from_anchor: String,
    pub to_anchor: String,
    pub actions: Vec<Action>,
    /// Keyframes along the edge, JPEG.
    pub keyframes_jpeg: Vec<Vec<u8>>,
}

/// A decision of the loop with its rationale.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct DecisionRecord {
    /// "select", "associate", "verify", "explore", "backtrack", "stop".
    pub kind: String,
    /// The outcome ("commit", "same", "view 3", ...).
    pub outcome: String,
    pub rationale: String,
}

/// One call to the reasoning service (a VLM call, or navi-rules).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CallRecord {
    /// "decompose", "rank_views", "refine", "verify", "describe".
    pub call: String,
    pub backbone: String,
    pub model: String,
    pub prompt_version: String,
    pub latency_ms: u32,
    pub input_tokens: u32,
    pub output_tokens: u32,
    pub cost_usd: f64,
    pub cache_hit: bool,
}

/// A sub-goal of the decomposition (recorded once, with the cycle that follows the
/// decomposition).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SubGoalRecord {
    pub index: u32,
    pub text: String,
    /// The completion type ("room_enter", "stop_at", ...).
    pub completion: String,
    pub terminal: bool,
}

/// A visit (a six-view scan) of an anchor that already existed: `association` is
/// "same", "new" or "ambiguous". A new anchor's own visit is its [`AnchorRecord`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct VisitRecord {
    pub anchor_id: String,
    pub association: String,
    /// The six views, JPEG.
    pub views_jpeg: Vec<Vec<u8>>,
}

/// Wall time of one phase of the cycle, for the latency table of the report.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct TimingRecord {
    /// "select" (target selection), "execute" (local execution), "anchor" (scan,
    /// BuildVisit, Associate, graph update), "verify", "backtrack".
    pub phase: String,
    pub wall_ms: u32,
    /// Actions taken in the phase (per-step latency of "execute").
    pub steps: u32,
}

/// Everything one cycle produced.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct CycleRecord {
    /// 0-based cycle number within the episode.
    pub cycle: u32,
    /// The sub-goal being worked on when the cycle ended.
    pub sub_goal_index: u32,
    /// Actions executed on the body during this cycle, in order.
    pub actions: Vec<Action>,
    pub anchors: Vec<AnchorRecord>,
    pub edges: Vec<EdgeRecord>,
    pub decisions: Vec<DecisionRecord>,
    pub calls: Vec<CallRecord>,
    /// Opaque loop state to resume from (the loop alone reads it back).
    pub snapshot: serde_json::Value,
}

/// What a cycle may add to its [`CycleRecord`] for the store and the report. Kept
/// apart (for now) so that adding it broke no `CycleRecord { .. }` literal; handed
/// over with [`CycleSink::commit_with`].
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct CycleExtras {
    /// The decomposition, with the first record only.
    pub sub_goals: Vec<SubGoalRecord>,
    /// Visits of anchors that already existed (revisits, backtrack returns).
    pub visits: Vec<VisitRecord>,
    /// Phase timings of this cycle (the report's latency table).
    pub timings: Vec<TimingRecord>,
}

/// Where the loop hands its cycles. The store's implementation commits each record in
/// one transaction before returning; an error stops the episode.
#[tonic::async_trait]
pub trait CycleSink: Send {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String>;

    /// Commits the record with its extras in the same transaction. Sinks that keep no
    /// extras drop them.
    async fn commit_with(
        &mut self,
        record: &CycleRecord,
        extras: &CycleExtras,
    ) -> Result<(), String> {
        let _ = extras;
        self.commit(record).await
    }
}

/// Keeps nothing (the demo without a store, and tests of the loop alone).
#[derive(Debug, Default)]
pub struct NoSink;

#[tonic::async_trait]
impl CycleSink for NoSink {
    async fn commit(&mut self, _record: &CycleRecord) -> Result<(), String> {
        Ok(())
    }
}

/// Keeps what a diagnosis needs of every cycle (its action count, sub-goal and
/// decisions), without the images: `navi run` writes it into its report so that each
/// cycle can be laid beside the evaluator's trajectory.
#[derive(Debug, Default)]
pub struct TraceSink {
    pub cycles: Vec<serde_json::Value>,
    /// The decomposition, "completion: text" per sub-goal.
    pub sub_goals: Vec<String>,
}

#[tonic::async_trait]
impl CycleSink for TraceSink {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        // Bounded by the loop's cycle limit.
        self.cycles.push(serde_json::json!({
            "cycle": record.cycle,
            "sub_goal": record.sub_goal_index,
            "actions": record.actions.len(),
            "decisions": record
                .decisions
                .iter()
                .map(|d| format!("{} {}: {}", d.kind, d.outcome, d.rationale))
                .collect::<Vec<_>>(),
        }));
        Ok(())
    }

    async fn commit_with(
        &mut self,
        record: &CycleRecord,
        extras: &CycleExtras,
    ) -> Result<(), String> {
        for g in &extras.sub_goals {
            self.sub_goals.push(format!("{}: {}", g.completion, g.text));
        }
        self.commit(record).await
    }
}

/// Keeps every record in memory (tests).
#[derive(Debug, Default)]
pub struct MemorySink {
    pub records: Vec<CycleRecord>,
}

#[tonic::async_trait]
impl CycleSink for MemorySink {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        self.records.push(record.clone());
        Ok(())
    }
}
