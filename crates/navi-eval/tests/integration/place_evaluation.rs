//! Evaluation smoke: 40 labelled val_unseen pairs score above a floor; the bench
//! reports its keys; the shipped vocabulary is exactly what its generator builds.

#[test]
fn a_small_evaluation_clears_a_floor() {
    let v = navi_eval::place::evaluate(40, 2026).expect("evaluation");
    assert_eq!(v["pairs"], 40);
    for key in ["accuracy", "precision", "recall", "f1", "ambiguous_rate"] {
        assert!(v[key].is_number(), "{key} in {v}");
    }
    assert!(v["positives"].as_u64().unwrap_or(0) >= 15, "{v}");
    assert!(v["f1"].as_f64().unwrap_or(0.0) >= 0.8, "{v}");
    assert!(v["accuracy"].as_f64().unwrap_or(0.0) >= 0.8, "{v}");
}

#[test]
fn bench_reports_latency_per_visit() {
    let v = navi_eval::place::bench(5, 3, 2026).expect("bench");
    assert!(
        v["per_visit_ms"]["p50"].as_f64().unwrap_or(-1.0) > 0.0,
        "{v}"
    );
    assert_eq!(v["anchors"], 5);
}

#[test]
fn shipped_vocabulary_is_reproducible_from_train_scenes() {
    let built = navi_eval::place::vocabulary_from_train().expect("build");
    assert_eq!(
        built.to_bytes(),
        navi_place::descriptor::SHIPPED_VOCABULARY,
        "regenerate with `cargo run --release -p navi-eval --example place_vocab`"
    );
}
