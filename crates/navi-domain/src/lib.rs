//! The agent-side vocabulary of Navi: what the navigation loop reasons about.
//!
//! Invariant: nothing in this crate can hold a pose, a depth value, a semantic label
//! map or a geodesic distance. Positions exist only as pixel coordinates in an image
//! and headings only as yaws relative to the first view of a scan. Places are
//! identified by appearance (anchors), motion by executed actions (edges). A type that
//! suggests a world frame here is a bug.

use serde::{Deserialize, Serialize};
use std::fmt;

mod image;
pub mod image_header;
mod memory;
mod reasoning;

pub use image::{
    EncodedImage, ImageEncoding, ImageError, ImageLimits, RgbImage, STILL_VIEW_MAD, Scan, View,
    same_view, view_signature,
};
pub use memory::{
    AnchorId, Association, AssociationKind, EdgeId, FailureReason, SegmentOutcome, VisitId,
};
pub use reasoning::{CallCost, CompletionType, Direction, SubGoal, Verdict};

/// A discrete motion primitive. Step sizes belong to the body, not to the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    Stop,
    MoveForward,
    TurnLeft,
    TurnRight,
}

impl Action {
    pub const ALL: [Action; 4] = [
        Action::Stop,
        Action::MoveForward,
        Action::TurnLeft,
        Action::TurnRight,
    ];

    /// R2R-CE ground-truth action code (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT).
    pub fn r2r_code(self) -> u8 {
        match self {
            Action::Stop => 0,
            Action::MoveForward => 1,
            Action::TurnLeft => 2,
            Action::TurnRight => 3,
        }
    }

    pub fn from_r2r_code(code: u8) -> Option<Action> {
        match code {
            0 => Some(Action::Stop),
            1 => Some(Action::MoveForward),
            2 => Some(Action::TurnLeft),
            3 => Some(Action::TurnRight),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Action::Stop => "stop",
            Action::MoveForward => "move_forward",
            Action::TurnLeft => "turn_left",
            Action::TurnRight => "turn_right",
        }
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The fixed properties of a body (simulated or real), as a robot factsheet gives
/// them. No state: where the body is, the agent never learns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodySpec {
    pub hfov_deg: f64,
    pub image_width: u32,
    pub image_height: u32,
    pub forward_step_m: f64,
    pub turn_step_deg: f64,
    pub max_actions: u32,
    /// Camera height above the floor, metres (the floor-point geometry's).
    pub camera_height_m: f64,
}

impl BodySpec {
    /// Turns needed to rotate by `yaw_deg` with this body's turn step.
    pub fn turns_for(&self, yaw_deg: f64) -> u32 {
        if self.turn_step_deg <= 0.0 {
            return 0;
        }
        (yaw_deg.abs() / self.turn_step_deg).round() as u32
    }

    /// Tangent of half the vertical field of view (square pixels).
    pub fn tan_half_vfov(&self) -> f64 {
        let aspect = f64::from(self.image_height) / f64::from(self.image_width.max(1));
        (self.hfov_deg.to_radians() / 2.0).tan() * aspect
    }

    /// Where, as a fraction of the image height from the top, a level camera of this
    /// body sees the floor `distance_m` ahead.
    pub fn floor_row_fraction(&self, distance_m: f64) -> f64 {
        0.5 + (self.camera_height_m / distance_m.max(1e-3)) / (2.0 * self.tan_half_vfov())
    }
}

/// What the agent gets from its body after every action.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub rgb: EncodedImage,
    pub actions_taken: u32,
    pub actions_remaining: u32,
    pub episode_over: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn r2r_codes_round_trip_and_reject_unknown() {
        for a in Action::ALL {
            assert_eq!(Action::from_r2r_code(a.r2r_code()), Some(a));
        }
        assert_eq!(Action::from_r2r_code(4), None);
    }

    #[test]
    fn turns_for_rounds_to_the_body_step() {
        let body = BodySpec {
            hfov_deg: 90.0,
            image_width: 224,
            image_height: 224,
            forward_step_m: 0.25,
            turn_step_deg: 15.0,
            max_actions: 500,
            camera_height_m: 1.25,
        };
        assert_eq!(body.turns_for(60.0), 4);
        // 90 degrees square at 1.25 m: the floor 5.2 m ahead is row 0.62; a camera
        // at 1.5 m sees the same floor point lower, a wider image higher.
        assert!((body.floor_row_fraction(1.25 / 0.24) - 0.62).abs() < 1e-9);
        let tall = BodySpec {
            camera_height_m: 1.5,
            ..body
        };
        assert!((tall.floor_row_fraction(1.25 / 0.24) - 0.644).abs() < 1e-9);
        let wide = BodySpec {
            image_height: 112,
            ..body
        };
        assert!((wide.floor_row_fraction(1.25 / 0.24) - 0.74).abs() < 1e-9);
        assert_eq!(body.turns_for(-30.0), 2);
        assert_eq!(body.turns_for(7.0), 0);
    }
}
