//! Typed configuration: `NAVI_REASONING_*` for the service and `NAVI_BACKBONE_<NAME>_*`
//! for each backbone named in `NAVI_REASONING_BACKBONES`, optionally with backbones
//! defined in a JSON file named by `NAVI_REASONING_BACKBONES_FILE`.

use crate::error::ReasoningError;
use navi_service::{EnvSource, Secret, ServerConfig};
use serde::Deserialize;
use std::time::Duration;

/// The name of the built-in rule-based backbone, always present.
pub const RULES_BACKBONE: &str = "navi-rules";
pub const DEFAULT_PORT: u16 = 50056;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackboneKind {
    Rules,
    Openai,
}

/// How the answer format is requested from an OpenAI-compatible server.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResponseFormat {
    JsonSchema,
    JsonObject,
    None,
}

impl std::str::FromStr for ResponseFormat {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "json_schema" => Ok(ResponseFormat::JsonSchema),
            "json_object" => Ok(ResponseFormat::JsonObject),
            "none" => Ok(ResponseFormat::None),
            _ => Err(()),
        }
    }
}

impl std::str::FromStr for BackboneKind {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "rules" => Ok(BackboneKind::Rules),
            "openai" | "openai-compatible" => Ok(BackboneKind::Openai),
            _ => Err(()),
        }
    }
}

/// Retry policy for one backbone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    /// HTTP requests per call at most (first try included).
    pub max_attempts: u32,
    pub backoff_base: Duration,
    pub backoff_max: Duration,
    /// Longest Retry-After honoured; longer ones fail the call.
    pub max_retry_after: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            max_attempts: 5,
            backoff_base: Duration::from_millis(500),
            backoff_max: Duration::from_secs(20),
            max_retry_after: Duration::from_secs(60),
        }
    }
}

/// One named backbone.
#[derive(Debug, Clone)]
pub struct BackboneConfig {
    pub name: String,
    pub kind: BackboneKind,
    pub base_url: String,
    pub model: String,
    /// Name of the environment variable holding the API key (kept for diagnostics).
    pub api_key_env: Option<String>,
    pub api_key: Option<Secret>,
    pub max_concurrency: usize,
    /// Calls that may wait for a concurrency slot before new ones are refused.
    pub max_queue: usize,
    /// 0 means unlimited.
    pub requests_per_min: u32,
    pub tokens_per_min: u32,
    pub price_input_per_1k_usd: f64,
    pub price_output_per_1k_usd: f64,
    pub timeout: Duration,
    pub retry: RetryPolicy,
    pub temperature: f32,
    pub max_output_tokens: u32,
    pub response_format: ResponseFormat,
    pub cache: bool,
}

impl BackboneConfig {
    /// An OpenAI-compatible backbone with defaults.
    pub fn openai(name: &str, base_url: &str, model: &str) -> Self {
        BackboneConfig {
            name: name.to_string(),
            kind: BackboneKind::Openai,
            base_url: base_url.trim_end_matches('/').to_string(),
            model: model.to_string(),
            api_key_env: None,
            api_key: None,
            max_concurrency: 8,
            max_queue: 1024,
            requests_per_min: 0,
            tokens_per_min: 0,
            price_input_per_1k_usd: 0.0,
            price_output_per_1k_usd: 0.0,
            timeout: Duration::from_secs(60),
            retry: RetryPolicy::default(),
            temperature: 0.0,
            max_output_tokens: 1024,
            response_format: ResponseFormat::JsonSchema,
            cache: true,
        }
    }

    pub fn rules(name: &str) -> Self {
        BackboneConfig {
            kind: BackboneKind::Rules,
            ..BackboneConfig::openai(name, "", "navi-rules-v1")
        }
    }
}

/// The service's configuration.
#[derive(Debug, Clone)]
pub struct ReasoningConfig {
    pub server: ServerConfig,
    /// `None` (or the switch off) means uncached.
    pub redis_url: Option<String>,
    pub cache_enabled: bool,
    pub cache_prefix: String,
    pub cache_ttl: Duration,
    pub backbones: Vec<BackboneConfig>,
    /// The perception service navi-rules asks for evidence (`None`: direction-only).
    pub perception_url: Option<String>,
    /// Perception backend to ask; empty is the server's default.
    pub perception_backend: String,
}

