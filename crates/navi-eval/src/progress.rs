//! Live progress of a run of episodes: done / running / failed / total, episodes per
//! minute, the time left at that pace and the success rate so far. Shared by the
//! episode tasks (which report starts and ends) and whoever shows it (a line on a
//! terminal's stderr, redrawn in place).

use std::sync::Mutex;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counts {
    pub total: usize,
    pub running: usize,
    pub done: usize,
    /// Finished with an error (counted in `done` too).
    pub failed: usize,
    pub successes: usize,
    /// Finished episodes whose outcome `successes` counts, when that is not all of
    /// `done` (a sweep's other workers finish episodes this process did not see);
    /// 0: all of them.
    pub scored: usize,
    /// Episodes already done when this count started (a sweep joined midway): left
    /// out of the pace.
    pub done_before: usize,
}

impl Counts {
    /// The progress line after `elapsed`: rates and the ETA once an episode is done.
    pub fn line(&self, elapsed: Duration) -> String {
        let rate = self.per_minute(elapsed);
        let eta = self
            .eta(elapsed)
            .map(clock)
            .unwrap_or_else(|| "-".to_string());
        let scored = if self.scored > 0 {
            self.scored
        } else {
            self.done
        };
        let sr = if scored == 0 {
            "-".to_string()
        } else {
            format!("{:.1} %", 100.0 * self.successes as f64 / scored as f64)
        };
        format!(
            "{}/{} done, {} running, {} failed | {rate:.1} episodes/min | ETA {eta} | SR so far {sr} | {}",
            self.done,
            self.total,
            self.running,
            self.failed,
            clock(elapsed)
        )
    }
}

impl Counts {
    /// Episodes finished a minute since the count started.
    pub fn per_minute(&self, elapsed: Duration) -> f64 {
        let mins = elapsed.as_secs_f64() / 60.0;
        let done = self.done.saturating_sub(self.done_before);
        if mins > 0.0 { done as f64 / mins } else { 0.0 }
    }

    /// The time the episodes left take at that pace (`None` before the first).
    pub fn eta(&self, elapsed: Duration) -> Option<Duration> {
        let rate = self.per_minute(elapsed);
        (rate > 0.0).then(|| {
            let left = self.total.saturating_sub(self.done);
            Duration::from_secs_f64(left as f64 / rate * 60.0)
        })
    }
}

fn clock(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, (s % 3600) / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

/// The counts behind a lock, and when the run started.
pub struct Progress {
    counts: Mutex<Counts>,
    started: Instant,
}

impl Progress {
    pub fn new(total: usize) -> Self {
        Progress {
            counts: Mutex::new(Counts {
                total,
                ..Counts::default()
            }),
            started: Instant::now(),
        }
    }

    fn update(&self, f: impl FnOnce(&mut Counts)) {
        if let Ok(mut c) = self.counts.lock() {
            f(&mut c);
        }
    }

    pub fn started_one(&self) {
        self.update(|c| c.running += 1);
    }

    pub fn finished_one(&self, success: bool, errored: bool) {
        self.update(|c| {
            c.running = c.running.saturating_sub(1);
            c.done += 1;
            c.failed += usize::from(errored);
            c.successes += usize::from(success);
        });
    }

    /// An episode given back unfinished (its lease lost, the worker shut down).
    pub fn abandoned_one(&self) {
        self.update(|c| c.running = c.running.saturating_sub(1));
    }

    pub fn counts(&self) -> Counts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }

    pub fn line(&self) -> String {
        self.counts().line(self.started.elapsed())
    }

    /// A sweep's counts: its jobs as the store has them (every worker's), the
    /// success rate over this process's episodes, the pace since `done_before`.
    /// "failed" counts jobs that failed outright and the episodes this process saw
    /// end in an error.
    pub fn of_sweep(&self, store: &navi_store::Progress, done_before: usize) -> Counts {
        let mine = self.counts();
        Counts {
            total: store.total() as usize,
            running: store.running as usize,
            done: (store.done + store.failed) as usize,
            // Jobs that failed outright, and the episodes this process saw end in an
            // error (recorded as done, with their error).
            failed: store.failed as usize + mine.failed,
            successes: mine.successes,
            scored: mine.done,
            done_before,
        }
    }

    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_has_counts_rate_eta_and_sr() {
        let c = Counts {
            total: 100,
            running: 2,
            done: 10,
            failed: 1,
            successes: 3,
            ..Counts::default()
        };
        // 10 episodes in 2 minutes: 5 a minute, 90 left take 18 minutes.
        let line = c.line(Duration::from_secs(120));
        assert_eq!(
            line,
            "10/100 done, 2 running, 1 failed | 5.0 episodes/min | ETA 18m00s | SR so far 30.0 % | 2m00s"
        );
        let start = Counts {
            total: 4,
            ..Counts::default()
        };
        assert!(start.line(Duration::ZERO).contains("ETA - | SR so far -"));
        let p = Progress::new(2);
        p.started_one();
        p.started_one();
        p.finished_one(true, false);
        p.finished_one(false, true);
        assert_eq!(
            p.counts(),
            Counts {
                total: 2,
                running: 0,
                done: 2,
                failed: 1,
                successes: 1,
                ..Counts::default()
            }
        );
        p.started_one();
        p.abandoned_one();
        assert_eq!((p.counts().running, p.counts().done), (0, 2));
        // A sweep joined with 40 of 100 done: 10 more in 2 minutes is 5 a minute, the
        // 50 left take 10 minutes; SR over the 10 this process scored.
        let joined = Counts {
            total: 100,
            done: 50,
            done_before: 40,
            successes: 4,
            scored: 10,
            ..Counts::default()
        };
        assert_eq!(
            joined.line(Duration::from_secs(120)),
            "50/100 done, 0 running, 0 failed | 5.0 episodes/min | ETA 10m00s | SR so far 40.0 % | 2m00s"
        );
    }
}
