//! The Navi-Agent loop. It sees RGB frames through a [`Body`] and talks to the
//! reasoning, local-navigation and place services; it has no Evaluator, no pose and
//! no depth.

mod backtrack;
mod memory;
mod motion;
mod ports;
mod resume;
mod select;
mod verify;

#[cfg(test)]
mod tests;

pub use backtrack::{OutAndBack, out_and_back};
pub use ports::{
    CallPolicy, Grpc, LocalNavPort, PerceptionPort, PlacePort, Ports, ReasoningPort, SegmentStream,
    is_transient,
};

use crate::body::{Body, BodyError};
use crate::record::{CycleRecord, CycleSink, NoSink, SubGoalRecord};
use memory::{Memory, visit};
use motion::{Heading, Recording, Segment, execute_local, scan, step_through};
use navi_domain::{Action, AnchorId, Verdict};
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

impl AgentError {
    /// Whether the episode failed because a service was away or stopped answering,
    /// not because of anything in the episode: trying it again, resumed from its
    /// committed cycles, may succeed. A restarted environment no longer knows the
    /// session (NOT_FOUND), which a new reset cures.
    pub fn is_transient(&self) -> bool {
        let lost = |s: &tonic::Status| is_transient(s) || s.code() == tonic::Code::DeadlineExceeded;
        match self {
            AgentError::Rpc { status, .. } => lost(status),
            AgentError::Body(BodyError::Rpc(status)) => {
                lost(status) || status.code() == tonic::Code::NotFound
            }
            AgentError::Body(BodyError::Reply(_)) | AgentError::Protocol(_) => false,
        }
    }
}

impl AgentError {
    /// A short stable code for reports: `SERVICE:CODE`, where CODE is the service's
    /// `ErrorDetail` code or the gRPC code (`reasoning:vlm_refused`,
    /// `localnav:deadline_exceeded`), `environment:...` for the body, `protocol`.
    pub fn code(&self) -> String {
        match self {
            AgentError::Rpc { service, status } => format!("{service}:{}", status_code(status)),
            AgentError::Body(BodyError::Rpc(status)) => {
                format!("environment:{}", status_code(status))
            }
            AgentError::Body(BodyError::Reply(_)) => "environment:bad_reply".into(),
            AgentError::Protocol(_) => "protocol".into(),
        }
    }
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
    /// Deadlines and retries of every call the loop makes.
    pub policy: CallPolicy,
}

