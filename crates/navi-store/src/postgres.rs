//! [`Store`](crate::Store) on Postgres: the production store. Claims use
//! `FOR UPDATE SKIP LOCKED`, so any number of workers on any number of machines share
//! one queue; lease times are the server's clock. The store's body is
//! [`crate::body`]; this is its Postgres dialect.

use crate::StoreError;
use crate::body::{DbRow, Dialect, GIVE_UP, Spelling};
use crate::model::*;
use chrono::{DateTime, Utc};
use serde::de::DeserializeOwned;
use sqlx::types::Json;
use sqlx::{PgPool, Postgres, Row, Transaction};

/// The Postgres store over a pool.
#[derive(Clone)]
pub struct PgStore {
    pool: PgPool,
}

impl PgStore {
    /// Connects with at most `max_connections` and applies pending migrations.
    pub async fn open(url: &str, max_connections: u32) -> Result<Self, StoreError> {
        let pool = crate::connect(url, max_connections).await?;
        crate::migrate(&pool).await?;
        Ok(PgStore { pool })
    }

    /// A store over a pool that is already migrated.
    pub fn from_pool(pool: PgPool) -> Self {
        PgStore { pool }
    }

    pub fn pool(&self) -> &PgPool {
        &self.pool
    }
}

#[async_trait::async_trait]
impl Dialect for PgStore {
    type DB = Postgres;
    const NAME: &'static str = "postgres";
    const SPELLING: Spelling = Spelling::Postgres;
    const BEGIN: &'static str = "BEGIN";

    fn pool(&self) -> &PgPool {
        &self.pool
    }

    fn json<T: DeserializeOwned>(r: &DbRow<Self>, col: &str) -> Result<T, StoreError> {
        Ok(r.try_get::<Json<T>, _>(col)?.0)
    }

    fn changed(r: &sqlx::postgres::PgQueryResult) -> u64 {
        r.rows_affected()
    }

    fn time(r: &DbRow<Self>, col: &str) -> Result<DateTime<Utc>, StoreError> {
        Ok(r.try_get(col)?)
    }

    /// One statement for all of them (`UNNEST` of one array per column).
    async fn insert_jobs(
        tx: &mut Transaction<'_, Postgres>,
        id: SweepId,
        spec: &SweepSpec,
        configs: &[String],
    ) -> Result<(), StoreError> {
        let col = |f: fn(&JobSpec) -> &String| -> Vec<String> {
            spec.jobs.iter().map(|j| f(j).clone()).collect()
        };
        sqlx::query(
            "INSERT INTO jobs (sweep_id, split, episode_id, backbone, config_label, config, \
             max_attempts) \
             SELECT $1, s, e, b, l, c::jsonb, $7 \
             FROM UNNEST($2::text[], $3::text[], $4::text[], $5::text[], $6::text[]) \
             WITH ORDINALITY AS t(s, e, b, l, c, n) ORDER BY n",
        )
        .bind(id)
        .bind(col(|j| &j.split))
        .bind(col(|j| &j.episode_id))
        .bind(col(|j| &j.backbone))
        .bind(col(|j| &j.config_label))
        .bind(configs)
        .bind(spec.max_attempts as i32)
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    async fn claim(
        tx: &mut Transaction<'_, Postgres>,
        id: SweepId,
        worker: &str,
        token: uuid::Uuid,
        lease_ms: i64,
    ) -> Result<Option<DbRow<Self>>, StoreError> {
        sqlx::query(
            "WITH f AS (UPDATE jobs SET status = 'failed', error = $2, lease_token = NULL, \
             lease_expires_at = NULL, updated_at = now() \
             WHERE sweep_id = $1 AND status = 'running' AND lease_expires_at <= now() \
             AND attempts >= max_attempts RETURNING id, attempts, worker) \
             INSERT INTO results (job_id, attempt, worker, success, oracle_success, ne_m, spl, \
             ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, error) \
             SELECT id, attempts, coalesce(worker, ''), false, false, NULL, 0, 0, 0, 0, 0, 0, 0, \
             'null'::jsonb, $2 FROM f ON CONFLICT (job_id) DO NOTHING",
        )
        .bind(id)
        .bind(GIVE_UP)
        .execute(&mut **tx)
        .await?;
        Ok(sqlx::query(concat!(
            "WITH c AS (SELECT id AS cid FROM jobs WHERE sweep_id = $1 \
             AND attempts < max_attempts \
             AND (status = 'queued' OR (status = 'running' AND lease_expires_at <= now())) \
             ORDER BY id LIMIT 1 FOR UPDATE SKIP LOCKED) \
             UPDATE jobs SET status = 'running', worker = $2, lease_token = $3, \
             lease_expires_at = now() + make_interval(secs => $4::float8 / 1000), \
             attempts = attempts + 1, updated_at = now() \
             FROM c WHERE id = c.cid RETURNING ",
            job_cols!()
        ))
        .bind(id)
        .bind(worker)
        .bind(token)
        .bind(lease_ms as f64)
        .fetch_optional(&mut **tx)
        .await?)
    }
}
