//! The Navi-Agent loop. It sees RGB frames through a [`Body`] and talks to the
//! reasoning, local-navigation and place services; it has no Evaluator, no pose and
//! no depth.

use crate::body::{Body, BodyError};
use crate::graph::{AnchorGraph, Edge};
use navi_domain::{Action, AnchorId};
use navi_proto::v1;
use navi_proto::v1::local_nav_client::LocalNavClient;
use navi_proto::v1::place_client::PlaceClient;
use navi_proto::v1::reasoning_client::ReasoningClient;
use tonic::transport::Channel;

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
}

/// Loop parameters.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AgentConfig {
    pub backbone: String,
    /// Exploration budget in outward hops per sub-goal; 0 disables recovery.
    pub hops: u32,
    /// Steps a motion segment may take.
    pub segment_max_steps: u32,
    /// Where the target point sits in the chosen view, as a fraction of the height
    /// (0.62 of a 90-degree image is a floor point about 5 m ahead at 1.25 m height).
    pub target_row_fraction: f32,
    /// Upper bound on select-move-verify cycles.
    pub max_cycles: u32,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            backbone: "navi-rules".into(),
            hops: 1,
            segment_max_steps: 40,
            target_row_fraction: 0.62,
            max_cycles: 40,
        }
    }
}

/// What happened in one episode, as the agent knows it (no metrics: those are the
/// evaluator's).
#[derive(Debug, Clone, Default, serde::Serialize)]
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

