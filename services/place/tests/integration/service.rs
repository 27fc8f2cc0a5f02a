//! The Place service over gRPC: the happy paths of BuildVisit, Associate and
//! MatchView on simulator renders, and every kind of bad input refused with
//! InvalidArgument naming the field.

use crate::common;

use common::*;
use navi_proto::v1;
use navi_world::Pose;
use tonic::Code;

fn candidate(id: &str, visit: &v1::VisitDescriptor) -> v1::AnchorCandidate {
    v1::AnchorCandidate {
        anchor_id: id.into(),
        canonical: Some(visit.clone()),
    }
}

#[tokio::test]
async fn revisit_is_same_with_the_right_shift_and_a_far_place_is_new() {
    let mut h = spawn_default().await;
    let w = world(0);
    let (a, b) = two_places(&w, 4.0);
    let anchor = h
        .client
        .build_visit(build_request(scan(&w, a[0], a[1], 0.0)))
        .await
        .expect("build")
        .into_inner();
    assert!(!anchor.cache_hit, "no cache configured");
    let anchor = anchor.visit.expect("visit");
    assert_eq!(anchor.views.len(), 6);
    assert_eq!(anchor.backend, "bow-orb");
    // Back at the same spot, 0.3 m off, the scan starting 120 degrees further left:
    // its view i looks where the anchor's view i + 2 looked.
    let again = h
        .client
        .build_visit(build_request(scan(&w, a[0] + 0.3, a[1], 120.0)))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    let far = h
        .client
        .build_visit(build_request(scan(&w, b[0], b[1], 30.0)))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    let resp = h
        .client
        .associate(v1::AssociateRequest {
            visit: Some(again.clone()),
            candidates: vec![candidate("far", &far), candidate("home", &anchor)],
        })
        .await
        .expect("associate")
        .into_inner();
    match resp.decision {
        Some(v1::associate_response::Decision::Same(s)) => {
            assert_eq!(s.anchor_id, "home");
            assert_eq!(s.view_shift, 2);
        }
        other => panic!("expected same, got {other:?} ({:?})", resp.evidence),
    }
    assert_eq!(resp.evidence.len(), 2);
    assert_eq!(resp.evidence[0].anchor_id, "home");
    assert!(resp.evidence[0].inliers > resp.evidence[1].inliers);

    let resp = h
        .client
        .associate(v1::AssociateRequest {
            visit: Some(far),
            candidates: vec![candidate("home", &anchor)],
        })
        .await
        .expect("associate")
        .into_inner();
    assert!(
        !matches!(
            resp.decision,
            Some(v1::associate_response::Decision::Same(_))
        ),
        "{resp:?}"
    );
}

#[tokio::test]
async fn match_view_maps_the_target_and_says_when_nothing_matches() {
    let mut h = spawn_default().await;
    let w = world(1);
    let (a, b) = two_places(&w, 4.0);
    let kf0 = render(&w, &Pose::new(a[0], a[1], 0.0));
    let kf1 = render(&w, &Pose::new(b[0], b[1], 1.0));
    // Turned 10 degrees to the left: the scene moves right by f * tan(10 deg).
    let current = render(&w, &Pose::new(a[0], a[1], 10f32.to_radians()));
    let expected_dx = 112.0 * 10f32.to_radians().tan();
    let req = v1::MatchViewRequest {
        current: Some(current),
        keyframes: vec![
            v1::Keyframe {
                index: 7,
                image: Some(kf1.clone()),
                target_point: None,
            },
            v1::Keyframe {
                index: 3,
                image: Some(kf0),
                target_point: Some(v1::Point2 {
                    x_px: 112.0,
                    y_px: 150.0,
                }),
            },
        ],
    };
    let resp = h.client.match_view(req).await.expect("match").into_inner();
    match resp.result {
        Some(v1::match_view_response::Result::Matched(m)) => {
            assert_eq!(m.keyframe_index, 3);
            assert!(m.inliers >= 15, "{m:?}");
            let p = m.target_point.expect("target");
            assert!(
                (p.x_px - (112.0 + expected_dx)).abs() < 8.0 && (p.y_px - 150.0).abs() < 10.0,
                "{p:?}, expected x near {}",
                112.0 + expected_dx
            );
        }
        other => panic!("expected a match, got {other:?}"),
    }
    // Only an unrelated keyframe: an explicit "no reliable correspondence".
    let req = v1::MatchViewRequest {
        current: Some(render(&w, &Pose::new(a[0], a[1], 0.0))),
        keyframes: vec![v1::Keyframe {
            index: 0,
            image: Some(kf1),
            target_point: None,
        }],
    };
    let resp = h.client.match_view(req).await.expect("match").into_inner();
    assert!(
        matches!(resp.result, Some(v1::match_view_response::Result::None(_))),
        "{resp:?}"
    );
}

