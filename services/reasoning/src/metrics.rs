//! The reasoning service's Prometheus families, per backbone: VLM calls (by prompt and
//! cache hit), tokens, cost, call latency, the time spent waiting on rate limits, and
//! what bad replies cost: extra rounds by cause (repair, larger budget) with their
//! tokens counted apart, and failed calls by stable error code.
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

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RoundLabels {
    pub backbone: String,
    pub prompt: String,
    /// `repair` (the reply was sent back with what to fix) or `larger_budget` (the
    /// request again after `finish_reason: length`).
    pub cause: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct FailureLabels {
    pub backbone: String,
    pub prompt: String,
    pub code: &'static str,
}

pub struct ReasoningMetrics {
    extra_rounds: Family<RoundLabels, Counter>,
    extra_tokens: Family<TokenLabels, Counter>,
    failures: Family<FailureLabels, Counter>,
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
            extra_rounds: Family::default(),
            extra_tokens: Family::default(),
            failures: Family::default(),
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
            "tokens billed (failed calls included), by backbone and kind (input, output, cached_input: input served from the provider's prompt cache)",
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
        register(
            "navi_vlm_extra_rounds",
            "requests beyond the first of a call caused by its reply, by backbone, prompt and cause (repair, larger_budget)",
            m.extra_rounds.clone(),
        );
        register(
            "navi_vlm_extra_round_tokens",
            "tokens billed for those extra rounds (also in navi_vlm_tokens), by backbone and kind (input, output, cached_input)",
            m.extra_tokens.clone(),
        );
        register(
            "navi_vlm_failures",
            "calls that failed, by backbone, prompt and stable error code",
            m.failures.clone(),
        );
        m
    })
}

/// Records an extra round of a call and its tokens.
pub fn extra_round(backbone: &str, prompt: &str, cause: &'static str, usage: TokenUse) {
    let m = metrics();
    m.extra_rounds
        .get_or_create(&RoundLabels {
            backbone: backbone.to_string(),
            prompt: prompt.to_string(),
            cause,
        })
        .inc();
    for (kind, n) in [
        ("input", usage.input),
        ("output", usage.output),
        ("cached_input", usage.cached_input),
    ] {
        m.extra_tokens
            .get_or_create(&TokenLabels {
                backbone: backbone.to_string(),
                kind,
            })
            .inc_by(u64::from(n));
    }
}

/// Input tokens the provider reports as served from its prompt cache.
pub fn cached_input_tokens(backbone: &str, n: u32) {
    if n == 0 {
        return;
    }
    metrics()
        .tokens
        .get_or_create(&TokenLabels {
            backbone: backbone.to_string(),
            kind: "cached_input",
        })
        .inc_by(u64::from(n));
}

/// Records a failed call by its stable code, with the tokens and cost it was billed.
pub fn failed_call(c: &CallCost, code: &'static str) {
    let m = metrics();
    m.failures
        .get_or_create(&FailureLabels {
            backbone: c.backbone.clone(),
            prompt: c.prompt_version.clone(),
            code,
        })
        .inc();
    billed(m, c);
}

fn billed(m: &ReasoningMetrics, c: &CallCost) {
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

/// Tokens of one request.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TokenUse {
    pub input: u32,
    pub output: u32,
    pub cached_input: u32,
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
        billed(m, c);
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
