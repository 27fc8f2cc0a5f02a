//! The three RPCs over gRPC with tiny stand-in models: exact answers from the
//! hand-set colour model, structure from the random-weight one, six views in one
//! batch, and every refusal with its field and machine code.

use crate::common;

use common::*;
use navi_perception::{PerceptionConfig, Registry};
use navi_proto::v1;
use navi_service::error::detail_of;
use std::sync::Arc;

fn detect(images: Vec<v1::Image>, phrases: &[&str]) -> v1::DetectRequest {
    v1::DetectRequest {
        images,
        phrases: phrases.iter().map(|s| s.to_string()).collect(),
        backend: String::new(),
        min_score: 0.0,
    }
}

#[tokio::test]
async fn detect_returns_instances_with_original_pixel_boxes_and_reports_unmapped() {
    let mut h = spawn_model(&colour_model()).await;
    // A door at [40,100) x [60,120), a plant at [140,200) x [20,60), on black.
    let data = canvas(
        224,
        224,
        BLACK,
        &[([40, 60, 100, 120], RED), ([140, 20, 200, 60], GREEN)],
    );
    let resp = h
        .client
        .detect(detect(
            vec![png(224, 224, data)],
            &[
                "the wooden door",
                "green plant",
                "the couch",
                "the kitchen",
                "a treadmill",
            ],
        ))
        .await
        .expect("detect")
        .into_inner();
    assert_eq!(resp.results.len(), 1);
    assert_eq!(resp.unmapped_phrases, vec!["the kitchen", "a treadmill"]);
    let dets = &resp.results[0].detections;
    assert_eq!(dets.len(), 2, "{dets:?}");
    let door = dets.iter().find(|d| d.label == "door").expect("door");
    assert_eq!(door.phrase, "the wooden door");
    let b = door.r#box.expect("box");
    assert_eq!(
        (b.x_min, b.y_min, b.x_max, b.y_max),
        (40.0, 60.0, 100.0, 120.0)
    );
    let m = door.mask.as_ref().expect("mask");
    assert_eq!((m.width, m.height), (224, 224));
    assert_eq!(mask_count(m), 60 * 60);
    assert!(mask_get(m, 40, 60) && mask_get(m, 99, 119) && !mask_get(m, 100, 60));
    assert!(door.score > 0.9 && door.score <= 1.0, "{}", door.score);
    let plant = dets.iter().find(|d| d.label == "plant").expect("plant");
    assert_eq!(plant.phrase, "green plant");
    let b = plant.r#box.expect("box");
    assert_eq!(
        (b.x_min, b.y_min, b.x_max, b.y_max),
        (140.0, 20.0, 200.0, 60.0)
    );

    // min_score above every instance's score removes them all, nothing else changes.
    let mut req = detect(
        vec![png(
            224,
            224,
            canvas(224, 224, BLACK, &[([0, 0, 50, 50], RED)]),
        )],
        &["door"],
    );
    req.min_score = 1.0;
    let resp = h.client.detect(req).await.expect("detect").into_inner();
    assert!(resp.results[0].detections.is_empty());
}

#[tokio::test]
async fn two_separate_regions_are_two_instances_and_specks_are_dropped() {
    let mut h = spawn_model(&colour_model()).await;
    let data = canvas(
        224,
        224,
        BLACK,
        &[
            ([10, 10, 60, 200], RED),
            ([150, 10, 200, 200], RED),
            // 4x4 = 16 px < 0.2 % of 224x224 (100 px): not an instance.
            ([100, 100, 104, 104], RED),
        ],
    );
    let resp = h
        .client
        .detect(detect(vec![raw(224, 224, data)], &["doorways"]))
        .await
        .expect("detect")
        .into_inner();
    let dets = &resp.results[0].detections;
    assert_eq!(dets.len(), 2, "{dets:?}");
    for d in dets {
        assert_eq!(d.label, "door");
        assert_eq!(mask_count(d.mask.as_ref().expect("mask")), 50 * 190);
    }
}

