//! Time bounds with a paused clock, driving the service in-process (the same
//! segment driver the gRPC handler uses).

mod common;

use common::*;
use futures::StreamExt;
use navi_domain::{FailureReason, SegmentOutcome};
use navi_localnav::eval::TargetKind;
use navi_localnav::wire::Reply;
use navi_localnav::{LocalNavConfig, LocalNavService};
use navi_proto::v1;
use std::time::Duration;
use tokio::time::Instant;

fn reply(r: Option<Result<v1::SegmentResponse, tonic::Status>>) -> Reply {
    Reply::try_from(r.expect("response").expect("ok")).expect("valid")
}

#[tokio::test(start_paused = true)]
async fn a_segment_that_runs_out_of_time_ends_with_timeout() {
    let svc = LocalNavService::new(LocalNavConfig::default()).expect("service");
    let (mut body, target) = scene(world(301), TargetKind::Floor, 1);
    let mut p = params(100);
    p.timeout_ms = 5_000;
    let s = start(
        body.view(),
        [target.pixel[0] as f32, target.pixel[1] as f32],
        p,
    );
    let (tx, rx) = tokio::sync::mpsc::channel(2);
    let mut out = svc
        .drive(tokio_stream::wrappers::ReceiverStream::new(rx).map(Ok::<_, tonic::Status>))
        .expect("admitted");
    tx.send(v1::SegmentRequest {
        msg: Some(v1::segment_request::Msg::Start(s)),
    })
    .await
    .expect("send");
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
