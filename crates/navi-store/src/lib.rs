//! Navi's durable store: Postgres connection pools and the sqlx migrations of
//! `migrations/`, plus fresh, migrated databases for tests.
//!
//! Postgres holds the durable truth (sweeps, episodes, anchor graphs, decisions,
//! calls, metrics). Nothing here may hold pose or other privileged simulator data on
//! the agent's behalf: evaluator results are stored as what they are, metrics.
//!
//! [`Store`] is the orchestrator's view of it: sweeps and their durable job queue
//! (leases with heartbeat, retries, exactly one result per job), the rows of every
//! committed cycle (one transaction each), and the aggregates reports read. Two
//! implementations pass one conformance suite: [`PgStore`] (production) and
//! [`SqliteStore`] (the embedded default); [`open`] picks one by URL. Both are one
//! body (`body.rs`, generic over the sqlx database), each with its small dialect
//! (`postgres.rs`, `sqlite.rs`).

use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::{ConnectOptions, PgPool};
use std::str::FromStr;
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("invalid database url: {0}")]
    InvalidUrl(String),
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    #[error("migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// Input out of bounds or malformed; nothing was written.
    #[error("invalid: {0}")]
    Invalid(String),
    #[error("not found: {0}")]
    NotFound(String),
    /// The lease is no longer this worker's (expired and reclaimed, or released).
    #[error("lease lost on job {0}")]
    LeaseLost(JobId),
    /// The write contradicts what is stored (a cycle committed twice).
    #[error("conflict: {0}")]
    Conflict(String),
    /// A stored value could not be read back.
    #[error("corrupt row: {0}")]
    Corrupt(String),
}

impl StoreError {
    pub fn is_lease_lost(&self) -> bool {
        matches!(self, StoreError::LeaseLost(_))
    }
}

#[macro_use]
mod body;
mod model;
mod postgres;
mod sqlite;
mod store;
mod validate;

pub use model::*;
pub use postgres::PgStore;
pub use sqlite::SqliteStore;
pub use store::{Store, open};

/// The migrations embedded from `migrations/`.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../../migrations");

/// A pool on `url`, bounded to `max_connections`, failing fast when Postgres is away.
pub async fn connect(url: &str, max_connections: u32) -> Result<PgPool, StoreError> {
    let opts = PgConnectOptions::from_str(url)
        .map_err(|e| StoreError::InvalidUrl(e.to_string()))?
        .disable_statement_logging();
    Ok(PgPoolOptions::new()
        .max_connections(max_connections)
        .acquire_timeout(Duration::from_secs(10))
        .connect_with(opts)
        .await?)
}

/// Applies every pending migration.
pub async fn migrate(pool: &PgPool) -> Result<(), StoreError> {
    MIGRATOR.run(pool).await?;
    Ok(())
}

/// A fresh database for one test, created on the server of `admin_url` and migrated;
/// [`TestDatabase::drop_database`] removes it.
pub struct TestDatabase {
    pub pool: PgPool,
    pub name: String,
    admin_url: String,
}

impl TestDatabase {
    pub async fn create(admin_url: &str) -> Result<Self, StoreError> {
        let name = format!("navi_test_{}", uuid::Uuid::new_v4().simple());
        let admin = connect(admin_url, 1).await?;
        // The name is generated here (hex only), never taken from input.
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!(r#"CREATE DATABASE "{name}""#)))
            .execute(&admin)
            .await?;
        admin.close().await;
        let opts = PgConnectOptions::from_str(admin_url)
            .map_err(|e| StoreError::InvalidUrl(e.to_string()))?
            .database(&name)
            .disable_statement_logging();
        let pool = PgPoolOptions::new()
            .max_connections(4)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(opts)
            .await?;
        migrate(&pool).await?;
        Ok(TestDatabase {
            pool,
            name,
            admin_url: admin_url.to_string(),
        })
    }

    /// The URL of this database (the admin URL with the database name replaced).
    pub fn url(&self) -> String {
        let base = self.admin_url.split('?').next().unwrap_or(&self.admin_url);
        match base.rfind('/') {
            Some(i) if i > "postgres://".len() => format!("{}/{}", &base[..i], self.name),
            _ => format!("{base}/{}", self.name),
        }
    }

    pub async fn drop_database(self) -> Result<(), StoreError> {
        self.pool.close().await;
        let admin = connect(&self.admin_url, 1).await?;
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!(
            r#"DROP DATABASE IF EXISTS "{}" WITH (FORCE)"#,
            self.name
        )))
        .execute(&admin)
        .await?;
        admin.close().await;
        Ok(())
    }
}

/// The server tests use: `NAVI_TEST_DATABASE_URL`, or the local default.
pub fn test_admin_url() -> String {
    std::env::var("NAVI_TEST_DATABASE_URL")
        .unwrap_or_else(|_| "postgres://postgres:postgres@127.0.0.1:5432/postgres".into())
}
