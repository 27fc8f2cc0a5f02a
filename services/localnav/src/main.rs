//! `navi-localnav`: serves navi.v1.LocalNav. Its evaluation and benchmark are
//! `navi eval localnav` and `navi bench localnav` (crate navi-eval).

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
    }
    Ok(())
}
