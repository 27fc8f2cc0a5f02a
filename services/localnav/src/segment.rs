//! One motion segment, without any transport: the tracker, the policy and the
//! segment's bounds. The gRPC layer feeds it decoded frames on a blocking worker.
//!
//! Ending rules: Arrival only when the tracker reports a bottom exit of a validly
//! tracked point; a point that leaves through another edge is LEFT_FRAME; a lost
//! track is LOST; a frame arriving after `max_steps` commands without arrival is
//! MAX_STEPS. Wall time (TIMEOUT) is the caller's to enforce with
//! [`SegmentSession::fail`].

use crate::config::LocalNavConfig;
use crate::error::LocalNavError;
use crate::policy::{
    LocalPolicy, PolicyInput, ServoConfig, ServoPolicy, VintModel, VintPolicy, bearing_deg,
    focal_px,
};
use crate::tracker::{Edge, MotionHint, PointTracker, TrackState, TrackerConfig, to_gray};
use crate::wire::{Command, FloorMask, PolicyKind, Reply, RequestedParams};
use navi_domain::{Action, FailureReason, RgbImage, SegmentOutcome};
use std::sync::Arc;
use std::time::Duration;

/// Parameters of one segment, resolved against the service's defaults and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentParams {
    pub max_steps: u32,
    pub timeout: Duration,
    pub hfov_deg: f64,
    pub policy: PolicyKind,
    pub align_tolerance_deg: f64,
}

impl SegmentParams {
    pub fn resolve(req: &RequestedParams, cfg: &LocalNavConfig) -> Result<Self, LocalNavError> {
        let max_steps = req.max_steps.unwrap_or(cfg.default_max_steps);
        if max_steps > cfg.max_steps_limit {
            return Err(LocalNavError::invalid(
                "params.max_steps",
                format!(
                    "{max_steps} is above this service's limit of {}",
                    cfg.max_steps_limit
                ),
            ));
        }
        let timeout = req
            .timeout_ms
            .map(|ms| Duration::from_millis(ms.into()))
            .unwrap_or(cfg.default_timeout);
        if timeout > cfg.max_timeout {
            return Err(LocalNavError::invalid(
                "params.timeout_ms",
                format!(
                    "{} ms is above this service's limit of {} ms",
                    timeout.as_millis(),
                    cfg.max_timeout.as_millis()
                ),
            ));
        }
        let align_tolerance_deg = req.align_tolerance_deg.unwrap_or(cfg.align_tolerance_deg);
        if align_tolerance_deg > 90.0 {
            return Err(LocalNavError::invalid(
                "params.align_tolerance_deg",
                format!("{align_tolerance_deg} is above 90 degrees"),
            ));
        }
        Ok(SegmentParams {
            max_steps,
            timeout,
            hfov_deg: req.hfov_deg,
            policy: req.policy,
            align_tolerance_deg,
        })
    }
}

/// A decoded segment start.
pub struct SegmentStart {
    pub target_view: RgbImage,
    pub point: [f32; 2],
    pub goal_crop: Option<RgbImage>,
    pub params: SegmentParams,
    pub floor_mask: Option<FloorMask>,
}

/// Builds the policy a segment asks for.
pub fn make_policy(
    start: &SegmentStart,
    vint: Option<&Arc<VintModel>>,
) -> Result<Box<dyn LocalPolicy>, LocalNavError> {
    match start.params.policy {
        PolicyKind::Servo => Ok(Box::new(ServoPolicy::new(ServoConfig {
            align_tolerance_deg: start.params.align_tolerance_deg,
            ..ServoConfig::default()
        }))),
        PolicyKind::Vint => {
            let model = vint.ok_or_else(|| {
                LocalNavError::PolicyUnavailable(
                    "vint".into(),
                    "no model configured (NAVI_LOCALNAV_VINT_MODEL)".into(),
                )
            })?;
            let goal = start.goal_crop.as_ref().ok_or_else(|| {
                LocalNavError::invalid("start.goal_crop", "required by the vint policy")
            })?;
            Ok(Box::new(VintPolicy::new(
                model.clone(),
                goal,
                start.params.align_tolerance_deg,
            )?))
        }
    }
}

