//! The episode runner: opens an Environment session, runs the loop on it, and only
//! then asks the Evaluator how it went. The loop itself never sees the Evaluator.

use crate::agent::{AgentConfig, EpisodeOutcome, Services};
use crate::body::EnvironmentBody;
use navi_proto::v1;
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_service::runner::Channel;
use std::time::Instant;

/// One scored episode.
#[derive(Debug, Clone, serde::Serialize)]
pub struct EpisodeResult {
    pub episode_id: String,
    pub success: bool,
    pub oracle_success: bool,
    pub ne_m: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub path_length_m: f64,
    pub actions: u32,
    pub wall_time_s: f64,
    pub outcome: EpisodeOutcome,
    pub error: Option<String>,
}

/// Aggregate figures (SR/OSR/SPL as fractions).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub errors: usize,
    pub sr: f64,
    pub osr: f64,
    pub ne: f64,
    pub spl: f64,
    pub ndtw: f64,
    pub mean_actions: f64,
    pub vlm_calls: u32,
    pub cost_usd: f64,
}

pub fn summarise(results: &[EpisodeResult]) -> Summary {
    let ok: Vec<&EpisodeResult> = results.iter().filter(|r| r.error.is_none()).collect();
    let n = ok.len() as f64;
    // An empty sum of f64 is -0.0; with no scored episode every mean is 0.
    let mean = |f: &dyn Fn(&EpisodeResult) -> f64| {
        if ok.is_empty() {
            0.0
        } else {
            ok.iter().map(|r| f(r)).sum::<f64>() / n
        }
    };
    Summary {
        episodes: results.len(),
        errors: results.len() - ok.len(),
        sr: mean(&|r| f64::from(u8::from(r.success))),
        osr: mean(&|r| f64::from(u8::from(r.oracle_success))),
        ne: mean(&|r| r.ne_m),
        spl: mean(&|r| r.spl),
        ndtw: mean(&|r| r.ndtw),
        mean_actions: mean(&|r| f64::from(r.actions)),
        vlm_calls: ok.iter().map(|r| r.outcome.vlm_calls).sum(),
        cost_usd: ok.iter().map(|r| r.outcome.cost_usd).sum(),
    }
}

/// Runs one episode end to end and scores it, recording nothing.
pub async fn run_one(
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    services: Services,
    split: &str,
    episode_id: &str,
    cfg: &AgentConfig,
) -> EpisodeResult {
    let mut sink = crate::record::NoSink;
    run_one_recorded(env, eval, services, split, episode_id, cfg, &mut sink, &[])
        .await
        .result
}

/// A scored episode and what the evaluator saw of it. The trajectory is evaluator
/// output for the store's evaluation-side table; nothing on the agent side reads it.
#[derive(Debug, Clone)]
pub struct RecordedEpisode {
    pub result: EpisodeResult,
    /// `{"poses": [[x_m, y_m, z_m, yaw_deg], ...], "reference_path": [...]}`.
    pub trajectory: Option<serde_json::Value>,
}

/// Whether the loop resumes from committed cycles (`run_episode_with` replays their
/// actions on the freshly reset body). When false, a worker discards the cycles of
/// an interrupted attempt and starts the episode over.
pub const LOOP_RESUMES: bool = true;

