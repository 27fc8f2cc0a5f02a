//! Time bounds with a paused clock, driving the service in-process (the same
//! segment driver the gRPC handler uses).

use crate::common;

use common::*;
use futures::StreamExt;
use navi_domain::{FailureReason, SegmentOutcome};
use navi_eval::localnav::TargetKind;
use navi_localnav::service::SegmentStream;
use navi_localnav::wire::Reply;
use navi_localnav::{LocalNavConfig, LocalNavService};
use navi_proto::v1;
use std::time::Duration;
use tokio::time::Instant;

fn reply(r: Option<Result<v1::SegmentResponse, tonic::Status>>) -> Reply {
    Reply::try_from(r.expect("response").expect("ok")).expect("valid")
}

/// Starts a segment toward a floor target in world `seed` with `timeout_ms`: the
/// client's sender (the stream lives while it does) and the service's replies.
async fn started(
    svc: &LocalNavService,
    seed: u64,
    timeout_ms: u32,
) -> (tokio::sync::mpsc::Sender<v1::SegmentRequest>, SegmentStream) {
    let (mut body, target) = scene(world(seed), TargetKind::Floor, 1);
    let mut p = params(100);
    p.timeout_ms = timeout_ms;
    let s = start(
        body.view(),
        [target.pixel[0] as f32, target.pixel[1] as f32],
        p,
    );
    let (tx, rx) = tokio::sync::mpsc::channel(2);
    let out = svc
        .drive(tokio_stream::wrappers::ReceiverStream::new(rx).map(Ok::<_, tonic::Status>))
        .expect("admitted");
    tx.send(v1::SegmentRequest {
        msg: Some(v1::segment_request::Msg::Start(s)),
    })
    .await
    .expect("send");
    (tx, out)
}

#[tokio::test(start_paused = true)]
async fn a_segment_that_runs_out_of_time_ends_with_timeout() {
    let svc = LocalNavService::new(LocalNavConfig::default()).expect("service");
    let (_tx, mut out) = started(&svc, 301, 5_000).await;
    let t0 = Instant::now();
    assert!(matches!(reply(out.next().await), Reply::Command(_)));
    // The client never sends a frame.
    match reply(out.next().await) {
        Reply::End(SegmentOutcome::Failure {
            reason, actions, ..
        }) => {
            assert_eq!(reason, FailureReason::Timeout);
            assert_eq!(actions.len(), 1);
        }
        other => panic!("expected TIMEOUT, got {other:?}"),
    }
    assert!(t0.elapsed() >= Duration::from_millis(5_000));
    assert!(out.next().await.is_none());
    drop(out);
    assert_eq!(svc.active_segments(), 0);
}

#[tokio::test(start_paused = true)]
async fn a_stream_that_never_starts_is_closed() {
    let svc = LocalNavService::new(LocalNavConfig {
        start_timeout: Duration::from_secs(2),
        ..LocalNavConfig::default()
    })
    .expect("service");
    let (_tx, rx) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(1);
    let mut out = svc
        .drive(tokio_stream::wrappers::ReceiverStream::new(rx).map(Ok::<_, tonic::Status>))
        .expect("admitted");
    let err = out.next().await.expect("status").expect_err("deadline");
    assert_eq!(err.code(), tonic::Code::DeadlineExceeded);
    assert!(out.next().await.is_none());
}

/// Issue 18: 256 streams that sent one start with a 30-minute timeout and then
/// nothing held every slot for 30 minutes. A client that sends no frame within the
/// idle timeout ends DEADLINE_EXCEEDED and its slot is free again.
#[tokio::test(start_paused = true)]
async fn an_idle_segment_ends_deadline_exceeded_and_frees_its_slot() {
    let svc = LocalNavService::new(LocalNavConfig {
        max_segments: 1,
        idle_timeout: Duration::from_secs(2),
        max_timeout: Duration::from_secs(1800),
        ..LocalNavConfig::default()
    })
    .expect("service");
    let (tx, mut out) = started(&svc, 302, 1_800_000).await;
    assert!(matches!(reply(out.next().await), Reply::Command(_)));
    // The one slot is taken.
    let (_tx2, rx2) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(1);
    assert!(
        svc.drive(tokio_stream::wrappers::ReceiverStream::new(rx2).map(Ok::<_, tonic::Status>))
            .is_err()
    );
    let t0 = Instant::now();
    let err = out.next().await.expect("status").expect_err("idle");
    assert_eq!(err.code(), tonic::Code::DeadlineExceeded, "{err:?}");
    assert!(t0.elapsed() < Duration::from_secs(60), "{:?}", t0.elapsed());
    assert!(out.next().await.is_none());
    drop(out);
    assert_eq!(svc.active_segments(), 0);
    let (_tx3, rx3) = tokio::sync::mpsc::channel::<v1::SegmentRequest>(1);
    assert!(
        svc.drive(tokio_stream::wrappers::ReceiverStream::new(rx3).map(Ok::<_, tonic::Status>))
            .is_ok(),
        "the slot is free again"
    );
    drop(tx);
}

