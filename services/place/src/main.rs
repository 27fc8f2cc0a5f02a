//! `navi-place`: serve the Place service (config from NAVI_PLACE_* and NAVI_REDIS_URL).

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let src = navi_service::EnvSource::from_process()?;
    src.check_known()?;
    let global = navi_service::GlobalConfig::from_source(&src)?;
    let cfg = navi_place::PlaceConfig::from_source(&src)?;
    let _guard = navi_service::telemetry::init(&global, "navi-place")?;
    let listener = navi_service::runner::bind(&cfg.server).await?;
    navi_place::run(cfg, listener, navi_service::shutdown_signal()).await?;
    Ok(())
}