#[tokio::test]
async fn six_views_in_one_batch_answer_in_order_at_any_size() {
    let mut h = spawn_model(&colour_model()).await;
    // View i has its door at x in [20 i, 20 i + 40); the last one is 160x120.
    let mut images = Vec::new();
    for i in 0..5u32 {
        images.push(raw(
            224,
            224,
            canvas(224, 224, BLACK, &[([20 * i, 50, 20 * i + 40, 150], RED)]),
        ));
    }
    images.push(raw(
        160,
        120,
        canvas(160, 120, BLACK, &[([40, 30, 80, 90], RED)]),
    ));
    let resp = h
        .client
        .detect(detect(images.clone(), &["archway"]))
        .await
        .expect("detect")
        .into_inner();
    assert_eq!(resp.results.len(), 6);
    for (i, r) in resp.results.iter().enumerate() {
        assert_eq!(r.detections.len(), 1, "view {i}");
        let d = &r.detections[0];
        let b = d.r#box.expect("box");
        let m = d.mask.as_ref().expect("mask");
        if i < 5 {
            assert_eq!(
                (b.x_min, b.x_max),
                (20.0 * i as f32, 20.0 * i as f32 + 40.0)
            );
            assert_eq!((m.width, m.height), (224, 224));
        } else {
            // 160x120 is area-resized to 112x112 and back: edges within a pixel.
            assert!(
                (b.x_min - 40.0).abs() <= 1.0 && (b.x_max - 80.0).abs() <= 1.0,
                "{b:?}"
            );
            assert!(
                (b.y_min - 30.0).abs() <= 1.0 && (b.y_max - 90.0).abs() <= 1.0,
                "{b:?}"
            );
            assert_eq!((m.width, m.height), (160, 120));
        }
    }
    // A seventh image is over the bound.
    images.push(images[0].clone());
    let err = h
        .client
        .detect(detect(images, &["door"]))
        .await
        .expect_err("seven images");
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    let d = detail_of(&err).expect("detail");
    assert_eq!(
        (d.code.as_str(), d.field.as_str()),
        ("payload_too_large", "images")
    );
}

#[tokio::test]
async fn floor_mask_and_scene_labels() {
    let mut h = spawn_model(&colour_model()).await;
    // Blue floor in the lower 64 rows, a red door, black walls.
    let data = canvas(
        224,
        224,
        BLACK,
        &[([0, 160, 224, 224], BLUE), ([80, 40, 140, 160], RED)],
    );
    let imgs = vec![raw(224, 224, data.clone()), png(224, 224, data)];
    let floor = h
        .client
        .floor_mask(v1::FloorMaskRequest {
            images: imgs.clone(),
        })
        .await
        .expect("floor mask")
        .into_inner();
    assert_eq!(floor.masks.len(), 2);
    for m in &floor.masks {
        assert_eq!((m.width, m.height), (224, 224));
        assert_eq!(mask_count(m), 224 * 64);
        assert!(mask_get(m, 0, 160) && mask_get(m, 223, 223) && !mask_get(m, 0, 159));
    }
    let labels = h
        .client
        .scene_labels(v1::SceneLabelsRequest { images: imgs })
        .await
        .expect("scene labels")
        .into_inner();
    assert_eq!(labels.labels.len(), 2);
    for l in &labels.labels {
        assert_eq!(l.room_types.len(), 12);
        let sum: f32 = l.room_types.iter().map(|r| r.score).sum();
        assert!((sum - 1.0).abs() < 1e-4, "{sum}");
        assert!(l.room_types.windows(2).all(|w| w[0].score >= w[1].score));
        // Mean colour: more blue (64 rows) than red (60 x 120 px) -> bedroom first.
        assert_eq!(l.room_types[0].label, "bedroom");
        // Objects exclude floor, wall, ceiling and void.
        assert_eq!(l.objects.len(), 1, "{:?}", l.objects);
        let door = &l.objects[0];
        assert_eq!(door.label, "door");
        let want = (60.0 * 120.0) / (224.0 * 224.0);
        assert!(
            (door.area_fraction - want).abs() < 1e-6,
            "{}",
            door.area_fraction
        );
        assert!(door.score > 0.9);
    }
}

