//! `navi sweep`, `navi worker` and `navi report`: sweeps as durable jobs in a store
//! (Postgres, or the embedded SQLite default), run by in-process or separate worker
//! processes, and their reports as JSON, Markdown and self-contained HTML.

use crate::cluster::{Cluster, ClusterOptions, Remote};
use anyhow::Context;
use navi_eval::report::SweepReport;
use navi_eval::sweep::{Configuration, SweepPlan, Worker, WorkerConfig, WorkerReport};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The embedded store, used when no `--store` is given.
pub const DEFAULT_STORE: &str = "sqlite://.navi/navi.db";

#[derive(clap::Args, Debug, Clone)]
pub struct SweepArgs {
    /// Backbones, comma-separated (`emulator`: navi-rules over the OpenAI protocol;
    /// `navi-rules`: in-process rules; or any configured backbone).
    #[arg(long, value_delimiter = ',', default_value = "emulator")]
    pub backbones: Vec<String>,
    /// Hop budgets, comma-separated: one configuration each; `none` is the paper's
    /// "w/o anchor graph and recovery" row.
    #[arg(long, value_delimiter = ',', default_value = "none,0,1,2,3")]
    pub hops: Vec<crate::cli::Hops>,
    #[command(flatten)]
    pub world: crate::cli::WorldArgs,
    /// An R2R-CE file (gzipped or not) instead of a built-in split.
    #[arg(long, conflicts_with = "split")]
    pub episodes: Option<PathBuf>,
    /// Split of the environment (built-in: train, val_seen, val_unseen).
    #[arg(long)]
    pub split: Option<String>,
    /// At most this many episodes, in order.
    #[arg(long, default_value_t = 100)]
    pub limit: usize,
    /// Episodes run at once in this process; 0 only enqueues the sweep (for
    /// `navi worker` processes).
    #[arg(long, default_value_t = 4)]
    pub workers: usize,
    /// Store URL: postgres://... or sqlite://PATH (default: NAVI_DATABASE_URL, else
    /// the embedded SQLite store).
    #[arg(long, env = "NAVI_DATABASE_URL", hide_env_values = true, default_value = DEFAULT_STORE)]
    pub store: String,
    /// Use running services instead of starting them, `NAME=URL,...` over
    /// environment, reasoning, localnav, place and perception (the others start in
    /// this process).
    #[arg(long)]
    pub cluster: Option<String>,
    /// Action limit per episode (the simulator's; default: the simulator's default).
    #[arg(long)]
    pub max_actions: Option<u32>,
    /// Upper bound on select-move-verify cycles (a loop parameter of every job).
    #[arg(long)]
    pub max_cycles: Option<u32>,
    /// How often a job may be tried (an expired lease counts as a try).
    #[arg(long, default_value_t = 3)]
    pub max_attempts: u32,
    #[arg(long)]
    pub label: Option<String>,
    /// Where the report of the finished sweep goes (a folder per sweep).
    #[arg(long, default_value = ".navi/reports")]
    pub report_dir: PathBuf,
    #[command(flatten)]
    pub lease: LeaseArgs,
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug, Clone)]
pub struct LeaseArgs {
    /// How long a claimed job stays this worker's without a heartbeat.
    #[arg(long, default_value_t = 30_000)]
    pub lease_ms: u64,
    /// Heartbeat period (at most half the lease).
    #[arg(long, default_value_t = 10_000)]
    pub heartbeat_ms: u64,
}

