//! The segment protocol's own types and their conversions from and to the wire.
//!
//! These conversions belong in `navi-proto` by the conventions; they live here until
//! the LocalNav domain types move to `navi-domain`. Missing required fields are
//! errors, never defaults; a zero `max_steps`, `timeout_ms` or `align_tolerance_deg`
//! means "the service's default", as the contract says.

use crate::error::LocalNavError;
use navi_domain::{Action, EncodedImage, FailureReason, SegmentOutcome};
use navi_proto::v1;
use navi_proto::{ConversionError, require};

/// A binary mask, one bit per pixel, row-major, most significant bit first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FloorMask {
    width: u32,
    height: u32,
    bits: Vec<u8>,
}

impl FloorMask {
    pub fn new(width: u32, height: u32, bits: Vec<u8>) -> Result<Self, LocalNavError> {
        if width == 0 || height == 0 {
            return Err(LocalNavError::invalid("floor_mask", "empty mask"));
        }
        let expected = (width as usize * height as usize).div_ceil(8);
        if bits.len() != expected {
            return Err(LocalNavError::invalid(
                "floor_mask.bits",
                format!(
                    "a {width}x{height} mask needs {expected} bytes, got {}",
                    bits.len()
                ),
            ));
        }
        Ok(FloorMask {
            width,
            height,
            bits,
        })
    }

    /// A mask from a predicate over pixels.
    pub fn from_fn(width: u32, height: u32, f: impl Fn(u32, u32) -> bool) -> Self {
        let mut bits = vec![0u8; (width as usize * height as usize).div_ceil(8)];
        for y in 0..height {
            for x in 0..width {
                if f(x, y) {
                    let i = y as usize * width as usize + x as usize;
                    bits[i / 8] |= 0x80 >> (i % 8);
                }
            }
        }
        FloorMask {
            width,
            height,
            bits,
        }
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn get(&self, x: u32, y: u32) -> bool {
        if x >= self.width || y >= self.height {
            return false;
        }
        let i = y as usize * self.width as usize + x as usize;
        self.bits[i / 8] & (0x80 >> (i % 8)) != 0
    }

    /// Share of set pixels in the rectangle [x0, x1) x [y0, y1) (clipped).
    pub fn fraction(&self, x0: u32, y0: u32, x1: u32, y1: u32) -> f32 {
        let (x1, y1) = (x1.min(self.width), y1.min(self.height));
        if x0 >= x1 || y0 >= y1 {
            return 0.0;
        }
        let mut set = 0u32;
        for y in y0..y1 {
            for x in x0..x1 {
                set += u32::from(self.get(x, y));
            }
        }
        set as f32 / ((x1 - x0) * (y1 - y0)) as f32
    }
}

impl TryFrom<v1::Mask> for FloorMask {
    type Error = LocalNavError;
    fn try_from(m: v1::Mask) -> Result<Self, Self::Error> {
        FloorMask::new(m.width, m.height, m.bits)
    }
}

impl From<FloorMask> for v1::Mask {
    fn from(m: FloorMask) -> Self {
        v1::Mask {
            width: m.width,
            height: m.height,
            bits: m.bits,
        }
    }
}

/// Which local policy drives the segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyKind {
    Servo,
    Vint,
}

impl PolicyKind {
    pub fn parse(s: &str) -> Result<Self, LocalNavError> {
        match s.trim() {
            "" | "servo" => Ok(PolicyKind::Servo),
            "vint" => Ok(PolicyKind::Vint),
            other => Err(LocalNavError::invalid(
                "params.policy",
                format!(
                    "unknown policy {:?} (servo, vint)",
                    navi_service::echo(other)
                ),
            )),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            PolicyKind::Servo => "servo",
            PolicyKind::Vint => "vint",
        }
    }
}

