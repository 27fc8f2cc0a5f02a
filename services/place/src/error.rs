//! The one error type of the place service, and its mapping to gRPC statuses.

use navi_service::error::status_at;
use navi_service::{ErrorCode, status};

#[derive(Debug, thiserror::Error)]
pub enum PlaceError {
    /// Bad input from a client: the field at fault and why.
    #[error("{field}: {reason}")]
    Invalid { field: String, reason: String },
    #[error("descriptor model: {0}")]
    Model(String),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Image(#[from] navi_domain::ImageError),
    #[error("simulator: {0}")]
    World(String),
    #[error(transparent)]
    Config(#[from] navi_service::ConfigError),
    #[error("cache: {0}")]
    Cache(#[from] navi_cache::CacheError),
    #[error(transparent)]
    Serve(#[from] navi_service::ServeError),
    #[error("internal: {0}")]
    Internal(String),
}

impl PlaceError {
    pub fn invalid(field: &str, reason: impl Into<String>) -> Self {
        PlaceError::Invalid {
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    /// An image at `field` that failed validation or decoding: the client's fault,
    /// unless OpenCV itself failed.
    pub fn image(field: impl Into<String>, e: navi_vision::VisionError) -> Self {
        match e {
            navi_vision::VisionError::OpenCv(e) => PlaceError::OpenCv(e),
            e => PlaceError::Invalid {
                field: field.into(),
                reason: e.to_string(),
            },
        }
    }

    pub fn to_status(&self) -> tonic::Status {
        match self {
            PlaceError::Invalid { field, reason } => {
                // Oversized input is still the caller's fault: InvalidArgument, with a
                // machine code that says which kind.
                let code = if reason.contains("larger than") || reason.contains("more than") {
                    "payload_too_large"
                } else {
                    "invalid_argument"
                };
                status_at(ErrorCode::InvalidArgument, code, self.to_string(), field)
            }
            PlaceError::Image(_) => status(
                ErrorCode::InvalidArgument,
                "invalid_image",
                self.to_string(),
            ),
            PlaceError::Model(_) => status(ErrorCode::Internal, "model_failed", self.to_string()),
            PlaceError::OpenCv(e) => {
                // OpenCV's text (assertions, source lines) is for our logs only.
                tracing::error!(error = %e, "opencv failed");
                status(ErrorCode::Internal, "internal", "image processing failed")
            }
            _ => status(ErrorCode::Internal, "internal", self.to_string()),
        }
    }
}

impl From<PlaceError> for tonic::Status {
    fn from(e: PlaceError) -> Self {
        e.to_status()
    }
}
