//! Local policies: given the current frame and the tracked point, choose the next
//! discrete action. They never decide arrival (the tracker's bottom exit does) and
//! never see anything but the camera image, the tracked pixel and an optional floor
//! mask.

mod servo;
mod vint;

pub use servo::{ServoConfig, ServoPolicy};
pub use vint::{VINT_CONTEXT, VINT_HEIGHT, VINT_WIDTH, VintModel, VintPolicy, waypoint_action};

use crate::error::LocalNavError;
use crate::wire::FloorMask;
use navi_domain::{Action, RgbImage};

/// What a policy sees at one step.
pub struct PolicyInput<'a> {
    pub rgb: &'a RgbImage,
    /// The tracked point in pixels of `rgb`.
    pub point: [f32; 2],
    pub hfov_deg: f64,
    pub floor_mask: Option<&'a FloorMask>,
    /// The body's turn step as observed through the tracked point (degrees), once a
    /// turn has been seen.
    pub observed_turn_deg: Option<f64>,
}

impl PolicyInput<'_> {
    /// Focal length in pixels from the horizontal field of view.
    pub fn focal_px(&self) -> f64 {
        focal_px(self.rgb.width, self.hfov_deg)
    }

    /// Bearing of the tracked point, degrees, positive to the right.
    pub fn bearing_deg(&self) -> f64 {
        bearing_deg(self.point[0], self.rgb.width, self.hfov_deg)
    }
}

pub fn focal_px(width: u32, hfov_deg: f64) -> f64 {
    (width as f64 * 0.5) / (hfov_deg.to_radians() * 0.5).tan()
}

/// Bearing of pixel column `x`, degrees, positive to the right of the optical axis.
/// Pixel centres are at integer coordinates, so the optical axis is at
/// `width / 2 - 0.5`.
pub fn bearing_deg(x: f32, width: u32, hfov_deg: f64) -> f64 {
    let cx = width as f64 * 0.5 - 0.5;
    ((x as f64 - cx) / focal_px(width, hfov_deg))
        .atan()
        .to_degrees()
}

/// A local policy. One instance drives one segment, so it may keep state.
pub trait LocalPolicy: Send {
    fn name(&self) -> &'static str;
    /// The next action: move_forward, turn_left or turn_right.
    fn act(&mut self, input: &PolicyInput<'_>) -> Result<Action, LocalNavError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bearings_follow_the_pinhole_model() {
        // 90 degree HFOV, 224 px: the edges are at +-45 degrees.
        assert!((bearing_deg(111.5, 224, 90.0)).abs() < 1e-9);
        assert!((bearing_deg(223.5, 224, 90.0) - 45.0).abs() < 1e-9);
        assert!((bearing_deg(-0.5, 224, 90.0) + 45.0).abs() < 1e-9);
        assert!((focal_px(224, 90.0) - 112.0).abs() < 1e-9);
    }
}