/// Segment parameters as the client sent them (`None` = the service's default).
#[derive(Debug, Clone, PartialEq)]
pub struct RequestedParams {
    pub max_steps: Option<u32>,
    pub timeout_ms: Option<u32>,
    pub hfov_deg: f64,
    pub policy: PolicyKind,
    pub align_tolerance_deg: Option<f64>,
}

/// A SegmentStart, converted and checked for shape (images are not decoded yet).
#[derive(Debug, Clone)]
pub struct StartRequest {
    pub target_view: EncodedImage,
    pub point: [f32; 2],
    pub goal_crop: Option<EncodedImage>,
    pub params: RequestedParams,
    pub floor_mask: Option<FloorMask>,
}

/// A Frame, converted (not decoded yet).
#[derive(Debug, Clone)]
pub struct FrameRequest {
    pub seq: u64,
    pub rgb: EncodedImage,
    pub floor_mask: Option<FloorMask>,
}

/// One message of the client's stream.
#[derive(Debug, Clone)]
pub enum Request {
    Start(Box<StartRequest>),
    Frame(FrameRequest),
}

fn finite_positive(field: &'static str, v: f64) -> Result<Option<f64>, LocalNavError> {
    if v == 0.0 {
        return Ok(None);
    }
    if !v.is_finite() || v < 0.0 {
        return Err(LocalNavError::invalid(
            field,
            format!("must be a positive number, got {v}"),
        ));
    }
    Ok(Some(v))
}

impl TryFrom<v1::SegmentParams> for RequestedParams {
    type Error = LocalNavError;
    fn try_from(p: v1::SegmentParams) -> Result<Self, Self::Error> {
        let hfov_deg = p.hfov_deg;
        if !(hfov_deg.is_finite() && hfov_deg > 1.0 && hfov_deg < 179.0) {
            return Err(LocalNavError::invalid(
                "params.hfov_deg",
                format!("required, between 1 and 179 degrees, got {hfov_deg}"),
            ));
        }
        Ok(RequestedParams {
            max_steps: (p.max_steps > 0).then_some(p.max_steps),
            timeout_ms: (p.timeout_ms > 0).then_some(p.timeout_ms),
            hfov_deg,
            policy: PolicyKind::parse(&p.policy)?,
            align_tolerance_deg: finite_positive(
                "params.align_tolerance_deg",
                p.align_tolerance_deg,
            )?,
        })
    }
}

impl TryFrom<v1::SegmentStart> for StartRequest {
    type Error = LocalNavError;
    fn try_from(s: v1::SegmentStart) -> Result<Self, Self::Error> {
        let point = require(s.point, "start.point")?;
        if !(point.x_px.is_finite() && point.y_px.is_finite()) {
            return Err(LocalNavError::invalid("start.point", "not finite"));
        }
        Ok(StartRequest {
            target_view: require(s.target_view, "start.target_view")?.try_into()?,
            point: [point.x_px, point.y_px],
            goal_crop: s.goal_crop.map(EncodedImage::try_from).transpose()?,
            params: require(s.params, "start.params")?.try_into()?,
            floor_mask: s.floor_mask.map(FloorMask::try_from).transpose()?,
        })
    }
}

impl TryFrom<v1::Frame> for FrameRequest {
    type Error = LocalNavError;
    fn try_from(f: v1::Frame) -> Result<Self, Self::Error> {
        Ok(FrameRequest {
            seq: f.seq,
            rgb: require(f.rgb, "frame.rgb")?.try_into()?,
            floor_mask: f.floor_mask.map(FloorMask::try_from).transpose()?,
        })
    }
}

impl TryFrom<v1::SegmentRequest> for Request {
    type Error = LocalNavError;
    fn try_from(r: v1::SegmentRequest) -> Result<Self, Self::Error> {
        use v1::segment_request::Msg;
        match require(r.msg, "segment_request.msg")? {
            Msg::Start(s) => Ok(Request::Start(Box::new(s.try_into()?))),
            Msg::Frame(f) => Ok(Request::Frame(f.try_into()?)),
        }
    }
}

