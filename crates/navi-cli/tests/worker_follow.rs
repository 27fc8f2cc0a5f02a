//! `navi worker` without `--sweep` (the long-running worker of the Kubernetes
//! Deployment and of compose.yaml): it finishes the sweep already queued, picks up a
//! sweep queued after it started, and on SIGTERM exits cleanly with what it did.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
mod procs;
use common::navi;

/// Queues a sweep of `limit` episodes x hops 0 (`--workers 0`); its id.
fn queue(store: &str, limit: &str) -> i64 {
    common::queue_sweep(store, "0", limit, "60")["sweep_id"]
        .as_i64()
        .expect("sweep id")
}

async fn wait_finished(store: &dyn navi_store::Store, sweep: i64) {
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        let p = store.progress(sweep).await.expect("progress");
        if p.finished() {
            assert_eq!(p.done, p.total(), "sweep {sweep}: {p:?}");
            return;
        }
        assert!(
            Instant::now() < deadline,
            "sweep {sweep} not finished: {p:?}"
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_without_sweep_follows_the_queue_until_sigterm() {
    let dir = std::env::temp_dir().join(format!("navi-worker-follow-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let url = format!("sqlite://{}", dir.join("navi.db").display());
    let first = queue(&url, "2");
    let metrics_port = procs::free_port();
    let metrics_addr = format!("127.0.0.1:{metrics_port}");
    let mut worker = navi(&[
        "worker",
        "--store",
        &url,
        "--metrics-listen",
        &metrics_addr,
        "--poll-ms",
        "200",
        "--concurrency",
        "2",
        "--json",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("spawn navi worker");
    let store = navi_store::open(&url).await.expect("store");
    wait_finished(store.as_ref(), first).await;
    // The worker's metrics: its episodes, its sweep's queue, and the RPCs of the
    // services it runs in its process.
    let (code, text) = procs::http_get(metrics_port, "/metrics");
    assert_eq!(code, 200);
    assert_eq!(
        procs::metric(&text, "navi_episodes_finished_total", &[]),
        2.0,
        "{text}"
    );
    assert_eq!(procs::metric(&text, "navi_episodes_running", &[]), 0.0);
    assert!(
        procs::metric(
            &text,
            "navi_rpc_requests_total",
            &[r#"rpc="/navi.v1.Place/Associate""#, r#"code="Ok""#]
        ) >= 2.0,
        "{text}"
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    while procs::metric(
        &procs::http_get(metrics_port, "/metrics").1,
        "navi_sweep_jobs",
        &[r#"state="done""#],
    ) != 2.0
    {
        assert!(Instant::now() < deadline, "navi_sweep_jobs done != 2");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // Still running, waiting for work: a new sweep is picked up.
    assert!(
        worker.try_wait().expect("try_wait").is_none(),
        "worker exited"
    );
    let second = queue(&url, "1");
    wait_finished(store.as_ref(), second).await;
    let status = Command::new("kill")
        .args(["-TERM", &worker.id().to_string()])
        .status()
        .expect("kill");
    assert!(status.success());
    let out = worker.wait_with_output().expect("worker exits");
    assert!(
        out.status.success(),
        "worker: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("report json");
    assert_eq!(report["completed"], 3, "{report}");
    assert_eq!(report["released"], 0, "{report}");
    let _ = std::fs::remove_dir_all(&dir);
}
