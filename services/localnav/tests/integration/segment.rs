//! The LocalNav stream against the real service on a loopback port: arrival, every
//! failure, the bounds, malformed input and clients that go away.

use crate::common;

use common::*;
use navi_domain::{Action, FailureReason, SegmentOutcome};
use navi_eval::localnav::TargetKind;
use navi_localnav::LocalNavConfig;
use navi_localnav::wire::Reply;
use navi_proto::v1;
use std::time::Duration;

fn reply(r: Option<v1::SegmentResponse>) -> Reply {
    Reply::try_from(r.expect("a response")).expect("valid response")
}

/// Runs a segment with the body following every command; returns the outcome.
async fn follow(
    client: &mut navi_proto::v1::local_nav_client::LocalNavClient<tonic::transport::Channel>,
    body: &mut navi_eval::localnav::SimBody,
    point: [f32; 2],
    max_steps: u32,
) -> (SegmentOutcome, usize) {
    let mut seg = SegmentClient::open(client, start(body.view(), point, params(max_steps))).await;
    let mut seq = 0;
    loop {
        match reply(seg.next().await.expect("no error")) {
            Reply::End(o) => return (o, seq as usize),
            Reply::Command(c) => {
                assert_eq!(c.seq, seq, "commands answer the frame they follow");
                body.act(c.action);
                seq += 1;
                seg.frame(seq, body.view()).await;
            }
        }
    }
}

#[tokio::test]
async fn a_followed_floor_point_arrives_by_bottom_exit() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    let (mut body, target) = scene(world(101), TargetKind::Floor, 1);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let (outcome, frames) = follow(&mut h.client, &mut body, point, 100).await;
    let SegmentOutcome::Arrival { actions } = outcome else {
        panic!("expected arrival, got {outcome:?}");
    };
    assert_eq!(actions.len(), frames, "one action per answered frame");
    assert!(actions.contains(&Action::MoveForward));
    let (gap, lateral, _) = body.measure(&target);
    assert!((0.8..1.8).contains(&gap), "gap {gap}");
    assert!(lateral < 0.5, "lateral {lateral}");
}

#[tokio::test]
async fn an_unrelated_frame_is_a_lost_track() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    let (mut body, target) = scene(world(102), TargetKind::Floor, 2);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let mut seg = SegmentClient::open(&mut h.client, start(body.view(), point, params(50))).await;
    assert!(matches!(
        reply(seg.next().await.expect("ok")),
        Reply::Command(_)
    ));
    seg.frame(1, noise_image(224, 224, 9)).await;
    match reply(seg.next().await.expect("ok")) {
        Reply::End(SegmentOutcome::Failure { reason, detail, .. }) => {
            assert_eq!(reason, FailureReason::Lost, "{detail}");
        }
        other => panic!("expected LOST, got {other:?}"),
    }
    assert!(
        seg.next().await.expect("clean end").is_none(),
        "stream closes after the end"
    );
}

#[tokio::test]
async fn a_point_turned_away_from_leaves_the_frame() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    // A target well off the heading, so that the servo starts by turning.
    let w = world(103);
    let (mut body, target) = (3..40)
        .map(|seed| scene(w.clone(), TargetKind::Floor, seed))
        .find(|(_, t)| (t.pixel[0] as f32 - 111.5).abs() > 25.0)
        .expect("an off-axis target");
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let mut seg = SegmentClient::open(&mut h.client, start(body.view(), point, params(50))).await;
    // A body with its turns wired the wrong way round: every correction pushes the
    // point further out until it leaves through the side it is on.
    let mut seq = 0;
    let end = loop {
        match reply(seg.next().await.expect("ok")) {
            Reply::End(o) => break o,
            Reply::Command(c) => {
                body.act(match c.action {
                    Action::TurnLeft => Action::TurnRight,
                    Action::TurnRight => Action::TurnLeft,
                    a => a,
                });
                seq += 1;
                assert!(seq < 30, "the point should leave within 30 steps");
                seg.frame(seq, body.view()).await;
            }
        }
    };
    let side = if point[0] < 111.5 {
        "left edge"
    } else {
        "right edge"
    };
    match end {
        SegmentOutcome::Failure { reason, detail, .. } => {
            assert_eq!(reason, FailureReason::LeftFrame, "{detail}");
            assert!(detail.contains(side), "{detail}");
        }
        other => panic!("expected LEFT_FRAME, got {other:?}"),
    }
}

