//! The OpenAI chat-completions client of one backbone: message building (images as
//! base64 data-URL parts), the response cache, admission and pacing, retries with
//! exponential backoff and jitter honouring Retry-After, reply reading
//! ([`crate::reply`]) and validation, then by cause: a refusal is returned as is, a
//! reply cut at the output budget is asked again once with twice the budget, and an
//! unreadable one gets one repair turn appended to the unchanged request (so the
//! provider's prompt cache covers the prefix); and the cost of every call.

use crate::config::{BackboneConfig, ResponseFormat, RetryPolicy};
use crate::error::ReasoningError;
use crate::limiter::Limiter;
use crate::metrics::TokenUse;
use crate::model::{CallOptions, Reply};
use crate::prompts::Prompt;
use crate::reply;
use base64::Engine as _;
use navi_cache::{Cache, content_key};
use navi_domain::{CallCost, EncodedImage, ImageEncoding};
use rand::Rng;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use sha2::{Digest, Sha256};
use std::time::Duration;
use tokio::time::Instant;

/// Largest response body read from a backbone.
pub const MAX_RESPONSE_BYTES: usize = 4 * 1024 * 1024;
/// Longest upstream error text kept in an error message.
const MAX_ERROR_SNIPPET: usize = 300;
/// Largest output budget of the retry after a reply cut at the budget (which doubles
/// the configured one).
pub const MAX_RETRY_OUTPUT_TOKENS: u32 = 65_536;
/// Longest bad reply echoed back in a repair turn.
const MAX_ECHO_CHARS: usize = 8_000;

/// An image to send, with the label placed before it.
#[derive(Debug, Clone)]
pub struct LabelledImage {
    pub label: String,
    pub image: EncodedImage,
}

/// What a call sends: the prompt, its JSON input, and the images.
#[derive(Debug, Clone)]
pub struct VlmRequest {
    pub prompt: Prompt,
    pub input: Value,
    pub images: Vec<LabelledImage>,
}

/// What is cached per call: the validated answer and its original usage.
#[derive(Serialize, Deserialize)]
struct Cached {
    answer: Value,
    input_tokens: u32,
    output_tokens: u32,
}

enum AttemptError {
    Retry {
        reason: String,
        retry_after: Option<Duration>,
    },
    Fatal(ReasoningError),
}

struct Completion {
    content: String,
    usage: TokenUse,
    finish_reason: Option<String>,
    refusal: Option<String>,
    reasoning_chars: usize,
}

/// One OpenAI-compatible backbone.
pub struct OpenAiBackbone {
    cfg: BackboneConfig,
    http: reqwest::Client,
    limiter: Limiter,
    cache: Cache,
}

impl std::fmt::Debug for OpenAiBackbone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OpenAiBackbone")
            .field("name", &self.cfg.name)
            .field("model", &self.cfg.model)
            .finish()
    }
}

/// Installs the ring TLS provider once per process (reqwest is built without one).
pub fn install_tls_provider() {
    // ring is the provider the toolchain settled on (aws-lc-rs builds C); rustls
    // 0.23.48 deprecates it only for lacking post-quantum key exchange.
    #[allow(deprecated)]
    let provider = rustls::crypto::ring::default_provider();
    // An error means a provider is already installed, which is what we want.
    let _ = provider.install_default();
}

impl OpenAiBackbone {
    pub fn new(cfg: BackboneConfig, cache: Cache) -> Result<Self, ReasoningError> {
        install_tls_provider();
        let http = reqwest::Client::builder()
            .connect_timeout(cfg.timeout.min(Duration::from_secs(10)))
            .build()
            .map_err(|e| ReasoningError::Http(e.to_string()))?;
        let limiter = Limiter::new(
            &cfg.name,
            cfg.max_concurrency,
            cfg.max_queue,
            cfg.requests_per_min,
            cfg.tokens_per_min,
        );
        let cache = if cfg.cache { cache } else { Cache::disabled() };
        Ok(OpenAiBackbone {
            cfg,
            http,
            limiter,
            cache,
        })
    }

    pub fn config(&self) -> &BackboneConfig {
        &self.cfg
    }