#[derive(clap::Args, Debug, Clone)]
pub struct WorkerArgs {
    /// The sweep to work on; without it, every unfinished sweep of the store (the
    /// oldest with queued jobs first), waiting for new ones until stopped.
    #[arg(long)]
    pub sweep: Option<i64>,
    /// Without `--sweep`: how often to look for work when there is none.
    #[arg(long, default_value_t = 5_000)]
    pub poll_ms: u64,
    /// Store URL (default: NAVI_DATABASE_URL, else the embedded SQLite store).
    #[arg(long, env = "NAVI_DATABASE_URL", hide_env_values = true, default_value = DEFAULT_STORE)]
    pub store: String,
    /// Episodes run at once.
    #[arg(long, default_value_t = 2)]
    pub concurrency: usize,
    /// Recorded with claims and results (default: worker-PID).
    #[arg(long)]
    pub worker_id: Option<String>,
    /// Running services to use instead of the sweep's (see `navi sweep --cluster`).
    #[arg(long)]
    pub cluster: Option<String>,
    #[command(flatten)]
    pub lease: LeaseArgs,
    /// Serve Prometheus metrics (`GET /metrics`) on this address: episodes running
    /// and finished, the sweep's jobs by state, and every in-process service's RPCs.
    #[arg(long, env = "NAVI_WORKER_METRICS_LISTEN")]
    pub metrics_listen: Option<std::net::SocketAddr>,
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    pub sweep_id: i64,
    /// Store URL (default: NAVI_DATABASE_URL, else the embedded SQLite store).
    #[arg(long, env = "NAVI_DATABASE_URL", hide_env_values = true, default_value = DEFAULT_STORE)]
    pub store: String,
    /// Folder for report.json, report.md, report.html and results.jsonl.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Two arms of the sweep to compare episode by episode, `A,B`: each
    /// `BACKBONE/CONFIGURATION`, or a backbone or configuration that names one arm.
    #[arg(long, value_name = "A,B")]
    pub compare: Option<String>,
    /// Another sweep on the same episodes: every arm the two share, compared episode
    /// by episode (this sweep minus the baseline).
    #[arg(long, value_name = "SWEEP")]
    pub baseline: Option<i64>,
    #[arg(long)]
    pub json: bool,
}

/// What a worker needs to set up the environment of a sweep's jobs; stored as the
/// sweep's config.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Setup {
    pub split: String,
    /// The R2R-CE file behind split `run`.
    pub dataset: Option<PathBuf>,
    pub episodes_per_split: usize,
    pub max_actions: Option<u32>,
    /// `--cluster` of the sweep, when it ran on running services.
    pub cluster: Option<String>,
    /// The built-in simulator's protocol, noise and perception mode.
    #[serde(default)]
    pub world: crate::cli::WorldArgs,
    /// The sweep's backbones (the in-process cluster registers the styled emulator
    /// ones, `emulator+STYLE`).
    #[serde(default)]
    pub backbones: Vec<String>,
}

/// A store URL fit for output: its password (from NAVI_DATABASE_URL, say) replaced.
pub fn shown(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    match rest.split_once('@') {
        Some((userinfo, host)) if userinfo.contains(':') => {
            let user = userinfo.split(':').next().unwrap_or("");
            format!("{scheme}://{user}:***@{host}")
        }
        _ => url.to_string(),
    }
}

/// A metric with three decimals, or "n/a" where it was not computed (NaN).
fn metric3(x: f64) -> String {
    if x.is_nan() {
        "n/a".into()
    } else {
        format!("{x:.3}")
    }
}

/// Parses `NAME=URL[,NAME=URL...]` over environment, reasoning, localnav, place and
/// perception: the services that already run; the cluster starts the others.
pub fn parse_cluster(spec: &str) -> anyhow::Result<Remote> {
    let mut remote = Remote::default();
    for part in spec.split(',').filter(|p| !p.trim().is_empty()) {
        let (k, v) = part
            .split_once('=')
            .with_context(|| format!("--cluster: {part:?} is not name=URL"))?;
        let slot = match k.trim() {
            "environment" => &mut remote.environment,
            "reasoning" => &mut remote.reasoning,
            "localnav" => &mut remote.localnav,
            "place" => &mut remote.place,
            "perception" => &mut remote.perception,
            other => anyhow::bail!(
                "--cluster: unknown service {other:?} (environment, reasoning, localnav, place, perception)"
            ),
        };
        anyhow::ensure!(slot.is_none(), "--cluster: {} is named twice", k.trim());
        let v = v.trim();
        anyhow::ensure!(!v.is_empty(), "--cluster: {} has no URL", k.trim());
        *slot = Some(v.to_string());
    }
    anyhow::ensure!(
        remote != Remote::default(),
        "--cluster: name at least one service, e.g. environment=http://127.0.0.1:50061"
    );
    Ok(remote)
}

