//! `navi-reasoning`: reads NAVI_* configuration, starts telemetry and serves.

use anyhow::Context as _;
use navi_reasoning::ReasoningConfig;
use navi_service::{EnvSource, GlobalConfig};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let src = EnvSource::from_process()?;
    src.check_known()?;
    let global = GlobalConfig::from_source(&src)?;
    let _telemetry = navi_service::telemetry::init(&global, "navi-reasoning")?;
    let config = ReasoningConfig::from_source(&src, &|var| std::env::var(var).ok())?;
    let listener = navi_service::runner::bind(&config.server)
        .await
        .context("binding the reasoning listener")?;
    navi_reasoning::run(config, listener, navi_service::shutdown_signal()).await?;
    Ok(())
}
