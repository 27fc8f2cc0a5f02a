//! The whole loop against in-memory implementations of its service ports: a
//! corridor body whose frames carry how far along it the body is, a reasoning
//! service that commits a sub-goal by that distance, local navigation that walks
//! three steps, and a place service that sees every stop as new.

use super::*;
use crate::record::CycleSink;
use std::sync::{Arc, Mutex};

/// A straight corridor: every forward step is 0.25 m further along it. A frame's
/// first byte is the steps walked, its second the actions taken (so every frame
/// differs); the frames are not raw RGB, so no step counts as hitting a wall.
struct Corridor {
    steps: u8,
    actions: Vec<Action>,
    frame: v1::Image,
    budget: u32,
}

impl Corridor {
    fn new(budget: u32) -> Self {
        Corridor {
            steps: 0,
            actions: Vec::new(),
            frame: v1::Image {
                encoding: 0,
                width: 4,
                height: 4,
                data: vec![0, 0],
            },
            budget,
        }
    }
}

#[tonic::async_trait]
impl Body for Corridor {
    fn spec(&self) -> navi_domain::BodySpec {
        navi_domain::BodySpec {
            hfov_deg: 90.0,
            image_width: 4,
            image_height: 4,
            forward_step_m: 0.25,
            turn_step_deg: 10.0,
            max_actions: self.budget,
            camera_height_m: 1.25,
        }
    }
    fn instruction(&self) -> &str {
        "walk down the hall and stop at the door"
    }
    fn frame(&self) -> &v1::Image {
        &self.frame
    }
    fn actions_remaining(&self) -> u32 {
        self.budget.saturating_sub(self.actions.len() as u32)
    }
    fn episode_over(&self) -> bool {
        self.actions.len() as u32 >= self.budget || self.actions.last() == Some(&Action::Stop)
    }
    async fn act(&mut self, action: Action) -> Result<&v1::Image, BodyError> {
        self.actions.push(action);
        if action == Action::MoveForward {
            self.steps += 1;
        }
        self.frame.data = vec![self.steps, self.actions.len() as u8];
        Ok(&self.frame)
    }
}

/// Commits sub-goal 0 three steps along, the terminal sub-goal 1 six steps along.
#[derive(Default)]
struct Reasoning {
    verifies: u32,
    /// The plan Decompose answers; empty: walk down the hall, stop at the door.
    plan: Vec<v1::SubGoal>,
    /// The direction of every RankViews request, in order.
    ranked: Vec<i32>,
    /// The excluded views of every RankViews request, in order.
    excluded: Vec<Vec<u32>>,
    /// Steps along at which each sub-goal (by index) commits; empty: 3 for
    /// sub-goal 0, 6 for the rest.
    needed: Vec<u8>,
}

fn steps_in(scan: &Option<v1::Scan>) -> u8 {
    scan.as_ref()
        .and_then(|s| s.views.first())
        .and_then(|v| v.image.as_ref())
        .and_then(|i| i.data.first().copied())
        .unwrap_or(0)
}

#[tonic::async_trait]
impl ReasoningPort for Reasoning {
    async fn decompose(
        &mut self,
        _: v1::DecomposeRequest,
    ) -> Result<v1::DecomposeResponse, tonic::Status> {
        if !self.plan.is_empty() {
            return Ok(v1::DecomposeResponse {
                sub_goals: self.plan.clone(),
                call: None,
            });
        }
        let goal = |index: u32, text: &str, completion: v1::CompletionType, terminal| v1::SubGoal {
            index,
            text: text.into(),
            completion: completion as i32,
            terminal,
            ..Default::default()
        };
        Ok(v1::DecomposeResponse {
            sub_goals: vec![
                goal(
                    0,
                    "walk down the hall",
                    v1::CompletionType::DirectionFollow,
                    false,
                ),
                goal(1, "stop at the door", v1::CompletionType::PortalStop, true),
            ],
            call: None,
        })
    }
    async fn rank_views(
        &mut self,
        r: v1::RankViewsRequest,
    ) -> Result<v1::RankViewsResponse, tonic::Status> {
        self.ranked
            .push(r.sub_goal.as_ref().map(|g| g.direction).unwrap_or(-1));
        self.excluded.push(r.excluded_views.clone());
        let views = r.scan.map(|s| s.views.len()).unwrap_or(0) as u32;
        Ok(v1::RankViewsResponse {
            ranked: (0..views)
                .map(|i| v1::RankedView {
                    view_index: i,
                    score: 1.0 - i as f32 / 10.0,
                    reason: "down the corridor".into(),
                })
                .collect(),
            call: None,
        })
    }
    async fn refine_view(
        &mut self,
        _: v1::RefineViewRequest,
    ) -> Result<v1::RefineViewResponse, tonic::Status> {
        Err(tonic::Status::unimplemented("refine is off"))
    }
    async fn verify_progress(
        &mut self,
        r: v1::VerifyProgressRequest,
    ) -> Result<v1::VerifyProgressResponse, tonic::Status> {
        self.verifies += 1;
        let index = r.sub_goal.as_ref().map(|g| g.index);
        let needed = match index {
            Some(i) if (i as usize) < self.needed.len() => self.needed[i as usize],
            Some(0) => 3,
            _ => 6,
        };
        let verdict = if steps_in(&r.visit) >= needed {
            v1::Verdict::Commit
        } else {
            v1::Verdict::Intermediate
        };
        Ok(v1::VerifyProgressResponse {
            verdict: verdict as i32,
            rationale: format!("{} steps along", steps_in(&r.visit)),
            call: None,
        })
    }
}