fn field_of(status: &tonic::Status) -> String {
    navi_service::error::detail_of(status)
        .map(|d| d.field)
        .unwrap_or_default()
}

#[tokio::test]
async fn bad_input_is_invalid_argument_naming_the_field() {
    let mut h = spawn_default().await;
    let w = world(0);
    let good = scan(&w, 3.0, 3.0, 0.0);
    let visit = h
        .client
        .build_visit(build_request(scan(&w, 3.0, 3.0, 0.0)))
        .await
        .map(|r| r.into_inner().visit.expect("visit"));
    // The test world may put (3, 3) anywhere: any render is a valid scan.
    let visit = visit.expect("build");

    let mut five = good.clone();
    five.views.pop();
    let mut corrupt = good.clone();
    if let Some(img) = corrupt.views[2].image.as_mut() {
        img.encoding = v1::ImageEncoding::Png as i32;
        img.data = b"not a png at all".to_vec();
    }
    let mut truncated = good.clone();
    if let Some(img) = truncated.views[1].image.as_mut() {
        img.data.truncate(100);
    }
    let mut oversized = good.clone();
    if let Some(img) = oversized.views[0].image.as_mut() {
        img.width = 5000;
        img.height = 5000;
    }
    let builds: Vec<(v1::BuildVisitRequest, &str)> = vec![
        (
            v1::BuildVisitRequest {
                scan: None,
                semantics: None,
            },
            "scan",
        ),
        (build_request(five), "scan"),
        (build_request(corrupt), "scan.views[2].image"),
        (build_request(truncated), "scan"),
        (build_request(oversized), "scan"),
        (
            v1::BuildVisitRequest {
                scan: Some(good.clone()),
                semantics: Some(v1::SemanticSignature {
                    room_type: "kitchen".into(),
                    room_confidence: 7.0,
                    objects: vec![],
                    description: String::new(),
                }),
            },
            "semantics.room_confidence",
        ),
    ];
    for (req, field) in builds {
        let err = h.client.build_visit(req).await.expect_err(field);
        assert_eq!(err.code(), Code::InvalidArgument, "{field}: {err:?}");
        assert!(
            field_of(&err).starts_with(field),
            "{field} vs {:?}",
            field_of(&err)
        );
    }

    let mut bad_global = visit.clone();
    bad_global.views[1].global_f32.truncate(7);
    let mut nan_global = visit.clone();
    nan_global.views[0].global_f32[0..4].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut mismatched = visit.clone();
    mismatched.views[3].orb_descriptors.truncate(32);
    let mut four_views = visit.clone();
    four_views.views.truncate(4);
    let mut other_backend = visit.clone();
    other_backend.backend = "onnx:cosplace".into();
    let assoc: Vec<(v1::AssociateRequest, &str)> = vec![
        (
            v1::AssociateRequest {
                visit: Some(visit.clone()),
                candidates: vec![],
            },
            "candidates",
        ),
        (
            v1::AssociateRequest {
                visit: None,
                candidates: vec![candidate("a", &visit)],
            },
            "visit",
        ),
        (
            v1::AssociateRequest {
                visit: Some(bad_global),
                candidates: vec![candidate("a", &visit)],
            },
            "visit.views[1].global_f32",
        ),
        (
            v1::AssociateRequest {
                visit: Some(nan_global),
                candidates: vec![candidate("a", &visit)],
            },
            "visit.views[0].global_f32",
        ),
        (
            v1::AssociateRequest {
                visit: Some(visit.clone()),
                candidates: vec![candidate("a", &mismatched)],
            },
            "candidates[0].canonical.views[3]",
        ),
        (
            v1::AssociateRequest {
                visit: Some(four_views),
                candidates: vec![candidate("a", &visit)],
            },
            "visit.views",
        ),
        (
            v1::AssociateRequest {
                visit: Some(visit.clone()),
                candidates: vec![candidate("a", &other_backend)],
            },
            "candidates[0].canonical",
        ),
        (
            v1::AssociateRequest {
                visit: Some(visit.clone()),
                candidates: vec![candidate("a", &visit), candidate("a", &visit)],
            },
            "candidates[1].anchor_id",
        ),
        (
            v1::AssociateRequest {
                visit: Some(visit.clone()),
                candidates: vec![candidate("", &visit)],
            },
            "candidates[0].anchor_id",
        ),
    ];
    for (req, field) in assoc {
        let err = h.client.associate(req).await.expect_err(field);
        assert_eq!(err.code(), Code::InvalidArgument, "{field}: {err:?}");
        assert!(
            field_of(&err).starts_with(field),
            "{field} vs {:?}",
            field_of(&err)
        );
    }

    let img = good.views[0].image.clone();
    let matches: Vec<(v1::MatchViewRequest, &str)> = vec![
        (
            v1::MatchViewRequest {
                current: img.clone(),
                keyframes: vec![],
            },
            "keyframes",
        ),
        (
            v1::MatchViewRequest {
                current: None,
                keyframes: vec![v1::Keyframe {
                    index: 0,
                    image: img.clone(),
                    target_point: None,
                }],
            },
            "current",
        ),
        (
            v1::MatchViewRequest {
                current: img.clone(),
                keyframes: vec![v1::Keyframe {
                    index: 0,
                    image: img.clone(),
                    target_point: Some(v1::Point2 {
                        x_px: -1.0,
                        y_px: 10.0,
                    }),
                }],
            },
            "keyframes[0].target_point",
        ),
        (
            v1::MatchViewRequest {
                current: img.clone(),
                keyframes: (0..65)
                    .map(|i| v1::Keyframe {
                        index: i,
                        image: Some(v1::Image {
                            encoding: v1::ImageEncoding::RawRgb8 as i32,
                            width: 16,
                            height: 16,
                            data: vec![0; 16 * 16 * 3],
                        }),
                        target_point: None,
                    })
                    .collect(),
            },
            "keyframes",
        ),
    ];
    for (req, field) in matches {
        let err = h.client.match_view(req).await.expect_err(field);
        assert_eq!(err.code(), Code::InvalidArgument, "{field}: {err:?}");
        assert!(
            field_of(&err).starts_with(field),
            "{field} vs {:?}",
            field_of(&err)
        );
    }
}

