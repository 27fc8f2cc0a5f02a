//! Backtracking on its own, through the real services (`navi eval backtrack`): walk
//! out two metres along the most open view, anchor the far end, come back along the
//! edge (turn around, replay, MatchView against the edge's keyframes, BuildVisit +
//! Associate). The evaluator, which the loop never sees, says where the body ended.

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_and_back_returns_to_the_start_and_confirms_it() {
    let world = navi_cli::cli::WorldArgs::default();
    let r = navi_cli::backtrack_eval::evaluate(3, 8, 0.5, &world, true)
        .await
        .expect("evaluation");
    assert_eq!(r["episodes"], 3, "{r:#}");
    assert!(
        r["errors"].as_array().is_some_and(|e| e.is_empty()),
        "{r:#}"
    );
    for row in r["per_episode"].as_array().expect("rows") {
        let decisions: Vec<&str> = row["decisions"]
            .as_array()
            .expect("decisions")
            .iter()
            .filter_map(|d| d.as_str())
            .collect();
        assert!(
            decisions.iter().any(|d| d.starts_with("match_view"))
                && decisions.iter().any(|d| d.starts_with("backtrack")),
            "the recovery matched keyframes and decided: {row:#}"
        );
        let back = row["return_error_m"].as_f64().expect("error");
        assert!(back < 0.5, "ended {back:.2} m from the start: {row:#}");
        let confirmed = row["confirmed"].as_bool().expect("confirmed");
        assert!(
            confirmed
                || decisions
                    .iter()
                    .any(|d| d.starts_with("backtrack: elsewhere")),
            "an unconfirmed return is recorded as such: {row:#}"
        );
    }
    assert!(
        r["confirmed_rate"].as_f64().expect("rate") >= 0.66,
        "place association confirms most exact returns: {r:#}"
    );
}
