//! The episode's anchor graph and the record of the cycle in progress.

use super::ports::Ports;
use super::{AgentError, EpisodeOutcome, rpc};
use crate::graph::{AnchorGraph, Edge};
use crate::record::{
    AnchorRecord, CallRecord, CycleExtras, DecisionRecord, EdgeRecord, TimingRecord,
};
use navi_domain::{Action, AnchorId};
use navi_proto::v1;
use std::time::Instant;

#[tracing::instrument(name = "associate", skip_all)]
pub(super) async fn visit(
    ports: &mut Ports<'_>,
    graph: &mut AnchorGraph,
    scan: &v1::Scan,
    on: bool,
) -> Result<(v1::AssociateResponse, v1::VisitDescriptor), AgentError> {
    if !on {
        // No anchor graph: every stop is a new place nobody compares.
        return Ok((
            v1::AssociateResponse {
                decision: Some(v1::associate_response::Decision::NewPlace(v1::NewPlace {})),
                evidence: vec![],
            },
            v1::VisitDescriptor::default(),
        ));
    }
    let built = ports
        .place
        .build_visit(v1::BuildVisitRequest {
            scan: Some(scan.clone()),
            semantics: None,
        })
        .await
        .map_err(rpc("place"))?;
    let visit = navi_proto::require(built.visit, "build_visit.visit")
        .map_err(|e| AgentError::Protocol(e.to_string()))?;
    if graph.anchors.is_empty() {
        return Ok((
            v1::AssociateResponse {
                decision: Some(v1::associate_response::Decision::NewPlace(v1::NewPlace {})),
                evidence: vec![],
            },
            visit,
        ));
    }
    let assoc = ports
        .place
        .associate(v1::AssociateRequest {
            visit: Some(visit.clone()),
            candidates: graph.candidates(),
        })
        .await
        .map_err(rpc("place"))?;
    Ok((assoc, visit))
}

/// Whether Associate's answer is Same or Ambiguous with `anchor` and no other.
pub(super) fn names_only(assoc: &v1::AssociateResponse, anchor: &AnchorId) -> bool {
    use v1::associate_response::Decision;
    match &assoc.decision {
        Some(Decision::Same(s)) => s.anchor_id == anchor.0,
        Some(Decision::Ambiguous(a)) => {
            !a.anchor_ids.is_empty() && a.anchor_ids.iter().all(|id| *id == anchor.0)
        }
        _ => false,
    }
}

/// Places the visit in the graph: the anchor it is (SAME), a new anchor (NEW), or a
/// new anchor marked never to serve as a backtrack target (AMBIGUOUS).
fn place_in_graph(
    graph: &mut AnchorGraph,
    assoc: &v1::AssociateResponse,
    visit: v1::VisitDescriptor,
) -> (AnchorId, v1::AssociationKind) {
    use v1::associate_response::Decision;
    match &assoc.decision {
        Some(Decision::Same(s)) => {
            let id = AnchorId(s.anchor_id.clone());
            if graph.anchor(&id).is_some() {
                return (id, v1::AssociationKind::Same);
            }
            (graph.add_anchor(visit), v1::AssociationKind::New)
        }
        Some(Decision::Ambiguous(_)) => (graph.add_anchor(visit), v1::AssociationKind::Ambiguous),
        _ => (graph.add_anchor(visit), v1::AssociationKind::New),
    }
}

/// Collects what one cycle produced, for the sink.
#[derive(Default)]
pub(super) struct CycleLog {
    pub(super) anchors: Vec<AnchorRecord>,
    pub(super) edges: Vec<EdgeRecord>,
    pub(super) decisions: Vec<DecisionRecord>,
    pub(super) calls: Vec<CallRecord>,
    pub(super) extras: CycleExtras,
}

impl CycleLog {
    pub(super) fn time(&mut self, phase: &str, since: Instant, steps: usize) {
        self.extras.timings.push(TimingRecord {
            phase: phase.into(),
            wall_ms: since.elapsed().as_millis().min(u128::from(u32::MAX)) as u32,
            steps: steps as u32,
        });
    }
    pub(super) fn call(&mut self, out: &mut EpisodeOutcome, name: &str, c: &Option<v1::CallInfo>) {
        out.call(c);
        if let Some(c) = c {
            self.calls.push(CallRecord {
                call: name.into(),
                backbone: c.backbone.clone(),
                model: c.model.clone(),
                prompt_version: c.prompt_version.clone(),
                latency_ms: c.latency_ms,
                input_tokens: c.input_tokens,
                output_tokens: c.output_tokens,
                cost_usd: c.cost_usd,
                cache_hit: c.cache_hit,
            });
        }
    }
    pub(super) fn decide(
        &mut self,
        kind: &str,
        outcome: impl Into<String>,
        rationale: impl Into<String>,
    ) {
        self.decisions.push(DecisionRecord {
            kind: kind.into(),
            outcome: outcome.into(),
            rationale: rationale.into(),
        });
    }
}

/// The episode's graph and the log of the cycle in progress, together, so that every
/// anchor and edge added is also recorded.
#[derive(Default)]
pub(super) struct Memory {
    pub(super) graph: AnchorGraph,
    pub(super) log: CycleLog,
}

impl Memory {
    /// Places a visit: the anchor it is (SAME), else a new anchor (recorded).
    pub(super) fn place(
        &mut self,
        assoc: &v1::AssociateResponse,
        visit: v1::VisitDescriptor,
        scan: &v1::Scan,
    ) -> (AnchorId, v1::AssociationKind) {
        let before = self.graph.anchors.len();
        let (id, kind) = place_in_graph(&mut self.graph, assoc, visit);
        if self.graph.anchors.len() > before {
            let descriptor = self
                .graph
                .anchor(&id)
                .map(|a| prost::Message::encode_to_vec(&a.canonical))
                .unwrap_or_default();
            self.log.anchors.push(AnchorRecord {
                anchor_id: id.0.clone(),
                views_jpeg: scan
                    .views
                    .iter()
                    .filter_map(|v| v.image.as_ref().and_then(crate::jpeg::jpeg_of))
                    .collect(),
                description: String::new(),
                descriptor,
            });
        } else {
            self.log.extras.visits.push(crate::record::VisitRecord {
                anchor_id: id.0.clone(),
                association: format!("{kind:?}").to_lowercase(),
                views_jpeg: scan
                    .views
                    .iter()
                    .filter_map(|v| v.image.as_ref().and_then(crate::jpeg::jpeg_of))
                    .collect(),
            });
        }
        (id, kind)
    }

    pub(super) fn edge(
        &mut self,
        from: &AnchorId,
        to: &AnchorId,
        actions: Vec<Action>,
        keyframes: Vec<v1::Image>,
    ) {
        self.log.edges.push(EdgeRecord {
            from_anchor: from.0.clone(),
            to_anchor: to.0.clone(),
            actions: actions.clone(),
            keyframes_jpeg: keyframes.iter().filter_map(crate::jpeg::jpeg_of).collect(),
        });
        self.graph.edges.push(Edge {
            from: from.clone(),
            to: to.clone(),
            actions,
            keyframes,
        });
    }
}
