//! Wire <-> domain conversions.

use crate::v1;
use navi_domain as d;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConversionError {
    #[error("missing required field `{0}`")]
    MissingField(&'static str),
    #[error("field `{field}` has invalid value {value}")]
    InvalidEnum { field: &'static str, value: i32 },
    #[error("field `{field}` is invalid: {reason}")]
    Invalid { field: &'static str, reason: String },
}

impl ConversionError {
    /// The request field at fault (a dotted path).
    pub fn field(&self) -> &'static str {
        match self {
            ConversionError::MissingField(f)
            | ConversionError::InvalidEnum { field: f, .. }
            | ConversionError::Invalid { field: f, .. } => f,
        }
    }
}

impl From<ConversionError> for tonic::Status {
    fn from(e: ConversionError) -> Self {
        error_status(
            tonic::Code::InvalidArgument,
            "invalid_argument",
            e.to_string(),
            e.field(),
        )
    }
}

/// The `ErrorInfo.domain` of every Navi error.
pub const ERROR_DOMAIN: &str = "navi.v1";

/// A status in the standard richer error model: `code`, `message`, and in the
/// `grpc-status-details-bin` trailer a `google.rpc.Status` whose details are an
/// `ErrorInfo` (`reason`, domain [`ERROR_DOMAIN`]) and, when `field` is not empty, a
/// `BadRequest` whose one violation names it. Any gRPC client reads them with its
/// language's status helpers.
pub fn error_status(
    code: tonic::Code,
    reason: &str,
    message: impl Into<String>,
    field: &str,
) -> tonic::Status {
    use tonic_types::{ErrorDetails, StatusExt};
    let message = message.into();
    let mut details = ErrorDetails::with_error_info(
        reason,
        ERROR_DOMAIN,
        std::collections::HashMap::<String, String>::new(),
    );
    if !field.is_empty() {
        details.add_bad_request_violation(field, message.clone());
    }
    tonic::Status::with_error_details(code, message, details)
}

/// Unwraps an optional message field or names it in the error.
pub fn require<T>(value: Option<T>, field: &'static str) -> Result<T, ConversionError> {
    value.ok_or(ConversionError::MissingField(field))
}

// ---- images ----

impl TryFrom<v1::Image> for d::EncodedImage {
    type Error = ConversionError;
    fn try_from(img: v1::Image) -> Result<Self, Self::Error> {
        let encoding = match v1::ImageEncoding::try_from(img.encoding) {
            Ok(v1::ImageEncoding::Jpeg) => d::ImageEncoding::Jpeg,
            Ok(v1::ImageEncoding::Png) => d::ImageEncoding::Png,
            Ok(v1::ImageEncoding::RawRgb8) => d::ImageEncoding::RawRgb8,
            Ok(v1::ImageEncoding::Unspecified) | Err(_) => {
                return Err(ConversionError::InvalidEnum {
                    field: "image.encoding",
                    value: img.encoding,
                });
            }
        };
        Ok(d::EncodedImage {
            encoding,
            width: img.width,
            height: img.height,
            data: img.data,
        })
    }
}

impl From<d::EncodedImage> for v1::Image {
    fn from(img: d::EncodedImage) -> Self {
        let encoding = match img.encoding {
            d::ImageEncoding::Jpeg => v1::ImageEncoding::Jpeg,
            d::ImageEncoding::Png => v1::ImageEncoding::Png,
            d::ImageEncoding::RawRgb8 => v1::ImageEncoding::RawRgb8,
        };
        v1::Image {
            encoding: encoding as i32,
            width: img.width,
            height: img.height,
            data: img.data,
        }
    }
}

impl TryFrom<v1::View> for d::View {
    type Error = ConversionError;
    fn try_from(v: v1::View) -> Result<Self, Self::Error> {
        if !v.yaw_in_scan_deg.is_finite() {
            return Err(ConversionError::Invalid {
                field: "view.yaw_in_scan_deg",
                reason: "not a finite number".into(),
            });
        }
        Ok(d::View {
            image: require(v.image, "view.image")?.try_into()?,
            yaw_in_scan_deg: v.yaw_in_scan_deg,
        })
    }
}

impl From<d::View> for v1::View {
    fn from(v: d::View) -> Self {
        v1::View {
            image: Some(v.image.into()),
            yaw_in_scan_deg: v.yaw_in_scan_deg,
        }
    }
}

impl TryFrom<v1::Scan> for d::Scan {
    type Error = ConversionError;
    fn try_from(s: v1::Scan) -> Result<Self, Self::Error> {
        if s.views.len() != d::Scan::VIEWS {
            return Err(ConversionError::Invalid {
                field: "scan.views",
                reason: format!("a scan has {} views, got {}", d::Scan::VIEWS, s.views.len()),
            });
        }
        Ok(d::Scan {
            views: s
                .views
                .into_iter()
                .map(d::View::try_from)
                .collect::<Result<_, _>>()?,
        })
    }
}

impl From<d::Scan> for v1::Scan {
    fn from(s: d::Scan) -> Self {
        v1::Scan {
            views: s.views.into_iter().map(Into::into).collect(),
        }
    }
}

// ---- actions and bodies ----

/// Converts the `i32` a prost enum field holds into a domain action.
pub fn action_from_wire(value: i32) -> Result<d::Action, ConversionError> {
    Ok(match v1::Action::try_from(value) {
        Ok(v1::Action::Stop) => d::Action::Stop,
        Ok(v1::Action::MoveForward) => d::Action::MoveForward,
        Ok(v1::Action::TurnLeft) => d::Action::TurnLeft,
        Ok(v1::Action::TurnRight) => d::Action::TurnRight,
        Ok(v1::Action::Unspecified) | Err(_) => {
            return Err(ConversionError::InvalidEnum {
                field: "action",
                value,
            });
        }
    })
}

impl From<d::Action> for v1::Action {
    fn from(a: d::Action) -> Self {
        match a {
            d::Action::Stop => v1::Action::Stop,
            d::Action::MoveForward => v1::Action::MoveForward,
            d::Action::TurnLeft => v1::Action::TurnLeft,
            d::Action::TurnRight => v1::Action::TurnRight,
        }
    }
}

impl From<d::BodySpec> for v1::BodySpec {
    fn from(b: d::BodySpec) -> Self {
        v1::BodySpec {
            hfov_deg: b.hfov_deg,
            image_width: b.image_width,
            image_height: b.image_height,
            forward_step_m: b.forward_step_m,
            turn_step_deg: b.turn_step_deg,
            max_actions: b.max_actions,
            camera_height_m: b.camera_height_m,
        }
    }
}

impl TryFrom<v1::BodySpec> for d::BodySpec {
    type Error = ConversionError;
    fn try_from(b: v1::BodySpec) -> Result<Self, Self::Error> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(ConversionError::Invalid {
                    field,
                    reason: format!("must be a positive number, got {v}"),
                })
            }
        };
        Ok(d::BodySpec {
            hfov_deg: positive("body.hfov_deg", b.hfov_deg)?,
            image_width: b.image_width,
            image_height: b.image_height,
            forward_step_m: positive("body.forward_step_m", b.forward_step_m)?,
            turn_step_deg: positive("body.turn_step_deg", b.turn_step_deg)?,
            max_actions: b.max_actions,
            camera_height_m: positive("body.camera_height_m", b.camera_height_m)?,
        })
    }
}

