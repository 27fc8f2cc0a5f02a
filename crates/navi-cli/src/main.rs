//! `navi`: the command line of Navi. Every subcommand prints a human summary, or one
//! JSON document with `--json` for machines.

use navi_cli::cluster;

use anyhow::Context;
use clap::{Parser, Subcommand};
use prost::Message;

#[derive(Parser)]
#[command(
    name = "navi",
    version,
    about = "Navi: RGB-only zero-shot vision-and-language navigation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: starts every service in this process (each on its own gRPC
    /// port), runs val_unseen episodes of the built-in benchmark through them with
    /// navi-rules answering over the OpenAI protocol (the VLM emulator), and prints
    /// SR / OSR / NE / SPL.
    Demo {
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        #[command(flatten)]
        agent: AgentArgs,
    },
    /// Runs the episodes of an R2R-CE file (gzipped or not) through the in-process
    /// cluster; scenes the built-in simulator cannot build are reported per episode.
    Run {
        /// R2R-CE file to run in the in-process cluster.
        #[arg(long, conflicts_with = "environment")]
        episodes: Option<std::path::PathBuf>,
        /// Split to run on the environment (built-in: train, val_seen, val_unseen).
        #[arg(long)]
        split: Option<String>,
        /// Use running services instead of starting them: gRPC URLs of each.
        #[arg(long, requires_all = ["reasoning", "localnav", "place"])]
        environment: Option<String>,
        #[arg(long)]
        reasoning: Option<String>,
        #[arg(long)]
        localnav: Option<String>,
        #[arg(long)]
        place: Option<String>,
        /// Perception gRPC URL (optional).
        #[arg(long, requires = "environment")]
        perception: Option<String>,
        /// At most this many episodes, in file order.
        #[arg(long, default_value_t = 1000)]
        limit: usize,
        #[command(flatten)]
        agent: AgentArgs,
    },
    /// Runs a sweep: episodes x backbones x hop budgets as durable jobs in a store
    /// (default: SQLite under .navi/), here and in any `navi worker`; prints the
    /// per-backbone x configuration table and writes the report.
    Sweep(navi_cli::sweep::SweepArgs),
    /// Joins a sweep as a worker (its own process) until the sweep is finished.
    Worker(navi_cli::sweep::WorkerArgs),
    /// Writes a sweep's report (JSON, Markdown, self-contained HTML) from the store.
    Report(navi_cli::sweep::ReportArgs),
    /// Benchmarks that print figures.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// Evaluations that print figures.
    Eval {
        #[command(subcommand)]
        what: Eval,
    },
    /// Lists every gRPC service and method of the navi.v1 contracts.
    Services {
        #[arg(long)]
        json: bool,
    },
}

/// The real R2R-CE instructions shipped beside the repository.
const OPENNAV: &str = "../shared/data/r2r-ce/OpenNav_R2R-CE_100_v1-2_val_unseen.json.gz";

