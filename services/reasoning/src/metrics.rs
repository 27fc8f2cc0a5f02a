//! The reasoning service's Prometheus families, per backbone: VLM calls (by prompt and
//! cache hit), tokens, cost, call latency and the time spent waiting on rate limits.
//! Backbone labels come from the configured registry, prompt labels from the fixed
//! prompt set, so the label sets are bounded.

use navi_domain::CallCost;
use navi_service::metrics::{latency_family, register};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::histogram::Histogram;
use std::sync::OnceLock;
use std::sync::atomic::AtomicU64;
use std::time::Duration;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct CallLabels {
    pub backbone: String,
    pub prompt: String,
    pub cache: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct TokenLabels {
    pub backbone: String,
    pub kind: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct BackboneLabel {
    pub backbone: String,
}

pub struct ReasoningMetrics {
    calls: Family<CallLabels, Counter>,
    tokens: Family<TokenLabels, Counter>,
    cost: Family<BackboneLabel, Counter<f64, AtomicU64>>,
    latency: Family<BackboneLabel, Histogram, fn() -> Histogram>,
    rate_wait: Family<BackboneLabel, Counter<f64, AtomicU64>>,
}

fn metrics() -> &'static ReasoningMetrics {
    static M: OnceLock<ReasoningMetrics> = OnceLock::new();
    M.get_or_init(|| {
        let m = ReasoningMetrics {
            calls: Family::default(),
            tokens: Family::default(),
            cost: Family::default(),
            latency: latency_family(),
            rate_wait: Family::default(),
        };
        register(
            "navi_vlm_calls",
            "reasoning calls answered, by backbone, prompt and cache (hit or miss)",
            m.calls.clone(),
        );
        register(
            "navi_vlm_tokens",
            "tokens billed, by backbone and kind (input, output)",
            m.tokens.clone(),
        );
        register(
            "navi_vlm_cost_usd",
            "cost of the calls at the configured prices, by backbone",
            m.cost.clone(),
        );
        register(
            "navi_vlm_call_duration_seconds",
            "reasoning call latency (retries and repairs included), by backbone",
            m.latency.clone(),
        );
        register(
            "navi_vlm_rate_limit_wait_seconds",
            "time calls waited on the client-side limiter and on 429 / Retry-After, by backbone",
            m.rate_wait.clone(),
        );
        m
    })
}

/// Records an answered call.
pub fn call(c: &CallCost) {
    let m = metrics();
    m.calls
        .get_or_create(&CallLabels {
            backbone: c.backbone.clone(),
            prompt: c.prompt_version.clone(),
            cache: if c.cache_hit { "hit" } else { "miss" },
        })
        .inc();
    if !c.cache_hit {
        for (kind, n) in [("input", c.input_tokens), ("output", c.output_tokens)] {
            m.tokens
                .get_or_create(&TokenLabels {
                    backbone: c.backbone.clone(),
                    kind,
                })
                .inc_by(u64::from(n));
        }
        m.cost
            .get_or_create(&BackboneLabel {
                backbone: c.backbone.clone(),
            })
            .inc_by(c.cost_usd.max(0.0));
    }
    m.latency
        .get_or_create(&BackboneLabel {
            backbone: c.backbone.clone(),
        })
        .observe(f64::from(c.latency_ms) / 1000.0);
}

/// Records time a call of `backbone` spent waiting on a rate limit.
pub fn rate_limit_wait(backbone: &str, waited: Duration) {
    if waited.is_zero() {
        return;
    }
    metrics()
        .rate_wait
        .get_or_create(&BackboneLabel {
            backbone: backbone.to_string(),
        })
        .inc_by(waited.as_secs_f64());
}

/// Records the call and converts it for the reply.
pub fn observed(c: CallCost) -> navi_proto::v1::CallInfo {
    call(&c);
    c.into()
}