impl ReasoningConfig {
    /// In-process defaults: port 0, no cache, only navi-rules.
    pub fn ephemeral() -> Self {
        ReasoningConfig {
            server: ServerConfig::ephemeral(),
            redis_url: None,
            cache_enabled: false,
            cache_prefix: "navi:reasoning:".into(),
            cache_ttl: Duration::from_secs(30 * 24 * 3600),
            backbones: Vec::new(),
            perception_url: None,
            perception_backend: String::new(),
        }
    }

    /// Reads the configuration; `env` resolves API key variables (which are not
    /// `NAVI_*` variables and so are not in `src`).
    pub fn from_source(
        src: &EnvSource,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Self, ReasoningError> {
        let s = src.section("REASONING");
        let server = ServerConfig::from_section(&s, DEFAULT_PORT)?;
        let cache_enabled: bool = s.get("CACHE", true)?;
        let cache_prefix: String = s.get("CACHE_PREFIX", "navi:reasoning:".to_string())?;
        let cache_ttl =
            Duration::from_secs(s.bounded("CACHE_TTL_S", 30 * 24 * 3600, 1, u64::MAX)?);
        let names: String = s.get("BACKBONES", String::new())?;
        let file: Option<String> = s.opt("BACKBONES_FILE")?;
        let perception_url: Option<String> = s.opt("PERCEPTION_URL")?;
        let perception_backend: String = s.get("PERCEPTION_BACKEND", String::new())?;
        s.finish()?;

        let mut backbones = Vec::new();
        if let Some(path) = file {
            backbones.extend(read_backbones_file(&path, env)?);
        }
        let b = src.section("BACKBONE");
        for name in names.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            backbones.push(backbone_from_section(&b, name, env)?);
        }
        b.finish()?;
        let mut seen = std::collections::BTreeSet::new();
        for bb in &backbones {
            if bb.name == RULES_BACKBONE {
                return Err(ReasoningError::Config(format!(
                    "backbone name {RULES_BACKBONE} is built in"
                )));
            }
            if !seen.insert(bb.name.clone()) {
                return Err(ReasoningError::Config(format!(
                    "backbone {} is defined twice",
                    bb.name
                )));
            }
        }
        Ok(ReasoningConfig {
            server,
            redis_url: src.get("NAVI_REDIS_URL").map(str::to_string),
            perception_url,
            perception_backend,
            cache_enabled,
            cache_prefix,
            cache_ttl,
            backbones,
        })
    }
}

fn section_key(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_uppercase()
            } else {
                '_'
            }
        })
        .collect()
}

