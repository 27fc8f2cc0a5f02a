//! `navi-localnav`: ExecuteLocal as a service. One bidirectional gRPC stream per
//! motion segment: the client starts with the target view and a pixel point, then
//! sends one RGB frame per step; the service tracks the point (pyramidal
//! Lucas-Kanade on a cluster of features, forward-backward checked, median flow),
//! lets a local policy (the model-free visual servo, or a user-supplied ViNT ONNX)
//! choose each discrete action, and ends the segment with Arrival when the tracked
//! point leaves through the bottom edge, or with Failure (lost, left frame, step or
//! time bound).
//!
//! It must never receive or infer a pose, depth or label map: its inputs are RGB
//! frames and optional floor masks, and arrival is decided by the tracked point
//! alone. The [`eval`] and [`bench`] modules are evaluator-side tools: they drive the
//! real service over gRPC with frames rendered by the simulator and use the
//! simulator's privileged data only to choose targets and to measure outcomes.

pub mod bench;
pub mod config;
pub mod error;
pub mod eval;
pub mod policy;
pub mod segment;
pub mod service;
pub mod tracker;
pub mod wire;

pub use bench::bench;
pub use config::LocalNavConfig;
pub use error::LocalNavError;
pub use eval::{EvalOptions, evaluate, evaluate_segments};
pub use policy::{LocalPolicy, PolicyInput, ServoPolicy, VintModel, VintPolicy};
pub use service::{LocalNavService, run};
pub use tracker::{PointTracker, TrackState, TrackerConfig};