/// The cluster a sweep's jobs run on: the running services of `--cluster` (given
/// here, else the sweep's), and every other service started in this process.
pub async fn cluster_for(setup: &Setup, cluster: Option<&str>) -> anyhow::Result<Cluster> {
    let remote = match cluster.or(setup.cluster.as_deref()) {
        Some(spec) => parse_cluster(spec)?,
        None => Remote::default(),
    };
    let mut sim = navi_sim::SimConfig {
        episodes_per_split: setup.episodes_per_split.max(1),
        datasets: setup
            .dataset
            .iter()
            .map(|p| ("run".to_string(), p.clone()))
            .collect(),
        ..navi_sim::SimConfig::default()
    };
    setup.world.apply(&mut sim);
    if let Some(m) = setup.max_actions {
        sim.max_actions = m;
    }
    let opts = ClusterOptions {
        redis_url: crate::cluster::redis_url()?,
        backbones: setup.backbones.clone(),
        ..ClusterOptions::for_world(sim, &setup.world)
    };
    Cluster::start_with(opts, &remote).await
}

fn worker_config(id: String, sweep: i64, concurrency: usize, lease: &LeaseArgs) -> WorkerConfig {
    WorkerConfig {
        concurrency,
        lease: Duration::from_millis(lease.lease_ms),
        heartbeat: Duration::from_millis(lease.heartbeat_ms),
        ..WorkerConfig::new(id, sweep)
    }
}

/// SIGINT or SIGTERM (what Kubernetes and Docker send before killing a container):
/// the worker hands its jobs in flight back to the queue.
async fn shutdown_signal() {
    navi_service::shutdown_signal().await;
}

/// Stops a background task when dropped.
struct AbortOnDrop<T>(tokio::task::JoinHandle<T>);

impl<T> Drop for AbortOnDrop<T> {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// `navi sweep`.
pub async fn sweep(args: SweepArgs) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let dataset = args
        .episodes
        .as_ref()
        .map(|p| std::fs::canonicalize(p).with_context(|| format!("episodes file {}", p.display())))
        .transpose()?;
    let split = match (&dataset, &args.split) {
        (Some(_), _) => "run".to_string(),
        (None, Some(s)) => s.clone(),
        (None, None) => "val_unseen".to_string(),
    };
    if args.hops.is_empty() || args.backbones.is_empty() {
        anyhow::bail!("--hops and --backbones need at least one value each");
    }
    let setup = Setup {
        split: split.clone(),
        dataset,
        episodes_per_split: args.limit.max(1),
        max_actions: args.max_actions,
        cluster: args.cluster.clone(),
        world: args.world.clone(),
        backbones: args.backbones.clone(),
    };
    let cfg = worker_config(
        format!("sweep-{}", std::process::id()),
        0,
        args.workers.max(1),
        &args.lease,
    );
    cfg.check()?;
    let store = navi_store::open(&args.store)
        .await
        .with_context(|| format!("opening the store {}", shown(&args.store)))?;
    let cluster = cluster_for(&setup, None).await?;
    let mut env = cluster.env.clone();
    let episode_ids = navi_eval::runner::episode_ids(&mut env, &split, args.limit)
        .await
        .with_context(|| format!("listing the episodes of {split}"))?;
    let configurations = args
        .hops
        .iter()
        .map(|h| {
            let c = match h {
                crate::cli::Hops::None => Configuration::no_graph(),
                crate::cli::Hops::Budget(n) => Configuration::hops(*n),
            };
            match args.max_cycles {
                Some(m) => c.with("max_cycles", serde_json::json!(m)),
                None => c,
            }
        })
        .collect();
    let plan = SweepPlan {
        label: args.label.clone().unwrap_or_else(|| {
            format!(
                "{split}: {} x hops {}",
                args.backbones.join(","),
                args.hops
                    .iter()
                    .map(|h| h.to_string())
                    .collect::<Vec<_>>()
                    .join(",")
            )
        }),
        split: split.clone(),
        episode_ids,
        backbones: args.backbones.clone(),
        configurations,
        setup: serde_json::to_value(&setup)?,
        max_attempts: args.max_attempts,
    };
    let spec = plan.spec()?;
    let jobs = spec.jobs.len();
    let id = store
        .create_sweep(&spec)
        .await
        .context("creating the sweep")?;
    if args.workers == 0 {
        let out = serde_json::json!({ "sweep_id": id, "jobs": jobs, "store": shown(&args.store) });
        if args.json {
            println!("{}", serde_json::to_string_pretty(&out)?);
        } else {
            println!(
                "sweep {id}: {jobs} jobs queued in {}; run `navi worker --sweep {id} --store {}`",
                shown(&args.store),
                shown(&args.store)
            );
        }
        return Ok(());
    }
    if !args.json {
        println!("sweep {id}: {jobs} jobs, {} at once", args.workers);
    }
    let worker = Worker::new(
        store.clone(),
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        WorkerConfig { sweep: id, ..cfg },
    )?;
    let worker_report = run_drawn(worker, &store, id, args.json, shutdown_signal()).await?;
    let report = navi_eval::report::build(store.as_ref(), id).await?;
    let dir = args.report_dir.join(format!("sweep-{id}"));
    let files = write_report(&report, &dir)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "sweep_id": id,
                "store": shown(&args.store),
                "jobs": jobs,
                "progress": report.progress,
                "worker": worker_report,
                "table": report.table,
                "report": files,
                "wall_time_s": started.elapsed().as_secs_f64(),
            }))?
        );
    } else {
        print!("{}", table_text(&report));
        println!(
            "{} s; report: {}",
            started.elapsed().as_secs_f64().round(),
            files[2].display()
        );
    }
    Ok(())
}

