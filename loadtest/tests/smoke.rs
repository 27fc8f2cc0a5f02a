//! A smoke run of both scenarios, small and quick (the measured runs are in
//! docs/benchmarks.md): the figures are computed, not just printed.

use std::process::{Command, Stdio};

fn loadtest(args: &[&str]) -> serde_json::Value {
    let mut c = Command::new(env!("CARGO_BIN_EXE_navi-loadtest"));
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    let out = c
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("navi-loadtest");
    assert!(
        out.status.success(),
        "navi-loadtest {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn a_small_sweep_wave_measures_its_vlm_floor() {
    let r = loadtest(&[
        "sweep",
        "--concurrency",
        "2",
        "--max-cycles",
        "1",
        "--latency-scale",
        "0.05",
        "--json",
    ]);
    let w = &r["waves"][0];
    assert_eq!(w["episodes"], 2, "{r}");
    assert_eq!(w["errors"], 0, "{r}");
    // Each episode makes at least a decomposition and a ranking call, whose emulated
    // latencies at 0.05x are 100 ms and 315 ms: the floor is measured, not zero.
    let floor = w["vlm_floor_mean_s"].as_f64().expect("floor");
    assert!(floor >= 0.4, "{r}");
    let ratio = w["wall_over_floor"].as_f64().expect("ratio");
    assert!(ratio >= 1.0, "wall time below the VLM floor: {r}");
}

#[test]
fn rpc_load_counts_requests_per_service() {
    let r = loadtest(&[
        "rpc",
        "--services",
        "place,sim",
        "--clients",
        "1,2",
        "--seconds",
        "0.5",
        "--json",
    ]);
    let points = r["points"].as_array().expect("points");
    assert_eq!(points.len(), 4, "{r}");
    for p in points {
        assert!(p["requests"].as_u64().unwrap_or(0) > 0, "{p}");
        assert_eq!(p["errors"], 0, "{p}");
    }
}