/// Three forward steps, each answered by its frame, then arrival.
struct Walk;

struct WalkSegment {
    sent: u32,
    frames: u32,
}

#[tonic::async_trait]
impl LocalNavPort for Walk {
    async fn open(
        &mut self,
        start: v1::SegmentStart,
    ) -> Result<Box<dyn SegmentStream>, AgentError> {
        assert!(start.target_view.is_some() && start.point.is_some());
        Ok(Box::new(WalkSegment { sent: 0, frames: 0 }))
    }
}

#[tonic::async_trait]
impl SegmentStream for WalkSegment {
    async fn next(&mut self) -> Result<Option<v1::SegmentResponse>, AgentError> {
        assert_eq!(self.frames, self.sent, "an action is answered by its frame");
        let msg = if self.sent < 3 {
            self.sent += 1;
            v1::segment_response::Msg::Action(v1::ActionCommand {
                seq: u64::from(self.sent),
                action: v1::Action::MoveForward as i32,
                tracked_point: None,
                track_quality: 1.0,
            })
        } else {
            v1::segment_response::Msg::Arrival(v1::Arrival {
                bottom_exit: false,
                actions_taken: 3,
                actions: vec![],
            })
        };
        Ok(Some(v1::SegmentResponse { msg: Some(msg) }))
    }
    async fn frame(&mut self, frame: v1::Frame) -> Result<(), AgentError> {
        assert_eq!(frame.seq, u64::from(self.sent));
        self.frames += 1;
        Ok(())
    }
}

/// Every stop is a new place.
struct Places;

#[tonic::async_trait]
impl PlacePort for Places {
    async fn build_visit(
        &mut self,
        r: v1::BuildVisitRequest,
    ) -> Result<v1::BuildVisitResponse, tonic::Status> {
        Ok(v1::BuildVisitResponse {
            visit: Some(v1::VisitDescriptor {
                content_hash: format!("{}", steps_in(&r.scan)),
                ..Default::default()
            }),
            cache_hit: false,
        })
    }
    async fn associate(
        &mut self,
        _: v1::AssociateRequest,
    ) -> Result<v1::AssociateResponse, tonic::Status> {
        Ok(v1::AssociateResponse {
            decision: Some(v1::associate_response::Decision::NewPlace(v1::NewPlace {})),
            evidence: vec![],
        })
    }
    async fn match_view(
        &mut self,
        _: v1::MatchViewRequest,
    ) -> Result<v1::MatchViewResponse, tonic::Status> {
        Ok(v1::MatchViewResponse { result: None })
    }
}

/// Keeps every committed record; fails the commit numbered `fail_at` (a crash).
struct Keep {
    records: Arc<Mutex<Vec<CycleRecord>>>,
    fail_at: Option<usize>,
}

#[tonic::async_trait]
impl CycleSink for Keep {
    async fn commit(&mut self, record: &CycleRecord) -> Result<(), String> {
        let mut kept = self.records.lock().map_err(|e| e.to_string())?;
        if Some(kept.len()) == self.fail_at {
            return Err("the store went away".into());
        }
        kept.push(record.clone());
        Ok(())
    }
}

async fn run(
    body: &mut Corridor,
    sink: &mut Keep,
    resume: &[CycleRecord],
) -> (Result<EpisodeOutcome, AgentError>, u32) {
    run_with(body, sink, resume, &AgentConfig::default()).await
}

