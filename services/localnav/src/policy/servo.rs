//! The model-free visual servo: turn toward the tracked point until its bearing is
//! within the tolerance, then move forward; with a floor mask, do not walk into what
//! is not floor.

use super::{LocalPolicy, PolicyInput};
use crate::error::LocalNavError;
use crate::wire::FloorMask;
use navi_domain::Action;

#[derive(Debug, Clone, PartialEq)]
pub struct ServoConfig {
    /// Heading error below which the servo moves forward, degrees.
    pub align_tolerance_deg: f64,
    /// The corridor checked in the floor mask before moving forward: the bottom
    /// `band_rows_frac` of the image, `corridor_half_width_frac` of the width to each
    /// side of the centre.
    pub band_rows_frac: f32,
    pub corridor_half_width_frac: f32,
    /// Share of that corridor that must be floor.
    pub min_free_frac: f32,
    /// Forward steps taken after an avoidance turn before turning back.
    pub avoid_steps: u32,
}

impl Default for ServoConfig {
    fn default() -> Self {
        ServoConfig {
            align_tolerance_deg: 6.0,
            band_rows_frac: 0.2,
            corridor_half_width_frac: 0.12,
            min_free_frac: 0.85,
            avoid_steps: 2,
        }
    }
}

#[derive(Debug, Clone)]
pub struct ServoPolicy {
    cfg: ServoConfig,
    /// Remaining forward steps of an avoidance manoeuvre.
    avoiding: u32,
}

impl ServoPolicy {
    pub fn new(cfg: ServoConfig) -> Self {
        ServoPolicy { cfg, avoiding: 0 }
    }

    /// The tolerance actually used: never below half the observed turn step, so
    /// that a turn always reduces the heading error (no left-right oscillation).
    pub fn effective_tolerance_deg(&self, observed_turn_deg: Option<f64>) -> f64 {
        self.cfg
            .align_tolerance_deg
            .max(0.55 * observed_turn_deg.unwrap_or(0.0))
    }

    fn corridor(&self, m: &FloorMask, centre_frac: f32) -> f32 {
        let (w, h) = (m.width() as f32, m.height() as f32);
        let half = self.cfg.corridor_half_width_frac * w;
        let cx = centre_frac * w;
        let y0 = ((1.0 - self.cfg.band_rows_frac) * h).floor().max(0.0) as u32;
        let x0 = (cx - half).floor().max(0.0) as u32;
        let x1 = (cx + half).ceil().max(0.0) as u32;
        m.fraction(x0, y0, x1, m.height())
    }
}

impl LocalPolicy for ServoPolicy {
    fn name(&self) -> &'static str {
        "servo"
    }

    fn act(&mut self, input: &PolicyInput<'_>) -> Result<Action, LocalNavError> {
        let bearing = input.bearing_deg();
        let tolerance = self.effective_tolerance_deg(input.observed_turn_deg);
        let free = input
            .floor_mask
            .map(|m| self.corridor(m, 0.5) >= self.cfg.min_free_frac)
            .unwrap_or(true);
        if self.avoiding > 0 {
            self.avoiding -= 1;
            if free {
                return Ok(Action::MoveForward);
            }
        }
        if bearing.abs() > tolerance {
            return Ok(if bearing > 0.0 {
                Action::TurnRight
            } else {
                Action::TurnLeft
            });
        }
        if free {
            return Ok(Action::MoveForward);
        }
        // Blocked ahead: turn toward the side with more floor (toward the point on a
        // tie) and go around.
        let (left, right) = match input.floor_mask {
            Some(m) => (self.corridor(m, 0.25), self.corridor(m, 0.75)),
            None => (0.0, 0.0),
        };
        self.avoiding = self.cfg.avoid_steps;
        Ok(if left > right || (left == right && bearing < 0.0) {
            Action::TurnLeft
        } else {
            Action::TurnRight
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use navi_domain::RgbImage;

    fn frame() -> RgbImage {
        RgbImage::new(100, 80, vec![0; 100 * 80 * 3]).expect("image")
    }

    fn input<'a>(
        rgb: &'a RgbImage,
        x: f32,
        mask: Option<&'a FloorMask>,
        turn: Option<f64>,
    ) -> PolicyInput<'a> {
        PolicyInput {
            rgb,
            point: [x, 60.0],
            hfov_deg: 90.0,
            floor_mask: mask,
            observed_turn_deg: turn,
        }
    }

    #[test]
    fn turns_toward_the_point_then_moves() {
        let rgb = frame();
        // (x, observed turn, expected): focal 50 px, so 10 px off centre is 11.3 deg.
        let table = [
            (50.0, None, Action::MoveForward),
            (54.0, None, Action::MoveForward),
            (60.0, None, Action::TurnRight),
            (40.0, None, Action::TurnLeft),
            (2.0, None, Action::TurnLeft),
            // A 30 degree turn step: 11.3 degrees is better left alone.
            (60.0, Some(30.0), Action::MoveForward),
            (80.0, Some(30.0), Action::TurnRight),
        ];
        for (x, turn, expected) in table {
            let mut p = ServoPolicy::new(ServoConfig::default());
            assert_eq!(
                p.act(&input(&rgb, x, None, turn)).expect("act"),
                expected,
                "x={x} turn={turn:?}"
            );
        }
    }

    #[test]
    fn a_floor_mask_keeps_it_out_of_obstacles() {
        let rgb = frame();
        let open = FloorMask::from_fn(100, 80, |_, _| true);
        // An obstacle in the middle of the bottom band, open floor on the left.
        let blocked = FloorMask::from_fn(100, 80, |x, _| x < 40);
        let mut p = ServoPolicy::new(ServoConfig::default());
        assert_eq!(
            p.act(&input(&rgb, 50.0, Some(&open), None)).expect("act"),
            Action::MoveForward
        );
        assert_eq!(
            p.act(&input(&rgb, 50.0, Some(&blocked), None))
                .expect("act"),
            Action::TurnLeft
        );
        // After the avoidance turn the corridor is free: go around before turning back.
        assert_eq!(
            p.act(&input(&rgb, 65.0, Some(&open), None)).expect("act"),
            Action::MoveForward
        );
        assert_eq!(
            p.act(&input(&rgb, 65.0, Some(&open), None)).expect("act"),
            Action::MoveForward
        );
        assert_eq!(
            p.act(&input(&rgb, 65.0, Some(&open), None)).expect("act"),
            Action::TurnRight
        );
        // Open floor only on the right: turn right.
        let right = FloorMask::from_fn(100, 80, |x, _| x > 60);
        let mut p = ServoPolicy::new(ServoConfig::default());
        assert_eq!(
            p.act(&input(&rgb, 50.0, Some(&right), None)).expect("act"),
            Action::TurnRight
        );
    }
}
