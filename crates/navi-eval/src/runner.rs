//! The episode runner: opens an Environment session, runs the loop on it, and only
//! then asks the Evaluator how it went. The loop itself never sees the Evaluator.

use navi_orchestrator::agent::{AgentConfig, EpisodeOutcome, Services};
use navi_orchestrator::{Body as _, EnvironmentBody};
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
    /// NaN (`null` in JSON) where the environment computes no nDTW.
    pub ndtw: f64,
    pub path_length_m: f64,
    pub actions: u32,
    pub wall_time_s: f64,
    pub outcome: EpisodeOutcome,
    pub error: Option<String>,
    /// Evaluator-side: whether the body called STOP, the start's geodesic distance,
    /// the success radius and the action budget (for the failure category).
    #[serde(default)]
    pub stop_called: bool,
    #[serde(default)]
    pub start_distance_m: f64,
    #[serde(default)]
    pub success_radius_m: f64,
    #[serde(default)]
    pub max_actions: u32,
    /// Where the episode was lost (`None`: it succeeded).
    #[serde(default)]
    pub failure: Option<crate::stats::Failure>,
    /// Evaluator-side diagnosis (`navi run` only): the evaluator's trajectory and
    /// each cycle's action count and decisions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<serde_json::Value>,
    /// Tries this result took: more than 1 when a service outage interrupted the
    /// episode and it was resumed from its committed cycles.
    pub attempts: u32,
}

impl EpisodeResult {
    /// The evaluator-side facts the failure ladder reads.
    pub fn scored(&self) -> crate::stats::Scored {
        crate::stats::Scored {
            errored: self.error.is_some(),
            success: self.success,
            oracle_success: self.oracle_success,
            stop_called: self.stop_called,
            path_length_m: self.path_length_m,
            start_distance_m: self.start_distance_m,
            success_radius_m: self.success_radius_m,
            actions: self.actions,
            max_actions: self.max_actions,
        }
    }

    /// An errored episode is a failed one in every mean: no success, SPL 0, NE its
    /// start distance (when the evaluator knows it).
    fn settle(&mut self) {
        if self.error.is_some() {
            self.success = false;
            self.spl = 0.0;
            if !self.ndtw.is_nan() {
                self.ndtw = 0.0;
            }
            if self.start_distance_m > 0.0 {
                self.ne_m = self.start_distance_m;
            }
        }
        self.failure = crate::stats::classify(&self.scored());
    }
}

/// Aggregate figures (SR/OSR/SPL as fractions) over every episode: an errored one
/// counts as a failure (S = 0, SPL = 0, NE = its start distance).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub errors: usize,
    /// Episodes a service outage interrupted that were resumed (whatever their end).
    #[serde(default)]
    pub retried: usize,
    pub sr: f64,
    pub osr: f64,
    pub ne: f64,
    pub spl: f64,
    /// Over the episodes the environment computed it for, an errored one as 0
    /// (NaN, `null` in JSON, where it computed none).
    pub ndtw: f64,
    pub mean_actions: f64,
    pub vlm_calls: u32,
    pub cost_usd: f64,
    /// 95 % intervals: Wilson for SR and OSR, bootstrap over episodes for NE and SPL.
    pub sr_ci: crate::stats::Interval,
    pub osr_ci: crate::stats::Interval,
    pub ne_ci: crate::stats::Interval,
    pub spl_ci: crate::stats::Interval,
    /// Failed episodes by where they were lost (every category, in ladder order).
    pub failures: Vec<(crate::stats::Failure, usize)>,
}

/// Pages `ListEpisodes` through until it has `limit` episode ids of `split` or the
/// environment says there are no more (an empty `next_page_token`). A token that
/// comes back twice is an environment's bug and an error, not an endless loop.
pub async fn episode_ids(
    env: &mut EnvironmentClient<Channel>,
    split: &str,
    limit: usize,
) -> Result<Vec<String>, tonic::Status> {
    let mut ids = Vec::new();
    let mut token = String::new();
    let mut seen = std::collections::HashSet::new();
    while ids.len() < limit {
        let page = env
            .list_episodes(v1::ListEpisodesRequest {
                split: split.into(),
                page_size: (limit - ids.len()).min(1000) as u32,
                page_token: token.clone(),
            })
            .await?
            .into_inner();
        ids.extend(
            page.episodes
                .into_iter()
                .map(|e| e.episode_id)
                .take(limit - ids.len()),
        );
        if page.next_page_token.is_empty() {
            break;
        }
        if !seen.insert(page.next_page_token.clone()) {
            return Err(tonic::Status::data_loss(format!(
                "ListEpisodes returned the page token {:?} twice",
                navi_service::error::echo(&page.next_page_token)
            )));
        }
        token = page.next_page_token;
    }
    Ok(ids)
}

