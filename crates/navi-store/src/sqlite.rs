//! [`Store`] on SQLite: the embedded default for a machine without Postgres. One file
//! (WAL journal), shared by the processes of one machine; every write transaction is
//! `BEGIN IMMEDIATE`, so claims and cycle commits are serialised by SQLite's write
//! lock instead of failing on a lock upgrade. Lease times are the machine's clock.

use crate::model::limits::{MAX_CYCLES_PER_JOB, MAX_PAGE_ROWS};
use crate::model::*;
use crate::validate::{self, ne_to_db, u32_of, u64_of};
use crate::{Store, StoreError};
use chrono::{DateTime, Utc};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, SqlitePool, Transaction};
use std::collections::BTreeMap;
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The migrations embedded from `migrations/sqlite/`.
pub static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/sqlite");

/// The SQLite store over a pool on one database file.
#[derive(Clone)]
pub struct SqliteStore {
    pool: SqlitePool,
}

macro_rules! job_cols {
    () => {
        "id, sweep_id, split, episode_id, backbone, config_label, config, status, attempts, \
         max_attempts, worker, error"
    };
}

const GIVE_UP: &str = "lease expired on the last attempt";

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

fn time(ms: i64) -> Result<DateTime<Utc>, StoreError> {
    DateTime::from_timestamp_millis(ms).ok_or_else(|| StoreError::Corrupt(format!("time {ms}")))
}

impl SqliteStore {
    /// Opens `sqlite://PATH` (creating the file and its folder when missing) and applies
    /// pending migrations.
    pub async fn open(url: &str) -> Result<Self, StoreError> {
        let opts = SqliteConnectOptions::from_str(url)
            .map_err(|e| StoreError::InvalidUrl(e.to_string()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(30));
        let path = opts.get_filename();
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|e| StoreError::InvalidUrl(format!("creating {}: {e}", dir.display())))?;
        }
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(opts)
            .await?;
        SQLITE_MIGRATOR.run(&pool).await?;
        Ok(SqliteStore { pool })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    async fn write(&self) -> Result<Transaction<'static, Sqlite>, StoreError> {
        Ok(self.pool.begin_with("BEGIN IMMEDIATE").await?)
    }
}

fn job(r: &SqliteRow) -> Result<Job, StoreError> {
    Ok(Job {
        id: r.try_get("id")?,
        sweep_id: r.try_get("sweep_id")?,
        spec: JobSpec {
            split: r.try_get("split")?,
            episode_id: r.try_get("episode_id")?,
            backbone: r.try_get("backbone")?,
            config_label: r.try_get("config_label")?,
            config: validate::parse_json("job config", r.try_get("config")?)?,
        },
        status: validate::status(r.try_get::<&str, _>("status")?)?,
        attempts: u32_of("attempts", r.try_get("attempts")?)?,
        max_attempts: u32_of("max_attempts", r.try_get("max_attempts")?)?,
        worker: r.try_get("worker")?,
        error: r.try_get("error")?,
    })
}

fn sweep(r: &SqliteRow) -> Result<Sweep, StoreError> {
    Ok(Sweep {
        id: r.try_get("id")?,
        label: r.try_get("label")?,
        config: validate::parse_json("sweep config", r.try_get("config")?)?,
        max_attempts: u32_of("max_attempts", r.try_get("max_attempts")?)?,
        created_at: time(r.try_get("created_at")?)?,
    })
}

async fn hold(tx: &mut Transaction<'_, Sqlite>, lease: &Lease) -> Result<(), StoreError> {
    let held: Option<i64> = sqlx::query_scalar(
        "SELECT id FROM jobs WHERE id = ?1 AND lease_token = ?2 AND status = 'running'",
    )
    .bind(lease.job_id)
    .bind(lease.token.to_string())
    .fetch_optional(&mut **tx)
    .await?;
    match held {
        Some(_) => Ok(()),
        None => Err(StoreError::LeaseLost(lease.job_id)),
    }
}

