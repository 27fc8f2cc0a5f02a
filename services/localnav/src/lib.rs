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
//! alone. Its simulator evaluation and benchmark (`navi eval localnav`, `navi bench
//! localnav`) live in `navi-eval`, which drives this service over gRPC: this crate
//! does not depend on the simulator.

pub mod config;
pub mod error;
pub mod policy;
pub mod segment;
pub mod service;
pub mod tracker;
pub mod wire;

pub use config::LocalNavConfig;
pub use error::LocalNavError;
pub use policy::{LocalPolicy, PolicyInput, ServoPolicy, VintModel, VintPolicy};
pub use service::{LocalNavService, run};
pub use tracker::{PointTracker, TrackState, TrackerConfig};
