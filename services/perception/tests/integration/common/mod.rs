//! Tiny navi-seg stand-ins with the shipped model's exact signature (input `image`
//! f32 [B,3,112,112]; outputs `seg_logits` [B,30,112,112], `room_logits` [B,12]),
//! their model cards, and the in-process server on port 0.

#![allow(dead_code)]

use navi_onnx_build::{Attr, Dim, ElemType, GraphBuilder};
use navi_perception::navi_seg::{InputSpec, ModelCard, OutputSpec};
use navi_perception::{NaviSeg, NaviSegOptions, PerceptionConfig, PerceptionService, Registry};
use navi_proto::v1;
use navi_proto::v1::perception_client::PerceptionClient;
use std::path::PathBuf;
use std::sync::Arc;
use tonic::transport::Channel;

pub const SIDE: i64 = 112;
pub const CLASSES: usize = 30;
pub const ROOMS: [&str; 12] = [
    "bedroom",
    "kitchen",
    "bathroom",
    "living_room",
    "dining_room",
    "hallway",
    "office",
    "library",
    "storage",
    "laundry",
    "entrance_hall",
    "stairs_landing",
];

pub const FLOOR: usize = 1;
pub const WALL: usize = 2;
pub const DOOR: usize = 4;
/// plant: 5 + its index in the simulator's categories.
pub const PLANT: usize = 18;

pub fn class_names() -> Vec<String> {
    (0..CLASSES as u8)
        .map(|l| navi_world::label_name(l).to_string())
        .collect()
}

pub fn card() -> ModelCard {
    ModelCard {
        name: "navi-seg".into(),
        version: serde_json::json!("test"),
        input: InputSpec {
            name: "image".into(),
            width: SIDE as u32,
            height: SIDE as u32,
        },
        outputs: OutputSpec {
            seg: "seg_logits".into(),
            room: "room_logits".into(),
        },
        classes: class_names(),
        room_types: ROOMS.iter().map(|s| s.to_string()).collect(),
        metrics: serde_json::json!({}),
        training: serde_json::json!({}),
    }
}

/// The graph: a k x k convolution to 30 logits per pixel, and global average
/// pooling + a linear layer to 12 room logits.
fn seg_model(
    k: i64,
    conv_w: Vec<f32>,
    conv_b: Vec<f32>,
    room_w: Vec<f32>,
    room_b: Vec<f32>,
) -> Vec<u8> {
    let batch = || Dim::Symbolic("batch");
    let c = CLASSES as i64;
    GraphBuilder::new("tiny_navi_seg", 17)
        .input(
            "image",
            ElemType::F32,
            &[batch(), 3.into(), SIDE.into(), SIDE.into()],
        )
        .weights_f32("conv_w", &[c, 3, k, k], conv_w)
        .weights_f32("conv_b", &[c], conv_b)
        .weights_f32("room_w", &[3, ROOMS.len() as i64], room_w)
        .weights_f32("room_b", &[ROOMS.len() as i64], room_b)
        .node(
            "Conv",
            &["image", "conv_w", "conv_b"],
            &["seg_logits"],
            &[
                ("kernel_shape", Attr::Ints(vec![k, k])),
                ("pads", Attr::Ints(vec![k / 2; 4])),
            ],
        )
        .node("GlobalAveragePool", &["image"], &["pooled"], &[])
        .node("Flatten", &["pooled"], &["flat"], &[("axis", Attr::Int(1))])
        .node("Gemm", &["flat", "room_w", "room_b"], &["room_logits"], &[])
        .output(
            "seg_logits",
            ElemType::F32,
            &[batch(), c.into(), SIDE.into(), SIDE.into()],
        )
        .output(
            "room_logits",
            ElemType::F32,
            &[batch(), (ROOMS.len() as i64).into()],
        )
        .build()
}

/// Random weights (3x3 convolution): the exact signature, meaningless numbers.
pub fn random_model(seed: u64) -> Vec<u8> {
    let c = CLASSES;
    seg_model(
        3,
        navi_onnx_build::random_weights(c * 27, seed, 1.0),
        navi_onnx_build::random_weights(c, seed + 1, 0.5),
        navi_onnx_build::random_weights(3 * ROOMS.len(), seed + 2, 1.0),
        navi_onnx_build::random_weights(ROOMS.len(), seed + 3, 0.5),
    )
}

