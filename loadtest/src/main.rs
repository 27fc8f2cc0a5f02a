//! `navi-loadtest`: load on one node, loopback only, bounded in count and time.
//!
//! - `sweep`: waves of N concurrent episodes through the whole in-process cluster,
//!   with the VLM emulator sleeping the paper's per-prompt latencies. For each N it
//!   prints the mean episode wall time against the VLM-latency floor (the emulator's
//!   own total of simulated latency, divided by N), the overhead beyond VLM time,
//!   episodes per hour and the CPU cores the process used; and the largest N whose
//!   wall time stays within `--within` of the floor.
//! - `rpc`: K concurrent clients calling one service for a fixed time with a real
//!   six-view scan from the simulator: requests per second, p50 / p99 latency, errors.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use navi_cli::cluster::{Cluster, ClusterOptions};
use navi_proto::v1;
use serde_json::json;
use std::time::{Duration, Instant};

const MAX_CONCURRENCY: usize = 1000;
const MAX_CLIENTS: usize = 256;
const MAX_SECONDS: f64 = 600.0;

#[derive(Parser)]
#[command(
    name = "navi-loadtest",
    about = "Load tests of a Navi node (loopback only)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Sweep throughput: waves of N concurrent episodes at the paper's VLM latencies.
    Sweep {
        /// Concurrent episodes of each wave.
        #[arg(long, value_delimiter = ',', default_value = "10,25,50")]
        concurrency: Vec<usize>,
        /// Cycles per episode (bounds each episode's length).
        #[arg(long, default_value_t = 4)]
        max_cycles: u32,
        /// Multiplies the emulator's per-prompt latencies (1 = the paper's).
        #[arg(long, default_value_t = 1.0)]
        latency_scale: f64,
        /// Wall time / floor ratio a wave may reach and still count as held.
        #[arg(long, default_value_t = 1.10)]
        within: f64,
        /// The emulator answers without this node's perception (direction-only
        /// rankings), as a hosted VLM would: the node's own cost, without the
        /// emulator's grounding work.
        #[arg(long)]
        remote_vlm: bool,
        /// A wave that takes longer than this is stopped and reported as not held.
        #[arg(long, default_value_t = 900)]
        wave_timeout_s: u64,
        #[arg(long)]
        json: bool,
    },
    /// Per-service RPC load with K concurrent clients.
    Rpc {
        /// Any of place, perception, sim.
        #[arg(long, value_delimiter = ',', default_value = "place,perception,sim")]
        services: Vec<String>,
        #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
        clients: Vec<usize>,
        /// Seconds per (service, clients) point.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        #[arg(long)]
        json: bool,
    },
}

/// User + system CPU seconds of this process (all threads), from /proc/self/stat,
/// whose times are in clock ticks (100 per second on Linux).
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name; utime and stime are 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// `GET path` of a loopback HTTP server, parsed as JSON.
async fn get_json(addr: std::net::SocketAddr, path: &str) -> anyhow::Result<serde_json::Value> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut raw = Vec::new();
    s.take(1 << 20).read_to_end(&mut raw).await?;
    let text = String::from_utf8_lossy(&raw);
    let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    serde_json::from_str(body).with_context(|| format!("{path}: not JSON"))
}

fn addr_of(cluster: &Cluster, name: &str) -> anyhow::Result<std::net::SocketAddr> {
    cluster
        .addrs
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, a)| *a)
        .with_context(|| format!("no {name} in the cluster"))
}

