//! The one body of [`Store`], generic over the sqlx database: every statement is
//! written once (`$N` placeholders, which SQLite reads as well), and what really
//! differs between Postgres and SQLite is the [`Dialect`] of the store: the spelling
//! of a few words in the SQL ([`sql!`]), how a transaction opens, how a job is claimed
//! and a sweep's jobs are inserted, and how JSON and times are read back.

use crate::model::limits::{MAX_CYCLES_PER_JOB, MAX_PAGE_ROWS};
use crate::model::*;
use crate::validate::{self, ne_to_db, u32_of, u64_of};
use crate::{Store, StoreError};
use chrono::{DateTime, Utc};
use serde::de::DeserializeOwned;
use sqlx::{
    ColumnIndex, Database, Decode, Encode, Executor, IntoArguments, Pool, Row, Transaction, Type,
};
use std::collections::BTreeMap;
use std::time::Duration;

/// The columns of a job, in the order [`job`] reads them.
macro_rules! job_cols {
    () => {
        "id, sweep_id, split, episode_id, backbone, config_label, config, status, attempts, \
         max_attempts, worker, error"
    };
}

/// One statement in both dialects, spelt at compile time: string literals are common
/// SQL; the words between them are what differs. `now`: the current time
/// (`timestamptz` / unix milliseconds); `json`: a JSON parameter's cast (`jsonb` / the
/// TEXT it is); `uuid`: a lease token parameter's cast (`uuid` / TEXT); `lock`: the row
/// lock of a read that is written next (`FOR UPDATE` / none: SQLite's write
/// transactions hold the database); `(ms "$N")`: a duration in milliseconds, to add to
/// `now`. `S` is the [`Dialect`] in scope; its [`Spelling`] picks one.
macro_rules! sql {
    (@pg now) => { "now()" };
    (@sqlite now) => { "CAST(unixepoch('subsec') * 1000 AS INTEGER)" };
    (@pg json) => { "::jsonb" };
    (@pg uuid) => { "::uuid" };
    (@pg lock) => { " FOR UPDATE" };
    (@sqlite json) => { "" };
    (@sqlite uuid) => { "" };
    (@sqlite lock) => { "" };
    (@pg (ms $p:literal)) => { concat!("make_interval(secs => ", $p, "::float8 / 1000)") };
    (@sqlite (ms $p:literal)) => { $p };
    (@$dialect:ident $s:literal) => { $s };
    ($($part:tt)+) => {
        S::SPELLING.pick(concat!($(sql!(@pg $part)),+), concat!($(sql!(@sqlite $part)),+))
    };
}

/// The row values of a result given up on (no metrics).
pub(crate) const GIVE_UP: &str = "lease expired on the last attempt";

/// The two spellings of a statement written with [`sql!`].
#[derive(Clone, Copy)]
pub(crate) enum Spelling {
    Postgres,
    Sqlite,
}

impl Spelling {
    pub(crate) fn pick(self, pg: &'static str, sqlite: &'static str) -> &'static str {
        match self {
            Spelling::Postgres => pg,
            Spelling::Sqlite => sqlite,
        }
    }
}

/// A row of the store's database.
pub(crate) type DbRow<S> = <<S as Dialect>::DB as Database>::Row;

/// What differs between the databases, for the one body of [`Store`] (implemented by
/// [`crate::PgStore`] and [`crate::SqliteStore`]).
#[async_trait::async_trait]
pub(crate) trait Dialect: Send + Sync + 'static {
    type DB: Database<Row: Get>;
    /// [`Store::backend`].
    const NAME: &'static str;
    /// The statement that opens a (write) transaction.
    const BEGIN: &'static str;
    /// Which spelling of the statements of [`sql!`] this database reads.
    const SPELLING: Spelling;
    fn pool(&self) -> &Pool<Self::DB>;
    /// A JSON column, decoded.
    fn json<T: DeserializeOwned>(r: &DbRow<Self>, col: &str) -> Result<T, StoreError>;
    /// How many rows a statement changed.
    fn changed(r: &<Self::DB as Database>::QueryResult) -> u64;
    /// A time column.
    fn time(r: &DbRow<Self>, col: &str) -> Result<DateTime<Utc>, StoreError>;
    /// Inserts the (queued) jobs of sweep `id`; `configs` are their JSON configs.
    async fn insert_jobs(
        tx: &mut Transaction<'_, Self::DB>,
        id: SweepId,
        spec: &SweepSpec,
        configs: &[String],
    ) -> Result<(), StoreError>;
    /// Marks failed (with a give-up result) the running jobs of sweep `id` whose lease
    /// ran out on their last attempt, then takes one claimable job for `worker` under
    /// `token` for `lease_ms` and counts the attempt; the job's row ([`job_cols!`]).
    async fn claim(
        tx: &mut Transaction<'_, Self::DB>,
        id: SweepId,
        worker: &str,
        token: uuid::Uuid,
        lease_ms: i64,
    ) -> Result<Option<DbRow<Self>>, StoreError>;
}