fn backbone_from_section(
    s: &navi_service::Section<'_>,
    name: &str,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<BackboneConfig, ReasoningError> {
    let k = |key: &str| format!("{}_{key}", section_key(name));
    let kind: BackboneKind = s.get(&k("KIND"), BackboneKind::Openai)?;
    if kind == BackboneKind::Rules {
        return Ok(BackboneConfig::rules(name));
    }
    let base_url: String = s.require(&k("BASE_URL"))?;
    let model: String = s.require(&k("MODEL"))?;
    let mut c = BackboneConfig::openai(name, &base_url, &model);
    c.api_key_env = s.opt(&k("API_KEY_ENV"))?;
    c.api_key = s.secret(&k("API_KEY"));
    if c.api_key.is_none() {
        c.api_key = c.api_key_env.as_deref().and_then(env).map(Secret::new);
    }
    c.max_concurrency = s.bounded(&k("MAX_CONCURRENCY"), c.max_concurrency, 1, 4096)?;
    c.max_queue = s.bounded(&k("MAX_QUEUE"), c.max_queue, 0, 1_000_000)?;
    c.requests_per_min = s.get(&k("REQUESTS_PER_MIN"), 0)?;
    c.tokens_per_min = s.get(&k("TOKENS_PER_MIN"), 0)?;
    c.price_input_per_1k_usd = s.bounded(&k("PRICE_INPUT_PER_1K_USD"), 0.0, 0.0, 1000.0)?;
    c.price_output_per_1k_usd = s.bounded(&k("PRICE_OUTPUT_PER_1K_USD"), 0.0, 0.0, 1000.0)?;
    c.timeout = s.millis(&k("TIMEOUT_MS"), c.timeout)?;
    c.retry.max_attempts = s.bounded(&k("MAX_ATTEMPTS"), c.retry.max_attempts, 1, 20)?;
    c.retry.backoff_base = s.millis(&k("BACKOFF_BASE_MS"), c.retry.backoff_base)?;
    c.retry.backoff_max = s.millis(&k("BACKOFF_MAX_MS"), c.retry.backoff_max)?;
    c.retry.max_retry_after = s.millis(&k("MAX_RETRY_AFTER_MS"), c.retry.max_retry_after)?;
    c.temperature = s.bounded(&k("TEMPERATURE"), c.temperature, 0.0, 2.0)?;
    c.max_output_tokens = s.bounded(&k("MAX_OUTPUT_TOKENS"), c.max_output_tokens, 16, 65_536)?;
    c.response_format = s.get(&k("RESPONSE_FORMAT"), c.response_format)?;
    c.cache = s.get(&k("CACHE"), true)?;
    Ok(c)
}

/// One backbone as written in the JSON file (same fields as the variables).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileBackbone {
    name: String,
    #[serde(default = "default_kind")]
    kind: BackboneKind,
    #[serde(default)]
    base_url: String,
    #[serde(default)]
    model: String,
    api_key_env: Option<String>,
    max_concurrency: Option<usize>,
    max_queue: Option<usize>,
    requests_per_min: Option<u32>,
    tokens_per_min: Option<u32>,
    price_input_per_1k_usd: Option<f64>,
    price_output_per_1k_usd: Option<f64>,
    timeout_ms: Option<u64>,
    max_attempts: Option<u32>,
    backoff_base_ms: Option<u64>,
    backoff_max_ms: Option<u64>,
    temperature: Option<f32>,
    max_output_tokens: Option<u32>,
    response_format: Option<ResponseFormat>,
    cache: Option<bool>,
}

fn default_kind() -> BackboneKind {
    BackboneKind::Openai
}

const MAX_BACKBONES_FILE_BYTES: u64 = 1024 * 1024;

