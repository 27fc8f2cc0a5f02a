//! The oracle follower drives every generated val_unseen episode through the real
//! Environment over gRPC, and the Evaluator must report success with SPL close to 1.
//! This proves the generator, the motion model, the service and the metrics together.

use crate::common;

use navi_proto::v1::{
    Action, EpisodeMetricsRequest, ListEpisodesRequest, ResetRequest, StepRequest,
};
use navi_sim::SimConfig;
use navi_sim::benchmark::{self, Split};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oracle_succeeds_on_all_100_val_unseen_episodes() {
    let cfg = SimConfig::default();
    let (_, gt) = benchmark::generate(
        Split::ValUnseen,
        100,
        cfg.seed,
        &cfg.motion(),
        cfg.max_actions as usize,
    )
    .expect("generate");
    let mut sim = common::spawn_sim(cfg).await;
    let listed = sim
        .env
        .list_episodes(ListEpisodesRequest {
            split: "val_unseen".into(),
            page_size: 1000,
            page_token: String::new(),
        })
        .await
        .expect("list")
        .into_inner();
    assert_eq!(listed.episodes.len(), 100);
    let mut spl_sum = 0.0;
    let mut failures = Vec::new();
    for ep in &listed.episodes {
        let reset = sim
            .env
            .reset(ResetRequest {
                split: "val_unseen".into(),
                episode_id: ep.episode_id.clone(),
            })
            .await
            .expect("reset")
            .into_inner();
        assert!(!reset.instruction.is_empty());
        let actions = &gt[&ep.episode_id].actions;
        for a in actions {
            let action = match a {
                navi_episodes::format::Action::Stop => Action::Stop,
                navi_episodes::format::Action::Forward => Action::MoveForward,
                navi_episodes::format::Action::Left => Action::TurnLeft,
                navi_episodes::format::Action::Right => Action::TurnRight,
            };
            sim.env
                .step(StepRequest {
                    session_id: reset.session_id.clone(),
                    action: action as i32,
                })
                .await
                .expect("step");
        }
        let m = sim
            .eval
            .episode_metrics(EpisodeMetricsRequest {
                session_id: reset.session_id.clone(),
            })
            .await
            .expect("metrics")
            .into_inner();
        assert_eq!(m.steps as usize, actions.len());
        if !m.success {
            failures.push((ep.episode_id.clone(), m.distance_to_goal_m));
        }
        spl_sum += m.spl;
        sim.env
            .close(navi_proto::v1::CloseRequest {
                session_id: reset.session_id,
            })
            .await
            .expect("close");
    }
    assert!(failures.is_empty(), "oracle failed on {failures:?}");
    let spl = spl_sum / 100.0;
    assert!(spl > 0.9, "mean SPL {spl}");
}