/// Runs one worker on `sweep` until the sweep is finished or `shutdown` resolves.
async fn work_on(
    store: &std::sync::Arc<dyn navi_store::Store>,
    sweep: i64,
    args: &WorkerArgs,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<WorkerReport> {
    let row = store.sweep(sweep).await?;
    let setup: Setup = serde_json::from_value(row.config.clone())
        .with_context(|| format!("sweep {sweep} was not made by `navi sweep`"))?;
    let id = args
        .worker_id
        .clone()
        .unwrap_or_else(|| format!("worker-{}", std::process::id()));
    let cfg = worker_config(id, sweep, args.concurrency, &args.lease);
    cfg.check()?;
    let cluster = cluster_for(&setup, args.cluster.as_deref()).await?;
    let worker = Worker::new(
        store.clone(),
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        cfg,
    )?;
    run_drawn(worker, store, sweep, args.json, shutdown).await
}

/// Runs `worker` on `sweep` with the sweep's live progress line on a terminal's
/// stderr: its jobs as the store counts them (every worker's), the pace since this
/// process joined, the success rate over the episodes this process ran.
async fn run_drawn(
    worker: Worker,
    store: &std::sync::Arc<dyn navi_store::Store>,
    sweep: i64,
    json: bool,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<WorkerReport> {
    let progress = std::sync::Arc::new(navi_eval::progress::Progress::new(0));
    let worker = worker.with_progress(progress.clone());
    let at_start = store.progress(sweep).await?;
    let before = (at_start.done + at_start.failed) as usize;
    let line = || async {
        let p = store.progress(sweep).await.ok()?;
        Some(format!(
            "sweep {sweep}: {}",
            progress.of_sweep(&p, before).line(progress.elapsed())
        ))
    };
    let report = crate::live::drawn(worker.run(shutdown), crate::live::wanted(json), line).await;
    Ok(report?)
}

/// The sweep a long-running worker takes next: the oldest with queued jobs, else the
/// oldest with running ones (whose leases may expire and be taken over); `skip`ped
/// ones (a recent failure) wait.
async fn next_sweep(
    store: &dyn navi_store::Store,
    skip: &std::collections::HashMap<i64, std::time::Instant>,
) -> anyhow::Result<Option<i64>> {
    let mut sweeps = store.sweeps(1000).await?;
    sweeps.sort_by_key(|s| s.id);
    let mut running = None;
    let now = std::time::Instant::now();
    for s in sweeps {
        if skip.get(&s.id).is_some_and(|until| *until > now) {
            continue;
        }
        let p = store.progress(s.id).await?;
        if p.queued > 0 {
            return Ok(Some(s.id));
        }
        if p.running > 0 && running.is_none() {
            running = Some(s.id);
        }
    }
    Ok(running)
}

/// `navi worker` without `--sweep`: sweep after sweep until SIGINT / SIGTERM.
async fn follow(
    store: std::sync::Arc<dyn navi_store::Store>,
    args: &WorkerArgs,
) -> anyhow::Result<WorkerReport> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        shutdown_signal().await;
        let _ = stop_tx.send(true);
    });
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        // An error means the sender is gone, which only happens after the signal.
        let _ = rx.wait_for(|s| *s).await;
    };
    let mut total = WorkerReport {
        worker_id: args
            .worker_id
            .clone()
            .unwrap_or_else(|| format!("worker-{}", std::process::id())),
        ..WorkerReport::default()
    };
    let poll = Duration::from_millis(args.poll_ms.max(100));
    // A sweep this worker failed on (its setup, its services) waits a minute.
    let mut skip = std::collections::HashMap::new();
    while !*stop_rx.borrow() {
        match next_sweep(store.as_ref(), &skip).await {
            Ok(Some(sweep)) => {
                tracing::info!(sweep, "working on sweep");
                match work_on(&store, sweep, args, stopped(stop_rx.clone())).await {
                    Ok(r) => {
                        total.claimed += r.claimed;
                        total.completed += r.completed;
                        total.resumed += r.resumed;
                        total.already_recorded += r.already_recorded;
                        total.lost += r.lost;
                        total.released += r.released;
                    }
                    Err(e) => {
                        tracing::warn!(sweep, error = %e, "worker stopped on the sweep");
                        skip.insert(sweep, std::time::Instant::now() + Duration::from_secs(60));
                    }
                }
            }
            Ok(None) => {
                tokio::select! {
                    () = tokio::time::sleep(poll) => {}
                    () = stopped(stop_rx.clone()) => {}
                }
            }
            Err(e) => {
                tracing::warn!(error = %e, "looking for work failed");
                tokio::select! {
                    () = tokio::time::sleep(poll) => {}
                    () = stopped(stop_rx.clone()) => {}
                }
            }
        }
    }
    Ok(total)
}