async fn give_up(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: JobId,
    attempt: i64,
    worker: &str,
    error: &str,
) -> Result<(), StoreError> {
    sqlx::query(
        "INSERT OR IGNORE INTO results (job_id, attempt, worker, success, oracle_success, ne_m, \
         spl, ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, error, \
         completed_at) VALUES (?1, ?2, ?3, 0, 0, NULL, 0, 0, 0, 0, 0, 0, 0, 'null', ?4, ?5)",
    )
    .bind(job_id)
    .bind(attempt)
    .bind(worker)
    .bind(error)
    .bind(now_ms())
    .execute(&mut **tx)
    .await?;
    Ok(())
}

#[async_trait::async_trait]
impl Store for SqliteStore {
    fn backend(&self) -> &'static str {
        "sqlite"
    }

    async fn create_sweep(&self, spec: &SweepSpec) -> Result<SweepId, StoreError> {
        let json = validate::sweep(spec)?;
        let now = now_ms();
        let mut tx = self.write().await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO sweeps (label, config, max_attempts, created_at) VALUES (?1, ?2, ?3, ?4) \
             RETURNING id",
        )
        .bind(&spec.label)
        .bind(&json.config)
        .bind(i64::from(spec.max_attempts))
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        for (j, config) in spec.jobs.iter().zip(&json.jobs) {
            sqlx::query(
                "INSERT INTO jobs (sweep_id, split, episode_id, backbone, config_label, config, \
                 max_attempts, updated_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )
            .bind(id)
            .bind(&j.split)
            .bind(&j.episode_id)
            .bind(&j.backbone)
            .bind(&j.config_label)
            .bind(config)
            .bind(i64::from(spec.max_attempts))
            .bind(now)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(id)
    }

    async fn sweep(&self, id: SweepId) -> Result<Sweep, StoreError> {
        let r = sqlx::query(
            "SELECT id, label, config, max_attempts, created_at FROM sweeps WHERE id = ?1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("sweep {id}")))?;
        sweep(&r)
    }

    async fn sweeps(&self, limit: u32) -> Result<Vec<Sweep>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, label, config, max_attempts, created_at FROM sweeps \
             ORDER BY id DESC LIMIT ?1",
        )
        .bind(validate::page(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(sweep).collect()
    }

    async fn progress(&self, id: SweepId) -> Result<Progress, StoreError> {
        self.sweep(id).await?;
        let rows = sqlx::query(
            "SELECT status, count(*) AS n FROM jobs WHERE sweep_id = ?1 GROUP BY status",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?;
        let mut p = Progress::default();
        for r in rows {
            let n = u64_of(r.try_get("n")?);
            match validate::status(r.try_get::<&str, _>("status")?)? {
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
            " FROM jobs WHERE sweep_id = ?1 AND id > ?2 ORDER BY id LIMIT ?3"
        ))
        .bind(id)
        .bind(after)
        .bind(validate::page(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job).collect()
    }

    async fn job(&self, id: JobId) -> Result<Job, StoreError> {
        let r = sqlx::query(concat!("SELECT ", job_cols!(), " FROM jobs WHERE id = ?1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("job {id}")))?;
        job(&r)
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
        let mut tx = self.write().await?;
        let now = now_ms();
        // Jobs whose last attempt's lease ran out will not be tried again.
        sqlx::query(
            "INSERT OR IGNORE INTO results (job_id, attempt, worker, success, oracle_success, \
             ne_m, spl, ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, \
             error, completed_at) \
             SELECT id, attempts, coalesce(worker, ''), 0, 0, NULL, 0, 0, 0, 0, 0, 0, 0, 'null', \
             ?3, ?2 FROM jobs WHERE sweep_id = ?1 AND status = 'running' \
             AND lease_expires_at <= ?2 AND attempts >= max_attempts",
        )
        .bind(id)
        .bind(now)
        .bind(GIVE_UP)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "UPDATE jobs SET status = 'failed', error = ?3, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = ?2 WHERE sweep_id = ?1 AND status = 'running' \
             AND lease_expires_at <= ?2 AND attempts >= max_attempts",
        )
        .bind(id)
        .bind(now)
        .bind(GIVE_UP)
        .execute(&mut *tx)
        .await?;
        let row = sqlx::query(concat!(
            "UPDATE jobs SET status = 'running', worker = ?2, lease_token = ?3, \
             lease_expires_at = ?4 + ?5, attempts = attempts + 1, updated_at = ?4 \
             WHERE id = (SELECT id FROM jobs WHERE sweep_id = ?1 AND attempts < max_attempts \
             AND (status = 'queued' OR (status = 'running' AND lease_expires_at <= ?4)) \
             ORDER BY id LIMIT 1) RETURNING ",
            job_cols!()
        ))
        .bind(id)
        .bind(worker)
        .bind(token.to_string())
        .bind(now)
        .bind(lease_ms)
        .fetch_optional(&mut *tx)
        .await?;
        tx.commit().await?;
        let Some(row) = row else { return Ok(None) };
        let job = job(&row)?;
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
        let ms = validate::lease_ms(extend)?;
        let now = now_ms();
        let r = sqlx::query(
            "UPDATE jobs SET lease_expires_at = ?3 + ?4, updated_at = ?3 \
             WHERE id = ?1 AND lease_token = ?2 AND status = 'running'",
        )
        .bind(lease.job_id)
        .bind(lease.token.to_string())
        .bind(now)
        .bind(ms)
        .execute(&self.pool)
        .await?;
        if r.rows_affected() == 0 {
            return Err(StoreError::LeaseLost(lease.job_id));
        }
        Ok(())
    }

    async fn release(&self, lease: &Lease, error: &str) -> Result<JobStatus, StoreError> {
        validate::text("release error", error)?;
        let mut tx = self.write().await?;
        hold(&mut tx, lease).await?;
        let (attempts, max): (i64, i64) =
            sqlx::query_as("SELECT attempts, max_attempts FROM jobs WHERE id = ?1")
                .bind(lease.job_id)
                .fetch_one(&mut *tx)
                .await?;
        let status = if attempts < max {
            JobStatus::Queued
        } else {
            give_up(&mut tx, lease.job_id, attempts, &lease.worker, error).await?;
            JobStatus::Failed
        };
        sqlx::query(
            "UPDATE jobs SET status = ?2, error = ?3, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = ?4 WHERE id = ?1",
        )
        .bind(lease.job_id)
        .bind(status.as_str())
        .bind(error)
        .bind(now_ms())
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
        let mut tx = self.write().await?;
        let row: Option<(String, Option<String>)> =
            sqlx::query_as("SELECT status, lease_token FROM jobs WHERE id = ?1")
                .bind(lease.job_id)
                .fetch_optional(&mut *tx)
                .await?;
        let Some((status, token)) = row else {
            return Err(StoreError::NotFound(format!("job {}", lease.job_id)));
        };
        let has_result: bool =
            sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM results WHERE job_id = ?1)")
                .bind(lease.job_id)
                .fetch_one(&mut *tx)
                .await?;
        if has_result {
            return Ok(Completion::AlreadyRecorded);
        }
        if status != "running" || token.as_deref() != Some(lease.token.to_string().as_str()) {
            return Err(StoreError::LeaseLost(lease.job_id));
        }
        let now = now_ms();
        let inserted = sqlx::query(
            "INSERT OR IGNORE INTO results (job_id, attempt, worker, success, oracle_success, \
             ne_m, spl, ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, \
             error, completed_at) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
        )
        .bind(lease.job_id)
        .bind(i64::from(lease.attempt))
        .bind(&lease.worker)
        .bind(m.success)
        .bind(m.oracle_success)
        .bind(ne_to_db(m.ne_m))
        .bind(m.spl)
        .bind(m.ndtw)
        .bind(m.path_length_m)
        .bind(i64::from(m.actions))
        .bind(m.wall_time_s)
        .bind(i64::from(m.vlm_calls))
        .bind(m.cost_usd)
        .bind(&json.outcome)
        .bind(&m.error)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        if inserted.rows_affected() == 0 {
            return Ok(Completion::AlreadyRecorded);
        }
        if let Some(t) = &json.trajectory {
            sqlx::query("INSERT INTO evaluator_trajectories (job_id, trajectory) VALUES (?1, ?2)")
                .bind(lease.job_id)
                .bind(t)
                .execute(&mut *tx)
                .await?;
        }
        sqlx::query(
            "UPDATE jobs SET status = 'done', error = NULL, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = ?2 WHERE id = ?1",
        )
        .bind(lease.job_id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Completion::Recorded)
    }

    async fn commit_cycle(&self, lease: &Lease, c: &CycleRow) -> Result<(), StoreError> {
        let json = validate::cycle(c)?;
        let (job_id, cycle) = (lease.job_id, i64::from(c.cycle));
        let mut tx = self.write().await?;
        hold(&mut tx, lease).await?;
        let r = sqlx::query(
            "INSERT OR IGNORE INTO cycles (job_id, cycle, attempt, sub_goal_index, actions, \
             snapshot, committed_at) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )
        .bind(job_id)
        .bind(cycle)
        .bind(i64::from(lease.attempt))
        .bind(i64::from(c.sub_goal_index))
        .bind(&json.actions)
        .bind(&json.snapshot)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        if r.rows_affected() == 0 {
            return Err(StoreError::Conflict(format!(
                "cycle {} of job {job_id} is already committed",
                c.cycle
            )));
        }
        for g in &c.sub_goals {
            sqlx::query(
                "INSERT INTO sub_goals (job_id, cycle, idx, text, completion, terminal) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(i64::from(g.index))
            .bind(&g.text)
            .bind(&g.completion)
            .bind(g.terminal)
            .execute(&mut *tx)
            .await?;
        }
        for (seq, v) in c.visits.iter().enumerate() {
            sqlx::query(
                "INSERT INTO visits (job_id, cycle, seq, anchor_id, kind) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(seq as i64)
            .bind(&v.anchor_id)
            .bind(&v.kind)
            .execute(&mut *tx)
            .await?;
            for (i, jpeg) in v.views_jpeg.iter().enumerate() {
                sqlx::query(
                    "INSERT INTO views (job_id, cycle, visit_seq, view_index, jpeg) \
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                )
                .bind(job_id)
                .bind(cycle)
                .bind(seq as i64)
                .bind(i as i64)
                .bind(jpeg.as_slice())
                .execute(&mut *tx)
                .await?;
            }
        }
        for (seq, e) in c.edges.iter().enumerate() {
            sqlx::query(
                "INSERT INTO edges (job_id, cycle, seq, from_anchor, to_anchor, actions) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(seq as i64)
            .bind(&e.from_anchor)
            .bind(&e.to_anchor)
            .bind(&json.edge_actions[seq])
            .execute(&mut *tx)
            .await?;
            for (i, jpeg) in e.keyframes_jpeg.iter().enumerate() {
                sqlx::query(
                    "INSERT INTO keyframes (job_id, cycle, edge_seq, frame_idx, jpeg) \
                     VALUES (?1, ?2, ?3, ?4, ?5)",
                )
                .bind(job_id)
                .bind(cycle)
                .bind(seq as i64)
                .bind(i as i64)
                .bind(jpeg.as_slice())
                .execute(&mut *tx)
                .await?;
            }
        }
        for (seq, d) in c.decisions.iter().enumerate() {
            sqlx::query(
                "INSERT INTO decisions (job_id, cycle, seq, kind, outcome, rationale) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(seq as i64)
            .bind(&d.kind)
            .bind(&d.outcome)
            .bind(&d.rationale)
            .execute(&mut *tx)
            .await?;
        }
        for (seq, k) in c.calls.iter().enumerate() {
            sqlx::query(
                "INSERT INTO vlm_calls (job_id, cycle, seq, call, backbone, model, \
                 prompt_version, latency_ms, input_tokens, output_tokens, cost_usd, cache_hit) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(seq as i64)
            .bind(&k.call)
            .bind(&k.backbone)
            .bind(&k.model)
            .bind(&k.prompt_version)
            .bind(i64::from(k.latency_ms))
            .bind(i64::from(k.input_tokens))
            .bind(i64::from(k.output_tokens))
            .bind(k.cost_usd)
            .bind(k.cache_hit)
            .execute(&mut *tx)
            .await?;
        }
        for (seq, t) in c.timings.iter().enumerate() {
            sqlx::query(
                "INSERT INTO timings (job_id, cycle, seq, phase, wall_ms, steps) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(seq as i64)
            .bind(&t.phase)
            .bind(i64::from(t.wall_ms))
            .bind(i64::from(t.steps))
            .execute(&mut *tx)
            .await?;
        }
        // Anchors last: an anchor id the job already has fails the whole cycle.
        for a in &c.anchors {
            sqlx::query(
                "INSERT INTO anchors (job_id, cycle, anchor_id, description, descriptor) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )
            .bind(job_id)
            .bind(cycle)
            .bind(&a.anchor_id)
            .bind(&a.description)
            .bind(a.descriptor.as_slice())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn discard_cycles(&self, lease: &Lease, from_cycle: u32) -> Result<u64, StoreError> {
        let mut tx = self.write().await?;
        hold(&mut tx, lease).await?;
        let r = sqlx::query("DELETE FROM cycles WHERE job_id = ?1 AND cycle >= ?2")
            .bind(lease.job_id)
            .bind(i64::from(from_cycle))
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(r.rows_affected())
    }

    async fn cycles(
        &self,
        job_id: JobId,
        detail: CycleDetail,
    ) -> Result<Vec<CycleRow>, StoreError> {
        let rows = sqlx::query(
            "SELECT cycle, sub_goal_index, actions, snapshot FROM cycles WHERE job_id = ?1 \
             ORDER BY cycle LIMIT ?2",
        )
        .bind(job_id)
        .bind(i64::from(MAX_CYCLES_PER_JOB))
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        let mut at = BTreeMap::new();
        for r in &rows {
            let cycle: i64 = r.try_get("cycle")?;
            at.insert(cycle, out.len());
            out.push(CycleRow {
                cycle: u32_of("cycle", cycle)?,
                sub_goal_index: u32_of("sub_goal_index", r.try_get("sub_goal_index")?)?,
                actions: validate::parse_actions(r.try_get("actions")?)?,
                snapshot: validate::parse_json("snapshot", r.try_get("snapshot")?)?,
                ..CycleRow::default()
            });
        }
        if detail == CycleDetail::Resume || out.is_empty() {
            return Ok(out);
        }
        let slot = |cycle: i64| {
            at.get(&cycle)
                .copied()
                .ok_or_else(|| StoreError::Corrupt(format!("row of missing cycle {cycle}")))
        };
        for r in sqlx::query(
            "SELECT cycle, idx, text, completion, terminal FROM sub_goals WHERE job_id = ?1 \
             ORDER BY idx",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].sub_goals.push(SubGoalRow {
                index: u32_of("idx", r.try_get("idx")?)?,
                text: r.try_get("text")?,
                completion: r.try_get("completion")?,
                terminal: r.try_get("terminal")?,
            });
        }
        for r in sqlx::query(
            "SELECT cycle, anchor_id, description, descriptor FROM anchors WHERE job_id = ?1 \
             ORDER BY cycle, anchor_id",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].anchors.push(AnchorRow {
                anchor_id: r.try_get("anchor_id")?,
                description: r.try_get("description")?,
                descriptor: r.try_get("descriptor")?,
            });
        }
        for r in sqlx::query(
            "SELECT cycle, anchor_id, kind FROM visits WHERE job_id = ?1 ORDER BY cycle, seq",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].visits.push(VisitRow {
                anchor_id: r.try_get("anchor_id")?,
                kind: r.try_get("kind")?,
                views_jpeg: Vec::new(),
            });
        }
        for r in sqlx::query(
            "SELECT cycle, visit_seq, jpeg FROM views WHERE job_id = ?1 \
             ORDER BY cycle, visit_seq, view_index",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            let c = slot(r.try_get("cycle")?)?;
            let seq: i64 = r.try_get("visit_seq")?;
            out[c]
                .visits
                .get_mut(seq as usize)
                .ok_or_else(|| StoreError::Corrupt("view of a missing visit".into()))?
                .views_jpeg
                .push(r.try_get("jpeg")?);
        }
        for r in sqlx::query(
            "SELECT cycle, from_anchor, to_anchor, actions FROM edges WHERE job_id = ?1 \
             ORDER BY cycle, seq",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].edges.push(EdgeRow {
                from_anchor: r.try_get("from_anchor")?,
                to_anchor: r.try_get("to_anchor")?,
                actions: validate::parse_actions(r.try_get("actions")?)?,
                keyframes_jpeg: Vec::new(),
            });
        }
        for r in sqlx::query(
            "SELECT cycle, edge_seq, jpeg FROM keyframes WHERE job_id = ?1 \
             ORDER BY cycle, edge_seq, frame_idx",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            let c = slot(r.try_get("cycle")?)?;
            let seq: i64 = r.try_get("edge_seq")?;
            out[c]
                .edges
                .get_mut(seq as usize)
                .ok_or_else(|| StoreError::Corrupt("keyframe of a missing edge".into()))?
                .keyframes_jpeg
                .push(r.try_get("jpeg")?);
        }
        for r in sqlx::query(
            "SELECT cycle, kind, outcome, rationale FROM decisions WHERE job_id = ?1 \
             ORDER BY cycle, seq",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].decisions.push(DecisionRow {
                kind: r.try_get("kind")?,
                outcome: r.try_get("outcome")?,
                rationale: r.try_get("rationale")?,
            });
        }
        for r in sqlx::query(
            "SELECT cycle, call, backbone, model, prompt_version, latency_ms, input_tokens, \
             output_tokens, cost_usd, cache_hit FROM vlm_calls WHERE job_id = ?1 \
             ORDER BY cycle, seq",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].calls.push(CallRow {
                call: r.try_get("call")?,
                backbone: r.try_get("backbone")?,
                model: r.try_get("model")?,
                prompt_version: r.try_get("prompt_version")?,
                latency_ms: u32_of("latency_ms", r.try_get("latency_ms")?)?,
                input_tokens: u32_of("input_tokens", r.try_get("input_tokens")?)?,
                output_tokens: u32_of("output_tokens", r.try_get("output_tokens")?)?,
                cost_usd: r.try_get("cost_usd")?,
                cache_hit: r.try_get("cache_hit")?,
            });
        }
        for r in sqlx::query(
            "SELECT cycle, phase, wall_ms, steps FROM timings WHERE job_id = ?1 \
             ORDER BY cycle, seq",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?
        {
            out[slot(r.try_get("cycle")?)?].timings.push(TimingRow {
                phase: r.try_get("phase")?,
                wall_ms: u32_of("wall_ms", r.try_get("wall_ms")?)?,
                steps: u32_of("steps", r.try_get("steps")?)?,
            });
        }
        Ok(out)
    }

    async fn row_counts(&self, job_id: JobId) -> Result<RowCounts, StoreError> {
        let r = sqlx::query(
            "SELECT (SELECT count(*) FROM cycles WHERE job_id = ?1) AS cycles, \
             (SELECT count(*) FROM sub_goals WHERE job_id = ?1) AS sub_goals, \
             (SELECT count(*) FROM anchors WHERE job_id = ?1) AS anchors, \
             (SELECT count(*) FROM visits WHERE job_id = ?1) AS visits, \
             (SELECT count(*) FROM views WHERE job_id = ?1) AS views, \
             (SELECT count(*) FROM edges WHERE job_id = ?1) AS edges, \
             (SELECT count(*) FROM keyframes WHERE job_id = ?1) AS keyframes, \
             (SELECT count(*) FROM decisions WHERE job_id = ?1) AS decisions, \
             (SELECT count(*) FROM vlm_calls WHERE job_id = ?1) AS calls, \
             (SELECT count(*) FROM timings WHERE job_id = ?1) AS timings",
        )
        .bind(job_id)
        .fetch_one(&self.pool)
        .await?;
        let n = |c: &str| -> Result<u64, StoreError> { Ok(u64_of(r.try_get(c)?)) };
        Ok(RowCounts {
            cycles: n("cycles")?,
            sub_goals: n("sub_goals")?,
            anchors: n("anchors")?,
            visits: n("visits")?,
            views: n("views")?,
            edges: n("edges")?,
            keyframes: n("keyframes")?,
            decisions: n("decisions")?,
            calls: n("calls")?,
            timings: n("timings")?,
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
             WHERE j.sweep_id = ?1 AND r.job_id > ?2 ORDER BY r.job_id LIMIT ?3",
        )
        .bind(id)
        .bind(after)
        .bind(validate::page(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(ResultRow {
                    job: job(r)?,
                    attempt: u32_of("attempt", r.try_get("attempt")?)?,
                    worker: r.try_get("result_worker")?,
                    metrics: EpisodeMetrics {
                        success: r.try_get("success")?,
                        oracle_success: r.try_get("oracle_success")?,
                        ne_m: r.try_get::<Option<f64>, _>("ne_m")?.unwrap_or(f64::NAN),
                        spl: r.try_get("spl")?,
                        ndtw: r.try_get("ndtw")?,
                        path_length_m: r.try_get("path_length_m")?,
                        actions: u32_of("actions", r.try_get("actions")?)?,
                        wall_time_s: r.try_get("wall_time_s")?,
                        vlm_calls: u32_of("vlm_calls", r.try_get("vlm_calls")?)?,
                        cost_usd: r.try_get("cost_usd")?,
                        outcome: validate::parse_json("outcome", r.try_get("outcome")?)?,
                        error: r.try_get("result_error")?,
                    },
                    completed_at: time(r.try_get("completed_at")?)?,
                })
            })
            .collect()
    }

    async fn trajectory(&self, job_id: JobId) -> Result<Option<serde_json::Value>, StoreError> {
        let t: Option<String> =
            sqlx::query_scalar("SELECT trajectory FROM evaluator_trajectories WHERE job_id = ?1")
                .bind(job_id)
                .fetch_optional(&self.pool)
                .await?;
        t.map(|t| validate::parse_json("trajectory", &t))
            .transpose()
    }

    async fn call_stats(&self, id: SweepId) -> Result<Vec<CallStat>, StoreError> {
        let rows = sqlx::query(
            "SELECT j.backbone, j.config_label, c.call, c.model, count(*) AS calls, \
             sum(c.cache_hit) AS cache_hits, sum(c.input_tokens) AS input_tokens, \
             sum(c.output_tokens) AS output_tokens, total(c.cost_usd) AS cost_usd, \
             sum(c.latency_ms) AS total_latency_ms, max(c.latency_ms) AS max_latency_ms \
             FROM vlm_calls c JOIN jobs j ON j.id = c.job_id WHERE j.sweep_id = ?1 \
             GROUP BY j.backbone, j.config_label, c.call, c.model \
             ORDER BY j.backbone, j.config_label, c.call, c.model LIMIT ?2",
        )
        .bind(id)
        .bind(i64::from(MAX_PAGE_ROWS))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(CallStat {
                    backbone: r.try_get("backbone")?,
                    config_label: r.try_get("config_label")?,
                    call: r.try_get("call")?,
                    model: r.try_get("model")?,
                    calls: u64_of(r.try_get("calls")?),
                    cache_hits: u64_of(r.try_get("cache_hits")?),
                    input_tokens: u64_of(r.try_get("input_tokens")?),
                    output_tokens: u64_of(r.try_get("output_tokens")?),
                    cost_usd: r.try_get("cost_usd")?,
                    total_latency_ms: u64_of(r.try_get("total_latency_ms")?),
                    max_latency_ms: u64_of(r.try_get("max_latency_ms")?),
                })
            })
            .collect()
    }

    async fn timing_stats(&self, id: SweepId) -> Result<Vec<TimingStat>, StoreError> {
        let rows = sqlx::query(
            "SELECT j.backbone, j.config_label, t.phase, count(*) AS n, \
             sum(t.wall_ms) AS total_ms, max(t.wall_ms) AS max_ms, sum(t.steps) AS steps \
             FROM timings t JOIN jobs j ON j.id = t.job_id WHERE j.sweep_id = ?1 \
             GROUP BY j.backbone, j.config_label, t.phase \
             ORDER BY j.backbone, j.config_label, t.phase LIMIT ?2",
        )
        .bind(id)
        .bind(i64::from(MAX_PAGE_ROWS))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(TimingStat {
                    backbone: r.try_get("backbone")?,
                    config_label: r.try_get("config_label")?,
                    phase: r.try_get("phase")?,
                    count: u64_of(r.try_get("n")?),
                    total_ms: u64_of(r.try_get("total_ms")?),
                    max_ms: u64_of(r.try_get("max_ms")?),
                    steps: u64_of(r.try_get("steps")?),
                })
            })
            .collect()
    }
}