#[tokio::test]
async fn random_weight_model_runs_through_every_rpc_on_simulator_views() {
    let mut h = spawn_model(&random_model(7)).await;
    let world = navi_sim::benchmark::build_world(&navi_sim::benchmark::scene_id(
        navi_sim::benchmark::Split::ValUnseen,
        2026,
        0,
    ))
    .expect("world");
    let views =
        navi_world::sample_labelled_views(&world, 6, 3, &navi_world::RenderConfig::default())
            .expect("views");
    let images: Vec<v1::Image> = views
        .iter()
        .map(|v| raw(v.width as u32, v.height as u32, v.rgb.clone()))
        .collect();
    let phrases = [
        "the floor",
        "wall",
        "doorway",
        "the couch",
        "kitchen counter",
        "bed room",
    ];
    let resp = h
        .client
        .detect(detect(images.clone(), &phrases))
        .await
        .expect("detect")
        .into_inner();
    assert_eq!(resp.results.len(), 6);
    assert_eq!(resp.unmapped_phrases, vec!["bed room"]);
    let allowed = [
        ("the floor", "floor"),
        ("wall", "wall"),
        ("doorway", "door"),
        ("the couch", "sofa"),
        ("kitchen counter", "counter"),
    ];
    let mut total = 0;
    for r in &resp.results {
        for d in &r.detections {
            total += 1;
            assert!(
                allowed.contains(&(d.phrase.as_str(), d.label.as_str())),
                "{d:?}"
            );
            assert!((0.0..=1.0).contains(&d.score));
            let b = d.r#box.expect("box");
            assert!(b.x_min >= 0.0 && b.x_max <= 224.0 && b.x_min < b.x_max);
            assert!(b.y_min >= 0.0 && b.y_max <= 224.0 && b.y_min < b.y_max);
            let m = d.mask.as_ref().expect("mask");
            assert_eq!(m.bits.len(), 224 * 224 / 8);
            assert!(mask_count(m) >= 100);
        }
    }
    assert!(total > 0, "random logits still produce some regions");
    let floor = h
        .client
        .floor_mask(v1::FloorMaskRequest {
            images: images.clone(),
        })
        .await
        .expect("floor")
        .into_inner();
    assert_eq!(floor.masks.len(), 6);
    let labels = h
        .client
        .scene_labels(v1::SceneLabelsRequest { images })
        .await
        .expect("labels")
        .into_inner();
    assert_eq!(labels.labels.len(), 6);
    for l in &labels.labels {
        assert_eq!(l.room_types.len(), 12);
        let total: f32 = l.objects.iter().map(|o| o.area_fraction).sum();
        assert!(total <= 1.0 + 1e-5);
    }
}

fn code_and_field(s: &tonic::Status) -> (String, String) {
    let d = detail_of(s).expect("error detail");
    (d.code, d.field)
}

