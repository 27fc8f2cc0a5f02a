//! The Redis cache Navi services share (descriptors, VLM answers).
//!
//! A cache, never a store: every operation is bounded in time, a Redis that is down
//! or slow turns into a miss (get) or a skipped write (set), counted and logged, never
//! an error to the caller. Values are opaque bytes under a per-user key prefix, with
//! a TTL and a size bound. It must never hold the only copy of anything.

use redis::AsyncCommands;
use redis::aio::{ConnectionManager, ConnectionManagerConfig};
use sha2::{Digest, Sha256};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum CacheError {
    #[error("invalid redis url {url:?}: {reason}")]
    InvalidUrl { url: String, reason: String },
}

/// Cache behaviour.
#[derive(Debug, Clone)]
pub struct CacheOptions {
    /// Prepended to every key: one prefix per service (and per test).
    pub prefix: String,
    pub ttl: Duration,
    /// Values larger than this are not stored.
    pub max_value_bytes: usize,
    /// Bound on one Redis round trip.
    pub op_timeout: Duration,
}

impl Default for CacheOptions {
    fn default() -> Self {
        CacheOptions {
            prefix: "navi:".into(),
            ttl: Duration::from_secs(7 * 24 * 3600),
            max_value_bytes: 4 * 1024 * 1024,
            op_timeout: Duration::from_millis(250),
        }
    }
}

/// Counters of what the cache did.
#[derive(Debug, Default)]
pub struct CacheStats {
    pub hits: AtomicU64,
    pub misses: AtomicU64,
    pub writes: AtomicU64,
    pub skipped_too_large: AtomicU64,
    pub errors: AtomicU64,
}

/// A snapshot of [`CacheStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CacheCounts {
    pub hits: u64,
    pub misses: u64,
    pub writes: u64,
    pub skipped_too_large: u64,
    pub errors: u64,
}

#[derive(Clone)]
pub struct Cache {
    conn: Option<ConnectionManager>,
    opts: CacheOptions,
    stats: Arc<CacheStats>,
}

impl std::fmt::Debug for Cache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cache")
            .field("enabled", &self.conn.is_some())
            .field("prefix", &self.opts.prefix)
            .finish()
    }
}

impl Cache {
    /// A cache on `url`. Connects lazily: a Redis that is down now is not an error.
    pub fn new(url: &str, opts: CacheOptions) -> Result<Self, CacheError> {
        let invalid = |e: redis::RedisError| CacheError::InvalidUrl {
            url: url.to_string(),
            reason: e.to_string(),
        };
        let client = redis::Client::open(url).map_err(invalid)?;
        let config = ConnectionManagerConfig::new()
            .set_connection_timeout(Some(opts.op_timeout))
            .set_response_timeout(Some(opts.op_timeout))
            .set_number_of_retries(1)
            .set_max_delay(Duration::from_millis(500));
        let conn = ConnectionManager::new_lazy_with_config(client, config).map_err(invalid)?;
        Ok(Cache {
            conn: Some(conn),
            opts,
            stats: Arc::default(),
        })
    }

    /// A cache that caches nothing (switched off).
    pub fn disabled() -> Self {
        Cache {
            conn: None,
            opts: CacheOptions::default(),
            stats: Arc::default(),
        }
    }

    pub fn is_enabled(&self) -> bool {
        self.conn.is_some()
    }

    fn key(&self, key: &str) -> String {
        format!("{}{key}", self.opts.prefix)
    }

    pub fn counts(&self) -> CacheCounts {
        let s = &self.stats;
        CacheCounts {
            hits: s.hits.load(Ordering::Relaxed),
            misses: s.misses.load(Ordering::Relaxed),
            writes: s.writes.load(Ordering::Relaxed),
            skipped_too_large: s.skipped_too_large.load(Ordering::Relaxed),
            errors: s.errors.load(Ordering::Relaxed),
        }
    }

    /// The value under `key`, or None on a miss or any Redis trouble.
    pub async fn get(&self, key: &str) -> Option<Vec<u8>> {
        let mut conn = self.conn.clone()?;
        let full = self.key(key);
        let res =
            tokio::time::timeout(self.opts.op_timeout, conn.get::<_, Option<Vec<u8>>>(&full)).await;
        match res {
            Ok(Ok(Some(v))) => {
                self.stats.hits.fetch_add(1, Ordering::Relaxed);
                Some(v)
            }
            Ok(Ok(None)) => {
                self.stats.misses.fetch_add(1, Ordering::Relaxed);
                None
            }
            Ok(Err(e)) => {
                self.stats.errors.fetch_add(1, Ordering::Relaxed);
                self.stats.misses.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(error = %e, "cache get failed; treating as miss");
                None
            }
            Err(_) => {
                self.stats.errors.fetch_add(1, Ordering::Relaxed);
                self.stats.misses.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("cache get timed out; treating as miss");
                None
            }
        }
    }

    /// Stores `value` under `key` with the default TTL; true when it was written.
    pub async fn set(&self, key: &str, value: &[u8]) -> bool {
        self.set_with_ttl(key, value, self.opts.ttl).await
    }

    pub async fn set_with_ttl(&self, key: &str, value: &[u8], ttl: Duration) -> bool {
        let Some(mut conn) = self.conn.clone() else {
            return false;
        };
        if value.len() > self.opts.max_value_bytes {
            self.stats.skipped_too_large.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        let full = self.key(key);
        let ttl_ms = ttl.as_millis().max(1) as u64;
        let res = tokio::time::timeout(self.opts.op_timeout, async {
            redis::cmd("SET")
                .arg(&full)
                .arg(value)
                .arg("PX")
                .arg(ttl_ms)
                .query_async::<()>(&mut conn)
                .await
        })
        .await;
        match res {
            Ok(Ok(())) => {
                self.stats.writes.fetch_add(1, Ordering::Relaxed);
                true
            }
            Ok(Err(e)) => {
                self.stats.errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(error = %e, "cache set failed; value not cached");
                false
            }
            Err(_) => {
                self.stats.errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("cache set timed out; value not cached");
                false
            }
        }
    }

    /// Removes `key` (used by tests and by eviction experiments).
    pub async fn delete(&self, key: &str) -> bool {
        let Some(mut conn) = self.conn.clone() else {
            return false;
        };
        let full = self.key(key);
        matches!(
            tokio::time::timeout(self.opts.op_timeout, conn.del::<_, i64>(&full)).await,
            Ok(Ok(n)) if n > 0
        )
    }
}

/// A content key: hex SHA-256 over the parts, each length-prefixed so that
/// ("ab","c") and ("a","bc") differ.
pub fn content_key(parts: &[&[u8]]) -> String {
    let mut h = Sha256::new();
    for p in parts {
        h.update((p.len() as u64).to_le_bytes());
        h.update(p);
    }
    hex::encode(h.finalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_keys_are_unambiguous() {
        assert_ne!(content_key(&[b"ab", b"c"]), content_key(&[b"a", b"bc"]));
        assert_eq!(content_key(&[b"x"]), content_key(&[b"x"]));
        assert_eq!(content_key(&[b"x"]).len(), 64);
    }

    #[tokio::test]
    async fn disabled_cache_caches_nothing() {
        let c = Cache::disabled();
        assert!(!c.set("k", b"v").await);
        assert_eq!(c.get("k").await, None);
    }
}
