//! The VLM emulator: an HTTP server of the OpenAI chat-completions protocol that
//! answers the Navi prompts (recognised by the marker in the system message) with
//! navi-rules on the text it receives, with configurable latency, injected faults,
//! a rate limit and answer noise. It counts every upstream request it serves, so
//! tests can check that a cached re-run costs nothing.
//!
//! Reply styles ([`style`]) make it write its answers as real models do (fences,
//! reasoning blocks, capitals, strings for numbers, cuts at the output budget,
//! refusals, ...), chosen per model id (so per backbone) or per request (a model id
//! ending in `+<style>`). It honours `max_tokens`: a reply longer than the budget is
//! cut with `finish_reason: length`.
//!
//! It is a test double and a load generator, never a model: it must not pretend to
//! see the images (it only counts them).

pub mod style;

pub use style::{ReplyStyle, StyleSpec};

use crate::model::Signature;
use crate::prompts::{MARKER, Prompt};
use crate::rules::{self, Evidence, NoEvidence, ViewEvidence};
use axum::Router;
use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use navi_domain::{AssociationKind, EncodedImage, ImageEncoding, SubGoal, Verdict, View};
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use serde::Deserialize;
use serde_json::{Value, json};
use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::TcpListener;

/// A fault to inject into one response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    None,
    /// 429 with Retry-After.
    RateLimited,
    /// 500.
    ServerError,
    /// Holds the request for `timeout_hang_ms` before answering.
    Timeout,
    /// A 200 whose JSON body is cut in half.
    Truncated,
    /// A 200 whose message content is not valid JSON.
    Malformed,
}

impl std::str::FromStr for Fault {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.trim() {
            "ok" | "none" => Fault::None,
            "429" | "rate_limited" => Fault::RateLimited,
            "500" | "server_error" => Fault::ServerError,
            "timeout" => Fault::Timeout,
            "truncated" => Fault::Truncated,
            "malformed" => Fault::Malformed,
            other => return Err(format!("unknown fault {other:?}")),
        })
    }
}

/// Mean latencies per prompt, before scaling.
#[derive(Debug, Clone, PartialEq)]
pub struct Latencies {
    pub decompose: Duration,
    pub rank_views: Duration,
    pub refine_view: Duration,
    pub verify_progress: Duration,
    pub describe: Duration,
}

impl Default for Latencies {
    /// The paper's per-cycle figures: target selection 8.3 s (ranking 6.3 s plus
    /// refinement 2.0 s), anchor description 4.6 s, verification 3.7 s; decomposition
    /// (once per episode, not measured in the paper) 2.0 s.
    fn default() -> Self {
        Latencies {
            decompose: Duration::from_millis(2000),
            rank_views: Duration::from_millis(6300),
            refine_view: Duration::from_millis(2000),
            verify_progress: Duration::from_millis(3700),
            describe: Duration::from_millis(4600),
        }
    }
}

