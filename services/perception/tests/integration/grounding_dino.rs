//! The `grounding-dino` backend end to end through the service: tiny random-weight
//! GroundingDINO and SAM stand-ins with the official signatures (written here into a
//! temp dir with a small BERT vocabulary), configured through NAVI_PERCEPTION_*, run
//! by `run` over gRPC beside the default navi-seg backend.

use crate::common;

use common::*;
use navi_onnx_build::stand_ins::{
    GroundingDinoSpec, SamDecoderSpec, SamEncoderSpec, grounding_dino, sam_decoder, sam_encoder,
};
use navi_perception::PerceptionConfig;
use navi_proto::v1;
use navi_proto::v1::perception_client::PerceptionClient;
use navi_service::EnvSource;
use navi_service::error::detail_of;
use std::path::Path;

const VOCAB: &str = "[PAD]\n[UNK]\n[CLS]\n[SEP]\n[MASK]\n.\n?\n,\nthe\ndoor\nwooden\ngreen\nplant\n##s\nchair\ntable\nfloor\nstairs\nsofa\n";

/// Writes the stand-ins; returns the NAVI_PERCEPTION_* settings that select them.
fn files(dir: &Path, with_sam: bool) -> Vec<(String, String)> {
    let w = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).expect("write");
        p.display().to_string()
    };
    let mut vars = vec![
        (
            "NAVI_PERCEPTION_GDINO_MODEL".to_string(),
            w(
                "groundingdino.onnx",
                &grounding_dino(&GroundingDinoSpec::default()),
            ),
        ),
        (
            "NAVI_PERCEPTION_GDINO_VOCAB".to_string(),
            w("vocab.txt", VOCAB.as_bytes()),
        ),
    ];
    if with_sam {
        // Smaller than upstream's 1024 / 256 / 64 so the test stays fast.
        let enc = SamEncoderSpec {
            image_size: 256,
            embed_dim: 16,
            patch: 16,
            ..SamEncoderSpec::default()
        };
        let dec = SamDecoderSpec {
            embed_dim: 16,
            grid: 16,
            image_size: 256,
            ..SamDecoderSpec::default()
        };
        vars.push((
            "NAVI_PERCEPTION_SAM_ENCODER".into(),
            w("sam_encoder.onnx", &sam_encoder(&enc)),
        ));
        vars.push((
            "NAVI_PERCEPTION_SAM_DECODER".into(),
            w("sam_decoder.onnx", &sam_decoder(&dec)),
        ));
    }
    vars
}

struct Server {
    client: PerceptionClient<tonic::transport::Channel>,
    _stop: tokio::sync::oneshot::Sender<()>,
}

