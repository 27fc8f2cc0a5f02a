//! Upgrading an existing SQLite store: migration 0002 rebuilds the results table (SQLite
//! cannot drop NOT NULL in place) and must lose nothing: the results, the trajectories
//! that reference them, and the foreign keys between them.

use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use std::str::FromStr;

const MIGRATIONS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../migrations/sqlite");

#[tokio::test]
async fn a_store_at_schema_1_upgrades_without_losing_a_result() {
    let dir = std::env::temp_dir().join(format!("navi-sqlite-upgrade-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let first = dir.join("migrations-1");
    std::fs::create_dir_all(&first).expect("mkdir");
    std::fs::copy(
        format!("{MIGRATIONS}/0001_store.sql"),
        first.join("0001_store.sql"),
    )
    .expect("copy 0001");
    let url = format!("sqlite://{}", dir.join("store.db").display());

    // A store as the previous release left it: schema 1 and one finished job.
    let opts = SqliteConnectOptions::from_str(&url)
        .expect("url")
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(opts)
        .await
        .expect("connect");
    sqlx::migrate::Migrator::new(first.as_path())
        .await
        .expect("migrator")
        .run(&pool)
        .await
        .expect("schema 1");
    sqlx::raw_sql(
        "INSERT INTO sweeps (label, config, max_attempts, created_at) VALUES ('old', '{}', 1, 0);
         INSERT INTO jobs (sweep_id, split, episode_id, backbone, config_label, config, status,
                           attempts, max_attempts, updated_at)
             VALUES (1, 'val_unseen', '7', 'emulator', 'hops=1', '{}', 'done', 1, 1, 0);
         INSERT INTO results (job_id, attempt, worker, success, oracle_success, ne_m, spl, ndtw,
                              path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome,
                              error, completed_at)
             VALUES (1, 1, 'w', 1, 1, 1.5, 0.8, 0.7, 9.0, 120, 3.0, 11, 0.0, '{\"cycles\": 2}',
                     NULL, 0);
         INSERT INTO evaluator_trajectories (job_id, trajectory) VALUES (1, '{\"poses\": [[0, 0, 0, 0]]}');",
    )
    .execute(&pool)
    .await
    .expect("rows at schema 1");
    pool.close().await;

    // The current code opens it: every pending migration runs.
    let store = navi_store::open(&url).await.expect("upgrade");
    let results = store.results(1, 0, 10).await.expect("results");
    assert_eq!(results.len(), 1, "the result survived the rebuild");
    let m = &results[0].metrics;
    assert!(m.success && m.oracle_success);
    assert_eq!((m.ne_m, m.spl, m.ndtw, m.actions), (1.5, 0.8, 0.7, 120));
    assert_eq!(m.outcome["cycles"], 2);
    let t = store.trajectory(1).await.expect("trajectory");
    assert!(
        t.is_some_and(|t| t["poses"].is_array()),
        "the trajectory survived"
    );

    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect(&url)
        .await
        .expect("reconnect");
    let nullable: i64 = sqlx::query_scalar(
        "SELECT \"notnull\" FROM pragma_table_info('results') WHERE name = 'ndtw'",
    )
    .fetch_one(&pool)
    .await
    .expect("table info");
    assert_eq!(nullable, 0, "ndtw may be NULL (not computed)");
    let broken: i64 = sqlx::query_scalar("SELECT count(*) FROM pragma_foreign_key_check")
        .fetch_one(&pool)
        .await
        .expect("foreign key check");
    assert_eq!(broken, 0, "every reference still resolves");
    let version: i64 =
        sqlx::query_scalar("SELECT version FROM navi_schema_component WHERE component = 'store'")
            .fetch_one(&pool)
            .await
            .expect("version");
    assert_eq!(version, 2);
    // The trajectory still follows its result: deleting the sweep cascades to both.
    sqlx::query("PRAGMA foreign_keys = ON")
        .execute(&pool)
        .await
        .expect("fk on");
    sqlx::query("DELETE FROM sweeps")
        .execute(&pool)
        .await
        .expect("delete");
    let left: i64 = sqlx::query_scalar("SELECT count(*) FROM evaluator_trajectories")
        .fetch_one(&pool)
        .await
        .expect("count");
    assert_eq!(
        left, 0,
        "the cascade reaches the trajectory through the new results table"
    );
    pool.close().await;
    let _ = std::fs::remove_dir_all(&dir);
}