impl Services {
    /// The clients as the loop's ports, each call under `policy`.
    pub fn ports(&mut self) -> Ports<'_> {
        let policy = self.policy;
        Ports {
            reasoning: Box::new(Grpc {
                client: &mut self.reasoning,
                policy,
            }),
            localnav: Box::new(Grpc {
                client: &mut self.localnav,
                policy,
            }),
            place: Box::new(Grpc {
                client: &mut self.place,
                policy,
            }),
            perception: self
                .perception
                .as_mut()
                .map(|p| Box::new(Grpc { client: p, policy }) as Box<dyn PerceptionPort + '_>),
        }
    }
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
    /// Where the target point sits in the chosen view, as a fraction of the height,
    /// for the reference camera (1.25 m above the floor, 90 degree vertical field):
    /// 0.62 is the floor about 5.2 m ahead. Another body aims at the row where its
    /// own camera (BodySpec's height and field of view) sees that floor distance.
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
    /// The look-ahead commits the terminal sub-goal only where the last room the
    /// instruction names before it is confirmed (that room's sub-goal verified on the
    /// same visit): the stop target is in that room, and a doorway or a rug seen in
    /// another room is not it.
    pub lookahead_room_gate: bool,
    /// Where a commit's same-visit chain stops short of the terminal sub-goal (at a
    /// direction it does not complete, or a waypoint not met there), the terminal
    /// one is looked for on that visit too, gated as the look-ahead is.
    pub lookahead_after_chain: bool,
    /// A room change whose chosen doorway's box already reaches the body's feet (the
    /// body at its threshold, where the floor mask sees no floor under it) heads
    /// through the middle of the opening, and on through it, instead of for the
    /// farthest free floor of the view.
    pub aim_at_threshold: bool,
    /// A sub-goal's first move (until a segment under it has moved the body) is
    /// chosen among the views its direction word points to (within half a view's
    /// spacing), where one of them has free floor ahead: the backbone ranks those.
    pub direction_first: bool,
    /// The same-visit chain may complete a direction sub-goal ("make a right at the
    /// doorway"). Off: the chain stops before it, so the direction steers the next
    /// selection instead of completing where the body already stands.
    pub chain_directions: bool,
    /// On the terminal sub-goal, keep the last action for a STOP and stop where the
    /// body is when the budget can no longer pay for another cycle (out of actions,
    /// an episode never succeeds). Off: the budget simply runs out.
    pub stop_on_budget: bool,
    /// After the terminal thing or doorway commits, walk up to where perception sees
    /// it before the STOP (one segment). Off: STOP where it was verified.
    pub approach_terminal: bool,
    /// A room exit followed by a room entry completes in the entered room
    /// (`plan::fold_exits`).
    pub fold_exits: bool,
    /// A sub-goal's direction word steers only its first move: once a segment under
    /// it has moved the body, its later selections rank as if it said nothing of a
    /// direction. The word is relative to where the sub-goal began; read again at
    /// every stop, "left" turns the body left at each one, in a circle.
    pub direction_once: bool,
    /// A stop reached by a segment of at least this many forward steps is not the
    /// anchor the segment left: Associate's Same or Ambiguous naming only that
    /// anchor is taken as New (the executed edge is the evidence; a room looks
    /// alike a few metres on). 0: Associate's answer stands.
    pub moved_is_new: u32,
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
            lookahead_room_gate: true,
            lookahead_after_chain: false,
            aim_at_threshold: false,
            direction_first: true,
            chain_directions: false,
            stop_on_budget: true,
            approach_terminal: true,
            fold_exits: true,
            direction_once: false,
            moved_is_new: 0,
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
    /// Tokens of the calls that answered, repair and larger-budget rounds included.
    #[serde(default)]
    pub input_tokens: u64,
    #[serde(default)]
    pub output_tokens: u64,
    /// Rounds beyond the first that bad replies cost (repairs, larger budgets), and
    /// their tokens (part of the totals above).
    #[serde(default)]
    pub extra_rounds: u32,
    #[serde(default)]
    pub extra_input_tokens: u64,
    #[serde(default)]
    pub extra_output_tokens: u64,
    /// The fallbacks by the backbone's failure code (`vlm_refused`, ...).
    #[serde(default)]
    pub reply_failures: std::collections::BTreeMap<String, u32>,
    /// Why the episode ended in an error ([`AgentError::code`]); set by the runner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_code: Option<String>,
}

impl EpisodeOutcome {
    fn call(&mut self, c: &Option<v1::CallInfo>) {
        if let Some(c) = c {
            self.vlm_calls += 1;
            self.vlm_cache_hits += u32::from(c.cache_hit);
            self.cost_usd += c.cost_usd;
            self.input_tokens += u64::from(c.input_tokens);
            self.output_tokens += u64::from(c.output_tokens);
            self.extra_rounds += c.extra_rounds;
            self.extra_input_tokens += u64::from(c.extra_input_tokens);
            self.extra_output_tokens += u64::from(c.extra_output_tokens);
        }
    }

    /// A bad backbone answer the loop fell back from, counted by its code.
    fn fell_back(&mut self, status: &tonic::Status) {
        self.fallbacks += 1;
        *self.reply_failures.entry(status_code(status)).or_default() += 1;
    }
}

/// A status's stable code: the service's `ErrorDetail` code where it sent one, else
/// the gRPC code in snake case.
fn status_code(status: &tonic::Status) -> String {
    navi_service::error::detail_of(status)
        .map(|d| d.code)
        .unwrap_or_else(|| snake(&format!("{:?}", status.code())))
}

fn snake(camel: &str) -> String {
    let mut out = String::new();
    for (i, ch) in camel.chars().enumerate() {
        if ch.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(ch.to_ascii_lowercase());
    }
    out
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
    run_episode_on(body, services.ports(), cfg, sink, resume).await
}

