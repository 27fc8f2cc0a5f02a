//! Migrations against the real Postgres, a fresh database per test.

use navi_store::{MIGRATOR, TestDatabase, migrate, test_admin_url};

#[tokio::test]
async fn migrations_apply_once_and_are_idempotent() {
    let db = TestDatabase::create(&test_admin_url())
        .await
        .expect("fresh database");
    let applied: i64 = sqlx::query_scalar("SELECT count(*) FROM _sqlx_migrations WHERE success")
        .fetch_one(&db.pool)
        .await
        .expect("count");
    assert_eq!(applied as usize, MIGRATOR.iter().count());
    assert!(applied >= 1);
    // a second run changes nothing
    migrate(&db.pool).await.expect("re-run");
    let version: i32 = sqlx::query_scalar(
        "SELECT version FROM navi_schema_component WHERE component = 'foundation'",
    )
    .fetch_one(&db.pool)
    .await
    .expect("foundation row");
    assert_eq!(version, 1);
    // constraints are real
    let bad = sqlx::query("INSERT INTO navi_schema_component (component, version) VALUES ('x', 0)")
        .execute(&db.pool)
        .await;
    assert!(bad.is_err(), "version must be positive");
    db.drop_database().await.expect("drop");
}

#[tokio::test]
async fn bad_urls_fail_with_a_clear_error() {
    let err = navi_store::connect("not a url", 1)
        .await
        .expect_err("bad url");
    assert!(err.to_string().contains("invalid database url"), "{err}");
}