#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub model: String,
    pub latencies: Latencies,
    /// Multiplies every latency; 0 answers at once (tests), 1 is the paper's pace.
    pub latency_scale: f64,
    /// Each latency is drawn uniformly within +-jitter of its mean (fraction).
    pub latency_jitter: f64,
    pub rate_429: f64,
    pub rate_500: f64,
    pub rate_timeout: f64,
    pub rate_truncated: f64,
    pub rate_malformed: f64,
    pub retry_after_ms: u64,
    pub timeout_hang_ms: u64,
    /// 0 means unlimited; beyond it requests get 429.
    pub requests_per_min: u32,
    /// 0..1: the probability that an answer is degraded.
    pub noise: f64,
    pub seed: u64,
    pub max_body_bytes: usize,
    /// Faults applied to the first requests, in order, before the rates apply.
    pub script: Vec<Fault>,
    /// How answers are written when neither the model id nor `model_styles` says.
    pub reply_style: StyleSpec,
    /// Reply style per requested model id (one backbone per style in a sweep).
    pub model_styles: BTreeMap<String, StyleSpec>,
    /// Constrain the style by the request's `response_format` as providers do
    /// ([`ReplyStyle::under_format`]); off, the style is written whatever is asked.
    pub honour_response_format: bool,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        EmulatorConfig {
            model: crate::rules::emulator_model_id(),
            latencies: Latencies::default(),
            latency_scale: 0.0,
            latency_jitter: 0.2,
            rate_429: 0.0,
            rate_500: 0.0,
            rate_timeout: 0.0,
            rate_truncated: 0.0,
            rate_malformed: 0.0,
            retry_after_ms: 1000,
            timeout_hang_ms: 120_000,
            requests_per_min: 0,
            noise: 0.0,
            seed: 7,
            max_body_bytes: 32 * 1024 * 1024,
            script: Vec::new(),
            reply_style: StyleSpec::default(),
            model_styles: BTreeMap::new(),
            honour_response_format: false,
        }
    }
}

/// Counts of what the emulator served.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct EmulatorStats {
    pub requests: u64,
    pub chat_completions: u64,
    pub by_prompt: BTreeMap<String, u64>,
    pub faults: BTreeMap<String, u64>,
    /// Navi answers written, by reply style (`clean` on repair turns included).
    pub by_style: BTreeMap<String, u64>,
    /// Total simulated model latency slept, in ms: the VLM-latency floor of the
    /// calls answered (what an episode could not go below with free compute).
    pub latency_slept_ms: u64,
}

#[derive(Default)]
struct Counts {
    by_prompt: BTreeMap<String, u64>,
    faults: BTreeMap<String, u64>,
    by_style: BTreeMap<String, u64>,
}

struct Window {
    started: tokio::time::Instant,
    count: u32,
}

/// The emulator's shared state.
pub struct Emulator {
    cfg: EmulatorConfig,
    requests: AtomicU64,
    completions: AtomicU64,
    slept_ms: AtomicU64,
    counts: Mutex<Counts>,
    /// Requests per model id of the `rate_limited` style (at most 1,024 ids).
    per_model: Mutex<BTreeMap<String, u64>>,
    rng: Mutex<StdRng>,
    script: Mutex<VecDeque<Fault>>,
    window: Mutex<Window>,
    /// Perception for navi-rules' answers (none: direction-only answers).
    evidence: Arc<dyn Evidence>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    // A poisoned counter is still a counter.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Emulator {
    pub fn new(cfg: EmulatorConfig) -> Arc<Self> {
        Self::with_evidence(cfg, Arc::new(NoEvidence))
    }

    /// An emulator whose navi-rules answers use perception evidence on the images of
    /// each request.
    pub fn with_evidence(cfg: EmulatorConfig, evidence: Arc<dyn Evidence>) -> Arc<Self> {
        Arc::new(Emulator {
            evidence,
            rng: Mutex::new(StdRng::seed_from_u64(cfg.seed)),
            script: Mutex::new(cfg.script.iter().copied().collect()),
            window: Mutex::new(Window {
                started: tokio::time::Instant::now(),
                count: 0,
            }),
            requests: AtomicU64::new(0),
            completions: AtomicU64::new(0),
            slept_ms: AtomicU64::new(0),
            counts: Mutex::new(Counts::default()),
            per_model: Mutex::new(BTreeMap::new()),
            cfg,
        })
    }

    /// Queues faults for the next requests.
    pub fn push_script(&self, faults: &[Fault]) {
        lock(&self.script).extend(faults.iter().copied());
    }

    pub fn stats(&self) -> EmulatorStats {
        let c = lock(&self.counts);
        EmulatorStats {
            requests: self.requests.load(Ordering::SeqCst),
            chat_completions: self.completions.load(Ordering::SeqCst),
            by_prompt: c.by_prompt.clone(),
            faults: c.faults.clone(),
            by_style: c.by_style.clone(),
            latency_slept_ms: self.slept_ms.load(Ordering::SeqCst),
        }
    }

