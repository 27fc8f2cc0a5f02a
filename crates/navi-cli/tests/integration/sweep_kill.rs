//! A sweep in Postgres, two `navi worker` OS processes; one is killed with SIGKILL in
//! the middle of the sweep while it holds a job with committed cycles. The other
//! takes that job over when its lease expires, resumes it from the last committed
//! cycle and finishes the sweep: every job has exactly one result row.

use navi_store::{CycleDetail, JobStatus, TestDatabase, test_admin_url};
use std::collections::HashSet;
use std::path::PathBuf;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

/// Kills its processes when dropped, so a failing test leaves nothing behind.
struct Procs(Vec<Child>);

impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

use crate::common;
use common::navi;

fn log_file(name: &str) -> (PathBuf, std::fs::File) {
    let p = std::env::temp_dir().join(format!("navi-sweep-kill-{}-{name}.log", std::process::id()));
    let f = std::fs::File::create(&p).expect("log file");
    (p, f)
}

fn worker(url: &str, sweep: &str, id: &str) -> (Child, PathBuf) {
    let (path, log) = log_file(id);
    let child = navi(&[
        "worker",
        "--store",
        url,
        "--sweep",
        sweep,
        "--worker-id",
        id,
        "--concurrency",
        "1",
        "--lease-ms",
        "2000",
        "--heartbeat-ms",
        "400",
        "--json",
    ])
    .stdout(Stdio::piped())
    .stderr(log)
    .spawn()
    .expect("spawn navi worker");
    (child, path)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_workers_jobs_are_resumed_by_another_and_each_has_one_result() {
    let db = TestDatabase::create(&test_admin_url())
        .await
        .expect("fresh database");
    let url = db.url();
    // 3 episodes x hops {0, 1}: 6 jobs of a few seconds each. The budget leaves each
    // episode several cycles, so the job A holds when it is killed is still under way
    // (with 80 actions an episode could end between the poll that saw its first
    // committed cycle and the kill, on a loaded machine, and nothing was resumed).
    let created = common::queue_sweep(&url, "0,1", "3", "200");
    let sweep_id = created["sweep_id"].as_i64().expect("sweep id");
    assert_eq!(created["jobs"], 6);
    let store = navi_store::open(&url).await.expect("store");

    let (a, a_log) = worker(&url, &sweep_id.to_string(), "A");
    let (b, b_log) = worker(&url, &sweep_id.to_string(), "B");
    let mut procs = Procs(vec![a, b]);

    // The middle of the sweep: some job is done, and A holds one that has committed
    // cycles.
    let deadline = Instant::now() + Duration::from_secs(60);
    let (victim, cycles_at_kill) = loop {
        assert!(
            Instant::now() < deadline,
            "A never held a job with committed cycles mid-sweep; A's log: {}",
            std::fs::read_to_string(&a_log).unwrap_or_default()
        );
        let p = store.progress(sweep_id).await.expect("progress");
        let jobs = store.jobs(sweep_id, 0, 100).await.expect("jobs");
        let held = jobs
            .iter()
            .find(|j| j.status == JobStatus::Running && j.worker.as_deref() == Some("A"));
        if let (true, Some(j)) = (p.done >= 1, held) {
            let cycles = store.row_counts(j.id).await.expect("counts").cycles;
            if cycles >= 1 {
                break (j.id, cycles);
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    procs.0[0].kill().expect("kill -9 A");
    let status = procs.0[0].wait().expect("reap A");
    assert!(!status.success(), "A was killed, it did not exit");
    let done_at_kill = store.progress(sweep_id).await.expect("progress").done;
    assert!(done_at_kill < 6, "the sweep was not over when A died");

    // B finishes the sweep on its own and exits.
    let deadline = Instant::now() + Duration::from_secs(90);
    let b_status = loop {
        if let Some(s) = procs.0[1].try_wait().expect("B") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "B did not finish the sweep; B's log: {}",
            std::fs::read_to_string(&b_log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let mut b_out = String::new();
    if let Some(mut s) = procs.0[1].stdout.take() {
        use std::io::Read;
        s.read_to_string(&mut b_out).expect("B stdout");
    }
    assert!(
        b_status.success(),
        "B failed: {}",
        std::fs::read_to_string(&b_log).unwrap_or_default()
    );
    let b_report: serde_json::Value = serde_json::from_str(&b_out).expect("B's report");
    assert!(b_report["resumed"].as_u64() >= Some(1), "{b_report}");

    let p = store.progress(sweep_id).await.expect("progress");
    assert_eq!((p.done, p.failed, p.running, p.queued), (6, 0, 0, 0));
    let jobs = store.jobs(sweep_id, 0, 100).await.expect("jobs");
    let results = store.results(sweep_id, 0, 100).await.expect("results");
    assert_eq!(results.len(), jobs.len(), "one result row per job");
    let with_result: HashSet<i64> = results.iter().map(|r| r.job.id).collect();
    let all: HashSet<i64> = jobs.iter().map(|j| j.id).collect();
    assert_eq!(with_result, all);
    for r in &results {
        assert!(
            r.metrics.error.is_none(),
            "job {}: {:?}",
            r.job.id,
            r.metrics.error
        );
        assert!(r.metrics.actions > 0, "the evaluator saw the episode move");
    }
    // The killed worker's job: claimed again by B, resumed from A's cycles.
    let v = results
        .iter()
        .find(|r| r.job.id == victim)
        .expect("victim result");
    assert_eq!((v.worker.as_str(), v.attempt), ("B", 2));
    assert_eq!(v.metrics.outcome["resumed"], 1, "{}", v.metrics.outcome);
    let cycles = store
        .cycles(victim, CycleDetail::Resume)
        .await
        .expect("cycles");
    assert!(cycles.len() as u64 >= cycles_at_kill);
    assert!(
        cycles.iter().enumerate().all(|(i, c)| c.cycle == i as u32),
        "cycle numbers go on where A stopped: {:?}",
        cycles.iter().map(|c| c.cycle).collect::<Vec<_>>()
    );
    drop(procs);
    let _ = std::fs::remove_file(a_log);
    let _ = std::fs::remove_file(b_log);
    db.drop_database().await.expect("drop");
}
