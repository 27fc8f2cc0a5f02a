//! Committing a cycle with a small snapshot of the loop state, and rebuilding the
//! state from committed cycles (crash-resume).

use super::memory::{CycleLog, Memory};
use super::motion::{Recording, scan};
use super::{AgentError, Episode, EpisodeOutcome};
use crate::body::Body;
use crate::graph::{AnchorGraph, Edge};
use crate::record::CycleRecord;
use navi_domain::AnchorId;
use navi_proto::v1;

/// The loop's state between cycles, small: anchors and edges are in the records of
/// the cycles that created them.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Snapshot {
    /// Sub-goals as protobuf bytes, base64 (decomposition is not redone on resume).
    sub_goals: Vec<String>,
    g: usize,
    hops_used: u32,
    here: String,
    history: Vec<String>,
    /// (anchor, sub-goal index, rejected views).
    rejected: Vec<(String, u32, Vec<u32>)>,
    outcome: EpisodeOutcome,
    /// The edges of the branch explored since the last commit or return, as (edge
    /// index in the graph, view chosen at its start), oldest first.
    #[serde(default)]
    branch: Vec<(usize, u32)>,
    /// The sub-goal whose direction a segment has walked.
    #[serde(default)]
    walked: Option<usize>,
}

fn b64(bytes: &[u8]) -> String {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn unb64(s: &str) -> Result<Vec<u8>, AgentError> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(s)
        .map_err(|e| AgentError::Protocol(format!("resume snapshot: {e}")))
}

impl Episode<'_, '_> {
    /// Ends a cycle: hands its record, with a snapshot of the loop state, to the sink
    /// (which commits it) and starts a new log.
    #[tracing::instrument(name = "commit", skip_all)]
    pub(super) async fn commit(&mut self) -> Result<(), AgentError> {
        let log = std::mem::take(&mut self.mem.log);
        let mut rejected = Vec::new();
        for a in &self.mem.graph.anchors {
            for (sg, views) in &a.rejected {
                let mut v: Vec<u32> = views.iter().copied().collect();
                v.sort_unstable();
                rejected.push((a.id.0.clone(), *sg, v));
            }
        }
        rejected.sort();
        let st = &self.st;
        let snapshot = Snapshot {
            sub_goals: st
                .sub_goals
                .iter()
                .map(|s| b64(&prost::Message::encode_to_vec(s)))
                .collect(),
            g: st.g,
            hops_used: st.hops_used,
            here: st.here.0.clone(),
            history: st.history.clone(),
            rejected,
            outcome: self.out.clone(),
            branch: st.branch.clone(),
            walked: st.walked,
        };
        let record = CycleRecord {
            cycle: st.cycle,
            sub_goal_index: st.g as u32,
            actions: self.body.take(),
            anchors: log.anchors,
            edges: log.edges,
            decisions: log.decisions,
            calls: log.calls,
            snapshot: serde_json::to_value(&snapshot)
                .map_err(|e| AgentError::Protocol(format!("snapshot: {e}")))?,
        };
        self.sink
            .commit_with(&record, &log.extras)
            .await
            .map_err(|e| AgentError::Protocol(format!("store: {e}")))
    }

    /// Picks up an interrupted episode: replays the committed cycles' actions on the
    /// freshly reset body, restores the graph and the loop state, and rescans (the
    /// heading bookkeeping restarts; a fresh scan re-anchors both).
    pub(super) async fn resume(&mut self, records: &[CycleRecord]) -> Result<(), AgentError> {
        let snap;
        (self.mem, snap) = restore(&mut self.body, records).await?;
        self.st.sub_goals = snap
            .sub_goals
            .iter()
            .map(|s| {
                <v1::SubGoal as prost::Message>::decode(unb64(s)?.as_slice())
                    .map_err(|e| AgentError::Protocol(format!("resume sub-goal: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.out = snap.outcome;
        self.st.g = snap.g;
        self.st.hops_used = snap.hops_used;
        self.st.here = AnchorId(snap.here);
        self.st.history = snap.history;
        self.st.branch = snap.branch;
        self.st.walked = snap.walked;
        self.st.cycle = records.last().map(|r| r.cycle).unwrap_or(0);
        self.out.resumed += 1;
        self.body.take();
        let c0 = self.body.count;
        self.st.scan = scan(&mut self.body, &mut self.heading).await?;
        self.out.spend.scan += self.body.count - c0;
        Ok(())
    }
}

/// Rebuilds the loop state from committed cycles, replaying their actions on the body
/// (which must be freshly reset on the same episode).
async fn restore(
    body: &mut Recording<'_>,
    records: &[CycleRecord],
) -> Result<(Memory, Snapshot), AgentError> {
    let mut graph = AnchorGraph::default();
    for r in records {
        for a in &r.anchors {
            let canonical = <v1::VisitDescriptor as prost::Message>::decode(
                a.descriptor.as_slice(),
            )
            .map_err(|e| AgentError::Protocol(format!("resume: anchor {}: {e}", a.anchor_id)))?;
            graph.insert_anchor(AnchorId(a.anchor_id.clone()), canonical);
        }
        for e in &r.edges {
            graph.edges.push(Edge {
                from: AnchorId(e.from_anchor.clone()),
                to: AnchorId(e.to_anchor.clone()),
                actions: e.actions.clone(),
                keyframes: e
                    .keyframes_jpeg
                    .iter()
                    .map(|j| crate::jpeg::image_of_jpeg(j))
                    .collect(),
            });
        }
        for a in &r.actions {
            if body.episode_over() {
                break;
            }
            body.inner.act(*a).await?;
        }
    }
    let last = records
        .last()
        .ok_or_else(|| AgentError::Protocol("resume: no committed cycle".into()))?;
    let snap: Snapshot = serde_json::from_value(last.snapshot.clone())
        .map_err(|e| AgentError::Protocol(format!("resume snapshot: {e}")))?;
    for (a, sg, views) in &snap.rejected {
        for v in views {
            graph.reject(&AnchorId(a.clone()), *sg, *v);
        }
    }
    Ok((
        Memory {
            graph,
            log: CycleLog::default(),
        },
        snap,
    ))
}
