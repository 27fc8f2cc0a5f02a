//! Against the real Redis (NAVI_TEST_REDIS_URL, default 127.0.0.1:6379), one key
//! prefix per test.

use navi_cache::{Cache, CacheOptions};
use std::time::Duration;

fn url() -> String {
    std::env::var("NAVI_TEST_REDIS_URL").unwrap_or_else(|_| "redis://127.0.0.1:6379".into())
}

fn opts(test: &str) -> CacheOptions {
    CacheOptions {
        prefix: format!("navi-test:{test}:{}:{}:", std::process::id(), uuid_like()),
        ttl: Duration::from_secs(60),
        max_value_bytes: 1024,
        op_timeout: Duration::from_millis(500),
    }
}

fn uuid_like() -> u128 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0)
}

#[tokio::test]
async fn binary_values_round_trip_under_a_prefix() {
    let o = opts("roundtrip");
    let prefix = o.prefix.clone();
    let cache = Cache::new(&url(), o).expect("cache");
    let value: Vec<u8> = (0..=255u8).chain([0, 0, 255]).collect();
    assert_eq!(cache.get("k").await, None);
    assert!(cache.set("k", &value).await);
    assert_eq!(cache.get("k").await, Some(value.clone()));
    // the key really lives under the prefix
    let client = redis::Client::open(url()).expect("client");
    let mut conn = client
        .get_multiplexed_async_connection()
        .await
        .expect("conn");
    let raw: Option<Vec<u8>> = redis::cmd("GET")
        .arg(format!("{prefix}k"))
        .query_async(&mut conn)
        .await
        .expect("get");
    assert_eq!(raw, Some(value));
    let counts = cache.counts();
    assert_eq!(
        (counts.hits, counts.misses, counts.writes, counts.errors),
        (1, 1, 1, 0)
    );
    assert!(cache.delete("k").await);
}

#[tokio::test]
async fn oversize_values_are_not_stored_and_ttl_expires() {
    let cache = Cache::new(&url(), opts("bounds")).expect("cache");
    assert!(!cache.set("big", &vec![7u8; 2048]).await);
    assert_eq!(cache.counts().skipped_too_large, 1);
    assert_eq!(cache.get("big").await, None);
    assert!(
        cache
            .set_with_ttl("short", b"v", Duration::from_millis(50))
            .await
    );
    tokio::time::sleep(Duration::from_millis(120)).await;
    assert_eq!(cache.get("short").await, None, "expired by TTL");
}

#[tokio::test]
async fn redis_down_means_misses_not_errors() {
    // Nothing listens on port 1.
    let cache = Cache::new("redis://127.0.0.1:1", opts("down")).expect("lazy cache");
    let started = std::time::Instant::now();
    assert!(!cache.set("k", b"v").await);
    assert_eq!(cache.get("k").await, None);
    assert!(
        started.elapsed() < Duration::from_secs(3),
        "bounded in time: {:?}",
        started.elapsed()
    );
    assert!(cache.counts().errors >= 2);
}

#[test]
fn malformed_urls_are_rejected_clearly() {
    let err = Cache::new("http://nope", CacheOptions::default()).expect_err("bad url");
    assert!(err.to_string().contains("invalid redis url"), "{err}");
}
