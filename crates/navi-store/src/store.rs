//! The [`Store`] trait and [`open`], which picks the implementation from a URL.

use crate::StoreError;
use crate::model::*;
use std::sync::Arc;
use std::time::Duration;

/// The orchestrator's durable state. Every method is one transaction; every write of a
/// job is fenced by its [`Lease`], so a worker whose lease was reclaimed can no
/// longer change anything.
#[async_trait::async_trait]
pub trait Store: Send + Sync {
    /// Which backend this is (`postgres`, `sqlite`).
    fn backend(&self) -> &'static str;

    /// Writes the sweep and all of its jobs (queued) in one transaction.
    async fn create_sweep(&self, spec: &SweepSpec) -> Result<SweepId, StoreError>;
    async fn sweep(&self, id: SweepId) -> Result<Sweep, StoreError>;
    /// The most recent sweeps first, at most `limit` (bounded).
    async fn sweeps(&self, limit: u32) -> Result<Vec<Sweep>, StoreError>;
    async fn progress(&self, sweep: SweepId) -> Result<Progress, StoreError>;
    /// Jobs of a sweep with id > `after`, in id order, at most `limit` (bounded).
    async fn jobs(&self, sweep: SweepId, after: JobId, limit: u32) -> Result<Vec<Job>, StoreError>;
    async fn job(&self, id: JobId) -> Result<Job, StoreError>;

    /// Claims one job of `sweep`: a queued one, or a running one whose lease expired,
    /// with attempts left. Counts the attempt. Jobs whose lease expired on their last
    /// attempt are marked failed (with a result row saying so). `None`: nothing to
    /// claim now.
    async fn claim(
        &self,
        sweep: SweepId,
        worker: &str,
        lease: Duration,
    ) -> Result<Option<Claim>, StoreError>;
    /// Extends the lease to now + `lease`; [`StoreError::LeaseLost`] when it is no
    /// longer this worker's.
    async fn heartbeat(&self, lease: &Lease, extend: Duration) -> Result<(), StoreError>;
    /// Gives the job back: queued again while attempts remain, else failed with a
    /// result row carrying `error`. Returns the job's new status.
    async fn release(&self, lease: &Lease, error: &str) -> Result<JobStatus, StoreError>;
    /// Writes the job's one result row (and the evaluator's trajectory, when given)
    /// and marks it done. A job that already has its result is left as it is
    /// ([`Completion::AlreadyRecorded`]); a lease taken over by another worker of an
    /// unfinished job is [`StoreError::LeaseLost`].
    async fn complete(
        &self,
        lease: &Lease,
        metrics: &EpisodeMetrics,
        trajectory: Option<&serde_json::Value>,
    ) -> Result<Completion, StoreError>;

    /// Commits every row of one cycle in one transaction: all of it, or nothing. A
    /// cycle number already committed for the job is a [`StoreError::Conflict`].
    async fn commit_cycle(&self, lease: &Lease, cycle: &CycleRow) -> Result<(), StoreError>;
    /// Removes cycles `from_cycle..` of the job with everything hanging off them (an
    /// attempt that restarts instead of resuming). Returns how many cycles went.
    async fn discard_cycles(&self, lease: &Lease, from_cycle: u32) -> Result<u64, StoreError>;
    /// The job's committed cycles in order (at most `MAX_CYCLES_PER_JOB`).
    async fn cycles(&self, job: JobId, detail: CycleDetail) -> Result<Vec<CycleRow>, StoreError>;
    async fn row_counts(&self, job: JobId) -> Result<RowCounts, StoreError>;

    /// Results of a sweep with job id > `after`, in job order, at most `limit`.
    async fn results(
        &self,
        sweep: SweepId,
        after: JobId,
        limit: u32,
    ) -> Result<Vec<ResultRow>, StoreError>;
    /// The evaluator's trajectory of a finished job (evaluation side only).
    async fn trajectory(&self, job: JobId) -> Result<Option<serde_json::Value>, StoreError>;
    async fn call_stats(&self, sweep: SweepId) -> Result<Vec<CallStat>, StoreError>;
    async fn timing_stats(&self, sweep: SweepId) -> Result<Vec<TimingStat>, StoreError>;
}

/// Opens (and migrates) the store at `url`: `postgres://...` / `postgresql://...`, or
/// `sqlite://PATH` (created when missing, with its folder).
pub async fn open(url: &str) -> Result<Arc<dyn Store>, StoreError> {
    if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Arc::new(crate::PgStore::open(url, 8).await?))
    } else if url.starts_with("sqlite:") {
        Ok(Arc::new(crate::SqliteStore::open(url).await?))
    } else {
        Err(StoreError::InvalidUrl(format!(
            "{url:?}: expected postgres://... or sqlite://PATH"
        )))
    }
}
