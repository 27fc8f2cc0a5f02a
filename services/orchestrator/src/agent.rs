//! The Navi-Agent loop. It sees RGB frames through a [`Body`] and talks to the
//! reasoning, local-navigation and place services; it has no Evaluator, no pose and
//! no depth.

use crate::body::{Body, BodyError};
use crate::graph::{AnchorGraph, Edge};
use crate::record::{
    AnchorRecord, CallRecord, CycleExtras, CycleRecord, CycleSink, DecisionRecord, EdgeRecord,
    NoSink, SubGoalRecord, TimingRecord,
};
use navi_domain::{Action, AnchorId};
use navi_proto::v1;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_proto::v1::perception_client::PerceptionClient;
use navi_proto::v1::place_client::PlaceClient;
use navi_proto::v1::reasoning_client::ReasoningClient;
use navi_service::runner::Channel;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error(transparent)]
    Body(#[from] BodyError),
    #[error("{service}: {status}")]
    Rpc {
        service: &'static str,
        status: tonic::Status,
    },
    #[error("{0}")]
    Protocol(String),
}

fn rpc(service: &'static str) -> impl Fn(tonic::Status) -> AgentError {
    move |status| AgentError::Rpc { service, status }
}

/// Clients of the agent-side services.
#[derive(Clone)]
pub struct Services {
    pub reasoning: ReasoningClient<Channel>,
    pub localnav: LocalNavClient<Channel>,
    pub place: PlaceClient<Channel>,
    /// Floor grounding of the chosen view (FloorMask). Without it the target point
    /// is straight ahead at `target_row_fraction`.
    pub perception: Option<PerceptionClient<Channel>>,
}

/// Loop parameters.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AgentConfig {
    pub backbone: String,
    /// Exploration budget in outward hops per sub-goal; 0 disables recovery.
    pub hops: u32,
    /// The anchor graph: visits, association and recovery. Off is the paper's
    /// "w/o anchor graph and recovery" row (`--hops none`): no BuildVisit, no
    /// Associate, no backtracking; greedy until the terminal commit or the budget.
    pub graph: bool,
    /// Steps a motion segment may take.
    pub segment_max_steps: u32,
    /// Where the target point sits in the chosen view, as a fraction of the height
    /// (0.62 of a 90-degree image is a floor point about 5 m ahead at 1.25 m height).
    pub target_row_fraction: f32,
    /// Upper bound on select-move-verify cycles.
    pub max_cycles: u32,
    /// Refine each pick over views at -30/0/+30 degrees (the refinement call, which
    /// also gives the target point); off, the point is straight ahead. Off by default:
    /// measured on the demo, refined points made local navigation lose its track
    /// (OSR 0 % against 20 % without; docs/benchmarks.md).
    pub refine: bool,
    /// Forward steps taken on after arriving at a doorway a room change aimed for
    /// (0: stop on the threshold).
    pub through_steps: u32,
    /// After a commit, verify the next sub-goal on the same visit before moving.
    pub chain_verify: bool,
    /// Cycles a non-terminal sub-goal may take before the loop moves on to the next
    /// (0: no bound).
    pub sub_goal_cycles: u32,
    /// At every new stop where the current waypoint does not commit, also verify the
    /// terminal sub-goal: an instruction's goal seen close by ends the episode there
    /// instead of being walked past on the way to a waypoint.
    pub lookahead_terminal: bool,
    /// A room exit followed by a room entry completes in the entered room
    /// (`plan::fold_exits`).
    pub fold_exits: bool,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            backbone: "navi-rules".into(),
            hops: 1,
            graph: true,
            segment_max_steps: 40,
            target_row_fraction: 0.62,
            max_cycles: 40,
            refine: false,
            through_steps: 6,
            chain_verify: true,
            sub_goal_cycles: 3,
            lookahead_terminal: true,
            fold_exits: true,
        }
    }
}

/// Where the episode's actions went, by what the loop was doing.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Spend {
    /// Turns of six-view scans.
    pub scan: u32,
    /// Turns to face the chosen view (and refinement views).
    pub face: u32,
    /// Actions of motion segments.
    pub segment: u32,
    /// Backtracking: turning around, replaying edges, rescans on the way back.
    pub recovery: u32,
    /// The terminal STOP.
    pub stop: u32,
}

/// What happened in one episode, as the agent knows it (no metrics: those are the
/// evaluator's).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct EpisodeOutcome {
    pub stop_called: bool,
    pub sub_goals: usize,
    pub committed: usize,
    pub cycles: u32,
    pub arrivals: u32,
    pub segment_failures: u32,
    pub backtracks: u32,
    pub anchors: usize,
    pub vlm_calls: u32,
    pub vlm_cache_hits: u32,
    pub cost_usd: f64,
    pub decisions: Vec<String>,
    /// How many times this episode was resumed from its committed cycles.
    #[serde(default)]
    pub resumed: u32,
    #[serde(default)]
    pub spend: Spend,
    /// Bad backbone answers the loop fell back from (verify as uncertain, ranking
    /// by perception).
    #[serde(default)]
    pub fallbacks: u32,
    /// Non-terminal sub-goals advanced past after their cycle budget ran out.
    #[serde(default)]
    pub given_up: u32,
}

impl EpisodeOutcome {
    fn call(&mut self, c: &Option<v1::CallInfo>) {
        if let Some(c) = c {
            self.vlm_calls += 1;
            self.vlm_cache_hits += u32::from(c.cache_hit);
            self.cost_usd += c.cost_usd;
        }
    }
}

/// Tracks which scan view the body faces, in turn steps relative to the scan start
/// (counter-clockwise positive). Relative only: there is no world heading.
struct Heading {
    steps_per_view: i32,
    facing: i32,
}

impl Heading {
    fn full(&self) -> i32 {
        6 * self.steps_per_view
    }
}

async fn turn(body: &mut dyn Body, heading: &mut Heading, target: i32) -> Result<(), AgentError> {
    let full = heading.full();
    let delta = (target - heading.facing).rem_euclid(full);
    let (action, n, sign) = if delta <= full / 2 {
        (Action::TurnLeft, delta, 1)
    } else {
        (Action::TurnRight, full - delta, -1)
    };
    for _ in 0..n {
        if body.episode_over() {
            break;
        }
        body.act(action).await?;
        heading.facing = (heading.facing + sign).rem_euclid(full);
    }
    Ok(())
}

/// Six views at 0, 60, ..., 300 degrees; the body ends facing view 5. The turns count
/// as actions, as in the benchmark protocol.
#[tracing::instrument(name = "scan", skip_all)]
async fn scan(body: &mut dyn Body, heading: &mut Heading) -> Result<v1::Scan, AgentError> {
    heading.facing = 0;
    let mut views = vec![v1::View {
        image: Some(body.frame().clone()),
        yaw_in_scan_deg: 0.0,
    }];
    for k in 1..6 {
        turn(body, heading, k * heading.steps_per_view).await?;
        views.push(v1::View {
            image: Some(body.frame().clone()),
            yaw_in_scan_deg: f64::from(k * 60),
        });
    }
    Ok(v1::Scan { views })
}

