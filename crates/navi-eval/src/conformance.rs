//! `navi conformance --environment URL`: the contract suite any environment adapter
//! runs before the agent meets it. Each rule drives the adapter's `navi.v1.Environment`
//! and `navi.v1.Evaluator` the way the runner and the loop will, and names what it
//! found when it fails: listing and paging, reset, the counters of every step, what
//! the BodySpec promises (turn and forward steps checked against the evaluator's
//! poses, a full turn returning the start view), STOP, the action limit, unknown and
//! closed sessions, image encodings and sizes, error details in the standard model,
//! and the metrics of a scripted path checked against their VLN-CE definitions. No
//! rule needs the goal: the scripted path is fixed, not an oracle's.

use navi_domain::{EncodedImage, ImageLimits, RgbImage};
use navi_proto::v1;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_service::runner::Channel;
use std::time::Duration;

/// How one rule ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Passed,
    Failed,
    /// Not applicable to this adapter (say, an action limit too large to walk).
    Skipped,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Rule {
    pub name: &'static str,
    pub verdict: Verdict,
    pub detail: String,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub split: String,
    pub rules: Vec<Rule>,
}

impl Report {
    pub fn passed(&self) -> bool {
        self.rules.iter().all(|r| r.verdict != Verdict::Failed)
    }

    pub fn failed(&self) -> Vec<&'static str> {
        self.rules
            .iter()
            .filter(|r| r.verdict == Verdict::Failed)
            .map(|r| r.name)
            .collect()
    }
}

/// Longest the suite waits for one call.
const CALL_TIMEOUT: Duration = Duration::from_secs(30);
/// The action limit is walked only up to this many actions.
const MAX_LIMIT_WALK: u32 = 3000;
/// Episodes the paging rule compares.
const PAGES: usize = 5;

type Check = Result<String, String>;

struct Suite {
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    split: String,
    rules: Vec<Rule>,
}

async fn call<T>(
    what: &str,
    fut: impl std::future::Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> Result<T, String> {
    match tokio::time::timeout(CALL_TIMEOUT, fut).await {
        Err(_) => Err(format!("{what}: no answer in {} s", CALL_TIMEOUT.as_secs())),
        Ok(Err(s)) => Err(format!("{what}: {:?} {}", s.code(), s.message())),
        Ok(Ok(r)) => Ok(r.into_inner()),
    }
}

/// A call that must fail with `code` and carry an `ErrorInfo`.
async fn refused<T: std::fmt::Debug>(
    what: &str,
    code: tonic::Code,
    fut: impl std::future::Future<Output = Result<tonic::Response<T>, tonic::Status>>,
) -> Check {
    match tokio::time::timeout(CALL_TIMEOUT, fut).await {
        Err(_) => Err(format!("{what}: no answer in {} s", CALL_TIMEOUT.as_secs())),
        Ok(Ok(r)) => Err(format!(
            "{what}: accepted ({:?}), expected {code:?}",
            r.get_ref()
        )),
        Ok(Err(s)) if s.code() != code => Err(format!(
            "{what}: {:?} ({}), expected {code:?}",
            s.code(),
            s.message()
        )),
        Ok(Err(s)) => match navi_service::error::detail_of(&s) {
            None => Err(format!(
                "{what}: {code:?} without a google.rpc.ErrorInfo in grpc-status-details-bin"
            )),
            Some(d) => Ok(format!("{what}: {code:?}, reason {:?}", d.code)),
        },
    }
}

fn obs_of(o: Option<v1::Observation>, what: &str) -> Result<v1::Observation, String> {
    o.ok_or_else(|| format!("{what}: no observation"))
}

/// The frame decoded, checked against the body's size.
fn frame(obs: &v1::Observation, body: &v1::BodySpec) -> Result<RgbImage, String> {
    let img = obs.rgb.clone().ok_or("observation without rgb")?;
    let enc = EncodedImage::try_from(img).map_err(|e| format!("rgb: {e}"))?;
    if (enc.width, enc.height) != (body.image_width, body.image_height) {
        return Err(format!(
            "rgb is {}x{}, BodySpec says {}x{}",
            enc.width, enc.height, body.image_width, body.image_height
        ));
    }
    enc.check_header().map_err(|e| format!("rgb: {e}"))?;
    navi_vision::decode(&enc, &ImageLimits::default()).map_err(|e| format!("rgb: {e}"))
}

/// Mean absolute difference of two frames of one size, per channel value.
fn mad(a: &RgbImage, b: &RgbImage) -> f64 {
    let n = a.data.len().min(b.data.len()).max(1);
    a.data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| f64::from(x.abs_diff(*y)))
        .sum::<f64>()
        / n as f64
}