    fn next_fault(&self) -> Fault {
        if let Some(f) = lock(&self.script).pop_front() {
            return f;
        }
        let c = &self.cfg;
        let x: f64 = lock(&self.rng).random();
        let mut acc = 0.0;
        for (rate, fault) in [
            (c.rate_429, Fault::RateLimited),
            (c.rate_500, Fault::ServerError),
            (c.rate_timeout, Fault::Timeout),
            (c.rate_truncated, Fault::Truncated),
            (c.rate_malformed, Fault::Malformed),
        ] {
            acc += rate.max(0.0);
            if x < acc {
                return fault;
            }
        }
        Fault::None
    }

    /// Whether this request of `model` is one of the every-other ones refused by
    /// the `rate_limited` style.
    fn limited(&self, model: &str) -> bool {
        let mut seen = lock(&self.per_model);
        if seen.len() >= 1024 && !seen.contains_key(model) {
            seen.clear();
        }
        let n = seen.entry(model.to_string()).or_default();
        *n += 1;
        *n % 2 == 1
    }

    fn over_rate(&self) -> bool {
        if self.cfg.requests_per_min == 0 {
            return false;
        }
        let mut w = lock(&self.window);
        let now = tokio::time::Instant::now();
        if now.duration_since(w.started) >= Duration::from_secs(60) {
            w.started = now;
            w.count = 0;
        }
        w.count += 1;
        w.count > self.cfg.requests_per_min
    }

    fn latency(&self, prompt: Option<Prompt>) -> Duration {
        let l = &self.cfg.latencies;
        let mean = match prompt {
            Some(Prompt::Decompose) => l.decompose,
            Some(Prompt::RankViews) => l.rank_views,
            Some(Prompt::RefineView) => l.refine_view,
            Some(Prompt::VerifyProgress) => l.verify_progress,
            Some(Prompt::Describe) => l.describe,
            None => Duration::ZERO,
        };
        let scale = self.cfg.latency_scale.max(0.0);
        if scale == 0.0 || mean.is_zero() {
            return Duration::ZERO;
        }
        let j = self.cfg.latency_jitter.clamp(0.0, 1.0);
        let f: f64 = lock(&self.rng).random_range((1.0 - j)..=(1.0 + j));
        mean.mul_f64(scale * f)
    }

    fn noisy(&self) -> bool {
        self.cfg.noise > 0.0 && lock(&self.rng).random::<f64>() < self.cfg.noise
    }

    fn count(&self, prompt: &str, fault: Fault) {
        let mut c = lock(&self.counts);
        *c.by_prompt.entry(prompt.to_string()).or_default() += 1;
        if fault != Fault::None {
            *c.faults
                .entry(format!("{fault:?}").to_lowercase())
                .or_default() += 1;
        }
    }
}

/// The emulator's routes.
pub fn router(state: Arc<Emulator>) -> Router {
    let limit = state.cfg.max_body_bytes;
    Router::new()
        .route("/v1/chat/completions", post(chat_completions))
        .route("/v1/models", get(models))
        .route("/stats", get(stats))
        .route("/healthz", get(|| async { "ok" }))
        .route("/metrics", get(navi_service::metrics::handler))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state)
}

/// Serves the emulator on `listener` until `shutdown` resolves.
pub async fn serve(
    state: Arc<Emulator>,
    listener: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await
}

fn error(status: StatusCode, kind: &str, message: &str) -> Response {
    (
        status,
        axum::Json(json!({"error": {"message": message, "type": kind, "code": null}})),
    )
        .into_response()
}