/// A body that does not move (against a wall): every command gets the start view
/// back. The commands answered, and how the segment ended.
async fn against_a_wall(
    h: &mut LocalNavHandle,
    view: v1::Image,
    point: [f32; 2],
    max_steps: u32,
) -> (u64, SegmentOutcome) {
    let mut seg =
        SegmentClient::open(&mut h.client, start(view.clone(), point, params(max_steps))).await;
    let mut commands = 0;
    loop {
        match reply(seg.next().await.expect("ok")) {
            Reply::End(o) => return (commands, o),
            Reply::Command(_) => {
                commands += 1;
                seg.frame(commands, view.clone()).await;
            }
        }
    }
}

#[tokio::test]
async fn the_step_bound_ends_a_segment_that_never_arrives() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    let (mut body, target) = scene(world(104), TargetKind::Floor, 4);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let view = body.view();
    // The step bound is checked before the blocked rule (three still commands), so
    // it wins here.
    let (commands, end) = against_a_wall(&mut h, view, point, 3).await;
    assert_eq!(commands, 3);
    match end {
        SegmentOutcome::Failure {
            reason, actions, ..
        } => {
            assert_eq!(reason, FailureReason::MaxSteps);
            assert_eq!(actions.len(), 3);
        }
        other => panic!("expected MAX_STEPS, got {other:?}"),
    }
}

#[tokio::test]
async fn malformed_input_is_invalid_argument() {
    let cfg = LocalNavConfig {
        image_limits: navi_domain::ImageLimits {
            max_width: 256,
            max_height: 256,
            max_bytes: 1 << 20,
        },
        ..LocalNavConfig::default()
    };
    let mut h = spawn_localnav(cfg).await;
    let (mut body, target) = scene(world(105), TargetKind::Floor, 5);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let view = body.view();
    let png_garbage = v1::Image {
        encoding: v1::ImageEncoding::Png as i32,
        width: 224,
        height: 224,
        data: b"definitely not a png".to_vec(),
    };
    let short_raw = v1::Image {
        data: vec![0; 100],
        ..view.clone()
    };
    let unspecified = v1::Image {
        encoding: 0,
        ..view.clone()
    };
    let frames: Vec<(&str, v1::Image, &str)> = vec![
        ("bad encoding", png_garbage, "cannot decode"),
        ("raw size mismatch", short_raw, "needs"),
        ("unknown encoding", unspecified, "encoding"),
        (
            "wrong size",
            noise_image(200, 224, 1),
            "the segment started at 224x224",
        ),
        ("oversize", noise_image(300, 300, 1), "larger than"),
    ];
    for (case, image, needle) in frames {
        let mut seg =
            SegmentClient::open(&mut h.client, start(view.clone(), point, params(50))).await;
        assert!(matches!(
            reply(seg.next().await.expect("ok")),
            Reply::Command(_)
        ));
        seg.frame(1, image).await;
        let err = seg.next().await.expect_err(case);
        assert_eq!(err.code(), tonic::Code::InvalidArgument, "{case}: {err:?}");
        assert!(err.message().contains(needle), "{case}: {}", err.message());
    }

    // Protocol errors: a frame before the start, an oversize start, a point outside.
    let (tx, rx) = tokio::sync::mpsc::channel(2);
    tx.send(v1::SegmentRequest {
        msg: Some(v1::segment_request::Msg::Frame(v1::Frame {
            seq: 1,
            rgb: Some(view.clone()),
            floor_mask: None,
        })),
    })
    .await
    .expect("send");
    let mut rx = h
        .client
        .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .expect("stream")
        .into_inner();
    let err = rx.message().await.expect_err("frame first");
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(
        err.message().contains("must be a start"),
        "{}",
        err.message()
    );

    for (case, s, needle) in [
        (
            "oversize start",
            start(noise_image(300, 300, 2), [10.0, 10.0], params(5)),
            "larger than",
        ),
        (
            // Issue 18: tiny frames are the client's fault, refused before any resize.
            "1x1 start",
            start(noise_image(1, 1, 3), [0.0, 0.0], params(5)),
            "smaller than the 16x16 minimum",
        ),
        (
            "point outside",
            start(view.clone(), [224.0, 10.0], params(5)),
            "outside",
        ),
        (
            "max_steps above the limit",
            start(view.clone(), point, params(1_000_000)),
            "max_steps",
        ),
    ] {
        let mut seg = SegmentClient::open(&mut h.client, s).await;
        let err = seg.next().await.expect_err(case);
        assert_eq!(err.code(), tonic::Code::InvalidArgument, "{case}");
        assert!(err.message().contains(needle), "{case}: {}", err.message());
    }
}

