//! One error-code type for both transports: every service error maps to a gRPC code
//! and an HTTP status, and carries a stable machine code in `ErrorDetail`.

use navi_proto::v1::ErrorDetail;
use prost::Message;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    InvalidArgument,
    NotFound,
    AlreadyExists,
    FailedPrecondition,
    PayloadTooLarge,
    ResourceExhausted,
    Unauthenticated,
    PermissionDenied,
    Unavailable,
    DeadlineExceeded,
    Cancelled,
    Internal,
}

impl ErrorCode {
    pub fn grpc(self) -> tonic::Code {
        use tonic::Code;
        match self {
            ErrorCode::InvalidArgument => Code::InvalidArgument,
            ErrorCode::NotFound => Code::NotFound,
            ErrorCode::AlreadyExists => Code::AlreadyExists,
            ErrorCode::FailedPrecondition => Code::FailedPrecondition,
            ErrorCode::PayloadTooLarge => Code::OutOfRange,
            ErrorCode::ResourceExhausted => Code::ResourceExhausted,
            ErrorCode::Unauthenticated => Code::Unauthenticated,
            ErrorCode::PermissionDenied => Code::PermissionDenied,
            ErrorCode::Unavailable => Code::Unavailable,
            ErrorCode::DeadlineExceeded => Code::DeadlineExceeded,
            ErrorCode::Cancelled => Code::Cancelled,
            ErrorCode::Internal => Code::Internal,
        }
    }

    pub fn http_status(self) -> http::StatusCode {
        use http::StatusCode as S;
        match self {
            ErrorCode::InvalidArgument => S::BAD_REQUEST,
            ErrorCode::NotFound => S::NOT_FOUND,
            ErrorCode::AlreadyExists => S::CONFLICT,
            ErrorCode::FailedPrecondition => S::CONFLICT,
            ErrorCode::PayloadTooLarge => S::PAYLOAD_TOO_LARGE,
            ErrorCode::ResourceExhausted => S::TOO_MANY_REQUESTS,
            ErrorCode::Unauthenticated => S::UNAUTHORIZED,
            ErrorCode::PermissionDenied => S::FORBIDDEN,
            ErrorCode::Unavailable => S::SERVICE_UNAVAILABLE,
            ErrorCode::DeadlineExceeded => S::GATEWAY_TIMEOUT,
            ErrorCode::Cancelled => S::from_u16(499).unwrap_or(S::BAD_REQUEST),
            ErrorCode::Internal => S::INTERNAL_SERVER_ERROR,
        }
    }
}

/// A gRPC status with a machine-readable [`ErrorDetail`] attached.
pub fn status(code: ErrorCode, detail_code: &str, message: impl Into<String>) -> tonic::Status {
    let message = message.into();
    let detail = ErrorDetail {
        code: detail_code.to_string(),
        message: message.clone(),
        field: String::new(),
    };
    tonic::Status::with_details(code.grpc(), message, detail.encode_to_vec().into())
}

/// Longest client string, in characters, that an error message repeats.
pub const ECHO_CHARS: usize = 128;

/// `s` as an error message may repeat it: at most [`ECHO_CHARS`] characters, with
/// an ellipsis when cut. A status message travels in a header; a client-chosen id of
/// 100 KB echoed whole makes the status larger than clients accept.
pub fn echo(s: &str) -> std::borrow::Cow<'_, str> {
    match s.char_indices().nth(ECHO_CHARS) {
        None => std::borrow::Cow::Borrowed(s),
        Some((cut, _)) => std::borrow::Cow::Owned(format!("{}...", &s[..cut])),
    }
}

/// The [`ErrorDetail`] of a status made by [`status`], if any.
pub fn detail_of(status: &tonic::Status) -> Option<ErrorDetail> {
    ErrorDetail::decode(status.details())
        .ok()
        .filter(|d| !d.code.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn echo_bounds_client_strings() {
        assert_eq!(echo("short"), "short");
        let exact = "x".repeat(ECHO_CHARS);
        assert_eq!(echo(&exact), exact.as_str());
        let long = "\u{e9}".repeat(100_000);
        let e = echo(&long);
        assert_eq!(e.chars().count(), ECHO_CHARS + 3);
        assert!(e.ends_with("..."));
    }

    #[test]
    fn detail_round_trips() {
        let s = status(
            ErrorCode::NotFound,
            "unknown_session",
            "session abc is not open",
        );
        assert_eq!(s.code(), tonic::Code::NotFound);
        let d = detail_of(&s).expect("detail");
        assert_eq!(d.code, "unknown_session");
        assert_eq!(
            ErrorCode::NotFound.http_status(),
            http::StatusCode::NOT_FOUND
        );
        assert_eq!(ErrorCode::PayloadTooLarge.http_status().as_u16(), 413);
    }
}