fn too_many(retry_after_ms: u64) -> Response {
    let mut r = error(
        StatusCode::TOO_MANY_REQUESTS,
        "rate_limit_exceeded",
        "rate limit reached (emulated)",
    );
    let h = r.headers_mut();
    if let Ok(v) = HeaderValue::from_str(&retry_after_ms.to_string()) {
        h.insert("retry-after-ms", v);
    }
    if let Ok(v) = HeaderValue::from_str(&retry_after_ms.div_ceil(1000).to_string()) {
        h.insert(header::RETRY_AFTER, v);
    }
    r
}

async fn models(State(s): State<Arc<Emulator>>) -> Response {
    s.requests.fetch_add(1, Ordering::SeqCst);
    let stats = s.stats();
    axum::Json(json!({
        "object": "list",
        "data": [{"id": s.cfg.model, "object": "model", "created": 0, "owned_by": "navi"}],
        "navi_stats": stats,
    }))
    .into_response()
}

async fn stats(State(s): State<Arc<Emulator>>) -> Response {
    axum::Json(s.stats()).into_response()
}

#[derive(Deserialize)]
struct ChatRequest {
    #[serde(default)]
    model: String,
    messages: Vec<Value>,
    #[serde(default)]
    stream: bool,
    #[serde(default)]
    max_tokens: Option<u32>,
    #[serde(default)]
    max_completion_tokens: Option<u32>,
    #[serde(default)]
    response_format: Option<Value>,
}

impl Emulator {
    /// The style for a request's model id: a `+<style>` suffix, then
    /// `model_styles`, then the default.
    fn style_for(&self, model: &str) -> Result<StyleSpec, String> {
        if let Some((_, suffix)) = model.rsplit_once('+') {
            return suffix.parse();
        }
        Ok(self
            .cfg
            .model_styles
            .get(model)
            .cloned()
            .unwrap_or_else(|| self.cfg.reply_style.clone()))
    }
}

/// Cuts `text` to about `tokens` tokens (4 characters each).
fn cut_to(text: &str, tokens: usize) -> String {
    let mut cut = (tokens * 4).min(text.len());
    while !text.is_char_boundary(cut) {
        cut -= 1;
    }
    text[..cut].to_string()
}

fn tokens_of(text: &str) -> usize {
    text.len().div_ceil(4)
}

/// The text of a message's content (a string or a list of parts).
fn text_of(content: &Value) -> String {
    match content {
        Value::String(s) => s.clone(),
        Value::Array(parts) => parts
            .iter()
            .filter_map(|p| p.get("text").and_then(Value::as_str))
            .collect::<Vec<_>>()
            .join("\n"),
        _ => String::new(),
    }
}

fn images_in(content: &Value) -> usize {
    match content {
        Value::Array(parts) => parts
            .iter()
            .filter(|p| p.get("type").and_then(Value::as_str) == Some("image_url"))
            .count(),
        _ => 0,
    }
}

fn input_of(user_text: &str) -> Option<Value> {
    let a = user_text.find("<input>")? + "<input>".len();
    let b = user_text[a..].find("</input>")? + a;
    serde_json::from_str(user_text[a..b].trim()).ok()
}

