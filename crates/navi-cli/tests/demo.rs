//! The demo path: every service in-process on its own gRPC port, episodes run by the
//! loop and scored by the evaluator afterwards.

use navi_cli::cluster::{Cluster, ClusterOptions};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_run_through_every_service() {
    let cluster = Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 2,
            max_actions: 200,
            ..navi_sim::SimConfig::default()
        },
        emulator: navi_reasoning::emulator::EmulatorConfig::default(),
        redis_url: None,
        vlm_concurrency: 8,
        emulator_evidence: true,
    })
    .await
    .expect("cluster");
    let cfg = navi_orchestrator::AgentConfig {
        backbone: "emulator".into(),
        ..Default::default()
    };
    let ids = vec!["0".to_string(), "1".to_string()];
    let results = navi_orchestrator::runner::run_many(
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        "val_unseen",
        &ids,
        &cfg,
        2,
    )
    .await;
    assert_eq!(results.len(), 2);
    for r in &results {
        assert!(
            r.error.is_none(),
            "episode {} failed: {:?}",
            r.episode_id,
            r.error
        );
        // The evaluator measured a real trajectory: actions were taken and the
        // distance to the goal is finite.
        assert!(r.actions > 20, "scans alone take 20 turns: {}", r.actions);
        assert!(r.ne_m.is_finite());
        assert!(r.outcome.sub_goals >= 1);
        assert!(
            r.outcome.vlm_calls >= 3,
            "decompose + rank + verify went over the OpenAI protocol"
        );
        assert!(r.outcome.anchors >= 1);
    }
    let s = navi_orchestrator::runner::summarise(&results);
    assert_eq!(s.errors, 0);
}