/// [`run_episode_with`] over any implementation of the service ports.
pub async fn run_episode_on(
    body: &mut dyn Body,
    ports: Ports<'_>,
    cfg: &AgentConfig,
    sink: &mut dyn CycleSink,
    resume: &[CycleRecord],
) -> Result<EpisodeOutcome, AgentError> {
    let mut ep = Episode::new(body, ports, cfg, sink);
    if resume.is_empty() {
        ep.start().await?;
    } else {
        ep.resume(resume).await?;
    }
    while ep.st.g < ep.st.sub_goals.len()
        && !ep.body.episode_over()
        && ep.out.cycles < cfg.max_cycles
    {
        if ep.cycle().await? == Flow::End {
            break;
        }
    }
    ep.out.anchors = ep.mem.graph.anchors.len();
    Ok(ep.out)
}

/// The loop's position between cycles: what is committed with every cycle (see
/// `resume::Snapshot`) plus the scan of the current stop.
struct LoopState {
    sub_goals: Vec<v1::SubGoal>,
    /// The sub-goal being worked on.
    g: usize,
    /// Outward hops taken since the last commit or return.
    hops_used: u32,
    /// The anchor the body is at.
    here: AnchorId,
    /// The last cycles' decisions, which the verifier reads.
    history: Vec<String>,
    /// The edges explored since the last commit or return, as (edge index in the
    /// graph, view chosen at its start), oldest first.
    branch: Vec<(usize, u32)>,
    cycle: u32,
    /// Cycles spent on the current sub-goal.
    goal_cycles: u32,
    /// The six views of the stop the body is at.
    scan: v1::Scan,
    /// The sub-goal (index into `sub_goals`) whose direction a segment has already
    /// walked (`AgentConfig::direction_once`).
    walked: Option<usize>,
}

/// Whether the loop goes on after a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Continue,
    End,
}

/// One episode in progress: the body (recording its actions), the services, the
/// memory and the outcome so far.
struct Episode<'a, 'p> {
    body: Recording<'a>,
    ports: Ports<'p>,
    cfg: &'a AgentConfig,
    sink: &'a mut dyn CycleSink,
    heading: Heading,
    mem: Memory,
    out: EpisodeOutcome,
    st: LoopState,
}

/// The target a cycle chose: a view of the current scan and the point to head for in
/// it (`None`: straight ahead), aimed at a detection or not.
struct Selection {
    view: u32,
    point: Option<v1::Point2>,
    aimed: bool,
}

impl<'a, 'p> Episode<'a, 'p> {
    fn new(
        body: &'a mut dyn Body,
        ports: Ports<'p>,
        cfg: &'a AgentConfig,
        sink: &'a mut dyn CycleSink,
    ) -> Self {
        let body = Recording::new(body);
        let heading = Heading::for_spec(&body.spec());
        Episode {
            body,
            ports,
            cfg,
            sink,
            heading,
            mem: Memory::default(),
            out: EpisodeOutcome::default(),
            st: LoopState {
                sub_goals: Vec::new(),
                g: 0,
                hops_used: 0,
                here: AnchorId(String::new()),
                history: Vec::new(),
                branch: Vec::new(),
                cycle: 0,
                goal_cycles: 0,
                scan: v1::Scan::default(),
                walked: None,
            },
        }
    }

    /// Decomposes the instruction, plans, scans and anchors the start, and commits
    /// cycle 0.
    async fn start(&mut self) -> Result<(), AgentError> {
        let decomposed = self.decompose().await?;
        self.st.sub_goals = self.plan(decomposed);
        self.out.sub_goals = self.st.sub_goals.len();
        if self.st.sub_goals.is_empty() {
            return Err(AgentError::Protocol(
                "decomposition gave no sub-goals".into(),
            ));
        }
        let t = Instant::now();
        (self.st.here, _) = self.scan_and_place().await?;
        self.mem.log.time("anchor", t, 0);
        self.mem.log.decide(
            "start",
            format!("{} sub-goals", self.st.sub_goals.len()),
            "decomposed",
        );
        self.commit().await
    }

    /// Scans the stop the body is at (its turns count as scan spend) and places the
    /// visit in the graph: the anchor it is and how it associated.
    async fn scan_and_place(&mut self) -> Result<(AnchorId, v1::AssociationKind), AgentError> {
        self.scan_and_place_after(None).await
    }

