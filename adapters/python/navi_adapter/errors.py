"""Errors in the standard richer error model, as every Navi service sends them.

A failed call carries, besides its gRPC code and message, a ``google.rpc.Status`` in
the ``grpc-status-details-bin`` trailer whose details are an ``ErrorInfo`` (``reason``:
a stable machine code such as ``unknown_session``; ``domain``: ``navi.v1``) and, when a
request field is at fault, a ``BadRequest`` whose one field violation names it.
Clients read them with ``grpc_status.rpc_status.from_call`` (see :func:`details_of`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import grpc
from google.protobuf import any_pb2
from google.rpc import error_details_pb2, status_pb2
from grpc_status import rpc_status

DOMAIN = "navi.v1"

#: Longest client string, in characters, that an error message repeats (a status
#: message travels in a header).
ECHO_CHARS = 128


def echo(s: str) -> str:
    """``s`` as an error message may repeat it: at most :data:`ECHO_CHARS` characters."""
    return s if len(s) <= ECHO_CHARS else s[:ECHO_CHARS] + "..."


class NaviError(Exception):
    """A failure to send to the client: gRPC code, stable reason, message, field."""

    def __init__(self, code: grpc.StatusCode, reason: str, message: str, field: str = ""):
        super().__init__(message)
        self.code = code
        self.reason = reason
        self.message = message
        self.field = field

    def to_status(self) -> grpc.Status:
        return to_status(self.code, self.reason, self.message, self.field)

    def __repr__(self) -> str:
        return f"NaviError({self.code.name}, {self.reason!r}, {self.message!r}, field={self.field!r})"


def to_status(code: grpc.StatusCode, reason: str, message: str, field: str = "") -> grpc.Status:
    """A ``grpc.Status`` carrying the rich details (for ``context.abort_with_status``)."""
    info = error_details_pb2.ErrorInfo(reason=reason, domain=DOMAIN)
    details = []
    a = any_pb2.Any()
    a.Pack(info)
    details.append(a)
    if field:
        bad = error_details_pb2.BadRequest(
            field_violations=[
                error_details_pb2.BadRequest.FieldViolation(field=field, description=message)
            ]
        )
        b = any_pb2.Any()
        b.Pack(bad)
        details.append(b)
    st = status_pb2.Status(code=code.value[0], message=message, details=details)
    return rpc_status.to_status(st)


# ---- the errors the kit sends (the same codes and reasons as navi-sim) ----


def unknown_session(session_id: str) -> NaviError:
    return NaviError(
        grpc.StatusCode.NOT_FOUND,
        "unknown_session",
        f"session {echo(session_id)} is not open (closed, reclaimed after idling, or never existed)",
        "session_id",
    )


def episode_over(session_id: str) -> NaviError:
    return NaviError(
        grpc.StatusCode.FAILED_PRECONDITION,
        "episode_over",
        f"session {echo(session_id)}: the episode is over; reset a new session",
    )


def too_many_sessions(open_: int, limit: int) -> NaviError:
    return NaviError(
        grpc.StatusCode.RESOURCE_EXHAUSTED,
        "too_many_sessions",
        f"{open_} sessions are open, the limit is {limit}",
    )


def unknown_split(split: str, known: list[str]) -> NaviError:
    return NaviError(
        grpc.StatusCode.NOT_FOUND,
        "unknown_split",
        f"unknown split {echo(split)!r}; known: {', '.join(known)}",
        "split",
    )


def unknown_episode(split: str, episode_id: str) -> NaviError:
    return NaviError(
        grpc.StatusCode.NOT_FOUND,
        "unknown_episode",
        f"split {split} has no episode {echo(episode_id)!r}",
        "episode_id",
    )


def bad_page_token(token: str) -> NaviError:
    return NaviError(
        grpc.StatusCode.INVALID_ARGUMENT,
        "bad_page_token",
        f"invalid page_token {echo(token)!r}",
        "page_token",
    )


def invalid_enum(field: str, value: int) -> NaviError:
    return NaviError(
        grpc.StatusCode.INVALID_ARGUMENT,
        "invalid_argument",
        f"field `{field}` has invalid value {value}",
        field,
    )


def too_large(field: str, size: int, limit: int) -> NaviError:
    return NaviError(
        grpc.StatusCode.OUT_OF_RANGE,
        "payload_too_large",
        f"field `{field}` is {size} bytes, the limit is {limit}",
        field,
    )


def unreachable_goal(episode_id: str) -> NaviError:
    return NaviError(
        grpc.StatusCode.FAILED_PRECONDITION,
        "unreachable_goal",
        f"goal of episode {echo(episode_id)} is unreachable in its scene",
    )


def unimplemented(message: str) -> NaviError:
    return NaviError(grpc.StatusCode.UNIMPLEMENTED, "unimplemented", message)


def internal(message: str) -> NaviError:
    return NaviError(grpc.StatusCode.INTERNAL, "internal", message)


# ---- the client side ----


@dataclass
class ErrorDetail:
    """What a failed call says in the richer error model."""

    code: grpc.StatusCode
    reason: str
    domain: str
    message: str
    field: str


def details_of(call: grpc.Call) -> Optional[ErrorDetail]:
    """The ``ErrorInfo`` reason and ``BadRequest`` field of a failed call (an
    ``grpc.RpcError``), read with the standard helpers; ``None`` when it has none."""
    st = rpc_status.from_call(call)
    if st is None:
        return None
    reason = domain = field = ""
    for d in st.details:
        if d.Is(error_details_pb2.ErrorInfo.DESCRIPTOR):
            info = error_details_pb2.ErrorInfo()
            d.Unpack(info)
            reason, domain = info.reason, info.domain
        elif d.Is(error_details_pb2.BadRequest.DESCRIPTOR):
            bad = error_details_pb2.BadRequest()
            d.Unpack(bad)
            if bad.field_violations and not field:
                field = bad.field_violations[0].field
    code = next((c for c in grpc.StatusCode if c.value[0] == st.code), grpc.StatusCode.UNKNOWN)
    return ErrorDetail(code=code, reason=reason, domain=domain, message=st.message, field=field)


__all__ = [
    "DOMAIN",
    "ErrorDetail",
    "NaviError",
    "details_of",
    "echo",
    "to_status",
]