async fn slept_ms(cluster: &Cluster) -> anyhow::Result<f64> {
    let stats = get_json(addr_of(cluster, "vlm-emulator")?, "/stats").await?;
    stats["latency_slept_ms"]
        .as_f64()
        .context("emulator stats without latency_slept_ms")
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn round(x: f64, digits: i32) -> f64 {
    let p = 10f64.powi(digits);
    (x * p).round() / p
}

#[allow(clippy::too_many_arguments)]
async fn sweep(
    concurrency: Vec<usize>,
    max_cycles: u32,
    latency_scale: f64,
    within: f64,
    remote_vlm: bool,
    wave_timeout: Duration,
    json: bool,
) -> anyhow::Result<()> {
    if concurrency.is_empty() || concurrency.iter().any(|&n| n == 0 || n > MAX_CONCURRENCY) {
        bail!("--concurrency: values in 1..={MAX_CONCURRENCY}");
    }
    if !(0.0..=10.0).contains(&latency_scale) {
        bail!("--latency-scale: 0..=10");
    }
    let largest = concurrency.iter().copied().max().unwrap_or(1);
    let emulator = navi_reasoning::emulator::EmulatorConfig {
        latency_scale,
        latency_jitter: 0.0,
        ..navi_reasoning::emulator::EmulatorConfig::default()
    };
    let cluster = Cluster::start(ClusterOptions {
        sim: navi_sim::SimConfig {
            episodes_per_split: largest,
            max_sessions: largest + 16,
            ..navi_sim::SimConfig::default()
        },
        emulator,
        vlm_concurrency: largest.max(8),
        emulator_evidence: !remote_vlm,
        ..ClusterOptions::default()
    })
    .await?;
    let list = cluster
        .env
        .clone()
        .list_episodes(v1::ListEpisodesRequest {
            split: "val_unseen".into(),
            page_size: u32::try_from(largest).unwrap_or(u32::MAX),
            page_token: String::new(),
        })
        .await?
        .into_inner();
    let ids: Vec<String> = list.episodes.into_iter().map(|e| e.episode_id).collect();
    let cfg = navi_orchestrator::AgentConfig {
        backbone: "emulator".into(),
        max_cycles,
        ..navi_orchestrator::AgentConfig::default()
    };
    let mut waves = Vec::new();
    let mut held = None;
    // The first wave's mean wall time: the later waves' slow-down is against it.
    let mut first_wall: Option<f64> = None;
    let mut held_vs_first = None;
    for &n in &concurrency {
        let wave_ids: Vec<String> = ids.iter().take(n).cloned().collect();
        let slept0 = slept_ms(&cluster).await?;
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let progress = navi_eval::progress::Progress::new(wave_ids.len());
        let run = navi_eval::runner::run_many(
            cluster.env.clone(),
            cluster.eval.clone(),
            cluster.services.clone(),
            "val_unseen",
            &wave_ids,
            &cfg,
            n,
            &progress,
        );
        let results = match tokio::time::timeout(wave_timeout, run).await {
            Ok(r) => r,
            Err(_) => {
                waves.push(json!({"concurrency": n, "timed_out_s": wave_timeout.as_secs()}));
                break;
            }
        };
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        let floor_ms = slept_ms(&cluster).await? - slept0;
        let errors = results.iter().filter(|r| r.error.is_some()).count();
        let walls: Vec<f64> = results.iter().map(|r| r.wall_time_s).collect();
        let mut sorted = walls.clone();
        sorted.sort_by(f64::total_cmp);
        let floor_s = floor_ms / 1000.0 / results.len().max(1) as f64;
        let wall_mean = mean(&walls);
        let ratio = wall_mean / floor_s;
        let base = *first_wall.get_or_insert(wall_mean);
        let slowdown = wall_mean / base;
        let row = json!({
            "concurrency": n,
            "episodes": results.len(),
            "errors": errors,
            "wave_s": round(wall, 1),
            "episode_wall_mean_s": round(wall_mean, 2),
            "episode_wall_p90_s": round(quantile(&sorted, 0.9), 2),
            "vlm_floor_mean_s": round(floor_s, 2),
            "wall_over_floor": round(ratio, 3),
            "wall_over_first_wave": round(slowdown, 3),
            "overhead_beyond_vlm": round(1.0 - floor_s / wall_mean, 3),
            "episodes_per_hour": round(results.len() as f64 / wall * 3600.0, 0),
            "vlm_calls": results.iter().map(|r| r.outcome.vlm_calls).sum::<u32>(),
            "cpu_cores_used": round(cpu / wall, 2),
        });
        if !json {
            println!(
                "N={n:<4} wall {:.1} s/episode (p90 {:.1}), VLM floor {:.1} s, ratio {:.3} (x{:.3} the first wave), overhead {:.1} %, {:.0} episodes/h, {:.2} cores, {} errors",
                wall_mean,
                quantile(&sorted, 0.9),
                floor_s,
                ratio,
                slowdown,
                100.0 * (1.0 - floor_s / wall_mean),
                results.len() as f64 / wall * 3600.0,
                cpu / wall,
                errors
            );
        }
        if errors == 0 && ratio <= within {
            held = Some(n);
        }
        if errors == 0 && slowdown <= within {
            held_vs_first = Some(n);
        }
        waves.push(row);
    }
    let report = json!({
        "scenario": "sweep",
        "max_cycles": max_cycles,
        "latency_scale": latency_scale,
        "within": within,
        "remote_vlm": remote_vlm,
        "largest_held_concurrency": held,
        "largest_held_vs_first_wave": held_vs_first,
        "waves": waves,
    });
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        match held {
            Some(n) => println!("largest wave within {within}x of the VLM floor: N={n}"),
            None => println!("no wave within {within}x of the VLM floor"),
        }
        if let Some(n) = held_vs_first {
            println!("largest wave within {within}x of the first wave's wall time: N={n}");
        }
    }
    Ok(())
}