    /// Runs one reasoning call and validates its answer with `validate`.
    #[tracing::instrument(
        name = "vlm.call",
        skip_all,
        fields(backbone = %self.cfg.name, model = %self.cfg.model, prompt = req.prompt.version())
    )]
    pub async fn call<T>(
        &self,
        req: VlmRequest,
        opts: CallOptions,
        validate: impl Fn(&Value) -> Result<T, String>,
    ) -> Result<Reply<T>, ReasoningError> {
        let started = Instant::now();
        let mut call = CallCost {
            backbone: self.cfg.name.clone(),
            model: self.cfg.model.clone(),
            prompt_version: req.prompt.version().to_string(),
            ..CallCost::default()
        };
        let result = self.call_inner(req, opts, validate, &mut call).await;
        if let Err(e) = &result {
            // a failed call is billed too: its tokens and cost are counted with its code
            call.latency_ms = elapsed_ms(started);
            call.cost_usd = self.cost(call.input_tokens, call.output_tokens);
            crate::metrics::failed_call(&call, e.detail_code());
        }
        result
    }

    async fn call_inner<T>(
        &self,
        req: VlmRequest,
        opts: CallOptions,
        validate: impl Fn(&Value) -> Result<T, String>,
        call: &mut CallCost,
    ) -> Result<Reply<T>, ReasoningError> {
        let started = Instant::now();
        let prompt = req.prompt;
        let user_text = format!(
            "<input>\n{}\n</input>",
            serde_json::to_string_pretty(&req.input).unwrap_or_default()
        );
        let images = encode_images(req.images).await?;
        let key = self.cache_key(prompt, &user_text, &images);
        let use_cache = opts.use_cache && self.cache.is_enabled();
        let cached = match use_cache {
            true => self.cache.get(&key).await,
            false => None,
        };
        // a stale or corrupt entry is a miss
        if let Some(value) = cached
            .and_then(|bytes| serde_json::from_slice::<Cached>(&bytes).ok())
            .and_then(|c| validate(&c.answer).ok())
        {
            call.cache_hit = true;
            call.latency_ms = elapsed_ms(started);
            return Ok(Reply {
                value,
                call: std::mem::take(call),
            });
        }

        // The first two messages are never changed: a repair appends to them, so the
        // request's prefix (system text, input, images) is byte-identical and the
        // provider's prompt cache applies to it.
        let mut messages = vec![
            json!({"role": "system", "content": prompt.system()}),
            json!({"role": "user", "content": user_content(&user_text, &images)}),
        ];
        let text_only = [json!(prompt.system()), json!(user_text)];
        let first_budget = self.cfg.max_output_tokens;
        let mut budget = first_budget;
        let (mut repaired, mut widened) = (false, false);
        let mut cause: Option<&'static str> = None;
        loop {
            let estimate = estimate_tokens(&text_only, images.len(), budget);
            let done = self
                .complete_with_retries(prompt, &messages, budget, estimate, call)
                .await?;
            crate::metrics::cached_input_tokens(&self.cfg.name, done.usage.cached_input);
            call.cached_input_tokens = call
                .cached_input_tokens
                .saturating_add(done.usage.cached_input);
            if let Some(c) = cause {
                crate::metrics::extra_round(&self.cfg.name, prompt.version(), c, done.usage);
                call.extra_rounds += 1;
                call.extra_input_tokens = call.extra_input_tokens.saturating_add(done.usage.input);
                call.extra_output_tokens =
                    call.extra_output_tokens.saturating_add(done.usage.output);
            }
            if let Some(words) = done.refusal.as_deref().map(str::trim) {
                return Err(self.refused(prompt, reply::snippet(words)));
            }
            let checked = prompt
                .decode(&done.content)
                .and_then(|v| validate(&v).map(|t| (v, t)));
            let reason = match checked {
                Ok((answer, value)) => {
                    call.latency_ms = elapsed_ms(started);
                    call.cost_usd = self.cost(call.input_tokens, call.output_tokens);
                    if use_cache {
                        let cached = Cached {
                            answer,
                            input_tokens: call.input_tokens,
                            output_tokens: call.output_tokens,
                        };
                        if let Ok(bytes) = serde_json::to_vec(&cached) {
                            self.cache.set(&key, &bytes).await;
                        }
                    }
                    return Ok(Reply {
                        value,
                        call: std::mem::take(call),
                    });
                }
                Err(_) if done.content.trim().is_empty() && done.reasoning_chars > 0 => {
                    format!(
                        "the reply has no content, only {} characters of reasoning",
                        done.reasoning_chars
                    )
                }
                Err(reason) => reason,
            };
            match done.finish_reason.as_deref() {
                Some("length") => {
                    let larger = budget.saturating_mul(2).min(MAX_RETRY_OUTPUT_TOKENS);
                    if widened || larger <= budget {
                        return Err(ReasoningError::Truncated {
                            backbone: self.cfg.name.clone(),
                            prompt: prompt.version().to_string(),
                            first_max_output_tokens: first_budget,
                            max_output_tokens: budget,
                            snippet: reply::snippet(&done.content),
                        });
                    }
                    tracing::warn!(backbone = %self.cfg.name, prompt = prompt.version(), max_output_tokens = budget, larger, "vlm reply cut at the output budget; asking again with a larger one");
                    widened = true;
                    budget = larger;
                    cause = Some("larger_budget");
                    continue;
                }
                Some("content_filter") => {
                    let words = format!(
                        "stopped by the provider's content filter: {}",
                        reply::snippet(&done.content)
                    );
                    return Err(self.refused(prompt, words));
                }
                _ => {}
            }
            if let Some(words) = reply::refusal_words(&done.content) {
                return Err(self.refused(prompt, words));
            }
            if repaired {
                return Err(ReasoningError::InvalidReply {
                    backbone: self.cfg.name.clone(),
                    prompt: prompt.version().to_string(),
                    reason,
                    snippet: reply::snippet(&done.content),
                });
            }
            tracing::warn!(backbone = %self.cfg.name, prompt = prompt.version(), %reason, "invalid vlm reply; asking for a repair");
            repaired = true;
            cause = Some("repair");
            let bad: String = done.content.chars().take(MAX_ECHO_CHARS).collect();
            messages.push(json!({"role": "assistant", "content": bad}));
            messages.push(json!({"role": "user", "content": repair_text(&reason)}));
        }
    }

    fn refused(&self, prompt: Prompt, words: String) -> ReasoningError {
        ReasoningError::Refused {
            backbone: self.cfg.name.clone(),
            prompt: prompt.version().to_string(),
            words,
        }
    }

    fn cost(&self, input_tokens: u32, output_tokens: u32) -> f64 {
        f64::from(input_tokens) / 1000.0 * self.cfg.price_input_per_1k_usd
            + f64::from(output_tokens) / 1000.0 * self.cfg.price_output_per_1k_usd
    }

    fn sampling(&self) -> Value {
        json!({
            "temperature": self.cfg.temperature,
            "max_tokens": self.cfg.max_output_tokens,
            "response_format": format!("{:?}", self.cfg.response_format),
        })
    }

    fn cache_key(&self, prompt: Prompt, user_text: &str, images: &[EncodedPart]) -> String {
        let sampling = self.sampling().to_string();
        let hashes: Vec<String> = images
            .iter()
            .map(|p| format!("{}:{}", p.label, p.sha256_hex))
            .collect();
        let joined = hashes.join(",");
        format!(
            "vlm:{}",
            content_key(&[
                self.cfg.name.as_bytes(),
                self.cfg.model.as_bytes(),
                prompt.version().as_bytes(),
                prompt.system().as_bytes(),
                user_text.as_bytes(),
                joined.as_bytes(),
                sampling.as_bytes(),
            ])
        )
    }

    fn body(&self, prompt: Prompt, messages: &[Value], max_tokens: u32) -> Value {
        let mut body = json!({
            "model": self.cfg.model,
            "messages": messages,
            "temperature": self.cfg.temperature,
            "max_tokens": max_tokens,
            "stream": false,
        });
        let format = match self.cfg.response_format {
            ResponseFormat::JsonSchema => Some(json!({"type": "json_schema", "json_schema": {
                "name": prompt.name(), "strict": true, "schema": prompt.schema()}})),
            ResponseFormat::JsonObject => Some(json!({"type": "json_object"})),
            ResponseFormat::None => None,
        };
        if let (Some(f), Value::Object(m)) = (format, &mut body) {
            m.insert("response_format".into(), f);
        }
        body
    }

    async fn complete_with_retries(
        &self,
        prompt: Prompt,
        messages: &[Value],
        max_tokens: u32,
        estimate: u32,
        call: &mut CallCost,
    ) -> Result<Completion, ReasoningError> {
        let body = self.body(prompt, messages, max_tokens);
        let policy = self.cfg.retry;
        let budget = self.cfg.timeout.saturating_mul(policy.max_attempts);
        let mut last = String::new();
        for attempt in 1..=policy.max_attempts {
            let waited = Instant::now();
            let admission = self.limiter.admit().await?;
            self.limiter.pace(estimate, budget).await?;
            crate::metrics::rate_limit_wait(&self.cfg.name, waited.elapsed());
            call.attempts += 1;
            let outcome = self.send_once(&body).await;
            drop(admission);
            match outcome {
                Ok(done) => {
                    call.input_tokens = call.input_tokens.saturating_add(done.usage.input);
                    call.output_tokens = call.output_tokens.saturating_add(done.usage.output);
                    return Ok(done);
                }
                Err(AttemptError::Fatal(e)) => return Err(e),
                Err(AttemptError::Retry {
                    reason,
                    retry_after,
                }) => {
                    if attempt == policy.max_attempts {
                        last = reason;
                        break;
                    }
                    let delay = match retry_after {
                        Some(d) if d > policy.max_retry_after => {
                            return Err(ReasoningError::RetriesExhausted {
                                backbone: self.cfg.name.clone(),
                                attempts: call.attempts,
                                last: format!(
                                    "{reason}; Retry-After of {} ms exceeds the {} ms limit",
                                    d.as_millis(),
                                    policy.max_retry_after.as_millis()
                                ),
                            });
                        }
                        Some(d) => {
                            crate::metrics::rate_limit_wait(&self.cfg.name, d);
                            d
                        }
                        None => backoff(&policy, attempt, rand::rng().random_range(0.5..=1.0)),
                    };
                    tracing::warn!(backbone = %self.cfg.name, attempt, delay_ms = delay.as_millis() as u64, %reason, "vlm call failed; retrying");
                    tokio::time::sleep(delay).await;
                    last = reason;
                }
            }
        }
        Err(ReasoningError::RetriesExhausted {
            backbone: self.cfg.name.clone(),
            attempts: call.attempts,
            last,
        })
    }

    async fn send_once(&self, body: &Value) -> Result<Completion, AttemptError> {
        let url = format!("{}/chat/completions", self.cfg.base_url);
        let mut req = self.http.post(&url).timeout(self.cfg.timeout).json(body);
        if let Some(key) = &self.cfg.api_key {
            req = req.bearer_auth(key.expose());
        }
        let mut resp = match req.send().await {
            Ok(r) => r,
            Err(e) => {
                return Err(AttemptError::Retry {
                    reason: transport_reason(&e),
                    retry_after: None,
                });
            }
        };
        let status = resp.status();
        let retry_after = retry_after(resp.headers());
        let mut bytes: Vec<u8> = Vec::new();
        loop {
            match resp.chunk().await {
                Ok(Some(c)) => {
                    if bytes.len() + c.len() > MAX_RESPONSE_BYTES {
                        return Err(AttemptError::Fatal(ReasoningError::Upstream {
                            backbone: self.cfg.name.clone(),
                            status: status.as_u16(),
                            message: format!("response larger than {MAX_RESPONSE_BYTES} bytes"),
                        }));
                    }
                    bytes.extend_from_slice(&c);
                }
                Ok(None) => break,
                Err(e) => {
                    return Err(AttemptError::Retry {
                        reason: transport_reason(&e),
                        retry_after: None,
                    });
                }
            }
        }
        if !status.is_success() {
            let snippet: String = String::from_utf8_lossy(&bytes)
                .chars()
                .take(MAX_ERROR_SNIPPET)
                .collect();
            let retryable =
                status.as_u16() == 429 || status.as_u16() == 408 || status.is_server_error();
            if retryable {
                return Err(AttemptError::Retry {
                    reason: format!("http {}: {snippet}", status.as_u16()),
                    retry_after,
                });
            }
            return Err(AttemptError::Fatal(ReasoningError::Upstream {
                backbone: self.cfg.name.clone(),
                status: status.as_u16(),
                message: snippet,
            }));
        }
        let parsed: ChatResponse = match serde_json::from_slice(&bytes) {
            Ok(p) => p,
            Err(e) => {
                return Err(AttemptError::Retry {
                    reason: format!("malformed response body: {e}"),
                    retry_after: None,
                });
            }
        };
        let Some(choice) = parsed.choices.into_iter().next() else {
            return Err(AttemptError::Retry {
                reason: "response without choices".into(),
                retry_after: None,
            });
        };
        let ChoiceMessage {
            content,
            refusal,
            reasoning_content,
        } = choice.message;
        let content = content
            .map(|c| match c {
                Value::String(s) => s,
                Value::Array(parts) => parts
                    .iter()
                    .filter_map(|p| p.get("text").and_then(Value::as_str))
                    .collect::<Vec<_>>()
                    .join(""),
                other => other.to_string(),
            })
            .unwrap_or_default();
        let usage = parsed.usage.unwrap_or_default();
        Ok(Completion {
            content,
            usage: TokenUse {
                input: usage.prompt_tokens,
                output: usage.completion_tokens,
                cached_input: usage
                    .prompt_tokens_details
                    .map(|d| d.cached_tokens)
                    .unwrap_or(0),
            },
            finish_reason: choice.finish_reason,
            refusal: refusal.filter(|r| !r.trim().is_empty()),
            reasoning_chars: reasoning_content.map(|r| r.chars().count()).unwrap_or(0),
        })
    }
}

