//! CPU time by component: the thread CPU clock read around a piece of blocking work
//! (a perception batch, a visit's descriptors, a tracking step, a render), summed
//! per component in this process. `navi run` prints the table beside the process's
//! own CPU time, so what no component claims (gRPC, encoding, the runtime) shows as
//! the rest; the same sums are the `navi_cpu_seconds_total` counters.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicU64;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ComponentLabel {
    component: &'static str,
}

struct Meter {
    sums: Mutex<BTreeMap<&'static str, (Duration, u64)>>,
    counters: Family<ComponentLabel, Counter<f64, AtomicU64>>,
}

fn meter() -> &'static Meter {
    static M: OnceLock<Meter> = OnceLock::new();
    M.get_or_init(|| {
        let m = Meter {
            sums: Mutex::new(BTreeMap::new()),
            counters: Family::default(),
        };
        crate::metrics::register(
            "navi_cpu_seconds",
            "CPU time of blocking work, by component (thread CPU clock)",
            m.counters.clone(),
        );
        m
    })
}

fn as_duration(t: rustix::time::Timespec) -> Duration {
    Duration::new(
        u64::try_from(t.tv_sec).unwrap_or(0),
        u32::try_from(t.tv_nsec).unwrap_or(0),
    )
}

/// CPU time the calling thread has used.
pub fn thread_cpu() -> Duration {
    as_duration(rustix::time::clock_gettime(
        rustix::time::ClockId::ThreadCPUTime,
    ))
}

/// CPU time the whole process has used (every thread).
pub fn process_cpu() -> Duration {
    as_duration(rustix::time::clock_gettime(
        rustix::time::ClockId::ProcessCPUTime,
    ))
}

/// Runs `f` on this thread and books the CPU time it used to `component`.
pub fn metered<T>(component: &'static str, f: impl FnOnce() -> T) -> T {
    let t0 = thread_cpu();
    let out = f();
    let used = thread_cpu().saturating_sub(t0);
    let m = meter();
    if let Ok(mut sums) = m.sums.lock() {
        let e = sums.entry(component).or_default();
        e.0 += used;
        e.1 += 1;
    }
    m.counters
        .get_or_create(&ComponentLabel { component })
        .inc_by(used.as_secs_f64());
    out
}

/// One component's sum.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ComponentCpu {
    pub component: String,
    pub cpu_s: f64,
    pub calls: u64,
}

/// Every component's sum so far, by name.
pub fn snapshot() -> Vec<ComponentCpu> {
    meter()
        .sums
        .lock()
        .map(|s| {
            s.iter()
                .map(|(c, (d, n))| ComponentCpu {
                    component: (*c).to_string(),
                    cpu_s: d.as_secs_f64(),
                    calls: *n,
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The sums accrued since `before` (a snapshot taken earlier).
pub fn since(before: &[ComponentCpu]) -> Vec<ComponentCpu> {
    snapshot()
        .into_iter()
        .map(|mut c| {
            if let Some(b) = before.iter().find(|b| b.component == c.component) {
                c.cpu_s -= b.cpu_s;
                c.calls -= b.calls.min(c.calls);
            }
            c
        })
        .filter(|c| c.calls > 0)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spin(d: Duration) -> u64 {
        let t0 = thread_cpu();
        let mut x = 0u64;
        while thread_cpu().saturating_sub(t0) < d {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        x
    }

    #[test]
    fn work_is_booked_to_its_component_and_sleep_is_not() {
        let before = snapshot();
        metered("test.spin", || spin(Duration::from_millis(30)));
        metered("test.sleep", || {
            std::thread::sleep(Duration::from_millis(30))
        });
        let got = since(&before);
        let spin_s = got
            .iter()
            .find(|c| c.component == "test.spin")
            .expect("spin booked");
        assert!(spin_s.cpu_s >= 0.03 && spin_s.cpu_s < 0.2, "{got:?}");
        assert_eq!(spin_s.calls, 1);
        let sleep_s = got
            .iter()
            .find(|c| c.component == "test.sleep")
            .expect("sleep booked");
        assert!(sleep_s.cpu_s < 0.01, "sleeping uses no CPU: {got:?}");
        assert!(process_cpu() >= Duration::from_millis(30));
    }
}
