//! Backtracking on its own, through the real services: walk out two metres, anchor
//! the far end, come back along the edge (turn around, replay, MatchView against the
//! edge's keyframes, BuildVisit + Associate). The evaluator, which the loop never
//! sees, says where the body ended up.

use navi_cli::cluster::{Cluster, ClusterOptions};
use navi_orchestrator::body::EnvironmentBody;
use navi_proto::v1;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_and_back_returns_to_the_start_and_confirms_it() {
    let cluster = Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: 3,
            max_actions: 400,
            ..navi_sim::SimConfig::default()
        },
        emulator: navi_reasoning::emulator::EmulatorConfig::default(),
        redis_url: None,
    })
    .await
    .expect("cluster");
    let mut confirmed = 0;
    for id in ["0", "1", "2"] {
        let (mut body, session) = EnvironmentBody::reset(cluster.env.clone(), "val_unseen", id)
            .await
            .expect("reset");
        let mut services = cluster.services.clone();
        let r = navi_orchestrator::agent::out_and_back(&mut body, &mut services, 8)
            .await
            .expect("out and back");
        let kinds: Vec<&str> = r.decisions.iter().map(|d| d.0.as_str()).collect();
        assert!(
            kinds.contains(&"match_view") && kinds.contains(&"backtrack"),
            "episode {id}: the recovery matched keyframes and decided: {:?}",
            r.decisions
        );
        let t = cluster
            .eval
            .clone()
            .trajectory(v1::TrajectoryRequest {
                session_id: session.clone(),
            })
            .await
            .expect("trajectory")
            .into_inner();
        let (a, b) = (
            t.poses.first().expect("start"),
            t.poses.last().expect("end"),
        );
        let moved_out = t
            .poses
            .iter()
            .map(|p| ((p.x_m - a.x_m).powi(2) + (p.z_m - a.z_m).powi(2)).sqrt())
            .fold(0.0f64, f64::max);
        let back = ((b.x_m - a.x_m).powi(2) + (b.z_m - a.z_m).powi(2)).sqrt();
        assert!(
            back < 0.5,
            "episode {id}: ended {back:.2} m from the start (walked out {moved_out:.2} m); {:?}",
            r.decisions
        );
        if r.confirmed {
            confirmed += 1;
        } else {
            assert!(
                r.decisions
                    .iter()
                    .any(|d| d.0 == "backtrack" && d.1 == "elsewhere"),
                "an unconfirmed return is recorded as such: {:?}",
                r.decisions
            );
        }
    }
    assert!(
        confirmed >= 2,
        "place association confirms most exact returns ({confirmed} of 3)"
    );
}