#[tokio::test]
async fn a_client_that_leaves_mid_segment_leaves_nothing_behind() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    let (mut body, target) = scene(world(106), TargetKind::Floor, 6);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let mut seg = SegmentClient::open(&mut h.client, start(body.view(), point, params(100))).await;
    let mut last_point = point;
    for seq in 1..=3 {
        match reply(seg.next().await.expect("ok")) {
            Reply::Command(c) => {
                last_point = c.tracked_point;
                body.act(c.action);
            }
            other => panic!("segment ended early: {other:?}"),
        }
        seg.frame(seq, body.view()).await;
    }
    assert_eq!(h.service.active_segments(), 1);
    drop(seg);
    let released = async {
        while h.service.active_segments() != 0 {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    };
    tokio::time::timeout(Duration::from_secs(5), released)
        .await
        .expect("the segment is released when its client leaves");

    // A new stream starts from the current frame and the last tracked point. The
    // frame the dropped stream may not have answered was rendered after the body's
    // last action, so the point may have moved a little: the new segment starts
    // where it was last reported, which is what a client can know.
    let (outcome, _) = follow(&mut h.client, &mut body, last_point, 100).await;
    assert!(
        matches!(outcome, SegmentOutcome::Arrival { .. }),
        "the resumed segment arrives: {outcome:?}"
    );
    assert_eq!(h.service.active_segments(), 0);
}

#[tokio::test]
async fn streams_beyond_the_limit_are_refused() {
    let mut h = spawn_localnav(LocalNavConfig {
        max_segments: 1,
        ..LocalNavConfig::default()
    })
    .await;
    let (mut body, target) = scene(world(107), TargetKind::Floor, 7);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let view = body.view();
    let mut first =
        SegmentClient::open(&mut h.client, start(view.clone(), point, params(10))).await;
    assert!(matches!(
        reply(first.next().await.expect("ok")),
        Reply::Command(_)
    ));
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    tx.send(v1::SegmentRequest {
        msg: Some(v1::segment_request::Msg::Start(start(
            view,
            point,
            params(10),
        ))),
    })
    .await
    .expect("send");
    let err = h
        .client
        .segment(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .expect_err("second stream is refused");
    assert_eq!(err.code(), tonic::Code::ResourceExhausted);
    drop(first);
}

#[tokio::test]
async fn commands_that_change_nothing_end_the_segment_as_blocked() {
    let mut h = spawn_localnav(LocalNavConfig::default()).await;
    let (mut body, target) = scene(world(104), TargetKind::Floor, 4);
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let view = body.view();
    let (_, end) = against_a_wall(&mut h, view, point, 30).await;
    match end {
        SegmentOutcome::Failure {
            reason,
            actions,
            detail,
        } => {
            assert_eq!(reason, FailureReason::Blocked, "{detail}");
            assert_eq!(
                actions.len(),
                3,
                "ends after three still commands: {detail}"
            );
        }
        other => panic!("expected BLOCKED, got {other:?}"),
    }
}
