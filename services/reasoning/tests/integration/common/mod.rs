//! What the integration tests share: the VLM emulator and the reasoning service
//! started in-process on port 0, backbones on the emulator, and request fixtures.
#![allow(dead_code)]

use navi_proto::v1;
use navi_proto::v1::reasoning_client::ReasoningClient;
use navi_reasoning::config::{BackboneConfig, ReasoningConfig};
use navi_reasoning::emulator::{Emulator, EmulatorConfig, Fault};
use std::sync::Arc;
use std::time::Duration;
use tonic::transport::Channel;

pub fn redis_url() -> String {
    std::env::var("NAVI_TEST_REDIS_URL").unwrap_or_else(|_| "redis://127.0.0.1:6379".into())
}

pub fn unique(test: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!("navi-test:reasoning:{test}:{}:{nanos}:", std::process::id())
}

pub struct Emu {
    pub base_url: String,
    pub state: Arc<Emulator>,
    _stop: tokio::sync::oneshot::Sender<()>,
}

pub async fn spawn_emulator(cfg: EmulatorConfig) -> Emu {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let state = Emulator::new(cfg);
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let s = state.clone();
    tokio::spawn(async move {
        navi_reasoning::emulator::serve(s, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("emulator");
    });
    Emu {
        base_url: format!("http://{addr}/v1"),
        state,
        _stop: tx,
    }
}

pub struct Svc {
    pub client: ReasoningClient<Channel>,
    _stop: tokio::sync::oneshot::Sender<()>,
}

pub async fn spawn_reasoning(config: ReasoningConfig) -> Svc {
    let listener = navi_service::runner::bind(&config.server)
        .await
        .expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_reasoning::run(config, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("serve");
    });
    let channel = tonic::transport::Endpoint::from_shared(addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    Svc {
        client: ReasoningClient::new(channel),
        _stop: tx,
    }
}

/// A backbone on the emulator with fast retries.
pub fn emu_backbone(name: &str, base_url: &str) -> BackboneConfig {
    let mut b = BackboneConfig::openai(name, base_url, "emulated-vlm");
    b.retry.backoff_base = Duration::from_millis(5);
    b.retry.backoff_max = Duration::from_millis(20);
    b.retry.max_attempts = 6;
    b.timeout = Duration::from_millis(2000);
    b.price_input_per_1k_usd = 0.001;
    b.price_output_per_1k_usd = 0.002;
    b
}

pub fn config(
    backbones: Vec<BackboneConfig>,
    redis: Option<String>,
    prefix: &str,
) -> ReasoningConfig {
    let mut c = ReasoningConfig::ephemeral();
    c.cache_enabled = redis.is_some();
    c.redis_url = redis;
    c.cache_prefix = prefix.to_string();
    c.backbones = backbones;
    c
}

pub fn fast_emulator(script: Vec<Fault>) -> EmulatorConfig {
    EmulatorConfig {
        retry_after_ms: 5,
        timeout_hang_ms: 3000,
        script,
        ..EmulatorConfig::default()
    }
}

pub fn image(shade: u8) -> v1::Image {
    v1::Image {
        encoding: v1::ImageEncoding::RawRgb8 as i32,
        width: 8,
        height: 6,
        data: vec![shade; 8 * 6 * 3],
    }
}

pub fn scan(shade: u8) -> v1::Scan {
    v1::Scan {
        views: (0..6)
            .map(|i| v1::View {
                image: Some(image(shade.wrapping_add(i as u8))),
                yaw_in_scan_deg: f64::from(i * 60),
            })
            .collect(),
    }
}

/// Three views at -30/0/+30 deg around a coarse pick at 60 deg.
pub fn refine_views(shade: u8) -> Vec<v1::View> {
    [30.0, 60.0, 90.0]
        .into_iter()
        .enumerate()
        .map(|(i, yaw)| v1::View {
            image: Some(image(shade.wrapping_add(i as u8))),
            yaw_in_scan_deg: yaw,
        })
        .collect()
}

pub fn left_goal() -> v1::SubGoal {
    v1::SubGoal {
        index: 0,
        text: "turn left into the kitchen".into(),
        completion: v1::CompletionType::RoomEnter as i32,
        entities: vec!["kitchen".into()],
        direction: v1::Direction::Left as i32,
        relation: "into".into(),
        ordinal: 0,
        visual_query: "kitchen".into(),
        terminal: false,
    }
}

pub const INSTRUCTION: &str = "Walk out of the bedroom and turn right. Go down the hallway past the plant and stop at the wooden door.";

/// The VerifyProgress request the full-path and reply-style tests send: the left-turn
/// sub-goal on a new place described as a kitchen.
pub fn verify_request(backbone: &str) -> v1::VerifyProgressRequest {
    v1::VerifyProgressRequest {
        backbone: backbone.into(),
        sub_goal: Some(left_goal()),
        association: v1::AssociationKind::New as i32,
        visit: Some(scan(30)),
        semantics: Some(v1::SemanticSignature {
            room_type: "kitchen".into(),
            room_confidence: 0.7,
            objects: vec!["stove".into()],
            description: String::new(),
        }),
        history: vec!["left the bedroom".into()],
    }
}