/// The view signature of a raw frame (`None` for encoded ones, which are not decoded
/// for this).
fn signature_of(img: &v1::Image) -> Option<Vec<f32>> {
    if img.encoding != v1::ImageEncoding::RawRgb8 as i32 {
        return None;
    }
    navi_domain::RgbImage::new(img.width, img.height, img.data.clone())
        .ok()
        .map(|rgb| navi_domain::view_signature(&rgb))
}

/// The actions of a motion that moved the body: a forward step after which the view
/// did not change went nowhere (a wall), and replaying it on the way back would
/// carry the body past where it started.
struct Motion {
    actions: Vec<Action>,
    last: Option<Vec<f32>>,
}

impl Motion {
    fn new(start: &v1::Image) -> Self {
        Motion {
            actions: Vec::new(),
            last: signature_of(start),
        }
    }

    /// Records `action`, which produced `frame`; true when it counts.
    fn push(&mut self, action: Action, frame: &v1::Image) -> bool {
        let now = signature_of(frame);
        let still =
            matches!((&self.last, &now), (Some(a), Some(b)) if navi_domain::same_view(a, b));
        self.last = now;
        if action == Action::MoveForward && still {
            return false;
        }
        self.actions.push(action);
        true
    }
}

/// Whether a segment arrived, every action taken, the actions that moved the body
/// (for the edge), keyframes (one every four of those), and how it ended.
type SegmentRun = (bool, Vec<Action>, Vec<Action>, Vec<v1::Image>, String);

/// One motion segment through the local-navigation stream.
#[tracing::instrument(name = "segment", skip_all)]
async fn execute_local(
    services: &mut Services,
    body: &mut dyn Body,
    cfg: &AgentConfig,
    point: Option<v1::Point2>,
) -> Result<SegmentRun, AgentError> {
    let frame = body.frame().clone();
    let spec = body.spec();
    let point = point
        .filter(|p| {
            p.x_px >= 0.0
                && p.y_px >= 0.0
                && p.x_px < frame.width as f32
                && p.y_px < frame.height as f32
        })
        .unwrap_or(v1::Point2 {
            x_px: frame.width as f32 / 2.0,
            y_px: frame.height as f32 * cfg.target_row_fraction,
        });
    let (tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(4);
    let start = v1::SegmentStart {
        target_view: Some(frame.clone()),
        point: Some(point),
        goal_crop: None,
        params: Some(v1::SegmentParams {
            max_steps: cfg.segment_max_steps,
            timeout_ms: 120_000,
            hfov_deg: spec.hfov_deg,
            policy: "servo".into(),
            align_tolerance_deg: 0.0,
        }),
        floor_mask: None,
    };
    let closed = || AgentError::Protocol("localnav stream closed".into());
    tx.send(v1::SegmentRequest {
        msg: Some(v1::segment_request::Msg::Start(start)),
    })
    .await
    .map_err(|_| closed())?;
    let mut replies = services
        .localnav
        .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .map_err(rpc("localnav"))?
        .into_inner();
    let mut actions = Vec::new();
    let mut motion = Motion::new(&frame);
    let mut keyframes = vec![frame];
    let mut seq = 0u64;
    loop {
        let Some(msg) = replies.message().await.map_err(rpc("localnav"))? else {
            return Err(AgentError::Protocol(
                "localnav ended without arrival or failure".into(),
            ));
        };
        match msg.msg {
            Some(v1::segment_response::Msg::Action(cmd)) => {
                let action = navi_proto::action_from_wire(cmd.action)
                    .map_err(|e| AgentError::Protocol(e.to_string()))?;
                // STOP ends the episode: only the loop may decide that, never a segment.
                if action == Action::Stop || body.episode_over() {
                    return Ok((
                        false,
                        actions,
                        motion.actions,
                        keyframes,
                        "segment asked to stop".into(),
                    ));
                }
                let img = body.act(action).await?.clone();
                actions.push(action);
                if motion.push(action, &img) && motion.actions.len().is_multiple_of(4) {
                    keyframes.push(img.clone());
                }
                seq += 1;
                tx.send(v1::SegmentRequest {
                    msg: Some(v1::segment_request::Msg::Frame(v1::Frame {
                        seq,
                        rgb: Some(img),
                        floor_mask: None,
                    })),
                })
                .await
                .map_err(|_| closed())?;
            }
            Some(v1::segment_response::Msg::Arrival(_)) => {
                keyframes.push(body.frame().clone());
                return Ok((true, actions, motion.actions, keyframes, "arrival".into()));
            }
            Some(v1::segment_response::Msg::Failure(f)) => {
                let reason = v1::FailureReason::try_from(f.reason)
                    .map(|r| r.as_str_name().to_lowercase())
                    .unwrap_or_else(|_| "unknown".into());
                let reason = reason.trim_start_matches("failure_reason_");
                return Ok((
                    false,
                    actions,
                    motion.actions,
                    keyframes,
                    format!(
                        "failure: {reason} after {} steps ({})",
                        f.actions_taken, f.detail
                    ),
                ));
            }
            None => return Err(AgentError::Protocol("empty localnav reply".into())),
        }
    }
}

fn inverse(a: Action) -> Action {
    match a {
        Action::TurnLeft => Action::TurnRight,
        Action::TurnRight => Action::TurnLeft,
        other => other,
    }
}

#[tracing::instrument(name = "associate", skip_all)]
async fn visit(
    services: &mut Services,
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
    let built = services
        .place
        .build_visit(v1::BuildVisitRequest {
            scan: Some(scan.clone()),
            semantics: None,
        })
        .await
        .map_err(rpc("place"))?
        .into_inner();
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
    let assoc = services
        .place
        .associate(v1::AssociateRequest {
            visit: Some(visit.clone()),
            candidates: graph.candidates(),
        })
        .await
        .map_err(rpc("place"))?
        .into_inner();
    Ok((assoc, visit))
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

/// A body that remembers the actions executed since the last [`Recording::take`].
struct Recording<'a> {
    inner: &'a mut dyn Body,
    actions: Vec<Action>,
    /// Every action executed through this body (never reset).
    count: u32,
}

impl Recording<'_> {
    fn take(&mut self) -> Vec<Action> {
        std::mem::take(&mut self.actions)
    }
}

#[tonic::async_trait]
impl Body for Recording<'_> {
    fn spec(&self) -> navi_domain::BodySpec {
        self.inner.spec()
    }
    fn instruction(&self) -> &str {
        self.inner.instruction()
    }
    fn frame(&self) -> &v1::Image {
        self.inner.frame()
    }
    fn actions_remaining(&self) -> u32 {
        self.inner.actions_remaining()
    }
    fn episode_over(&self) -> bool {
        self.inner.episode_over()
    }
    async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError> {
        self.actions.push(action);
        self.count += 1;
        self.inner.act(action).await
    }
}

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

