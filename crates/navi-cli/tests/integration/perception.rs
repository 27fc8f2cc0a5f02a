//! `navi services` lists the Perception service and its three RPCs; `navi eval
//! perception` refuses a model directory that is not there, naming it, and so does a
//! cluster asked for another navi-seg model (`--perception-model-dir`).

use std::process::Command;

#[test]
fn services_lists_perception() {
    let out = Command::new(env!("CARGO_BIN_EXE_navi"))
        .args(["services", "--json"])
        .output()
        .expect("navi runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let p = v["services"]
        .as_array()
        .expect("services")
        .iter()
        .find(|s| s["name"] == "navi.v1.Perception")
        .expect("perception listed");
    let methods: Vec<&str> = p["methods"]
        .as_array()
        .expect("methods")
        .iter()
        .filter_map(|m| m.as_str())
        .collect();
    assert_eq!(methods, vec!["Detect", "FloorMask", "SceneLabels"]);
}

#[test]
fn eval_perception_names_a_missing_model_dir() {
    let out = Command::new(env!("CARGO_BIN_EXE_navi"))
        .args([
            "eval",
            "perception",
            "--images",
            "6",
            "--model-dir",
            "/nonexistent/navi-seg-model",
            "--json",
        ])
        .output()
        .expect("navi runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/navi-seg-model"), "{err}");
}

/// A cluster asked for a model directory without a card refuses to start, naming the
/// card, instead of running without perception or with the shipped model.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cluster_refuses_a_missing_perception_model_dir() {
    let err = navi_cli::cluster::Cluster::start(navi_cli::cluster::ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 1,
            ..navi_sim::SimConfig::default()
        },
        perception_model_dir: Some("/nonexistent/other-seg".into()),
        ..Default::default()
    })
    .await
    .err()
    .expect("refused");
    let msg = format!("{err:#}");
    assert!(msg.contains("/nonexistent/other-seg/model.json"), "{msg}");
}

/// With the shipped model present, the in-process cluster runs Perception on its own
/// port and answers a Detect through it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cluster_starts_perception_when_the_model_is_shipped() {
    let dir = navi_perception::navi_seg::resolve_dir(std::path::Path::new(
        navi_perception::navi_seg::DEFAULT_DIR,
    ));
    let shipped = dir.join(navi_perception::navi_seg::CARD_FILE).exists();
    let cluster = navi_cli::cluster::Cluster::start(navi_cli::cluster::ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 1,
            ..navi_sim::SimConfig::default()
        },
        ..Default::default()
    })
    .await
    .expect("cluster");
    let listed = cluster.addrs.iter().any(|(n, _)| *n == "perception");
    assert_eq!(
        listed, shipped,
        "perception runs exactly when its model is there"
    );
    assert_eq!(cluster.perception.is_some(), shipped);
    let Some(mut client) = cluster.perception.clone() else {
        eprintln!(
            "SKIPPED: no navi-seg model at {}: only checked that perception is not started",
            dir.display()
        );
        return;
    };
    let img = navi_proto::v1::Image {
        encoding: navi_proto::v1::ImageEncoding::RawRgb8 as i32,
        width: 64,
        height: 64,
        data: vec![128; 64 * 64 * 3],
    };
    let resp = client
        .detect(navi_proto::v1::DetectRequest {
            images: vec![img],
            phrases: vec!["doorway".into(), "the treadmill".into()],
            backend: String::new(),
            min_score: 0.0,
        })
        .await
        .expect("detect through the cluster")
        .into_inner();
    assert_eq!(resp.results.len(), 1);
    assert_eq!(resp.unmapped_phrases, vec!["the treadmill"]);
}

/// The error ladder's oracle perception: behind the same Perception contract, the
/// frames the simulator rendered are answered from its label maps (a room type with
/// certainty, which no model gives), and a frame it never rendered from the model.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oracle_perception_answers_rendered_frames_from_the_simulator() {
    let cluster = navi_cli::cluster::Cluster::start(navi_cli::cluster::ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 1,
            ..navi_sim::SimConfig::default()
        },
        oracle_perception: true,
        ..Default::default()
    })
    .await
    .expect("cluster");
    let Some(mut perception) = cluster.perception.clone() else {
        eprintln!("SKIPPED: no navi-seg model: the oracle rides on navi-seg's backend");
        return;
    };
    let reset = cluster
        .env
        .clone()
        .reset(navi_proto::v1::ResetRequest {
            split: "val_unseen".into(),
            episode_id: "0".into(),
        })
        .await
        .expect("reset")
        .into_inner();
    let frame = reset.observation.and_then(|o| o.rgb).expect("frame");
    let unseen = navi_proto::v1::Image {
        data: vec![128; frame.data.len()],
        ..frame.clone()
    };
    let labels = perception
        .scene_labels(navi_proto::v1::SceneLabelsRequest {
            images: vec![frame, unseen],
        })
        .await
        .expect("scene labels")
        .into_inner()
        .labels;
    let top = |i: usize| labels[i].room_types.first().map(|r| r.score).unwrap_or(0.0);
    assert_eq!(top(0), 1.0, "the rendered frame's room is the simulator's");
    assert!(
        top(1) < 1.0,
        "a frame never rendered is the model's to judge"
    );
}
