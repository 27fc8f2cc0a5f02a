//! [`Store`](crate::Store) on SQLite: the embedded default for a machine without
//! Postgres. One file (WAL journal), shared by the processes of one machine; every
//! write transaction is `BEGIN IMMEDIATE`, so claims and cycle commits are serialised
//! by SQLite's write lock instead of failing on a lock upgrade. Lease times are the
//! machine's clock (unix milliseconds). The store's body is [`crate::body`]; this is
//! its SQLite dialect.

use crate::StoreError;
use crate::body::{DbRow, Dialect, GIVE_UP, Spelling};
use crate::model::*;
use chrono::{DateTime, Utc};
use serde::de::DeserializeOwned;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, Sqlite, SqlitePool, Transaction};
use std::str::FromStr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The migrations embedded from `migrations/sqlite/`.
pub static SQLITE_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations/sqlite");

/// The SQLite store over a pool on one database file.
#[derive(Clone)]
pub struct SqliteStore {
    pool: SqlitePool,
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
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
}

#[async_trait::async_trait]
impl Dialect for SqliteStore {
    type DB = Sqlite;
    const NAME: &'static str = "sqlite";
    const SPELLING: Spelling = Spelling::Sqlite;
    const BEGIN: &'static str = "BEGIN IMMEDIATE";

    fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// JSON is TEXT here.
    fn json<T: DeserializeOwned>(r: &DbRow<Self>, col: &str) -> Result<T, StoreError> {
        crate::validate::parse_json(col, r.try_get(col)?)
    }

    /// Times are unix milliseconds.
    fn changed(r: &sqlx::sqlite::SqliteQueryResult) -> u64 {
        r.rows_affected()
    }

    fn time(r: &DbRow<Self>, col: &str) -> Result<DateTime<Utc>, StoreError> {
        let ms: i64 = r.try_get(col)?;
        DateTime::from_timestamp_millis(ms)
            .ok_or_else(|| StoreError::Corrupt(format!("{col} {ms}")))
    }

    async fn insert_jobs(
        tx: &mut Transaction<'_, Sqlite>,
        id: SweepId,
        spec: &SweepSpec,
        configs: &[String],
    ) -> Result<(), StoreError> {
        let now = now_ms();
        for (j, config) in spec.jobs.iter().zip(configs) {
            sqlx::query(
                "INSERT INTO jobs (sweep_id, split, episode_id, backbone, config_label, config, \
                 max_attempts, updated_at) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
            )
            .bind(id)
            .bind(&j.split)
            .bind(&j.episode_id)
            .bind(&j.backbone)
            .bind(&j.config_label)
            .bind(config)
            .bind(i64::from(spec.max_attempts))
            .bind(now)
            .execute(&mut **tx)
            .await?;
        }
        Ok(())
    }

    /// Two statements for the give-ups (SQLite's UPDATE cannot feed an INSERT); the
    /// write transaction keeps them and the claim one.
    async fn claim(
        tx: &mut Transaction<'_, Sqlite>,
        id: SweepId,
        worker: &str,
        token: uuid::Uuid,
        lease_ms: i64,
    ) -> Result<Option<DbRow<Self>>, StoreError> {
        let now = now_ms();
        sqlx::query(
            "INSERT OR IGNORE INTO results (job_id, attempt, worker, success, oracle_success, \
             ne_m, spl, ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, \
             error, completed_at) \
             SELECT id, attempts, coalesce(worker, ''), 0, 0, NULL, 0, 0, 0, 0, 0, 0, 0, 'null', \
             $3, $2 FROM jobs WHERE sweep_id = $1 AND status = 'running' \
             AND lease_expires_at <= $2 AND attempts >= max_attempts",
        )
        .bind(id)
        .bind(now)
        .bind(GIVE_UP)
        .execute(&mut **tx)
        .await?;
        sqlx::query(
            "UPDATE jobs SET status = 'failed', error = $3, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = $2 WHERE sweep_id = $1 AND status = 'running' \
             AND lease_expires_at <= $2 AND attempts >= max_attempts",
        )
        .bind(id)
        .bind(now)
        .bind(GIVE_UP)
        .execute(&mut **tx)
        .await?;
        Ok(sqlx::query(concat!(
            "UPDATE jobs SET status = 'running', worker = $2, lease_token = $3, \
             lease_expires_at = $4 + $5, attempts = attempts + 1, updated_at = $4 \
             WHERE id = (SELECT id FROM jobs WHERE sweep_id = $1 AND attempts < max_attempts \
             AND (status = 'queued' OR (status = 'running' AND lease_expires_at <= $4)) \
             ORDER BY id LIMIT 1) RETURNING ",
            job_cols!()
        ))
        .bind(id)
        .bind(worker)
        .bind(token.to_string())
        .bind(now)
        .bind(lease_ms)
        .fetch_optional(&mut **tx)
        .await?)
    }
}