async fn chat_completions(State(s): State<Arc<Emulator>>, body: Bytes) -> Response {
    s.requests.fetch_add(1, Ordering::SeqCst);
    s.completions.fetch_add(1, Ordering::SeqCst);
    // bodies carry base64 images (up to the body limit): parse off the runtime
    let parsed = tokio::task::spawn_blocking(move || {
        navi_service::cpu::metered("emulator.parse", || {
            serde_json::from_slice::<ChatRequest>(&body)
        })
    })
    .await
    .map_err(|e| e.to_string());
    let req: ChatRequest = match parsed {
        Ok(Ok(r)) => r,
        Err(e) => {
            return error(
                StatusCode::INTERNAL_SERVER_ERROR,
                "server_error",
                &format!("parser task failed: {e}"),
            );
        }
        Ok(Err(e)) => {
            return error(
                StatusCode::BAD_REQUEST,
                "invalid_request_error",
                &format!("invalid request body: {e}"),
            );
        }
    };
    if req.stream {
        return error(
            StatusCode::BAD_REQUEST,
            "invalid_request_error",
            "streaming is not supported by the emulator",
        );
    }
    let spec = match s.style_for(&req.model) {
        Ok(spec) => spec,
        Err(e) => return error(StatusCode::BAD_REQUEST, "invalid_request_error", &e),
    };
    let role = |m: &Value, r: &str| m.get("role").and_then(Value::as_str) == Some(r);
    // a conversation that already holds an answer is a repair turn
    let repair_turn = req.messages.iter().any(|m| role(m, "assistant"));
    let style = if repair_turn && !spec.persistent {
        ReplyStyle::Clean
    } else {
        spec.style
    };
    let style = match s.cfg.honour_response_format {
        true => style.under_format(
            req.response_format
                .as_ref()
                .and_then(|f| f.get("type"))
                .and_then(Value::as_str),
        ),
        false => style,
    };
    let max_tokens = req
        .max_completion_tokens
        .or(req.max_tokens)
        .unwrap_or(u32::MAX);
    let system = req
        .messages
        .iter()
        .filter(|m| role(m, "system") || role(m, "developer"))
        .map(|m| text_of(m.get("content").unwrap_or(&Value::Null)))
        .collect::<Vec<_>>()
        .join("\n");
    let first_user = req
        .messages
        .iter()
        .find(|m| role(m, "user"))
        .and_then(|m| m.get("content"))
        .cloned()
        .unwrap_or(Value::Null);
    let prompt = Prompt::detect(&system);
    // A style meant for one prompt leaves the others clean.
    let style = match &spec.only {
        Some(p)
            if !prompt
                .map(Prompt::version)
                .unwrap_or("")
                .starts_with(p.as_str()) =>
        {
            ReplyStyle::Clean
        }
        _ => style,
    };
    let fault = if s.over_rate() || (spec.style == ReplyStyle::RateLimited && s.limited(&req.model))
    {
        Fault::RateLimited
    } else {
        s.next_fault()
    };
    s.count(prompt.map(Prompt::version).unwrap_or("other"), fault);
    match fault {
        Fault::RateLimited => return too_many(s.cfg.retry_after_ms),
        Fault::ServerError => {
            return error(
                StatusCode::INTERNAL_SERVER_ERROR,
                "server_error",
                "internal error (emulated)",
            );
        }
        Fault::Timeout => tokio::time::sleep(Duration::from_millis(s.cfg.timeout_hang_ms)).await,
        Fault::None | Fault::Truncated | Fault::Malformed => {}
    }
    let delay = s.latency(prompt);
    if !delay.is_zero() {
        tokio::time::sleep(delay).await;
        s.slept_ms.fetch_add(
            u64::try_from(delay.as_millis()).unwrap_or(u64::MAX),
            Ordering::SeqCst,
        );
    }
    let user_text = text_of(&first_user);
    let written = match (fault, prompt) {
        (Fault::Malformed, Some(_)) => style::Written {
            content: json!("{\"answer\": [unterminated"),
            refusal: None,
            reasoning: None,
        },
        (_, Some(p)) => match input_of(&user_text) {
            Some(input) => {
                let views = views_of(&first_user);
                let a = answer(&s, p, &input, &views).await;
                let list_key = match p {
                    Prompt::Decompose => Some("sub_goals"),
                    Prompt::RankViews => Some("ranked"),
                    _ => None,
                };
                *lock(&s.counts)
                    .by_style
                    .entry(style.name().to_string())
                    .or_default() += 1;
                style::write(style, &a, list_key, max_tokens)
            }
            None => style::Written {
                content: json!("{\"error\": \"no <input> block in the user message\"}"),
                refusal: None,
                reasoning: None,
            },
        },
        (_, None) => style::Written {
            content: json!(format!(
                "navi-vlm-emulator answers Navi prompts only (no `{}` marker found).",
                MARKER.trim()
            )),
            refusal: None,
            reasoning: None,
        },
    };
    // the output budget: reasoning first, then the content
    let budget = max_tokens as usize;
    let mut finish = "stop";
    let mut reasoning = written.reasoning;
    let mut content = written.content;
    let reasoning_tokens = reasoning.as_deref().map(tokens_of).unwrap_or(0);
    if reasoning_tokens >= budget {
        reasoning = reasoning.map(|r| cut_to(&r, budget));
        content = Value::Null;
        finish = "length";
    } else if let Value::String(text) = &content {
        let left = budget - reasoning_tokens;
        if tokens_of(text) > left {
            content = json!(cut_to(text, left));
            finish = "length";
        }
    }
    let content_tokens = match &content {
        Value::String(t) => tokens_of(t),
        Value::Null => 0,
        other => tokens_of(&text_of(other)),
    };
    let completion_tokens = content_tokens + reasoning.as_deref().map(tokens_of).unwrap_or(0) + 1;
    // every message is billed; a repair turn repeats the prefix (system and first
    // user message) byte for byte, which is what a provider's prompt cache serves
    let all_text: usize = req
        .messages
        .iter()
        .map(|m| text_of(m.get("content").unwrap_or(&Value::Null)).len())
        .sum();
    let all_images: usize = req
        .messages
        .iter()
        .map(|m| images_in(m.get("content").unwrap_or(&Value::Null)))
        .sum();
    let prompt_tokens = all_text / 4 + 85 * all_images + 8;
    let prefix_tokens = (system.len() + user_text.len()) / 4 + 85 * images_in(&first_user);
    let cached_tokens = if repair_turn { prefix_tokens } else { 0 };
    let mut message = json!({"role": "assistant", "content": content});
    if let Value::Object(m) = &mut message {
        if let Some(r) = written.refusal {
            m.insert("refusal".into(), json!(r));
        }
        if let Some(r) = reasoning {
            m.insert("reasoning_content".into(), json!(r));
        }
    }
    let n = s.completions.load(Ordering::SeqCst);
    let body = json!({
        "id": format!("chatcmpl-navi-{n}"),
        "object": "chat.completion",
        "created": std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        "model": if req.model.is_empty() { s.cfg.model.clone() } else { req.model },
        "choices": [{"index": 0, "message": message, "finish_reason": finish}],
        "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens,
                  "total_tokens": prompt_tokens + completion_tokens,
                  "prompt_tokens_details": {"cached_tokens": cached_tokens}},
    });
    let mut text = body.to_string();
    if fault == Fault::Truncated {
        let mut cut = text.len() / 2;
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        text.truncate(cut);
    }
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        text,
    )
        .into_response()
}

