//! One conformance suite for every [`Store`] implementation: each test below is an
//! `async fn(url)` and `conformance!` runs it against a fresh Postgres database (the
//! real server) and a fresh SQLite file.

use navi_store::*;
use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

enum Cleanup {
    Pg(TestDatabase),
    Sqlite(std::path::PathBuf),
}

struct Backend {
    url: String,
    cleanup: Cleanup,
}

impl Backend {
    async fn postgres() -> Backend {
        let db = TestDatabase::create(&test_admin_url())
            .await
            .expect("fresh database");
        Backend {
            url: db.url(),
            cleanup: Cleanup::Pg(db),
        }
    }

    fn sqlite() -> Backend {
        let path = std::env::temp_dir().join(format!(
            "navi-store-test-{}.db",
            uuid::Uuid::new_v4().simple()
        ));
        Backend {
            url: format!("sqlite://{}", path.display()),
            cleanup: Cleanup::Sqlite(path),
        }
    }

    async fn done(self) {
        match self.cleanup {
            Cleanup::Pg(db) => db.drop_database().await.expect("drop"),
            Cleanup::Sqlite(p) => {
                for suffix in ["", "-wal", "-shm"] {
                    let _ = std::fs::remove_file(format!("{}{suffix}", p.display()));
                }
            }
        }
    }
}

macro_rules! conformance {
    ($($test:ident),* $(,)?) => {
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
                async fn $test() {
                    let b = super::Backend::postgres().await;
                    super::$test(&b.url).await;
                    b.done().await;
                }
            )*
        }
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
                async fn $test() {
                    let b = super::Backend::sqlite();
                    super::$test(&b.url).await;
                    b.done().await;
                }
            )*
        }
    };
}

conformance!(
    sweeps_and_jobs_round_trip_and_bad_sweeps_write_nothing,
    concurrent_claimers_never_share_a_job,
    expired_leases_are_reclaimed_and_stale_workers_are_fenced,
    heartbeats_extend_the_lease,
    attempts_are_bounded_and_give_ups_leave_one_result,
    completing_twice_leaves_one_result,
    ndtw_not_computed_is_stored_as_not_computed,
    cycles_round_trip_for_resume_and_in_full,
    a_failing_write_leaves_nothing_of_the_cycle,
    results_trajectories_and_stats_are_read_back,
);

fn job(ep: &str, backbone: &str, hops: u32) -> JobSpec {
    JobSpec {
        split: "val_unseen".into(),
        episode_id: ep.into(),
        backbone: backbone.into(),
        config_label: format!("hops={hops}"),
        config: serde_json::json!({ "hops": hops }),
    }
}

fn spec(n: usize, max_attempts: u32) -> SweepSpec {
    SweepSpec {
        label: "test".into(),
        config: serde_json::json!({ "split": "val_unseen", "sim": { "max_actions": 60 } }),
        max_attempts,
        jobs: (0..n)
            .map(|i| job(&i.to_string(), "navi-rules", 1))
            .collect(),
    }
}

const LONG: Duration = Duration::from_secs(60);

async fn sweeps_and_jobs_round_trip_and_bad_sweeps_write_nothing(url: &str) {
    let store = open(url).await.expect("open");
    let mut s = spec(0, 3);
    s.jobs = vec![job("7", "a", 0), job("7", "b", 0), job("8", "a", 2)];
    let id = store.create_sweep(&s).await.expect("sweep");
    let got = store.sweep(id).await.expect("read sweep");
    assert_eq!(got.config, s.config);
    assert_eq!(got.max_attempts, 3);
    let jobs = store.jobs(id, 0, 100).await.expect("jobs");
    assert_eq!(
        jobs.iter().map(|j| j.spec.clone()).collect::<Vec<_>>(),
        s.jobs
    );
    assert!(
        jobs.iter()
            .all(|j| j.status == JobStatus::Queued && j.attempts == 0)
    );
    // paging
    let first = store.jobs(id, 0, 2).await.expect("page 1");
    let rest = store.jobs(id, first[1].id, 2).await.expect("page 2");
    assert_eq!((first.len(), rest.len()), (2, 1));
    assert_eq!(rest[0].id, jobs[2].id);
    assert_eq!(
        store.progress(id).await.expect("progress"),
        Progress {
            queued: 3,
            ..Progress::default()
        }
    );
    // bad sweeps: each a clear error, nothing written
    let mut dup = spec(2, 3);
    dup.jobs[1] = dup.jobs[0].clone();
    let mut huge = spec(1, 3);
    huge.config = serde_json::json!("x".repeat(limits::MAX_CONFIG_BYTES + 1));
    for (bad, want) in [
        (dup, "listed twice"),
        (spec(0, 3), "at least one job"),
        (spec(1, 0), "max_attempts"),
        (huge, "more than"),
    ] {
        let err = store.create_sweep(&bad).await.expect_err("bad sweep");
        assert!(matches!(err, StoreError::Invalid(_)), "{err}");
        assert!(err.to_string().contains(want), "{err}");
    }
    assert_eq!(store.sweeps(100).await.expect("sweeps").len(), 1);
    assert!(matches!(
        store.sweep(id + 1000).await,
        Err(StoreError::NotFound(_))
    ));
}

