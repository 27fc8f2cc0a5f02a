//! The ViNT policy on tiny generated models with ViNT's signature: obs_img
//! [B,18,64,85] and goal_img [B,3,64,85] in, distance [B,1] and waypoints [B,5,4]
//! out (output names deliberately unusual: outputs are bound by position).

use crate::common;

use common::*;
use navi_domain::{Action, RgbImage};
use navi_eval::localnav::TargetKind;
use navi_localnav::LocalNavConfig;
use navi_localnav::policy::{LocalPolicy, PolicyInput, VintModel, VintPolicy};
use navi_localnav::wire::Reply;
use navi_onnx_build::{Attr, Dim, ElemType, GraphBuilder, random_weights};
use navi_proto::v1;
use std::sync::Arc;

/// Pools both images, then one linear layer per output. With `bias` the waypoint
/// weights are zero and the waypoints are the bias (a constant answer).
fn tiny_vint(seed: u64, bias: Option<[f32; 2]>) -> Vec<u8> {
    let (w_w, b_w) = match bias {
        None => (
            random_weights(21 * 20, seed, 0.5),
            random_weights(20, seed + 1, 0.5),
        ),
        Some([x, y]) => {
            let mut b = vec![0.0; 20];
            for k in 0..5 {
                b[k * 4] = x * (k + 1) as f32;
                b[k * 4 + 1] = y * (k + 1) as f32;
                b[k * 4 + 2] = 1.0;
            }
            (vec![0.0; 21 * 20], b)
        }
    };
    let batch = || Dim::Symbolic("batch");
    GraphBuilder::new("tiny_vint", 17)
        .input(
            "obs_img",
            ElemType::F32,
            &[batch(), 18.into(), 64.into(), 85.into()],
        )
        .input(
            "goal_img",
            ElemType::F32,
            &[batch(), 3.into(), 64.into(), 85.into()],
        )
        .weights_f32(
            "w_d",
            &[21, 1],
            if bias.is_some() {
                vec![0.0; 21]
            } else {
                random_weights(21, seed + 2, 0.5)
            },
        )
        .weights_f32("b_d", &[1], vec![3.0])
        .weights_f32("w_w", &[21, 20], w_w)
        .weights_f32("b_w", &[20], b_w)
        .weights_i64("wp_shape", &[3], vec![-1, 5, 4])
        .node("GlobalAveragePool", &["obs_img"], &["obs_pool"], &[])
        .node("GlobalAveragePool", &["goal_img"], &["goal_pool"], &[])
        .node(
            "Concat",
            &["obs_pool", "goal_pool"],
            &["pooled"],
            &[("axis", Attr::Int(1))],
        )
        .node("Flatten", &["pooled"], &["feat"], &[("axis", Attr::Int(1))])
        .node("MatMul", &["feat", "w_d"], &["d0"], &[])
        .node("Add", &["d0", "b_d"], &["out_0_dist"], &[])
        .node("MatMul", &["feat", "w_w"], &["wp0"], &[])
        .node("Add", &["wp0", "b_w"], &["wp1"], &[])
        .node("Reshape", &["wp1", "wp_shape"], &["out_1_wp"], &[])
        .output("out_0_dist", ElemType::F32, &[batch(), 1.into()])
        .output("out_1_wp", ElemType::F32, &[batch(), 5.into(), 4.into()])
        .build()
}

fn write_model(name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let path =
        std::env::temp_dir().join(format!("navi-localnav-{}-{name}.onnx", std::process::id()));
    std::fs::write(&path, bytes).expect("write model");
    path
}

fn rgb_of(img: &v1::Image) -> RgbImage {
    RgbImage::new(img.width, img.height, img.data.clone()).expect("raw image")
}