#[derive(Deserialize)]
struct ChatResponse {
    #[serde(default)]
    choices: Vec<Choice>,
    usage: Option<Usage>,
}

#[derive(Deserialize)]
struct Choice {
    message: ChoiceMessage,
    #[serde(default)]
    finish_reason: Option<String>,
}

#[derive(Deserialize)]
struct ChoiceMessage {
    content: Option<Value>,
    /// OpenAI's structured-output refusal.
    #[serde(default)]
    refusal: Option<String>,
    /// The reasoning text of DashScope / vLLM reasoning parsers (`reasoning` on
    /// some servers).
    #[serde(default, alias = "reasoning")]
    reasoning_content: Option<String>,
}

#[derive(Deserialize, Default)]
struct Usage {
    #[serde(default)]
    prompt_tokens: u32,
    #[serde(default)]
    completion_tokens: u32,
    #[serde(default)]
    prompt_tokens_details: Option<PromptTokensDetails>,
}

#[derive(Deserialize, Default)]
struct PromptTokensDetails {
    #[serde(default)]
    cached_tokens: u32,
}

fn transport_reason(e: &reqwest::Error) -> String {
    if e.is_timeout() {
        "timed out".to_string()
    } else if e.is_connect() {
        format!("connection failed: {e}")
    } else {
        format!("transport error: {e}")
    }
}