/// Runs one episode and scores it: every cycle goes to `sink`, an interrupted run is
/// resumed from `resume` (the committed cycles of this episode, in order; empty for a
/// fresh start), and the evaluator's trajectory is fetched with the metrics.
#[allow(clippy::too_many_arguments)]
#[tracing::instrument(
    name = "episode",
    skip_all,
    fields(episode_id = %episode_id, split = %split, backbone = %cfg.backbone)
)]
pub async fn run_one_recorded(
    env: EnvironmentClient<Channel>,
    mut eval: EvaluatorClient<Channel>,
    mut services: Services,
    split: &str,
    episode_id: &str,
    cfg: &AgentConfig,
    sink: &mut dyn crate::record::CycleSink,
    resume: &[crate::record::CycleRecord],
) -> RecordedEpisode {
    let started = Instant::now();
    let _running = crate::metrics::Running::start();
    let mut result = EpisodeResult {
        episode_id: episode_id.to_string(),
        success: false,
        oracle_success: false,
        ne_m: f64::NAN,
        spl: 0.0,
        ndtw: 0.0,
        path_length_m: 0.0,
        actions: 0,
        wall_time_s: 0.0,
        outcome: EpisodeOutcome::default(),
        error: None,
    };
    let (mut body, session) = match EnvironmentBody::reset(env.clone(), split, episode_id).await {
        Ok(b) => b,
        Err(e) => {
            result.error = Some(e.to_string());
            crate::metrics::finished("error", started.elapsed().as_secs_f64());
            return RecordedEpisode {
                result,
                trajectory: None,
            };
        }
    };
    // The runner's single call site of the loop.
    match crate::agent::run_episode_with(&mut body, &mut services, cfg, sink, resume).await {
        Ok(o) => result.outcome = o,
        Err(e) => result.error = Some(e.to_string()),
    }
    score(&mut eval, &session, &mut result).await;
    let trajectory = match eval
        .trajectory(v1::TrajectoryRequest {
            session_id: session.clone(),
        })
        .await
    {
        Ok(t) => Some(trajectory_json(&t.into_inner())),
        Err(e) => {
            tracing::warn!(episode_id, error = %e, "no evaluator trajectory");
            None
        }
    };
    let mut env = env;
    if let Err(e) = env
        .close(v1::CloseRequest {
            session_id: session,
        })
        .await
    {
        tracing::warn!(error = %e, "closing the session failed");
    }
    result.wall_time_s = started.elapsed().as_secs_f64();
    let outcome = match (&result.error, result.success) {
        (Some(_), _) => "error",
        (None, true) => "success",
        (None, false) => "failure",
    };
    crate::metrics::finished(outcome, result.wall_time_s);
    RecordedEpisode { result, trajectory }
}

/// Asks the Evaluator for the metrics of an open session.
async fn score(eval: &mut EvaluatorClient<Channel>, session: &str, result: &mut EpisodeResult) {
    match eval
        .episode_metrics(v1::EpisodeMetricsRequest {
            session_id: session.to_string(),
        })
        .await
    {
        Ok(m) => {
            let m = m.into_inner();
            result.success = m.success;
            result.oracle_success = m.oracle_success;
            result.ne_m = m.distance_to_goal_m;
            result.spl = m.spl;
            result.ndtw = m.ndtw;
            result.path_length_m = m.path_length_m;
            result.actions = m.steps;
        }
        Err(e) => result.error = Some(format!("evaluator: {e}")),
    }
}

fn trajectory_json(t: &v1::TrajectoryResponse) -> serde_json::Value {
    let poses = |p: &[v1::WorldPose]| -> Vec<[f64; 4]> {
        p.iter().map(|p| [p.x_m, p.y_m, p.z_m, p.yaw_deg]).collect()
    };
    serde_json::json!({
        "poses": poses(&t.poses),
        "reference_path": poses(&t.reference_path),
    })
}

/// Runs episodes with at most `concurrency` at once.
pub async fn run_many(
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    services: Services,
    split: &str,
    episode_ids: &[String],
    cfg: &AgentConfig,
    concurrency: usize,
) -> Vec<EpisodeResult> {
    use futures::StreamExt;
    futures::stream::iter(episode_ids.iter().cloned())
        .map(|id| {
            let (env, eval, services, cfg) =
                (env.clone(), eval.clone(), services.clone(), cfg.clone());
            let split = split.to_string();
            async move { run_one(env, eval, services, &split, &id, &cfg).await }
        })
        .buffered(concurrency.max(1))
        .collect()
        .await
}