/// Observed turn steps kept for the estimate.
const TURN_OBSERVATIONS: usize = 16;

/// Consecutive motion commands after which an unchanged view ends the segment (a
/// wall in front, a stalled motor: the body is not moving).
const BLOCKED_AFTER_COMMANDS: u32 = 3;

/// The running segment.
pub struct SegmentSession {
    tracker: PointTracker,
    policy: Box<dyn LocalPolicy>,
    params: SegmentParams,
    width: u32,
    height: u32,
    actions: Vec<Action>,
    last_seq: u64,
    /// Bearing of the point when the last command was chosen.
    last_bearing_deg: f64,
    turns_seen_deg: Vec<f64>,
    ended: bool,
    /// Pooled signature of the last frame, and how many commands in a row left it
    /// unchanged.
    last_pooled: Vec<f32>,
    still_commands: u32,
}

impl SegmentSession {
    /// Starts the segment on its target view; the reply is the first command (seq 0)
    /// or, when the point cannot be tracked at all, a LOST failure.
    pub fn start(
        start: SegmentStart,
        policy: Box<dyn LocalPolicy>,
        tracker: TrackerConfig,
    ) -> Result<(SegmentSession, Reply), LocalNavError> {
        let (w, h) = (start.target_view.width, start.target_view.height);
        let [px, py] = start.point;
        if !(px >= 0.0 && py >= 0.0 && px < w as f32 && py < h as f32) {
            return Err(LocalNavError::invalid(
                "start.point",
                format!("({px}, {py}) is outside the {w}x{h} target view"),
            ));
        }
        check_mask(start.floor_mask.as_ref(), w, h, "start.floor_mask")?;
        let gray = to_gray(&start.target_view)?;
        let (tracker, first) = PointTracker::start(tracker, gray, start.point)?;
        let mut s = SegmentSession {
            tracker,
            policy,
            params: start.params,
            width: w,
            height: h,
            actions: Vec::new(),
            last_seq: 0,
            last_bearing_deg: 0.0,
            turns_seen_deg: Vec::new(),
            ended: false,
            last_pooled: navi_domain::view_signature(&start.target_view),
            still_commands: 0,
        };
        if let TrackState::Lost(cause) = first.state {
            let end = s.fail(FailureReason::Lost, cause.to_string());
            return Ok((s, end));
        }
        let reply = s.command(
            0,
            &start.target_view,
            first.point,
            first.quality,
            start.floor_mask.as_ref(),
        )?;
        Ok((s, reply))
    }

    pub fn params(&self) -> &SegmentParams {
        &self.params
    }

    pub fn actions(&self) -> &[Action] {
        &self.actions
    }

    pub fn is_ended(&self) -> bool {
        self.ended
    }