async fn concurrent_claimers_never_share_a_job(url: &str) {
    const JOBS: usize = 40;
    let first = open(url).await.expect("open");
    let id = first.create_sweep(&spec(JOBS, 3)).await.expect("sweep");
    // Three handles with their own pools stand for three processes; twelve claimers.
    let mut handles: Vec<Arc<dyn Store>> = vec![first];
    for _ in 0..2 {
        handles.push(open(url).await.expect("open again"));
    }
    let mut tasks = Vec::new();
    // The claimers start together and pause after each claim, as a worker running
    // the job would; without that, on a loaded machine, the first task scheduled can
    // drain the queue before the others run, and the spread below means nothing.
    let start = Arc::new(tokio::sync::Barrier::new(12));
    for i in 0..12 {
        let store = handles[i % handles.len()].clone();
        let start = start.clone();
        tasks.push(tokio::spawn(async move {
            start.wait().await;
            let mut mine = Vec::new();
            while let Some(c) = store
                .claim(id, &format!("w{i}"), LONG)
                .await
                .expect("claim")
            {
                assert_eq!(c.lease.attempt, 1);
                assert_eq!(c.job.status, JobStatus::Running);
                mine.push(c.job.id);
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            mine
        }));
    }
    let mut all = Vec::new();
    let mut busy_claimers = 0;
    for t in futures::future::join_all(tasks).await {
        let mine = t.expect("task");
        busy_claimers += usize::from(!mine.is_empty());
        all.extend(mine);
    }
    let distinct: HashSet<_> = all.iter().collect();
    assert_eq!(all.len(), JOBS, "every job claimed once: {all:?}");
    assert_eq!(distinct.len(), JOBS, "no job claimed twice");
    assert!(busy_claimers > 1, "the claims were spread over claimers");
    let p = handles[0].progress(id).await.expect("progress");
    assert_eq!(p.running, JOBS as u64);
    assert!(
        handles[1]
            .claim(id, "late", LONG)
            .await
            .expect("claim")
            .is_none()
    );
}

fn cycle(n: u32) -> CycleRow {
    let jpeg = |tag: u8| vec![0xFF, 0xD8, 0xFF, 0xE0, tag, n as u8, 0xFF, 0xD9];
    CycleRow {
        cycle: n,
        sub_goal_index: n / 2,
        actions: vec!["turn_left".into(), "move_forward".into()],
        snapshot: serde_json::json!({ "here": format!("a{n}"), "hops_used": n }),
        sub_goals: if n == 0 {
            vec![
                SubGoalRow {
                    index: 0,
                    text: "walk to the door".into(),
                    completion: "reach".into(),
                    terminal: false,
                },
                SubGoalRow {
                    index: 1,
                    text: "stop by the sofa".into(),
                    completion: "stop".into(),
                    terminal: true,
                },
            ]
        } else {
            vec![]
        },
        anchors: vec![AnchorRow {
            anchor_id: format!("a{n}"),
            description: "a hallway".into(),
            descriptor: vec![n as u8; 300],
        }],
        visits: vec![
            VisitRow {
                anchor_id: format!("a{n}"),
                kind: "anchor".into(),
                views_jpeg: (0..6).map(jpeg).collect(),
            },
            VisitRow {
                anchor_id: "a0".into(),
                kind: "same".into(),
                views_jpeg: vec![jpeg(9)],
            },
        ],
        edges: vec![EdgeRow {
            from_anchor: "a0".into(),
            to_anchor: format!("a{n}"),
            actions: vec!["move_forward".into(); 3],
            keyframes_jpeg: vec![jpeg(20), jpeg(21)],
        }],
        decisions: vec![DecisionRow {
            kind: "verify".into(),
            outcome: "commit".into(),
            rationale: "the door is ahead".into(),
        }],
        calls: vec![CallRow {
            call: "rank_views".into(),
            backbone: "navi-rules".into(),
            model: "rules".into(),
            prompt_version: "v1".into(),
            latency_ms: 40 + n,
            input_tokens: 100,
            output_tokens: 10,
            cost_usd: 0.001,
            cache_hit: n % 2 == 1,
        }],
        timings: vec![
            TimingRow {
                phase: "select".into(),
                wall_ms: 50,
                steps: 0,
            },
            TimingRow {
                phase: "execute".into(),
                wall_ms: 300,
                steps: 12,
            },
        ],
    }
}

async fn one_claim(store: &Arc<dyn Store>, max_attempts: u32) -> (SweepId, Claim) {
    let id = store
        .create_sweep(&spec(1, max_attempts))
        .await
        .expect("sweep");
    let c = store
        .claim(id, "w", LONG)
        .await
        .expect("claim")
        .expect("a job");
    (id, c)
}

async fn expired_leases_are_reclaimed_and_stale_workers_are_fenced(url: &str) {
    let store = open(url).await.expect("open");
    let id = store.create_sweep(&spec(1, 3)).await.expect("sweep");
    // A lease of zero has expired at once: another worker may take the job.
    let a = store
        .claim(id, "A", Duration::ZERO)
        .await
        .expect("claim")
        .expect("job");
    let b = store
        .claim(id, "B", LONG)
        .await
        .expect("claim")
        .expect("reclaimed");
    assert_eq!(a.job.id, b.job.id);
    assert_eq!((a.lease.attempt, b.lease.attempt), (1, 2));
    assert_ne!(a.lease.token, b.lease.token);
    // A's lease is gone: each of its writes is refused and changes nothing.
    assert!(
        store
            .heartbeat(&a.lease, LONG)
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert!(
        store
            .commit_cycle(&a.lease, &cycle(0))
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert!(
        store
            .discard_cycles(&a.lease, 0)
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert!(
        store
            .release(&a.lease, "x")
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    let m = EpisodeMetrics::failed("stale");
    assert!(
        store
            .complete(&a.lease, &m, None)
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert_eq!(
        store.row_counts(a.job.id).await.expect("counts"),
        RowCounts::default()
    );
    // B holds it; nobody else can claim it while B's lease runs.
    store.heartbeat(&b.lease, LONG).await.expect("heartbeat");
    assert!(store.claim(id, "C", LONG).await.expect("claim").is_none());
    store
        .commit_cycle(&b.lease, &cycle(0))
        .await
        .expect("B commits");
    let job = store.job(b.job.id).await.expect("job");
    assert_eq!(
        (job.status, job.attempts, job.worker.as_deref()),
        (JobStatus::Running, 2, Some("B"))
    );
}

async fn heartbeats_extend_the_lease(url: &str) {
    let store = open(url).await.expect("open");
    let id = store.create_sweep(&spec(1, 3)).await.expect("sweep");
    let a = store
        .claim(id, "A", Duration::ZERO)
        .await
        .expect("claim")
        .expect("job");
    // Expired but not yet taken: the owner's heartbeat renews it, and then it is not
    // claimable any more.
    store.heartbeat(&a.lease, LONG).await.expect("renew");
    assert!(store.claim(id, "B", LONG).await.expect("claim").is_none());
    // A heartbeat that shortens the lease to zero makes it claimable again.
    store
        .heartbeat(&a.lease, Duration::ZERO)
        .await
        .expect("shorten");
    let b = store.claim(id, "B", LONG).await.expect("claim");
    assert_eq!(b.map(|b| b.lease.attempt), Some(2));
    let too_long = Duration::from_millis(limits::MAX_LEASE_MS + 1);
    assert!(matches!(
        store.claim(id, "B", too_long).await,
        Err(StoreError::Invalid(_))
    ));
}

async fn attempts_are_bounded_and_give_ups_leave_one_result(url: &str) {
    let store = open(url).await.expect("open");
    // Expired leases: two attempts, then the job is given up with one result row.
    let id = store.create_sweep(&spec(1, 2)).await.expect("sweep");
    for attempt in 1..=2 {
        let c = store
            .claim(id, "w", Duration::ZERO)
            .await
            .expect("claim")
            .expect("job");
        assert_eq!(c.lease.attempt, attempt);
    }
    assert!(store.claim(id, "w", LONG).await.expect("claim").is_none());
    let p = store.progress(id).await.expect("progress");
    assert_eq!((p.failed, p.finished()), (1, true));
    let r = store.results(id, 0, 10).await.expect("results");
    assert_eq!(r.len(), 1);
    assert!(
        r[0].metrics
            .error
            .as_deref()
            .unwrap_or("")
            .contains("lease expired")
    );
    assert_eq!(r[0].job.status, JobStatus::Failed);
    // Released leases: queued again while attempts remain, then failed.
    let id = store.create_sweep(&spec(1, 2)).await.expect("sweep");
    let c = store
        .claim(id, "w", LONG)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!(
        store.release(&c.lease, "boom 1").await.expect("release"),
        JobStatus::Queued
    );
    assert_eq!(
        store.job(c.job.id).await.expect("job").error.as_deref(),
        Some("boom 1")
    );
    let c = store
        .claim(id, "w", LONG)
        .await
        .expect("claim")
        .expect("job");
    assert_eq!(
        store.release(&c.lease, "boom 2").await.expect("release"),
        JobStatus::Failed
    );
    assert!(store.claim(id, "w", LONG).await.expect("claim").is_none());
    let r = store.results(id, 0, 10).await.expect("results");
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].metrics.error.as_deref(), Some("boom 2"));
    assert_eq!(r[0].attempt, 2);
}

fn metrics(ne_m: f64) -> EpisodeMetrics {
    EpisodeMetrics {
        success: true,
        oracle_success: true,
        ne_m,
        spl: 0.5,
        ndtw: 0.6,
        path_length_m: 7.5,
        actions: 42,
        wall_time_s: 1.25,
        vlm_calls: 5,
        cost_usd: 0.01,
        outcome: serde_json::json!({ "cycles": 3 }),
        error: None,
    }
}

/// An environment without reference paths computes no nDTW: the store keeps it as
/// not computed (NULL), and reads it back as NaN, never as 0.
async fn ndtw_not_computed_is_stored_as_not_computed(url: &str) {
    let store = open(url).await.expect("open");
    let (id, c) = one_claim(&store, 1).await;
    let mut m = metrics(2.0);
    m.ndtw = f64::NAN;
    assert_eq!(
        store.complete(&c.lease, &m, None).await.expect("complete"),
        Completion::Recorded
    );
    let r = store.results(id, 0, 10).await.expect("results");
    assert_eq!(r.len(), 1);
    assert!(r[0].metrics.ndtw.is_nan(), "{}", r[0].metrics.ndtw);
    assert_eq!(r[0].metrics.ne_m, 2.0);
}

async fn completing_twice_leaves_one_result(url: &str) {
    let store = open(url).await.expect("open");
    let (id, c) = one_claim(&store, 3).await;
    assert_eq!(
        store
            .complete(&c.lease, &metrics(1.0), None)
            .await
            .expect("complete"),
        Completion::Recorded
    );
    // The same worker again, or a stale one: a no-op that keeps the first result.
    let mut other = metrics(9.0);
    other.success = false;
    assert_eq!(
        store.complete(&c.lease, &other, None).await.expect("again"),
        Completion::AlreadyRecorded
    );
    let r = store.results(id, 0, 10).await.expect("results");
    assert_eq!(r.len(), 1);
    assert!(r[0].metrics.success);
    assert_eq!(r[0].metrics.ne_m, 1.0);
    assert_eq!(
        store.job(c.job.id).await.expect("job").status,
        JobStatus::Done
    );
    // A done job is neither claimable nor writable.
    assert!(store.claim(id, "w2", LONG).await.expect("claim").is_none());
    assert!(
        store
            .heartbeat(&c.lease, LONG)
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert!(
        store
            .commit_cycle(&c.lease, &cycle(0))
            .await
            .expect_err("lease lost")
            .is_lease_lost()
    );
    assert_eq!(
        store.progress(id).await.expect("progress"),
        Progress {
            done: 1,
            ..Progress::default()
        }
    );
}

async fn cycles_round_trip_for_resume_and_in_full(url: &str) {
    let store = open(url).await.expect("open");
    let (_, c) = one_claim(&store, 3).await;
    let written = vec![cycle(0), cycle(1), cycle(2)];
    for w in &written {
        store.commit_cycle(&c.lease, w).await.expect("commit");
    }
    assert_eq!(
        store
            .cycles(c.job.id, CycleDetail::Full)
            .await
            .expect("full"),
        written
    );
    let resume = store
        .cycles(c.job.id, CycleDetail::Resume)
        .await
        .expect("resume");
    assert_eq!(resume.len(), 3);
    for (r, w) in resume.iter().zip(&written) {
        assert_eq!(
            (r.cycle, r.sub_goal_index, &r.actions, &r.snapshot),
            (w.cycle, w.sub_goal_index, &w.actions, &w.snapshot)
        );
        assert!(r.visits.is_empty() && r.anchors.is_empty() && r.calls.is_empty());
    }
    let counts = store.row_counts(c.job.id).await.expect("counts");
    assert_eq!(
        counts,
        RowCounts {
            cycles: 3,
            sub_goals: 2,
            anchors: 3,
            visits: 6,
            views: 21,
            edges: 3,
            keyframes: 6,
            decisions: 3,
            calls: 3,
            timings: 6,
        }
    );
    // A cycle number is committed once.
    let mut again = cycle(1);
    again.anchors.clear();
    let err = store
        .commit_cycle(&c.lease, &again)
        .await
        .expect_err("twice");
    assert!(matches!(err, StoreError::Conflict(_)), "{err}");
    // Discarding from cycle 1 takes everything of cycles 1 and 2 with it.
    assert_eq!(store.discard_cycles(&c.lease, 1).await.expect("discard"), 2);
    assert_eq!(
        store
            .cycles(c.job.id, CycleDetail::Full)
            .await
            .expect("full"),
        written[..1]
    );
    let after = store.row_counts(c.job.id).await.expect("counts");
    assert_eq!(
        (after.cycles, after.views, after.anchors, after.sub_goals),
        (1, 7, 1, 2)
    );
}

async fn a_failing_write_leaves_nothing_of_the_cycle(url: &str) {
    let store = open(url).await.expect("open");
    let (_, c) = one_claim(&store, 3).await;
    store
        .commit_cycle(&c.lease, &cycle(0))
        .await
        .expect("cycle 0");
    let before = store.row_counts(c.job.id).await.expect("counts");
    // Cycle 1 re-creates anchor a0: the database refuses that insert, which comes
    // after the cycle row, its visits, views, edges, keyframes, decisions, calls and
    // timings were written in the same transaction.
    let mut bad = cycle(1);
    bad.anchors.push(AnchorRow {
        anchor_id: "a0".into(),
        description: "again".into(),
        descriptor: Vec::new(),
    });
    let err = store
        .commit_cycle(&c.lease, &bad)
        .await
        .expect_err("duplicate anchor");
    assert!(matches!(err, StoreError::Database(_)), "{err}");
    assert_eq!(store.row_counts(c.job.id).await.expect("counts"), before);
    assert_eq!(
        store
            .cycles(c.job.id, CycleDetail::Full)
            .await
            .expect("full"),
        vec![cycle(0)]
    );
    // Input out of bounds is refused before any write.
    let mut big = cycle(1);
    big.visits[0].views_jpeg[0] = vec![0xFF; limits::MAX_JPEG_BYTES + 10];
    assert!(matches!(
        store.commit_cycle(&c.lease, &big).await,
        Err(StoreError::Invalid(_))
    ));
    assert_eq!(store.row_counts(c.job.id).await.expect("counts"), before);
    // The cycle number is still free: the corrected cycle commits.
    store
        .commit_cycle(&c.lease, &cycle(1))
        .await
        .expect("cycle 1");
    assert_eq!(store.row_counts(c.job.id).await.expect("counts").cycles, 2);
}

async fn results_trajectories_and_stats_are_read_back(url: &str) {
    let store = open(url).await.expect("open");
    let mut s = spec(0, 3);
    s.jobs = vec![job("1", "a", 0), job("1", "a", 1), job("2", "a", 1)];
    let id = store.create_sweep(&s).await.expect("sweep");
    let mut claims = Vec::new();
    while let Some(c) = store.claim(id, "w", LONG).await.expect("claim") {
        claims.push(c);
    }
    assert_eq!(claims.len(), 3);
    for c in &claims {
        for n in 0..2 {
            store
                .commit_cycle(&c.lease, &cycle(n))
                .await
                .expect("commit");
        }
    }
    let traj = serde_json::json!({ "poses": [[0.0, 0.0, 1.0, 90.0]], "reference_path": [] });
    // NaN distance (not measured) survives the round trip.
    store
        .complete(&claims[0].lease, &metrics(f64::NAN), Some(&traj))
        .await
        .expect("complete");
    store
        .complete(&claims[1].lease, &metrics(2.5), None)
        .await
        .expect("complete");
    let mut inf = metrics(1.0);
    inf.spl = f64::INFINITY;
    assert!(matches!(
        store.complete(&claims[2].lease, &inf, None).await,
        Err(StoreError::Invalid(_))
    ));
    let r = store.results(id, 0, 10).await.expect("results");
    assert_eq!(r.len(), 2);
    assert!(r[0].metrics.ne_m.is_nan());
    assert_eq!(r[1].metrics.ne_m, 2.5);
    assert_eq!(r[0].metrics.outcome, serde_json::json!({ "cycles": 3 }));
    assert_eq!(
        (r[0].worker.as_str(), r[0].attempt, r[0].metrics.actions),
        ("w", 1, 42)
    );
    assert_eq!(
        store.trajectory(claims[0].job.id).await.expect("t"),
        Some(traj)
    );
    assert_eq!(store.trajectory(claims[1].job.id).await.expect("t"), None);
    // Stats: per (backbone, configuration, call) over every committed cycle.
    let calls = store.call_stats(id).await.expect("call stats");
    let by: Vec<_> = calls
        .iter()
        .map(|c| {
            (
                c.config_label.as_str(),
                c.call.as_str(),
                c.calls,
                c.cache_hits,
                c.input_tokens,
                c.max_latency_ms,
            )
        })
        .collect();
    assert_eq!(
        by,
        vec![
            ("hops=0", "rank_views", 2, 1, 200, 41),
            ("hops=1", "rank_views", 4, 2, 400, 41),
        ]
    );
    assert_eq!(calls[1].total_latency_ms, 2 * (40 + 41));
    assert!((calls[1].cost_usd - 0.004).abs() < 1e-12);
    let t = store.timing_stats(id).await.expect("timing stats");
    let exec: Vec<_> = t
        .iter()
        .filter(|t| t.phase == "execute")
        .map(|t| (t.config_label.as_str(), t.count, t.total_ms, t.steps))
        .collect();
    assert_eq!(exec, vec![("hops=0", 2, 600, 24), ("hops=1", 4, 1200, 48)]);
}

// The schema itself holds one result per job, whatever code writes to it.
#[tokio::test]
async fn postgres_schema_keeps_one_result_per_job() {
    let b = Backend::postgres().await;
    let store = PgStore::open(&b.url, 2).await.expect("open");
    let (_, c) = one_claim(&(Arc::new(store.clone()) as Arc<dyn Store>), 3).await;
    let insert = "INSERT INTO results (job_id, attempt, worker, success, oracle_success, spl, \
                  ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome) \
                  VALUES ($1, 1, 'w', false, false, 0, 0, 0, 0, 0, 0, 0, 'null')";
    sqlx::query(insert)
        .bind(c.job.id)
        .execute(store.pool())
        .await
        .expect("first");
    assert!(
        sqlx::query(insert)
            .bind(c.job.id)
            .execute(store.pool())
            .await
            .is_err()
    );
    b.done().await;
}

#[tokio::test]
async fn sqlite_schema_keeps_one_result_per_job() {
    let b = Backend::sqlite();
    let store = SqliteStore::open(&b.url).await.expect("open");
    let (_, c) = one_claim(&(Arc::new(store.clone()) as Arc<dyn Store>), 3).await;
    let insert = "INSERT INTO results (job_id, attempt, worker, success, oracle_success, spl, \
                  ndtw, path_length_m, actions, wall_time_s, vlm_calls, cost_usd, outcome, \
                  completed_at) VALUES (?1, 1, 'w', 0, 0, 0, 0, 0, 0, 0, 0, 0, 'null', 0)";
    sqlx::query(insert)
        .bind(c.job.id)
        .execute(store.pool())
        .await
        .expect("first");
    assert!(
        sqlx::query(insert)
            .bind(c.job.id)
            .execute(store.pool())
            .await
            .is_err()
    );
    b.done().await;
}

#[tokio::test]
async fn unknown_store_urls_are_refused() {
    let err = open("mysql://x")
        .await
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("expected postgres"), "{err}");
}
