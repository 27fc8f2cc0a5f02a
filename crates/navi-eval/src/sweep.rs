//! Sweeps: episodes x backbones x configurations as durable jobs in the store, and the
//! [`Worker`] that claims them, runs each through the runner (the loop, then the
//! Evaluator), commits every cycle through the orchestrator's [`StoreSink`], and
//! writes the one result row. Any number of workers, in any number of processes, share one sweep; a job
//! whose worker died is claimed again when its lease expires and resumed from its
//! last committed cycle.
//!
//! The loop sees none of this: it gets a
//! [`CycleSink`](navi_orchestrator::record::CycleSink) and, on resume, its own
//! committed records back.

use crate::progress::Progress;
use crate::runner::{self, EpisodeResult};
use navi_orchestrator::agent::{AgentConfig, Services};
use navi_orchestrator::record::{StoreSink, StoredCycleError, cycle_record};
use navi_proto::v1::environment_client::EnvironmentClient;
use navi_proto::v1::evaluator_client::EvaluatorClient;
use navi_service::runner::Channel;
use navi_store::{
    Claim, Completion, CycleDetail, EpisodeMetrics, JobSpec, Lease, Store, StoreError, SweepId,
    SweepSpec,
};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("invalid sweep: {0}")]
    Invalid(String),
    #[error(transparent)]
    Record(#[from] StoredCycleError),
}

/// One configuration of the loop: a label and the [`AgentConfig`] fields it sets.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Configuration {
    pub label: String,
    pub params: serde_json::Value,
}

impl Configuration {
    /// The hop-budget ablation: `hops=N`.
    pub fn hops(hops: u32) -> Configuration {
        Configuration {
            label: format!("hops={hops}"),
            params: serde_json::json!({ "hops": hops }),
        }
    }

    /// The paper's "w/o anchor graph and recovery" row: `hops=none` (no visits, no
    /// association, no backtracking).
    pub fn no_graph() -> Configuration {
        Configuration {
            label: "hops=none".into(),
            params: serde_json::json!({ "hops": 0, "graph": false }),
        }
    }

    /// Sets one more loop parameter (and names it in the label).
    pub fn with(mut self, key: &str, value: serde_json::Value) -> Configuration {
        self.label = format!("{},{key}={value}", self.label);
        if let Some(map) = self.params.as_object_mut() {
            map.insert(key.to_string(), value);
        }
        self
    }
}