/// The columns of a row as the store's types: integers of either width, the rest as
/// they are.
pub(crate) trait Get {
    fn int(&self, col: &str) -> Result<i64, StoreError>;
    fn text(&self, col: &str) -> Result<String, StoreError>;
    fn opt_text(&self, col: &str) -> Result<Option<String>, StoreError>;
    fn flag(&self, col: &str) -> Result<bool, StoreError>;
    fn float(&self, col: &str) -> Result<f64, StoreError>;
    fn opt_float(&self, col: &str) -> Result<Option<f64>, StoreError>;
    fn blob(&self, col: &str) -> Result<Vec<u8>, StoreError>;

    fn num(&self, col: &str) -> Result<u32, StoreError> {
        u32_of(col, self.int(col)?)
    }
    fn count(&self, col: &str) -> Result<u64, StoreError> {
        Ok(u64_of(self.int(col)?))
    }
}

impl<R: Row> Get for R
where
    for<'r> i64: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> i32: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> f64: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> bool: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> String: Decode<'r, R::Database> + Type<R::Database>,
    for<'r> Vec<u8>: Decode<'r, R::Database> + Type<R::Database>,
    for<'a> &'a str: ColumnIndex<R>,
{
    fn int(&self, col: &str) -> Result<i64, StoreError> {
        // Postgres keeps some counters in INTEGER columns; SQLite has one width.
        match self.try_get::<i64, _>(col) {
            Err(sqlx::Error::ColumnDecode { .. }) => Ok(self.try_get::<i32, _>(col)?.into()),
            v => Ok(v?),
        }
    }
    fn text(&self, col: &str) -> Result<String, StoreError> {
        Ok(self.try_get(col)?)
    }
    fn opt_text(&self, col: &str) -> Result<Option<String>, StoreError> {
        Ok(self.try_get(col)?)
    }
    fn flag(&self, col: &str) -> Result<bool, StoreError> {
        Ok(self.try_get(col)?)
    }
    fn float(&self, col: &str) -> Result<f64, StoreError> {
        Ok(self.try_get(col)?)
    }
    fn opt_float(&self, col: &str) -> Result<Option<f64>, StoreError> {
        Ok(self.try_get(col)?)
    }
    fn blob(&self, col: &str) -> Result<Vec<u8>, StoreError> {
        Ok(self.try_get(col)?)
    }
}

fn job<S: Dialect>(r: &DbRow<S>) -> Result<Job, StoreError> {
    Ok(Job {
        id: r.int("id")?,
        sweep_id: r.int("sweep_id")?,
        spec: JobSpec {
            split: r.text("split")?,
            episode_id: r.text("episode_id")?,
            backbone: r.text("backbone")?,
            config_label: r.text("config_label")?,
            config: S::json(r, "config")?,
        },
        status: validate::status(&r.text("status")?)?,
        attempts: r.num("attempts")?,
        max_attempts: r.num("max_attempts")?,
        worker: r.opt_text("worker")?,
        error: r.opt_text("error")?,
    })
}

fn sweep<S: Dialect>(r: &DbRow<S>) -> Result<Sweep, StoreError> {
    Ok(Sweep {
        id: r.int("id")?,
        label: r.text("label")?,
        config: S::json(r, "config")?,
        max_attempts: r.num("max_attempts")?,
        created_at: S::time(r, "created_at")?,
    })
}