    /// [`Self::scan_and_place`] at the end of a motion: `left` is the anchor the
    /// motion started at and the forward steps it took
    /// (`AgentConfig::moved_is_new`).
    async fn scan_and_place_after(
        &mut self,
        left: Option<(&AnchorId, u32)>,
    ) -> Result<(AnchorId, v1::AssociationKind), AgentError> {
        let c0 = self.body.count;
        self.st.scan = scan(&mut self.body, &mut self.heading).await?;
        self.out.spend.scan += self.body.count - c0;
        let (mut assoc, v) = visit(
            &mut self.ports,
            &mut self.mem.graph,
            &self.st.scan,
            self.cfg.graph,
        )
        .await?;
        if let Some((from, steps)) = left
            && self.cfg.moved_is_new > 0
            && steps >= self.cfg.moved_is_new
            && memory::names_only(&assoc, from)
        {
            self.mem.log.decide(
                "associate",
                "new: walked away",
                format!(
                    "{steps} forward steps from {}, which Associate named",
                    from.0
                ),
            );
            assoc.decision = Some(v1::associate_response::Decision::NewPlace(v1::NewPlace {}));
        }
        Ok(self.mem.place(&assoc, v, &self.st.scan))
    }

    /// Decompose; a bad answer is asked once more (a sampled model may answer
    /// otherwise), a second one ends the episode with its cause.
    async fn decompose(&mut self) -> Result<Vec<v1::SubGoal>, AgentError> {
        let request = v1::DecomposeRequest {
            backbone: self.cfg.backbone.clone(),
            instruction: self.body.instruction().to_string(),
        };
        let dec = match self.ports.reasoning.decompose(request.clone()).await {
            Err(status) if verify::is_bad_answer(&status) => {
                self.out.fell_back(&status);
                self.mem
                    .log
                    .decide("fallback", "decompose again", status.message().to_string());
                self.ports.reasoning.decompose(request).await
            }
            other => other,
        }
        .map_err(rpc("reasoning"))?;
        self.mem.log.call(&mut self.out, "decompose", &dec.call);
        Ok(dec.sub_goals)
    }

    /// Folds bare turns into the next sub-goal and exits into the room entered next,
    /// recording what was folded and the plan's sub-goals.
    fn plan(&mut self, decomposed: Vec<v1::SubGoal>) -> Vec<v1::SubGoal> {
        let (mut sub_goals, folded) = crate::plan::fold_turns(decomposed);
        let exits = if self.cfg.fold_exits {
            crate::plan::fold_exits(&mut sub_goals)
        } else {
            0
        };
        if exits > 0 {
            self.mem.log.decide(
                "plan",
                format!("{exits} exits given their next room"),
                "an exit is complete in the room the next sub-goal enters",
            );
        }
        if folded > 0 {
            self.mem.log.decide(
                "plan",
                format!("{folded} turns folded"),
                "a bare turn steers the next sub-goal's selection",
            );
        }
        self.mem.log.extras.sub_goals = sub_goals.iter().map(sub_goal_record).collect();
        sub_goals
    }

    /// One select-move-verify cycle.
    async fn cycle(&mut self) -> Result<Flow, AgentError> {
        self.out.cycles += 1;
        self.st.cycle += 1;
        self.st.goal_cycles += 1;
        self.give_up_stale_waypoint();
        let sub_goal = self.st.sub_goals[self.st.g].clone();
        tracing::info!(cycle = self.st.cycle, sub_goal = self.st.g, "cycle");
        // Facing a view costs up to half a turn.
        let face = 3 * self.heading.steps_per_view.unsigned_abs();
        if self.budget_low(&sub_goal, face + 1) {
            return self
                .stop_on_budget("too few actions left to face a view and move")
                .await;
        }
        let sel = self.select(&self.steering(&sub_goal)).await?;
        if self.body.episode_over() {
            return Ok(Flow::End);
        }
        let seg = self.segment(&sub_goal, &sel).await?;
        if !seg.moved.is_empty() {
            self.st.walked = Some(self.st.g);
        }
        if self.body.episode_over() {
            return Ok(Flow::End);
        }
        if self.budget_low(&sub_goal, self.heading.full().unsigned_abs() + 1) {
            return self
                .stop_on_budget("too few actions left for the scan that would verify this stop")
                .await;
        }
        if !seg.arrived {
            self.on_segment_failure(&sub_goal, sel.view, seg).await?;
            return Ok(Flow::Continue);
        }
        let how = seg.how.clone();
        let (from, kind) = self.arrive(sel.view, seg).await?;
        let (verdict, target) = self.verify_arrival(&sub_goal, kind, sel.view, &how).await?;
        let stop = match verdict {
            Verdict::Commit => self.on_commit(&target, kind).await?,
            Verdict::Intermediate => false,
            Verdict::Wrong | Verdict::Uncertain => {
                self.on_wrong(&target, &from, sel.view).await?;
                false
            }
        };
        self.commit().await?;
        Ok(if stop { Flow::End } else { Flow::Continue })
    }