#[derive(Subcommand)]
enum Bench {
    /// Per-step latency of a motion segment (decode + track + policy + stream round
    /// trip) at 224x224 through the real LocalNav gRPC stream: `p50_ms`, `p99_ms`.
    Localnav {
        #[arg(long, default_value_t = 2000)]
        steps: usize,
        #[arg(long)]
        json: bool,
    },
    /// Latency of Detect for six 224x224 views on one core (one worker, one ONNX
    /// intra-op thread) with the shipped navi-seg model: end to end over gRPC, the
    /// backend call, and the model alone (`p50_ms`, `p95_ms`, `p99_ms`).
    Perception {
        #[arg(long, default_value_t = 200)]
        iters: usize,
        /// navi-seg model directory (default: assets/navi-seg).
        #[arg(long)]
        model_dir: Option<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum Eval {
    /// Motion segments in the built-in simulator through the real LocalNav service:
    /// arrival rate, distance gap and lateral error.
    Localnav {
        #[arg(long, default_value_t = 200)]
        segments: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Place association on val_unseen revisit pairs (true revisits within 1 m at any
    /// heading, look-alike rooms, neighbours > 3 m apart): accuracy, precision,
    /// recall and F1 for SAME, and the AMBIGUOUS rate.
    Place {
        #[arg(long, default_value_t = 500)]
        pairs: usize,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// navi-seg on rendered val_unseen views: mIoU (key `miou`) over floor, wall, door
    /// and the object classes present, per-class IoU (ceiling and void reported, not
    /// averaged), pixel accuracy and room-type accuracy.
    Perception {
        #[arg(long, default_value_t = 330)]
        images: usize,
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// navi-seg model directory (default: assets/navi-seg).
        #[arg(long)]
        model_dir: Option<std::path::PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// navi-rules decomposition over an R2R-CE file: sub-goal, entity, direction and
    /// coverage statistics (key `instructions`: how many were read).
    Decompose {
        /// R2R-CE episode file, gzipped or not.
        #[arg(long, default_value = OPENNAV)]
        episodes: std::path::PathBuf,
        #[arg(long)]
        json: bool,
    },
}

#[derive(serde::Serialize)]
struct ServiceInfo {
    name: String,
    file: String,
    methods: Vec<String>,
}

fn services() -> anyhow::Result<Vec<ServiceInfo>> {
    let set = prost_types::FileDescriptorSet::decode(navi_proto::FILE_DESCRIPTOR_SET)
        .context("decoding the embedded descriptor set")?;
    let mut out = Vec::new();
    for file in set.file {
        for s in &file.service {
            out.push(ServiceInfo {
                name: format!("{}.{}", file.package(), s.name()),
                file: file.name().to_string(),
                methods: s
                    .method
                    .iter()
                    .map(|m| {
                        let stream = match (m.client_streaming(), m.server_streaming()) {
                            (true, true) => " (bidi stream)",
                            (false, true) => " (server stream)",
                            (true, false) => " (client stream)",
                            _ => "",
                        };
                        format!("{}{stream}", m.name())
                    })
                    .collect(),
            });
        }
    }
    Ok(out)
}

fn print_services(json: bool) -> anyhow::Result<()> {
    let list = services()?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({ "services": list }))?
        );
    } else {
        for s in &list {
            println!("{:<24} {:<28} {}", s.name, s.file, s.methods.join(", "));
        }
    }
    Ok(())
}

fn telemetry() -> anyhow::Result<navi_service::telemetry::TelemetryGuard> {
    let src = navi_service::EnvSource::from_process()?;
    let global = navi_service::GlobalConfig::from_source(&src)?;
    // Keep the demo quiet unless asked: warnings only by default.
    let global = navi_service::GlobalConfig {
        log: std::env::var("NAVI_LOG").unwrap_or_else(|_| "warn".into()),
        ..global
    };
    Ok(navi_service::telemetry::init(&global, "navi")?)
}

/// One JSON document with `--json`; otherwise a line per top-level key.
fn print_report(report: &serde_json::Value, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(());
    }
    match report.as_object() {
        Some(map) => {
            for (k, v) in map {
                println!("{k:<24} {}", serde_json::to_string(v)?);
            }
        }
        None => println!("{report}"),
    }
    Ok(())
}

/// Agent and output options shared by `navi demo` and `navi run`.
#[derive(clap::Args)]
struct AgentArgs {
    /// Exploration budget (outward hops); 0 is the paper's "no graph" ablation.
    #[arg(long, default_value_t = 1)]
    hops: u32,
    /// `emulator` (OpenAI protocol) or `navi-rules` (in-process rules).
    #[arg(long, default_value = "emulator")]
    backbone: String,
    #[arg(long, default_value_t = 4)]
    concurrency: usize,
    /// Where the JSON report goes.
    #[arg(long, default_value = ".navi/reports")]
    report_dir: std::path::PathBuf,
    #[arg(long)]
    json: bool,
    /// Refine each pick over -30/0/+30 views, which also gives the target point.
    #[arg(long)]
    refine: bool,
}

/// What `navi demo` and `navi run` share.
struct RunArgs {
    /// An R2R-CE file to run instead of the built-in val_unseen split.
    dataset: Option<std::path::PathBuf>,
    /// The split to run on a remote environment.
    split: Option<String>,
    remote: Option<cluster::Remote>,
    episodes: usize,
    agent: AgentArgs,
}

async fn run_episodes(args: RunArgs) -> anyhow::Result<()> {
    let RunArgs {
        dataset,
        split: remote_split,
        remote,
        episodes,
        agent:
            AgentArgs {
                hops,
                backbone,
                concurrency,
                report_dir,
                json,
                refine,
            },
    } = args;
    let split: &str = match (&dataset, &remote_split) {
        (Some(_), _) => "run",
        (None, Some(s)) => s.as_str(),
        (None, None) => "val_unseen",
    };
    let redis_url = std::env::var("NAVI_REDIS_URL")
        .ok()
        .or_else(|| Some("redis://127.0.0.1:6379".into()));
    let sim = navi_sim::SimConfig {
        episodes_per_split: episodes.max(1),
        datasets: dataset
            .iter()
            .map(|p| ("run".to_string(), p.clone()))
            .collect(),
        ..navi_sim::SimConfig::default()
    };
    let started = std::time::Instant::now();
    let mut cluster = match &remote {
        Some(r) => cluster::Cluster::connect(r).await?,
        None => {
            cluster::Cluster::start(cluster::ClusterOptions {
                sim,
                emulator: navi_reasoning::emulator::EmulatorConfig::default(),
                redis_url,
            })
            .await?
        }
    };
    if !json && remote.is_none() {
        println!("navi: services on loopback");
        for (name, addr) in &cluster.addrs {
            println!("  {name:<22} {addr}");
        }
    }
    let list = cluster
        .env
        .list_episodes(navi_proto::v1::ListEpisodesRequest {
            split: split.into(),
            page_size: episodes.min(1000) as u32,
            page_token: String::new(),
        })
        .await
        .with_context(|| format!("listing the episodes of {split}"))?
        .into_inner();
    let ids: Vec<String> = list
        .episodes
        .into_iter()
        .map(|e| e.episode_id)
        .take(episodes)
        .collect();
    let cfg = navi_orchestrator::AgentConfig {
        backbone,
        hops,
        refine,
        ..navi_orchestrator::AgentConfig::default()
    };
    let results = navi_orchestrator::runner::run_many(
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        split,
        &ids,
        &cfg,
        concurrency,
    )
    .await;
    let summary = navi_orchestrator::runner::summarise(&results);
    std::fs::create_dir_all(&report_dir)
        .with_context(|| format!("creating {}", report_dir.display()))?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let report_path = report_dir.join(format!("{split}-{stamp}.json"));
    let report = serde_json::json!({
        "split": split,
        "dataset": dataset,
        "config": cfg,
        "summary": summary,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "episodes": results,
    });
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", report_path.display()))?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "sr": summary.sr, "osr": summary.osr, "ne": summary.ne, "spl": summary.spl,
                "summary": summary, "report": report_path, "episodes": results,
            }))?
        );
    } else {
        println!(
            "\n{:<8} {:>7} {:>7} {:>7} {:>6} {:>7} {:>6}  error",
            "episode", "success", "oracle", "NE m", "SPL", "actions", "cycles"
        );
        for r in &results {
            println!(
                "{:<8} {:>7} {:>7} {:>7.2} {:>6.2} {:>7} {:>6}  {}",
                r.episode_id,
                r.success,
                r.oracle_success,
                r.ne_m,
                r.spl,
                r.actions,
                r.outcome.cycles,
                r.error.as_deref().unwrap_or("")
            );
        }
        println!(
            "\n{} episodes ({} errors): SR {:.1} %  OSR {:.1} %  NE {:.2} m  SPL {:.3}  ({} VLM calls, {:.1} s)",
            summary.episodes,
            summary.errors,
            summary.sr * 100.0,
            summary.osr * 100.0,
            summary.ne,
            summary.spl,
            summary.vlm_calls,
            started.elapsed().as_secs_f64()
        );
        println!("report: {}", report_path.display());
    }
    Ok(())
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let _telemetry = telemetry()?;
    match cli.command {
        Command::Services { json } => print_services(json),
        Command::Sweep(args) => runtime()?.block_on(navi_cli::sweep::sweep(args)),
        Command::Worker(args) => runtime()?.block_on(navi_cli::sweep::worker(args)),
        Command::Report(args) => runtime()?.block_on(navi_cli::sweep::report(args)),
        Command::Bench {
            what: Bench::Localnav { steps, json },
        } => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()?;
            let report = rt
                .block_on(navi_localnav::bench(steps))
                .context("localnav bench")?;
            print_report(&report, json)
        }
        Command::Eval {
            what:
                Eval::Localnav {
                    segments,
                    seed,
                    json,
                },
        } => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()?;
            let report = rt
                .block_on(navi_localnav::evaluate_segments(segments, seed))
                .context("localnav evaluation")?;
            print_report(&report, json)
        }
        Command::Eval {
            what: Eval::Place { pairs, seed, json },
        } => {
            let report = navi_place::evaluate(pairs, seed).context("place evaluation")?;
            print_report(&report, json)
        }
        Command::Bench {
            what:
                Bench::Perception {
                    iters,
                    model_dir,
                    json,
                },
        } => {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .enable_all()
                .build()?;
            let report = rt
                .block_on(navi_perception::bench(model_dir.as_deref(), iters))
                .context("perception bench")?;
            print_report(&report, json)
        }
        Command::Eval {
            what:
                Eval::Perception {
                    images,
                    seed,
                    model_dir,
                    json,
                },
        } => {
            let report = navi_perception::evaluate(model_dir.as_deref(), images, seed)
                .context("perception evaluation")?;
            print_report(&report, json)
        }
        Command::Eval {
            what: Eval::Decompose { episodes, json },
        } => {
            let report = navi_reasoning::decompose_report(&episodes)
                .with_context(|| format!("decomposing {}", episodes.display()))?;
            print_report(&report, json)
        }
        Command::Demo { episodes, agent } => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()?
            .block_on(run_episodes(RunArgs {
                dataset: None,
                split: None,
                remote: None,
                episodes,
                agent,
            })),
        Command::Run {
            episodes,
            split,
            environment,
            reasoning,
            localnav,
            place,
            perception,
            limit,
            agent,
        } => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()?
            .block_on(run_episodes(RunArgs {
                dataset: episodes,
                split,
                remote: match (environment, reasoning, localnav, place) {
                    (Some(environment), Some(reasoning), Some(localnav), Some(place)) => {
                        Some(cluster::Remote {
                            environment,
                            reasoning,
                            localnav,
                            place,
                            perception,
                        })
                    }
                    _ => None,
                },
                episodes: limit,
                agent,
            })),
    }
}