/// One motion segment through the local-navigation stream; returns the actions taken,
/// keyframes, and whether it ended in arrival.
async fn execute_local(
    services: &mut Services,
    body: &mut dyn Body,
    cfg: &AgentConfig,
) -> Result<(bool, Vec<Action>, Vec<v1::Image>, String), AgentError> {
    let frame = body.frame().clone();
    let spec = body.spec();
    let point = v1::Point2 {
        x_px: frame.width as f32 / 2.0,
        y_px: frame.height as f32 * cfg.target_row_fraction,
    };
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
                    return Ok((false, actions, keyframes, "segment asked to stop".into()));
                }
                let img = body.act(action).await?.clone();
                actions.push(action);
                if actions.len() % 4 == 0 {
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
                return Ok((true, actions, keyframes, "arrival".into()));
            }
            Some(v1::segment_response::Msg::Failure(f)) => {
                let reason = v1::FailureReason::try_from(f.reason)
                    .map(|r| r.as_str_name().to_lowercase())
                    .unwrap_or_else(|_| "unknown".into());
                return Ok((false, actions, keyframes, format!("failure: {reason}")));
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

async fn visit(
    services: &mut Services,
    graph: &mut AnchorGraph,
    scan: &v1::Scan,
) -> Result<(v1::AssociateResponse, v1::VisitDescriptor), AgentError> {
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

/// Runs the loop until the terminal sub-goal commits (STOP) or the body's action
/// budget is spent.
pub async fn run_episode(
    body: &mut dyn Body,
    services: &mut Services,
    cfg: &AgentConfig,
) -> Result<EpisodeOutcome, AgentError> {
    let mut out = EpisodeOutcome::default();
    let spec = body.spec();
    let steps_per_view = (60.0 / spec.turn_step_deg).round().max(1.0) as i32;
    let mut heading = Heading {
        steps_per_view,
        facing: 0,
    };
    let dec = services
        .reasoning
        .decompose(v1::DecomposeRequest {
            backbone: cfg.backbone.clone(),
            instruction: body.instruction().to_string(),
        })
        .await
        .map_err(rpc("reasoning"))?
        .into_inner();
    out.call(&dec.call);
    let sub_goals = dec.sub_goals;
    out.sub_goals = sub_goals.len();
    if sub_goals.is_empty() {
        return Err(AgentError::Protocol(
            "decomposition gave no sub-goals".into(),
        ));
    }
    let mut graph = AnchorGraph::default();
    let mut current_scan = scan(body, &mut heading).await?;
    let (assoc, v) = visit(services, &mut graph, &current_scan).await?;
    let (mut here, _) = place_in_graph(&mut graph, &assoc, v);
    let mut g = 0usize;
    let mut hops_used = 0u32;
    let mut history: Vec<String> = Vec::new();
    while g < sub_goals.len() && !body.episode_over() && out.cycles < cfg.max_cycles {
        out.cycles += 1;
        let sub_goal = &sub_goals[g];
        // SelectTarget over this stop's scan, excluding directions rejected here.
        let excluded = graph.rejected(&here, sub_goal.index);
        let ranked = services
            .reasoning
            .rank_views(v1::RankViewsRequest {
                backbone: cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                scan: Some(current_scan.clone()),
                memory_summary: graph.summary(),
                excluded_views: excluded.clone(),
            })
            .await
            .map_err(rpc("reasoning"))?
            .into_inner();
        out.call(&ranked.call);
        let view = ranked
            .ranked
            .iter()
            .map(|r| r.view_index)
            .find(|v| *v < 6 && !excluded.contains(v))
            .unwrap_or(0);
        turn(body, &mut heading, view as i32 * steps_per_view).await?;
        // ExecuteLocal
        let (arrived, actions, keyframes, how) = execute_local(services, body, cfg).await?;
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
            graph.reject(&here, sub_goal.index, view);
            out.decisions.push(format!(
                "sub-goal {} view {view} {how}: rejected",
                sub_goal.index
            ));
            if !actions.is_empty() {
                current_scan = scan(body, &mut heading).await?;
                let (assoc, v) = visit(services, &mut graph, &current_scan).await?;
                let (to, _) = place_in_graph(&mut graph, &assoc, v);
                graph.edges.push(Edge {
                    from: here.clone(),
                    to: to.clone(),
                    actions,
                    keyframes,
                });
                here = to;
            }
            continue;
        }
        // BuildVisit + Associate on the next stop's scan (reused for the next target).
        let from = here.clone();
        current_scan = scan(body, &mut heading).await?;
        let (assoc, v) = visit(services, &mut graph, &current_scan).await?;
        let (to, kind) = place_in_graph(&mut graph, &assoc, v);
        graph.edges.push(Edge {
            from: from.clone(),
            to: to.clone(),
            actions: actions.clone(),
            keyframes,
        });
        here = to;
        // VerifyProgress
        let verdict = services
            .reasoning
            .verify_progress(v1::VerifyProgressRequest {
                backbone: cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                association: kind as i32,
                visit: Some(current_scan.clone()),
                semantics: None,
                history: history.clone(),
            })
            .await
            .map_err(rpc("reasoning"))?
            .into_inner();
        out.call(&verdict.call);
        let v = navi_proto::verdict_from_wire(verdict.verdict)
            .map_err(|e| AgentError::Protocol(e.to_string()))?;
        let line = format!(
            "sub-goal {} view {view} {how} -> {:?} {v:?}: {}",
            sub_goal.index, kind, verdict.rationale
        );
        tracing::debug!(decision = %line, "cycle");
        out.decisions.push(line.clone());
        history.push(line);
        if history.len() > 8 {
            history.remove(0);
        }
        match v {
            navi_domain::Verdict::Commit => {
                out.committed += 1;
                hops_used = 0;
                if sub_goal.terminal {
                    body.act(Action::Stop).await?;
                    out.stop_called = true;
                    break;
                }
                g += 1;
            }
            navi_domain::Verdict::Intermediate => {}
            navi_domain::Verdict::Wrong | navi_domain::Verdict::Uncertain => {
                graph.reject(&from, sub_goal.index, view);
                if hops_used < cfg.hops {
                    // Explore onward from here within the budget.
                    hops_used += 1;
                } else if cfg.hops > 0 {
                    // Backtrack: undo the segment open-loop (turn around, replay the
                    // actions mirrored), then accept the return only on SAME with the
                    // parent anchor.
                    out.backtracks += 1;
                    let behind = heading.facing + heading.full() / 2;
                    turn(body, &mut heading, behind).await?;
                    for a in actions.iter().rev() {
                        if body.episode_over() {
                            break;
                        }
                        body.act(inverse(*a)).await?;
                    }
                    if body.episode_over() {
                        break;
                    }
                    current_scan = scan(body, &mut heading).await?;
                    let (assoc, v) = visit(services, &mut graph, &current_scan).await?;
                    let back_same = matches!(
                        &assoc.decision,
                        Some(v1::associate_response::Decision::Same(s)) if s.anchor_id == from.0
                    );
                    if back_same {
                        here = from;
                    } else {
                        let (to, _) = place_in_graph(&mut graph, &assoc, v);
                        here = to;
                    }
                    hops_used = 0;
                }
            }
        }
    }
    out.anchors = graph.anchors.len();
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
