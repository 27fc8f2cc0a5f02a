//! The one error type of the reasoning library.

use navi_service::{ErrorCode, status};

#[derive(Debug, thiserror::Error)]
pub enum ReasoningError {
    #[error("invalid request: `{field}` {reason}")]
    InvalidRequest { field: String, reason: String },
    #[error("unknown backbone {name:?} (known: {known})")]
    UnknownBackbone { name: String, known: String },
    #[error("configuration: {0}")]
    Config(String),
    #[error("backbone {backbone}: upstream answered {status}: {message}")]
    Upstream {
        backbone: String,
        status: u16,
        message: String,
    },
    #[error("backbone {backbone}: gave up after {attempts} attempts: {last}")]
    RetriesExhausted {
        backbone: String,
        attempts: u32,
        last: String,
    },
    #[error("backbone {backbone}: invalid {prompt} reply after repair: {reason}")]
    InvalidReply {
        backbone: String,
        prompt: String,
        reason: String,
    },
    #[error("backbone {backbone}: {queued} calls already waiting, limit reached")]
    Overloaded { backbone: String, queued: usize },
    #[error("backbone {backbone}: rate limit wait of {wait_ms} ms exceeds the call budget")]
    RateLimited { backbone: String, wait_ms: u64 },
    #[error("http client: {0}")]
    Http(String),
    #[error("image: {0}")]
    Image(String),
    #[error("reading {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("{0}")]
    Perception(String),
}

impl ReasoningError {
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ReasoningError::InvalidRequest {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The transport-neutral code of this error.
    pub fn code(&self) -> ErrorCode {
        use ReasoningError as E;
        match self {
            E::InvalidRequest { .. } | E::Image(_) => ErrorCode::InvalidArgument,
            E::UnknownBackbone { .. } => ErrorCode::NotFound,
            E::Config(_) | E::Http(_) | E::Read { .. } => ErrorCode::Internal,
            E::Upstream { .. }
            | E::RetriesExhausted { .. }
            | E::InvalidReply { .. }
            | E::Perception(_) => ErrorCode::Unavailable,
            E::Overloaded { .. } | E::RateLimited { .. } => ErrorCode::ResourceExhausted,
        }
    }

    /// The stable machine code carried in `ErrorDetail`.
    pub fn detail_code(&self) -> &'static str {
        use ReasoningError as E;
        match self {
            E::InvalidRequest { .. } => "invalid_request",
            E::UnknownBackbone { .. } => "unknown_backbone",
            E::Config(_) => "config",
            E::Upstream { .. } => "vlm_upstream_error",
            E::RetriesExhausted { .. } => "vlm_retries_exhausted",
            E::InvalidReply { .. } => "vlm_invalid_reply",
            E::Overloaded { .. } => "backbone_overloaded",
            E::RateLimited { .. } => "backbone_rate_limited",
            E::Http(_) => "http_client",
            E::Image(_) => "invalid_image",
            E::Read { .. } => "read_failed",
            E::Perception(_) => "perception_unavailable",
        }
    }
}

impl From<ReasoningError> for tonic::Status {
    fn from(e: ReasoningError) -> Self {
        status(e.code(), e.detail_code(), e.to_string())
    }
}

impl From<navi_service::ConfigError> for ReasoningError {
    fn from(e: navi_service::ConfigError) -> Self {
        ReasoningError::Config(e.to_string())
    }
}