fn sub_goal_of(input: &Value) -> Option<SubGoal> {
    serde_json::from_value(input.get("sub_goal")?.clone()).ok()
}

/// The images of a user message with the yaw and size their labels give
/// ("view 2 (yaw_in_scan_deg=120, 224x224 px):"); images without such a label or
/// that are not base64 data URLs are skipped.
fn views_of(content: &Value) -> Vec<View> {
    let Value::Array(parts) = content else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let mut label = "";
    for p in parts {
        match p.get("type").and_then(Value::as_str) {
            Some("text") => label = p.get("text").and_then(Value::as_str).unwrap_or(""),
            Some("image_url") => {
                let url = p
                    .get("image_url")
                    .and_then(|u| u.get("url"))
                    .and_then(Value::as_str)
                    .unwrap_or("");
                if let Some(v) = view_of(label, url) {
                    out.push(v);
                }
            }
            _ => {}
        }
    }
    out
}

fn view_of(label: &str, url: &str) -> Option<View> {
    use base64::Engine;
    let (head, data) = url.strip_prefix("data:")?.split_once(";base64,")?;
    let encoding = match head {
        "image/png" => ImageEncoding::Png,
        "image/jpeg" | "image/jpg" => ImageEncoding::Jpeg,
        _ => return None,
    };
    let yaw = label
        .split("yaw_in_scan_deg=")
        .nth(1)?
        .split([',', ')'])
        .next()?
        .trim()
        .parse::<f64>()
        .ok()?;
    let size = label.split(", ").nth(1)?.split(' ').next()?;
    let (w, h) = size.split_once('x')?;
    let bytes = navi_service::cpu::metered("emulator.base64", || {
        base64::engine::general_purpose::STANDARD.decode(data)
    })
    .ok()?;
    Some(View {
        image: EncodedImage {
            encoding,
            width: w.parse().ok()?,
            height: h.parse().ok()?,
            data: bytes,
        },
        yaw_in_scan_deg: yaw,
    })
}