impl TryFrom<v1::Observation> for d::Observation {
    type Error = ConversionError;
    fn try_from(o: v1::Observation) -> Result<Self, Self::Error> {
        Ok(d::Observation {
            rgb: require(o.rgb, "observation.rgb")?.try_into()?,
            actions_taken: o.actions_taken,
            actions_remaining: o.actions_remaining,
            episode_over: o.episode_over,
        })
    }
}

impl From<d::Observation> for v1::Observation {
    fn from(o: d::Observation) -> Self {
        v1::Observation {
            rgb: Some(o.rgb.into()),
            actions_taken: o.actions_taken,
            actions_remaining: o.actions_remaining,
            episode_over: o.episode_over,
        }
    }
}

// ---- reasoning ----

fn completion_from_wire(value: i32) -> Result<d::CompletionType, ConversionError> {
    use v1::CompletionType as W;
    Ok(match W::try_from(value) {
        Ok(W::RoomEnter) => d::CompletionType::RoomEnter,
        Ok(W::RoomExit) => d::CompletionType::RoomExit,
        Ok(W::PortalTraverse) => d::CompletionType::PortalTraverse,
        Ok(W::PortalStop) => d::CompletionType::PortalStop,
        Ok(W::ObjectReach) => d::CompletionType::ObjectReach,
        Ok(W::ObjectStop) => d::CompletionType::ObjectStop,
        Ok(W::DirectionFollow) => d::CompletionType::DirectionFollow,
        Ok(W::Unspecified) | Err(_) => {
            return Err(ConversionError::InvalidEnum {
                field: "sub_goal.completion",
                value,
            });
        }
    })
}