    pub fn policy_name(&self) -> &'static str {
        self.policy.name()
    }

    /// The turn step seen through the tracked point, degrees.
    pub fn observed_turn_deg(&self) -> Option<f64> {
        if self.turns_seen_deg.is_empty() {
            return None;
        }
        let mut v = self.turns_seen_deg.clone();
        v.sort_by(f64::total_cmp);
        Some(v[v.len() / 2])
    }

    /// Ends the segment with a failure (e.g. TIMEOUT, decided by the caller).
    pub fn fail(&mut self, reason: FailureReason, detail: impl Into<String>) -> Reply {
        self.ended = true;
        Reply::End(SegmentOutcome::Failure {
            reason,
            actions: self.actions.clone(),
            detail: detail.into(),
        })
    }

    fn command(
        &mut self,
        seq: u64,
        rgb: &RgbImage,
        point: [f32; 2],
        quality: f32,
        floor_mask: Option<&FloorMask>,
    ) -> Result<Reply, LocalNavError> {
        let input = PolicyInput {
            rgb,
            point,
            hfov_deg: self.params.hfov_deg,
            floor_mask,
            observed_turn_deg: self.observed_turn_deg(),
        };
        let action = self.policy.act(&input)?;
        self.last_bearing_deg = input.bearing_deg();
        self.actions.push(action);
        Ok(Reply::Command(Command {
            seq,
            action,
            tracked_point: point,
            track_quality: quality,
        }))
    }

    /// Processes the frame the body sees after the last command.
    pub fn on_frame(
        &mut self,
        seq: u64,
        rgb: &RgbImage,
        floor_mask: Option<&FloorMask>,
    ) -> Result<Reply, LocalNavError> {
        if self.ended {
            return Err(LocalNavError::invalid("frame", "the segment has ended"));
        }
        if seq <= self.last_seq {
            return Err(LocalNavError::invalid(
                "frame.seq",
                format!("{seq} does not follow {}", self.last_seq),
            ));
        }
        if rgb.width != self.width || rgb.height != self.height {
            return Err(LocalNavError::invalid(
                "frame.rgb",
                format!(
                    "frame is {}x{}, the segment started at {}x{}",
                    rgb.width, rgb.height, self.width, self.height
                ),
            ));
        }
        check_mask(floor_mask, self.width, self.height, "frame.floor_mask")?;
        self.last_seq = seq;
        let last = self.actions.last().copied();
        let hint = match last {
            Some(Action::TurnLeft) => MotionHint::Turn {
                left: true,
                focal_px: focal_px(self.width, self.params.hfov_deg) as f32,
            },
            Some(Action::TurnRight) => MotionHint::Turn {
                left: false,
                focal_px: focal_px(self.width, self.params.hfov_deg) as f32,
            },
            Some(Action::MoveForward) => MotionHint::Forward,
            Some(Action::Stop) | None => MotionHint::Unknown,
        };
        let signature = navi_domain::view_signature(rgb);
        if last.is_some() {
            if navi_domain::same_view(&signature, &self.last_pooled) {
                self.still_commands += 1;
            } else {
                self.still_commands = 0;
            }
        }
        self.last_pooled = signature;
        let update = self.tracker.step(to_gray(rgb)?, hint)?;
        match update.state {
            TrackState::Exited(Edge::Bottom) => {
                self.ended = true;
                return Ok(Reply::End(SegmentOutcome::Arrival {
                    actions: self.actions.clone(),
                }));
            }
            TrackState::Exited(edge) => {
                let detail = format!(
                    "the point left through the {} edge at ({:.1}, {:.1})",
                    match edge {
                        Edge::Left => "left",
                        Edge::Right => "right",
                        Edge::Top => "top",
                        Edge::Bottom => "bottom",
                    },
                    update.point[0],
                    update.point[1]
                );
                return Ok(self.fail(FailureReason::LeftFrame, detail));
            }
            TrackState::Lost(cause) => {
                let [x, y] = update.point;
                let detail = format!("{cause} (point last at ({x:.1}, {y:.1}))");
                return Ok(self.fail(FailureReason::Lost, detail));
            }
            TrackState::Tracking => {}
        }
        if matches!(last, Some(Action::TurnLeft | Action::TurnRight)) {
            let now = bearing_deg(update.point[0], self.width, self.params.hfov_deg);
            let seen = (now - self.last_bearing_deg).abs();
            if (0.5..=90.0).contains(&seen) {
                if self.turns_seen_deg.len() == TURN_OBSERVATIONS {
                    self.turns_seen_deg.remove(0);
                }
                self.turns_seen_deg.push(seen);
            }
        }
        if self.actions.len() >= self.params.max_steps as usize {
            let detail = format!(
                "no arrival after {} steps (point at ({:.1}, {:.1}))",
                self.actions.len(),
                update.point[0],
                update.point[1]
            );
            return Ok(self.fail(FailureReason::MaxSteps, detail));
        }
        if self.still_commands >= BLOCKED_AFTER_COMMANDS {
            let detail = format!(
                "{} commands in a row left the view unchanged (point at ({:.1}, {:.1}))",
                self.still_commands, update.point[0], update.point[1]
            );
            return Ok(self.fail(FailureReason::Blocked, detail));
        }
        self.command(seq, rgb, update.point, update.quality, floor_mask)
    }
}

fn check_mask(
    mask: Option<&FloorMask>,
    w: u32,
    h: u32,
    field: &'static str,
) -> Result<(), LocalNavError> {
    match mask {
        Some(m) if m.width() != w || m.height() != h => Err(LocalNavError::invalid(
            field,
            format!("mask is {}x{}, the image is {w}x{h}", m.width(), m.height()),
        )),
        _ => Ok(()),
    }
}
