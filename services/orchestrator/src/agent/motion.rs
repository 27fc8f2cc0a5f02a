//! Moving and looking: turns relative to the scan start, six-view scans, motion
//! segments through the local-navigation stream, and the body that records them.

use super::AgentError;
use super::ports::Ports;
use crate::body::{Body, BodyError};
use navi_domain::Action;
use navi_proto::v1;

/// Tracks which scan view the body faces, in turn steps relative to the scan start
/// (counter-clockwise positive). Relative only: there is no world heading.
pub(super) struct Heading {
    pub(super) steps_per_view: i32,
    pub(super) facing: i32,
}

impl Heading {
    /// Six views a scan, as many turn steps apart as 60 degrees takes.
    pub(super) fn for_spec(spec: &navi_domain::BodySpec) -> Self {
        Heading {
            steps_per_view: (60.0 / spec.turn_step_deg).round().max(1.0) as i32,
            facing: 0,
        }
    }

    pub(super) fn full(&self) -> i32 {
        6 * self.steps_per_view
    }
}

pub(super) async fn turn(
    body: &mut dyn Body,
    heading: &mut Heading,
    target: i32,
) -> Result<(), AgentError> {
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
pub(super) async fn scan(
    body: &mut dyn Body,
    heading: &mut Heading,
) -> Result<v1::Scan, AgentError> {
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
pub(super) struct Motion {
    pub(super) actions: Vec<Action>,
    last: Option<Vec<f32>>,
}

impl Motion {
    pub(super) fn new(start: &v1::Image) -> Self {
        Motion {
            actions: Vec::new(),
            last: signature_of(start),
        }
    }

    /// Records `action`, which produced `frame`; true when it counts.
    pub(super) fn push(&mut self, action: Action, frame: &v1::Image) -> bool {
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

/// How a motion segment went: whether it arrived, every action taken, the actions
/// that moved the body (for the edge), keyframes (the departure view, one every four
/// moving actions, the last frame) and how it ended.
pub(super) struct Segment {
    pub(super) arrived: bool,
    pub(super) actions: Vec<Action>,
    pub(super) moved: Vec<Action>,
    pub(super) keyframes: Vec<v1::Image>,
    pub(super) how: String,
}

/// The row fraction at which `spec`'s camera sees the floor point that
/// `reference_row` marks for the reference camera (1.25 m high, 90 degree vertical
/// field of view), kept inside the lower part of the image.
pub(super) fn target_row(spec: &navi_domain::BodySpec, reference_row: f32) -> f32 {
    const REFERENCE_HEIGHT_M: f64 = 1.25;
    let below = (f64::from(reference_row) - 0.5) * 2.0;
    if below <= 0.0 {
        return reference_row;
    }
    let distance_m = REFERENCE_HEIGHT_M / below;
    spec.floor_row_fraction(distance_m).clamp(0.5, 0.98) as f32
}

/// One motion segment through local navigation toward `point` of the current view
/// (inside the frame; otherwise straight ahead at the configured row).
#[tracing::instrument(name = "segment", skip_all)]
pub(super) async fn execute_local(
    ports: &mut Ports<'_>,
    body: &mut dyn Body,
    cfg: &super::AgentConfig,
    point: Option<v1::Point2>,
    reserve: u32,
) -> Result<Segment, AgentError> {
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
            y_px: frame.height as f32 * target_row(&spec, cfg.target_row_fraction),
        });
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
    let mut stream = ports.localnav.open(start).await?;
    let mut motion = Motion::new(&frame);
    let mut seg = Segment {
        arrived: false,
        actions: Vec::new(),
        moved: Vec::new(),
        keyframes: vec![frame],
        how: String::new(),
    };
    let mut seq = 0u64;
    loop {
        let Some(msg) = stream.next().await? else {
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
                    seg.how = "segment asked to stop".into();
                    break;
                }
                if body.actions_remaining() <= reserve {
                    seg.how = format!("budget: the last {reserve} actions are kept");
                    break;
                }
                let img = body.act(action).await?.clone();
                seg.actions.push(action);
                if motion.push(action, &img) && motion.actions.len().is_multiple_of(4) {
                    seg.keyframes.push(img.clone());
                }
                seq += 1;
                stream
                    .frame(v1::Frame {
                        seq,
                        rgb: Some(img),
                        floor_mask: None,
                    })
                    .await?;
            }
            Some(v1::segment_response::Msg::Arrival(_)) => {
                seg.keyframes.push(body.frame().clone());
                seg.arrived = true;
                seg.how = "arrival".into();
                break;
            }
            Some(v1::segment_response::Msg::Failure(f)) => {
                let reason = v1::FailureReason::try_from(f.reason)
                    .map(|r| r.as_str_name().to_lowercase())
                    .unwrap_or_else(|_| "unknown".into());
                let reason = reason.trim_start_matches("failure_reason_");
                seg.how = format!(
                    "failure: {reason} after {} steps ({})",
                    f.actions_taken, f.detail
                );
                break;
            }
            None => return Err(AgentError::Protocol("empty localnav reply".into())),
        }
    }
    seg.moved = motion.actions;
    Ok(seg)
}

