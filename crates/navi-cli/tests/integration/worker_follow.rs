//! `navi worker` without `--sweep` (the long-running worker of the Kubernetes
//! Deployment and of compose.yaml): it finishes the sweep already queued, picks up a
//! sweep queued after it started, and on SIGTERM exits cleanly with what it did.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common;
use crate::procs;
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

/// A sweep whose results are written straight into a SQLite store: backbones `a`
/// and `b` x configuration `hops=1` over episodes 0..10, succeeding where `wins`
/// says (per backbone). Its id.
async fn results_sweep(store: &dyn navi_store::Store, wins: &[(&str, [bool; 10])]) -> i64 {
    use navi_store::{EpisodeMetrics, JobSpec, SweepSpec};
    let jobs = wins
        .iter()
        .flat_map(|(backbone, _)| {
            (0..10).map(|i| JobSpec {
                split: "train".into(),
                episode_id: i.to_string(),
                backbone: backbone.to_string(),
                config_label: "hops=1".into(),
                config: serde_json::json!({ "hops": 1 }),
            })
        })
        .collect();
    let id = store
        .create_sweep(&SweepSpec {
            label: "compare".into(),
            config: serde_json::json!({}),
            max_attempts: 1,
            jobs,
        })
        .await
        .expect("sweep");
    while let Some(claim) = store
        .claim(id, "t", Duration::from_secs(60))
        .await
        .expect("claim")
    {
        let spec = &claim.job.spec;
        let i: usize = spec.episode_id.parse().expect("id");
        let won = wins
            .iter()
            .find(|(b, _)| *b == spec.backbone)
            .map(|(_, w)| w[i])
            .expect("backbone");
        let metrics = EpisodeMetrics {
            success: won,
            oracle_success: won,
            ne_m: if won { 1.0 } else { 6.0 },
            spl: if won { 0.5 } else { 0.0 },
            ndtw: 0.0,
            path_length_m: 5.0,
            actions: 100,
            wall_time_s: 1.0,
            vlm_calls: 1,
            cost_usd: 0.0,
            outcome: serde_json::Value::Null,
            error: None,
        };
        store
            .complete(&claim.lease, &metrics, None)
            .await
            .expect("complete");
    }
    id
}

#[tokio::test]
async fn navi_report_compares_two_arms_and_two_sweeps_episode_by_episode() {
    let dir = std::env::temp_dir().join(format!("navi-report-compare-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let url = format!("sqlite://{}", dir.join("navi.db").display());
    let store = navi_store::open(&url).await.expect("store");
    let (t, f) = (true, false);
    // a alone succeeds on 0..5, b alone on 5, both on 6, neither on 7..10.
    let sweep = results_sweep(
        store.as_ref(),
        &[
            ("a", [t, t, t, t, t, f, t, f, f, f]),
            ("b", [f, f, f, f, f, t, t, f, f, f]),
        ],
    )
    .await;
    // An earlier sweep of a: it succeeded on 6 only.
    let before = results_sweep(store.as_ref(), &[("a", [f, f, f, f, f, f, t, f, f, f])]).await;
    // `navi report SWEEP` into DIR/`out` with `more` arguments.
    let report = |out: &str, more: &[&str]| {
        let (id, out) = (sweep.to_string(), dir.join(out).display().to_string());
        let mut args = vec!["report", &id, "--store", &url, "--out", &out];
        args.extend_from_slice(more);
        navi(&args).output().expect("navi report")
    };
    let before_id = before.to_string();
    let out = report(
        "report",
        &["--compare", "a,b", "--baseline", &before_id, "--json"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let ab = &r["compared"][0];
    assert_eq!(
        (ab["a"].as_str(), ab["b"].as_str()),
        (Some("a/hops=1"), Some("b/hops=1"))
    );
    assert_eq!(ab["episodes_paired"], 10);
    assert_eq!(
        (
            ab["only_a_succeeded"].as_u64(),
            ab["only_b_succeeded"].as_u64()
        ),
        (Some(5), Some(1))
    );
    // SR 6/10 - 2/10; SPL 0.5 * (6 - 2) / 10; McNemar 2 * P(Bin(6, 1/2) <= 1) = 14/64.
    let close = |v: &serde_json::Value, x: f64| (v.as_f64().expect("number") - x).abs() < 1e-9;
    assert!(close(&ab["sr_difference"]["value"], 0.4), "{ab}");
    assert!(close(&ab["spl_difference"]["value"], 0.2), "{ab}");
    assert!(close(&ab["mcnemar_p"], 14.0 / 64.0), "{ab}");
    let lo = ab["sr_difference"]["lo"].as_f64().expect("lo");
    let hi = ab["sr_difference"]["hi"].as_f64().expect("hi");
    assert!(lo < 0.4 && 0.4 < hi && lo >= -1.0 && hi <= 1.0, "{ab}");
    // Against the baseline sweep, a gained 5 episodes and lost none: p = 2 / 32.
    let base = &r["compared"][1];
    assert_eq!(base["a"], format!("sweep {sweep} a/hops=1"));
    assert!(close(&base["sr_difference"]["value"], 0.5), "{base}");
    assert!(close(&base["mcnemar_p"], 2.0 / 32.0), "{base}");
    // The report's own section: the one pair that differs in one factor.
    let md = std::fs::read_to_string(dir.join("report/report.md")).expect("report.md");
    assert!(md.contains("## Paired comparisons"), "{md}");
    assert!(md.contains("| a/hops=1 | b/hops=1 | 10 | 0 |"), "{md}");
    // The text form prints the line; an arm that is not there is a clear error.
    let text = report("t", &["--compare", "a,b"]);
    let shown = String::from_utf8_lossy(&text.stdout);
    assert!(
        shown.contains("a/hops=1 vs b/hops=1: SR +40.0 points"),
        "{shown}"
    );
    let bad = report("u", &["--compare", "a,c"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("no arm \"c\"") && err.contains("a/hops=1, b/hops=1"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