/// A six-view scan (and its images) from a fresh simulator session.
async fn real_scan(cluster: &Cluster) -> anyhow::Result<v1::Scan> {
    let mut env = cluster.env.clone();
    let r = env
        .reset(v1::ResetRequest {
            split: "val_unseen".into(),
            episode_id: "0".into(),
        })
        .await?
        .into_inner();
    let spec = r.body.context("reset without body")?;
    let per_view = (60.0 / spec.turn_step_deg).round().max(1.0) as usize;
    let mut frame = r
        .observation
        .and_then(|o| o.rgb)
        .context("reset without frame")?;
    let mut views = Vec::new();
    for k in 0..6 {
        views.push(v1::View {
            image: Some(frame.clone()),
            yaw_in_scan_deg: f64::from(k * 60),
        });
        for _ in 0..per_view {
            frame = env
                .step(v1::StepRequest {
                    session_id: r.session_id.clone(),
                    action: v1::Action::TurnLeft as i32,
                })
                .await?
                .into_inner()
                .observation
                .and_then(|o| o.rgb)
                .context("step without frame")?;
        }
    }
    let _ = env
        .close(v1::CloseRequest {
            session_id: r.session_id,
        })
        .await;
    Ok(v1::Scan { views })
}

/// `scan` with call number `n` written into the first pixels of every raw view, so
/// no request repeats an earlier one (perception shares inference between identical
/// recent batches; a load test must not measure that cache).
fn distinct(scan: &v1::Scan, n: u64) -> Result<v1::Scan, String> {
    let mut s = scan.clone();
    for v in &mut s.views {
        let img = v.image.as_mut().ok_or("view without image")?;
        if img.encoding != v1::ImageEncoding::RawRgb8 as i32 || img.data.len() < 8 {
            return Err("the load test needs raw RGB frames".into());
        }
        img.data[..8].copy_from_slice(&n.to_le_bytes());
    }
    Ok(s)
}

/// One call of `service` (call number `n`); a simulator client keeps its own session
/// in `session`.
async fn call_once(
    cluster: &Cluster,
    service: &str,
    scan: &v1::Scan,
    n: u64,
    session: &mut Option<String>,
) -> Result<(), String> {
    let scan = &distinct(scan, n)?;
    match service {
        "place" => cluster
            .services
            .place
            .clone()
            .build_visit(v1::BuildVisitRequest {
                scan: Some(scan.clone()),
                semantics: None,
            })
            .await
            .map(|_| ())
            .map_err(|e| e.to_string()),
        "perception" => match &cluster.perception {
            Some(p) => p
                .clone()
                .floor_mask(v1::FloorMaskRequest {
                    images: scan.views.iter().filter_map(|v| v.image.clone()).collect(),
                })
                .await
                .map(|_| ())
                .map_err(|e| e.to_string()),
            None => Err("perception is not running (no navi-seg model)".into()),
        },
        "sim" => {
            let mut env = cluster.env.clone();
            if session.is_none() {
                let r = env
                    .reset(v1::ResetRequest {
                        split: "val_unseen".into(),
                        episode_id: "0".into(),
                    })
                    .await
                    .map_err(|e| e.to_string())?;
                *session = Some(r.into_inner().session_id);
            }
            let id = session.clone().unwrap_or_default();
            let r = env
                .step(v1::StepRequest {
                    session_id: id.clone(),
                    action: v1::Action::TurnLeft as i32,
                })
                .await
                .map_err(|e| e.to_string())?
                .into_inner();
            if r.observation.is_none_or(|o| o.episode_over) {
                let _ = env.close(v1::CloseRequest { session_id: id }).await;
                *session = None;
            }
            Ok(())
        }
        other => Err(format!("unknown service {other} (place, perception, sim)")),
    }
}

