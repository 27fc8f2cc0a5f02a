//! `navi` with trace export on (NAVI_OTLP_ENDPOINT, as in compose.yaml and the
//! Kubernetes ConfigMap): the exporter is built inside the command's Tokio runtime,
//! so the command runs, and a collector that is down costs nothing but export errors.

use std::process::{Command, Stdio};

#[test]
fn navi_runs_with_an_otlp_endpoint_that_is_down() {
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("port")
        .port();
    let mut c = Command::new(env!("CARGO_BIN_EXE_navi"));
    for (k, _) in std::env::vars() {
        if k.starts_with("NAVI_") {
            c.env_remove(k);
        }
    }
    let out = c
        .args(["services", "--json"])
        .env("NAVI_OTLP_ENDPOINT", format!("http://127.0.0.1:{closed}"))
        .stdin(Stdio::null())
        .output()
        .expect("navi services");
    assert!(
        out.status.success(),
        "navi with NAVI_OTLP_ENDPOINT: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["services"].as_array().is_some_and(|s| !s.is_empty()));
}
