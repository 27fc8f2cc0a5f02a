//! Prometheus metrics. One registry per process ([`global`]); the runner records rate,
//! latency and errors of every gRPC request in it, services register their own
//! families with [`register`], and [`serve`] answers `GET /metrics` in the text
//! exposition format on `NAVI_<S>_METRICS_LISTEN` (off unless set).
//!
//! Label sets are bounded: an RPC label is the request path only for the first
//! [`MAX_RPC_LABELS`] distinct paths, later ones are counted under `other`, so a
//! client sending made-up paths cannot grow the registry.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::{Metric, Registry};
use std::collections::HashSet;
use std::net::SocketAddr;
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

/// Distinct RPC paths that get their own label.
pub const MAX_RPC_LABELS: usize = 256;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RpcLabels {
    pub rpc: String,
    pub code: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RpcPath {
    pub rpc: String,
}

pub type HistogramFamily<L> = Family<L, Histogram, fn() -> Histogram>;

/// A histogram family with buckets from 1 ms to about 65 s.
pub fn latency_family<L>() -> HistogramFamily<L>
where
    L: Clone + std::hash::Hash + Eq + EncodeLabelSet + std::fmt::Debug + Send + Sync + 'static,
{
    fn make() -> Histogram {
        Histogram::new(exponential_buckets(0.001, 2.0, 17))
    }
    Family::new_with_constructor(make as fn() -> Histogram)
}

impl Default for Metrics {
    fn default() -> Self {
        Metrics::new()
    }
}

pub struct Metrics {
    registry: Mutex<Registry>,
    rpc_requests: Family<RpcLabels, Counter>,
    rpc_seconds: HistogramFamily<RpcPath>,
    rpc_paths: Mutex<HashSet<String>>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The process's registry, with the per-RPC families already in it.
pub fn global() -> &'static Metrics {
    static GLOBAL: OnceLock<Metrics> = OnceLock::new();
    GLOBAL.get_or_init(Metrics::new)
}

/// Adds a metric to the process registry. Call it once per metric (keep the metric
/// in a `OnceLock`): a second registration under the same name would be exported twice.
pub fn register(name: &str, help: &str, metric: impl Metric) {
    lock(&global().registry).register(name, help, metric);
}

/// Registers and returns a labelled counter family (keep it in a `OnceLock`).
pub fn counter_family<L>(name: &str, help: &str) -> Family<L, Counter>
where
    L: Clone + std::hash::Hash + Eq + EncodeLabelSet + std::fmt::Debug + Send + Sync + 'static,
{
    let f = Family::<L, Counter>::default();
    register(name, help, f.clone());
    f
}

/// Registers and returns a labelled latency histogram family (seconds).
pub fn histogram_family<L>(name: &str, help: &str) -> HistogramFamily<L>
where
    L: Clone + std::hash::Hash + Eq + EncodeLabelSet + std::fmt::Debug + Send + Sync + 'static,
{
    let f = latency_family::<L>();
    register(name, help, f.clone());
    f
}

impl Metrics {
    /// A registry with the per-RPC families (services use [`global`]).
    pub fn new() -> Metrics {
        let mut registry = Registry::default();
        let rpc_requests = Family::<RpcLabels, Counter>::default();
        registry.register(
            "navi_rpc_requests",
            "gRPC requests served, by method and status code",
            rpc_requests.clone(),
        );
        let rpc_seconds = latency_family::<RpcPath>();
        registry.register(
            "navi_rpc_duration_seconds",
            "gRPC request latency until the response head (whole call for unary methods)",
            rpc_seconds.clone(),
        );
        Metrics {
            registry: Mutex::new(registry),
            rpc_requests,
            rpc_seconds,
            rpc_paths: Mutex::new(HashSet::new()),
        }
    }

    fn rpc_label(&self, path: &str) -> String {
        let mut seen = lock(&self.rpc_paths);
        if seen.contains(path) {
            return path.to_string();
        }
        if seen.len() < MAX_RPC_LABELS {
            seen.insert(path.to_string());
            return path.to_string();
        }
        "other".to_string()
    }

    /// Records one served request.
    pub fn rpc(&self, path: &str, code: tonic::Code, elapsed: Duration) {
        let rpc = self.rpc_label(path);
        self.rpc_requests
            .get_or_create(&RpcLabels {
                rpc: rpc.clone(),
                code: format!("{code:?}"),
            })
            .inc();
        self.rpc_seconds
            .get_or_create(&RpcPath { rpc })
            .observe(elapsed.as_secs_f64());
    }

    /// The text exposition of every registered metric.
    pub fn encode(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &lock(&self.registry));
        out
    }
}