/// The service as the binary starts it: config from variables, then `run`.
async fn start(test: &str, with_sam: bool, extra: &[(&str, &str)]) -> Server {
    let seg_dir = model_dir(test, &colour_model(), &card());
    let mut vars = files(&seg_dir, with_sam);
    vars.push((
        "NAVI_PERCEPTION_MODEL_DIR".into(),
        seg_dir.display().to_string(),
    ));
    vars.push(("NAVI_PERCEPTION_LISTEN".into(), "127.0.0.1:0".into()));
    for (k, v) in extra {
        vars.push((k.to_string(), v.to_string()));
    }
    let cfg = PerceptionConfig::from_source(&EnvSource::from_pairs(vars)).expect("config");
    assert!(cfg.grounding_dino.is_some());
    let listener = navi_service::runner::bind(&cfg.server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_perception::run(cfg, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("perception runs");
    });
    let mut last = None;
    for _ in 0..200 {
        match navi_service::runner::endpoint(&addr)
            .expect("endpoint")
            .connect()
            .await
        {
            Ok(ch) => {
                return Server {
                    client: PerceptionClient::new(ch)
                        .max_decoding_message_size(64 << 20)
                        .max_encoding_message_size(64 << 20),
                    _stop: tx,
                };
            }
            Err(e) => last = Some(e),
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    panic!("perception did not come up: {last:?}");
}

fn views() -> Vec<v1::Image> {
    let world = navi_sim::benchmark::build_world(&navi_sim::benchmark::scene_id(
        navi_sim::benchmark::Split::ValUnseen,
        2026,
        1,
    ))
    .expect("world");
    navi_world::sample_labelled_views(&world, 6, 5, &navi_world::RenderConfig::default())
        .expect("views")
        .iter()
        .map(|v| raw(v.width as u32, v.height as u32, v.rgb.clone()))
        .collect()
}

fn request(images: Vec<v1::Image>, phrases: &[&str], backend: &str) -> v1::DetectRequest {
    v1::DetectRequest {
        images,
        phrases: phrases.iter().map(|s| s.to_string()).collect(),
        backend: backend.into(),
        min_score: 0.0,
    }
}

/// Set pixels of `m` outside `b` grown by `margin` pixels.
fn outside(m: &v1::Mask, b: &v1::BoxPx, margin: f32) -> usize {
    let mut n = 0;
    for y in 0..m.height {
        for x in 0..m.width {
            let (cx, cy) = (x as f32 + 0.5, y as f32 + 0.5);
            let inside = cx >= b.x_min - margin
                && cx <= b.x_max + margin
                && cy >= b.y_min - margin
                && cy <= b.y_max + margin;
            if !inside && mask_get(m, x, y) {
                n += 1;
            }
        }
    }
    n
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grounding_dino_with_sam_detects_through_the_service() {
    let mut s = start("gdino-sam", true, &[]).await;
    let images = views();
    let phrases = ["door", "green plants", "the wooden table"];
    let resp = s
        .client
        .detect(request(images.clone(), &phrases, "grounding-dino"))
        .await
        .expect("detect")
        .into_inner();
    assert_eq!(resp.results.len(), 6);
    assert!(
        resp.unmapped_phrases.is_empty(),
        "open vocabulary maps everything"
    );
    let mut n = 0;
    for r in &resp.results {
        for d in &r.detections {
            n += 1;
            assert!(phrases.contains(&d.phrase.as_str()), "{d:?}");
            assert_eq!(d.label, d.phrase);
            assert!(
                d.score > 0.35 && d.score <= 1.0,
                "above the box threshold: {}",
                d.score
            );
            let b = d.r#box.expect("box");
            assert!(
                b.x_min >= 0.0 && b.x_max <= 224.0 && b.x_min < b.x_max,
                "{b:?}"
            );
            let m = d.mask.as_ref().expect("mask");
            assert_eq!((m.width, m.height), (224, 224));
            // The SAM stand-in's chosen mask (best predicted IoU) follows the box.
            assert!(mask_count(m) > 0);
            assert_eq!(outside(m, &b, 3.0), 0, "mask leaves its box: {b:?}");
        }
    }
    assert!(n > 0, "the stand-in detects something");
    // A higher min_score keeps a subset.
    let mut strict = request(images.clone(), &phrases, "grounding-dino");
    strict.min_score = 0.9;
    let strict = s.client.detect(strict).await.expect("detect").into_inner();
    for r in &strict.results {
        assert!(r.detections.iter().all(|d| d.score >= 0.9));
    }
    // The default backend is still navi-seg, with its lexicon.
    let seg = s
        .client
        .detect(request(
            images.clone(),
            &["the wooden door", "treadmill"],
            "",
        ))
        .await
        .expect("navi-seg detect")
        .into_inner();
    assert_eq!(seg.unmapped_phrases, vec!["treadmill"]);
    assert!(
        seg.results
            .iter()
            .flat_map(|r| &r.detections)
            .all(|d| d.label == "door")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grounding_dino_alone_gives_box_masks_and_no_scene_labels() {
    let mut s = start(
        "gdino-only",
        false,
        &[("NAVI_PERCEPTION_DEFAULT_BACKEND", "grounding-dino")],
    )
    .await;
    let images = views();
    let resp = s
        .client
        .detect(request(images.clone(), &["door", "floor"], ""))
        .await
        .expect("detect")
        .into_inner();
    let mut n = 0;
    for r in &resp.results {
        for d in &r.detections {
            n += 1;
            let b = d.r#box.expect("box");
            let m = d.mask.as_ref().expect("mask");
            // Without SAM the mask is the box: every pixel centre inside, none outside.
            assert_eq!(outside(m, &b, 0.0), 0);
            let w = ((b.x_max - 0.5).ceil() - (b.x_min - 0.5).ceil()) as usize;
            let h = ((b.y_max - 0.5).ceil() - (b.y_min - 0.5).ceil()) as usize;
            assert_eq!(mask_count(m), w * h, "{b:?}");
        }
    }
    assert!(n > 0);
    let floor = s
        .client
        .floor_mask(v1::FloorMaskRequest {
            images: images.clone(),
        })
        .await
        .expect("floor mask from floor detections")
        .into_inner();
    assert_eq!(floor.masks.len(), 6);
    let e = s
        .client
        .scene_labels(v1::SceneLabelsRequest { images })
        .await
        .expect_err("no room head");
    assert_eq!(e.code(), tonic::Code::FailedPrecondition);
    assert_eq!(
        detail_of(&e).expect("detail").code,
        "unsupported_by_backend"
    );
}

#[test]
fn bad_grounding_dino_files_fail_at_start_naming_the_file() {
    let dir = model_dir("gdino-bad", &colour_model(), &card());
    let bogus = dir.join("not-a-model.onnx");
    std::fs::write(&bogus, b"definitely not onnx").expect("write");
    let vocab = dir.join("vocab.txt");
    std::fs::write(&vocab, VOCAB).expect("write");
    let cfg = PerceptionConfig::from_source(&EnvSource::from_pairs([
        ("NAVI_PERCEPTION_MODEL_DIR", dir.display().to_string()),
        ("NAVI_PERCEPTION_GDINO_MODEL", bogus.display().to_string()),
        ("NAVI_PERCEPTION_GDINO_VOCAB", vocab.display().to_string()),
    ]))
    .expect("config");
    let err = navi_perception::PerceptionService::new(cfg)
        .err()
        .expect("bogus model refused");
    assert!(err.to_string().contains("not-a-model.onnx"), "{err}");
}
