//! The one error type of the perception service, and its mapping to gRPC statuses.

use navi_service::error::status_at;
use navi_service::{ErrorCode, status};

#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// Bad input from a client: the field at fault and why.
    #[error("{field}: {reason}")]
    Invalid { field: String, reason: String },
    /// The input is well formed but too large for the configured bounds.
    #[error("{field}: {reason}")]
    TooLarge { field: String, reason: String },
    /// The selected backend cannot answer this request (e.g. no room-type head).
    #[error("backend {backend}: {reason}")]
    Unsupported { backend: String, reason: String },
    /// A model file is missing, malformed or does not have the expected signature.
    #[error("model: {0}")]
    Model(String),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("simulator: {0}")]
    World(String),
    #[error(transparent)]
    Config(#[from] navi_service::ConfigError),
    #[error(transparent)]
    Serve(#[from] navi_service::ServeError),
    #[error("internal: {0}")]
    Internal(String),
}

impl PerceptionError {
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        PerceptionError::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn too_large(field: impl Into<String>, reason: impl Into<String>) -> Self {
        PerceptionError::TooLarge {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// An image that failed validation or decoding, at `field`.
    pub fn image(field: impl Into<String>, e: navi_vision::VisionError) -> Self {
        use navi_domain::ImageError;
        use navi_vision::VisionError;
        match e {
            VisionError::OpenCv(e) => PerceptionError::OpenCv(e),
            VisionError::Image(
                ImageError::TooLarge { .. } | ImageError::PayloadTooLarge { .. },
            ) => Self::too_large(field, e.to_string()),
            _ => Self::invalid(field, e.to_string()),
        }
    }

    pub fn to_status(&self) -> tonic::Status {
        let with_field = |code: ErrorCode, detail_code: &str, field: &str| {
            status_at(code, detail_code, self.to_string(), field)
        };
        match self {
            // Oversized input is still the caller's fault: InvalidArgument, with a
            // machine code that says which kind (as the place service does).
            PerceptionError::Invalid { field, .. } => {
                with_field(ErrorCode::InvalidArgument, "invalid_argument", field)
            }
            PerceptionError::TooLarge { field, .. } => {
                with_field(ErrorCode::InvalidArgument, "payload_too_large", field)
            }
            PerceptionError::Unsupported { .. } => status(
                ErrorCode::FailedPrecondition,
                "unsupported_by_backend",
                self.to_string(),
            ),
            PerceptionError::Model(_) => {
                status(ErrorCode::Internal, "model_failed", self.to_string())
            }
            PerceptionError::OpenCv(e) => {
                // OpenCV's text (assertions, source lines) is for our logs only.
                tracing::error!(error = %e, "opencv failed");
                status(ErrorCode::Internal, "internal", "image processing failed")
            }
            _ => status(ErrorCode::Internal, "internal", self.to_string()),
        }
    }
}

impl From<PerceptionError> for tonic::Status {
    fn from(e: PerceptionError) -> Self {
        e.to_status()
    }
}