fn completion_to_wire(c: d::CompletionType) -> v1::CompletionType {
    use v1::CompletionType as W;
    match c {
        d::CompletionType::RoomEnter => W::RoomEnter,
        d::CompletionType::RoomExit => W::RoomExit,
        d::CompletionType::PortalTraverse => W::PortalTraverse,
        d::CompletionType::PortalStop => W::PortalStop,
        d::CompletionType::ObjectReach => W::ObjectReach,
        d::CompletionType::ObjectStop => W::ObjectStop,
        d::CompletionType::DirectionFollow => W::DirectionFollow,
    }
}

fn direction_from_wire(value: i32) -> Result<d::Direction, ConversionError> {
    use v1::Direction as W;
    Ok(match W::try_from(value) {
        Ok(W::None) => d::Direction::None,
        Ok(W::Forward) => d::Direction::Forward,
        Ok(W::Left) => d::Direction::Left,
        Ok(W::Right) => d::Direction::Right,
        Ok(W::SlightLeft) => d::Direction::SlightLeft,
        Ok(W::SlightRight) => d::Direction::SlightRight,
        Ok(W::Back) => d::Direction::Back,
        Ok(W::Up) => d::Direction::Up,
        Ok(W::Down) => d::Direction::Down,
        Ok(W::Unspecified) | Err(_) => {
            return Err(ConversionError::InvalidEnum {
                field: "sub_goal.direction",
                value,
            });
        }
    })
}

fn direction_to_wire(dir: d::Direction) -> v1::Direction {
    use v1::Direction as W;
    match dir {
        d::Direction::None => W::None,
        d::Direction::Forward => W::Forward,
        d::Direction::Left => W::Left,
        d::Direction::Right => W::Right,
        d::Direction::SlightLeft => W::SlightLeft,
        d::Direction::SlightRight => W::SlightRight,
        d::Direction::Back => W::Back,
        d::Direction::Up => W::Up,
        d::Direction::Down => W::Down,
    }
}

impl TryFrom<v1::SubGoal> for d::SubGoal {
    type Error = ConversionError;
    fn try_from(g: v1::SubGoal) -> Result<Self, Self::Error> {
        if g.text.trim().is_empty() {
            return Err(ConversionError::MissingField("sub_goal.text"));
        }
        Ok(d::SubGoal {
            index: g.index,
            text: g.text,
            completion: completion_from_wire(g.completion)?,
            entities: g.entities,
            direction: direction_from_wire(g.direction)?,
            relation: g.relation,
            ordinal: (g.ordinal > 0).then_some(g.ordinal),
            visual_query: g.visual_query,
            terminal: g.terminal,
        })
    }
}

