//! `navi eval backtrack`: the paper's return-to-anchor evaluation on the built-in
//! simulator. In each val_unseen episode the body anchors its start, walks `forward`
//! steps toward the view with the most free floor, anchors the far end, and comes back
//! along the edge with the loop's own backtracking (turn around, replay, MatchView,
//! BuildVisit + Associate). The evaluator's trajectory, which the agent never sees,
//! gives the return error.

use crate::cluster::{Cluster, ClusterOptions};
use anyhow::Context;
use navi_proto::v1;

fn planar(a: &v1::WorldPose, b: &v1::WorldPose) -> f64 {
    ((a.x_m - b.x_m).powi(2) + (a.z_m - b.z_m).powi(2)).sqrt()
}

/// Runs the evaluation and returns its report (keys `return_success_rate` at
/// `radius_m`, `return_error_m`, `confirmed_rate`, `correspondence_rate`).
pub async fn evaluate(
    episodes: usize,
    forward: u32,
    radius_m: f64,
    world: &crate::cli::WorldArgs,
    correct: bool,
) -> anyhow::Result<serde_json::Value> {
    let started = std::time::Instant::now();
    let mut sim = navi_sim::SimConfig {
        episodes_per_split: episodes.max(1),
        ..navi_sim::SimConfig::default()
    };
    world.apply(&mut sim);
    let cluster = Cluster::start(ClusterOptions::for_world(sim, world)).await?;
    let (mut errors, mut walked) = (Vec::new(), Vec::new());
    let (mut confirmed, mut corresponded, mut failed) = (0usize, 0usize, Vec::new());
    let mut rows = Vec::new();
    for i in 0..episodes {
        let id = i.to_string();
        let (mut body, session) =
            navi_orchestrator::body::EnvironmentBody::reset(cluster.env.clone(), "val_unseen", &id)
                .await
                .with_context(|| format!("episode {id}"))?;
        let mut services = cluster.services.clone();
        let r = match navi_orchestrator::agent::out_and_back(
            &mut body,
            &mut services,
            forward,
            correct,
        )
        .await
        {
            Ok(r) => r,
            Err(e) => {
                failed.push(format!("{id}: {e}"));
                continue;
            }
        };
        let t = cluster
            .eval
            .clone()
            .trajectory(v1::TrajectoryRequest {
                session_id: session.clone(),
            })
            .await
            .with_context(|| format!("trajectory of episode {id}"))?
            .into_inner();
        let _ = cluster
            .env
            .clone()
            .close(v1::CloseRequest {
                session_id: session,
            })
            .await;
        let (Some(a), Some(b)) = (t.poses.first(), t.poses.last()) else {
            failed.push(format!("{id}: empty trajectory"));
            continue;
        };
        errors.push(planar(a, b));
        walked.push(t.poses.iter().map(|p| planar(a, p)).fold(0.0, f64::max));
        rows.push(serde_json::json!({
            "episode_id": id,
            "return_error_m": planar(a, b),
            "walked_out_m": walked.last(),
            "confirmed": r.confirmed,
            "decisions": r.decisions.iter().map(|d| format!("{}: {} ({})", d.0, d.1, d.2)).collect::<Vec<_>>(),
        }));
        confirmed += usize::from(r.confirmed);
        corresponded += usize::from(
            r.decisions
                .iter()
                .any(|d| d.0 == "match_view" && d.1.starts_with("keyframe")),
        );
    }
    let n = errors.len().max(1) as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut sorted = errors.clone();
    sorted.sort_by(f64::total_cmp);
    let pct = |q: f64| {
        sorted
            .get(((sorted.len() as f64 - 1.0) * q).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    Ok(serde_json::json!({
        "episodes": errors.len(),
        "forward_steps": forward,
        "match_view_correction": correct,
        "world": world,
        "radius_m": radius_m,
        "return_success_rate": errors.iter().filter(|e| **e < radius_m).count() as f64 / n,
        "return_error_m": {"mean": mean(&errors), "p50": pct(0.5), "p90": pct(0.9), "max": pct(1.0)},
        "walked_out_m_mean": mean(&walked),
        "confirmed_rate": confirmed as f64 / n,
        "correspondence_rate": corresponded as f64 / n,
        "errors": failed,
        "per_episode": rows,
        "wall_s": started.elapsed().as_secs_f64(),
    }))
}
