//! The evaluation and benchmark of navi-perception (`navi eval perception`, `navi bench
//! perception`) on tiny stand-in models: segmentation scored on rendered val_unseen
//! views, Detect latency through the service.

use crate::common;

use common::*;
use navi_perception::NaviSeg;
use navi_perception::NaviSegOptions;

#[test]
fn evaluation_scores_a_model_on_rendered_val_unseen_views() {
    let seg = backend(&random_model(5));
    let r = navi_eval::perception::evaluate_model(&seg, 12, 2026, false).expect("evaluation");
    assert_eq!(r["split"], "val_unseen");
    assert_eq!(r["images"], 12);
    let miou = r["miou"].as_f64().expect("miou");
    assert!((0.0..=1.0).contains(&miou));
    let classes: Vec<&str> = r["miou_classes"]
        .as_array()
        .expect("classes")
        .iter()
        .filter_map(|v| v.as_str())
        .collect();
    assert!(
        classes.contains(&"floor") && classes.contains(&"wall"),
        "{classes:?}"
    );
    assert!(!classes.contains(&"void") && !classes.contains(&"ceiling"));
    assert!(r["per_class"]["floor"].as_f64().is_some());
    assert!(r["pixel_accuracy"].as_f64().is_some());
    assert!(r["room_views"].as_u64().expect("room views") > 0);
    assert_eq!(r["plain_surfaces"], false);
    // The same views in the plain style: the same truth, other pixels, other answers.
    let p = navi_eval::perception::evaluate_model(&seg, 12, 2026, true).expect("plain");
    assert_eq!(p["plain_surfaces"], true);
    assert_eq!(p["truth_pixels"], r["truth_pixels"]);
    assert_ne!(p["pixel_accuracy"], r["pixel_accuracy"]);

    // A card whose classes are not the simulator's labels cannot be scored against them.
    let mut c = card();
    c.classes.swap(1, 2);
    let swapped =
        NaviSeg::from_parts(&random_model(5), c, NaviSegOptions::default()).expect("loads");
    let err = navi_eval::perception::evaluate_model(&swapped, 6, 1, false).expect_err("misaligned");
    assert!(err.to_string().contains("class 1"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bench_and_eval_commands_run_on_a_model_directory() {
    let dir = model_dir("bench", &random_model(9), &card());
    let r = navi_eval::perception::bench(Some(&dir), 3)
        .await
        .expect("bench");
    for key in ["grpc_detect", "backend_detect", "model_only"] {
        let p50 = r[key]["p50_ms"].as_f64().expect(key);
        let p99 = r[key]["p99_ms"].as_f64().expect(key);
        assert!(p50 > 0.0 && p99 >= p50, "{key}: {r}");
        assert_eq!(r[key]["n"], 3);
    }
    assert_eq!(r["views"], 6);
    assert_eq!(r["view_size"], serde_json::json!([224, 224]));
    let e = tokio::task::spawn_blocking(move || {
        navi_eval::perception::evaluate(Some(&dir), 6, 4, false)
    })
    .await
    .expect("join")
    .expect("evaluate");
    assert_eq!(e["images"], 6);
}
