//! One error-code type for both transports: every service error maps to a gRPC code
//! and an HTTP status, and carries a stable machine code.
//!
//! On gRPC the code travels in the standard richer error model: the
//! `grpc-status-details-bin` trailer holds a `google.rpc.Status` whose details are an
//! `ErrorInfo` (`reason`: the stable code, `domain`: [`DOMAIN`]) and, when a request
//! field is at fault, a `BadRequest` naming it. Any gRPC client reads them with its
//! language's status helpers (Python's `grpc_status.rpc_status.from_call`, Go's
//! `status.FromError(err).Details()`, grpcurl), not with Navi's own messages.

use tonic_types::StatusExt;

/// The `ErrorInfo.domain` of every Navi error.
pub const DOMAIN: &str = navi_proto::ERROR_DOMAIN;

/// What a Navi error status says besides its gRPC code, as read back by
/// [`detail_of`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ErrorDetail {
    /// Stable machine code, e.g. "unknown_session", "invalid_image",
    /// "payload_too_large" (`ErrorInfo.reason`).
    pub code: String,
    pub message: String,
    /// The request field at fault, dotted path, when there is one (the first
    /// `BadRequest` field violation); empty otherwise.
    pub field: String,
}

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

/// A gRPC status with its stable machine code attached (`ErrorInfo`).
pub fn status(code: ErrorCode, detail_code: &str, message: impl Into<String>) -> tonic::Status {
    status_at(code, detail_code, message, "")
}

/// [`status`] for a request field at fault: a `BadRequest` violation names `field`
/// (a dotted path such as `images[3]`) beside the `ErrorInfo`.
pub fn status_at(
    code: ErrorCode,
    detail_code: &str,
    message: impl Into<String>,
    field: &str,
) -> tonic::Status {
    navi_proto::error_status(code.grpc(), detail_code, message, field)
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

/// The [`ErrorDetail`] of a status made by [`status`] or [`status_at`] (or by any
/// server that sends an `ErrorInfo`), if any.
pub fn detail_of(status: &tonic::Status) -> Option<ErrorDetail> {
    let details = status.get_error_details();
    let info = details.error_info().filter(|i| !i.reason.is_empty())?;
    let field = details
        .bad_request()
        .and_then(|b| b.field_violations.first())
        .map(|v| v.field.clone())
        .unwrap_or_default();
    Some(ErrorDetail {
        code: info.reason.clone(),
        message: status.message().to_string(),
        field,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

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
        assert!(d.field.is_empty());
        let at = status_at(
            ErrorCode::InvalidArgument,
            "invalid_image",
            "images[3]: not a PNG",
            "images[3]",
        );
        let d = detail_of(&at).expect("detail");
        assert_eq!(
            (d.code.as_str(), d.field.as_str()),
            ("invalid_image", "images[3]")
        );
        // On the wire: a google.rpc.Status with the standard ErrorInfo and BadRequest.
        let wire = tonic_types::pb::Status::decode(at.details()).expect("google.rpc.Status");
        assert_eq!(wire.code, tonic::Code::InvalidArgument as i32);
        let urls: Vec<&str> = wire.details.iter().map(|a| a.type_url.as_str()).collect();
        assert_eq!(
            urls,
            [
                "type.googleapis.com/google.rpc.ErrorInfo",
                "type.googleapis.com/google.rpc.BadRequest"
            ]
        );
        // Bytes that are no google.rpc.Status carry no detail.
        let raw = tonic::Status::with_details(
            tonic::Code::Internal,
            "boom",
            tonic::codegen::Bytes::from_static(b"not a status"),
        );
        assert!(detail_of(&raw).is_none());
        assert_eq!(
            ErrorCode::NotFound.http_status(),
            http::StatusCode::NOT_FOUND
        );
        assert_eq!(ErrorCode::PayloadTooLarge.http_status().as_u16(), 413);
    }
}
