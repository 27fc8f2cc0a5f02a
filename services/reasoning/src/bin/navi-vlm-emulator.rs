//! `navi-vlm-emulator --listen ADDR`: an OpenAI chat-completions server answering
//! the Navi prompts with navi-rules, with latency, faults, rate limits and noise.

use clap::{CommandFactory, Parser};
use navi_reasoning::emulator::{Emulator, EmulatorConfig, Fault, Latencies, StyleSpec, serve};
use std::net::SocketAddr;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "navi-vlm-emulator",
    about = "OpenAI-compatible VLM emulator for Navi"
)]
struct Args {
    /// Address to listen on.
    #[arg(long, env = "NAVI_EMULATOR_LISTEN", default_value = "127.0.0.1:8088")]
    listen: SocketAddr,
    /// Model id reported by /v1/models and in answers.
    #[arg(long, env = "NAVI_EMULATOR_MODEL", default_value_t = navi_reasoning::rules::emulator_model_id())]
    model: String,
    /// Multiplies the per-prompt latencies (0 = answer at once, 1 = the paper's).
    #[arg(long, env = "NAVI_EMULATOR_LATENCY_SCALE", default_value_t = 0.0)]
    latency_scale: f64,
    /// Uniform jitter around each mean latency, as a fraction.
    #[arg(long, env = "NAVI_EMULATOR_LATENCY_JITTER", default_value_t = 0.2)]
    latency_jitter: f64,
    #[arg(long, env = "NAVI_EMULATOR_DECOMPOSE_MS", default_value_t = 2000)]
    decompose_ms: u64,
    #[arg(long, env = "NAVI_EMULATOR_RANK_VIEWS_MS", default_value_t = 6300)]
    rank_views_ms: u64,
    #[arg(long, env = "NAVI_EMULATOR_REFINE_VIEW_MS", default_value_t = 2000)]
    refine_view_ms: u64,
    #[arg(long, env = "NAVI_EMULATOR_VERIFY_MS", default_value_t = 3700)]
    verify_ms: u64,
    #[arg(long, env = "NAVI_EMULATOR_DESCRIBE_MS", default_value_t = 4600)]
    describe_ms: u64,
    /// Fraction of requests answered 429 with Retry-After.
    #[arg(long, env = "NAVI_EMULATOR_RATE_429", default_value_t = 0.0)]
    rate_429: f64,
    #[arg(long, env = "NAVI_EMULATOR_RATE_500", default_value_t = 0.0)]
    rate_500: f64,
    #[arg(long, env = "NAVI_EMULATOR_RATE_TIMEOUT", default_value_t = 0.0)]
    rate_timeout: f64,
    #[arg(long, env = "NAVI_EMULATOR_RATE_TRUNCATED", default_value_t = 0.0)]
    rate_truncated: f64,
    #[arg(long, env = "NAVI_EMULATOR_RATE_MALFORMED", default_value_t = 0.0)]
    rate_malformed: f64,
    #[arg(long, env = "NAVI_EMULATOR_RETRY_AFTER_MS", default_value_t = 1000)]
    retry_after_ms: u64,
    #[arg(long, env = "NAVI_EMULATOR_TIMEOUT_HANG_MS", default_value_t = 120_000)]
    timeout_hang_ms: u64,
    /// Requests per minute before 429s (0 = unlimited).
    #[arg(long, env = "NAVI_EMULATOR_REQUESTS_PER_MIN", default_value_t = 0)]
    requests_per_min: u32,
    /// Probability (0..1) that an answer is degraded.
    #[arg(long, env = "NAVI_EMULATOR_NOISE", default_value_t = 0.0)]
    noise: f64,
    #[arg(long, env = "NAVI_EMULATOR_SEED", default_value_t = 7)]
    seed: u64,
    #[arg(long, env = "NAVI_EMULATOR_MAX_BODY_BYTES", default_value_t = 32 * 1024 * 1024)]
    max_body_bytes: usize,
    /// Faults for the first requests, comma-separated (ok,429,500,timeout,truncated,malformed).
    #[arg(long, env = "NAVI_EMULATOR_SCRIPT", value_delimiter = ',')]
    script: Vec<Fault>,
    /// How answers are written (clean, fenced, prose, think, extra_keys, case, strings,
    /// trailing_commas, python, listed, bare_list, parts, two_objects, positional,
    /// verbose_think, reasoning_content, truncated, refusal, refusal_field, empty,
    /// rate_limited;
    /// `!` after a name keeps the style on repair turns). A request whose model id
    /// ends in `+<style>` gets that style.
    #[arg(long, env = "NAVI_EMULATOR_REPLY_STYLE", default_value = "clean")]
    reply_style: StyleSpec,
    /// Reply style per model id, comma-separated `model=style` (one backbone per
    /// style in a sweep).
    #[arg(long, env = "NAVI_EMULATOR_MODEL_STYLES", value_delimiter = ',', value_parser = model_style)]
    model_styles: Vec<(String, StyleSpec)>,
    /// Constrain reply styles by each request's `response_format` as providers do
    /// (strict `json_schema`: only the schema; `json_object`: one valid object).
    #[arg(long, env = "NAVI_EMULATOR_HONOUR_RESPONSE_FORMAT")]
    honour_response_format: bool,
    /// Perception service (gRPC URL) whose detections and scene labels navi-rules
    /// uses on the images of each request; without it answers are direction-only.
    #[arg(long, env = "NAVI_EMULATOR_PERCEPTION_URL")]
    perception: Option<String>,
    /// Perception backend to ask (empty: the server's default).
    #[arg(long, env = "NAVI_EMULATOR_PERCEPTION_BACKEND", default_value = "")]
    perception_backend: String,
    /// Check the arguments and the NAVI_* environment, print `config ok` and exit
    /// without serving (deployment checks).
    #[arg(long)]
    check_config: bool,
}