/// The answer to one frame (or to the start).
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    pub seq: u64,
    pub action: Action,
    pub tracked_point: [f32; 2],
    pub track_quality: f32,
}

/// What the service sends: a command, or the end of the segment.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    Command(Command),
    End(SegmentOutcome),
}

impl Reply {
    pub fn is_end(&self) -> bool {
        matches!(self, Reply::End(_))
    }
}

pub fn failure_reason_to_wire(r: FailureReason) -> v1::FailureReason {
    match r {
        FailureReason::Lost => v1::FailureReason::Lost,
        FailureReason::LeftFrame => v1::FailureReason::LeftFrame,
        FailureReason::MaxSteps => v1::FailureReason::MaxSteps,
        FailureReason::Timeout => v1::FailureReason::Timeout,
        FailureReason::Blocked => v1::FailureReason::Blocked,
    }
}

pub fn failure_reason_from_wire(value: i32) -> Result<FailureReason, ConversionError> {
    match v1::FailureReason::try_from(value) {
        Ok(v1::FailureReason::Lost) => Ok(FailureReason::Lost),
        Ok(v1::FailureReason::LeftFrame) => Ok(FailureReason::LeftFrame),
        Ok(v1::FailureReason::MaxSteps) => Ok(FailureReason::MaxSteps),
        Ok(v1::FailureReason::Timeout) => Ok(FailureReason::Timeout),
        Ok(v1::FailureReason::Blocked) => Ok(FailureReason::Blocked),
        Ok(v1::FailureReason::Unspecified) | Err(_) => Err(ConversionError::InvalidEnum {
            field: "failure.reason",
            value,
        }),
    }
}

fn actions_to_wire(actions: &[Action]) -> Vec<i32> {
    actions
        .iter()
        .map(|a| v1::Action::from(*a) as i32)
        .collect()
}

impl From<Reply> for v1::SegmentResponse {
    fn from(r: Reply) -> Self {
        use v1::segment_response::Msg;
        let msg = match r {
            Reply::Command(c) => Msg::Action(v1::ActionCommand {
                seq: c.seq,
                action: v1::Action::from(c.action) as i32,
                tracked_point: Some(v1::Point2 {
                    x_px: c.tracked_point[0],
                    y_px: c.tracked_point[1],
                }),
                track_quality: c.track_quality,
            }),
            Reply::End(SegmentOutcome::Arrival { actions }) => Msg::Arrival(v1::Arrival {
                bottom_exit: true,
                actions_taken: actions.len() as u32,
                actions: actions_to_wire(&actions),
            }),
            Reply::End(SegmentOutcome::Failure {
                reason,
                actions,
                detail,
            }) => Msg::Failure(v1::Failure {
                reason: failure_reason_to_wire(reason) as i32,
                actions_taken: actions.len() as u32,
                actions: actions_to_wire(&actions),
                detail,
            }),
        };
        v1::SegmentResponse { msg: Some(msg) }
    }
}

