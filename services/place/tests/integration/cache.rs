//! The descriptor cache against the real Redis (NAVI_TEST_REDIS_URL, default
//! 127.0.0.1:6379), one key prefix per test: hits, eviction and recomputation, Redis
//! down, and the same decision whichever way a descriptor was obtained.

use crate::common;

use common::*;
use navi_cache::{Cache, CacheOptions};
use navi_place::{BowOrb, PlaceConfig, PlaceService};
use navi_proto::v1;
use std::sync::Arc;
use std::time::Duration;

fn service_with(url: &str, prefix: &str) -> (PlaceService, Cache) {
    let cache = Cache::new(
        url,
        CacheOptions {
            prefix: prefix.to_string(),
            ttl: Duration::from_secs(120),
            max_value_bytes: 2 * 1024 * 1024,
            op_timeout: Duration::from_millis(300),
        },
    )
    .expect("cache");
    let svc = PlaceService::with_parts(
        PlaceConfig::default(),
        Arc::new(BowOrb::shipped().expect("vocabulary")),
        cache.clone(),
    );
    (svc, cache)
}

async fn decide(
    h: &mut PlaceHandle,
    visit: &v1::VisitDescriptor,
    anchor: &v1::VisitDescriptor,
) -> v1::AssociateResponse {
    h.client
        .associate(v1::AssociateRequest {
            visit: Some(visit.clone()),
            candidates: vec![v1::AnchorCandidate {
                anchor_id: "anchor".into(),
                canonical: Some(anchor.clone()),
            }],
        })
        .await
        .expect("associate")
        .into_inner()
}

#[tokio::test]
async fn hit_eviction_recompute_and_the_same_decision() {
    let prefix = unique_prefix("evict");
    let (svc, cache) = service_with(&redis_url(), &prefix);
    let mut h = spawn_place(svc).await;
    let w = world(2);
    let (a, _) = two_places(&w, 3.0);
    let anchor_scan = scan(&w, a[0], a[1], 0.0);
    let query_scan = scan(&w, a[0], a[1] + 0.4, 200.0);

    let first = h
        .client
        .build_visit(build_request(anchor_scan.clone()))
        .await
        .expect("build")
        .into_inner();
    assert!(!first.cache_hit);
    let anchor = first.visit.expect("visit");
    let second = h
        .client
        .build_visit(build_request(anchor_scan.clone()))
        .await
        .expect("build")
        .into_inner();
    assert!(second.cache_hit, "second build is served from redis");
    assert_eq!(
        second.visit.as_ref(),
        Some(&anchor),
        "identical descriptors"
    );
    // The value really is in Redis, in binary, under the test's prefix.
    let client = redis::Client::open(redis_url()).expect("client");
    let mut conn = client
        .get_multiplexed_async_connection()
        .await
        .expect("conn");
    let raw: Option<Vec<u8>> = redis::cmd("GET")
        .arg(format!("{prefix}{}", anchor.content_hash))
        .query_async(&mut conn)
        .await
        .expect("get");
    let raw = raw.expect("stored under the prefix");
    assert!(
        raw.len() > 1000 && raw[0] == navi_place::visit::CACHE_VERSION,
        "versioned binary value"
    );
    let ttl_ms: i64 = redis::cmd("PTTL")
        .arg(format!("{prefix}{}", anchor.content_hash))
        .query_async(&mut conn)
        .await
        .expect("pttl");
    assert!(ttl_ms > 0 && ttl_ms <= 120_000, "ttl set: {ttl_ms}");

    let query = h
        .client
        .build_visit(build_request(query_scan.clone()))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    let cached_decision = decide(&mut h, &query, &anchor).await;

    // Evict both; the next builds recompute the very same descriptors.
    assert!(cache.delete(&anchor.content_hash).await);
    assert!(cache.delete(&query.content_hash).await);
    let re_anchor = h
        .client
        .build_visit(build_request(anchor_scan))
        .await
        .expect("build")
        .into_inner();
    assert!(!re_anchor.cache_hit, "evicted: recomputed");
    let re_query = h
        .client
        .build_visit(build_request(query_scan))
        .await
        .expect("build")
        .into_inner();
    assert!(!re_query.cache_hit);
    assert_eq!(re_anchor.visit.as_ref(), Some(&anchor));
    let recomputed_decision = decide(
        &mut h,
        re_query.visit.as_ref().expect("visit"),
        re_anchor.visit.as_ref().expect("visit"),
    )
    .await;
    assert_eq!(cached_decision, recomputed_decision);
    assert!(
        matches!(
            cached_decision.decision,
            Some(v1::associate_response::Decision::Same(_))
        ),
        "{cached_decision:?}"
    );
    let counts = cache.counts();
    assert!(counts.hits >= 1 && counts.writes >= 4, "{counts:?}");
}

#[tokio::test]
async fn redis_down_is_slower_not_wrong() {
    let w = world(2);
    let (a, _) = two_places(&w, 3.0);
    let anchor_scan = scan(&w, a[0], a[1], 0.0);
    let query_scan = scan(&w, a[0] + 0.3, a[1], 90.0);

    let (up, _) = service_with(&redis_url(), &unique_prefix("up"));
    let mut up = spawn_place(up).await;
    // Nothing listens on port 1.
    let (down, down_cache) = service_with("redis://127.0.0.1:1", &unique_prefix("down"));
    let mut down = spawn_place(down).await;

    let mut visits = Vec::new();
    for h in [&mut up, &mut down] {
        let mut pair = Vec::new();
        for s in [&anchor_scan, &query_scan, &anchor_scan] {
            let r = h
                .client
                .build_visit(build_request(s.clone()))
                .await
                .expect("build works without redis")
                .into_inner();
            pair.push(r);
        }
        visits.push(pair);
    }
    assert!(visits[0][2].cache_hit, "with redis, the repeat is a hit");
    assert!(
        visits[1].iter().all(|r| !r.cache_hit),
        "without redis, never a hit"
    );
    assert_eq!(visits[0][0].visit, visits[1][0].visit);
    assert_eq!(visits[0][1].visit, visits[1][1].visit);
    let d_up = decide(
        &mut up,
        visits[0][1].visit.as_ref().expect("v"),
        visits[0][2].visit.as_ref().expect("v"),
    )
    .await;
    let d_down = decide(
        &mut down,
        visits[1][1].visit.as_ref().expect("v"),
        visits[1][2].visit.as_ref().expect("v"),
    )
    .await;
    assert_eq!(d_up, d_down);
    assert!(down_cache.counts().errors >= 1, "{:?}", down_cache.counts());
}

#[tokio::test]
async fn a_corrupt_cached_value_is_recomputed() {
    let prefix = unique_prefix("corrupt");
    let (svc, cache) = service_with(&redis_url(), &prefix);
    let mut h = spawn_place(svc).await;
    let w = world(3);
    let (a, _) = two_places(&w, 3.0);
    let s = scan(&w, a[0], a[1], 0.0);
    let first = h
        .client
        .build_visit(build_request(s.clone()))
        .await
        .expect("build")
        .into_inner()
        .visit
        .expect("visit");
    assert!(cache.set(&first.content_hash, b"\x01garbage").await);
    let again = h
        .client
        .build_visit(build_request(s))
        .await
        .expect("build")
        .into_inner();
    assert!(!again.cache_hit);
    assert_eq!(again.visit.as_ref(), Some(&first));
}