fn read_backbones_file(
    path: &str,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<Vec<BackboneConfig>, ReasoningError> {
    let read_err = |reason: String| ReasoningError::Read {
        path: path.to_string(),
        reason,
    };
    let meta = std::fs::metadata(path).map_err(|e| read_err(e.to_string()))?;
    if meta.len() > MAX_BACKBONES_FILE_BYTES {
        return Err(read_err(format!(
            "larger than {MAX_BACKBONES_FILE_BYTES} bytes"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| read_err(e.to_string()))?;
    parse_backbones_json(&text, env).map_err(read_err)
}

/// Parses a JSON array of backbone definitions.
pub fn parse_backbones_json(
    text: &str,
    env: &dyn Fn(&str) -> Option<String>,
) -> Result<Vec<BackboneConfig>, String> {
    let list: Vec<FileBackbone> = serde_json::from_str(text).map_err(|e| e.to_string())?;
    list.into_iter()
        .map(|f| {
            if f.kind == BackboneKind::Rules {
                return Ok(BackboneConfig::rules(&f.name));
            }
            if f.base_url.is_empty() || f.model.is_empty() {
                return Err(format!(
                    "backbone {}: base_url and model are required",
                    f.name
                ));
            }
            let mut c = BackboneConfig::openai(&f.name, &f.base_url, &f.model);
            c.api_key = f.api_key_env.as_deref().and_then(env).map(Secret::new);
            c.api_key_env = f.api_key_env;
            c.max_concurrency = f
                .max_concurrency
                .unwrap_or(c.max_concurrency)
                .clamp(1, 4096);
            c.max_queue = f.max_queue.unwrap_or(c.max_queue);
            c.requests_per_min = f.requests_per_min.unwrap_or(0);
            c.tokens_per_min = f.tokens_per_min.unwrap_or(0);
            c.price_input_per_1k_usd = f.price_input_per_1k_usd.unwrap_or(0.0);
            c.price_output_per_1k_usd = f.price_output_per_1k_usd.unwrap_or(0.0);
            if let Some(ms) = f.timeout_ms {
                c.timeout = Duration::from_millis(ms);
            }
            c.retry.max_attempts = f.max_attempts.unwrap_or(c.retry.max_attempts).clamp(1, 20);
            if let Some(ms) = f.backoff_base_ms {
                c.retry.backoff_base = Duration::from_millis(ms);
            }
            if let Some(ms) = f.backoff_max_ms {
                c.retry.backoff_max = Duration::from_millis(ms);
            }
            c.temperature = f.temperature.unwrap_or(0.0);
            c.max_output_tokens = f.max_output_tokens.unwrap_or(c.max_output_tokens);
            c.response_format = f.response_format.unwrap_or(c.response_format);
            c.cache = f.cache.unwrap_or(true);
            Ok(c)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_env(_: &str) -> Option<String> {
        None
    }

    #[test]
    fn backbones_from_variables() {
        let src = EnvSource::from_pairs([
            ("NAVI_REASONING_BACKBONES", "qwen-plus, local"),
            ("NAVI_REASONING_CACHE", "false"),
            (
                "NAVI_BACKBONE_QWEN_PLUS_BASE_URL",
                "https://dashscope.example/v1/",
            ),
            ("NAVI_BACKBONE_QWEN_PLUS_MODEL", "qwen-plus"),
            ("NAVI_BACKBONE_QWEN_PLUS_API_KEY_ENV", "DASHSCOPE_API_KEY"),
            ("NAVI_BACKBONE_QWEN_PLUS_REQUESTS_PER_MIN", "60"),
            ("NAVI_BACKBONE_QWEN_PLUS_PRICE_INPUT_PER_1K_USD", "0.0008"),
            ("NAVI_BACKBONE_LOCAL_KIND", "rules"),
        ]);
        let env = |k: &str| (k == "DASHSCOPE_API_KEY").then(|| "sk-secret".to_string());
        let c = ReasoningConfig::from_source(&src, &env).expect("valid");
        assert!(!c.cache_enabled);
        assert_eq!(c.backbones.len(), 2);
        let q = &c.backbones[0];
        assert_eq!(q.base_url, "https://dashscope.example/v1");
        assert_eq!(q.requests_per_min, 60);
        assert_eq!(q.api_key.as_ref().map(Secret::expose), Some("sk-secret"));
        assert!(!format!("{c:?}").contains("sk-secret"));
        assert_eq!(c.backbones[1].kind, BackboneKind::Rules);
    }

    #[test]
    fn typos_and_missing_values_name_the_variable() {
        let cases: &[(&[(&str, &str)], &str)] = &[
            (
                &[
                    ("NAVI_REASONING_BACKBONES", "a"),
                    ("NAVI_BACKBONE_A_MODEL", "m"),
                ],
                "NAVI_BACKBONE_A_BASE_URL",
            ),
            (&[("NAVI_BACKBONE_B_MODEL", "m")], "NAVI_BACKBONE_B_MODEL"),
            (&[("NAVI_REASONING_CACHE", "maybe")], "NAVI_REASONING_CACHE"),
            (
                &[("NAVI_REASONING_BACKBONE", "x")],
                "NAVI_REASONING_BACKBONE",
            ),
        ];
        for (pairs, var) in cases {
            let src = EnvSource::from_pairs(pairs.iter().copied());
            let err = ReasoningConfig::from_source(&src, &no_env).expect_err("invalid");
            assert!(err.to_string().contains(var), "{err} should name {var}");
        }
    }

    #[test]
    fn backbones_from_json() {
        let text = r#"[{"name": "gpt", "base_url": "https://api.openai.com/v1",
            "model": "gpt-5.5", "api_key_env": "OPENAI_API_KEY", "max_concurrency": 4,
            "response_format": "json_object"}]"#;
        let b = parse_backbones_json(text, &no_env).expect("valid");
        assert_eq!(b[0].max_concurrency, 4);
        assert_eq!(b[0].response_format, ResponseFormat::JsonObject);
        assert!(parse_backbones_json(r#"[{"name": "x", "modle": "y"}]"#, &no_env).is_err());
    }
}