/// A hand-set 1x1 model whose answer is known: red pixels are door, green plant,
/// blue floor, anything else wall; a red image is a kitchen, a blue one a bedroom.
pub fn colour_model() -> Vec<u8> {
    let mut w = vec![0f32; CLASSES * 3];
    let mut b = vec![-10f32; CLASSES];
    let mut set = |class: usize, rgb: [f32; 3], bias: f32| {
        w[class * 3..class * 3 + 3].copy_from_slice(&rgb);
        b[class] = bias;
    };
    set(DOOR, [20.0, -10.0, -10.0], 0.0);
    set(PLANT, [-10.0, 20.0, -10.0], 0.0);
    set(FLOOR, [-10.0, -10.0, 20.0], 0.0);
    set(WALL, [0.0, 0.0, 0.0], 2.0);
    let mut rw = vec![0f32; 3 * ROOMS.len()];
    rw[1] = 10.0; // red -> kitchen
    rw[2 * ROOMS.len()] = 10.0; // blue -> bedroom
    seg_model(1, w, b, rw, vec![0.0; ROOMS.len()])
}

/// A fresh directory holding `navi-seg.onnx` and `model.json`.
pub fn model_dir(test: &str, model: &[u8], card: &ModelCard) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "navi-perception-{test}-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    ));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("navi-seg.onnx"), model).expect("model");
    std::fs::write(
        dir.join("model.json"),
        serde_json::to_vec_pretty(card).expect("card json"),
    )
    .expect("card");
    dir
}

pub fn backend(model: &[u8]) -> NaviSeg {
    NaviSeg::from_parts(model, card(), NaviSegOptions::default()).expect("tiny model loads")
}

pub struct Handle {
    pub client: PerceptionClient<Channel>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Handle {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

/// The service over `registry`, on port 0, through the same `serve_service` the
/// binary's `run` uses.
pub async fn spawn_with(cfg: PerceptionConfig, registry: Registry) -> Handle {
    let svc = PerceptionService::with_registry(cfg, registry).expect("service");
    let server = svc.config().server.clone();
    let listener = navi_service::runner::bind(&server).await.expect("bind");
    let addr = format!("http://{}", listener.local_addr().expect("addr"));
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        navi_perception::serve_service(svc, &server, listener, async {
            let _ = rx.await;
        })
        .await
        .expect("perception serves");
    });
    let channel = navi_service::runner::endpoint(&addr)
        .expect("endpoint")
        .connect()
        .await
        .expect("connect");
    Handle {
        client: PerceptionClient::new(channel)
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20),
        stop: Some(tx),
    }
}

/// The service with one navi-seg backend from `model`.
pub async fn spawn_model(model: &[u8]) -> Handle {
    let mut r = Registry::new("navi-seg");
    r.register(Arc::new(backend(model))).expect("register");
    spawn_with(PerceptionConfig::default(), r).await
}

/// A `w` x `h` raw image of `bg` with filled rectangles `[x0, x1) x [y0, y1)`.
pub fn canvas(w: u32, h: u32, bg: [u8; 3], rects: &[([u32; 4], [u8; 3])]) -> Vec<u8> {
    let mut d = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let mut c = bg;
            for ([x0, y0, x1, y1], col) in rects {
                if x >= *x0 && x < *x1 && y >= *y0 && y < *y1 {
                    c = *col;
                }
            }
            d.extend_from_slice(&c);
        }
    }
    d
}

pub fn raw(w: u32, h: u32, data: Vec<u8>) -> v1::Image {
    v1::Image {
        encoding: v1::ImageEncoding::RawRgb8 as i32,
        width: w,
        height: h,
        data,
    }
}

pub fn png(w: u32, h: u32, data: Vec<u8>) -> v1::Image {
    let img = navi_domain::RgbImage::new(w, h, data).expect("rgb");
    navi_vision::encode_png(&img).expect("png").into()
}

pub const RED: [u8; 3] = [255, 0, 0];
pub const GREEN: [u8; 3] = [0, 255, 0];
pub const BLUE: [u8; 3] = [0, 0, 255];
pub const BLACK: [u8; 3] = [0, 0, 0];

pub fn mask_count(m: &v1::Mask) -> usize {
    m.bits.iter().map(|b| b.count_ones() as usize).sum()
}

pub fn mask_get(m: &v1::Mask, x: u32, y: u32) -> bool {
    let i = (y * m.width + x) as usize;
    m.bits[i / 8] & (0x80 >> (i % 8)) != 0
}