fn model_style(s: &str) -> Result<(String, StyleSpec), String> {
    let (model, style) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?} is not model=style"))?;
    Ok((model.trim().to_string(), style.parse()?))
}

/// Settings come from clap (`env = "NAVI_EMULATOR_*"`); any other `NAVI_EMULATOR_*`
/// variable, or one no Navi program reads, would be silently ignored: refuse them as
/// every service does. Other services' sections are theirs (one shell may start
/// several services).
fn check_env(src: &navi_service::EnvSource) -> anyhow::Result<()> {
    src.check_known()?;
    let section = src.section("EMULATOR");
    for arg in Args::command().get_arguments() {
        if let Some(key) = arg
            .get_env()
            .and_then(|v| v.to_str())
            .and_then(|v| v.strip_prefix("NAVI_EMULATOR_"))
        {
            section.accept(key);
        }
    }
    section.finish()?;
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    for (name, rate) in [
        ("rate-429", a.rate_429),
        ("rate-500", a.rate_500),
        ("rate-timeout", a.rate_timeout),
        ("rate-truncated", a.rate_truncated),
        ("rate-malformed", a.rate_malformed),
        ("noise", a.noise),
    ] {
        anyhow::ensure!(
            (0.0..=1.0).contains(&rate),
            "--{name} must be between 0 and 1"
        );
    }
    anyhow::ensure!(
        a.latency_scale >= 0.0,
        "--latency-scale must not be negative"
    );
    let src = navi_service::EnvSource::from_process()?;
    check_env(&src)?;
    let global = navi_service::GlobalConfig::from_source(&src)?;
    if a.check_config {
        println!("config ok");
        return Ok(());
    }
    let _telemetry = navi_service::telemetry::init(&global, "navi-vlm-emulator")?;
    let cfg = EmulatorConfig {
        model: a.model,
        latencies: Latencies {
            decompose: Duration::from_millis(a.decompose_ms),
            rank_views: Duration::from_millis(a.rank_views_ms),
            refine_view: Duration::from_millis(a.refine_view_ms),
            verify_progress: Duration::from_millis(a.verify_ms),
            describe: Duration::from_millis(a.describe_ms),
        },
        latency_scale: a.latency_scale,
        latency_jitter: a.latency_jitter,
        rate_429: a.rate_429,
        rate_500: a.rate_500,
        rate_timeout: a.rate_timeout,
        rate_truncated: a.rate_truncated,
        rate_malformed: a.rate_malformed,
        retry_after_ms: a.retry_after_ms,
        timeout_hang_ms: a.timeout_hang_ms,
        requests_per_min: a.requests_per_min,
        noise: a.noise,
        seed: a.seed,
        max_body_bytes: a.max_body_bytes,
        script: a.script,
        reply_style: a.reply_style,
        model_styles: a.model_styles.into_iter().collect(),
        honour_response_format: a.honour_response_format,
    };
    let listener = tokio::net::TcpListener::bind(a.listen).await?;
    tracing::info!(addr = %listener.local_addr()?, "vlm emulator listening");
    let evidence: std::sync::Arc<dyn navi_reasoning::rules::Evidence> = match &a.perception {
        Some(url) => std::sync::Arc::new(navi_reasoning::perception::PerceptionEvidence::new(
            navi_service::runner::connect_lazy(url)?,
            &a.perception_backend,
            a.max_body_bytes,
        )),
        None => std::sync::Arc::new(navi_reasoning::rules::NoEvidence),
    };
    serve(
        Emulator::with_evidence(cfg, evidence),
        listener,
        navi_service::shutdown_signal(),
    )
    .await?;
    Ok(())
}