/// Evidence for `views`, or none when perception fails (the answer then degrades to
/// what navi-rules says without it, and the emulator logs why).
async fn evidence_for(s: &Emulator, query: &str, views: &[View]) -> Vec<ViewEvidence> {
    if views.is_empty() || !s.evidence.is_available() {
        return Vec::new();
    }
    match s.evidence.views(query, views).await {
        Ok(ev) => ev,
        Err(e) => {
            tracing::warn!(error = %e, "perception evidence unavailable");
            Vec::new()
        }
    }
}

/// The navi-rules answer to one prompt, degraded when the noise knob says so.
async fn answer(s: &Emulator, prompt: Prompt, input: &Value, views: &[View]) -> Value {
    let noisy = s.noisy();
    let query = sub_goal_of(input)
        .map(|g| g.visual_query)
        .unwrap_or_default();
    let ev = match prompt {
        Prompt::Decompose => Vec::new(),
        Prompt::Describe => evidence_for(s, "", views).await,
        _ => evidence_for(s, &query, views).await,
    };
    match prompt {
        Prompt::Decompose => {
            let text = input
                .get("instruction")
                .and_then(Value::as_str)
                .unwrap_or("");
            let mut goals = rules::decompose(text).unwrap_or_default();
            if noisy {
                for g in &mut goals {
                    g.entities.clear();
                    g.visual_query.clear();
                }
            }
            json!({"sub_goals": goals})
        }
        Prompt::RankViews => {
            let g = sub_goal_of(input);
            let yaws: Vec<f64> = input
                .get("views")
                .and_then(Value::as_array)
                .map(|v| {
                    v.iter()
                        .filter_map(|x| x.get("yaw_in_scan_deg").and_then(Value::as_f64))
                        .collect()
                })
                .unwrap_or_default();
            let excluded: Vec<u32> = input
                .get("excluded_views")
                .and_then(|v| serde_json::from_value(v.clone()).ok())
                .unwrap_or_default();
            let mut ranked = match &g {
                Some(g) => rules::rank_views(g, &yaws, &excluded, &ev),
                None => Vec::new(),
            };
            if noisy {
                ranked.shuffle(&mut *lock(&s.rng));
            }
            json!({"ranked": ranked})
        }
        Prompt::RefineView => {
            let views: Vec<(f64, u32, u32)> = input
                .get("views")
                .and_then(Value::as_array)
                .map(|v| {
                    v.iter()
                        .map(|x| {
                            let n = |k: &str| x.get(k).and_then(Value::as_f64).unwrap_or(0.0);
                            (
                                n("yaw_in_scan_deg"),
                                n("width_px") as u32,
                                n("height_px") as u32,
                            )
                        })
                        .collect()
                })
                .unwrap_or_default();
            let mut r = match sub_goal_of(input) {
                Some(g) => rules::refine(&g, &views, &ev),
                None => rules::refine(&placeholder_goal(), &views, &ev),
            };
            if noisy && !views.is_empty() {
                r.best_index = lock(&s.rng).random_range(0..views.len() as u32);
            }
            json!({"best_index": r.best_index,
                   "target_point": r.target_point_px.map(|(x, y)| json!({"x_px": x, "y_px": y})),
                   "reason": r.reason})
        }
        Prompt::VerifyProgress => {
            let assoc = match input.get("association").and_then(Value::as_str) {
                Some("same") => AssociationKind::Same,
                Some("ambiguous") => AssociationKind::Ambiguous,
                _ => AssociationKind::New,
            };
            let place: Option<Signature> = input
                .get("place")
                .and_then(|p| serde_json::from_value(p.clone()).ok());
            let g = sub_goal_of(input).unwrap_or_else(placeholder_goal);
            let mut v = rules::verify(&g, assoc, place.as_ref(), &ev);
            if noisy {
                let all = [
                    Verdict::Commit,
                    Verdict::Intermediate,
                    Verdict::Wrong,
                    Verdict::Uncertain,
                ];
                let pick = all[lock(&s.rng).random_range(0..all.len())];
                v.verdict = if assoc == AssociationKind::Ambiguous && pick == Verdict::Commit {
                    Verdict::Uncertain
                } else {
                    pick
                };
            }
            json!({"verdict": v.verdict, "rationale": v.rationale})
        }
        Prompt::Describe => {
            let sig = rules::describe(&ev);
            json!({"room_type": sig.room_type, "room_confidence": sig.room_confidence,
                   "objects": sig.objects, "description": sig.description})
        }
    }
}

