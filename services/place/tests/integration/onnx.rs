//! The ONNX backend of `PlaceDescriptor` on a tiny random-weight model generated
//! here: the output is exactly the model's (flatten . W, L2-normalised), and the
//! service runs BuildVisit and Associate with it.

use crate::common;

use common::*;
use navi_domain::RgbImage;
use navi_onnx_build::{Attr, Dim, ElemType, GraphBuilder};
use navi_place::descriptor::ViewInput;
use navi_place::features::LocalFeatures;
use navi_place::{OnnxDescriptor, PlaceConfig, PlaceDescriptor, PlaceService};
use navi_proto::v1;
use navi_world::Pose;
use std::sync::Arc;

const SIDE: usize = 16;
const DIMS: usize = 8;

fn tiny_model(weights: &[f32]) -> Vec<u8> {
    GraphBuilder::new("tiny_vpr", 17)
        .input(
            "image",
            ElemType::F32,
            &[
                1.into(),
                3.into(),
                (SIDE as i64).into(),
                (SIDE as i64).into(),
            ],
        )
        .weights_f32(
            "w",
            &[(3 * SIDE * SIDE) as i64, DIMS as i64],
            weights.to_vec(),
        )
        .node("Flatten", &["image"], &["flat"], &[("axis", Attr::Int(1))])
        .node("MatMul", &["flat", "w"], &["descriptor"], &[])
        .output(
            "descriptor",
            ElemType::F32,
            &[Dim::Fixed(1), (DIMS as i64).into()],
        )
        .build()
}

fn rgb(img: &v1::Image) -> RgbImage {
    RgbImage::new(img.width, img.height, img.data.clone()).expect("rgb")
}

/// What the model should output, computed by hand.
fn expected(img: &RgbImage, w: &[f32]) -> Vec<f32> {
    let mean = [0.485f32, 0.456, 0.406];
    let std = [0.229f32, 0.224, 0.225];
    let (sw, sh) = (img.width as usize, img.height as usize);
    let mut x = vec![0f32; 3 * SIDE * SIDE];
    for y in 0..SIDE {
        for xx in 0..SIDE {
            let (sx, sy) = (xx * sw / SIDE, y * sh / SIDE);
            for c in 0..3 {
                let v = img.data[(sy * sw + sx) * 3 + c] as f32 / 255.0;
                x[c * SIDE * SIDE + y * SIDE + xx] = (v - mean[c]) / std[c];
            }
        }
    }
    let mut out: Vec<f32> = (0..DIMS)
        .map(|d| (0..x.len()).map(|i| x[i] * w[i * DIMS + d]).sum())
        .collect();
    let n = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    out.iter_mut().for_each(|v| *v /= n);
    out
}

#[test]
fn onnx_descriptor_computes_the_model_exactly() {
    let w = navi_onnx_build::random_weights(3 * SIDE * SIDE * DIMS, 42, 0.1);
    let model = tiny_model(&w);
    let d = OnnxDescriptor::from_memory(&model, "tiny", SIDE as u32, SIDE as u32, 1024)
        .expect("model loads");
    assert_eq!(d.backend(), "onnx:tiny");
    let world = world(0);
    let (a, b) = two_places(&world, 3.0);
    let none = LocalFeatures::default();
    let ia = rgb(&render(&world, &Pose::new(a[0], a[1], 0.0)));
    let ib = rgb(&render(&world, &Pose::new(b[0], b[1], 0.0)));
    let da = d
        .describe(&ViewInput {
            rgb: &ia,
            orb: &none,
        })
        .expect("describe");
    let db = d
        .describe(&ViewInput {
            rgb: &ib,
            orb: &none,
        })
        .expect("describe");
    assert_eq!(da.len(), DIMS);
    for (got, want) in da.iter().zip(expected(&ia, &w)) {
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }
    assert_ne!(da, db);
    // A model whose output exceeds the bound is refused.
    let small = OnnxDescriptor::from_memory(&model, "tiny", SIDE as u32, SIDE as u32, 4)
        .expect("model loads");
    assert!(
        small
            .describe(&ViewInput {
                rgb: &ia,
                orb: &none
            })
            .is_err()
    );
    assert!(OnnxDescriptor::from_memory(b"not onnx", "x", 16, 16, 8).is_err());
}

#[tokio::test]
async fn the_service_runs_on_the_onnx_backend() {
    let w = navi_onnx_build::random_weights(3 * SIDE * SIDE * DIMS, 7, 0.1);
    let d = OnnxDescriptor::from_memory(&tiny_model(&w), "tiny", SIDE as u32, SIDE as u32, 1024)
        .expect("model");
    let svc = PlaceService::with_parts(
        PlaceConfig::default(),
        Arc::new(d),
        navi_cache::Cache::disabled(),
    );
    let mut h = spawn_place(svc).await;
    let world = world(1);
    let (a, _) = two_places(&world, 3.0);
    let visit = h
        .client
        .build_visit(build_request(scan(&world, a[0], a[1], 0.0)))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    assert_eq!(visit.backend, "onnx:tiny");
    assert!(visit.views.iter().all(|v| v.global_f32.len() == DIMS * 4));
    let resp = h
        .client
        .associate(v1::AssociateRequest {
            visit: Some(visit.clone()),
            candidates: vec![v1::AnchorCandidate {
                anchor_id: "self".into(),
                canonical: Some(visit.clone()),
            }],
        })
        .await
        .expect("associate")
        .into_inner();
    assert!(
        matches!(
            resp.decision,
            Some(v1::associate_response::Decision::Same(ref s)) if s.view_shift == 0
        ),
        "{resp:?}"
    );
    // A bow-orb descriptor cannot be compared with an onnx one.
    let mut bow = h.client.clone();
    let default = spawn_default().await;
    let mut dc = default.client.clone();
    let other = dc
        .build_visit(build_request(scan(&world, a[0], a[1], 0.0)))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    let err = bow
        .associate(v1::AssociateRequest {
            visit: Some(visit),
            candidates: vec![v1::AnchorCandidate {
                anchor_id: "bow".into(),
                canonical: Some(other),
            }],
        })
        .await
        .expect_err("mixed backends");
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
}