impl From<d::SubGoal> for v1::SubGoal {
    fn from(g: d::SubGoal) -> Self {
        v1::SubGoal {
            index: g.index,
            text: g.text,
            completion: completion_to_wire(g.completion) as i32,
            entities: g.entities,
            direction: direction_to_wire(g.direction) as i32,
            relation: g.relation,
            ordinal: g.ordinal.unwrap_or(0),
            visual_query: g.visual_query,
            terminal: g.terminal,
        }
    }
}

/// Converts a prost verdict value into the domain verdict.
pub fn verdict_from_wire(value: i32) -> Result<d::Verdict, ConversionError> {
    use v1::Verdict as W;
    Ok(match W::try_from(value) {
        Ok(W::Commit) => d::Verdict::Commit,
        Ok(W::Intermediate) => d::Verdict::Intermediate,
        Ok(W::Wrong) => d::Verdict::Wrong,
        Ok(W::Uncertain) => d::Verdict::Uncertain,
        Ok(W::Unspecified) | Err(_) => {
            return Err(ConversionError::InvalidEnum {
                field: "verdict",
                value,
            });
        }
    })
}

impl From<d::Verdict> for v1::Verdict {
    fn from(v: d::Verdict) -> Self {
        match v {
            d::Verdict::Commit => v1::Verdict::Commit,
            d::Verdict::Intermediate => v1::Verdict::Intermediate,
            d::Verdict::Wrong => v1::Verdict::Wrong,
            d::Verdict::Uncertain => v1::Verdict::Uncertain,
        }
    }
}

impl From<v1::CallInfo> for d::CallCost {
    fn from(c: v1::CallInfo) -> Self {
        d::CallCost {
            backbone: c.backbone,
            model: c.model,
            prompt_version: c.prompt_version,
            latency_ms: c.latency_ms,
            input_tokens: c.input_tokens,
            output_tokens: c.output_tokens,
            cost_usd: c.cost_usd,
            cache_hit: c.cache_hit,
            attempts: c.attempts,
            extra_rounds: c.extra_rounds,
            extra_input_tokens: c.extra_input_tokens,
            extra_output_tokens: c.extra_output_tokens,
            cached_input_tokens: c.cached_input_tokens,
        }
    }
}

impl From<d::CallCost> for v1::CallInfo {
    fn from(c: d::CallCost) -> Self {
        v1::CallInfo {
            backbone: c.backbone,
            model: c.model,
            prompt_version: c.prompt_version,
            latency_ms: c.latency_ms,
            input_tokens: c.input_tokens,
            output_tokens: c.output_tokens,
            cost_usd: c.cost_usd,
            cache_hit: c.cache_hit,
            attempts: c.attempts,
            extra_rounds: c.extra_rounds,
            extra_input_tokens: c.extra_input_tokens,
            extra_output_tokens: c.extra_output_tokens,
            cached_input_tokens: c.cached_input_tokens,
        }
    }
}

// ---- place ----

impl TryFrom<v1::AssociateResponse> for d::Association {
    type Error = ConversionError;
    fn try_from(r: v1::AssociateResponse) -> Result<Self, Self::Error> {
        use v1::associate_response::Decision;
        Ok(match require(r.decision, "associate_response.decision")? {
            Decision::Same(s) => {
                if s.anchor_id.is_empty() {
                    return Err(ConversionError::MissingField("same.anchor_id"));
                }
                d::Association::Same {
                    anchor: d::AnchorId(s.anchor_id),
                    view_shift: s.view_shift.rem_euclid(d::Scan::VIEWS as i32),
                }
            }
            Decision::NewPlace(_) => d::Association::New,
            Decision::Ambiguous(a) => d::Association::Ambiguous {
                candidates: a.anchor_ids.into_iter().map(d::AnchorId).collect(),
            },
        })
    }
}