/// Collects what one cycle produced, for the sink.
#[derive(Default)]
struct CycleLog {
    anchors: Vec<AnchorRecord>,
    edges: Vec<EdgeRecord>,
    decisions: Vec<DecisionRecord>,
    calls: Vec<CallRecord>,
    extras: CycleExtras,
}

impl CycleLog {
    fn time(&mut self, phase: &str, since: Instant, steps: usize) {
        self.extras.timings.push(TimingRecord {
            phase: phase.into(),
            wall_ms: since.elapsed().as_millis().min(u128::from(u32::MAX)) as u32,
            steps: steps as u32,
        });
    }
    fn call(&mut self, out: &mut EpisodeOutcome, name: &str, c: &Option<v1::CallInfo>) {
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
    fn decide(&mut self, kind: &str, outcome: impl Into<String>, rationale: impl Into<String>) {
        self.decisions.push(DecisionRecord {
            kind: kind.into(),
            outcome: outcome.into(),
            rationale: rationale.into(),
        });
    }
}

/// The episode's graph and the log of the cycle in progress, together, so that every
/// anchor and edge added is also recorded.
struct Memory {
    graph: AnchorGraph,
    log: CycleLog,
}

impl Memory {
    /// Places a visit: the anchor it is (SAME), else a new anchor (recorded).
    fn place(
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

    fn edge(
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

/// Ends a cycle: hands its record to the sink (which commits it) and starts a new log.
#[allow(clippy::too_many_arguments)]
#[tracing::instrument(name = "commit", skip_all)]
async fn commit_cycle(
    sink: &mut dyn CycleSink,
    body: &mut Recording<'_>,
    mem: &mut Memory,
    cycle: u32,
    sub_goals: &[v1::SubGoal],
    g: usize,
    hops_used: u32,
    here: &AnchorId,
    history: &[String],
    branch: &[(usize, u32)],
    out: &EpisodeOutcome,
) -> Result<(), AgentError> {
    let log = std::mem::take(&mut mem.log);
    let mut rejected = Vec::new();
    for a in &mem.graph.anchors {
        for (sg, views) in &a.rejected {
            let mut v: Vec<u32> = views.iter().copied().collect();
            v.sort_unstable();
            rejected.push((a.id.0.clone(), *sg, v));
        }
    }
    rejected.sort();
    let snapshot = Snapshot {
        sub_goals: sub_goals
            .iter()
            .map(|s| b64(&prost::Message::encode_to_vec(s)))
            .collect(),
        g,
        hops_used,
        here: here.0.clone(),
        history: history.to_vec(),
        rejected,
        outcome: out.clone(),
        branch: branch.to_vec(),
    };
    let record = CycleRecord {
        cycle,
        sub_goal_index: g as u32,
        actions: body.take(),
        anchors: log.anchors,
        edges: log.edges,
        decisions: log.decisions,
        calls: log.calls,
        snapshot: serde_json::to_value(&snapshot)
            .map_err(|e| AgentError::Protocol(format!("snapshot: {e}")))?,
    };
    sink.commit_with(&record, &log.extras)
        .await
        .map_err(|e| AgentError::Protocol(format!("store: {e}")))
}

/// Turns to `view`, takes frames at -`side`, 0 and +`side` turn steps around it, asks
/// the backbone to refine, and faces the refined pick. Returns the target point.
#[allow(clippy::too_many_arguments)]
#[tracing::instrument(name = "refine", skip_all)]
async fn refine_target(
    body: &mut dyn Body,
    services: &mut Services,
    cfg: &AgentConfig,
    heading: &mut Heading,
    sub_goal: &v1::SubGoal,
    view: u32,
    log: &mut CycleLog,
    out: &mut EpisodeOutcome,
) -> Result<Option<v1::Point2>, AgentError> {
    let spec = body.spec();
    let side = (30.0 / spec.turn_step_deg).round().max(1.0) as i32;
    let centre = view as i32 * heading.steps_per_view;
    let mut views = Vec::with_capacity(3);
    for offset in [-side, 0, side] {
        turn(body, heading, centre + offset).await?;
        if body.episode_over() {
            return Ok(None);
        }
        views.push(v1::View {
            image: Some(body.frame().clone()),
            yaw_in_scan_deg: f64::from(offset) * spec.turn_step_deg,
        });
    }
    let r = services
        .reasoning
        .refine_view(v1::RefineViewRequest {
            backbone: cfg.backbone.clone(),
            sub_goal: Some(sub_goal.clone()),
            views,
        })
        .await
        .map_err(rpc("reasoning"))?
        .into_inner();
    log.call(out, "refine", &r.call);
    let best = r.best_index.min(2) as i32;
    turn(body, heading, centre + [-side, 0, side][best as usize]).await?;
    log.decide(
        "refine",
        format!("offset {}", [-side, 0, side][best as usize]),
        r.reason,
    );
    Ok(r.target_point)
}

/// Grounds every view of a scan on its floor (one FloorMask call for the six). An
/// unavailable or failing perception service leaves the views ungrounded: the loop
/// then heads straight ahead, as it does without perception.
#[tracing::instrument(name = "ground", skip_all)]
async fn ground_scan(
    services: &mut Services,
    scan: &v1::Scan,
    log: &mut CycleLog,
) -> (Vec<crate::ground::Grounding>, Vec<v1::Mask>) {
    let Some(perception) = services.perception.as_mut() else {
        return (Vec::new(), Vec::new());
    };
    let images: Vec<v1::Image> = scan.views.iter().filter_map(|v| v.image.clone()).collect();
    match perception.floor_mask(v1::FloorMaskRequest { images }).await {
        Ok(r) => {
            let p = crate::ground::GroundParams::default();
            let masks = r.into_inner().masks;
            let g: Vec<_> = masks
                .iter()
                .map(|m| crate::ground::floor_point(m, &p))
                .collect();
            let blocked = g
                .iter()
                .filter(|g| matches!(g, crate::ground::Grounding::Blocked))
                .count();
            log.decide(
                "ground",
                format!("{blocked} of {} blocked", g.len()),
                "floor masks",
            );
            (g, masks)
        }
        Err(e) => {
            tracing::warn!(error = %e, "floor grounding unavailable");
            log.decide("ground", "unavailable", e.message().to_string());
            (Vec::new(), Vec::new())
        }
    }
}

/// What a sub-goal heads for in its chosen view, as a detector phrase: a doorway for
/// room changes, its visual query for things to reach; `None` for the rest.
fn aim_phrase(g: &v1::SubGoal) -> Option<String> {
    use v1::CompletionType as C;
    match v1::CompletionType::try_from(g.completion).ok()? {
        C::RoomEnter | C::RoomExit | C::PortalTraverse | C::PortalStop => Some("doorway".into()),
        C::ObjectReach | C::ObjectStop if !g.visual_query.trim().is_empty() => {
            Some(g.visual_query.clone())
        }
        _ => None,
    }
}

/// Whether reaching the target means going through it (a doorway on the way).
fn passes_through(g: &v1::SubGoal) -> bool {
    use v1::CompletionType as C;
    matches!(
        v1::CompletionType::try_from(g.completion),
        Ok(C::RoomEnter | C::RoomExit | C::PortalTraverse)
    )
}

/// The floor point under the most prominent detection of `phrase` in `view`
/// (score times the square root of its area), when perception sees it and the floor
/// under it is open. Failures leave the caller's floor point in place.
async fn aim_at(
    services: &mut Services,
    view: &v1::Image,
    mask: &v1::Mask,
    phrase: &str,
) -> Option<(v1::Point2, f32)> {
    let perception = services.perception.as_mut()?;
    let r = perception
        .detect(v1::DetectRequest {
            images: vec![view.clone()],
            phrases: vec![phrase.to_string()],
            backend: String::new(),
            min_score: 0.3,
        })
        .await
        .ok()?
        .into_inner();
    let area = |b: &v1::BoxPx| {
        ((b.x_max - b.x_min).max(0.0) * (b.y_max - b.y_min).max(0.0))
            / (view.width.max(1) * view.height.max(1)) as f32
    };
    let best = r
        .results
        .first()?
        .detections
        .iter()
        .filter_map(|d| d.r#box.as_ref().map(|b| (d.score * area(b).sqrt(), b)))
        .max_by(|a, b| a.0.total_cmp(&b.0))?;
    match crate::ground::point_under_box(mask, best.1, &crate::ground::GroundParams::default())? {
        crate::ground::Grounding::Floor { x_px, y_px } => Some((v1::Point2 { x_px, y_px }, best.0)),
        _ => None,
    }
}

/// Steps straight on after arriving at a doorway, so that the stop is through it
/// rather than on its threshold; a step that leaves the view unchanged (a wall)
/// ends it. Returns the actions that moved the body.
async fn step_through(body: &mut dyn Body, steps: u32) -> Result<Vec<Action>, AgentError> {
    let mut motion = Motion::new(body.frame());
    for _ in 0..steps {
        if body.episode_over() {
            break;
        }
        let img = body.act(Action::MoveForward).await?.clone();
        if !motion.push(Action::MoveForward, &img) {
            break;
        }
    }
    Ok(motion.actions)
}

/// Longest branch kept for backtracking; older edges are forgotten.
const MAX_BRANCH_EDGES: usize = 8;

fn push_branch(branch: &mut Vec<(usize, u32)>, edge: usize, view: u32) {
    branch.push((edge, view));
    if branch.len() > MAX_BRANCH_EDGES {
        branch.remove(0);
    }
}

/// Replays `actions` backwards with turns mirrored: the way back along a segment for
/// a body that has just turned around.
async fn replay_back(body: &mut dyn Body, actions: &[Action]) -> Result<(), AgentError> {
    for a in actions.iter().rev() {
        if body.episode_over() {
            break;
        }
        body.act(inverse(*a)).await?;
    }
    Ok(())
}

/// Actions of a segment executed before its keyframe `k` (keyframe 0 is the departure
/// view, then one every four actions, the arrival frame last).
fn actions_before_keyframe(k: usize, segment_len: usize) -> usize {
    (4 * k).min(segment_len)
}

/// Net rotation of `actions` in turn steps, counter-clockwise positive.
fn rotation_steps(actions: &[Action]) -> i32 {
    actions
        .iter()
        .map(|a| match a {
            Action::TurnLeft => 1,
            Action::TurnRight => -1,
            _ => 0,
        })
        .sum()
}

/// Backtrack along one edge (`from` -> here): face `behind` (turn steps from the base
/// of the scan taken here: the reverse of the edge's arrival heading) and replay the
/// segment backwards, scan, and match the scan's view toward the departure direction against
/// the edge's keyframes (MatchView). A match on a later keyframe means the body is
/// still part-way along the edge: it replays the rest and scans again, once. No
/// reliable correspondence ends the recovery there. The return is accepted only on
/// SAME with `from`; otherwise the stop is placed in the graph as what it is. Returns
/// the anchor reached and its scan, or `None` when the action budget ran out.
/// One edge to go back along: its start anchor, the motion and keyframes it
/// recorded, the heading (turn steps from the base of the scan here) opposite its
/// arrival, and whether MatchView may correct the return.
struct Leg<'a> {
    from: &'a AnchorId,
    actions: &'a [Action],
    keyframes: &'a [v1::Image],
    behind: i32,
    correct: bool,
}

#[tracing::instrument(name = "backtrack", skip_all)]
async fn backtrack(
    body: &mut Recording<'_>,
    services: &mut Services,
    heading: &mut Heading,
    mem: &mut Memory,
    leg: &Leg<'_>,
) -> Result<Option<(AnchorId, v1::Scan)>, AgentError> {
    let Leg {
        from,
        actions,
        keyframes,
        behind,
        correct,
    } = *leg;
    turn(body, heading, behind).await?;
    replay_back(body, actions).await?;
    if body.episode_over() {
        return Ok(None);
    }
    let mut scan_here = scan(body, heading).await?;
    // The replay undoes the segment's turns, so the body faces opposite its departure
    // heading and the scan's view 3 (180 deg) looks the way the edge set out.
    let toward_departure = scan_here.views.get(3).and_then(|v| v.image.clone());
    let matched = match toward_departure {
        Some(current) if correct && !keyframes.is_empty() => {
            let reply = services
                .place
                .match_view(v1::MatchViewRequest {
                    current: Some(current),
                    keyframes: keyframes
                        .iter()
                        .take(64)
                        .enumerate()
                        .map(|(i, k)| v1::Keyframe {
                            index: i as u32,
                            image: Some(k.clone()),
                            target_point: None,
                        })
                        .collect(),
                })
                .await
                .map_err(rpc("place"))?
                .into_inner();
            reply.result
        }
        _ => None,
    };
    use v1::match_view_response::Result as Mv;
    match &matched {
        Some(Mv::Matched(m)) => {
            let k = m.keyframe_index as usize;
            let rest = actions_before_keyframe(k, actions.len());
            mem.log.decide(
                "match_view",
                format!("keyframe {k}"),
                format!(
                    "{} inliers, quality {:.2}; {rest} of {} segment actions still to undo",
                    m.inliers,
                    m.quality,
                    actions.len()
                ),
            );
            if rest > 0 {
                // Face the reverse of the heading the edge had at keyframe k (the
                // scan's base turned by the rotation up to there), undo the rest;
                // the body then faces the scan's base again.
                let part = &actions[..rest];
                turn(body, heading, rotation_steps(part)).await?;
                replay_back(body, part).await?;
                if body.episode_over() {
                    return Ok(None);
                }
                scan_here = scan(body, heading).await?;
            }
        }
        Some(Mv::None(n)) => {
            mem.log.decide(
                "match_view",
                "no correspondence",
                format!("recovery stops here: {}", n.reason),
            );
        }
        None => {}
    }
    let (assoc, v) = visit(services, &mut mem.graph, &scan_here, true).await?;
    let back_same = matches!(
        &assoc.decision,
        Some(v1::associate_response::Decision::Same(s)) if s.anchor_id == from.0
    );
    let here = if back_same {
        from.clone()
    } else {
        mem.place(&assoc, v, &scan_here).0
    };
    mem.log.decide(
        "backtrack",
        if back_same { "same" } else { "elsewhere" },
        format!("returning to {}", from.0),
    );
    Ok(Some((here, scan_here)))
}

/// What [`out_and_back`] saw.
#[derive(Debug, Clone)]
pub struct OutAndBack {
    /// The return was confirmed: SAME with the start anchor.
    pub confirmed: bool,
    /// The decisions of the recovery (match_view, backtrack), in order.
    pub decisions: Vec<(String, String, String)>,
}

/// The recovery primitive on its own: anchors the start, walks `forward` steps toward
/// the view with the most free floor (keyframes as a segment takes them), anchors the far end, then backtracks to the
/// start as the loop does. For tests and the backtracking evaluation.
pub async fn out_and_back(
    body: &mut dyn Body,
    services: &mut Services,
    forward: u32,
    correct: bool,
) -> Result<OutAndBack, AgentError> {
    let mut body = Recording {
        inner: body,
        actions: Vec::new(),
        count: 0,
    };
    let body = &mut body;
    let spec = body.spec();
    let mut heading = Heading {
        steps_per_view: (60.0 / spec.turn_step_deg).round().max(1.0) as i32,
        facing: 0,
    };
    let mut mem = Memory {
        graph: AnchorGraph::default(),
        log: CycleLog::default(),
    };
    let start_scan = scan(body, &mut heading).await?;
    let (assoc, v) = visit(services, &mut mem.graph, &start_scan, true).await?;
    let (start, _) = mem.place(&assoc, v, &start_scan);
    // Out along the view with the farthest free floor, as a segment would go.
    let (grounded, _) = ground_scan(services, &start_scan, &mut mem.log).await;
    let view = grounded
        .iter()
        .enumerate()
        .filter_map(|(i, g)| match g {
            crate::ground::Grounding::Floor { y_px, .. } => Some((i, *y_px)),
            _ => None,
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i as i32)
        .unwrap_or(0);
    let towards = view * heading.steps_per_view;
    turn(body, &mut heading, towards).await?;
    let mut motion = Motion::new(body.frame());
    let mut keyframes = vec![body.frame().clone()];
    for _ in 0..forward {
        if body.episode_over() {
            break;
        }
        let img = body.act(Action::MoveForward).await?.clone();
        if motion.push(Action::MoveForward, &img) && motion.actions.len().is_multiple_of(4) {
            keyframes.push(img);
        }
    }
    let actions = motion.actions;
    keyframes.push(body.frame().clone());
    let far_scan = scan(body, &mut heading).await?;
    let (assoc, v) = visit(services, &mut mem.graph, &far_scan, true).await?;
    let (far, _) = mem.place(&assoc, v, &far_scan);
    mem.edge(&start, &far, actions.clone(), keyframes.clone());
    mem.log.decisions.clear();
    let leg = Leg {
        from: &start,
        actions: &actions,
        keyframes: &keyframes,
        behind: heading.full() / 2,
        correct,
    };
    let reached = backtrack(body, services, &mut heading, &mut mem, &leg).await?;
    Ok(OutAndBack {
        confirmed: reached.is_some_and(|(a, _)| a == start),
        decisions: mem
            .log
            .decisions
            .iter()
            .map(|d| (d.kind.clone(), d.outcome.clone(), d.rationale.clone()))
            .collect(),
    })
}

/// The perception ranking a failed RankViews falls back on: views with free floor
/// ahead, the farthest-reaching first, then the rest in order.
fn rank_by_floor(grounded: &[crate::ground::Grounding], views: usize) -> Vec<v1::RankedView> {
    let reach = |i: usize| match grounded.get(i) {
        Some(crate::ground::Grounding::Floor { y_px, .. }) => Some(*y_px),
        _ => None,
    };
    let mut order: Vec<usize> = (0..views).collect();
    order.sort_by(|a, b| match (reach(*a), reach(*b)) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => a.cmp(b),
    });
    order
        .into_iter()
        .enumerate()
        .map(|(rank, i)| v1::RankedView {
            view_index: i as u32,
            score: 1.0 - rank as f32 / views.max(1) as f32,
            reason: "fallback: ranked by free floor ahead (the backbone's ranking failed)".into(),
        })
        .collect()
}

/// Whether a reasoning failure is the backbone's answer being unusable (refused,
/// truncated, unreadable, rejected upstream): retrying the same call cannot help,
/// so the loop falls back instead of ending the episode.
fn is_bad_answer(status: &tonic::Status) -> bool {
    status.code() == tonic::Code::FailedPrecondition
        && navi_service::error::detail_of(status).is_some_and(|d| d.code.starts_with("vlm_"))
}

/// The stop a sub-goal is verified at: how it was associated, its scan, and the
/// recent cycle history the backbone reads.
#[derive(Clone, Copy)]
struct Stop<'a> {
    kind: v1::AssociationKind,
    scan: &'a v1::Scan,
    history: &'a [String],
}

/// How a verdict goes into the cycle log: the decision's kind ("verify",
/// "lookahead") and what its rationale is prefixed with (empty: nothing).
struct Note {
    label: &'static str,
    context: String,
}

/// VerifyProgress on a visit, recorded as a decision. A bad answer is UNCERTAIN for
/// this cycle (recorded as a fallback decision), never the end of the episode.
async fn verify_here(
    services: &mut Services,
    cfg: &AgentConfig,
    sub_goal: &v1::SubGoal,
    at: &Stop<'_>,
    note: Note,
    log: &mut CycleLog,
    out: &mut EpisodeOutcome,
) -> Result<(navi_domain::Verdict, String), AgentError> {
    let (v, why) = ask_verify(services, cfg, sub_goal, at, log, out).await?;
    let rationale = if note.context.is_empty() {
        why.clone()
    } else {
        format!("{}: {why}", note.context)
    };
    log.decide(note.label, format!("{v:?}").to_lowercase(), rationale);
    Ok((v, why))
}

async fn ask_verify(
    services: &mut Services,
    cfg: &AgentConfig,
    sub_goal: &v1::SubGoal,
    at: &Stop<'_>,
    log: &mut CycleLog,
    out: &mut EpisodeOutcome,
) -> Result<(navi_domain::Verdict, String), AgentError> {
    let Stop {
        kind,
        scan,
        history,
    } = *at;
    let reply = services
        .reasoning
        .verify_progress(v1::VerifyProgressRequest {
            backbone: cfg.backbone.clone(),
            sub_goal: Some(sub_goal.clone()),
            association: kind as i32,
            visit: Some(scan.clone()),
            semantics: None,
            history: history.to_vec(),
        })
        .await;
    match reply {
        Ok(r) => {
            let r = r.into_inner();
            log.call(out, "verify", &r.call);
            let v = navi_proto::verdict_from_wire(r.verdict)
                .map_err(|e| AgentError::Protocol(e.to_string()))?;
            Ok((v, r.rationale))
        }
        Err(status) if is_bad_answer(&status) => {
            out.fallbacks += 1;
            let why = format!("verify failed ({}): uncertain", status.message());
            log.decide("fallback", "verify uncertain", why.clone());
            Ok((navi_domain::Verdict::Uncertain, why))
        }
        Err(status) => Err(AgentError::Rpc {
            service: "reasoning",
            status,
        }),
    }
}

/// Runs the loop until the terminal sub-goal commits (STOP) or the body's action
/// budget is spent, without a store.
pub async fn run_episode(
    body: &mut dyn Body,
    services: &mut Services,
    cfg: &AgentConfig,
) -> Result<EpisodeOutcome, AgentError> {
    run_episode_with(body, services, cfg, &mut NoSink, &[]).await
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

/// The loop, handing every cycle to `sink`; with `resume` (the committed cycles of an
/// interrupted run of this episode, in order) it replays their actions on the freshly
/// reset body, restores the graph and state, rescans and goes on.
pub async fn run_episode_with(
    body: &mut dyn Body,
    services: &mut Services,
    cfg: &AgentConfig,
    sink: &mut dyn CycleSink,
    resume: &[CycleRecord],
) -> Result<EpisodeOutcome, AgentError> {
    let mut body = Recording {
        inner: body,
        actions: Vec::new(),
        count: 0,
    };
    let body = &mut body;
    let spec = body.spec();
    let steps_per_view = (60.0 / spec.turn_step_deg).round().max(1.0) as i32;
    let mut heading = Heading {
        steps_per_view,
        facing: 0,
    };
    let (mut mem, mut out, mut sub_goals, mut g, mut hops_used, mut here, mut history, mut cycle);
    let mut branch: Vec<(usize, u32)>;
    let mut current_scan;
    if resume.is_empty() {
        mem = Memory {
            graph: AnchorGraph::default(),
            log: CycleLog::default(),
        };
        out = EpisodeOutcome::default();
        let request = v1::DecomposeRequest {
            backbone: cfg.backbone.clone(),
            instruction: body.instruction().to_string(),
        };
        // A bad answer is asked once more (a sampled model may answer otherwise);
        // a second one ends the episode with its cause.
        let dec = match services.reasoning.decompose(request.clone()).await {
            Err(status) if is_bad_answer(&status) => {
                out.fallbacks += 1;
                mem.log
                    .decide("fallback", "decompose again", status.message().to_string());
                services.reasoning.decompose(request).await
            }
            other => other,
        }
        .map_err(rpc("reasoning"))?
        .into_inner();
        mem.log.call(&mut out, "decompose", &dec.call);
        let (folded, exits);
        (sub_goals, folded) = crate::plan::fold_turns(dec.sub_goals);
        exits = if cfg.fold_exits {
            crate::plan::fold_exits(&mut sub_goals)
        } else {
            0
        };
        if exits > 0 {
            mem.log.decide(
                "plan",
                format!("{exits} exits given their next room"),
                "an exit is complete in the room the next sub-goal enters",
            );
        }
        if folded > 0 {
            mem.log.decide(
                "plan",
                format!("{folded} turns folded"),
                "a bare turn steers the next sub-goal's selection",
            );
        }
        mem.log.extras.sub_goals = sub_goals
            .iter()
            .map(|g| SubGoalRecord {
                index: g.index,
                text: g.text.clone(),
                completion: v1::CompletionType::try_from(g.completion)
                    .map(|c| {
                        c.as_str_name()
                            .trim_start_matches("COMPLETION_TYPE_")
                            .to_lowercase()
                    })
                    .unwrap_or_default(),
                terminal: g.terminal,
            })
            .collect();
        out.sub_goals = sub_goals.len();
        if sub_goals.is_empty() {
            return Err(AgentError::Protocol(
                "decomposition gave no sub-goals".into(),
            ));
        }
        let t = Instant::now();
        current_scan = scan(body, &mut heading).await?;
        out.spend.scan += body.count;
        let (assoc, v) = visit(services, &mut mem.graph, &current_scan, cfg.graph).await?;
        (here, _) = mem.place(&assoc, v, &current_scan);
        mem.log.time("anchor", t, 0);
        g = 0usize;
        hops_used = 0u32;
        history = Vec::new();
        branch = Vec::new();
        cycle = 0u32;
        mem.log.decide(
            "start",
            format!("{} sub-goals", sub_goals.len()),
            "decomposed",
        );
        commit_cycle(
            sink, body, &mut mem, cycle, &sub_goals, g, hops_used, &here, &history, &branch, &out,
        )
        .await?;
    } else {
        let snap;
        (mem, snap) = restore(body, resume).await?;
        sub_goals = snap
            .sub_goals
            .iter()
            .map(|s| {
                <v1::SubGoal as prost::Message>::decode(unb64(s)?.as_slice())
                    .map_err(|e| AgentError::Protocol(format!("resume sub-goal: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        out = snap.outcome;
        g = snap.g;
        hops_used = snap.hops_used;
        here = AnchorId(snap.here);
        history = snap.history;
        branch = snap.branch;
        cycle = resume.last().map(|r| r.cycle).unwrap_or(0);
        out.resumed += 1;
        // The replay leaves the body where the last committed cycle left it, but the
        // heading bookkeeping restarts: a fresh scan re-anchors both.
        body.take();
        let c0 = body.count;
        current_scan = scan(body, &mut heading).await?;
        out.spend.scan += body.count - c0;
    }
    let mut goal_cycles = 0u32;
    while g < sub_goals.len() && !body.episode_over() && out.cycles < cfg.max_cycles {
        out.cycles += 1;
        cycle += 1;
        goal_cycles += 1;
        if goal_cycles > cfg.sub_goal_cycles && !sub_goals[g].terminal && cfg.sub_goal_cycles > 0 {
            // A waypoint the verifier never confirms would hold the whole budget: move
            // on to the next sub-goal from here (the terminal one is never skipped).
            mem.log.decide(
                "advance",
                format!("sub-goal {} given up", sub_goals[g].index),
                format!("{} cycles without a commit", cfg.sub_goal_cycles),
            );
            out.given_up += 1;
            g += 1;
            goal_cycles = 1;
            hops_used = 0;
            branch.clear();
        }
        let sub_goal = &sub_goals[g];
        tracing::info!(cycle, sub_goal = g, "cycle");
        // SelectTarget over this stop's scan, excluding directions rejected here.
        let t = Instant::now();
        let mut excluded = mem.graph.rejected(&here, sub_goal.index);
        if excluded.len() >= current_scan.views.len() {
            // Every direction failed here: forget them and try again rather than stop.
            mem.graph.clear_rejected(&here, sub_goal.index);
            mem.log
                .decide("select", "reset", "every view was rejected here");
            excluded.clear();
        }
        let (grounded, masks) = ground_scan(services, &current_scan, &mut mem.log).await;
        let ranked = match services
            .reasoning
            .rank_views(v1::RankViewsRequest {
                backbone: cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                scan: Some(current_scan.clone()),
                memory_summary: mem.graph.summary(),
                excluded_views: excluded.clone(),
            })
            .await
        {
            Ok(r) => {
                let r = r.into_inner();
                mem.log.call(&mut out, "rank_views", &r.call);
                r.ranked
            }
            Err(status) if is_bad_answer(&status) => {
                out.fallbacks += 1;
                mem.log.decide(
                    "fallback",
                    "rank by floor",
                    format!(
                        "rank_views failed ({}): views ranked by free floor",
                        status.message()
                    ),
                );
                rank_by_floor(&grounded, current_scan.views.len())
            }
            Err(status) => {
                return Err(AgentError::Rpc {
                    service: "reasoning",
                    status,
                });
            }
        };
        let open = |v: u32| {
            !matches!(
                grounded.get(v as usize),
                Some(crate::ground::Grounding::Blocked)
            )
        };
        let allowed = |r: &&v1::RankedView| r.view_index < 6 && !excluded.contains(&r.view_index);
        // The best-ranked view with free floor ahead; when every one is blocked, the
        // best-ranked view anyway (local navigation turns away from walls).
        let pick = ranked
            .iter()
            .filter(allowed)
            .find(|r| open(r.view_index))
            .or_else(|| ranked.iter().find(allowed));
        let view = pick.map(|r| r.view_index).unwrap_or(0);
        let mut floor_target = match grounded.get(view as usize) {
            Some(crate::ground::Grounding::Floor { x_px, y_px }) => Some(v1::Point2 {
                x_px: *x_px,
                y_px: *y_px,
            }),
            _ => None,
        };
        // Head for the doorway or the thing itself when perception sees it there.
        let mut aimed = false;
        if let (Some(phrase), Some(img), Some(mask)) = (
            aim_phrase(sub_goal),
            current_scan
                .views
                .get(view as usize)
                .and_then(|v| v.image.as_ref()),
            masks.get(view as usize),
        ) && let Some((p, strength)) = aim_at(services, img, mask, &phrase).await
        {
            mem.log.decide(
                "aim",
                format!("{phrase} at ({:.0}, {:.0})", p.x_px, p.y_px),
                format!("detected, strength {strength:.2}"),
            );
            floor_target = Some(p);
            aimed = true;
        }
        mem.log.decide(
            "select",
            format!("view {view}"),
            pick.map(|r| r.reason.clone()).unwrap_or_default(),
        );
        let c0 = body.count;
        let point = if cfg.refine {
            refine_target(
                body,
                services,
                cfg,
                &mut heading,
                sub_goal,
                view,
                &mut mem.log,
                &mut out,
            )
            .await?
        } else {
            turn(body, &mut heading, view as i32 * steps_per_view).await?;
            floor_target
        };
        out.spend.face += body.count - c0;
        mem.log.time("select", t, 0);
        if body.episode_over() {
            break;
        }
        // ExecuteLocal
        let t = Instant::now();
        let c0 = body.count;
        let (arrived, actions, mut moved, mut keyframes, how) =
            execute_local(services, body, cfg, point).await?;
        if arrived && aimed && passes_through(sub_goal) && cfg.through_steps > 0 {
            let through = step_through(body, cfg.through_steps).await?;
            mem.log.decide(
                "through",
                format!("{} steps", through.len()),
                "on through the doorway",
            );
            moved.extend(through);
            keyframes.push(body.frame().clone());
        }
        out.spend.segment += body.count - c0;
        mem.log.time("execute", t, actions.len());
        if arrived {
            out.arrivals += 1;
        } else {
            out.segment_failures += 1;
        }
        if body.episode_over() {
            break;
        }
        if !arrived {
            // UpdateFailure: this direction is rejected here for this sub-goal. If the
            // body moved, it is at a new stop and scans again; nothing is verified.
            mem.graph.reject(&here, sub_goal.index, view);
            let line = format!("sub-goal {} view {view} {how}: rejected", sub_goal.index);
            mem.log.decide("move", "rejected", line.clone());
            out.decisions.push(line);
            if !moved.is_empty() {
                let t = Instant::now();
                let c0 = body.count;
                current_scan = scan(body, &mut heading).await?;
                out.spend.scan += body.count - c0;
                let (assoc, v) = visit(services, &mut mem.graph, &current_scan, cfg.graph).await?;
                let (to, _) = mem.place(&assoc, v, &current_scan);
                mem.edge(&here, &to, moved, keyframes);
                push_branch(&mut branch, mem.graph.edges.len() - 1, view);
                here = to;
                mem.log.time("anchor", t, 0);
            }
            commit_cycle(
                sink, body, &mut mem, cycle, &sub_goals, g, hops_used, &here, &history, &branch,
                &out,
            )
            .await?;
            continue;
        }
        // BuildVisit + Associate on the next stop's scan (reused for the next target).
        let from = here.clone();
        let t = Instant::now();
        let c0 = body.count;
        current_scan = scan(body, &mut heading).await?;
        out.spend.scan += body.count - c0;
        let (assoc, v) = visit(services, &mut mem.graph, &current_scan, cfg.graph).await?;
        let (to, kind) = mem.place(&assoc, v, &current_scan);
        mem.log
            .decide("associate", format!("{kind:?}"), to.0.clone());
        mem.edge(&from, &to, moved, keyframes);
        push_branch(&mut branch, mem.graph.edges.len() - 1, view);
        here = to;
        mem.log.time("anchor", t, 0);
        let t = Instant::now();
        // VerifyProgress
        let at = Stop {
            kind,
            scan: &current_scan,
            history: &history,
        };
        let note = Note {
            label: "verify",
            context: String::new(),
        };
        let (v, rationale) =
            verify_here(services, cfg, sub_goal, &at, note, &mut mem.log, &mut out).await?;
        mem.log.time("verify", t, 0);
        let line = format!(
            "sub-goal {} view {view} {how} -> {:?} {v:?}: {}",
            sub_goal.index, kind, rationale
        );
        tracing::debug!(decision = %line, "cycle");
        out.decisions.push(line.clone());
        history.push(line);
        if history.len() > 8 {
            history.remove(0);
        }
        let (mut v, mut sub_goal) = (v, sub_goal);
        if v != navi_domain::Verdict::Commit
            && cfg.lookahead_terminal
            && !sub_goal.terminal
            && let Some(last) = sub_goals.last()
        {
            let at = Stop {
                kind,
                scan: &current_scan,
                history: &history,
            };
            let note = Note {
                label: "lookahead",
                context: format!("the terminal sub-goal {} here", last.index),
            };
            let (lv, why) =
                verify_here(services, cfg, last, &at, note, &mut mem.log, &mut out).await?;
            if lv == navi_domain::Verdict::Commit {
                out.decisions.push(format!(
                    "sub-goal {} (terminal) here -> Commit: {why}",
                    last.index
                ));
                g = sub_goals.len() - 1;
                sub_goal = last;
                v = lv;
            }
        }
        let mut stop = false;
        match v {
            navi_domain::Verdict::Commit => {
                out.committed += 1;
                hops_used = 0;
                branch.clear();
                if sub_goal.terminal {
                    stop = true;
                } else {
                    g += 1;
                    goal_cycles = 0;
                    // The stop that completed one sub-goal may complete the next (out
                    // of the kitchen is into the hallway): check it on the same visit
                    // before spending actions on it.
                    while g < sub_goals.len() && cfg.chain_verify {
                        let next = &sub_goals[g];
                        let at = Stop {
                            kind,
                            scan: &current_scan,
                            history: &history,
                        };
                        let note = Note {
                            label: "verify",
                            context: format!("on arrival for sub-goal {}", next.index),
                        };
                        let (nv, why) =
                            verify_here(services, cfg, next, &at, note, &mut mem.log, &mut out)
                                .await?;
                        if nv != navi_domain::Verdict::Commit {
                            break;
                        }
                        out.committed += 1;
                        let line = format!("sub-goal {} here too -> Commit: {why}", next.index);
                        out.decisions.push(line);
                        if next.terminal {
                            stop = true;
                            break;
                        }
                        g += 1;
                    }
                }
                if stop && body.episode_over() {
                    // The scan that verified it spent the last action: no STOP can
                    // be sent any more.
                    mem.log.decide(
                        "stop",
                        "too late",
                        "the terminal sub-goal committed after the last action",
                    );
                } else if stop {
                    body.act(Action::Stop).await?;
                    out.spend.stop += 1;
                    out.stop_called = true;
                    mem.log
                        .decide("stop", "stop", "the terminal sub-goal committed");
                }
            }
            navi_domain::Verdict::Intermediate => {}
            navi_domain::Verdict::Wrong | navi_domain::Verdict::Uncertain => {
                mem.graph.reject(&from, sub_goal.index, view);
                if hops_used < cfg.hops {
                    // Explore onward from here within the budget.
                    hops_used += 1;
                    mem.log
                        .decide("explore", format!("hop {hops_used}"), "within the budget");
                } else if cfg.hops > 0 && cfg.graph {
                    out.backtracks += 1;
                    let t = Instant::now();
                    let before = body.actions.len();
                    let c0 = body.count;
                    // Back along the branch, newest edge first, as long as every
                    // return is confirmed; each start's direction is rejected there.
                    // The first edge back starts from the scan just taken on arrival;
                    // each later one from the scan at the return, whose base is the
                    // reverse of the departure heading of the edge just undone.
                    let mut behind = heading.full() / 2;
                    while let Some((e, start_view)) = branch.pop() {
                        let Some(edge) = mem.graph.edges.get(e) else {
                            break;
                        };
                        let (parent, acts, kfs) = (
                            edge.from.clone(),
                            edge.actions.clone(),
                            edge.keyframes.clone(),
                        );
                        mem.graph.reject(&parent, sub_goal.index, start_view);
                        let leg = Leg {
                            from: &parent,
                            actions: &acts,
                            keyframes: &kfs,
                            behind,
                            correct: true,
                        };
                        let Some((to, scan)) =
                            backtrack(body, services, &mut heading, &mut mem, &leg).await?
                        else {
                            break;
                        };
                        behind = -(start_view as i32) * heading.steps_per_view;
                        let confirmed = to == parent;
                        here = to;
                        current_scan = scan;
                        if !confirmed {
                            break;
                        }
                    }
                    branch.clear();
                    hops_used = 0;
                    mem.log.time("backtrack", t, body.actions.len() - before);
                    out.spend.recovery += body.count - c0;
                }
            }
        }
        commit_cycle(
            sink, body, &mut mem, cycle, &sub_goals, g, hops_used, &here, &history, &branch, &out,
        )
        .await?;
        if stop {
            break;
        }
    }
    out.anchors = mem.graph.anchors.len();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records actions; shows a blank frame. Enough to check the turning arithmetic.
    struct Recorder {
        actions: Vec<Action>,
        frame: v1::Image,
        budget: u32,
    }

    #[tonic::async_trait]
    impl Body for Recorder {
        fn spec(&self) -> navi_domain::BodySpec {
            navi_domain::BodySpec {
                hfov_deg: 90.0,
                image_width: 2,
                image_height: 2,
                forward_step_m: 0.25,
                turn_step_deg: 15.0,
                max_actions: self.budget,
            }
        }
        fn instruction(&self) -> &str {
            "walk"
        }
        fn frame(&self) -> &v1::Image {
            &self.frame
        }
        fn actions_remaining(&self) -> u32 {
            self.budget - self.actions.len() as u32
        }
        fn episode_over(&self) -> bool {
            self.actions.len() as u32 >= self.budget
        }
        async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError> {
            self.actions.push(action);
            Ok(&self.frame)
        }
    }

    fn recorder(budget: u32) -> Recorder {
        Recorder {
            actions: Vec::new(),
            frame: v1::Image::default(),
            budget,
        }
    }

    #[tokio::test]
    async fn a_scan_is_twenty_left_turns_and_views_are_reached_the_short_way() {
        let mut body = recorder(500);
        let mut h = Heading {
            steps_per_view: 4,
            facing: 0,
        };
        let s = scan(&mut body, &mut h).await.expect("scan");
        assert_eq!(s.views.len(), 6);
        assert_eq!(s.views[5].yaw_in_scan_deg, 300.0);
        assert_eq!(body.actions, vec![Action::TurnLeft; 20]);
        // facing view 5 (300 deg): view 0 is one view to the left, view 3 three views
        // either way (left wins ties), view 4 one view to the right.
        let cases = [
            (0, Action::TurnLeft, 4),
            (4, Action::TurnRight, 4),
            (5, Action::TurnLeft, 0),
        ];
        for (view, dir, n) in cases {
            let mut body = recorder(500);
            let mut h = Heading {
                steps_per_view: 4,
                facing: 20,
            };
            turn(&mut body, &mut h, view * 4).await.expect("turn");
            assert_eq!(body.actions, vec![dir; n], "to view {view}");
            assert_eq!(h.facing, view * 4);
        }
    }

    #[tokio::test]
    async fn turning_stops_at_the_action_budget() {
        let mut body = recorder(3);
        let mut h = Heading {
            steps_per_view: 4,
            facing: 0,
        };
        turn(&mut body, &mut h, 8).await.expect("turn");
        assert_eq!(body.actions.len(), 3);
    }
}