#[tokio::test]
async fn bad_images_and_requests_are_refused_with_clear_errors() {
    let cfg = PerceptionConfig {
        max_phrases: 4,
        image_limits: navi_domain::ImageLimits {
            max_width: 2048,
            max_height: 2048,
            max_bytes: 64 * 1024,
        },
        ..PerceptionConfig::default()
    };
    let mut r = Registry::new("navi-seg");
    r.register(Arc::new(backend(&colour_model())))
        .expect("register");
    let mut h = spawn_with(cfg.clone(), r).await;
    let good = raw(32, 32, vec![0; 32 * 32 * 3]);
    let real_png = png(32, 32, vec![7; 32 * 32 * 3]);
    let mut truncated = real_png.clone();
    truncated.data.truncate(truncated.data.len() / 2);
    let mut wrong_size = real_png.clone();
    wrong_size.width = 33;
    let cases: Vec<(&str, v1::Image, &str, &str)> = vec![
        (
            "corrupt png",
            v1::Image {
                encoding: v1::ImageEncoding::Png as i32,
                width: 32,
                height: 32,
                data: b"\x89PNG\r\n\x1a\nnot really a png".to_vec(),
            },
            "invalid_argument",
            "cannot decode",
        ),
        (
            "corrupt jpeg",
            v1::Image {
                encoding: v1::ImageEncoding::Jpeg as i32,
                width: 32,
                height: 32,
                data: vec![0xFF, 0xD8, 0xFF, 0x00, 1, 2, 3],
            },
            "invalid_argument",
            "cannot decode",
        ),
        ("truncated png", truncated, "invalid_argument", "decode"),
        (
            "declared size differs",
            wrong_size,
            "invalid_argument",
            "decodes to 32x32",
        ),
        (
            // Issue 18: tiny frames are the client's fault, refused before any resize.
            "1x1",
            raw(1, 1, vec![0; 3]),
            "invalid_argument",
            "smaller than the 16x16 minimum",
        ),
        (
            "zero-sized",
            v1::Image {
                encoding: v1::ImageEncoding::RawRgb8 as i32,
                width: 0,
                height: 32,
                data: vec![],
            },
            "invalid_argument",
            "zero width or height",
        ),
        (
            "oversized",
            v1::Image {
                encoding: v1::ImageEncoding::Png as i32,
                width: cfg.image_limits.max_width + 1,
                height: 16,
                data: vec![0; 64],
            },
            "payload_too_large",
            "larger than",
        ),
        (
            "payload over the byte bound",
            v1::Image {
                encoding: v1::ImageEncoding::Jpeg as i32,
                width: 64,
                height: 64,
                data: vec![0; cfg.image_limits.max_bytes + 1],
            },
            "payload_too_large",
            "byte limit",
        ),
        (
            "raw size mismatch",
            v1::Image {
                encoding: v1::ImageEncoding::RawRgb8 as i32,
                width: 32,
                height: 32,
                data: vec![0; 100],
            },
            "invalid_argument",
            "needs 3072 bytes",
        ),
        (
            "no encoding",
            v1::Image {
                encoding: 0,
                width: 32,
                height: 32,
                data: vec![0; 3072],
            },
            "invalid_argument",
            "encoding",
        ),
    ];
    for (what, img, code, text) in cases {
        // Refused by every RPC, naming the image (the second one: the good one passes).
        let images = vec![good.clone(), img];
        let errs = [
            h.client
                .detect(detect(images.clone(), &["door"]))
                .await
                .expect_err(what),
            h.client
                .floor_mask(v1::FloorMaskRequest {
                    images: images.clone(),
                })
                .await
                .expect_err(what),
            h.client
                .scene_labels(v1::SceneLabelsRequest { images })
                .await
                .expect_err(what),
        ];
        for e in errs {
            assert_eq!(e.code(), tonic::Code::InvalidArgument, "{what}: {e:?}");
            assert_eq!(
                code_and_field(&e),
                (code.to_string(), "images[1]".to_string()),
                "{what}"
            );
            assert!(e.message().contains(text), "{what}: {}", e.message());
        }
    }

    let requests: Vec<(&str, v1::DetectRequest, &str, &str)> = vec![
        (
            "no images",
            detect(vec![], &["door"]),
            "invalid_argument",
            "images",
        ),
        (
            "no phrases",
            detect(vec![good.clone()], &[]),
            "invalid_argument",
            "phrases",
        ),
        (
            "too many phrases",
            detect(vec![good.clone()], &["a", "b", "c", "d", "e"]),
            "payload_too_large",
            "phrases",
        ),
        (
            "empty phrase",
            detect(vec![good.clone()], &["door", "  "]),
            "invalid_argument",
            "phrases[1]",
        ),
        (
            "long phrase",
            detect(vec![good.clone()], &[&"door ".repeat(100)]),
            "payload_too_large",
            "phrases[0]",
        ),
        (
            "unknown backend",
            v1::DetectRequest {
                backend: "yolo".into(),
                ..detect(vec![good.clone()], &["door"])
            },
            "invalid_argument",
            "backend",
        ),
        (
            "min_score out of range",
            v1::DetectRequest {
                min_score: 1.5,
                ..detect(vec![good.clone()], &["door"])
            },
            "invalid_argument",
            "min_score",
        ),
    ];
    for (what, req, code, field) in requests {
        let e = h.client.detect(req).await.expect_err(what);
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{what}");
        assert_eq!(
            code_and_field(&e),
            (code.to_string(), field.to_string()),
            "{what}"
        );
    }
    let e = h
        .client
        .floor_mask(v1::FloorMaskRequest { images: vec![] })
        .await
        .expect_err("no images");
    assert_eq!(code_and_field(&e).1, "images");
    // The service still answers after all of that.
    h.client
        .detect(detect(vec![good], &["the door"]))
        .await
        .expect("still serving");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_calls_on_one_scan_share_one_inference() {
    let seg = Arc::new(backend(&colour_model()));
    let mut r = Registry::new("navi-seg");
    r.register(seg.clone()).expect("register");
    let h = spawn_with(PerceptionConfig::default(), r).await;
    let scan = |shift: u32| -> Vec<v1::Image> {
        (0..6)
            .map(|i| {
                raw(
                    224,
                    224,
                    canvas(
                        224,
                        224,
                        BLACK,
                        &[([10 * i + shift, 0, 10 * i + shift + 50, 100], RED)],
                    ),
                )
            })
            .collect()
    };
    let images = scan(0);
    let (mut a, mut b, mut c) = (h.client.clone(), h.client.clone(), h.client.clone());
    let before = seg.inference_runs();
    let (d, l, f) = tokio::join!(
        a.detect(detect(images.clone(), &["door"])),
        b.scene_labels(v1::SceneLabelsRequest {
            images: images.clone()
        }),
        c.floor_mask(v1::FloorMaskRequest {
            images: images.clone()
        }),
    );
    let (d, l, f) = (
        d.expect("detect").into_inner(),
        l.expect("labels").into_inner(),
        f.expect("floor").into_inner(),
    );
    assert_eq!(
        seg.inference_runs() - before,
        1,
        "one model run for three calls"
    );
    assert_eq!((d.results.len(), l.labels.len(), f.masks.len()), (6, 6, 6));
    for (i, r) in d.results.iter().enumerate() {
        let b = r.detections[0].r#box.expect("box");
        assert_eq!(b.x_min, 10.0 * i as f32, "shared answers stay per image");
    }
    // Other images are segmented anew, and give their own answer.
    let other = a
        .detect(detect(scan(4), &["door"]))
        .await
        .expect("detect")
        .into_inner();
    assert_eq!(seg.inference_runs() - before, 2);
    assert_eq!(
        other.results[1].detections[0].r#box.expect("box").x_min,
        14.0
    );
}
