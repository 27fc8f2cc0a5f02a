//! What every Navi service shares: typed configuration from `NAVI_*` variables
//! (with an optional file), a redacting [`Secret`], telemetry (logs, OpenTelemetry
//! traces and their propagation across gRPC), the gRPC runner (health, reflection,
//! message size limits, request timeouts, graceful shutdown) and the error-code type
//! that maps to both gRPC and HTTP.
//!
//! It must never hold domain logic: a service's behaviour lives in its own crate.

pub mod config;
pub mod cpu;
pub mod error;
pub mod metrics;
pub mod runner;
pub mod secret;
pub mod telemetry;

pub use config::{ConfigError, EnvSource, GlobalConfig, Section, ServerConfig};
pub use error::{ErrorCode, echo, status};
pub use runner::{ServeError, serve, shutdown_signal};
pub use secret::Secret;
