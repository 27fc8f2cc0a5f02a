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
}

impl Counts {
    /// The progress line after `elapsed`: rates and the ETA once an episode is done.
    pub fn line(&self, elapsed: Duration) -> String {
        let mins = elapsed.as_secs_f64() / 60.0;
        let rate = if mins > 0.0 {
            self.done as f64 / mins
        } else {
            0.0
        };
        let left = self.total.saturating_sub(self.done);
        let eta = if self.done == 0 || rate <= 0.0 {
            "-".to_string()
        } else {
            clock(Duration::from_secs_f64(left as f64 / rate * 60.0))
        };
        let sr = if self.done == 0 {
            "-".to_string()
        } else {
            format!("{:.1} %", 100.0 * self.successes as f64 / self.done as f64)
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

    pub fn counts(&self) -> Counts {
        self.counts.lock().map(|c| *c).unwrap_or_default()
    }

    pub fn line(&self) -> String {
        self.counts().line(self.started.elapsed())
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
                successes: 1
            }
        );
    }
}