    /// The sub-goal as the selection reads it: with its direction word dropped once
    /// a segment under it has moved the body (`AgentConfig::direction_once`).
    fn steering(&self, sub_goal: &v1::SubGoal) -> v1::SubGoal {
        let mut g = sub_goal.clone();
        if self.cfg.direction_once && self.st.walked == Some(self.st.g) {
            g.direction = v1::Direction::None as i32;
        }
        g
    }

    /// On the terminal sub-goal, whether the budget can no longer pay for `need`
    /// more actions (the STOP among them).
    fn budget_low(&self, sub_goal: &v1::SubGoal, need: u32) -> bool {
        self.cfg.stop_on_budget && sub_goal.terminal && self.body.actions_remaining() <= need
    }

    /// The terminal sub-goal's last stop when the budget runs out: STOP where the
    /// body is, which is where the loop's last choice for the goal took it. An
    /// episode whose actions run out without a STOP never succeeds; this one is
    /// recorded as stopped on the budget, not as a verified commit.
    async fn stop_on_budget(&mut self, why: &str) -> Result<Flow, AgentError> {
        self.body.act(Action::Stop).await?;
        self.out.spend.stop += 1;
        self.out.stop_called = true;
        self.out
            .decisions
            .push(format!("stop on the budget: {why}"));
        self.mem.log.decide("stop", "budget", why);
        self.commit().await?;
        Ok(Flow::End)
    }

    /// A waypoint the verifier never confirms would hold the whole budget: after its
    /// cycles run out the loop moves on to the next sub-goal from here (the terminal
    /// one is never skipped).
    fn give_up_stale_waypoint(&mut self) {
        let cfg = self.cfg;
        let st = &mut self.st;
        if cfg.sub_goal_cycles == 0
            || st.goal_cycles <= cfg.sub_goal_cycles
            || st.sub_goals[st.g].terminal
        {
            return;
        }
        self.mem.log.decide(
            "advance",
            format!("sub-goal {} given up", st.sub_goals[st.g].index),
            format!("{} cycles without a commit", cfg.sub_goal_cycles),
        );
        self.out.given_up += 1;
        st.g += 1;
        st.goal_cycles = 1;
        st.hops_used = 0;
        st.branch.clear();
    }

    /// ExecuteLocal toward the selection, then on through the doorway a room change
    /// aimed at.
    async fn segment(
        &mut self,
        sub_goal: &v1::SubGoal,
        sel: &Selection,
    ) -> Result<Segment, AgentError> {
        let t = Instant::now();
        let c0 = self.body.count;
        // On the terminal sub-goal the last action is kept for the STOP.
        let reserve = u32::from(self.cfg.stop_on_budget && sub_goal.terminal);
        let mut seg = execute_local(
            &mut self.ports,
            &mut self.body,
            self.cfg,
            sel.point,
            reserve,
        )
        .await?;
        if seg.arrived
            && sel.aimed
            && select::passes_through(sub_goal)
            && self.cfg.through_steps > 0
        {
            let through = step_through(&mut self.body, self.cfg.through_steps, reserve).await?;
            self.mem.log.decide(
                "through",
                format!("{} steps", through.len()),
                "on through the doorway",
            );
            seg.moved.extend(through);
            seg.keyframes.push(self.body.frame().clone());
        }
        self.out.spend.segment += self.body.count - c0;
        self.mem.log.time("execute", t, seg.actions.len());
        if seg.arrived {
            self.out.arrivals += 1;
        } else {
            self.out.segment_failures += 1;
        }
        Ok(seg)
    }