/// Holds the job row for the rest of `tx` if `lease` is still its lease.
async fn hold<S: Dialect>(tx: &mut Transaction<'_, S::DB>, lease: &Lease) -> Result<(), StoreError>
where
    for<'c> &'c mut <S::DB as Database>::Connection: Executor<'c, Database = S::DB>,
    <S::DB as Database>::Arguments: IntoArguments<S::DB>,
    for<'q> i64: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> String: Encode<'q, S::DB> + Type<S::DB>,
{
    let held = sqlx::query(sql!(
        "SELECT id FROM jobs WHERE id = $1 AND lease_token = $2" uuid
        " AND status = 'running'" lock
    ))
    .bind(lease.job_id)
    .bind(lease.token.to_string())
    .fetch_optional(&mut **tx)
    .await?;
    match held {
        Some(_) => Ok(()),
        None => Err(StoreError::LeaseLost(lease.job_id)),
    }
}

#[async_trait::async_trait]
impl<S> Store for S
where
    S: Dialect,
    for<'c> &'c mut <S::DB as Database>::Connection: Executor<'c, Database = S::DB>,
    <S::DB as Database>::Arguments: IntoArguments<S::DB>,
    for<'q> i64: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> f64: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> bool: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> String: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> &'q str: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> &'q [u8]: Encode<'q, S::DB> + Type<S::DB>,
    for<'q> Option<f64>: Encode<'q, S::DB>,
    for<'q> Option<&'q str>: Encode<'q, S::DB>,
{
    fn backend(&self) -> &'static str {
        S::NAME
    }

    async fn create_sweep(&self, spec: &SweepSpec) -> Result<SweepId, StoreError> {
        let json = validate::sweep(spec)?;
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        let id = sqlx::query(sql!(
            "INSERT INTO sweeps (label, config, max_attempts, created_at) VALUES ($1, $2" json
            ", $3, " now ") RETURNING id"
        ))
        .bind(spec.label.as_str())
        .bind(json.config.as_str())
        .bind(i64::from(spec.max_attempts))
        .fetch_one(&mut *tx)
        .await?
        .int("id")?;
        S::insert_jobs(&mut tx, id, spec, &json.jobs).await?;
        tx.commit().await?;
        Ok(id)
    }

    async fn sweep(&self, id: SweepId) -> Result<Sweep, StoreError> {
        let r = sqlx::query(
            "SELECT id, label, config, max_attempts, created_at FROM sweeps WHERE id = $1",
        )
        .bind(id)
        .fetch_optional(self.pool())
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("sweep {id}")))?;
        sweep::<S>(&r)
    }

    async fn sweeps(&self, limit: u32) -> Result<Vec<Sweep>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, label, config, max_attempts, created_at FROM sweeps \
             ORDER BY id DESC LIMIT $1",
        )
        .bind(validate::page(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(sweep::<S>).collect()
    }

    async fn progress(&self, id: SweepId) -> Result<Progress, StoreError> {
        self.sweep(id).await?;
        let rows = sqlx::query(
            "SELECT status, count(*) AS n FROM jobs WHERE sweep_id = $1 GROUP BY status",
        )
        .bind(id)
        .fetch_all(self.pool())
        .await?;
        let mut p = Progress::default();
        for r in rows {
            let n = r.count("n")?;
            match validate::status(&r.text("status")?)? {
                JobStatus::Queued => p.queued = n,
                JobStatus::Running => p.running = n,
                JobStatus::Done => p.done = n,
                JobStatus::Failed => p.failed = n,
            }
        }
        Ok(p)
    }

    async fn jobs(&self, id: SweepId, after: JobId, limit: u32) -> Result<Vec<Job>, StoreError> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            job_cols!(),
            " FROM jobs WHERE sweep_id = $1 AND id > $2 ORDER BY id LIMIT $3"
        ))
        .bind(id)
        .bind(after)
        .bind(validate::page(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter().map(job::<S>).collect()
    }

    async fn job(&self, id: JobId) -> Result<Job, StoreError> {
        let r = sqlx::query(concat!("SELECT ", job_cols!(), " FROM jobs WHERE id = $1"))
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("job {id}")))?;
        job::<S>(&r)
    }

    async fn claim(
        &self,
        id: SweepId,
        worker: &str,
        lease: Duration,
    ) -> Result<Option<Claim>, StoreError> {
        validate::text("worker", worker)?;
        let lease_ms = validate::lease_ms(lease)?;
        let token = uuid::Uuid::new_v4();
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        let row = S::claim(&mut tx, id, worker, token, lease_ms).await?;
        tx.commit().await?;
        let Some(row) = row else { return Ok(None) };
        let job = job::<S>(&row)?;
        Ok(Some(Claim {
            lease: Lease {
                job_id: job.id,
                token,
                worker: worker.to_string(),
                attempt: job.attempts,
            },
            job,
        }))
    }

    async fn heartbeat(&self, lease: &Lease, extend: Duration) -> Result<(), StoreError> {
        let r = sqlx::query(sql!(
            "UPDATE jobs SET lease_expires_at = " now " + " (ms "$3") ", updated_at = " now
            " WHERE id = $1 AND lease_token = $2" uuid " AND status = 'running'"
        ))
        .bind(lease.job_id)
        .bind(lease.token.to_string())
        .bind(validate::lease_ms(extend)?)
        .execute(self.pool())
        .await?;
        if S::changed(&r) == 0 {
            return Err(StoreError::LeaseLost(lease.job_id));
        }
        Ok(())
    }

    async fn release(&self, lease: &Lease, error: &str) -> Result<JobStatus, StoreError> {
        validate::text("release error", error)?;
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        hold::<S>(&mut tx, lease).await?;
        let r = sqlx::query("SELECT attempts, max_attempts FROM jobs WHERE id = $1")
            .bind(lease.job_id)
            .fetch_one(&mut *tx)
            .await?;
        let attempts = r.int("attempts")?;
        let status = if attempts < r.int("max_attempts")? {
            JobStatus::Queued
        } else {
            sqlx::query(sql!(
                "INSERT INTO results (job_id, attempt, worker, success, oracle_success, ne_m, \
                 spl, ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, \
                 error, completed_at) \
                 VALUES ($1, $2, $3, false, false, NULL, 0, 0, 0, 0, 0, 0, 0, 'null'" json
                ", $4, " now ") ON CONFLICT (job_id) DO NOTHING"
            ))
            .bind(lease.job_id)
            .bind(attempts)
            .bind(lease.worker.as_str())
            .bind(error)
            .execute(&mut *tx)
            .await?;
            JobStatus::Failed
        };
        sqlx::query(sql!(
            "UPDATE jobs SET status = $2, error = $3, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = " now " WHERE id = $1"
        ))
        .bind(lease.job_id)
        .bind(status.as_str())
        .bind(error)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(status)
    }

    async fn complete(
        &self,
        lease: &Lease,
        m: &EpisodeMetrics,
        trajectory: Option<&serde_json::Value>,
    ) -> Result<Completion, StoreError> {
        let json = validate::metrics(m, trajectory)?;
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        let row = sqlx::query(sql!(
            "SELECT status, coalesce(lease_token = $2" uuid ", false) AS mine \
             FROM jobs WHERE id = $1" lock
        ))
        .bind(lease.job_id)
        .bind(lease.token.to_string())
        .fetch_optional(&mut *tx)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("job {}", lease.job_id)))?;
        let has_result =
            sqlx::query("SELECT EXISTS (SELECT 1 FROM results WHERE job_id = $1) AS x")
                .bind(lease.job_id)
                .fetch_one(&mut *tx)
                .await?
                .flag("x")?;
        if has_result {
            return Ok(Completion::AlreadyRecorded);
        }
        if row.text("status")? != "running" || !row.flag("mine")? {
            return Err(StoreError::LeaseLost(lease.job_id));
        }
        let inserted = sqlx::query(sql!(
            "INSERT INTO results (job_id, attempt, worker, success, oracle_success, ne_m, spl, \
             ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, error, \
             completed_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14" json ", $15, "
            now ") ON CONFLICT (job_id) DO NOTHING"
        ))
        .bind(lease.job_id)
        .bind(i64::from(lease.attempt))
        .bind(lease.worker.as_str())
        .bind(m.success)
        .bind(m.oracle_success)
        .bind(ne_to_db(m.ne_m))
        .bind(m.spl)
        .bind(ne_to_db(m.ndtw))
        .bind(m.path_length_m)
        .bind(i64::from(m.actions))
        .bind(m.wall_time_s)
        .bind(i64::from(m.vlm_calls))
        .bind(m.cost_usd)
        .bind(json.outcome.as_str())
        .bind(m.error.as_deref())
        .execute(&mut *tx)
        .await?;
        if S::changed(&inserted) == 0 {
            return Ok(Completion::AlreadyRecorded);
        }
        if let Some(t) = &json.trajectory {
            sqlx::query(sql!(
                "INSERT INTO evaluator_trajectories (job_id, trajectory) VALUES ($1, $2" json ")"
            ))
            .bind(lease.job_id)
            .bind(t.as_str())
            .execute(&mut *tx)
            .await?;
        }
        sqlx::query(sql!(
            "UPDATE jobs SET status = 'done', error = NULL, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = " now " WHERE id = $1"
        ))
        .bind(lease.job_id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Completion::Recorded)
    }

    async fn commit_cycle(&self, lease: &Lease, c: &CycleRow) -> Result<(), StoreError> {
        let json = validate::cycle(c)?;
        let (job_id, cycle) = (lease.job_id, i64::from(c.cycle));
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        hold::<S>(&mut tx, lease).await?;
        let r = sqlx::query(sql!(
            "INSERT INTO cycles (job_id, cycle, attempt, sub_goal_index, actions, snapshot, \
             committed_at) VALUES ($1, $2, $3, $4, $5" json ", $6" json ", " now
            ") ON CONFLICT DO NOTHING"
        ))
        .bind(job_id)
        .bind(cycle)
        .bind(i64::from(lease.attempt))
        .bind(i64::from(c.sub_goal_index))
        .bind(json.actions.as_str())
        .bind(json.snapshot.as_str())
        .execute(&mut *tx)
        .await?;
        if S::changed(&r) == 0 {
            return Err(StoreError::Conflict(format!(
                "cycle {} of job {job_id} is already committed",
                c.cycle
            )));
        }
        // Every row below starts with the cycle's key.
        let at = |stmt: &'static str| sqlx::query(stmt).bind(job_id).bind(cycle);
        for g in &c.sub_goals {
            at(
                "INSERT INTO sub_goals (job_id, cycle, idx, text, completion, terminal) \
                VALUES ($1, $2, $3, $4, $5, $6)",
            )
            .bind(i64::from(g.index))
            .bind(g.text.as_str())
            .bind(g.completion.as_str())
            .bind(g.terminal)
            .execute(&mut *tx)
            .await?;
        }
        // The JPEGs of a visit (views) or an edge (keyframes), in order.
        let frames: [(&'static str, Vec<&[Vec<u8>]>); 2] = [
            (
                "INSERT INTO views (job_id, cycle, visit_seq, view_index, jpeg) \
                 VALUES ($1, $2, $3, $4, $5)",
                c.visits.iter().map(|v| v.views_jpeg.as_slice()).collect(),
            ),
            (
                "INSERT INTO keyframes (job_id, cycle, edge_seq, frame_idx, jpeg) \
                 VALUES ($1, $2, $3, $4, $5)",
                c.edges
                    .iter()
                    .map(|e| e.keyframes_jpeg.as_slice())
                    .collect(),
            ),
        ];
        for (seq, v) in c.visits.iter().enumerate() {
            at("INSERT INTO visits (job_id, cycle, seq, anchor_id, kind) \
                VALUES ($1, $2, $3, $4, $5)")
            .bind(seq as i64)
            .bind(v.anchor_id.as_str())
            .bind(v.kind.as_str())
            .execute(&mut *tx)
            .await?;
        }
        for (seq, e) in c.edges.iter().enumerate() {
            at(sql!(
                "INSERT INTO edges (job_id, cycle, seq, from_anchor, to_anchor, actions) \
                 VALUES ($1, $2, $3, $4, $5, $6" json ")"
            ))
            .bind(seq as i64)
            .bind(e.from_anchor.as_str())
            .bind(e.to_anchor.as_str())
            .bind(json.edge_actions[seq].as_str())
            .execute(&mut *tx)
            .await?;
        }
        for (stmt, owners) in &frames {
            for (seq, jpegs) in owners.iter().enumerate() {
                for (i, jpeg) in jpegs.iter().enumerate() {
                    at(stmt)
                        .bind(seq as i64)
                        .bind(i as i64)
                        .bind(jpeg.as_slice())
                        .execute(&mut *tx)
                        .await?;
                }
            }
        }
        for (seq, d) in c.decisions.iter().enumerate() {
            at(
                "INSERT INTO decisions (job_id, cycle, seq, kind, outcome, rationale) \
                VALUES ($1, $2, $3, $4, $5, $6)",
            )
            .bind(seq as i64)
            .bind(d.kind.as_str())
            .bind(d.outcome.as_str())
            .bind(d.rationale.as_str())
            .execute(&mut *tx)
            .await?;
        }
        for (seq, k) in c.calls.iter().enumerate() {
            at(
                "INSERT INTO vlm_calls (job_id, cycle, seq, call, backbone, model, \
                prompt_version, latency_ms, input_tokens, output_tokens, cost_usd, cache_hit) \
                VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12)",
            )
            .bind(seq as i64)
            .bind(k.call.as_str())
            .bind(k.backbone.as_str())
            .bind(k.model.as_str())
            .bind(k.prompt_version.as_str())
            .bind(i64::from(k.latency_ms))
            .bind(i64::from(k.input_tokens))
            .bind(i64::from(k.output_tokens))
            .bind(k.cost_usd)
            .bind(k.cache_hit)
            .execute(&mut *tx)
            .await?;
        }
        for (seq, t) in c.timings.iter().enumerate() {
            at(
                "INSERT INTO timings (job_id, cycle, seq, phase, wall_ms, steps) \
                VALUES ($1, $2, $3, $4, $5, $6)",
            )
            .bind(seq as i64)
            .bind(t.phase.as_str())
            .bind(i64::from(t.wall_ms))
            .bind(i64::from(t.steps))
            .execute(&mut *tx)
            .await?;
        }
        // Anchors last: an anchor id the job already has fails the whole cycle.
        for a in &c.anchors {
            at(
                "INSERT INTO anchors (job_id, cycle, anchor_id, description, descriptor) \
                VALUES ($1, $2, $3, $4, $5)",
            )
            .bind(a.anchor_id.as_str())
            .bind(a.description.as_str())
            .bind(a.descriptor.as_slice())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn discard_cycles(&self, lease: &Lease, from_cycle: u32) -> Result<u64, StoreError> {
        let mut tx = self.pool().begin_with(S::BEGIN).await?;
        hold::<S>(&mut tx, lease).await?;
        let r = sqlx::query("DELETE FROM cycles WHERE job_id = $1 AND cycle >= $2")
            .bind(lease.job_id)
            .bind(i64::from(from_cycle))
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(S::changed(&r))
    }

    async fn cycles(
        &self,
        job_id: JobId,
        detail: CycleDetail,
    ) -> Result<Vec<CycleRow>, StoreError> {
        let rows = sqlx::query(
            "SELECT cycle, sub_goal_index, actions, snapshot FROM cycles WHERE job_id = $1 \
             ORDER BY cycle LIMIT $2",
        )
        .bind(job_id)
        .bind(i64::from(MAX_CYCLES_PER_JOB))
        .fetch_all(self.pool())
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        let mut at = BTreeMap::new();
        for r in &rows {
            let cycle = r.int("cycle")?;
            at.insert(cycle, out.len());
            out.push(CycleRow {
                cycle: u32_of("cycle", cycle)?,
                sub_goal_index: r.num("sub_goal_index")?,
                actions: S::json(r, "actions")?,
                snapshot: S::json(r, "snapshot")?,
                ..CycleRow::default()
            });
        }
        if detail == CycleDetail::Resume || out.is_empty() {
            return Ok(out);
        }
        // The rows hanging off the cycles, each table in one query, each row added to
        // its cycle by `add`.
        let of = |stmt: &'static str| sqlx::query(stmt).bind(job_id).fetch_all(self.pool());
        type Add<'a, S> = &'a dyn Fn(&mut CycleRow, &DbRow<S>) -> Result<(), StoreError>;
        let fill = |out: &mut Vec<CycleRow>, rows: Vec<DbRow<S>>, add: Add<S>| {
            rows.iter().try_for_each(|r| {
                let cycle = r.int("cycle")?;
                let slot = at
                    .get(&cycle)
                    .copied()
                    .ok_or_else(|| StoreError::Corrupt(format!("row of missing cycle {cycle}")))?;
                add(&mut out[slot], r)
            })
        };
        let sql = "SELECT cycle, idx, text, completion, terminal FROM sub_goals \
                   WHERE job_id = $1 ORDER BY idx";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.sub_goals.push(SubGoalRow {
                index: r.num("idx")?,
                text: r.text("text")?,
                completion: r.text("completion")?,
                terminal: r.flag("terminal")?,
            });
            Ok(())
        })?;
        let sql = "SELECT cycle, anchor_id, description, descriptor FROM anchors \
                   WHERE job_id = $1 ORDER BY cycle, anchor_id";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.anchors.push(AnchorRow {
                anchor_id: r.text("anchor_id")?,
                description: r.text("description")?,
                descriptor: r.blob("descriptor")?,
            });
            Ok(())
        })?;
        let sql = "SELECT cycle, anchor_id, kind FROM visits WHERE job_id = $1 \
                   ORDER BY cycle, seq";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.visits.push(VisitRow {
                anchor_id: r.text("anchor_id")?,
                kind: r.text("kind")?,
                views_jpeg: Vec::new(),
            });
            Ok(())
        })?;
        let sql = "SELECT cycle, from_anchor, to_anchor, actions FROM edges \
                   WHERE job_id = $1 ORDER BY cycle, seq";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.edges.push(EdgeRow {
                from_anchor: r.text("from_anchor")?,
                to_anchor: r.text("to_anchor")?,
                actions: S::json(r, "actions")?,
                keyframes_jpeg: Vec::new(),
            });
            Ok(())
        })?;
        // The JPEGs of the visits (views) and of the edges (keyframes), in order.
        type Jpegs = fn(&mut CycleRow, usize) -> Option<&mut Vec<Vec<u8>>>;
        let frames: [(&'static str, Jpegs, &str); 2] = [
            (
                "SELECT cycle, visit_seq AS owner, jpeg FROM views WHERE job_id = $1 \
                 ORDER BY cycle, visit_seq, view_index",
                |c, i| c.visits.get_mut(i).map(|v| &mut v.views_jpeg),
                "view of a missing visit",
            ),
            (
                "SELECT cycle, edge_seq AS owner, jpeg FROM keyframes WHERE job_id = $1 \
                 ORDER BY cycle, edge_seq, frame_idx",
                |c, i| c.edges.get_mut(i).map(|e| &mut e.keyframes_jpeg),
                "keyframe of a missing edge",
            ),
        ];
        for (sql, jpegs, missing) in frames {
            fill(&mut out, of(sql).await?, &|c, r| {
                usize::try_from(r.int("owner")?)
                    .ok()
                    .and_then(|i| jpegs(c, i))
                    .ok_or_else(|| StoreError::Corrupt(missing.into()))?
                    .push(r.blob("jpeg")?);
                Ok(())
            })?;
        }
        let sql = "SELECT cycle, kind, outcome, rationale FROM decisions WHERE job_id = $1 \
                   ORDER BY cycle, seq";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.decisions.push(DecisionRow {
                kind: r.text("kind")?,
                outcome: r.text("outcome")?,
                rationale: r.text("rationale")?,
            });
            Ok(())
        })?;
        let sql = "SELECT cycle, call, backbone, model, prompt_version, latency_ms, \
                   input_tokens, output_tokens, cost_usd, cache_hit FROM vlm_calls \
                   WHERE job_id = $1 ORDER BY cycle, seq";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.calls.push(CallRow {
                call: r.text("call")?,
                backbone: r.text("backbone")?,
                model: r.text("model")?,
                prompt_version: r.text("prompt_version")?,
                latency_ms: r.num("latency_ms")?,
                input_tokens: r.num("input_tokens")?,
                output_tokens: r.num("output_tokens")?,
                cost_usd: r.float("cost_usd")?,
                cache_hit: r.flag("cache_hit")?,
            });
            Ok(())
        })?;
        let sql = "SELECT cycle, phase, wall_ms, steps FROM timings WHERE job_id = $1 \
                   ORDER BY cycle, seq";
        fill(&mut out, of(sql).await?, &|c, r| {
            c.timings.push(TimingRow {
                phase: r.text("phase")?,
                wall_ms: r.num("wall_ms")?,
                steps: r.num("steps")?,
            });
            Ok(())
        })?;
        Ok(out)
    }

    async fn row_counts(&self, job_id: JobId) -> Result<RowCounts, StoreError> {
        let r = sqlx::query(
            "SELECT (SELECT count(*) FROM cycles WHERE job_id = $1) AS cycles, \
             (SELECT count(*) FROM sub_goals WHERE job_id = $1) AS sub_goals, \
             (SELECT count(*) FROM anchors WHERE job_id = $1) AS anchors, \
             (SELECT count(*) FROM visits WHERE job_id = $1) AS visits, \
             (SELECT count(*) FROM views WHERE job_id = $1) AS views, \
             (SELECT count(*) FROM edges WHERE job_id = $1) AS edges, \
             (SELECT count(*) FROM keyframes WHERE job_id = $1) AS keyframes, \
             (SELECT count(*) FROM decisions WHERE job_id = $1) AS decisions, \
             (SELECT count(*) FROM vlm_calls WHERE job_id = $1) AS calls, \
             (SELECT count(*) FROM timings WHERE job_id = $1) AS timings",
        )
        .bind(job_id)
        .fetch_one(self.pool())
        .await?;
        Ok(RowCounts {
            cycles: r.count("cycles")?,
            sub_goals: r.count("sub_goals")?,
            anchors: r.count("anchors")?,
            visits: r.count("visits")?,
            views: r.count("views")?,
            edges: r.count("edges")?,
            keyframes: r.count("keyframes")?,
            decisions: r.count("decisions")?,
            calls: r.count("calls")?,
            timings: r.count("timings")?,
        })
    }

    async fn results(
        &self,
        id: SweepId,
        after: JobId,
        limit: u32,
    ) -> Result<Vec<ResultRow>, StoreError> {
        let rows = sqlx::query(
            "SELECT j.id, j.sweep_id, j.split, j.episode_id, j.backbone, j.config_label, \
             j.config, j.status, j.attempts, j.max_attempts, j.worker AS worker, j.error, \
             r.attempt, r.worker AS result_worker, r.success, r.oracle_success, r.ne_m, r.spl, \
             r.ndtw, r.path_length_m, r.actions, r.wall_time_s, r.vlm_calls, r.cost_usd, \
             r.outcome, r.error AS result_error, r.completed_at \
             FROM results r JOIN jobs j ON j.id = r.job_id \
             WHERE j.sweep_id = $1 AND r.job_id > $2 ORDER BY r.job_id LIMIT $3",
        )
        .bind(id)
        .bind(after)
        .bind(validate::page(limit))
        .fetch_all(self.pool())
        .await?;
        rows.iter()
            .map(|r| {
                Ok(ResultRow {
                    job: job::<S>(r)?,
                    attempt: r.num("attempt")?,
                    worker: r.text("result_worker")?,
                    metrics: EpisodeMetrics {
                        success: r.flag("success")?,
                        oracle_success: r.flag("oracle_success")?,
                        ne_m: r.opt_float("ne_m")?.unwrap_or(f64::NAN),
                        spl: r.float("spl")?,
                        ndtw: r.opt_float("ndtw")?.unwrap_or(f64::NAN),
                        path_length_m: r.float("path_length_m")?,
                        actions: r.num("actions")?,
                        wall_time_s: r.float("wall_time_s")?,
                        vlm_calls: r.num("vlm_calls")?,
                        cost_usd: r.float("cost_usd")?,
                        outcome: S::json(r, "outcome")?,
                        error: r.opt_text("result_error")?,
                    },
                    completed_at: S::time(r, "completed_at")?,
                })
            })
            .collect()
    }

    async fn trajectory(&self, job_id: JobId) -> Result<Option<serde_json::Value>, StoreError> {
        sqlx::query("SELECT trajectory FROM evaluator_trajectories WHERE job_id = $1")
            .bind(job_id)
            .fetch_optional(self.pool())
            .await?
            .map(|r| S::json(&r, "trajectory"))
            .transpose()
    }

    async fn call_stats(&self, id: SweepId) -> Result<Vec<CallStat>, StoreError> {
        let rows = sqlx::query(
            "SELECT j.backbone, j.config_label, c.call, c.model, count(*) AS calls, \
             CAST(sum(CASE WHEN c.cache_hit THEN 1 ELSE 0 END) AS BIGINT) AS cache_hits, \
             CAST(sum(c.input_tokens) AS BIGINT) AS input_tokens, \
             CAST(sum(c.output_tokens) AS BIGINT) AS output_tokens, \
             CAST(sum(c.cost_usd) AS DOUBLE PRECISION) AS cost_usd, \
             CAST(sum(c.latency_ms) AS BIGINT) AS total_latency_ms, \
             max(c.latency_ms) AS max_latency_ms \
             FROM vlm_calls c JOIN jobs j ON j.id = c.job_id WHERE j.sweep_id = $1 \
             GROUP BY j.backbone, j.config_label, c.call, c.model \
             ORDER BY j.backbone, j.config_label, c.call, c.model LIMIT $2",
        )
        .bind(id)
        .bind(i64::from(MAX_PAGE_ROWS))
        .fetch_all(self.pool())
        .await?;
        rows.iter()
            .map(|r| {
                Ok(CallStat {
                    backbone: r.text("backbone")?,
                    config_label: r.text("config_label")?,
                    call: r.text("call")?,
                    model: r.text("model")?,
                    calls: r.count("calls")?,
                    cache_hits: r.count("cache_hits")?,
                    input_tokens: r.count("input_tokens")?,
                    output_tokens: r.count("output_tokens")?,
                    cost_usd: r.float("cost_usd")?,
                    total_latency_ms: r.count("total_latency_ms")?,
                    max_latency_ms: r.count("max_latency_ms")?,
                })
            })
            .collect()
    }

    async fn timing_stats(&self, id: SweepId) -> Result<Vec<TimingStat>, StoreError> {
        let rows = sqlx::query(
            "SELECT j.backbone, j.config_label, t.phase, count(*) AS n, \
             CAST(sum(t.wall_ms) AS BIGINT) AS total_ms, max(t.wall_ms) AS max_ms, \
             CAST(sum(t.steps) AS BIGINT) AS steps \
             FROM timings t JOIN jobs j ON j.id = t.job_id WHERE j.sweep_id = $1 \
             GROUP BY j.backbone, j.config_label, t.phase \
             ORDER BY j.backbone, j.config_label, t.phase LIMIT $2",
        )
        .bind(id)
        .bind(i64::from(MAX_PAGE_ROWS))
        .fetch_all(self.pool())
        .await?;
        rows.iter()
            .map(|r| {
                Ok(TimingStat {
                    backbone: r.text("backbone")?,
                    config_label: r.text("config_label")?,
                    phase: r.text("phase")?,
                    count: r.count("n")?,
                    total_ms: r.count("total_ms")?,
                    max_ms: r.count("max_ms")?,
                    steps: r.count("steps")?,
                })
            })
            .collect()
    }
}