fn raw_image(width: u32, height: u32) -> v1::Image {
    // A checkerboard, so that a frame at the minimum size has texture for ORB.
    let data = (0..width * height)
        .flat_map(|i| {
            let (x, y) = (i % width, i / width);
            let v = if (x / 4 + y / 4) % 2 == 0 { 30 } else { 220 };
            [v, v, v]
        })
        .collect();
    v1::Image {
        encoding: v1::ImageEncoding::RawRgb8 as i32,
        width,
        height,
        data,
    }
}

/// Issue 18: a 1x1 view was an OpenCV assertion, answered INTERNAL with OpenCV's
/// text. Tiny frames are the client's fault, and a frame at the minimum size is
/// served (or refused as the client's fault), never INTERNAL.
#[tokio::test]
async fn a_1x1_image_is_invalid_argument_and_the_minimum_size_is_served() {
    let mut h = spawn_default().await;
    let w = world(0);
    let mut tiny = scan(&w, 3.0, 3.0, 0.0);
    tiny.views[3].image = Some(raw_image(1, 1));
    let err = h
        .client
        .build_visit(build_request(tiny))
        .await
        .expect_err("1x1 view");
    assert_eq!(err.code(), Code::InvalidArgument, "{err:?}");
    assert_eq!(field_of(&err), "scan.views[3].image");
    assert!(
        err.message().contains("smaller than the 16x16 minimum"),
        "{}",
        err.message()
    );

    let req = v1::MatchViewRequest {
        current: Some(raw_image(1, 1)),
        keyframes: vec![v1::Keyframe {
            index: 0,
            image: Some(raw_image(64, 48)),
            target_point: None,
        }],
    };
    let err = h.client.match_view(req).await.expect_err("1x1 current");
    assert_eq!(err.code(), Code::InvalidArgument, "{err:?}");
    assert_eq!(field_of(&err), "current");

    let side = navi_vision::MIN_SIDE_PX;
    let smallest = v1::Scan {
        views: (0..6)
            .map(|i| v1::View {
                image: Some(raw_image(side, side)),
                yaw_in_scan_deg: 60.0 * f64::from(i),
            })
            .collect(),
    };
    match h.client.build_visit(build_request(smallest)).await {
        Ok(_) => {}
        Err(e) => assert_eq!(e.code(), Code::InvalidArgument, "{e:?}"),
    }
    let req = v1::MatchViewRequest {
        current: Some(raw_image(side, side)),
        keyframes: vec![v1::Keyframe {
            index: 0,
            image: Some(raw_image(side, side)),
            target_point: None,
        }],
    };
    match h.client.match_view(req).await {
        Ok(_) => {}
        Err(e) => assert_eq!(e.code(), Code::InvalidArgument, "{e:?}"),
    }
}
