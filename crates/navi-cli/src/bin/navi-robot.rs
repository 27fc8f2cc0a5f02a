//! navi-robot: the reference robot client. Drives a body of an Environment server
//! (navi-sim or any adapter) over the orchestrator's robot link.

use clap::Parser;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "navi-robot",
    about = "Reference robot: an Environment body on the Navi robot link"
)]
struct Args {
    /// Orchestrator robot-link gRPC address.
    #[arg(
        long,
        env = "NAVI_ROBOT_ORCHESTRATOR",
        default_value = "http://127.0.0.1:50070"
    )]
    orchestrator: String,
    /// Robot id (from `navi robot register`).
    #[arg(long, env = "NAVI_ROBOT_ID")]
    robot_id: String,
    /// Robot credential (from `navi robot register`).
    #[arg(long, env = "NAVI_ROBOT_CREDENTIAL", hide_env_values = true)]
    credential: String,
    /// Environment gRPC address (navi-sim).
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    environment: String,
    #[arg(long, default_value = "val_unseen")]
    split: String,
    #[arg(long, default_value = "0")]
    episode: String,
    /// Delay added before each action, milliseconds.
    #[arg(long, default_value_t = 0)]
    delay_ms: u64,
    /// Drop the frame of every n-th action (0: never).
    #[arg(long, default_value_t = 0)]
    drop_every: u32,
    /// Drop the link after this many actions (repeatable).
    #[arg(long)]
    disconnect_after: Vec<u64>,
    /// Wait before reconnecting, milliseconds.
    #[arg(long, default_value_t = 500)]
    reconnect_delay_ms: u64,
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let src = navi_service::EnvSource::from_process()?;
    let global = navi_service::GlobalConfig::from_source(&src)?;
    let _guard = navi_service::telemetry::init(&global, "navi-robot")?;
    let opts = navi_missions::robot::RobotOptions {
        orchestrator: a.orchestrator,
        robot_id: a.robot_id,
        credential: a.credential,
        environment: a.environment,
        split: a.split,
        episode_id: a.episode,
        delay: Duration::from_millis(a.delay_ms),
        drop_every: a.drop_every,
        disconnect_after: a.disconnect_after,
        reconnect_delay: Duration::from_millis(a.reconnect_delay_ms),
        ..Default::default()
    };
    let (tx, _rx) = tokio::sync::watch::channel(Default::default());
    navi_missions::robot::run_robot(opts, tx, navi_service::shutdown_signal()).await
}