async fn rpc(
    services: Vec<String>,
    clients: Vec<usize>,
    seconds: f64,
    json: bool,
) -> anyhow::Result<()> {
    if clients.is_empty() || clients.iter().any(|&k| k == 0 || k > MAX_CLIENTS) {
        bail!("--clients: values in 1..={MAX_CLIENTS}");
    }
    if !(0.1..=MAX_SECONDS).contains(&seconds) {
        bail!("--seconds: 0.1..={MAX_SECONDS}");
    }
    let cluster = std::sync::Arc::new(
        Cluster::start(ClusterOptions {
            sim: navi_sim::SimConfig {
                max_sessions: MAX_CLIENTS + 16,
                ..navi_sim::SimConfig::default()
            },
            ..ClusterOptions::default()
        })
        .await?,
    );
    let scan = std::sync::Arc::new(real_scan(&cluster).await?);
    let mut rows = Vec::new();
    for service in &services {
        // One warm-up call: model sessions and lazy channels are ready before timing.
        let mut s = None;
        if let Err(e) = call_once(&cluster, service, &scan, u64::MAX, &mut s).await {
            bail!("{service}: {e}");
        }
        for &k in &clients {
            let deadline = Instant::now() + Duration::from_secs_f64(seconds);
            let mut tasks = tokio::task::JoinSet::new();
            for client in 0..k {
                let (cluster, scan, service) = (cluster.clone(), scan.clone(), service.clone());
                tasks.spawn(async move {
                    let (mut lat, mut errors, mut session) = (Vec::new(), 0usize, None);
                    let mut n = (client as u64) << 32;
                    while Instant::now() < deadline {
                        let t = Instant::now();
                        n += 1;
                        match call_once(&cluster, &service, &scan, n, &mut session).await {
                            Ok(()) => lat.push(t.elapsed().as_secs_f64() * 1000.0),
                            Err(_) => errors += 1,
                        }
                    }
                    (lat, errors)
                });
            }
            let t0 = Instant::now();
            let (mut lat, mut errors) = (Vec::new(), 0);
            while let Some(done) = tasks.join_next().await {
                let (l, e) = done?;
                lat.extend(l);
                errors += e;
            }
            let elapsed = t0.elapsed().as_secs_f64();
            lat.sort_by(f64::total_cmp);
            let rps = lat.len() as f64 / elapsed;
            if !json {
                println!(
                    "{service:<11} clients {k:<3} {rps:>8.1} req/s  p50 {:>7.1} ms  p99 {:>7.1} ms  errors {errors}",
                    quantile(&lat, 0.5),
                    quantile(&lat, 0.99)
                );
            }
            rows.push(json!({
                "service": service,
                "clients": k,
                "requests": lat.len(),
                "requests_per_s": round(rps, 1),
                "p50_ms": round(quantile(&lat, 0.5), 2),
                "p99_ms": round(quantile(&lat, 0.99), 2),
                "errors": errors,
            }));
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"scenario": "rpc", "seconds": seconds, "points": rows})
            )?
        );
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        match cli.cmd {
            Cmd::Sweep {
                concurrency,
                max_cycles,
                latency_scale,
                within,
                remote_vlm,
                wave_timeout_s,
                json,
            } => {
                sweep(
                    concurrency,
                    max_cycles,
                    latency_scale,
                    within,
                    remote_vlm,
                    Duration::from_secs(wave_timeout_s.clamp(1, 3600)),
                    json,
                )
                .await
            }
            Cmd::Rpc {
                services,
                clients,
                seconds,
                json,
            } => rpc(services, clients, seconds, json).await,
        }
    })
}