fn body_problems(b: &v1::BodySpec) -> Vec<String> {
    let mut p = Vec::new();
    if !(b.hfov_deg > 1.0 && b.hfov_deg < 180.0) {
        p.push(format!("hfov_deg {} outside (1, 180)", b.hfov_deg));
    }
    if b.image_width < navi_vision::MIN_SIDE_PX || b.image_height < navi_vision::MIN_SIDE_PX {
        p.push(format!(
            "image {}x{} under {} px a side",
            b.image_width,
            b.image_height,
            navi_vision::MIN_SIDE_PX
        ));
    }
    if !(b.forward_step_m > 0.0 && b.forward_step_m <= 5.0) {
        p.push(format!(
            "forward_step_m {} outside (0, 5]",
            b.forward_step_m
        ));
    }
    if !(b.turn_step_deg > 0.0 && b.turn_step_deg <= 90.0) {
        p.push(format!("turn_step_deg {} outside (0, 90]", b.turn_step_deg));
    }
    if b.max_actions == 0 {
        p.push("max_actions is 0".into());
    }
    if !(b.camera_height_m > 0.0 && b.camera_height_m <= 3.0) {
        p.push(format!(
            "camera_height_m {} outside (0, 3]",
            b.camera_height_m
        ));
    }
    p
}

