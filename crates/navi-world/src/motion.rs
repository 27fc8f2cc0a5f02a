//! Discrete agent motion with collision against walls and furniture.
//!
//! Collision model: **sliding** by default (like Habitat's navmesh `try_step`). A
//! forward move is split into 2 cm sub-steps; a sub-step that would leave the
//! navigable area (the grid inflated by the agent radius) is retried along x only,
//! then along z only (walls and furniture are axis-aligned, so this slides along the
//! obstacle); if neither works the agent stops there. With `sliding` off (a robot's
//! bumper) the first blocked sub-step ends the move where it is. `collided` is true
//! whenever any sub-step was blocked or deflected. Turning never collides.

use rand::Rng;

use crate::nav::NavGrid;

/// Agent pose on the floor: position (y = 0 at the floor) and heading about +y.
/// Forward for yaw θ is (-sin θ, 0, -cos θ); turning left increases yaw.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    pub position: [f32; 3],
    pub yaw_rad: f32,
}

impl Pose {
    pub fn new(x: f32, z: f32, yaw_rad: f32) -> Pose {
        Pose {
            position: [x, 0.0, z],
            yaw_rad,
        }
    }
    /// Unit forward vector.
    pub fn forward(&self) -> [f32; 3] {
        [-self.yaw_rad.sin(), 0.0, -self.yaw_rad.cos()]
    }
    /// Rotation quaternion [x, y, z, w] = [0, sin(θ/2), 0, cos(θ/2)].
    pub fn rotation_quat(&self) -> [f32; 4] {
        let h = self.yaw_rad * 0.5;
        [0.0, h.sin(), 0.0, h.cos()]
    }
}

/// Yaw (about +y) that faces along direction (dx, dz).
pub fn yaw_towards(dx: f32, dz: f32) -> f32 {
    (-dx).atan2(-dz)
}

/// Wrap an angle to (-π, π].
pub fn wrap_angle(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    let mut a = a % t;
    if a > std::f32::consts::PI {
        a -= t;
    } else if a <= -std::f32::consts::PI {
        a += t;
    }
    a
}

/// Agent actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    Stop,
    MoveForward,
    TurnLeft,
    TurnRight,
}

/// Gaussian actuation noise.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActuationNoise {
    /// Std of the forward distance actually moved, metres.
    pub forward_std_m: f32,
    /// Std of the heading error per action, degrees.
    pub turn_std_deg: f32,
}

/// Step sizes and noise of the motion model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotionConfig {
    pub forward_step_m: f32,
    pub turn_step_deg: f32,
    pub actuation_noise: Option<ActuationNoise>,
    /// Slide along obstacles (true) or stop at the first contact (false).
    #[serde(default = "sliding_default")]
    pub sliding: bool,
}

fn sliding_default() -> bool {
    true
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            forward_step_m: 0.25,
            turn_step_deg: 10.0,
            actuation_noise: None,
            sliding: true,
        }
    }
}

impl MotionConfig {
    /// VLN-CE / R2R-CE: 0.25 m forward, 15 degree turns.
    pub fn r2r_ce() -> Self {
        MotionConfig {
            forward_step_m: 0.25,
            turn_step_deg: 15.0,
            actuation_noise: None,
            sliding: true,
        }
    }
    /// The paper's robot: 0.5 m forward, 30 degree turns.
    pub fn paper_robot() -> Self {
        MotionConfig {
            forward_step_m: 0.5,
            turn_step_deg: 30.0,
            actuation_noise: None,
            sliding: true,
        }
    }
}

/// Result of one action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub pose: Pose,
    pub collided: bool,
}

fn gaussian<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    let u1: f32 = rng.random::<f32>().max(1e-7);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Move `from` by (dx, dz) without sliding: the first blocked 2 cm sub-step ends the
/// move there. Returns the end point and whether it was blocked.
pub fn stop_move(nav: &NavGrid, from: [f32; 3], dx: f32, dz: f32) -> ([f32; 3], bool) {
    let len = (dx * dx + dz * dz).sqrt();
    let n = (len / 0.02).ceil().max(1.0) as usize;
    let (sx, sz) = (dx / n as f32, dz / n as f32);
    let mut p = from;
    for _ in 0..n {
        if !nav.is_navigable(p[0] + sx, p[2] + sz) {
            return (p, true);
        }
        p[0] += sx;
        p[2] += sz;
    }
    (p, false)
}

/// Move `from` by (dx, dz) with sliding; returns the end point and whether blocked.
pub fn slide_move(nav: &NavGrid, from: [f32; 3], dx: f32, dz: f32) -> ([f32; 3], bool) {
    let len = (dx * dx + dz * dz).sqrt();
    let n = (len / 0.02).ceil().max(1.0) as usize;
    let (sx, sz) = (dx / n as f32, dz / n as f32);
    let mut p = from;
    let mut collided = false;
    for _ in 0..n {
        if nav.is_navigable(p[0] + sx, p[2] + sz) {
            p[0] += sx;
            p[2] += sz;
        } else if sx.abs() > 1e-6 && nav.is_navigable(p[0] + sx, p[2]) {
            p[0] += sx;
            collided = true;
        } else if sz.abs() > 1e-6 && nav.is_navigable(p[0], p[2] + sz) {
            p[2] += sz;
            collided = true;
        } else {
            collided = true;
            break;
        }
    }
    (p, collided)
}

fn apply(
    nav: &NavGrid,
    pose: &Pose,
    action: Action,
    cfg: &MotionConfig,
    noise: Option<(f32, f32)>,
) -> StepOutcome {
    let (df, dt) = noise.unwrap_or((0.0, 0.0));
    match action {
        Action::Stop => StepOutcome {
            pose: *pose,
            collided: false,
        },
        Action::TurnLeft | Action::TurnRight => {
            let s = if action == Action::TurnLeft {
                1.0
            } else {
                -1.0
            };
            let yaw = wrap_angle(pose.yaw_rad + s * cfg.turn_step_deg.to_radians() + dt);
            StepOutcome {
                pose: Pose {
                    position: pose.position,
                    yaw_rad: yaw,
                },
                collided: false,
            }
        }
        Action::MoveForward => {
            let yaw = wrap_angle(pose.yaw_rad + dt);
            let d = (cfg.forward_step_m + df).max(0.0);
            let mover = if cfg.sliding { slide_move } else { stop_move };
            let (p, collided) = mover(nav, pose.position, -yaw.sin() * d, -yaw.cos() * d);
            StepOutcome {
                pose: Pose {
                    position: p,
                    yaw_rad: yaw,
                },
                collided,
            }
        }
    }
}

/// Apply `action` without noise (the config's noise is ignored).
pub fn step(nav: &NavGrid, pose: &Pose, action: Action, cfg: &MotionConfig) -> StepOutcome {
    apply(nav, pose, action, cfg, None)
}

/// Apply `action` with the config's actuation noise drawn from `rng`.
pub fn step_noisy<R: Rng + ?Sized>(
    nav: &NavGrid,
    pose: &Pose,
    action: Action,
    cfg: &MotionConfig,
    rng: &mut R,
) -> StepOutcome {
    let noise = cfg.actuation_noise.map(|n| {
        (
            gaussian(rng) * n.forward_std_m,
            gaussian(rng) * n.turn_std_deg.to_radians(),
        )
    });
    apply(nav, pose, action, cfg, noise)
}
