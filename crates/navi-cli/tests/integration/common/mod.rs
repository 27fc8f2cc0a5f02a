//! What the process-level tests of `navi` share: the command, and queueing a sweep.

use std::process::{Command, Stdio};

/// The `navi` binary with `args`, without the test's own `NAVI_*` variables (they are
/// not settings of the command, and unknown ones are refused).
pub fn navi(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navi"));
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    c.env("NAVI_LOG", "warn").args(args).stdin(Stdio::null());
    c
}

/// Queues a sweep (`navi sweep --workers 0`: no worker here) of `limit` episodes of
/// backbone navi-rules x `hops`, at most `max_actions` each at 15 degree turns; its
/// JSON answer.
pub fn queue_sweep(store: &str, hops: &str, limit: &str, max_actions: &str) -> serde_json::Value {
    let out = navi(&[
        "sweep",
        "--store",
        store,
        "--backbones",
        "navi-rules",
        "--hops",
        hops,
        "--limit",
        limit,
        "--max-actions",
        max_actions,
        // The budgets of these queue tests were sized for 15 degree turns (a
        // 20-turn scan); they test the queue, not the benchmark protocol.
        "--turn-step-deg",
        "15",
        "--workers",
        "0",
        "--json",
    ])
    .output()
    .expect("navi sweep");
    assert!(
        out.status.success(),
        "navi sweep: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("sweep json")
}
