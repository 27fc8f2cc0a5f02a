//! `navi-place`: place association from appearance alone.
//!
//! BuildVisit turns a six-view RGB scan into a visit descriptor (per view a global
//! descriptor plus ORB keypoints and descriptors), cached in Redis by the content
//! hash of the images. Associate compares a visit with candidate anchors (cyclic
//! alignment of the six views, retrieval score, ORB matching with a ratio test and
//! geometric verification under a planar-motion or pure-rotation model, a semantic
//! check) and answers Same / New / Ambiguous with evidence.
//! MatchView finds which keyframe of an edge the current view matches and maps the
//! keyframe's tracked point into it, for backtracking.
//!
//! It sees only RGB and the agent's own semantic signatures: it must never receive
//! a pose, a depth map or a label map, and it keeps no state (the cache is only a
//! cache). Its evaluation on the simulator (labelled pairs built from the
//! simulator's poses, never fed to the association) lives in `navi-eval`: this crate
//! does not depend on the simulator.

pub mod associate;
pub mod config;
pub mod descriptor;
mod error;
pub mod features;
pub mod matchview;
pub mod service;
pub mod visit;

pub use associate::{AssociateOutcome, CandidateEvidence, Thresholds};
pub use config::PlaceConfig;
pub use descriptor::{BowOrb, OnnxDescriptor, PlaceDescriptor, Vocabulary};
pub use error::PlaceError;
pub use matchview::{MatchViewOutcome, MatchViewParams};
pub use service::{Place, PlaceService, run, serve_service};
pub use visit::{Semantics, Visit};