/// Issue 18: a message that could not be decoded, or one over the size limit, ended
/// the stream with OK and no Arrival or Failure.
#[tokio::test]
async fn an_unreadable_message_ends_the_stream_with_an_error() {
    let svc = LocalNavService::new(LocalNavConfig::default()).expect("service");
    let (mut body, target) = scene(world(303), TargetKind::Floor, 1);
    let s = start(
        body.view(),
        [target.pixel[0] as f32, target.pixel[1] as f32],
        params(100),
    );
    // What tonic's decoder yields for each (see tonic::codec::decode).
    let cases = [
        (
            "undecodable first message",
            vec![Err(tonic::Status::internal(
                "failed to decode Protobuf message",
            ))],
            tonic::Code::InvalidArgument,
        ),
        (
            "oversized first message",
            vec![Err(tonic::Status::out_of_range(
                "Error, decoded message length too large",
            ))],
            tonic::Code::ResourceExhausted,
        ),
        (
            "undecodable frame",
            vec![
                Ok(v1::SegmentRequest {
                    msg: Some(v1::segment_request::Msg::Start(s.clone())),
                }),
                Err(tonic::Status::internal("failed to decode Protobuf message")),
            ],
            tonic::Code::InvalidArgument,
        ),
        (
            "oversized frame",
            vec![
                Ok(v1::SegmentRequest {
                    msg: Some(v1::segment_request::Msg::Start(s.clone())),
                }),
                Err(tonic::Status::out_of_range(
                    "Error, decoded message length too large",
                )),
            ],
            tonic::Code::ResourceExhausted,
        ),
    ];
    for (case, inbound, code) in cases {
        let started = inbound.len() > 1;
        let mut out = svc
            .drive(futures::stream::iter(inbound).chain(futures::stream::pending()))
            .expect("admitted");
        if started {
            assert!(
                matches!(reply(out.next().await), Reply::Command(_)),
                "{case}"
            );
        }
        let err = out.next().await.expect(case).expect_err(case);
        assert_eq!(err.code(), code, "{case}: {err:?}");
        assert!(
            !err.message().contains("Protobuf"),
            "{case}: {}",
            err.message()
        );
        assert!(out.next().await.is_none(), "{case}");
    }
}

/// Issue 18: client strings were echoed whole into status messages; a 100 KB policy
/// name made a status larger than a client's header limit.
#[tokio::test]
async fn an_unknown_policy_is_echoed_bounded() {
    let svc = LocalNavService::new(LocalNavConfig::default()).expect("service");
    let (mut body, target) = scene(world(304), TargetKind::Floor, 1);
    let mut p = params(100);
    p.policy = "x".repeat(100_000);
    let s = start(
        body.view(),
        [target.pixel[0] as f32, target.pixel[1] as f32],
        p,
    );
    let mut out = svc
        .drive(futures::stream::iter([Ok(v1::SegmentRequest {
            msg: Some(v1::segment_request::Msg::Start(s)),
        })]))
        .expect("admitted");
    let err = out
        .next()
        .await
        .expect("status")
        .expect_err("unknown policy");
    assert_eq!(err.code(), tonic::Code::InvalidArgument, "{err:?}");
    assert!(
        err.message().contains("unknown policy"),
        "{}",
        err.message()
    );
    assert!(err.message().len() < 400, "{} bytes", err.message().len());
}