/// `navi worker`: joins a sweep until it is finished, or (without `--sweep`) every
/// sweep of the store until stopped.
pub async fn worker(args: WorkerArgs) -> anyhow::Result<()> {
    let _metrics = match args.metrics_listen {
        Some(addr) => Some(AbortOnDrop(
            navi_service::metrics::spawn(addr)
                .await
                .with_context(|| format!("metrics listener {addr}"))?
                .1,
        )),
        None => None,
    };
    let store = navi_store::open(&args.store)
        .await
        .with_context(|| format!("opening the store {}", shown(&args.store)))?;
    let report = match args.sweep {
        Some(sweep) => work_on(&store, sweep, &args, shutdown_signal()).await?,
        None => follow(store, &args).await?,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: claimed {}, completed {} ({} resumed), lost {}, released {}",
            report.worker_id,
            report.claimed,
            report.completed,
            report.resumed,
            report.lost,
            report.released
        );
    }
    Ok(())
}

/// `navi report`.
pub async fn report(args: ReportArgs) -> anyhow::Result<()> {
    let store = navi_store::open(&args.store)
        .await
        .with_context(|| format!("opening the store {}", shown(&args.store)))?;
    let report = navi_eval::report::build(store.as_ref(), args.sweep_id).await?;
    let mut asked = Vec::new();
    if let Some(spec) = &args.compare {
        let (a, b) = spec
            .split_once(',')
            .context("--compare takes two arms, A,B")?;
        asked.push(
            navi_eval::compare::compare_arms(&report, a.trim(), b.trim())
                .map_err(anyhow::Error::msg)?,
        );
    }
    if let Some(base) = args.baseline {
        let baseline = navi_eval::report::build(store.as_ref(), base)
            .await
            .with_context(|| format!("the baseline sweep {base}"))?;
        asked.extend(
            navi_eval::compare::against_baseline(&report, &baseline).map_err(anyhow::Error::msg)?,
        );
    }
    let dir = args
        .out
        .unwrap_or_else(|| PathBuf::from(format!(".navi/reports/sweep-{}", args.sweep_id)));
    let files = write_report(&report, &dir)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "sweep_id": args.sweep_id,
                "progress": report.progress,
                "table": report.table,
                "compared": asked,
                "files": files,
            }))?
        );
    } else {
        print!("{}", table_text(&report));
        for p in &asked {
            println!("{}", p.line());
        }
        for f in &files {
            println!("{}", f.display());
        }
    }
    Ok(())
}