async fn run_with(
    body: &mut Corridor,
    sink: &mut Keep,
    resume: &[CycleRecord],
    cfg: &AgentConfig,
) -> (Result<EpisodeOutcome, AgentError>, u32) {
    run_plan(body, sink, resume, cfg, Vec::new()).await
}

async fn run_plan(
    body: &mut Corridor,
    sink: &mut Keep,
    resume: &[CycleRecord],
    cfg: &AgentConfig,
    plan: Vec<v1::SubGoal>,
) -> (Result<EpisodeOutcome, AgentError>, u32) {
    let mut reasoning = Reasoning {
        plan,
        ..Reasoning::default()
    };
    let out = run_reasoning(body, sink, resume, cfg, &mut reasoning).await;
    (out, reasoning.verifies)
}

/// The loop with `reasoning` and the walking, place-less rest.
async fn run_reasoning(
    body: &mut Corridor,
    sink: &mut Keep,
    resume: &[CycleRecord],
    cfg: &AgentConfig,
    reasoning: &mut Reasoning,
) -> Result<EpisodeOutcome, AgentError> {
    let (mut walk, mut places) = (Walk, Places);
    let ports = Ports {
        reasoning: Box::new(reasoning),
        localnav: Box::new(&mut walk),
        place: Box::new(&mut places),
        perception: None,
    };
    run_episode_on(body, ports, cfg, sink, resume).await
}

#[tokio::test]
async fn the_loop_walks_commits_each_sub_goal_and_stops_at_the_terminal_one() {
    let mut body = Corridor::new(500);
    let records = Arc::new(Mutex::new(Vec::new()));
    let mut sink = Keep {
        records: records.clone(),
        fail_at: None,
    };
    let (out, verifies) = run(&mut body, &mut sink, &[]).await;
    let out = out.expect("episode");
    assert!(out.stop_called);
    assert_eq!((out.sub_goals, out.committed, out.cycles), (2, 2, 2));
    assert_eq!(body.steps, 6);
    // Cycle 1 verifies sub-goal 0 (commit) and, on the same visit, sub-goal 1 (not
    // yet); cycle 2 verifies sub-goal 1 (commit).
    assert_eq!(verifies, 3);
    // A scan is five turns of six steps (60 degrees at 10); each cycle faces view 0
    // from view 5 (six steps left), walks three steps and scans the new stop.
    let s = &out.spend;
    assert_eq!((s.scan, s.face, s.segment, s.stop), (90, 12, 6, 1));
    assert_eq!(body.actions.len(), 109);
    assert_eq!(body.actions.last(), Some(&Action::Stop));
    assert_eq!(out.anchors, 3, "the start and two stops, all new");
    let kept = records.lock().expect("records");
    assert_eq!(
        kept.iter().map(|r| r.cycle).collect::<Vec<_>>(),
        vec![0, 1, 2]
    );
    let actions: usize = kept.iter().map(|r| r.actions.len()).sum();
    assert_eq!(actions, body.actions.len(), "every action is in one record");
}

#[tokio::test]
async fn a_crashed_episode_resumes_from_its_committed_cycles() {
    let records = Arc::new(Mutex::new(Vec::new()));
    let mut sink = Keep {
        records: records.clone(),
        fail_at: Some(2),
    };
    let mut body = Corridor::new(500);
    let (out, _) = run(&mut body, &mut sink, &[]).await;
    assert!(
        matches!(&out, Err(AgentError::Protocol(m)) if m.contains("store")),
        "{out:?}"
    );
    let committed = records.lock().expect("records").clone();
    assert_eq!(committed.len(), 2, "cycles 0 and 1 committed");
    let mut fresh = Corridor::new(500);
    let mut sink = Keep {
        records: records.clone(),
        fail_at: None,
    };
    let (out, _) = run(&mut fresh, &mut sink, &committed).await;
    let out = out.expect("resumed episode");
    assert_eq!(out.resumed, 1);
    assert!(out.stop_called);
    assert_eq!(out.committed, 2);
    assert_eq!(
        fresh.steps, 6,
        "the replay walked cycle 1's steps, cycle 2 the rest"
    );
    assert_eq!(fresh.actions.last(), Some(&Action::Stop));
}

