//! Fleet missions for the orchestrator: operators submit missions to robots over REST
//! (axum, SSE, OpenAPI, RFC 9457 problems) or gRPC (`navi.v1.Missions`); robots
//! connect outbound over `navi.v1.RobotLink`; the dispatcher runs one mission per
//! robot with the Navi-Agent loop on a [`body::RobotBody`]. Postgres is the truth
//! (tenants, hashed keys and robot credentials, missions, events, graphs, audit).
//!
//! It must never give the agent anything but RGB frames and the robot's factsheet, and
//! never let one tenant see, count or touch another tenant's robots or missions.

pub mod api;
pub mod auth;
pub mod body;
pub mod dispatch;
pub mod errors;
pub mod grpc;
pub mod link;
pub mod openapi;
pub mod rest;
pub mod robot;
pub mod store;

pub use errors::MissionsError;

use navi_orchestrator::Services;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;

#[derive(Debug, Clone)]
pub struct MissionsConfig {
    pub link: link::LinkConfig,
    pub body: body::BodyConfig,
    /// Requests per second per API key (token bucket), and its burst.
    pub rate_per_s: f64,
    pub rate_burst: u32,
    pub max_message_bytes: usize,
}

impl Default for MissionsConfig {
    fn default() -> Self {
        MissionsConfig {
            link: link::LinkConfig::default(),
            body: body::BodyConfig::default(),
            rate_per_s: 50.0,
            rate_burst: 100,
            max_message_bytes: 8 * 1024 * 1024,
        }
    }
}

impl MissionsConfig {
    /// Sets the grace period of both the link and the body.
    pub fn with_grace(mut self, grace: Duration) -> Self {
        self.link.grace = grace;
        self.body.grace = grace;
        self
    }
}

/// Serves the missions API until `shutdown`: gRPC (Missions + RobotLink) on
/// `grpc`, REST on `http`, and the dispatcher. Missions a previous process left
/// active are queued again first.
pub async fn run(
    cfg: MissionsConfig,
    pool: sqlx::PgPool,
    services: Services,
    grpc: TcpListener,
    http: TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    navi_store::migrate(&pool).await?;
    let store = store::MissionStore::new(pool);
    let requeued = store.requeue_interrupted().await?;
    if !requeued.is_empty() {
        tracing::info!(
            missions = requeued.len(),
            "interrupted missions queued again"
        );
    }
    let hub = link::Hub::new(store.clone(), cfg.link.clone());
    let dispatcher =
        dispatch::Dispatcher::new(store.clone(), hub.clone(), services, cfg.body.clone());
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let api = Arc::new(api::Api {
        store: store.clone(),
        auth: auth::Authenticator::new(store.clone(), cfg.rate_per_s, cfg.rate_burst),
        hub: hub.clone(),
        dispatcher: dispatcher.clone(),
        stopping: stop_rx.clone(),
    });
    let stopped = move || {
        let mut rx = stop_rx.clone();
        async move {
            let _ = rx.wait_for(|v| *v).await;
        }
    };
    let d = tokio::spawn(dispatcher.clone().run(stopped()));
    let router = rest::router(api.clone());
    let h = tokio::spawn({
        let s = stopped();
        async move { axum::serve(http, router).with_graceful_shutdown(s).await }
    });
    let mut server = navi_service::ServerConfig::ephemeral();
    server.max_message_bytes = cfg.max_message_bytes;
    // Streams (robot links, watches) live long: the per-request timeout is for unary calls.
    server.request_timeout = Duration::from_secs(24 * 3600);
    let routes = tonic::service::Routes::new(navi_service::limit!(
        v1::missions_server::MissionsServer::new(grpc::MissionsService { api: api.clone() }),
        server
    ))
    .add_service(navi_service::limit!(
        v1::robot_link_server::RobotLinkServer::new(link::LinkService { hub: hub.clone() }),
        server
    ));
    let g = tokio::spawn({
        let s = stopped();
        async move {
            navi_service::serve(
                &server,
                routes,
                &["navi.v1.Missions", "navi.v1.RobotLink"],
                grpc,
                s,
            )
            .await
        }
    });
    shutdown.await;
    // Missions first (so that they do not see the links go), then the links, so that
    // the gRPC server's graceful shutdown is not held by robot streams.
    let _ = stop_tx.send(true);
    let _ = d.await;
    hub.close_all();
    h.await??;
    g.await??;
    Ok(())
}

use navi_proto::v1;
