//! The CPU profile of a run by component: what this process's blocking work cost
//! (`navi_service::cpu`), per episode and as a share of the process's own CPU time;
//! what no component claims (gRPC, encoding between services, the runtime, the loop)
//! is the rest.

use navi_service::cpu::{self, ComponentCpu};
use std::time::Duration;

/// The meters when the run started.
pub struct Start {
    components: Vec<ComponentCpu>,
    process: Duration,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub component: String,
    pub cpu_s: f64,
    pub calls: u64,
    pub per_episode_ms: f64,
    /// Of the process's CPU time over the run.
    pub share: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct Profile {
    pub episodes: usize,
    pub process_cpu_s: f64,
    pub process_per_episode_s: f64,
    /// Process CPU time no component claimed.
    pub rest_cpu_s: f64,
    /// Largest first.
    pub components: Vec<Row>,
}

impl Start {
    pub fn now() -> Start {
        Start {
            components: cpu::snapshot(),
            process: cpu::process_cpu(),
        }
    }

    /// The profile of what ran since, over `episodes` episodes.
    pub fn profile(&self, episodes: usize) -> Profile {
        let process = cpu::process_cpu()
            .saturating_sub(self.process)
            .as_secs_f64();
        let n = episodes.max(1) as f64;
        let mut components: Vec<Row> = cpu::since(&self.components)
            .into_iter()
            .map(|c| Row {
                per_episode_ms: c.cpu_s * 1000.0 / n,
                share: if process > 0.0 {
                    c.cpu_s / process
                } else {
                    0.0
                },
                component: c.component,
                cpu_s: c.cpu_s,
                calls: c.calls,
            })
            .collect();
        components.sort_by(|a, b| b.cpu_s.total_cmp(&a.cpu_s));
        let claimed: f64 = components.iter().map(|r| r.cpu_s).sum();
        Profile {
            episodes,
            process_cpu_s: process,
            process_per_episode_s: process / n,
            rest_cpu_s: (process - claimed).max(0.0),
            components,
        }
    }
}

impl Profile {
    /// The table as aligned text.
    pub fn text(&self) -> String {
        let n = self.episodes.max(1) as f64;
        let mut out = format!(
            "CPU by component ({} episodes, this process {:.1} s, {:.2} s an episode):\n  {:<24} {:>9} {:>9} {:>13} {:>6}\n",
            self.episodes,
            self.process_cpu_s,
            self.process_per_episode_s,
            "component",
            "CPU s",
            "calls",
            "ms / episode",
            "share"
        );
        let row = |name: &str, s: f64, calls: String| {
            format!(
                "  {:<24} {:>9.2} {:>9} {:>13.1} {:>5.1}%\n",
                name,
                s,
                calls,
                s * 1000.0 / n,
                if self.process_cpu_s > 0.0 {
                    100.0 * s / self.process_cpu_s
                } else {
                    0.0
                }
            )
        };
        for r in &self.components {
            out += &row(&r.component, r.cpu_s, r.calls.to_string());
        }
        out += &row("(rest of the process)", self.rest_cpu_s, "-".into());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_profile_counts_what_ran_since_the_start() {
        cpu::metered("profile.before", || std::hint::black_box(1 + 1));
        let start = Start::now();
        let spin = |d: Duration| {
            let t0 = cpu::thread_cpu();
            while cpu::thread_cpu().saturating_sub(t0) < d {}
        };
        cpu::metered("profile.work", || spin(Duration::from_millis(40)));
        let p = start.profile(2);
        let work = p
            .components
            .iter()
            .find(|r| r.component == "profile.work")
            .expect("booked");
        assert!(work.cpu_s >= 0.04 && (work.per_episode_ms - work.cpu_s * 500.0).abs() < 1e-9);
        assert!(p.components.iter().all(|r| r.component != "profile.before"));
        assert!(p.process_cpu_s >= work.cpu_s && work.share > 0.0 && work.share <= 1.0);
        let text = p.text();
        assert!(
            text.contains("profile.work") && text.contains("(rest of the process)"),
            "{text}"
        );
    }
}
