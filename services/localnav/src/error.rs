//! The one error type of the crate, and how each case reaches a gRPC client.

use navi_service::{ErrorCode, status};

#[derive(Debug, thiserror::Error)]
pub enum LocalNavError {
    /// The client sent something the contract does not allow (bad field, bad order).
    #[error("{field}: {reason}")]
    InvalidRequest { field: &'static str, reason: String },
    #[error("{field}: {source}")]
    InvalidImage {
        field: &'static str,
        #[source]
        source: navi_vision::VisionError,
    },
    #[error("{0}")]
    Conversion(#[from] navi_proto::ConversionError),
    #[error("policy {0:?} is not available: {1}")]
    PolicyUnavailable(String, String),
    #[error("too many concurrent segments (limit {limit})")]
    Busy { limit: usize },
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("onnx: {0}")]
    Onnx(String),
    #[error("vint model: {0}")]
    Model(String),
    #[error("config: {0}")]
    Config(#[from] navi_service::ConfigError),
    #[error("{0}")]
    Serve(#[from] navi_service::ServeError),
    #[error("simulator: {0}")]
    World(String),
    #[error("evaluation: {0}")]
    Evaluation(String),
    #[error("i/o: {0}")]
    Io(#[from] std::io::Error),
    #[error("worker task failed: {0}")]
    Worker(String),
}

impl LocalNavError {
    pub fn invalid(field: &'static str, reason: impl Into<String>) -> Self {
        LocalNavError::InvalidRequest {
            field,
            reason: reason.into(),
        }
    }

    /// The gRPC status a client receives for this error.
    pub fn to_status(&self) -> tonic::Status {
        let (code, detail) = match self {
            LocalNavError::InvalidRequest { .. } | LocalNavError::Conversion(_) => {
                (ErrorCode::InvalidArgument, "invalid_argument")
            }
            LocalNavError::InvalidImage { .. } => (ErrorCode::InvalidArgument, "invalid_image"),
            LocalNavError::PolicyUnavailable(..) => {
                (ErrorCode::FailedPrecondition, "policy_unavailable")
            }
            LocalNavError::Busy { .. } => (ErrorCode::ResourceExhausted, "too_many_segments"),
            LocalNavError::OpenCv(e) => {
                // OpenCV's text (assertions, source lines) is for our logs only.
                tracing::error!(error = %e, "opencv failed");
                return status(ErrorCode::Internal, "internal", "image processing failed");
            }
            _ => (ErrorCode::Internal, "internal"),
        };
        status(code, detail, self.to_string())
    }
}

impl From<LocalNavError> for tonic::Status {
    fn from(e: LocalNavError) -> Self {
        e.to_status()
    }
}

impl From<ort::Error> for LocalNavError {
    fn from(e: ort::Error) -> Self {
        LocalNavError::Onnx(e.to_string())
    }
}

impl From<navi_vision::OnnxError> for LocalNavError {
    fn from(e: navi_vision::OnnxError) -> Self {
        LocalNavError::Onnx(e.to_string())
    }
}