fn elapsed_ms(started: Instant) -> u32 {
    u32::try_from(started.elapsed().as_millis()).unwrap_or(u32::MAX)
}

/// The delay before retry number `attempt` (1-based): base * 2^(attempt-1), capped,
/// scaled by `jitter` in [0.5, 1].
pub fn backoff(policy: &RetryPolicy, attempt: u32, jitter: f64) -> Duration {
    let exp = policy
        .backoff_base
        .saturating_mul(1u32 << attempt.saturating_sub(1).min(20));
    exp.min(policy.backoff_max).mul_f64(jitter.clamp(0.0, 1.0))
}

/// `retry-after-ms` (OpenAI) or `retry-after` in seconds.
pub fn retry_after(headers: &reqwest::header::HeaderMap) -> Option<Duration> {
    let num = |name: &str| {
        headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.trim().parse::<f64>().ok())
            .filter(|v| v.is_finite() && *v >= 0.0)
    };
    num("retry-after-ms")
        .map(|ms| Duration::from_secs_f64(ms / 1000.0))
        .or_else(|| num("retry-after").map(Duration::from_secs_f64))
}

/// An image ready to send: its label, data URL and content hash.
struct EncodedPart {
    label: String,
    data_url: String,
    sha256_hex: String,
}

/// The repair turn: what was wrong, and what to send instead.
fn repair_text(reason: &str) -> String {
    format!(
        "Your previous reply could not be used: {reason}. Reply again with only the \
         corrected JSON object that the system message describes: exactly one object, \
         no prose, no code fence, no reasoning."
    )
}

