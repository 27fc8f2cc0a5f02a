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
    /// The reply could not be read as the prompt's answer, also after the repair
    /// round (or the repair was not possible).
    #[error(
        "backbone {backbone}: invalid {prompt} reply after repair: {reason}; the reply began {snippet:?}"
    )]
    InvalidReply {
        backbone: String,
        prompt: String,
        reason: String,
        snippet: String,
    },
    /// The reply stopped at the output budget (`finish_reason: length`), also on the
    /// one retry with the larger budget.
    #[error(
        "backbone {backbone}: {prompt} reply cut at the output budget of {max_output_tokens} tokens (first try {first_max_output_tokens}); raise MAX_OUTPUT_TOKENS; the reply began {snippet:?}"
    )]
    Truncated {
        backbone: String,
        prompt: String,
        first_max_output_tokens: u32,
        max_output_tokens: u32,
        snippet: String,
    },
    /// The model declined to answer (`message.refusal`, a content filter, or a
    /// refusal sentence with no JSON); never repaired.
    #[error("backbone {backbone}: the model refused the {prompt} call: {words:?}")]
    Refused {
        backbone: String,
        prompt: String,
        words: String,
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
            // retrying the same request can help
            E::RetriesExhausted { .. } | E::Perception(_) => ErrorCode::Unavailable,
            // deterministic: the same request gets the same answer (a 4xx from the
            // provider, a reply that cannot be read, a cut or a refusal)
            E::Upstream { .. }
            | E::InvalidReply { .. }
            | E::Truncated { .. }
            | E::Refused { .. } => ErrorCode::FailedPrecondition,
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
            E::Truncated { .. } => "vlm_truncated",
            E::Refused { .. } => "vlm_refused",
            E::Overloaded { .. } => "backbone_overloaded",
            E::RateLimited { .. } => "backbone_rate_limited",
            E::Http(_) => "http_client",
            E::Image(_) => "invalid_image",
            E::Read { .. } => "read_failed",
            E::Perception(_) => "perception_unavailable",
        }
    }
}

/// Every stable `ErrorDetail` code this crate can produce (bounded metric labels).
pub const DETAIL_CODES: [&str; 14] = [
    "invalid_request",
    "unknown_backbone",
    "config",
    "vlm_upstream_error",
    "vlm_retries_exhausted",
    "vlm_invalid_reply",
    "vlm_truncated",
    "vlm_refused",
    "backbone_overloaded",
    "backbone_rate_limited",
    "http_client",
    "invalid_image",
    "read_failed",
    "perception_unavailable",
];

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
