//! The demo path: every service in-process on its own gRPC port, episodes run by the
//! loop and scored by the evaluator afterwards.

use navi_cli::cluster::{Cluster, ClusterOptions};

/// Episode 0 of val_unseen on `backbone`, through `services`.
async fn episode_zero(
    cluster: &Cluster,
    services: navi_orchestrator::Services,
    backbone: &str,
) -> navi_eval::runner::EpisodeResult {
    let cfg = navi_orchestrator::AgentConfig {
        backbone: backbone.into(),
        ..Default::default()
    };
    navi_eval::runner::run_one(
        cluster.env.clone(),
        cluster.eval.clone(),
        services,
        "val_unseen",
        "0",
        &cfg,
    )
    .await
}

/// The built-in simulator with `episodes` per split and `max_actions` each.
fn sim(episodes: usize, max_actions: u32) -> navi_sim::SimConfig {
    navi_sim::SimConfig {
        episodes_per_split: episodes,
        max_actions,
        ..navi_sim::SimConfig::default()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_episodes_run_through_every_service() {
    let cluster = Cluster::start(ClusterOptions {
        sim: sim(2, 200),
        ..Default::default()
    })
    .await
    .expect("cluster");
    let cfg = navi_orchestrator::AgentConfig {
        backbone: "emulator".into(),
        ..Default::default()
    };
    let ids = vec!["0".to_string(), "1".to_string()];
    let progress = navi_eval::progress::Progress::new(ids.len());
    let results = navi_eval::runner::run_many(
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        "val_unseen",
        &ids,
        &cfg,
        2,
        &progress,
    )
    .await;
    assert_eq!(results.len(), 2);
    // The runner told the progress about every start and end.
    let counts = progress.counts();
    assert_eq!((counts.done, counts.running, counts.failed), (2, 0, 0));
    assert_eq!(
        counts.successes,
        results.iter().filter(|r| r.success).count()
    );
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
        sim: sim(1, 150),
        emulator,
        ..Default::default()
    })
    .await
    .expect("cluster");
    episode_zero(&cluster, cluster.services.clone(), "emulator").await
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
        assert_eq!(
            r.outcome.reply_failures.get("vlm_refused").copied(),
            Some(r.outcome.fallbacks),
            "{prompt}: each fallback is counted by its code"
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
    assert_eq!(
        r.outcome.error_code.as_deref(),
        Some("reasoning:vlm_refused"),
        "the error's code travels with the result"
    );
    assert!(!r.success);
}

/// `emulator+STYLE` backbones: the same emulator writing its answers in a reply
/// style, registered beside `emulator`, so a sweep compares styles as backbones.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_styled_emulator_backbone_answers_in_its_style_and_its_repairs_are_counted() {
    let unknown = Cluster::start(ClusterOptions {
        backbones: vec!["emulator+nonsense".into()],
        ..Default::default()
    })
    .await;
    let err = unknown.err().map(|e| format!("{e:#}")).unwrap_or_default();
    assert!(err.contains("unknown reply style"), "{err}");

    let cluster = Cluster::start(ClusterOptions {
        sim: sim(1, 120),
        backbones: vec!["emulator+two_objects".into(), "navi-rules".into()],
        ..Default::default()
    })
    .await
    .expect("cluster");
    let styled = episode_zero(&cluster, cluster.services.clone(), "emulator+two_objects").await;
    assert!(styled.error.is_none(), "{:?}", styled.error);
    // Every answer split in two objects costs one repair round.
    assert!(styled.outcome.vlm_calls >= 3, "{:?}", styled.outcome);
    assert_eq!(
        styled.outcome.extra_rounds, styled.outcome.vlm_calls,
        "one repair per call: {:?}",
        styled.outcome
    );
    assert!(styled.outcome.extra_input_tokens > 0);
    assert!(styled.outcome.input_tokens > styled.outcome.extra_input_tokens);
    let clean = episode_zero(&cluster, cluster.services.clone(), "emulator").await;
    assert!(clean.error.is_none(), "{:?}", clean.error);
    assert_eq!(clean.outcome.extra_rounds, 0, "{:?}", clean.outcome);
}

/// A place service that is not there when the episode starts (and calls that do not
/// wait for it): the episode fails on a transient cause, and the runner resumes it
/// once the service is up instead of recording an error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_episode_whose_place_service_is_away_at_first_is_resumed_not_lost() {
    let cluster = Cluster::start(ClusterOptions {
        sim: sim(1, 120),
        ..Default::default()
    })
    .await
    .expect("cluster");
    let addr = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let late = tokio::spawn(async move {
        tokio::time::sleep(std::time::Duration::from_millis(800)).await;
        let l = tokio::net::TcpListener::bind(addr).await.expect("rebind");
        navi_place::run(navi_place::PlaceConfig::default(), l, async {
            let _ = stopped.await;
        })
        .await
    });
    let mut services = cluster.services.clone();
    services.place = navi_proto::v1::place_client::PlaceClient::new(
        navi_service::runner::connect_lazy(&format!("http://{addr}")).expect("channel"),
    );
    services.policy.patience = std::time::Duration::ZERO;
    let r = episode_zero(&cluster, services, "emulator").await;
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.attempts, 2, "the first try met no place service");
    assert!(r.actions > 20, "the resumed episode ran: {}", r.actions);
    let _ = stop.send(());
    let _ = late.await;
}
