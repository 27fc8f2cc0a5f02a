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
        ..Default::default()
    })
    .await
    .expect("cluster");
    let cfg = navi_orchestrator::AgentConfig {
        backbone: "emulator".into(),
        ..Default::default()
    };
    let ids = vec!["0".to_string(), "1".to_string()];
    let results = navi_eval::runner::run_many(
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
    let s = navi_eval::runner::summarise(&results);
    assert_eq!(s.errors, 0);
}

/// One episode on a cluster whose emulator writes answers to `prompt` as refusals.
async fn with_refusals(prompt: &str) -> navi_eval::runner::EpisodeResult {
    let emulator = navi_reasoning::emulator::EmulatorConfig {
        reply_style: format!("refusal@{prompt}").parse().expect("style"),
        ..Default::default()
    };
    let cluster = Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 1,
            max_actions: 150,
            ..navi_sim::SimConfig::default()
        },
        emulator,
        ..Default::default()
    })
    .await
    .expect("cluster");
    let cfg = navi_orchestrator::AgentConfig {
        backbone: "emulator".into(),
        ..Default::default()
    };
    navi_eval::runner::run_one(
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        "val_unseen",
        "0",
        &cfg,
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_ranking_or_verification_is_a_fallback_not_the_end_of_the_episode() {
    for prompt in ["rank_views", "verify_progress"] {
        let r = with_refusals(prompt).await;
        assert!(r.error.is_none(), "{prompt}: {:?}", r.error);
        assert!(
            r.outcome.fallbacks >= 1,
            "{prompt}: every refused answer is a recorded fallback: {:?}",
            r.outcome
        );
        assert!(r.actions > 30, "{prompt}: the loop went on: {}", r.actions);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_decomposition_is_asked_again_then_ends_the_episode_with_its_cause() {
    let r = with_refusals("decompose").await;
    let err = r.error.as_deref().unwrap_or_default();
    assert!(err.contains("refus"), "the cause is named: {err:?}");
    assert_eq!(
        r.outcome.fallbacks, 0,
        "the outcome of an errored loop is not kept"
    );
    assert_eq!(r.failure, Some(navi_eval::stats::Failure::Error));
    assert!(!r.success);
}
