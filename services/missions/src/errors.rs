//! One error type for the missions service, mapped once to RFC 9457 problem details
//! (REST) and to tonic statuses with an `ErrorDetail` (gRPC).

use axum::response::{IntoResponse, Response};
use navi_service::error::ErrorCode;

#[derive(Debug, thiserror::Error)]
pub enum MissionsError {
    #[error("{0}")]
    Invalid(String),
    #[error("{0}")]
    Unauthenticated(String),
    #[error("{0}")]
    Forbidden(String),
    /// Also what another tenant's resources are: absent.
    #[error("{0} not found")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    /// An Idempotency-Key reused with a different request (REST 422, as the IETF
    /// idempotency-key draft says for a mismatched payload).
    #[error("{0}")]
    IdempotencyMismatch(String),
    #[error("{0}")]
    TooLarge(String),
    #[error("{0}")]
    RateLimited(String),
    #[error("the robot link was lost for longer than the grace period")]
    LinkLost,
    #[error("mission cancelled")]
    Cancelled,
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("{0}")]
    Internal(String),
}

impl MissionsError {
    pub fn code(&self) -> (ErrorCode, &'static str) {
        match self {
            MissionsError::Invalid(_) => (ErrorCode::InvalidArgument, "invalid_request"),
            MissionsError::Unauthenticated(_) => (ErrorCode::Unauthenticated, "unauthenticated"),
            MissionsError::Forbidden(_) => (ErrorCode::PermissionDenied, "missing_scope"),
            MissionsError::NotFound(_) => (ErrorCode::NotFound, "not_found"),
            MissionsError::Conflict(_) => (ErrorCode::AlreadyExists, "conflict"),
            MissionsError::IdempotencyMismatch(_) => {
                (ErrorCode::FailedPrecondition, "idempotency_key_reused")
            }
            MissionsError::TooLarge(_) => (ErrorCode::PayloadTooLarge, "payload_too_large"),
            MissionsError::RateLimited(_) => (ErrorCode::ResourceExhausted, "rate_limited"),
            MissionsError::LinkLost => (ErrorCode::Unavailable, "robot_link_lost"),
            MissionsError::Cancelled => (ErrorCode::Cancelled, "cancelled"),
            MissionsError::Db(_) | MissionsError::Internal(_) => (ErrorCode::Internal, "internal"),
        }
    }

    /// The message a client sees: internal details stay in the log.
    fn public_message(&self) -> String {
        match self {
            MissionsError::Db(_) | MissionsError::Internal(_) => "internal error".into(),
            other => other.to_string(),
        }
    }
}

pub fn grpc_status(e: &MissionsError) -> tonic::Status {
    let (code, detail) = e.code();
    if code == ErrorCode::Internal {
        tracing::error!(error = %e, "missions internal error");
    }
    navi_service::error::status(code, detail, e.public_message())
}

/// An RFC 9457 problem document.
pub fn problem(status: http::StatusCode, code: &str, detail: &str) -> Response {
    let body = serde_json::json!({
        "type": format!("https://navi.dev/problems/{code}"),
        "title": status.canonical_reason().unwrap_or("error"),
        "status": status.as_u16(),
        "detail": detail,
        "code": code,
    });
    (
        status,
        [(http::header::CONTENT_TYPE, "application/problem+json")],
        body.to_string(),
    )
        .into_response()
}

impl IntoResponse for MissionsError {
    fn into_response(self) -> Response {
        let (code, detail) = self.code();
        if code == ErrorCode::Internal {
            tracing::error!(error = %self, "missions internal error");
        }
        let http_status = match self {
            MissionsError::IdempotencyMismatch(_) => http::StatusCode::UNPROCESSABLE_ENTITY,
            _ => code.http_status(),
        };
        let mut r = problem(http_status, detail, &self.public_message());
        if let MissionsError::RateLimited(_) = self {
            r.headers_mut().insert(
                http::header::RETRY_AFTER,
                http::HeaderValue::from_static("1"),
            );
        }
        r
    }
}