#[tokio::test]
async fn on_the_terminal_sub_goal_the_last_actions_buy_a_stop() {
    // 100 actions: cycle 1 commits sub-goal 0 after 69 (scan 30, face 6, walk 3,
    // scan 30); cycle 2 faces (6) and walks (3), and the 22 actions left cannot pay
    // for the scan that would verify the stop (30), so the loop stops there.
    let fresh = || Keep {
        records: Arc::new(Mutex::new(Vec::new())),
        fail_at: None,
    };
    let mut body = Corridor::new(100);
    let (out, _) = run(&mut body, &mut fresh(), &[]).await;
    let out = out.expect("episode");
    assert!(out.stop_called);
    assert_eq!(out.committed, 1, "the terminal sub-goal was never verified");
    assert_eq!(body.actions.len(), 79);
    assert_eq!(body.actions.last(), Some(&Action::Stop));
    assert_eq!(body.steps, 6);
    assert!(
        out.decisions
            .iter()
            .any(|d| d.starts_with("stop on the budget")),
        "{:?}",
        out.decisions
    );
    // Off, the same budget runs out without a STOP.
    let cfg = AgentConfig {
        stop_on_budget: false,
        ..AgentConfig::default()
    };
    let mut body = Corridor::new(100);
    let (out, _) = run_with(&mut body, &mut fresh(), &[], &cfg).await;
    let out = out.expect("episode");
    assert!(!out.stop_called);
    assert_eq!(body.actions.len(), 100);
}

#[tokio::test]
async fn the_budget_ends_the_loop_without_a_stop() {
    // 60 actions run out on the waypoint (sub-goal 0), where no STOP is made.
    let mut body = Corridor::new(60);
    let mut sink = Keep {
        records: Arc::new(Mutex::new(Vec::new())),
        fail_at: None,
    };
    let (out, _) = run(&mut body, &mut sink, &[]).await;
    let out = out.expect("episode");
    assert!(!out.stop_called);
    assert_eq!(body.actions.len(), 60);
    assert!(!body.actions.contains(&Action::Stop));
}

#[tokio::test]
async fn a_direction_is_walked_not_completed_where_the_last_sub_goal_was() {
    // Enter a room (3 steps), make a right (a motion: 6 steps along), stop at the door.
    let goal = |index: u32, text: &str, completion: v1::CompletionType, direction| v1::SubGoal {
        index,
        text: text.into(),
        completion: completion as i32,
        direction: direction as i32,
        entities: vec!["doorway".into()],
        terminal: index == 2,
        ..Default::default()
    };
    let plan = vec![
        goal(
            0,
            "enter the hall",
            v1::CompletionType::RoomEnter,
            v1::Direction::None,
        ),
        goal(
            1,
            "make a right at the doorway",
            v1::CompletionType::DirectionFollow,
            v1::Direction::Right,
        ),
        goal(
            2,
            "stop at the door",
            v1::CompletionType::PortalStop,
            v1::Direction::None,
        ),
    ];
    let fresh = || Keep {
        records: Arc::new(Mutex::new(Vec::new())),
        fail_at: None,
    };
    let verified = |out: &EpisodeOutcome| {
        out.decisions
            .iter()
            .filter(|d| d.contains("here too"))
            .count()
    };
    let mut body = Corridor::new(500);
    let cfg = AgentConfig::default();
    let (out, verifies) = run_plan(&mut body, &mut fresh(), &[], &cfg, plan.clone()).await;
    let out = out.expect("episode");
    assert!(out.stop_called && out.committed == 3);
    // Cycle 1 commits the room and does not verify the turn on the same visit;
    // cycle 2 walks it (to 6 steps), commits it and, on that visit, the door.
    assert_eq!(verifies, 3);
    assert_eq!(verified(&out), 1);
    let cfg = AgentConfig {
        chain_directions: true,
        ..AgentConfig::default()
    };
    let mut body = Corridor::new(500);
    let (out, verifies) = run_plan(&mut body, &mut fresh(), &[], &cfg, plan).await;
    assert!(out.expect("episode").stop_called);
    assert_eq!(
        verifies, 4,
        "with the chain on, the turn is asked on the room's visit too"
    );
}

/// One episode on a fresh corridor with `plan`, the sub-goals committing at `needed`
/// steps along: the outcome, the reasoning service (with its request log) and the
/// steps the body walked.
async fn run_once(
    plan: Vec<v1::SubGoal>,
    needed: Vec<u8>,
    cfg: &AgentConfig,
) -> (EpisodeOutcome, Reasoning, u8) {
    let mut reasoning = Reasoning {
        plan,
        needed,
        ..Reasoning::default()
    };
    let mut body = Corridor::new(500);
    let mut sink = Keep {
        records: Arc::new(Mutex::new(Vec::new())),
        fail_at: None,
    };
    let out = run_reasoning(&mut body, &mut sink, &[], cfg, &mut reasoning)
        .await
        .expect("episode");
    (out, reasoning, body.steps)
}