fn user_content(text: &str, images: &[EncodedPart]) -> Value {
    let mut parts = vec![json!({"type": "text", "text": text})];
    for p in images {
        parts.push(json!({"type": "text", "text": p.label}));
        parts.push(json!({"type": "image_url", "image_url": {"url": p.data_url}}));
    }
    Value::Array(parts)
}

fn estimate_tokens(messages: &[Value], images: usize, max_output: u32) -> u32 {
    // called before images are added: they are counted per image, not per character
    let chars: usize = messages.iter().map(|m| m.to_string().len()).sum();
    let text_tokens = (chars / 4).min(1_000_000) as u32;
    text_tokens
        .saturating_add((images as u32).saturating_mul(800))
        .saturating_add(max_output)
}

/// Encodes and hashes each image (raw RGB becomes PNG), off the async runtime.
async fn encode_images(images: Vec<LabelledImage>) -> Result<Vec<EncodedPart>, ReasoningError> {
    if images.is_empty() {
        return Ok(Vec::new());
    }
    tokio::task::spawn_blocking(move || {
        navi_service::cpu::metered("reasoning.encode_images", || {
            images
                .into_iter()
                .map(|li| {
                    let (mime, bytes) = match li.image.encoding {
                        ImageEncoding::Jpeg => ("image/jpeg", li.image.data),
                        ImageEncoding::Png => ("image/png", li.image.data),
                        ImageEncoding::RawRgb8 => ("image/png", png_of(&li.image)?),
                    };
                    let data_url = format!(
                        "data:{mime};base64,{}",
                        base64::engine::general_purpose::STANDARD.encode(&bytes)
                    );
                    Ok(EncodedPart {
                        label: li.label,
                        data_url,
                        sha256_hex: hex::encode(Sha256::digest(&bytes)),
                    })
                })
                .collect::<Result<Vec<_>, ReasoningError>>()
        })
    })
    .await
    .map_err(|e| ReasoningError::Image(format!("encoder task failed: {e}")))?
}

