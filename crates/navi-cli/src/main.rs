//! `navi`: the command line of Navi. Every subcommand prints a human summary, or one
//! JSON document with `--json` for machines.

use navi_cli::cli::{AgentArgs, Bench, Cli, Command, Eval};
use navi_cli::cluster;

use anyhow::Context;
use clap::Parser;
use prost::Message;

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
    // A misspelt variable fails here, named, instead of being ignored.
    // (`navi`'s own variables are navi_service::config::CLIENT_VARS.)
    src.check_known()?;
    let global = navi_service::GlobalConfig::from_source(&src)?;
    // Keep the demo quiet unless asked: warnings only by default.
    let global = navi_service::GlobalConfig {
        log: src.get("NAVI_LOG").unwrap_or("warn").to_string(),
        ..global
    };
    Ok(navi_service::telemetry::init(&global, "navi")?)
}

/// `navi conformance`: every rule's verdict; an error naming the failed rules.
async fn conformance(url: &str, split: &str, json: bool) -> anyhow::Result<()> {
    let ch = navi_service::runner::connect(url)
        .await
        .with_context(|| format!("connecting to {url}"))?;
    let env = navi_proto::v1::environment_client::EnvironmentClient::new(ch.clone())
        .max_decoding_message_size(64 << 20);
    let eval = navi_proto::v1::evaluator_client::EvaluatorClient::new(ch)
        .max_decoding_message_size(64 << 20);
    let report = navi_eval::conformance::check(env, eval, split).await;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for r in &report.rules {
            let v = match r.verdict {
                navi_eval::conformance::Verdict::Passed => "ok",
                navi_eval::conformance::Verdict::Failed => "FAILED",
                navi_eval::conformance::Verdict::Skipped => "skipped",
            };
            println!("{:<24} {:<8} {}", r.name, v, r.detail);
        }
    }
    let failed = report.failed();
    anyhow::ensure!(
        failed.is_empty(),
        "{url}: {} of {} rules failed: {}",
        failed.len(),
        report.rules.len(),
        failed.join(", ")
    );
    Ok(())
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