pub(super) fn inverse(a: Action) -> Action {
    match a {
        Action::TurnLeft => Action::TurnRight,
        Action::TurnRight => Action::TurnLeft,
        other => other,
    }
}

/// A body that remembers the actions executed since the last [`Recording::take`].
pub(super) struct Recording<'a> {
    pub(super) inner: &'a mut dyn Body,
    pub(super) actions: Vec<Action>,
    /// Every action executed through this body (never reset).
    pub(super) count: u32,
}

impl<'a> Recording<'a> {
    pub(super) fn new(inner: &'a mut dyn Body) -> Self {
        Recording {
            inner,
            actions: Vec::new(),
            count: 0,
        }
    }

    pub(super) fn take(&mut self) -> Vec<Action> {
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

/// Steps straight on after arriving at a doorway, so that the stop is through it
/// rather than on its threshold; a step that leaves the view unchanged (a wall)
/// ends it. Returns the actions that moved the body.
pub(super) async fn step_through(
    body: &mut dyn Body,
    steps: u32,
    reserve: u32,
) -> Result<Vec<Action>, AgentError> {
    let mut motion = Motion::new(body.frame());
    for _ in 0..steps {
        if body.episode_over() || body.actions_remaining() <= reserve {
            break;
        }
        let img = body.act(Action::MoveForward).await?.clone();
        if !motion.push(Action::MoveForward, &img) {
            break;
        }
    }
    Ok(motion.actions)
}

/// Replays `actions` backwards with turns mirrored: the way back along a segment for
/// a body that has just turned around.
pub(super) async fn replay_back(body: &mut dyn Body, actions: &[Action]) -> Result<(), AgentError> {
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
pub(super) fn actions_before_keyframe(k: usize, segment_len: usize) -> usize {
    (4 * k).min(segment_len)
}

/// Net rotation of `actions` in turn steps, counter-clockwise positive.
pub(super) fn rotation_steps(actions: &[Action]) -> i32 {
    actions
        .iter()
        .map(|a| match a {
            Action::TurnLeft => 1,
            Action::TurnRight => -1,
            _ => 0,
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default aim is the same floor distance for every body: the reference
    /// body keeps its row exactly, a taller camera aims lower in the image.
    #[test]
    fn the_target_row_follows_the_camera_height() {
        let body = navi_domain::BodySpec {
            hfov_deg: 90.0,
            image_width: 224,
            image_height: 224,
            forward_step_m: 0.25,
            turn_step_deg: 10.0,
            max_actions: 500,
            camera_height_m: 1.25,
        };
        assert_eq!(target_row(&body, 0.62), 0.62);
        let tall = navi_domain::BodySpec {
            camera_height_m: 1.5,
            ..body
        };
        assert!((target_row(&tall, 0.62) - 0.644).abs() < 1e-6);
        let low = navi_domain::BodySpec {
            camera_height_m: 0.3,
            ..body
        };
        assert!(target_row(&low, 0.62) < 0.6);
        assert_eq!(target_row(&body, 0.4), 0.4, "above the horizon: as given");
    }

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
                camera_height_m: 1.25,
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