/// Writes report.json, report.md, report.html and results.jsonl (one line per
/// episode) into `dir`; returns their paths.
pub fn write_report(report: &SweepReport, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let files = vec![
        dir.join("report.json"),
        dir.join("report.md"),
        dir.join("report.html"),
        dir.join("results.jsonl"),
    ];
    let contents = [
        serde_json::to_string_pretty(report)?,
        markdown(report),
        html(report),
        navi_eval::report::results_jsonl(report)?,
    ];
    for (f, c) in files.iter().zip(contents) {
        std::fs::write(f, c).with_context(|| format!("writing {}", f.display()))?;
    }
    Ok(files)
}

fn opt_ms(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into())
}

/// Header and rows of the three tables, as text cells.
struct Tables {
    results: (Vec<&'static str>, Vec<Vec<String>>),
    latency: (Vec<&'static str>, Vec<Vec<String>>),
    episodes: (Vec<&'static str>, Vec<Vec<String>>),
    comparisons: (Vec<&'static str>, Vec<Vec<String>>),
}

/// Header and rows of a table of paired comparisons.
pub fn paired_table(pairs: &[navi_eval::compare::Paired]) -> (Vec<&'static str>, Vec<Vec<String>>) {
    let points = |i: &navi_eval::stats::Interval| {
        format!(
            "{:+.1} [{:+.1}, {:+.1}]",
            i.value * 100.0,
            i.lo * 100.0,
            i.hi * 100.0
        )
    };
    let rows = pairs
        .iter()
        .map(|p| {
            vec![
                p.a.clone(),
                p.b.clone(),
                p.episodes_paired.to_string(),
                p.episodes_unpaired.to_string(),
                p.sr_a.show(true),
                p.sr_b.show(true),
                points(&p.sr_difference),
                format!("{:.3}", p.mcnemar_p),
                format!(
                    "{:+.3} [{:+.3}, {:+.3}]",
                    p.spl_difference.value, p.spl_difference.lo, p.spl_difference.hi
                ),
                format!("{} / {}", p.only_a_succeeded, p.only_b_succeeded),
            ]
        })
        .collect();
    (
        vec![
            "A",
            "B",
            "paired",
            "unpaired",
            "SR A % [95 %]",
            "SR B % [95 %]",
            "SR A - B points [95 %]",
            "McNemar p",
            "SPL A - B [95 %]",
            "only A / only B",
        ],
        rows,
    )
}

fn tables(r: &SweepReport) -> Tables {
    let results = r
        .table
        .iter()
        .map(|t| {
            vec![
                t.backbone.clone(),
                t.configuration.clone(),
                t.episodes.to_string(),
                t.errors.to_string(),
                t.sr_ci.show(true),
                t.osr_ci.show(true),
                t.ne_ci.show(false),
                t.spl_ci.show(false),
                t.failures
                    .iter()
                    .filter(|(_, n)| *n > 0)
                    .map(|(f, n)| format!("{} {n}", f.name()))
                    .collect::<Vec<_>>()
                    .join(", "),
                metric3(t.ndtw),
                format!("{:.1}", t.mean_actions),
                t.vlm_calls.to_string(),
                if t.calls_recorded {
                    format!("{} / {}", t.input_tokens, t.output_tokens)
                } else {
                    "not recorded".into()
                },
                format!("{:.4}", t.cost_usd),
                format!("{:.1}", t.mean_wall_time_s),
                format!("{:.3}", t.replies.repairs_per_call),
                format!(
                    "{} / {}",
                    t.replies.extra_input_tokens, t.replies.extra_output_tokens
                ),
                match t.replies.failures.as_slice() {
                    [] => "-".into(),
                    f => f
                        .iter()
                        .map(|(c, n)| format!("{c} {n}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                },
            ]
        })
        .collect();
    let latency = r
        .latency
        .iter()
        .map(|l| {
            vec![
                l.backbone.clone(),
                l.configuration.clone(),
                l.component.clone(),
                l.source.clone(),
                l.count.to_string(),
                format!("{:.1}", l.mean_ms),
                format!("{:.1}", l.max_ms),
                opt_ms(l.per_step_ms),
            ]
        })
        .collect();
    let episodes = r
        .episodes
        .iter()
        .map(|e| {
            vec![
                e.job_id.to_string(),
                e.episode_id.clone(),
                e.backbone.clone(),
                e.configuration.clone(),
                e.attempt.to_string(),
                e.worker.clone(),
                e.success.to_string(),
                e.oracle_success.to_string(),
                e.ne_m
                    .map(|v| format!("{v:.2}"))
                    .unwrap_or_else(|| "-".into()),
                format!("{:.3}", e.spl),
                metric3(e.ndtw),
                e.actions.to_string(),
                e.vlm_calls.to_string(),
                format!("{:.1}", e.wall_time_s),
                e.error.clone().unwrap_or_default(),
            ]
        })
        .collect();
    Tables {
        results: (
            vec![
                "backbone",
                "configuration",
                "episodes",
                "errors",
                "SR % [95 %]",
                "OSR % [95 %]",
                "NE m [95 %]",
                "SPL [95 %]",
                "lost as",
                "nDTW",
                "actions",
                "VLM calls",
                "tokens in / out",
                "cost $",
                "wall s",
                "repairs / call",
                "extra tokens in / out",
                "reply failures",
            ],
            results,
        ),
        latency: (
            vec![
                "backbone",
                "configuration",
                "component",
                "source",
                "count",
                "mean ms",
                "max ms",
                "per step ms",
            ],
            latency,
        ),
        episodes: (
            vec![
                "job",
                "episode",
                "backbone",
                "configuration",
                "attempt",
                "worker",
                "success",
                "oracle",
                "NE m",
                "SPL",
                "nDTW",
                "actions",
                "VLM calls",
                "wall s",
                "error",
            ],
            episodes,
        ),
        comparisons: paired_table(&r.comparisons),
    }
}

/// The per backbone x configuration table as aligned text.
pub fn table_text(r: &SweepReport) -> String {
    let (head, rows) = tables(r).results;
    let mut width: Vec<usize> = head.iter().map(|h| h.len()).collect();
    for row in &rows {
        for (w, c) in width.iter_mut().zip(row) {
            *w = (*w).max(c.len());
        }
    }
    let line = |cells: Vec<&str>| {
        cells
            .iter()
            .zip(&width)
            .map(|(c, w)| format!("{c:<w$}"))
            .collect::<Vec<_>>()
            .join("  ")
            .trim_end()
            .to_string()
            + "\n"
    };
    let mut out = line(head.clone());
    for row in &rows {
        out += &line(row.iter().map(|s| s.as_str()).collect());
    }
    out
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

fn md_table(head: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
    for r in rows {
        out += &format!(
            "| {} |\n",
            r.iter().map(|c| md_cell(c)).collect::<Vec<_>>().join(" | ")
        );
    }
    out
}

pub fn markdown(r: &SweepReport) -> String {
    let t = tables(r);
    let p = &r.progress;
    format!(
        "# Sweep {id}: {label}\n\nCreated {created}. Jobs: {done} done, {failed} failed, \
         {running} running, {queued} queued. SR, OSR, NE and SPL over every episode, an \
         errored one counting as a failure; 95 % intervals (Wilson for SR and OSR, \
         bootstrap over episodes for NE and SPL); NE in metres. \"lost as\": where each \
         failed episode went (never_near, near_no_stop, stopped_early, \
         stopped_wrong_place, out_of_actions, error).\n\n## Per backbone and configuration\n\n{res}\n         ## Paired comparisons\n\nEvery two arms that differ in one factor, on the          episodes both ran: the SR and SPL differences (A - B) with 95 % bootstrap          intervals over episodes, and the exact McNemar test of the SR difference.\n\n{cmp}\n## Latency per component\n\n\
         `vlm`: reasoning calls by kind (the service's measured latency); `phase`: cycle \
         phases the loop timed; `episode`: whole episodes.\n\n{lat}\n## Episodes\n\n{eps}",
        id = r.sweep.id,
        label = md_cell(&r.sweep.label),
        created = r.sweep.created_at.to_rfc3339(),
        done = p.done,
        failed = p.failed,
        running = p.running,
        queued = p.queued,
        res = md_table(&t.results.0, &t.results.1),
        cmp = md_table(&t.comparisons.0, &t.comparisons.1),
        lat = md_table(&t.latency.0, &t.latency.1),
        eps = md_table(&t.episodes.0, &t.episodes.1),
    )
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
}

fn html_table(head: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::from("<table><thead><tr>");
    for h in head {
        out += &format!("<th>{}</th>", esc(h));
    }
    out += "</tr></thead><tbody>";
    for r in rows {
        out += "<tr>";
        for c in r {
            out += &format!("<td>{}</td>", esc(c));
        }
        out += "</tr>";
    }
    out + "</tbody></table>"
}

/// One HTML file with its style inline: no script, no external resource.
pub fn html(r: &SweepReport) -> String {
    let t = tables(r);
    let p = &r.progress;
    format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>Navi sweep {id}</title><style>\
         body{{font:14px/1.4 system-ui,sans-serif;margin:2em;color:#222}}\
         table{{border-collapse:collapse;margin:1em 0}}\
         th,td{{border:1px solid #ccc;padding:3px 8px;text-align:right}}\
         th{{background:#f0f0f0}}td:nth-child(-n+4){{text-align:left}}\
         </style></head><body><h1>Sweep {id}: {label}</h1>\
         <p>Created {created}. Jobs: {done} done, {failed} failed, {running} running, \
         {queued} queued.</p><h2>Per backbone and configuration</h2>{res}\
         <h2>Paired comparisons</h2><p>Arms that differ in one factor, on the episodes \
         both ran: differences A - B with 95 % bootstrap intervals, exact McNemar test \
         for SR.</p>{cmp}<h2>Latency per component</h2>{lat}<h2>Episodes</h2>{eps}</body></html>\n",
        id = r.sweep.id,
        label = esc(&r.sweep.label),
        created = esc(&r.sweep.created_at.to_rfc3339()),
        done = p.done,
        failed = p.failed,
        running = p.running,
        queued = p.queued,
        res = html_table(&t.results.0, &t.results.1),
        cmp = html_table(&t.comparisons.0, &t.comparisons.1),
        lat = html_table(&t.latency.0, &t.latency.1),
        eps = html_table(&t.episodes.0, &t.episodes.1),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cluster_addresses_are_parsed_strictly() {
        let r = parse_cluster(
            "environment=http://a:1,reasoning=http://b:2,localnav=http://c:3,place=http://d:4",
        )
        .expect("parse");
        assert_eq!(
            (r.environment.as_deref(), r.place.as_deref()),
            (Some("http://a:1"), Some("http://d:4"))
        );
        assert!(r.perception.is_none() && r.is_agent_remote());
        let only_env = parse_cluster("environment=http://a:1").expect("one service");
        assert_eq!(only_env.environment.as_deref(), Some("http://a:1"));
        assert!(!only_env.is_agent_remote());
        for bad in [
            "environment=http://a:1,reasoning=x,localnav=y,place=z,gpu=w",
            "environment",
            "environment=",
            "environment=http://a:1,environment=http://b:2",
            "",
        ] {
            assert!(parse_cluster(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn reports_escape_what_they_show() {
        assert_eq!(esc("<b>&\"'"), "&lt;b&gt;&amp;&quot;&#39;");
        assert_eq!(md_cell("a|b\nc"), "a\\|b c");
        let t = md_table(&["x", "y"], &[vec!["1".into(), "2".into()]]);
        assert_eq!(t, "| x | y |\n|---|---|\n| 1 | 2 |\n");
    }
}