impl TryFrom<v1::SegmentResponse> for Reply {
    type Error = ConversionError;
    fn try_from(r: v1::SegmentResponse) -> Result<Self, Self::Error> {
        use v1::segment_response::Msg;
        let actions = |v: Vec<i32>| -> Result<Vec<Action>, ConversionError> {
            v.into_iter().map(navi_proto::action_from_wire).collect()
        };
        Ok(match require(r.msg, "segment_response.msg")? {
            Msg::Action(a) => {
                let p = require(a.tracked_point, "action.tracked_point")?;
                Reply::Command(Command {
                    seq: a.seq,
                    action: navi_proto::action_from_wire(a.action)?,
                    tracked_point: [p.x_px, p.y_px],
                    track_quality: a.track_quality,
                })
            }
            Msg::Arrival(a) => {
                if !a.bottom_exit {
                    return Err(ConversionError::Invalid {
                        field: "arrival.bottom_exit",
                        reason: "an arrival is always a bottom exit".into(),
                    });
                }
                Reply::End(SegmentOutcome::Arrival {
                    actions: actions(a.actions)?,
                })
            }
            Msg::Failure(f) => Reply::End(SegmentOutcome::Failure {
                reason: failure_reason_from_wire(f.reason)?,
                actions: actions(f.actions)?,
                detail: f.detail,
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image() -> v1::Image {
        v1::Image {
            encoding: v1::ImageEncoding::RawRgb8 as i32,
            width: 2,
            height: 2,
            data: vec![0; 12],
        }
    }

    fn params() -> v1::SegmentParams {
        v1::SegmentParams {
            max_steps: 0,
            timeout_ms: 0,
            hfov_deg: 90.0,
            policy: String::new(),
            align_tolerance_deg: 0.0,
        }
    }

    #[test]
    fn start_requires_view_point_and_params() {
        let full = v1::SegmentStart {
            target_view: Some(image()),
            point: Some(v1::Point2 {
                x_px: 1.0,
                y_px: 1.0,
            }),
            goal_crop: None,
            params: Some(params()),
            floor_mask: None,
        };
        let ok = StartRequest::try_from(full.clone()).expect("valid");
        assert_eq!(ok.params.policy, PolicyKind::Servo);
        assert_eq!(ok.params.max_steps, None);
        let cases: Vec<(v1::SegmentStart, &str)> = vec![
            (
                v1::SegmentStart {
                    target_view: None,
                    ..full.clone()
                },
                "start.target_view",
            ),
            (
                v1::SegmentStart {
                    point: None,
                    ..full.clone()
                },
                "start.point",
            ),
            (
                v1::SegmentStart {
                    params: None,
                    ..full.clone()
                },
                "start.params",
            ),
            (
                v1::SegmentStart {
                    params: Some(v1::SegmentParams {
                        hfov_deg: 0.0,
                        ..params()
                    }),
                    ..full.clone()
                },
                "params.hfov_deg",
            ),
            (
                v1::SegmentStart {
                    params: Some(v1::SegmentParams {
                        policy: "rl".into(),
                        ..params()
                    }),
                    ..full.clone()
                },
                "params.policy",
            ),
            (
                v1::SegmentStart {
                    floor_mask: Some(v1::Mask {
                        width: 2,
                        height: 2,
                        bits: vec![0, 0],
                    }),
                    ..full.clone()
                },
                "floor_mask.bits",
            ),
        ];
        for (start, field) in cases {
            let err = StartRequest::try_from(start).expect_err(field);
            assert!(err.to_string().contains(field), "{err} should name {field}");
            assert_eq!(err.to_status().code(), tonic::Code::InvalidArgument);
        }
    }

    #[test]
    fn replies_round_trip() {
        let replies = [
            Reply::Command(Command {
                seq: 4,
                action: Action::TurnLeft,
                tracked_point: [10.5, 3.0],
                track_quality: 0.75,
            }),
            Reply::End(SegmentOutcome::Arrival {
                actions: vec![Action::MoveForward, Action::TurnRight],
            }),
            Reply::End(SegmentOutcome::Failure {
                reason: FailureReason::LeftFrame,
                actions: vec![Action::TurnLeft],
                detail: "left through the left edge".into(),
            }),
        ];
        for r in replies {
            let wire = v1::SegmentResponse::from(r.clone());
            assert_eq!(Reply::try_from(wire), Ok(r));
        }
    }

    #[test]
    fn masks_read_their_bits() {
        let m = FloorMask::from_fn(10, 3, |x, y| x >= 5 && y == 2);
        assert!(m.get(5, 2) && m.get(9, 2) && !m.get(4, 2) && !m.get(5, 1));
        assert!(!m.get(10, 2));
        assert!((m.fraction(0, 2, 10, 3) - 0.5).abs() < 1e-6);
        let wire = v1::Mask::from(m.clone());
        assert_eq!(FloorMask::try_from(wire).expect("valid"), m);
    }
}
