//! `navi-world`: the built-in indoor simulator of Navi. It generates homes and offices
//! from a seed (rooms, doorways, furniture with instruction-friendly attributes),
//! textures them procedurally, renders RGB views with a CPU rasterizer, and provides
//! the navigation grid, discrete motion with collision, episode sampling with a
//! semantic route description, an oracle follower, top-down maps and a dataset
//! export helper.
//!
//! This crate is evaluator/simulator side. It must never hand privileged data to an
//! agent on its own: poses, depth, semantic labels, room types, goals and paths leave
//! only through the explicit APIs used by the evaluator ([`World`], [`Frame`] fields
//! other than `rgb`, [`Episode`], [`NavGrid`]) and by the dataset export
//! ([`sample_labelled_views`]). Whatever wraps it for an agent must expose RGB only.
//! It does no I/O except writing PNGs on request.
//!
//! Conventions (Habitat): metres, y up, floor at y = 0; heading `yaw_rad` about +y,
//! forward for yaw θ is (-sin θ, 0, -cos θ), turning left increases yaw.

pub mod episode;
mod export;
mod furnish;
mod geometry;
pub mod labels;
pub mod motion;
pub mod nav;
pub mod render;
pub mod texture;
pub mod topdown;
pub mod world;

pub use episode::{Episode, EpisodeSpec, GoalTarget, oracle_actions, sample_episode};
pub use export::{LabelledView, sample_labelled_views};
pub use labels::{Category, label_name};
pub use motion::{Action, ActuationNoise, MotionConfig, Pose, StepOutcome, step, step_noisy};
pub use nav::{DistanceField, NavGrid};
pub use render::{Frame, RenderConfig, Renderer, bench_render};
pub use topdown::{RgbImage, TopDownMap, write_rgb_png};
pub use world::{Object, Portal, Rect, Room, World, WorldConfig, WorldKind};

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    #[error("world generation failed: {0}")]
    Generation(String),
    #[error("sampling failed: {0}")]
    Sampling(String),
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    #[error("png encoding error: {0}")]
    Png(#[from] png::EncodingError),
}

#[cfg(test)]
mod tests;
