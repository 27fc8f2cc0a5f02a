//! `navi-localnav`: serves navi.v1.LocalNav, or evaluates and benchmarks it.

use anyhow::Context;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "navi-localnav",
    version,
    about = "Local navigation service of Navi (KLT tracking + local policy)"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Serve navi.v1.LocalNav (the default).
    Serve,
    /// Run segments in the built-in simulator through the real service and report
    /// arrival rate, distance gap and lateral error (JSON).
    Evaluate {
        #[arg(long, default_value_t = 200)]
        segments: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// Per-step latency (track + policy + stream round trip) at 224x224 (JSON).
    Bench {
        #[arg(long, default_value_t = 2000)]
        steps: usize,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command.unwrap_or(Command::Serve) {
        Command::Serve => {
            let src = navi_service::EnvSource::from_process()?;
            src.check_known()?;
            let global = navi_service::GlobalConfig::from_source(&src)?;
            let cfg = navi_localnav::LocalNavConfig::from_source(&src)?;
            let _guard = navi_service::telemetry::init(&global, "navi-localnav")?;
            let listener = navi_service::runner::bind(&cfg.server).await?;
            navi_localnav::run(cfg, listener, navi_service::shutdown_signal()).await?;
        }
        Command::Evaluate { segments, seed } => {
            let report = navi_localnav::evaluate_segments(segments, seed)
                .await
                .context("evaluation")?;
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
        Command::Bench { steps } => {
            let report = navi_localnav::bench(steps).await.context("benchmark")?;
            println!("{}", serde_json::to_string_pretty(&report)?);
        }
    }
    Ok(())
}
