//! `navi-perception`: what an RGB image shows, for the agent.
//!
//! Detect maps free-text phrases ("the wooden door", "bottom of the stairs") onto a
//! backend's classes through a lexicon and returns instances (connected components
//! of the class) with box, mask and score; a phrase that maps to nothing is reported
//! as unmapped, never guessed. FloorMask gives the floor of each image, SceneLabels
//! a room-type distribution and the visible objects. Backends sit behind one trait:
//! `navi-seg` (default), a segmentation network trained on the simulator and shipped
//! under `assets/navi-seg`, and `grounding-dino`, user-supplied GroundingDINO + SAM
//! exports. Inference runs on a bounded blocking pool, a scan in one batched call.
//!
//! It sees RGB only: it must never receive a pose, depth or a label map. Its
//! evaluation (labelled simulator views scoring the model) and benchmark live in
//! `navi-eval`: this crate does not depend on the simulator.

pub mod backend;
pub mod config;
mod decoded;
mod error;
pub mod grounding_dino;
pub mod lexicon;
pub mod mask;
pub mod navi_seg;
pub mod segmentation;
pub mod service;

pub use backend::{Backend, BoxPx, DetectOutput, Detection, LabelScore, Registry, SceneLabels};
pub use config::PerceptionConfig;
pub use error::PerceptionError;
pub use mask::Mask;
pub use navi_seg::{ModelCard, NaviSeg, NaviSegOptions, OracleLabels};
pub use service::{Perception, PerceptionService, run, run_with_oracle, serve_service};