// ---- association kinds (reasoning) ----

impl TryFrom<v1::AssociationKind> for d::AssociationKind {
    type Error = ConversionError;
    fn try_from(a: v1::AssociationKind) -> Result<Self, Self::Error> {
        match a {
            v1::AssociationKind::Same => Ok(d::AssociationKind::Same),
            v1::AssociationKind::New => Ok(d::AssociationKind::New),
            v1::AssociationKind::Ambiguous => Ok(d::AssociationKind::Ambiguous),
            v1::AssociationKind::Unspecified => Err(ConversionError::InvalidEnum {
                field: "association",
                value: a as i32,
            }),
        }
    }
}

impl From<d::AssociationKind> for v1::AssociationKind {
    fn from(a: d::AssociationKind) -> Self {
        match a {
            d::AssociationKind::Same => v1::AssociationKind::Same,
            d::AssociationKind::New => v1::AssociationKind::New,
            d::AssociationKind::Ambiguous => v1::AssociationKind::Ambiguous,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_and_invalid_fields_are_errors_not_defaults() {
        let view = v1::View {
            image: None,
            yaw_in_scan_deg: 0.0,
        };
        assert_eq!(
            d::View::try_from(view),
            Err(ConversionError::MissingField("view.image"))
        );
        let img = v1::Image {
            encoding: 0,
            width: 1,
            height: 1,
            data: vec![0; 3],
        };
        assert!(matches!(
            d::EncodedImage::try_from(img),
            Err(ConversionError::InvalidEnum { .. })
        ));
        // A body that does not say its camera height is refused, not assumed.
        let body = v1::BodySpec {
            hfov_deg: 90.0,
            image_width: 224,
            image_height: 224,
            forward_step_m: 0.25,
            turn_step_deg: 10.0,
            max_actions: 500,
            camera_height_m: 0.0,
        };
        assert!(matches!(
            d::BodySpec::try_from(body),
            Err(ConversionError::Invalid {
                field: "body.camera_height_m",
                ..
            })
        ));
        let tall = d::BodySpec::try_from(v1::BodySpec {
            camera_height_m: 1.5,
            ..body
        })
        .expect("a 1.5 m camera");
        assert_eq!(tall.camera_height_m, 1.5);
        assert!(action_from_wire(0).is_err());
        assert!(action_from_wire(99).is_err());
        assert_eq!(action_from_wire(2), Ok(d::Action::MoveForward));
        assert!(verdict_from_wire(0).is_err());
        let resp = v1::AssociateResponse {
            decision: None,
            evidence: vec![],
        };
        assert_eq!(
            d::Association::try_from(resp),
            Err(ConversionError::MissingField("associate_response.decision"))
        );
    }

    #[test]
    fn scans_need_six_views() {
        let view = v1::View {
            image: Some(v1::Image {
                encoding: v1::ImageEncoding::Jpeg as i32,
                width: 2,
                height: 2,
                data: vec![1, 2],
            }),
            yaw_in_scan_deg: 0.0,
        };
        let five = v1::Scan {
            views: vec![view.clone(); 5],
        };
        assert!(d::Scan::try_from(five).is_err());
        let six = v1::Scan {
            views: vec![view; 6],
        };
        let scan = d::Scan::try_from(six.clone()).expect("six views convert");
        assert_eq!(v1::Scan::from(scan), six);
    }

    #[test]
    fn sub_goals_round_trip() {
        let g = d::SubGoal {
            index: 1,
            text: "turn right into the hallway".into(),
            completion: d::CompletionType::RoomEnter,
            entities: vec!["hallway".into()],
            direction: d::Direction::Right,
            relation: "into".into(),
            ordinal: None,
            visual_query: "hallway".into(),
            terminal: false,
        };
        let wire = v1::SubGoal::from(g.clone());
        assert_eq!(d::SubGoal::try_from(wire), Ok(g));
    }
}
