//! Per-backbone admission: a bounded queue, a concurrency semaphore, and token
//! buckets for requests/min and tokens/min, shared by every caller in the process.

use crate::error::ReasoningError;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;
use tokio::sync::{Mutex, OwnedSemaphorePermit, Semaphore};
use tokio::time::Instant;

/// A token bucket refilled continuously at `per_min / 60` per second, holding at
/// most one minute's worth.
#[derive(Debug)]
struct Bucket {
    capacity: f64,
    per_sec: f64,
    level: f64,
    at: Instant,
}

impl Bucket {
    fn new(per_min: u32) -> Self {
        let capacity = f64::from(per_min);
        Bucket {
            capacity,
            per_sec: capacity / 60.0,
            level: capacity,
            at: Instant::now(),
        }
    }

    /// Takes `amount` now (possibly going negative) and returns how long the caller
    /// must wait for the level to be non-negative again.
    fn take(&mut self, amount: f64, now: Instant) -> Duration {
        let elapsed = now.saturating_duration_since(self.at).as_secs_f64();
        self.level = (self.level + elapsed * self.per_sec).min(self.capacity);
        self.at = now;
        let amount = amount.min(self.capacity);
        self.level -= amount;
        if self.level >= 0.0 {
            Duration::ZERO
        } else {
            Duration::from_secs_f64(-self.level / self.per_sec)
        }
    }
}

/// Admission control of one backbone.
#[derive(Debug)]
pub struct Limiter {
    name: String,
    semaphore: Arc<Semaphore>,
    waiting: AtomicUsize,
    max_queue: usize,
    requests: Option<Mutex<Bucket>>,
    tokens: Option<Mutex<Bucket>>,
}

/// Held while a call is in flight.
pub struct Admission {
    _permit: OwnedSemaphorePermit,
}

impl Limiter {
    pub fn new(
        name: &str,
        max_concurrency: usize,
        max_queue: usize,
        requests_per_min: u32,
        tokens_per_min: u32,
    ) -> Self {
        Limiter {
            name: name.to_string(),
            semaphore: Arc::new(Semaphore::new(max_concurrency.max(1))),
            waiting: AtomicUsize::new(0),
            max_queue,
            requests: (requests_per_min > 0).then(|| Mutex::new(Bucket::new(requests_per_min))),
            tokens: (tokens_per_min > 0).then(|| Mutex::new(Bucket::new(tokens_per_min))),
        }
    }

    /// Waits for a concurrency slot; refuses when `max_queue` calls already wait.
    pub async fn admit(&self) -> Result<Admission, ReasoningError> {
        let queued = self.waiting.fetch_add(1, Ordering::SeqCst);
        if queued >= self.max_queue && self.semaphore.available_permits() == 0 {
            self.waiting.fetch_sub(1, Ordering::SeqCst);
            return Err(ReasoningError::Overloaded {
                backbone: self.name.clone(),
                queued,
            });
        }
        let permit = self.semaphore.clone().acquire_owned().await;
        self.waiting.fetch_sub(1, Ordering::SeqCst);
        let permit = permit.map_err(|_| ReasoningError::Overloaded {
            backbone: self.name.clone(),
            queued,
        })?;
        Ok(Admission { _permit: permit })
    }

    /// Debits one request and `tokens` estimated tokens, sleeping as the buckets
    /// require; fails when the wait would exceed `budget`.
    pub async fn pace(&self, tokens: u32, budget: Duration) -> Result<(), ReasoningError> {
        let now = Instant::now();
        let mut wait = Duration::ZERO;
        if let Some(b) = &self.requests {
            wait = wait.max(b.lock().await.take(1.0, now));
        }
        if let Some(b) = &self.tokens {
            wait = wait.max(b.lock().await.take(f64::from(tokens), now));
        }
        if wait > budget {
            return Err(ReasoningError::RateLimited {
                backbone: self.name.clone(),
                wait_ms: wait.as_millis() as u64,
            });
        }
        if !wait.is_zero() {
            tracing::debug!(backbone = %self.name, wait_ms = wait.as_millis() as u64, "rate limited");
            tokio::time::sleep(wait).await;
        }
        Ok(())
    }

    pub fn in_flight(&self, max_concurrency: usize) -> usize {
        max_concurrency.saturating_sub(self.semaphore.available_permits())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn requests_per_minute_are_paced() {
        let l = Limiter::new("b", 4, 10, 60, 0);
        let start = Instant::now();
        for _ in 0..60 {
            l.pace(0, Duration::from_secs(120))
                .await
                .expect("within budget");
        }
        assert!(start.elapsed() < Duration::from_millis(10), "a full bucket");
        for _ in 0..5 {
            l.pace(0, Duration::from_secs(120))
                .await
                .expect("within budget");
        }
        let waited = start.elapsed();
        assert!(
            waited >= Duration::from_millis(4900) && waited <= Duration::from_millis(5100),
            "one per second after the burst: {waited:?}"
        );
        let err = Limiter::new("b", 1, 1, 1, 0);
        err.pace(0, Duration::ZERO).await.expect("first");
        assert!(matches!(
            err.pace(0, Duration::from_secs(1)).await,
            Err(ReasoningError::RateLimited { .. })
        ));
    }

    #[tokio::test(start_paused = true)]
    async fn tokens_per_minute_are_paced() {
        let l = Limiter::new("b", 4, 10, 0, 6000);
        l.pace(6000, Duration::from_secs(120)).await.expect("burst");
        let start = Instant::now();
        l.pace(1000, Duration::from_secs(120)).await.expect("paced");
        let waited = start.elapsed();
        assert!(
            (Duration::from_millis(9900)..=Duration::from_millis(10100)).contains(&waited),
            "{waited:?}"
        );
    }

    #[tokio::test]
    async fn the_queue_is_bounded() {
        let l = Arc::new(Limiter::new("b", 1, 0, 0, 0));
        let held = l.admit().await.expect("first slot");
        assert!(matches!(
            l.admit().await,
            Err(ReasoningError::Overloaded { .. })
        ));
        drop(held);
        assert!(l.admit().await.is_ok());
    }
}