/// Signed heading change in degrees, in (-180, 180].
fn yaw_delta(a: f64, b: f64) -> f64 {
    let d = (b - a).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

fn dist(a: &v1::WorldPose, b: &v1::WorldPose) -> f64 {
    ((a.x_m - b.x_m).powi(2) + (a.z_m - b.z_m).powi(2)).sqrt()
}

impl Suite {
    fn record(&mut self, name: &'static str, check: Check) {
        let (verdict, detail) = match check {
            Ok(d) => (Verdict::Passed, d),
            Err(d) => (Verdict::Failed, d),
        };
        self.rules.push(Rule {
            name,
            verdict,
            detail,
        });
    }

    fn skip(&mut self, name: &'static str, why: String) {
        self.rules.push(Rule {
            name,
            verdict: Verdict::Skipped,
            detail: why,
        });
    }

    async fn list(&mut self, size: u32, token: &str) -> Result<v1::ListEpisodesResponse, String> {
        let req = v1::ListEpisodesRequest {
            split: self.split.clone(),
            page_size: size,
            page_token: token.into(),
        };
        call("ListEpisodes", self.env.list_episodes(req)).await
    }

    async fn reset(&mut self, episode: &str) -> Result<v1::ResetResponse, String> {
        let req = v1::ResetRequest {
            split: self.split.clone(),
            episode_id: episode.into(),
        };
        call("Reset", self.env.reset(req)).await
    }

    async fn step(&mut self, session: &str, action: v1::Action) -> Result<v1::Observation, String> {
        let req = v1::StepRequest {
            session_id: session.into(),
            action: action as i32,
        };
        obs_of(call("Step", self.env.step(req)).await?.observation, "Step")
    }

    async fn close(&mut self, session: &str) {
        let req = v1::CloseRequest {
            session_id: session.into(),
        };
        let _ = call("Close", self.env.close(req)).await;
    }

    /// `list.episodes` and `list.paging`; the first episode's id.
    async fn listing(&mut self) -> Option<String> {
        let all = match self.list(1000, "").await {
            Ok(r) => r.episodes,
            Err(e) => {
                self.record("list.episodes", Err(e));
                return None;
            }
        };
        let mut ids: Vec<&str> = all.iter().map(|e| e.episode_id.as_str()).collect();
        let first: Vec<String> = ids.iter().take(PAGES).map(|s| s.to_string()).collect();
        let n = ids.len();
        ids.sort_unstable();
        ids.dedup();
        let check = if n == 0 {
            Err(format!("split {:?} lists no episodes", self.split))
        } else if ids.len() != n || ids.iter().any(|i| i.is_empty()) {
            Err(format!(
                "{n} episodes, {} distinct non-empty ids",
                ids.len()
            ))
        } else {
            Ok(format!("{n} episodes on the first page"))
        };
        let ok = check.is_ok();
        self.record("list.episodes", check);
        if !ok {
            return None;
        }
        let mut paged = Vec::new();
        let mut token = String::new();
        let mut check = Ok(String::new());
        for page in 0..PAGES {
            match self.list(1, &token).await {
                Err(e) => {
                    check = Err(e);
                    break;
                }
                Ok(r) if r.episodes.len() != 1 => {
                    check = Err(format!(
                        "page {page} of size 1 holds {} episodes",
                        r.episodes.len()
                    ));
                    break;
                }
                Ok(r) => {
                    paged.extend(r.episodes.into_iter().map(|e| e.episode_id));
                    if r.next_page_token.is_empty() {
                        break;
                    }
                    if r.next_page_token == token {
                        check = Err(format!("page {page} returns its own token again"));
                        break;
                    }
                    token = r.next_page_token;
                }
            }
        }
        if check.is_ok() {
            check = if paged == first {
                Ok(format!(
                    "{} pages of one episode follow the listing's order",
                    paged.len()
                ))
            } else {
                Err(format!(
                    "pages of size 1 give {paged:?}, the listing starts {first:?}"
                ))
            };
        }
        self.record("list.paging", check);
        let bad = v1::ListEpisodesRequest {
            split: self.split.clone(),
            page_size: 1,
            page_token: "\u{1}not a token\u{1}".into(),
        };
        let check = refused(
            "ListEpisodes with a forged page token",
            tonic::Code::InvalidArgument,
            self.env.list_episodes(bad),
        )
        .await;
        self.record("list.bad_token", check);
        first.into_iter().next()
    }

    async fn unknowns(&mut self, episode: &str) {
        let req = v1::ResetRequest {
            split: "conformance-no-such-split".into(),
            episode_id: episode.into(),
        };
        let check = refused(
            "Reset of an unknown split",
            tonic::Code::NotFound,
            self.env.reset(req),
        )
        .await;
        self.record("reset.unknown_split", check);
        let req = v1::ResetRequest {
            split: self.split.clone(),
            episode_id: "conformance-no-such-episode".into(),
        };
        let check = refused(
            "Reset of an unknown episode",
            tonic::Code::NotFound,
            self.env.reset(req),
        )
        .await;
        self.record("reset.unknown_episode", check);
        let req = v1::StepRequest {
            session_id: "conformance-no-such-session".into(),
            action: v1::Action::TurnLeft as i32,
        };
        let check = refused(
            "Step on an unknown session",
            tonic::Code::NotFound,
            self.env.step(req),
        )
        .await;
        self.record("session.unknown", check);
    }

    /// Reset's answer: `reset.body`, `reset.observation` and `image.frame`.
    fn reset_rules(&mut self, r: &v1::ResetResponse) -> Option<(v1::BodySpec, RgbImage)> {
        let Some(body) = r.body else {
            self.record("reset.body", Err("Reset returned no BodySpec".into()));
            return None;
        };
        let problems = body_problems(&body);
        let ok = problems.is_empty();
        self.record(
            "reset.body",
            if ok {
                Ok(format!("{body:?}"))
            } else {
                Err(problems.join("; "))
            },
        );
        let obs = r.observation.clone().unwrap_or_default();
        let check = if r.session_id.is_empty() {
            Err("empty session_id".into())
        } else if r.instruction.trim().is_empty() {
            Err("empty instruction".into())
        } else if obs.actions_taken != 0 || obs.actions_remaining != body.max_actions {
            Err(format!(
                "a fresh episode counts {} taken, {} remaining (max_actions {})",
                obs.actions_taken, obs.actions_remaining, body.max_actions
            ))
        } else if obs.episode_over {
            Err("a fresh episode is already over".into())
        } else {
            Ok(format!(
                "instruction of {} chars",
                r.instruction.chars().count()
            ))
        };
        self.record("reset.observation", check);
        let img = frame(&obs, &body);
        let out = img.as_ref().ok().cloned();
        self.record(
            "image.frame",
            img.map(|i| format!("{}x{} decoded", i.width, i.height)),
        );
        if ok { out.map(|i| (body, i)) } else { None }
    }

    /// Turns and steps on one session, against the evaluator's poses; then STOP and
    /// the scripted path's metrics.
    async fn walk(&mut self, episode: &str) {
        let r = match self.reset(episode).await {
            Ok(r) => r,
            Err(e) => {
                self.record("reset.observation", Err(e));
                return;
            }
        };
        let Some((body, start)) = self.reset_rules(&r) else {
            self.close(&r.session_id).await;
            return;
        };
        let sid = r.session_id.clone();
        let full = (360.0 / body.turn_step_deg).round() as u32;
        let mut script = vec![v1::Action::TurnLeft, v1::Action::TurnRight];
        script.extend(std::iter::repeat_n(v1::Action::TurnLeft, full as usize));
        script.extend(std::iter::repeat_n(v1::Action::MoveForward, 8));
        for _ in 0..full / 4 {
            script.push(v1::Action::TurnRight);
        }
        script.extend(std::iter::repeat_n(v1::Action::MoveForward, 4));
        if script.len() as u32 + 1 > body.max_actions {
            self.skip(
                "step.counters",
                format!(
                    "max_actions {} is under the {} actions of the script",
                    body.max_actions,
                    script.len() + 1
                ),
            );
            self.close(&sid).await;
            return;
        }
        let mut counters = Ok(format!("{} actions counted", script.len()));
        let mut frames = Vec::new();
        for (i, a) in script.iter().enumerate() {
            match self.step(&sid, *a).await {
                Err(e) => {
                    counters = Err(format!("action {i} ({a:?}): {e}"));
                    break;
                }
                Ok(o) => {
                    let n = i as u32 + 1;
                    if o.actions_taken != n
                        || o.actions_taken + o.actions_remaining != body.max_actions
                    {
                        counters = Err(format!(
                            "after {n} actions: {} taken, {} remaining (max_actions {})",
                            o.actions_taken, o.actions_remaining, body.max_actions
                        ));
                        break;
                    }
                    if o.episode_over {
                        counters = Err(format!("episode over after {n} actions, before STOP"));
                        break;
                    }
                    frames.push(frame(&o, &body));
                }
            }
        }
        let walked = counters.is_ok();
        self.record("step.counters", counters);
        if !walked {
            self.close(&sid).await;
            return;
        }
        if let Some(bad) = frames.iter().position(|f| f.is_err()) {
            let e = frames[bad].as_ref().err().cloned().unwrap_or_default();
            self.record("image.frames", Err(format!("after action {bad}: {e}")));
        } else {
            self.record(
                "image.frames",
                Ok(format!("{} frames decoded", frames.len())),
            );
        }
        // A full turn (after one left and one right) shows the start view again.
        let one_turn = frames
            .first()
            .and_then(|f| f.as_ref().ok())
            .map(|f| mad(&start, f));
        let round = frames
            .get(1 + full as usize)
            .and_then(|f| f.as_ref().ok())
            .map(|f| mad(&start, f));
        let check = match (one_turn, round) {
            (Some(one), Some(round)) if round <= 0.25 * one.max(1e-9) || round < 0.5 => {
                Ok(format!(
                    "{full} turns return the start view (difference {round:.2} against {one:.2} for one turn)"
                ))
            }
            (Some(one), Some(round)) => Err(format!(
                "{full} turns of {} degrees do not return the start view: difference {round:.2}, one turn {one:.2}",
                body.turn_step_deg
            )),
            _ => Err("frames did not decode".into()),
        };
        self.record("body.full_turn", check);

        let stop = self.step(&sid, v1::Action::Stop).await;
        let check = match stop {
            Err(e) => Err(format!("STOP: {e}")),
            Ok(o) if !o.episode_over => Err("STOP does not end the episode".into()),
            Ok(_) => {
                let req = v1::StepRequest {
                    session_id: sid.clone(),
                    action: v1::Action::TurnLeft as i32,
                };
                refused(
                    "Step after STOP",
                    tonic::Code::FailedPrecondition,
                    self.env.step(req),
                )
                .await
            }
        };
        self.record("stop.ends_episode", check);
        let taken = script.len() as u32 + 1;
        self.evaluated(&sid, &body, &script, taken).await;
        self.close(&sid).await;
        let req = v1::StepRequest {
            session_id: sid.clone(),
            action: v1::Action::TurnLeft as i32,
        };
        let check = refused(
            "Step on a closed session",
            tonic::Code::NotFound,
            self.env.step(req),
        )
        .await;
        self.record("session.closed", check);
    }

    /// `body.turn_step`, `body.forward_step` and `metrics.scripted`.
    async fn evaluated(
        &mut self,
        sid: &str,
        body: &v1::BodySpec,
        script: &[v1::Action],
        taken: u32,
    ) {
        let req = v1::TrajectoryRequest {
            session_id: sid.into(),
        };
        let traj = match call("Trajectory", self.eval.trajectory(req)).await {
            Ok(t) => t,
            Err(e) => {
                self.record("body.turn_step", Err(e));
                return;
            }
        };
        let poses = &traj.poses;
        if poses.len() != taken as usize + 1 {
            self.record(
                "body.turn_step",
                Err(format!(
                    "Trajectory has {} poses after {taken} actions (expected the start and one per action)",
                    poses.len()
                )),
            );
            return;
        }
        let mut turns = Ok(String::new());
        let mut left_sign = 0.0f64;
        let mut forward = Vec::new();
        for (i, a) in script.iter().enumerate() {
            let (p, q) = (&poses[i], &poses[i + 1]);
            match a {
                v1::Action::TurnLeft | v1::Action::TurnRight => {
                    let d = yaw_delta(p.yaw_deg, q.yaw_deg);
                    let sign = if *a == v1::Action::TurnLeft {
                        1.0
                    } else {
                        -1.0
                    };
                    if left_sign == 0.0 {
                        left_sign = d.signum() * sign;
                    }
                    if (d.abs() - body.turn_step_deg).abs() > 0.5 || d.signum() * sign != left_sign
                    {
                        turns = Err(format!(
                            "action {i} ({a:?}) turned {d:.2} degrees; BodySpec says {}",
                            body.turn_step_deg
                        ));
                        break;
                    }
                    if dist(p, q) > 0.01 {
                        turns = Err(format!("action {i} ({a:?}) moved {:.3} m", dist(p, q)));
                        break;
                    }
                }
                v1::Action::MoveForward => forward.push(dist(p, q)),
                _ => {}
            }
        }
        let turns = turns.map(|_| {
            format!(
                "every turn {} degrees, left and right opposite",
                body.turn_step_deg
            )
        });
        self.record("body.turn_step", turns);
        let longest = forward.iter().copied().fold(0.0f64, f64::max);
        let check = if let Some(over) = forward.iter().find(|d| **d > body.forward_step_m + 0.01) {
            Err(format!(
                "a forward step moved {over:.3} m; BodySpec says {}",
                body.forward_step_m
            ))
        } else if (longest - body.forward_step_m).abs() > 0.02 * body.forward_step_m + 0.005 {
            Err(format!(
                "the longest of {} forward steps moved {longest:.3} m; BodySpec says {}",
                forward.len(),
                body.forward_step_m
            ))
        } else {
            Ok(format!("forward steps of {longest:.3} m at most"))
        };
        self.record("body.forward_step", check);

        let req = v1::EpisodeMetricsRequest {
            session_id: sid.into(),
        };
        let check = match call("EpisodeMetrics", self.eval.episode_metrics(req)).await {
            Err(e) => Err(e),
            Ok(m) => metric_problems(&m, poses, taken),
        };
        self.record("metrics.scripted", check);
    }

    /// `limit.ends_episode` on a session of its own.
    async fn limit(&mut self, episode: &str) {
        let r = match self.reset(episode).await {
            Ok(r) => r,
            Err(e) => {
                self.record("limit.ends_episode", Err(e));
                return;
            }
        };
        let max = r.body.map(|b| b.max_actions).unwrap_or(0);
        if max == 0 || max > MAX_LIMIT_WALK {
            self.skip(
                "limit.ends_episode",
                format!("max_actions {max}: walked only up to {MAX_LIMIT_WALK}"),
            );
            self.close(&r.session_id).await;
            return;
        }
        let sid = r.session_id.clone();
        let mut check = Ok(format!(
            "over after exactly {max} actions, the next refused"
        ));
        for n in 1..=max {
            match self.step(&sid, v1::Action::TurnLeft).await {
                Err(e) => {
                    check = Err(format!("action {n} of {max}: {e}"));
                    break;
                }
                Ok(o) if o.episode_over != (n == max) => {
                    check = Err(format!(
                        "after {n} of {max} actions episode_over is {}",
                        o.episode_over
                    ));
                    break;
                }
                Ok(_) => {}
            }
        }
        if check.is_ok() {
            let req = v1::StepRequest {
                session_id: sid.clone(),
                action: v1::Action::TurnLeft as i32,
            };
            if let Err(e) = refused(
                "Step past the action limit",
                tonic::Code::FailedPrecondition,
                self.env.step(req),
            )
            .await
            {
                check = Err(e);
            }
        }
        self.record("limit.ends_episode", check);
        self.close(&sid).await;
    }
}

/// The metrics of a path that walked `poses` with `taken` actions, the last one STOP,
/// against their VLN-CE definitions.
fn metric_problems(m: &v1::EpisodeMetricsResponse, poses: &[v1::WorldPose], taken: u32) -> Check {
    let mut p = Vec::new();
    if m.steps != taken {
        p.push(format!("steps {} after {taken} actions", m.steps));
    }
    if !m.stop_called {
        p.push("stop_called is false after STOP".into());
    }
    let walked: f64 = poses.windows(2).map(|w| dist(&w[0], &w[1])).sum();
    if (m.path_length_m - walked).abs() > 0.01 * walked + 0.02 {
        p.push(format!(
            "path_length_m {:.3}, the trajectory is {walked:.3} m long",
            m.path_length_m
        ));
    }
    let positive = |x: f64| x > 0.0;
    if !positive(m.success_radius_m) || !positive(m.geodesic_start_to_goal_m) {
        p.push(format!(
            "success_radius_m {} and geodesic_start_to_goal_m {} must be positive",
            m.success_radius_m, m.geodesic_start_to_goal_m
        ));
    }
    if m.distance_to_goal_m.is_nan() || m.distance_to_goal_m < 0.0 {
        p.push(format!("distance_to_goal_m {}", m.distance_to_goal_m));
    }
    let should = m.stop_called && m.distance_to_goal_m < m.success_radius_m;
    if m.success != should {
        p.push(format!(
            "success {} with STOP at {:.3} m of a {} m radius",
            m.success, m.distance_to_goal_m, m.success_radius_m
        ));
    }
    if m.success && !m.oracle_success {
        p.push("a success that is no oracle success".into());
    }
    let s = if m.success { 1.0 } else { 0.0 };
    let l = m.geodesic_start_to_goal_m;
    let spl = s * l / m.path_length_m.max(l).max(1e-9);
    if (m.spl - spl).abs() > 1e-3 {
        p.push(format!("spl {:.4}, S * l / max(p, l) is {spl:.4}", m.spl));
    }
    if let Some(n) = m.ndtw
        && !(0.0..=1.0).contains(&n)
    {
        p.push(format!("ndtw {n} outside [0, 1]"));
    }
    if let (Some(n), Some(sd)) = (m.ndtw, m.sdtw)
        && (sd - s * n).abs() > 1e-3
    {
        p.push(format!("sdtw {sd:.4}, S * nDTW is {:.4}", s * n));
    }
    if p.is_empty() {
        Ok(format!(
            "steps, path length, success, SPL{} consistent",
            if m.ndtw.is_some() {
                ", nDTW, SDTW"
            } else {
                " (no nDTW)"
            }
        ))
    } else {
        Err(p.join("; "))
    }
}

/// Runs every rule against the environment (and its evaluator) on `split`.
pub async fn check(
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    split: &str,
) -> Report {
    let mut suite = Suite {
        env,
        eval,
        split: split.to_string(),
        rules: Vec::new(),
    };
    if let Some(first) = suite.listing().await {
        suite.unknowns(&first).await;
        suite.walk(&first).await;
        suite.limit(&first).await;
    }
    Report {
        split: split.to_string(),
        rules: suite.rules,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, z: f64) -> v1::WorldPose {
        v1::WorldPose {
            x_m: x,
            y_m: 0.0,
            z_m: z,
            yaw_deg: 0.0,
        }
    }

    #[test]
    fn metric_definitions_are_checked() {
        let poses = [
            pose(0.0, 0.0),
            pose(0.0, 1.0),
            pose(0.0, 2.0),
            pose(0.0, 2.0),
        ];
        let good = v1::EpisodeMetricsResponse {
            episode_id: "e".into(),
            distance_to_goal_m: 1.0,
            success: true,
            oracle_success: true,
            spl: 4.0 / 4.0_f64.max(2.0),
            path_length_m: 2.0,
            ndtw: Some(0.5),
            sdtw: Some(0.5),
            steps: 3,
            geodesic_start_to_goal_m: 4.0,
            success_radius_m: 3.0,
            stop_called: true,
            collisions: 0,
        };
        assert!(metric_problems(&good, &poses, 3).is_ok());
        let lying_spl = v1::EpisodeMetricsResponse {
            spl: 0.5,
            ..good.clone()
        };
        let e = metric_problems(&lying_spl, &poses, 3).expect_err("spl");
        assert!(e.contains("spl"), "{e}");
        let far = v1::EpisodeMetricsResponse {
            distance_to_goal_m: 3.5,
            ..good.clone()
        };
        let e = metric_problems(&far, &poses, 3).expect_err("success outside the radius");
        assert!(e.contains("success"), "{e}");
        let no_dtw = v1::EpisodeMetricsResponse {
            ndtw: None,
            sdtw: None,
            ..good
        };
        assert!(metric_problems(&no_dtw, &poses, 3).is_ok_and(|m| m.contains("no nDTW")));
    }

    #[test]
    fn headings_wrap() {
        assert_eq!(yaw_delta(175.0, -175.0), 10.0);
        assert_eq!(yaw_delta(-175.0, 175.0), -10.0);
        assert_eq!(yaw_delta(0.0, 180.0), 180.0);
    }
}
