//! What one select-move-verify cycle leaves behind, for the store: the loop hands a
//! [`CycleRecord`] to a [`CycleSink`] after every cycle, and the sink commits it in
//! one transaction. A resumed episode restarts from the last committed record: the
//! body is restored by replaying every committed action, the loop state from the
//! record's snapshot. [`StoreSink`] is the store's sink, and [`cycle_row`] /
//! [`cycle_record`] convert between records and the store's rows.

use navi_domain::Action;
use navi_store::{CycleRow, Lease, Store};
use std::sync::Arc;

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

/// A decision of the loop, one call to the reasoning service and the wall time of
/// one phase are recorded in the shape the store keeps them (the same fields, so
/// nothing maps one into the other).
pub use navi_store::{
    CallRow as CallRecord, DecisionRow as DecisionRecord, TimingRow as TimingRecord,
};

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
    /// The committed records themselves, from which an episode that a service outage
    /// interrupted is resumed.
    pub records: Vec<CycleRecord>,
}

#[tonic::async_trait]
impl CycleSink for TraceSink {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        // Bounded by the loop's cycle limit.
        self.records.push(record.clone());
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
        if self.sub_goals.is_empty() {
            for g in &extras.sub_goals {
                self.sub_goals.push(format!("{}: {}", g.completion, g.text));
            }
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

/// A stored cycle that does not read back as a loop record.
#[derive(Debug, thiserror::Error)]
#[error("stored cycle: {0}")]
pub struct StoredCycleError(pub String);

/// A loop record as store rows.
pub fn cycle_row(r: &CycleRecord, extras: &CycleExtras) -> CycleRow {
    let actions = |a: &[Action]| a.iter().map(|a| a.as_str().to_string()).collect();
    let mut visits: Vec<navi_store::VisitRow> = r
        .anchors
        .iter()
        .map(|a| navi_store::VisitRow {
            anchor_id: a.anchor_id.clone(),
            kind: "anchor".into(),
            views_jpeg: a.views_jpeg.clone(),
        })
        .collect();
    visits.extend(extras.visits.iter().map(|v| navi_store::VisitRow {
        anchor_id: v.anchor_id.clone(),
        kind: v.association.clone(),
        views_jpeg: v.views_jpeg.clone(),
    }));
    CycleRow {
        cycle: r.cycle,
        sub_goal_index: r.sub_goal_index,
        actions: actions(&r.actions),
        snapshot: r.snapshot.clone(),
        sub_goals: extras
            .sub_goals
            .iter()
            .map(|g| navi_store::SubGoalRow {
                index: g.index,
                text: g.text.clone(),
                completion: g.completion.clone(),
                terminal: g.terminal,
            })
            .collect(),
        anchors: r
            .anchors
            .iter()
            .map(|a| navi_store::AnchorRow {
                anchor_id: a.anchor_id.clone(),
                description: a.description.clone(),
                descriptor: a.descriptor.clone(),
            })
            .collect(),
        visits,
        edges: r
            .edges
            .iter()
            .map(|e| navi_store::EdgeRow {
                from_anchor: e.from_anchor.clone(),
                to_anchor: e.to_anchor.clone(),
                actions: actions(&e.actions),
                keyframes_jpeg: e.keyframes_jpeg.clone(),
            })
            .collect(),
        decisions: r.decisions.clone(),
        calls: r.calls.clone(),
        timings: extras.timings.clone(),
    }
}

fn action_of(s: &str) -> Result<Action, StoredCycleError> {
    Action::ALL
        .into_iter()
        .find(|a| a.as_str() == s)
        .ok_or_else(|| StoredCycleError(format!("unknown action {s:?}")))
}

/// Store rows back as the loop's record (what a resume hands the loop). An anchor's
/// views are the visit of kind `anchor` that created it.
pub fn cycle_record(row: &CycleRow) -> Result<CycleRecord, StoredCycleError> {
    let actions = |a: &[String]| -> Result<Vec<Action>, StoredCycleError> {
        a.iter().map(|s| action_of(s)).collect()
    };
    Ok(CycleRecord {
        cycle: row.cycle,
        sub_goal_index: row.sub_goal_index,
        actions: actions(&row.actions)?,
        anchors: row
            .anchors
            .iter()
            .map(|a| AnchorRecord {
                anchor_id: a.anchor_id.clone(),
                views_jpeg: row
                    .visits
                    .iter()
                    .find(|v| v.kind == "anchor" && v.anchor_id == a.anchor_id)
                    .map(|v| v.views_jpeg.clone())
                    .unwrap_or_default(),
                description: a.description.clone(),
                descriptor: a.descriptor.clone(),
            })
            .collect(),
        edges: row
            .edges
            .iter()
            .map(|e| {
                Ok(EdgeRecord {
                    from_anchor: e.from_anchor.clone(),
                    to_anchor: e.to_anchor.clone(),
                    actions: actions(&e.actions)?,
                    keyframes_jpeg: e.keyframes_jpeg.clone(),
                })
            })
            .collect::<Result<_, StoredCycleError>>()?,
        decisions: row.decisions.clone(),
        calls: row.calls.clone(),
        snapshot: row.snapshot.clone(),
    })
}

/// Commits each cycle of one job in one store transaction, under the job's lease.
pub struct StoreSink {
    store: Arc<dyn Store>,
    lease: Lease,
}

impl StoreSink {
    pub fn new(store: Arc<dyn Store>, lease: Lease) -> StoreSink {
        StoreSink { store, lease }
    }
}

#[tonic::async_trait]
impl CycleSink for StoreSink {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        self.commit_with(record, &CycleExtras::default()).await
    }

    async fn commit_with(
        &mut self,
        record: &CycleRecord,
        extras: &CycleExtras,
    ) -> Result<(), String> {
        self.store
            .commit_cycle(&self.lease, &cycle_row(record, extras))
            .await
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_survive_the_trip_through_store_rows() {
        let jpeg = vec![0xFF, 0xD8, 1, 0xFF, 0xD9];
        let rec = CycleRecord {
            cycle: 3,
            sub_goal_index: 1,
            actions: vec![Action::TurnLeft, Action::MoveForward, Action::Stop],
            anchors: vec![AnchorRecord {
                anchor_id: "a1".into(),
                views_jpeg: vec![jpeg.clone(); 6],
                description: "kitchen".into(),
                descriptor: vec![1, 2, 3],
            }],
            edges: vec![EdgeRecord {
                from_anchor: "a0".into(),
                to_anchor: "a1".into(),
                actions: vec![Action::MoveForward; 4],
                keyframes_jpeg: vec![jpeg.clone()],
            }],
            decisions: vec![DecisionRecord {
                kind: "verify".into(),
                outcome: "commit".into(),
                rationale: "r".into(),
            }],
            calls: vec![],
            snapshot: serde_json::json!({ "g": 1 }),
        };
        let extras = CycleExtras {
            visits: vec![VisitRecord {
                anchor_id: "a0".into(),
                association: "same".into(),
                views_jpeg: vec![jpeg],
            }],
            ..CycleExtras::default()
        };
        let row = cycle_row(&rec, &extras);
        assert_eq!(row.actions, ["turn_left", "move_forward", "stop"]);
        assert_eq!(
            row.visits
                .iter()
                .map(|v| v.kind.as_str())
                .collect::<Vec<_>>(),
            ["anchor", "same"]
        );
        let back = cycle_record(&row).expect("back");
        assert_eq!(
            serde_json::to_value(&back).expect("json"),
            serde_json::to_value(&rec).expect("json")
        );
        let mut bad = row;
        bad.actions.push("jump".into());
        assert!(cycle_record(&bad).is_err());
    }
}