fn placeholder_goal() -> SubGoal {
    SubGoal {
        index: 0,
        text: "continue".into(),
        completion: navi_domain::CompletionType::DirectionFollow,
        entities: Vec::new(),
        direction: navi_domain::Direction::Forward,
        relation: String::new(),
        ordinal: None,
        visual_query: String::new(),
        terminal: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latencies_follow_the_paper_scaled() {
        let e = Emulator::new(EmulatorConfig {
            latency_scale: 1.0,
            ..EmulatorConfig::default()
        });
        for _ in 0..50 {
            let d = e.latency(Some(Prompt::RankViews)) + e.latency(Some(Prompt::RefineView));
            assert!(
                (Duration::from_millis(6640)..=Duration::from_millis(9960)).contains(&d),
                "{d:?}"
            );
            let v = e.latency(Some(Prompt::VerifyProgress));
            assert!((Duration::from_millis(2960)..=Duration::from_millis(4440)).contains(&v));
        }
        let quick = Emulator::new(EmulatorConfig::default());
        assert_eq!(quick.latency(Some(Prompt::Describe)), Duration::ZERO);
    }

    #[test]
    fn faults_follow_the_script_then_the_rates() {
        let e = Emulator::new(EmulatorConfig {
            script: vec![Fault::ServerError, Fault::Malformed],
            rate_429: 1.0,
            ..EmulatorConfig::default()
        });
        assert_eq!(e.next_fault(), Fault::ServerError);
        assert_eq!(e.next_fault(), Fault::Malformed);
        assert_eq!(e.next_fault(), Fault::RateLimited);
        assert_eq!("truncated".parse::<Fault>(), Ok(Fault::Truncated));
        assert!("teapot".parse::<Fault>().is_err());
    }

    #[tokio::test]
    async fn noise_degrades_answers() {
        let input = json!({"instruction": "Walk into the kitchen and stop at the sink."});
        let clean = answer(
            &Emulator::new(EmulatorConfig::default()),
            Prompt::Decompose,
            &input,
            &[],
        )
        .await;
        assert_eq!(clean["sub_goals"][1]["visual_query"], "sink");
        let noisy = Emulator::new(EmulatorConfig {
            noise: 1.0,
            ..EmulatorConfig::default()
        });
        let degraded = answer(&noisy, Prompt::Decompose, &input, &[]).await;
        assert_eq!(degraded["sub_goals"][1]["visual_query"], "");
    }
}