/// The gRPC status of a response head: `grpc-status` when the reply is trailers-only
/// (errors), OK otherwise (the status of a streamed reply comes later, in trailers).
pub fn status_of_head(headers: &http::HeaderMap, http_status: http::StatusCode) -> tonic::Code {
    if !http_status.is_success() {
        return tonic::Code::Unknown;
    }
    headers
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .and_then(|s| s.parse::<i32>().ok())
        .map_or(tonic::Code::Ok, tonic::Code::from_i32)
}

/// The axum handler of `GET /metrics` (for services that already serve HTTP).
pub async fn handler() -> impl axum::response::IntoResponse {
    (
        [(
            http::header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        global().encode(),
    )
}

/// Serves `GET /metrics` on `listener` until the task is dropped or aborted.
pub async fn serve(listener: tokio::net::TcpListener) -> std::io::Result<()> {
    let app = axum::Router::new().route("/metrics", axum::routing::get(handler));
    axum::serve(listener, app).await
}

/// Binds `addr` and serves the metrics on it in a background task; the handle stops it
/// when aborted. The bound address is returned (port 0 picks one).
pub async fn spawn(
    addr: SocketAddr,
) -> std::io::Result<(SocketAddr, tokio::task::JoinHandle<std::io::Result<()>>)> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let bound = listener.local_addr()?;
    tracing::info!(addr = %bound, "metrics on /metrics");
    Ok((bound, tokio::spawn(serve(listener))))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_rpc_is_counted_by_code_and_timed() {
        let m = Metrics::new();
        m.rpc(
            "/navi.v1.Test/Counted",
            tonic::Code::NotFound,
            Duration::from_millis(3),
        );
        m.rpc(
            "/navi.v1.Test/Counted",
            tonic::Code::Ok,
            Duration::from_millis(5),
        );
        let text = m.encode();
        assert!(
            text.contains(
                r#"navi_rpc_requests_total{rpc="/navi.v1.Test/Counted",code="NotFound"} 1"#
            ),
            "{text}"
        );
        assert!(
            text.contains(r#"navi_rpc_duration_seconds_count{rpc="/navi.v1.Test/Counted"} 2"#),
            "{text}"
        );
    }

    #[test]
    fn made_up_paths_beyond_the_bound_share_one_label() {
        let m = Metrics::new();
        for i in 0..(MAX_RPC_LABELS + 10) {
            m.rpc(
                &format!("/junk/{i}"),
                tonic::Code::Unimplemented,
                Duration::ZERO,
            );
        }
        assert!(lock(&m.rpc_paths).len() <= MAX_RPC_LABELS);
        assert!(m.encode().contains(r#"rpc="other""#));
    }

    #[test]
    fn a_trailers_only_error_head_carries_its_code() {
        let mut h = http::HeaderMap::new();
        assert_eq!(status_of_head(&h, http::StatusCode::OK), tonic::Code::Ok);
        h.insert("grpc-status", http::HeaderValue::from_static("5"));
        assert_eq!(
            status_of_head(&h, http::StatusCode::OK),
            tonic::Code::NotFound
        );
        assert_eq!(
            status_of_head(&h, http::StatusCode::BAD_GATEWAY),
            tonic::Code::Unknown
        );
    }
}