/// "Turn left down the hall" (a direction with something to walk along: not a bare
/// turn, which the plan folds away), then "stop at the door".
fn left_down_the_hall() -> Vec<v1::SubGoal> {
    let goal = |index: u32, completion: v1::CompletionType, direction: v1::Direction| v1::SubGoal {
        index,
        text: format!("sub-goal {index}"),
        completion: completion as i32,
        direction: direction as i32,
        terminal: index == 1,
        entities: vec!["hall".into()],
        ..Default::default()
    };
    vec![
        goal(0, v1::CompletionType::DirectionFollow, v1::Direction::Left),
        goal(1, v1::CompletionType::PortalStop, v1::Direction::None),
    ]
}

#[tokio::test]
async fn a_direction_steers_the_first_move_of_its_sub_goal_only() {
    // The direction takes two segments (six steps); its second selection turns left
    // again unless `direction_once`.
    let asked = |cfg: AgentConfig| async move {
        let (out, reasoning, _) = run_once(left_down_the_hall(), vec![6, 6], &cfg).await;
        assert!(out.stop_called, "{:?}", out.decisions);
        (reasoning.ranked, out.decisions)
    };
    let (left, none) = (v1::Direction::Left as i32, v1::Direction::None as i32);
    let (ranked, decisions) = asked(AgentConfig::default()).await;
    assert_eq!(ranked, vec![left, left], "off by default: {decisions:?}");
    let cfg = AgentConfig {
        direction_once: true,
        ..AgentConfig::default()
    };
    let (ranked, decisions) = asked(cfg).await;
    assert_eq!(ranked, vec![left, none], "{decisions:?}");
}

#[tokio::test]
async fn the_first_move_of_a_sub_goal_is_chosen_among_the_views_its_direction_names() {
    // The first selection may only take the views at 60 and 120 degrees; once a
    // segment has moved the body, every view is the backbone's to rank again.
    let run_it = |direction_first| async move {
        let cfg = AgentConfig {
            direction_first,
            ..AgentConfig::default()
        };
        let (out, reasoning, _) = run_once(left_down_the_hall(), vec![6, 6], &cfg).await;
        assert!(out.stop_called);
        reasoning.excluded
    };
    let excluded = run_it(true).await;
    assert_eq!(excluded.first(), Some(&vec![0, 3, 4, 5]), "{excluded:?}");
    assert!(
        excluded.len() >= 2 && excluded[1..].iter().all(Vec::is_empty),
        "{excluded:?}"
    );
    let excluded = run_it(false).await;
    assert!(excluded.iter().all(Vec::is_empty), "{excluded:?}");
}

#[tokio::test]
async fn a_goal_in_sight_past_a_direction_ends_the_episode_on_that_visit() {
    // Enter the hall (3 steps), make a right, stop at the door: the door is in sight
    // of the hall's first stop (3 steps along), before the right turn was walked.
    let goal = |index: u32, completion: v1::CompletionType, direction: v1::Direction| v1::SubGoal {
        index,
        text: format!("sub-goal {index}"),
        completion: completion as i32,
        direction: direction as i32,
        entities: vec!["doorway".into()],
        terminal: index == 2,
        ..Default::default()
    };
    let plan = vec![
        goal(0, v1::CompletionType::RoomEnter, v1::Direction::None),
        goal(1, v1::CompletionType::DirectionFollow, v1::Direction::Right),
        goal(2, v1::CompletionType::PortalStop, v1::Direction::None),
    ];
    let run_it = |lookahead_after_chain| {
        let plan = plan.clone();
        async move {
            let cfg = AgentConfig {
                lookahead_after_chain,
                ..AgentConfig::default()
            };
            let (out, _, steps) = run_once(plan, vec![3, 6, 3], &cfg).await;
            (out, steps)
        }
    };
    let (out, steps) = run_it(true).await;
    assert!(out.stop_called);
    assert_eq!(steps, 3, "stopped on the hall's first visit");
    assert!(
        out.decisions.iter().any(|d| d.contains("(terminal) here")),
        "{:?}",
        out.decisions
    );
    let (out, steps) = run_it(false).await;
    assert!(out.stop_called);
    assert!(steps > 3, "without it, the right turn is walked first");
}
