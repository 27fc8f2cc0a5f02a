//! The gRPC runner every service uses: health (grpc.health.v1), reflection limited to
//! the services actually served, per-request timeout and concurrency limit, a server
//! span per request (child of the caller's trace), and graceful shutdown.
//!
//! Message size limits are set on each generated server with [`limit!`](crate::limit),
//! because tonic applies them per service.

use crate::config::ServerConfig;
use std::future::Future;
use std::task::{Context, Poll};
use tokio::net::TcpListener;
use tonic::service::Routes;
use tonic_health::ServingStatus;
use tracing::Instrument;

#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("reflection: {0}")]
    Reflection(String),
    #[error("grpc server: {0}")]
    Transport(#[from] tonic::transport::Error),
    #[error("bind {addr}: {source}")]
    Bind {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
}

/// Applies the configured message size limit to a generated tonic server.
#[macro_export]
macro_rules! limit {
    ($server:expr, $cfg:expr) => {
        $server
            .max_decoding_message_size($cfg.max_message_bytes)
            .max_encoding_message_size($cfg.max_message_bytes)
    };
}

/// HTTP/2 flow-control windows: large enough for a six-view scan in one round trip.
pub const STREAM_WINDOW_BYTES: u32 = 4 * 1024 * 1024;
pub const CONNECTION_WINDOW_BYTES: u32 = 16 * 1024 * 1024;

/// A client endpoint with the same transport settings as the servers.
pub fn endpoint(uri: &str) -> Result<tonic::transport::Endpoint, tonic::transport::Error> {
    Ok(tonic::transport::Endpoint::from_shared(uri.to_string())?
        .tcp_nodelay(true)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
        .connect_timeout(std::time::Duration::from_secs(10)))
}

/// Connects to `uri` with [`endpoint`]'s settings; calls carry the trace context.
pub async fn connect(uri: &str) -> Result<Channel, tonic::transport::Error> {
    Ok(Channel::new(endpoint(uri)?.connect().await?))
}

/// A channel that connects on first use (the server may still be starting).
pub fn connect_lazy(uri: &str) -> Result<Channel, tonic::transport::Error> {
    Ok(Channel::new(endpoint(uri)?.connect_lazy()))
}

/// A gRPC client channel whose every call is a `grpc.client` span and carries the
/// caller's trace context (W3C `traceparent`), so the server's span joins the trace.
#[derive(Clone, Debug)]
pub struct Channel {
    inner: tonic::transport::Channel,
}

impl Channel {
    pub fn new(inner: tonic::transport::Channel) -> Channel {
        Channel { inner }
    }
}

impl tower::Service<http::Request<tonic::body::Body>> for Channel {
    type Response = http::Response<tonic::body::Body>;
    type Error = tonic::transport::Error;
    type Future = tracing::instrument::Instrumented<tonic::transport::channel::ResponseFuture>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        tower::Service::poll_ready(&mut self.inner, cx)
    }

    fn call(&mut self, mut req: http::Request<tonic::body::Body>) -> Self::Future {
        let span = tracing::info_span!("grpc.client", rpc = %req.uri().path());
        crate::telemetry::inject_headers(&span, req.headers_mut());
        tower::Service::call(&mut self.inner, req).instrument(span)
    }
}

/// Binds the configured address (port 0 picks a free port).
pub async fn bind(cfg: &ServerConfig) -> Result<TcpListener, ServeError> {
    TcpListener::bind(cfg.listen)
        .await
        .map_err(|source| ServeError::Bind {
            addr: cfg.listen,
            source,
        })
}

/// Serves `routes` (plus health and reflection) on `listener` until `shutdown`
/// resolves, then drains in-flight requests.
pub async fn serve(
    cfg: &ServerConfig,
    routes: Routes,
    served: &[&'static str],
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), ServeError> {
    let (reporter, health) = tonic_health::server::health_reporter();
    for name in served {
        reporter
            .set_service_status(*name, ServingStatus::Serving)
            .await;
    }
    let mut reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(navi_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
        .with_service_name("grpc.health.v1.Health")
        .with_service_name("grpc.reflection.v1.ServerReflection");
    for name in served {
        reflection = reflection.with_service_name(*name);
    }
    let reflection = reflection
        .build_v1()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;
    let routes = routes.add_service(health).add_service(reflection);
    let addr = listener.local_addr().ok();
    let metrics = match cfg.metrics_listen {
        Some(a) => Some(
            crate::metrics::spawn(a)
                .await
                .map_err(|source| ServeError::Bind { addr: a, source })?
                .1,
        ),
        None => None,
    };
    tracing::info!(?addr, services = ?served, "serving");
    // Server::tcp_nodelay only applies to listeners tonic binds itself: set it on
    // every accepted socket here, or each small reply waits for a delayed ACK (~40 ms).
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let shutdown = async move {
        shutdown.await;
        for name in served {
            reporter
                .set_service_status(*name, ServingStatus::NotServing)
                .await;
        }
        tracing::info!(?addr, "shutting down");
    };
    let served = tonic::transport::Server::builder()
        // Frames are ~150 kB: without these, every step pays Nagle and window stalls.
        .tcp_nodelay(true)
        .initial_stream_window_size(Some(STREAM_WINDOW_BYTES))
        .initial_connection_window_size(Some(CONNECTION_WINDOW_BYTES))
        .timeout(cfg.request_timeout)
        .concurrency_limit_per_connection(cfg.concurrency_per_connection)
        .layer(TraceLayer)
        .add_routes(routes)
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await;
    if let Some(m) = metrics {
        m.abort();
    }
    served?;
    Ok(())
}

/// Resolves on SIGTERM or SIGINT.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        // If the handler cannot be installed, wait forever on this branch.
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

#[derive(Clone, Copy)]
struct TraceLayer;

impl<S> tower::Layer<S> for TraceLayer {
    type Service = TraceService<S>;
    fn layer(&self, inner: S) -> Self::Service {
        TraceService { inner }
    }
}

#[derive(Clone)]
struct TraceService<S> {
    inner: S,
}

impl<S, B, R> tower::Service<http::Request<B>> for TraceService<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = std::pin::Pin<Box<dyn Future<Output = Result<S::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let path = req.uri().path().to_string();
        let span = crate::telemetry::server_span(req.headers(), &path);
        let fut = {
            let _entered = span.enter();
            self.inner.call(req)
        };
        let started = std::time::Instant::now();
        Box::pin(
            async move {
                let out = fut.await;
                let code = match &out {
                    Ok(r) => crate::metrics::status_of_head(r.headers(), r.status()),
                    Err(_) => tonic::Code::Internal,
                };
                crate::metrics::global().rpc(&path, code, started.elapsed());
                out
            }
            .instrument(span),
        )
    }
}