/// The loop parameters of a job: the defaults, overridden by `params` (unknown keys
/// are an error), with `backbone`.
pub fn agent_config(backbone: &str, params: &serde_json::Value) -> Result<AgentConfig, SweepError> {
    let mut base = serde_json::to_value(AgentConfig::default())
        .map_err(|e| SweepError::Invalid(e.to_string()))?;
    let (Some(map), Some(over)) = (base.as_object_mut(), params.as_object()) else {
        return Err(SweepError::Invalid(format!(
            "configuration must be an object, got {params}"
        )));
    };
    for (k, v) in over {
        if k == "backbone" || !map.contains_key(k) {
            return Err(SweepError::Invalid(format!(
                "unknown loop parameter {k:?} (known: {})",
                map.keys()
                    .filter(|k| *k != "backbone")
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        map.insert(k.clone(), v.clone());
    }
    map.insert("backbone".into(), serde_json::json!(backbone));
    serde_json::from_value(base).map_err(|e| SweepError::Invalid(format!("configuration: {e}")))
}

/// What a sweep is made of, before it is in the store.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    pub label: String,
    pub split: String,
    pub episode_ids: Vec<String>,
    pub backbones: Vec<String>,
    pub configurations: Vec<Configuration>,
    /// What workers need to set their environment up (opaque to the queue).
    pub setup: serde_json::Value,
    pub max_attempts: u32,
}

impl SweepPlan {
    /// One job per episode x backbone x configuration, each configuration checked.
    pub fn spec(&self) -> Result<SweepSpec, SweepError> {
        if self.episode_ids.is_empty()
            || self.backbones.is_empty()
            || self.configurations.is_empty()
        {
            return Err(SweepError::Invalid(
                "a sweep needs episodes, backbones and configurations".into(),
            ));
        }
        let mut jobs = Vec::new();
        for backbone in &self.backbones {
            for c in &self.configurations {
                agent_config(backbone, &c.params)?;
                for ep in &self.episode_ids {
                    jobs.push(JobSpec {
                        split: self.split.clone(),
                        episode_id: ep.clone(),
                        backbone: backbone.clone(),
                        config_label: c.label.clone(),
                        config: c.params.clone(),
                    });
                }
            }
        }
        Ok(SweepSpec {
            label: self.label.clone(),
            config: self.setup.clone(),
            max_attempts: self.max_attempts,
            jobs,
        })
    }
}

/// The store's result row of a scored episode.
pub fn metrics_of(r: &EpisodeResult) -> EpisodeMetrics {
    EpisodeMetrics {
        success: r.success,
        oracle_success: r.oracle_success,
        ne_m: r.ne_m,
        spl: r.spl,
        ndtw: r.ndtw,
        path_length_m: r.path_length_m,
        actions: r.actions,
        wall_time_s: r.wall_time_s,
        vlm_calls: r.outcome.vlm_calls,
        cost_usd: r.outcome.cost_usd,
        outcome: {
            let mut o = serde_json::to_value(&r.outcome).unwrap_or(serde_json::Value::Null);
            // Evaluator-side facts ride beside the loop's account, for the report's
            // failure ladder; nothing on the agent side reads results.
            if let Some(map) = o.as_object_mut() {
                map.insert(
                    "evaluation".into(),
                    serde_json::json!({
                        "failure": r.failure.map(|f| f.name()),
                        "start_distance_m": r.start_distance_m,
                        "stop_called": r.stop_called,
                        "max_actions": r.max_actions,
                    }),
                );
            }
            o
        },
        error: r.error.clone(),
    }
}

/// How a worker runs.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Unique per worker; recorded with each claim and result.
    pub worker_id: String,
    pub sweep: SweepId,
    /// Episodes this worker runs at once.
    pub concurrency: usize,
    /// How long a claim holds without a heartbeat.
    pub lease: Duration,
    /// Heartbeat period; well under `lease`.
    pub heartbeat: Duration,
    /// How long to wait before looking again when nothing is claimable but other
    /// workers still hold jobs.
    pub idle_poll: Duration,
}

impl WorkerConfig {
    pub fn new(worker_id: impl Into<String>, sweep: SweepId) -> WorkerConfig {
        WorkerConfig {
            worker_id: worker_id.into(),
            sweep,
            concurrency: 2,
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(10),
            idle_poll: Duration::from_millis(500),
        }
    }

    /// Checks the bounds (also done by [`Worker::new`]).
    pub fn check(&self) -> Result<(), SweepError> {
        if !(1..=64).contains(&self.concurrency) {
            return Err(SweepError::Invalid(format!(
                "worker concurrency must be 1..=64, got {}",
                self.concurrency
            )));
        }
        if self.heartbeat.is_zero() || self.heartbeat * 2 > self.lease {
            return Err(SweepError::Invalid(format!(
                "the heartbeat ({:?}) must be at most half the lease ({:?})",
                self.heartbeat, self.lease
            )));
        }
        if self.worker_id.is_empty() || self.worker_id.len() > 128 {
            return Err(SweepError::Invalid(
                "worker id must be 1..=128 bytes".into(),
            ));
        }
        Ok(())
    }
}

/// What a worker did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct WorkerReport {
    pub worker_id: String,
    pub claimed: u32,
    /// Result rows this worker wrote.
    pub completed: u32,
    /// Of those claimed, how many resumed committed cycles of an earlier attempt.
    pub resumed: u32,
    /// Finished, but another worker had written the result first.
    pub already_recorded: u32,
    /// Lost the lease while running (another worker took the job over).
    pub lost: u32,
    /// Handed back to the queue (a failure of this worker, or shutdown).
    pub released: u32,
}

enum JobEnd {
    Completed {
        resumed: bool,
        success: bool,
        errored: bool,
    },
    AlreadyRecorded,
    Lost,
    Released,
}

/// Claims jobs of one sweep and runs them until the sweep is finished.
#[derive(Clone)]
pub struct Worker {
    store: Arc<dyn Store>,
    env: EnvironmentClient<Channel>,
    eval: EvaluatorClient<Channel>,
    services: Services,
    cfg: WorkerConfig,
    /// This worker's episodes as they start and finish.
    progress: Arc<Progress>,
}

impl Worker {
    /// Reports this worker's episodes to `progress` (a live line, say).
    pub fn with_progress(mut self, progress: Arc<Progress>) -> Self {
        self.progress = progress;
        self
    }

    pub fn new(
        store: Arc<dyn Store>,
        env: EnvironmentClient<Channel>,
        eval: EvaluatorClient<Channel>,
        services: Services,
        cfg: WorkerConfig,
    ) -> Result<Worker, SweepError> {
        cfg.check()?;
        Ok(Worker {
            store,
            env,
            eval,
            services,
            cfg,
            progress: Arc::new(Progress::new(0)),
        })
    }

    /// Runs until no job of the sweep is queued or running, or `shutdown` resolves
    /// (the jobs in flight are then handed back to the queue).
    pub async fn run(
        &self,
        shutdown: impl std::future::Future<Output = ()>,
    ) -> Result<WorkerReport, SweepError> {
        let mut report = WorkerReport {
            worker_id: self.cfg.worker_id.clone(),
            ..WorkerReport::default()
        };
        let mut tasks = tokio::task::JoinSet::new();
        let mut leases: HashMap<tokio::task::Id, Lease> = HashMap::new();
        let at_start = self.store.progress(self.cfg.sweep).await?;
        let done_before = (at_start.done + at_start.failed) as usize;
        tokio::pin!(shutdown);
        loop {
            // Fill the free slots.
            while tasks.len() < self.cfg.concurrency {
                let Some(claim) = self
                    .store
                    .claim(self.cfg.sweep, &self.cfg.worker_id, self.cfg.lease)
                    .await?
                else {
                    break;
                };
                report.claimed += 1;
                self.progress.started_one();
                tracing::info!(
                    worker = %self.cfg.worker_id,
                    job_id = claim.job.id,
                    episode_id = %claim.job.spec.episode_id,
                    attempt = claim.lease.attempt,
                    "claimed"
                );
                let lease = claim.lease.clone();
                let handle = tasks.spawn(self.clone().run_job(claim));
                leases.insert(handle.id(), lease);
            }
            let progress = self.store.progress(self.cfg.sweep).await?;
            navi_orchestrator::metrics::jobs(&progress);
            let pace = self.progress.of_sweep(&progress, done_before);
            navi_orchestrator::metrics::sweep_pace(
                pace.per_minute(self.progress.elapsed()),
                pace.eta(self.progress.elapsed()),
            );
            if tasks.is_empty() && progress.finished() {
                return Ok(report);
            }
            tokio::select! {
                Some(done) = tasks.join_next_with_id() => {
                    match done {
                        Ok((id, end)) => {
                            leases.remove(&id);
                            let completed = matches!(end, JobEnd::Completed { .. });
                            match end {
                                JobEnd::Completed { resumed, success, errored } => {
                                    report.completed += 1;
                                    report.resumed += u32::from(resumed);
                                    self.progress.finished_one(success, errored);
                                }
                                JobEnd::AlreadyRecorded => report.already_recorded += 1,
                                JobEnd::Lost => report.lost += 1,
                                JobEnd::Released => report.released += 1,
                            }
                            if !completed {
                                self.progress.abandoned_one();
                            }
                        }
                        Err(e) => {
                            // A panicking job: give it back so that it is retried.
                            self.progress.abandoned_one();
                            if let Some(lease) = leases.remove(&e.id()) {
                                tracing::error!(job_id = lease.job_id, error = %e, "job task failed");
                                if let Err(e) = self.store.release(&lease, &format!("worker task failed: {e}")).await {
                                    tracing::warn!(job_id = lease.job_id, error = %e, "release failed");
                                }
                                report.released += 1;
                            }
                        }
                    }
                }
                () = tokio::time::sleep(self.cfg.idle_poll), if tasks.len() < self.cfg.concurrency => {}
                () = &mut shutdown => {
                    tasks.abort_all();
                    while tasks.join_next().await.is_some() {}
                    for lease in leases.values() {
                        match self.store.release(lease, "worker shut down").await {
                            Ok(_) => report.released += 1,
                            Err(e) => tracing::warn!(job_id = lease.job_id, error = %e, "release failed"),
                        }
                    }
                    return Ok(report);
                }
            }
        }
    }

    /// One job: heartbeats on an interval while the episode runs; the episode is
    /// abandoned the moment the lease is lost.
    async fn run_job(self, claim: Claim) -> JobEnd {
        let lease = claim.lease.clone();
        let store = self.store.clone();
        let (every, extend) = (self.cfg.heartbeat, self.cfg.lease);
        let heartbeat = async {
            let mut tick = tokio::time::interval(every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            tick.tick().await;
            loop {
                tick.tick().await;
                match store.heartbeat(&lease, extend).await {
                    Ok(()) => {}
                    Err(e) if e.is_lease_lost() => return,
                    Err(e) => tracing::warn!(job_id = lease.job_id, error = %e, "heartbeat failed"),
                }
            }
        };
        tokio::select! {
            end = self.execute(claim) => end,
            () = heartbeat => {
                tracing::warn!(job_id = lease.job_id, "lease lost: abandoning the episode");
                JobEnd::Lost
            }
        }
    }

    async fn execute(&self, claim: Claim) -> JobEnd {
        let lease = claim.lease.clone();
        match self.execute_inner(claim).await {
            Ok(end) => end,
            Err(e) if matches!(&e, SweepError::Store(s) if s.is_lease_lost()) => JobEnd::Lost,
            Err(e) => {
                tracing::warn!(job_id = lease.job_id, error = %e, "job failed; handing it back");
                match self.store.release(&lease, &e.to_string()).await {
                    Ok(_) => JobEnd::Released,
                    Err(e) if e.is_lease_lost() => JobEnd::Lost,
                    Err(e) => {
                        tracing::warn!(job_id = lease.job_id, error = %e, "release failed");
                        JobEnd::Released
                    }
                }
            }
        }
    }

    async fn execute_inner(&self, claim: Claim) -> Result<JobEnd, SweepError> {
        let job = &claim.job;
        let cfg = agent_config(&job.spec.backbone, &job.spec.config)?;
        let mut resume = Vec::new();
        if claim.lease.attempt > 1 {
            let rows = self.store.cycles(job.id, CycleDetail::Full).await?;
            if runner::LOOP_RESUMES {
                resume = rows
                    .iter()
                    .map(cycle_record)
                    .collect::<Result<Vec<_>, _>>()?;
            } else if !rows.is_empty() {
                self.store.discard_cycles(&claim.lease, 0).await?;
            }
        }
        let resumed = !resume.is_empty();
        let mut sink = StoreSink::new(self.store.clone(), claim.lease.clone());
        let run = runner::run_one_recorded(
            self.env.clone(),
            self.eval.clone(),
            self.services.clone(),
            &job.spec.split,
            &job.spec.episode_id,
            &cfg,
            &mut sink,
            &resume,
        )
        .await;
        if run.transient && claim.lease.attempt < job.max_attempts {
            // A service went away under the episode: the next claim resumes it from
            // the cycles committed so far instead of recording a failure.
            let error = run.result.error.clone().unwrap_or_default();
            tracing::warn!(job_id = job.id, error = %error, "service outage; handing the job back");
            self.store.release(&claim.lease, &error).await?;
            return Ok(JobEnd::Released);
        }
        let metrics = metrics_of(&run.result);
        Ok(
            match self
                .store
                .complete(&claim.lease, &metrics, run.trajectory.as_ref())
                .await?
            {
                Completion::Recorded => {
                    tracing::info!(
                        worker = %self.cfg.worker_id,
                        job_id = job.id,
                        success = run.result.success,
                        error = run.result.error.as_deref().unwrap_or(""),
                        "completed"
                    );
                    JobEnd::Completed {
                        resumed,
                        success: run.result.success && run.result.error.is_none(),
                        errored: run.result.error.is_some(),
                    }
                }
                Completion::AlreadyRecorded => JobEnd::AlreadyRecorded,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configurations_override_known_loop_parameters_only() {
        let c = Configuration::hops(2).with("max_cycles", serde_json::json!(5));
        assert_eq!(c.label, "hops=2,max_cycles=5");
        let cfg = agent_config("emulator", &c.params).expect("config");
        assert_eq!(
            (cfg.backbone.as_str(), cfg.hops, cfg.max_cycles),
            ("emulator", 2, 5)
        );
        assert_eq!(
            cfg.segment_max_steps,
            AgentConfig::default().segment_max_steps
        );
        for bad in [
            serde_json::json!({ "hopz": 1 }),
            serde_json::json!({ "backbone": "x" }),
            serde_json::json!({ "hops": "one" }),
            serde_json::json!([1]),
        ] {
            assert!(agent_config("b", &bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_plan_is_episodes_by_backbones_by_configurations() {
        let plan = SweepPlan {
            label: "t".into(),
            split: "val_unseen".into(),
            episode_ids: vec!["0".into(), "1".into(), "2".into()],
            backbones: vec!["a".into(), "b".into()],
            configurations: (0..4).map(Configuration::hops).collect(),
            setup: serde_json::json!({}),
            max_attempts: 3,
        };
        let spec = plan.spec().expect("spec");
        assert_eq!(spec.jobs.len(), 3 * 2 * 4);
        let distinct: std::collections::HashSet<_> = spec
            .jobs
            .iter()
            .map(|j| (&j.episode_id, &j.backbone, &j.config_label))
            .collect();
        assert_eq!(distinct.len(), spec.jobs.len());
        let mut bad = plan.clone();
        bad.configurations = vec![Configuration {
            label: "x".into(),
            params: serde_json::json!({ "nope": 1 }),
        }];
        assert!(bad.spec().is_err());
    }
}
