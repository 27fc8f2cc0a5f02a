//! `navi-perception`: serve the Perception service (config from NAVI_PERCEPTION_*).

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "navi-perception", version, about = "Navi perception service")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve Detect, FloorMask and SceneLabels over gRPC (config from NAVI_PERCEPTION_*).
    Serve,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve => {
            let src = navi_service::EnvSource::from_process()?;
            src.check_known()?;
            let global = navi_service::GlobalConfig::from_source(&src)?;
            let cfg = navi_perception::PerceptionConfig::from_source(&src)?;
            let _guard = navi_service::telemetry::init(&global, "navi-perception")?;
            let listener = navi_service::runner::bind(&cfg.server).await?;
            navi_perception::run(cfg, listener, navi_service::shutdown_signal()).await?;
        }
    }
    Ok(())
}