/// What `navi demo` and `navi run` share.
struct RunArgs {
    /// An R2R-CE file to run instead of the built-in val_unseen split.
    dataset: Option<std::path::PathBuf>,
    /// The split to run on a remote environment.
    split: Option<String>,
    /// Services that already run; the others start in this process.
    remote: cluster::Remote,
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
                world,
                loop_params,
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
    let redis_url = cluster::redis_url()?;
    let mut sim = navi_sim::SimConfig {
        episodes_per_split: episodes.max(1),
        datasets: dataset
            .iter()
            .map(|p| ("run".to_string(), p.clone()))
            .collect(),
        ..navi_sim::SimConfig::default()
    };
    world.apply(&mut sim);
    let started = std::time::Instant::now();
    let cpu_start = navi_eval::profile::Start::now();
    let mut cluster = cluster::Cluster::start_with(
        cluster::ClusterOptions {
            redis_url,
            backbones: vec![backbone.clone()],
            ..cluster::ClusterOptions::for_world(sim, &world)
        },
        &remote,
    )
    .await?;
    if !json && !cluster.addrs.is_empty() {
        println!("navi: services on loopback");
        for (name, addr) in &cluster.addrs {
            println!("  {name:<22} {addr}");
        }
    }
    let ids = navi_eval::runner::episode_ids(&mut cluster.env, split, episodes)
        .await
        .with_context(|| format!("listing the episodes of {split}"))?;
    let (hops_budget, graph) = hops.loop_params();
    let mut params = serde_json::json!({ "hops": hops_budget, "graph": graph, "refine": refine });
    for kv in &loop_params {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--loop {kv:?}: expected KEY=JSON"))?;
        let v: serde_json::Value = serde_json::from_str(v.trim())
            .with_context(|| format!("--loop {kv:?}: the value is not JSON"))?;
        params[k.trim()] = v;
    }
    let cfg = navi_eval::sweep::agent_config(&backbone, &params)?;
    let progress = navi_eval::progress::Progress::new(ids.len());
    let run = navi_eval::runner::run_many(
        cluster.env.clone(),
        cluster.eval.clone(),
        cluster.services.clone(),
        split,
        &ids,
        &cfg,
        concurrency,
        &progress,
    );
    let results = navi_cli::live::drawn(run, navi_cli::live::wanted(json), || async {
        Some(progress.line())
    })
    .await;
    let summary = navi_eval::runner::summarise(&results);
    let cpu = cpu_start.profile(results.len());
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
        "hops": hops.to_string(),
        "world": world,
        "config": cfg,
        "summary": summary,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "cpu": cpu,
        "episodes": results,
    });
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", report_path.display()))?;
    // Beside it, one line per episode without the trace: what a notebook reads.
    let lines_path = report_path.with_extension("jsonl");
    let mut lines = String::new();
    for r in &results {
        let mut v = serde_json::to_value(r)?;
        if let Some(o) = v.as_object_mut() {
            o.remove("trace");
        }
        lines.push_str(&serde_json::to_string(&v)?);
        lines.push('\n');
    }
    std::fs::write(&lines_path, lines)
        .with_context(|| format!("writing {}", lines_path.display()))?;
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "sr": summary.sr, "osr": summary.osr, "ne": summary.ne, "spl": summary.spl,
                "summary": summary, "cpu": cpu, "report": report_path, "episodes": results,
            }))?
        );
    } else {
        println!(
            "\n{:<8} {:>7} {:>7} {:>7} {:>6} {:>7} {:>6}  {:<20} error",
            "episode", "success", "oracle", "NE m", "SPL", "actions", "cycles", "lost as"
        );
        for r in &results {
            println!(
                "{:<8} {:>7} {:>7} {:>7.2} {:>6.2} {:>7} {:>6}  {:<20} {}",
                r.episode_id,
                r.success,
                r.oracle_success,
                r.ne_m,
                r.spl,
                r.actions,
                r.outcome.cycles,
                r.failure.map(|f| f.name()).unwrap_or("-"),
                r.error.as_deref().unwrap_or("")
            );
        }
        println!(
            "\n{} episodes ({} errors{}), hops {hops}{}: SR {}  OSR {}  NE {} m  SPL {}  ({} VLM calls, {:.1} s)",
            summary.episodes,
            summary.errors,
            match summary.retried {
                0 => String::new(),
                n => format!(", {n} resumed after a service outage"),
            },
            match world.label() {
                l if l.is_empty() => String::new(),
                l => format!(", {l}"),
            },
            summary.sr_ci.show(true),
            summary.osr_ci.show(true),
            summary.ne_ci.show(false),
            summary.spl_ci.show(false),
            summary.vlm_calls,
            started.elapsed().as_secs_f64()
        );
        println!(
            "lost: {}",
            summary
                .failures
                .iter()
                .map(|(f, n)| format!("{} {n}", f.name()))
                .collect::<Vec<_>>()
                .join(", ")
        );
        print!("{}", cpu.text());
        println!("report: {}", report_path.display());
    }
    // An errored episode is a failure in every mean above, and the run is not a
    // clean measurement: say so in the exit status, so that scripts and sweeps notice.
    if summary.errors > 0 {
        anyhow::bail!(
            "{} of {} episodes ended in an error (counted as failures above; the causes are in {})",
            summary.errors,
            summary.episodes,
            report_path.display()
        );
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
    // A health check runs every few seconds: no telemetry, no exporter.
    if let Command::Health(args) = cli.command {
        return tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?
            .block_on(navi_cli::health::run(args));
    }
    // One runtime for the whole command: the OTLP exporter (NAVI_OTLP_ENDPOINT) needs
    // a Tokio runtime when it is built and for as long as it exports.
    let rt = runtime()?;
    let _runtime = rt.enter();
    let _telemetry = telemetry()?;
    match cli.command {
        Command::Health(_) => Ok(()),
        Command::Serve(a) => rt.block_on(navi_cli::missions::serve(a)),
        Command::Tenant { what } => rt.block_on(navi_cli::missions::tenant(what)),
        Command::Robot { what } => rt.block_on(navi_cli::missions::robot(what)),
        Command::Robots(op) => rt.block_on(navi_cli::missions::robots(op)),
        Command::Mission { what } => rt.block_on(navi_cli::missions::mission(what)),
        Command::Services { json } => print_services(json),
        Command::Conformance {
            environment,
            split,
            json,
        } => rt.block_on(conformance(&environment, &split, json)),
        Command::Sweep(args) => rt.block_on(navi_cli::sweep::sweep(args)),
        Command::Worker(args) => rt.block_on(navi_cli::sweep::worker(args)),
        Command::Report(args) => rt.block_on(navi_cli::sweep::report(args)),
        Command::Bench {
            what: Bench::Localnav { steps, json },
        } => {
            let report = rt
                .block_on(navi_eval::localnav::bench(steps))
                .context("localnav bench")?;
            print_report(&report, json)
        }
        Command::Eval {
            what:
                Eval::Localnav {
                    segments,
                    seed,
                    plain_surfaces,
                    collisions,
                    json,
                },
        } => {
            let report = rt
                .block_on(navi_eval::localnav::evaluate_segments(
                    segments,
                    seed,
                    plain_surfaces,
                    collisions == navi_cli::cli::Collisions::Stop,
                ))
                .context("localnav evaluation")?;
            print_report(&report, json)
        }
        Command::Eval {
            what: Eval::Place { pairs, seed, json },
        } => {
            let report = navi_eval::place::evaluate(pairs, seed).context("place evaluation")?;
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
            let report = rt
                .block_on(navi_eval::perception::bench(model_dir.as_deref(), iters))
                .context("perception bench")?;
            print_report(&report, json)
        }
        Command::Eval {
            what:
                Eval::Perception {
                    images,
                    seed,
                    model_dir,
                    plain_surfaces,
                    json,
                },
        } => {
            let report =
                navi_eval::perception::evaluate(model_dir.as_deref(), images, seed, plain_surfaces)
                    .context("perception evaluation")?;
            print_report(&report, json)
        }
        Command::Eval {
            what: Eval::Compare { a, b, json },
        } => {
            let read = |p: &std::path::Path| -> anyhow::Result<serde_json::Value> {
                let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
                anyhow::ensure!(bytes.len() <= 256 << 20, "{} is over 256 MiB", p.display());
                serde_json::from_slice(&bytes)
                    .with_context(|| format!("{} is not JSON", p.display()))
            };
            let report = navi_cli::compare::compare(&read(&a)?, &read(&b)?)?;
            print_report(&report, json)
        }
        Command::Eval {
            what:
                Eval::Backtrack {
                    episodes,
                    forward,
                    radius_m,
                    no_match_view,
                    world,
                    json,
                },
        } => {
            let report = rt
                .block_on(navi_cli::backtrack_eval::evaluate(
                    episodes,
                    forward,
                    radius_m,
                    &world,
                    !no_match_view,
                ))
                .context("backtracking evaluation")?;
            print_report(&report, json)
        }
        Command::Eval {
            what: Eval::Decompose { episodes, json },
        } => {
            let report = navi_eval::decompose_report(&episodes)
                .with_context(|| format!("decomposing {}", episodes.display()))?;
            print_report(&report, json)
        }
        Command::Demo { episodes, agent } => rt.block_on(run_episodes(RunArgs {
            dataset: None,
            split: None,
            remote: cluster::Remote::default(),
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
        } => rt.block_on(run_episodes(RunArgs {
            dataset: episodes,
            split,
            remote: cluster::Remote {
                environment,
                reasoning,
                localnav,
                place,
                perception,
            },
            episodes: limit,
            agent,
        })),
    }
}
