//! Simulator evaluation through the real gRPC service: targets chosen in rendered
//! views with privileged labels/depth (doorways, objects, corridor and open floor),
//! frames rendered as the body executes the commands. The full >= 200 segment run
//! is `navi eval localnav` (or `navi_eval::localnav::evaluate_segments`).

use navi_eval::localnav::{EvalOptions, evaluate};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn servo_segments_arrive_one_camera_height_short() {
    let report = evaluate(EvalOptions {
        segments: 40,
        seed: 3,
        ..EvalOptions::default()
    })
    .await
    .expect("evaluation runs");
    eprintln!("{}", serde_json::to_string_pretty(&report).expect("json"));
    let rate = report["arrival_rate"].as_f64().expect("rate");
    assert!(rate >= 0.9, "arrival rate {rate}");
    let gap = report["gap_m"]["p50"].as_f64().expect("gap");
    let expected = report["expected_gap_m"].as_f64().expect("expected");
    assert!(
        (gap - expected).abs() < 0.35,
        "median gap {gap} vs {expected}"
    );
    let lateral = report["lateral_m"]["p90"].as_f64().expect("lateral");
    assert!(lateral < 0.5, "p90 lateral error {lateral}");
    for kind in ["doorway", "object", "corridor", "floor"] {
        assert!(
            report["by_target"][kind]["segments"].as_u64().unwrap_or(0) > 0,
            "{kind} targets are exercised"
        );
    }
}