fn png_of(img: &EncodedImage) -> Result<Vec<u8>, ReasoningError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, img.width, img.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    // Lossless either way; the default (balanced) deflate made encoding the views
    // 30 % of a run's CPU (docs/benchmarks.md, "CPU by component"), fast deflate
    // costs a fraction of it for a slightly larger payload.
    enc.set_compression(png::Compression::Fast);
    let mut w = enc
        .write_header()
        .map_err(|e| ReasoningError::Image(e.to_string()))?;
    w.write_image_data(&img.data)
        .map_err(|e| ReasoningError::Image(e.to_string()))?;
    w.finish()
        .map_err(|e| ReasoningError::Image(e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_grows_exponentially_and_is_capped() {
        let p = RetryPolicy {
            max_attempts: 10,
            backoff_base: Duration::from_millis(100),
            backoff_max: Duration::from_millis(1000),
            max_retry_after: Duration::from_secs(5),
        };
        let d: Vec<u128> = (1..=6).map(|a| backoff(&p, a, 1.0).as_millis()).collect();
        assert_eq!(d, [100, 200, 400, 800, 1000, 1000]);
        assert_eq!(backoff(&p, 2, 0.5).as_millis(), 100);
    }

    #[test]
    fn retry_after_prefers_milliseconds() {
        let mut h = reqwest::header::HeaderMap::new();
        h.insert("retry-after", "2".parse().expect("header"));
        assert_eq!(retry_after(&h), Some(Duration::from_secs(2)));
        h.insert("retry-after-ms", "150".parse().expect("header"));
        assert_eq!(retry_after(&h), Some(Duration::from_millis(150)));
        let mut bad = reqwest::header::HeaderMap::new();
        bad.insert(
            "retry-after",
            "Wed, 21 Oct 2015 07:28:00 GMT".parse().expect("header"),
        );
        assert_eq!(retry_after(&bad), None);
    }

    #[test]
    fn raw_images_become_png() {
        let img = EncodedImage {
            encoding: ImageEncoding::RawRgb8,
            width: 2,
            height: 1,
            data: vec![255, 0, 0, 0, 255, 0],
        };
        let png = png_of(&img).expect("encodes");
        assert_eq!(&png[1..4], b"PNG");
    }
}