    /// UpdateFailure: the direction is rejected here for this sub-goal. If the body
    /// moved, it is at a new stop and scans again; nothing is verified.
    async fn on_segment_failure(
        &mut self,
        sub_goal: &v1::SubGoal,
        view: u32,
        seg: Segment,
    ) -> Result<(), AgentError> {
        self.mem.graph.reject(&self.st.here, sub_goal.index, view);
        let line = format!(
            "sub-goal {} view {view} {}: rejected",
            sub_goal.index, seg.how
        );
        self.mem.log.decide("move", "rejected", line.clone());
        self.out.decisions.push(line);
        if !seg.moved.is_empty() {
            self.arrive(view, seg).await?;
        }
        self.commit().await
    }

    /// BuildVisit + Associate on a new stop's scan (kept for the next selection), and
    /// the edge that led there. Returns the anchor left and how the stop associated.
    async fn arrive(
        &mut self,
        view: u32,
        seg: Segment,
    ) -> Result<(AnchorId, v1::AssociationKind), AgentError> {
        let from = self.st.here.clone();
        let t = Instant::now();
        let forward = seg
            .moved
            .iter()
            .filter(|a| **a == Action::MoveForward)
            .count() as u32;
        let (to, kind) = self.scan_and_place_after(Some((&from, forward))).await?;
        if seg.arrived {
            self.mem
                .log
                .decide("associate", format!("{kind:?}"), to.0.clone());
        }
        self.mem.edge(&from, &to, seg.moved, seg.keyframes);
        backtrack::push_branch(&mut self.st.branch, self.mem.graph.edges.len() - 1, view);
        self.st.here = to;
        self.mem.log.time("anchor", t, 0);
        Ok((from, kind))
    }

    /// A commit: the terminal sub-goal stops the episode (STOP); a waypoint moves on
    /// to the next sub-goal, checked on the same visit first. True when the episode
    /// ends here.
    async fn on_commit(
        &mut self,
        sub_goal: &v1::SubGoal,
        kind: v1::AssociationKind,
    ) -> Result<bool, AgentError> {
        self.out.committed += 1;
        self.st.hops_used = 0;
        self.st.branch.clear();
        let stop = sub_goal.terminal || {
            self.st.g += 1;
            self.st.goal_cycles = 0;
            self.cfg.chain_verify && self.chain_verify(kind).await?
        };
        if !stop {
            return Ok(false);
        }
        if self.cfg.approach_terminal && !self.body.episode_over() {
            let terminal = self.st.sub_goals[self.st.g.min(self.st.sub_goals.len() - 1)].clone();
            self.approach(&terminal).await?;
        }
        if self.body.episode_over() {
            // The scan that verified it spent the last action: no STOP can be sent.
            self.mem.log.decide(
                "stop",
                "too late",
                "the terminal sub-goal committed after the last action",
            );
        } else {
            self.body.act(Action::Stop).await?;
            self.out.spend.stop += 1;
            self.out.stop_called = true;
            self.mem
                .log
                .decide("stop", "stop", "the terminal sub-goal committed");
        }
        Ok(true)
    }

    /// A wrong or uncertain stop: the direction taken from `from` is rejected there;
    /// the loop explores on within the hop budget, then goes back along the branch.
    async fn on_wrong(
        &mut self,
        sub_goal: &v1::SubGoal,
        from: &AnchorId,
        view: u32,
    ) -> Result<(), AgentError> {
        self.mem.graph.reject(from, sub_goal.index, view);
        if self.st.hops_used < self.cfg.hops {
            self.st.hops_used += 1;
            self.mem.log.decide(
                "explore",
                format!("hop {}", self.st.hops_used),
                "within the budget",
            );
            Ok(())
        } else if self.cfg.hops > 0 && self.cfg.graph {
            self.return_along_branch(sub_goal).await
        } else {
            Ok(())
        }
    }
}

/// How a sub-goal is shown in the cycle record.
fn sub_goal_record(g: &v1::SubGoal) -> SubGoalRecord {
    SubGoalRecord {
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
    }
}