#[test]
fn the_first_waypoint_becomes_the_action() {
    let (mut body, target) = scene(world(201), TargetKind::Floor, 1);
    let view = rgb_of(&body.view());
    for (bias, expected) in [
        ([1.0, 0.0], Action::MoveForward),
        ([1.0, 0.6], Action::TurnLeft),
        ([1.0, -0.6], Action::TurnRight),
    ] {
        let model = Arc::new(VintModel::from_bytes(&tiny_vint(1, Some(bias)), 1).expect("model"));
        let mut policy = VintPolicy::new(model, &view, 10.0).expect("policy");
        let input = PolicyInput {
            rgb: &view,
            point: [target.pixel[0] as f32, target.pixel[1] as f32],
            hfov_deg: 90.0,
            floor_mask: None,
            observed_turn_deg: None,
        };
        assert_eq!(policy.act(&input).expect("act"), expected, "{bias:?}");
        let out = policy.last_output().expect("output");
        assert!(
            (out.distance - 3.0).abs() < 1e-4,
            "distance {}",
            out.distance
        );
        assert!((out.waypoints[0][0] - bias[0]).abs() < 1e-5);
        assert!((out.waypoints[4][1] - 5.0 * bias[1]).abs() < 1e-5);
    }
}

#[tokio::test]
async fn a_random_weight_vint_drives_a_segment_through_the_service() {
    let path = write_model("random", &tiny_vint(7, None));
    let mut h = spawn_localnav(LocalNavConfig {
        vint_model: Some(path.clone()),
        ..LocalNavConfig::default()
    })
    .await;
    let (mut body, target) = scene(world(202), TargetKind::Floor, 2);
    let view = body.view();
    let mut params = params(12);
    params.policy = "vint".into();
    let mut s = start(
        view.clone(),
        [target.pixel[0] as f32, target.pixel[1] as f32],
        params,
    );
    s.goal_crop = Some(view);
    let mut seg = SegmentClient::open(&mut h.client, s).await;
    let mut commands = 0;
    loop {
        let r = Reply::try_from(seg.next().await.expect("ok").expect("response")).expect("valid");
        match r {
            Reply::Command(c) => {
                assert_ne!(c.action, Action::Stop);
                commands += 1;
                body.act(c.action);
                seg.frame(commands, body.view()).await;
            }
            Reply::End(_) => break,
        }
    }
    assert!(commands >= 1, "the model chose actions");
    let _ = std::fs::remove_file(path);
}

#[tokio::test]
async fn vint_needs_a_model_and_a_goal_crop() {
    let (mut body, target) = scene(world(203), TargetKind::Floor, 3);
    let view = body.view();
    let point = [target.pixel[0] as f32, target.pixel[1] as f32];
    let mut p = params(10);
    p.policy = "vint".into();

    let mut bare = spawn_localnav(LocalNavConfig::default()).await;
    let mut with_crop = start(view.clone(), point, p.clone());
    with_crop.goal_crop = Some(view.clone());
    let mut seg = SegmentClient::open(&mut bare.client, with_crop).await;
    let err = seg.next().await.expect_err("no model");
    assert_eq!(err.code(), tonic::Code::FailedPrecondition);

    let path = write_model("constant", &tiny_vint(1, Some([1.0, 0.0])));
    let mut h = spawn_localnav(LocalNavConfig {
        vint_model: Some(path.clone()),
        ..LocalNavConfig::default()
    })
    .await;
    let mut seg = SegmentClient::open(&mut h.client, start(view, point, p)).await;
    let err = seg.next().await.expect_err("no goal crop");
    assert_eq!(err.code(), tonic::Code::InvalidArgument);
    assert!(err.message().contains("goal_crop"), "{}", err.message());
    let _ = std::fs::remove_file(path);
}

#[test]
fn models_with_the_wrong_signature_are_refused() {
    let one_input = GraphBuilder::new("wrong", 17)
        .input("x", ElemType::F32, &[Dim::Symbolic("n"), 2.into()])
        .node("Relu", &["x"], &["y"], &[])
        .output("y", ElemType::F32, &[Dim::Symbolic("n"), 2.into()])
        .build();
    let err = VintModel::from_bytes(&one_input, 1).expect_err("one input");
    assert!(err.to_string().contains("expected 2 inputs"), "{err}");
}
