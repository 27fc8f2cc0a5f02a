//! The orchestrator's Prometheus families: episodes running and finished (by outcome),
//! episode wall time, and the job queue of the sweep a worker serves.

use navi_service::metrics::{latency_family, register};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use std::sync::OnceLock;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct OutcomeLabel {
    /// `success`, `failure` (the agent stopped or ran out, not within 3 m) or `error`.
    pub outcome: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RpcLabel {
    pub rpc: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StateLabel {
    pub state: &'static str,
}

pub struct OrchestratorMetrics {
    pub running: Gauge,
    pub finished: Family<OutcomeLabel, Counter>,
    pub episode_seconds: Family<OutcomeLabel, Histogram, fn() -> Histogram>,
    pub jobs: Family<StateLabel, Gauge>,
    pub retries: Family<RpcLabel, Counter>,
    pub per_minute: Gauge<f64, std::sync::atomic::AtomicU64>,
    pub eta_seconds: Gauge,
}

pub fn metrics() -> &'static OrchestratorMetrics {
    static M: OnceLock<OrchestratorMetrics> = OnceLock::new();
    M.get_or_init(|| {
        let m = OrchestratorMetrics {
            running: Gauge::default(),
            finished: Family::default(),
            episode_seconds: latency_family(),
            jobs: Family::default(),
            retries: Family::default(),
            per_minute: Gauge::default(),
            eta_seconds: Gauge::default(),
        };
        register(
            "navi_episodes_running",
            "episodes in progress in this process",
            m.running.clone(),
        );
        register(
            "navi_episodes_finished",
            "episodes finished, by outcome",
            m.finished.clone(),
        );
        register(
            "navi_episode_duration_seconds",
            "episode wall time, by outcome",
            m.episode_seconds.clone(),
        );
        register(
            "navi_sweep_jobs",
            "jobs of the sweep this worker serves, by state (queued, running, done, failed)",
            m.jobs.clone(),
        );
        register(
            "navi_sweep_episodes_per_minute",
            "episodes of the sweep finished a minute since this worker joined it",
            m.per_minute.clone(),
        );
        register(
            "navi_sweep_eta_seconds",
            "time the sweep's remaining jobs take at that pace (-1 before the first)",
            m.eta_seconds.clone(),
        );
        register(
            "navi_agent_call_retries",
            "calls of the loop tried again because the service was unavailable, by rpc",
            m.retries.clone(),
        );
        m
    })
}

/// Counts an episode as running until dropped.
pub struct Running;

impl Running {
    pub fn start() -> Running {
        metrics().running.inc();
        Running
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        metrics().running.dec();
    }
}

pub fn finished(outcome: &'static str, seconds: f64) {
    let m = metrics();
    let l = OutcomeLabel { outcome };
    m.finished.get_or_create(&l).inc();
    m.episode_seconds.get_or_create(&l).observe(seconds);
}

/// The sweep's pace as the worker sees it: episodes a minute and the time left.
pub fn sweep_pace(per_minute: f64, eta: Option<std::time::Duration>) {
    let m = metrics();
    m.per_minute.set(per_minute);
    m.eta_seconds
        .set(eta.map_or(-1, |d| i64::try_from(d.as_secs()).unwrap_or(i64::MAX)));
}

/// A call of the loop tried again (`agent::ports::CallPolicy`).
pub fn call_retried(rpc: &'static str) {
    metrics().retries.get_or_create(&RpcLabel { rpc }).inc();
}

pub fn jobs(p: &navi_store::Progress) {
    let m = metrics();
    for (state, n) in [
        ("queued", p.queued),
        ("running", p.running),
        ("done", p.done),
        ("failed", p.failed),
    ] {
        m.jobs
            .get_or_create(&StateLabel { state })
            .set(i64::try_from(n).unwrap_or(i64::MAX));
    }
}