pub fn summarise(results: &[EpisodeResult]) -> Summary {
    use crate::stats::{bootstrap_mean, breakdown, wilson};
    let n = results.len();
    let col = |f: &dyn Fn(&EpisodeResult) -> f64| -> Vec<f64> { results.iter().map(f).collect() };
    let successes = results.iter().filter(|r| r.success).count();
    let oracle = results.iter().filter(|r| r.oracle_success).count();
    // NE is unknown only for an episode the evaluator never scored (reset failed).
    let ne: Vec<f64> = col(&|r| r.ne_m)
        .into_iter()
        .filter(|x| x.is_finite())
        .collect();
    let spl = col(&|r| r.spl);
    let mean = |xs: &[f64]| bootstrap_mean(xs).value;
    Summary {
        episodes: n,
        errors: results.iter().filter(|r| r.error.is_some()).count(),
        retried: results.iter().filter(|r| r.attempts > 1).count(),
        sr: wilson(successes, n).value,
        osr: wilson(oracle, n).value,
        ne: mean(&ne),
        spl: mean(&spl),
        ndtw: {
            let computed = results.iter().any(|r| !r.ndtw.is_nan());
            let xs: Vec<f64> = results
                .iter()
                .filter_map(|r| match (r.error.is_some(), r.ndtw.is_nan()) {
                    (true, _) if computed => Some(0.0),
                    (false, false) => Some(r.ndtw),
                    _ => None,
                })
                .collect();
            if xs.is_empty() { f64::NAN } else { mean(&xs) }
        },
        mean_actions: mean(&col(&|r| f64::from(r.actions))),
        vlm_calls: results.iter().map(|r| r.outcome.vlm_calls).sum(),
        cost_usd: results.iter().map(|r| r.outcome.cost_usd).sum(),
        sr_ci: wilson(successes, n),
        osr_ci: wilson(oracle, n),
        ne_ci: bootstrap_mean(&ne),
        spl_ci: bootstrap_mean(&spl),
        failures: breakdown(results.iter().map(|r| r.failure)),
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
    let mut sink = navi_orchestrator::record::TraceSink::default();
    let mut attempt = 1;
    let rec = loop {
        let resume = sink.records.clone();
        let rec = run_one_recorded(
            env.clone(),
            eval.clone(),
            services.clone(),
            split,
            episode_id,
            cfg,
            &mut sink,
            &resume,
        )
        .await;
        if !rec.transient || attempt >= EPISODE_ATTEMPTS {
            break rec;
        }
        tracing::warn!(
            episode_id,
            attempt,
            error = rec.result.error.as_deref().unwrap_or(""),
            "a service failed under the episode; resuming it"
        );
        tokio::time::sleep(RETRY_BACKOFF * attempt).await;
        attempt += 1;
    };
    let mut result = rec.result;
    result.attempts = attempt;
    result.trace = Some(serde_json::json!({
        "sub_goals": sink.sub_goals,
        "cycles": sink.cycles,
        "trajectory": rec.trajectory,
    }));
    result
}

/// How often `run_one` tries an episode that a service outage interrupted (the
/// calls themselves already waited out short restarts: `CallPolicy`).
pub const EPISODE_ATTEMPTS: u32 = 3;
/// Wait before the second try; the n-th waits n times as long.
pub const RETRY_BACKOFF: std::time::Duration = std::time::Duration::from_secs(2);

/// A scored episode and what the evaluator saw of it. The trajectory is evaluator
/// output for the store's evaluation-side table; nothing on the agent side reads it.
#[derive(Debug, Clone)]
pub struct RecordedEpisode {
    pub result: EpisodeResult,
    /// `{"poses": [[x_m, y_m, z_m, yaw_deg], ...], "reference_path": [...]}`.
    pub trajectory: Option<serde_json::Value>,
    /// The episode failed because a service was away or stopped answering
    /// (`AgentError::is_transient`): trying it again, resumed, may succeed.
    pub transient: bool,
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
    sink: &mut dyn navi_orchestrator::record::CycleSink,
    resume: &[navi_orchestrator::record::CycleRecord],
) -> RecordedEpisode {
    let started = Instant::now();
    let _running = navi_orchestrator::metrics::Running::start();
    let mut result = EpisodeResult {
        episode_id: episode_id.to_string(),
        success: false,
        oracle_success: false,
        ne_m: f64::NAN,
        spl: 0.0,
        ndtw: f64::NAN,
        path_length_m: 0.0,
        actions: 0,
        wall_time_s: 0.0,
        outcome: EpisodeOutcome::default(),
        error: None,
        stop_called: false,
        start_distance_m: 0.0,
        success_radius_m: 0.0,
        max_actions: 0,
        failure: None,
        trace: None,
        attempts: 1,
    };
    let (mut body, session) = match EnvironmentBody::reset(env.clone(), split, episode_id).await {
        Ok(b) => {
            result.max_actions = b.0.spec().max_actions;
            b
        }
        Err(e) => {
            let e = navi_orchestrator::agent::AgentError::Body(e);
            let transient = e.is_transient();
            result.outcome.error_code = Some(e.code());
            result.error = Some(e.to_string());
            result.settle();
            navi_orchestrator::metrics::finished("error", started.elapsed().as_secs_f64());
            return RecordedEpisode {
                result,
                trajectory: None,
                transient,
            };
        }
    };
    let mut transient = false;
    // The runner's single call site of the loop.
    match navi_orchestrator::agent::run_episode_with(&mut body, &mut services, cfg, sink, resume)
        .await
    {
        Ok(o) => result.outcome = o,
        Err(e) => {
            transient = e.is_transient();
            result.outcome.error_code = Some(e.code());
            result.error = Some(e.to_string());
        }
    }
    score(&mut eval, &session, &mut result).await;
    result.settle();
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
    navi_orchestrator::metrics::finished(outcome, result.wall_time_s);
    RecordedEpisode {
        result,
        trajectory,
        transient,
    }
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
            result.ndtw = m.ndtw.unwrap_or(f64::NAN);
            result.path_length_m = m.path_length_m;
            result.actions = m.steps;
            result.stop_called = m.stop_called;
            result.start_distance_m = m.geodesic_start_to_goal_m;
            result.success_radius_m = m.success_radius_m;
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

/// Runs episodes with at most `concurrency` at once, reporting each one's start and
/// end to `progress`.
#[allow(clippy::too_many_arguments)]
pub async fn run_many(
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    services: Services,
    split: &str,
    episode_ids: &[String],
    cfg: &AgentConfig,
    concurrency: usize,
    progress: &crate::progress::Progress,
) -> Vec<EpisodeResult> {
    use futures::StreamExt;
    futures::stream::iter(episode_ids.iter().cloned())
        .map(|id| {
            let (env, eval, services, cfg) =
                (env.clone(), eval.clone(), services.clone(), cfg.clone());
            let split = split.to_string();
            async move {
                progress.started_one();
                let r = run_one(env, eval, services, &split, &id, &cfg).await;
                progress.finished_one(r.success, r.error.is_some());
                r
            }
        })
        .buffered(concurrency.max(1))
        .collect()
        .await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(id: &str, success: bool, error: Option<&str>) -> EpisodeResult {
        EpisodeResult {
            episode_id: id.into(),
            success,
            oracle_success: success,
            ne_m: if success { 1.0 } else { 5.0 },
            spl: if success { 0.8 } else { 0.0 },
            ndtw: 0.5,
            path_length_m: 6.0,
            actions: 300,
            wall_time_s: 1.0,
            outcome: EpisodeOutcome::default(),
            error: error.map(str::to_string),
            stop_called: success,
            start_distance_m: 9.0,
            success_radius_m: 3.0,
            max_actions: 500,
            failure: None,
            trace: None,
            attempts: 1,
        }
    }

    #[test]
    fn an_errored_episode_is_a_failure_in_every_mean() {
        let mut rs = vec![
            result("0", true, None),
            // The loop failed after a success-looking stop: it counts as a failure,
            // with SPL 0 and its start distance as NE.
            result("1", true, Some("reasoning: unavailable")),
        ];
        for r in &mut rs {
            r.settle();
        }
        assert_eq!(rs[1].failure, Some(crate::stats::Failure::Error));
        assert_eq!((rs[1].success, rs[1].spl, rs[1].ne_m), (false, 0.0, 9.0));
        let s = summarise(&rs);
        assert_eq!((s.episodes, s.errors), (2, 1));
        assert_eq!(s.sr, 0.5);
        assert!((s.spl - 0.4).abs() < 1e-12);
        assert!((s.ne - 5.0).abs() < 1e-12);
        assert!(s.sr_ci.lo < 0.5 && s.sr_ci.hi > 0.5);
        assert!(s.failures.contains(&(crate::stats::Failure::Error, 1)));
    }

    /// nDTW an environment did not compute (no reference path) is left out of the
    /// mean, not read as 0, and a run where nothing computed it reports null.
    #[test]
    fn ndtw_not_computed_is_neither_zero_nor_in_the_mean() {
        let mut rs = vec![
            result("0", true, None),
            result("1", false, None),
            result("2", false, Some("place: unavailable")),
        ];
        rs[1].ndtw = f64::NAN;
        for r in &mut rs {
            r.settle();
        }
        let s = summarise(&rs);
        // episode 0 (0.5) and the errored episode 2 (a failure: 0); episode 1 left out
        assert!((s.ndtw - 0.25).abs() < 1e-12, "{}", s.ndtw);
        for r in &mut rs {
            r.ndtw = f64::NAN;
        }
        let none = summarise(&rs);
        assert!(none.ndtw.is_nan());
        let json = serde_json::to_value(&none).expect("json");
        assert!(json["ndtw"].is_null(), "{json}");
    }
}
