//! Perception's evaluator-side figures: segmentation quality on rendered val_unseen views, and
//! Detect latency. This module uses the simulator's label maps to score the model;
//! nothing here is on the serving path, and the labels never reach a backend.

use navi_domain::RgbImage;
use navi_perception::navi_seg::{NaviSeg, NaviSegOptions};
use navi_perception::{
    PerceptionConfig, PerceptionError, PerceptionService, Registry, serve_service,
};
use navi_proto::v1;
use navi_sim::benchmark::{self, Split};
use navi_world::{Pose, RenderConfig, Renderer};
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Bounds of the commands (each image costs a render and an inference).
pub const MAX_EVAL_IMAGES: usize = 20_000;
pub const MAX_BENCH_ITERS: usize = 10_000;
/// A scan: the batch the agent sends.
const BATCH: usize = 6;
/// Classes scored but left out of the mean: void (nothing drawn) and ceiling.
const NOT_IN_MEAN: [&str; 2] = ["void", "ceiling"];

/// Accumulated confusion counts over class indices.
#[derive(Debug, Clone)]
pub struct Confusion {
    classes: usize,
    /// `[truth * classes + predicted]`.
    counts: Vec<u64>,
}

impl Confusion {
    pub fn new(classes: usize) -> Self {
        Confusion {
            classes,
            counts: vec![0; classes * classes],
        }
    }

    pub fn add(&mut self, truth: &[u8], predicted: &[u8]) {
        for (t, p) in truth.iter().zip(predicted) {
            let (t, p) = (*t as usize, *p as usize);
            if t < self.classes && p < self.classes {
                self.counts[t * self.classes + p] += 1;
            }
        }
    }

    /// Pixels of class `c` in the truth.
    pub fn truth(&self, c: usize) -> u64 {
        (0..self.classes)
            .map(|p| self.counts[c * self.classes + p])
            .sum()
    }

    fn predicted(&self, c: usize) -> u64 {
        (0..self.classes)
            .map(|t| self.counts[t * self.classes + c])
            .sum()
    }

    /// IoU of class `c`, None when it is neither in the truth nor predicted.
    pub fn iou(&self, c: usize) -> Option<f64> {
        let tp = self.counts[c * self.classes + c];
        let union = self.truth(c) + self.predicted(c) - tp;
        (union > 0).then(|| tp as f64 / union as f64)
    }

    /// Correct pixels over all pixels whose truth is not `skip`.
    pub fn accuracy_without(&self, skip: usize) -> f64 {
        let mut correct = 0;
        let mut total = 0;
        for t in (0..self.classes).filter(|t| *t != skip) {
            correct += self.counts[t * self.classes + t];
            total += self.truth(t);
        }
        if total == 0 {
            0.0
        } else {
            correct as f64 / total as f64
        }
    }
}

/// Scores `seg` on `images` rendered views of val_unseen scenes (deterministic in
/// `seed`): mIoU over floor, wall, door and the object classes present in the truth
/// (void and ceiling reported, not averaged), per-class IoU, pixel accuracy and
/// room-type accuracy. With `plain_surfaces` every surface is painted in its texture's
/// mean colour ([`navi_world::World::plain_surfaces`]): the plainer-renderer style no
/// textured training view shows.
pub fn evaluate_model(
    seg: &NaviSeg,
    images: usize,
    seed: u64,
    plain_surfaces: bool,
) -> Result<Value, PerceptionError> {
    let images = images.clamp(1, MAX_EVAL_IMAGES);
    let card = seg.card().clone();
    let classes = card.classes.len();
    // The card's class index must be the simulator's label value.
    for (i, name) in card.classes.iter().enumerate() {
        let sim = navi_world::label_name(i as u8);
        if sim != name {
            return Err(PerceptionError::Model(format!(
                "class {i} is {name:?} in the model card but {sim:?} in the simulator"
            )));
        }
    }
    let split = Split::ValUnseen;
    let scenes = split.scenes() as usize;
    let per_scene = images.div_ceil(scenes);
    let cfg = RenderConfig::default();
    let mut confusion = Confusion::new(classes);
    let (mut room_total, mut room_correct) = (0usize, 0usize);
    let mut rooms_seen = std::collections::BTreeMap::<String, (usize, usize)>::new();
    let mut done = 0usize;
    let mut scenes_used = 0usize;
    let mut infer_s = 0f64;
    let started = Instant::now();
    for s in 0..scenes {
        if done >= images {
            break;
        }
        let scene = benchmark::scene_id(split, seed, s as u64);
        let mut world =
            benchmark::build_world(&scene).map_err(|e| PerceptionError::World(e.to_string()))?;
        if plain_surfaces {
            world.plain_surfaces();
        }
        let take = per_scene.min(images - done);
        let views = navi_world::sample_labelled_views(&world, take, seed ^ s as u64, &cfg)
            .map_err(|e| PerceptionError::World(e.to_string()))?;
        scenes_used += 1;
        for chunk in views.chunks(BATCH) {
            let rgb = chunk
                .iter()
                .map(|v| {
                    RgbImage::new(v.width as u32, v.height as u32, v.rgb.clone())
                        .map_err(|e| PerceptionError::Internal(e.to_string()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let t = Instant::now();
            let out = seg.infer(&rgb)?;
            infer_s += t.elapsed().as_secs_f64();
            for (v, o) in chunk.iter().zip(&out) {
                confusion.add(&v.labels, &o.labels.labels);
                if let Some(room) = v.room {
                    let truth = serde_json::to_value(room)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default();
                    let best = o
                        .room_probs
                        .iter()
                        .enumerate()
                        .max_by(|a, b| a.1.total_cmp(b.1))
                        .map(|(i, _)| card.room_types[i].clone())
                        .unwrap_or_default();
                    room_total += 1;
                    let hit = best == truth;
                    room_correct += hit as usize;
                    let e = rooms_seen.entry(truth).or_default();
                    e.0 += 1;
                    e.1 += hit as usize;
                }
            }
            done += chunk.len();
        }
    }
    let mut per_class = serde_json::Map::new();
    let mut pixels = serde_json::Map::new();
    let mut mean_of = Vec::new();
    let mut in_mean = Vec::new();
    for (c, name) in card.classes.iter().enumerate() {
        let Some(iou) = confusion.iou(c) else {
            continue;
        };
        per_class.insert(name.clone(), json!(round4(iou)));
        pixels.insert(name.clone(), json!(confusion.truth(c)));
        if confusion.truth(c) > 0 && !NOT_IN_MEAN.contains(&name.as_str()) {
            mean_of.push(iou);
            in_mean.push(name.clone());
        }
    }
    let miou = if mean_of.is_empty() {
        0.0
    } else {
        mean_of.iter().sum::<f64>() / mean_of.len() as f64
    };
    let per_room: serde_json::Map<String, Value> = rooms_seen
        .into_iter()
        .map(|(k, (n, hit))| {
            (
                k,
                json!({"views": n, "accuracy": round4(hit as f64 / n as f64)}),
            )
        })
        .collect();
    Ok(json!({
        "split": split.name(),
        "seed": seed,
        "plain_surfaces": plain_surfaces,
        "images": done,
        "scenes": scenes_used,
        "model": {"name": card.name, "version": card.version,
                  "input": [card.input.width, card.input.height]},
        "render": [cfg.width, cfg.height],
        "miou": round4(miou),
        "miou_classes": in_mean,
        "per_class": per_class,
        "truth_pixels": pixels,
        "pixel_accuracy": round4(confusion.accuracy_without(0)),
        "room_accuracy": if room_total == 0 { Value::Null } else {
            json!(round4(room_correct as f64 / room_total as f64))
        },
        "room_views": room_total,
        "per_room": per_room,
        "inference_ms_per_image": round4(infer_s * 1e3 / done.max(1) as f64),
        "wall_time_s": round4(started.elapsed().as_secs_f64()),
    }))
}

fn round4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

/// [`evaluate_model`] with the model in `model_dir` (the shipped one by default).
pub fn evaluate(
    model_dir: Option<&Path>,
    images: usize,
    seed: u64,
    plain_surfaces: bool,
) -> Result<Value, PerceptionError> {
    let dir = model_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PerceptionConfig::default().model_dir);
    let seg = NaviSeg::load(&dir, NaviSegOptions::default())?;
    evaluate_model(&seg, images, seed, plain_surfaces)
}

/// Six 224x224 views of one stop of a val_unseen scene, as the agent sends them.
pub fn scan_views(seed: u64) -> Result<Vec<v1::Image>, PerceptionError> {
    let scene = benchmark::scene_id(Split::ValUnseen, seed, 0);
    let world =
        benchmark::build_world(&scene).map_err(|e| PerceptionError::World(e.to_string()))?;
    let room = world
        .rooms()
        .first()
        .ok_or_else(|| PerceptionError::World("world without rooms".into()))?;
    let c = room.rect.center();
    let p = world
        .nav()
        .snap_to_navigable([c[0], 0.0, c[1]], 2.0)
        .ok_or_else(|| PerceptionError::World("no navigable point in the first room".into()))?;
    let mut r = Renderer::new(RenderConfig::default())
        .map_err(|e| PerceptionError::World(e.to_string()))?;
    Ok((0..BATCH)
        .map(|i| {
            let f = r.render(
                &world,
                &Pose::new(p[0], p[2], (60.0 * i as f32).to_radians()),
            );
            v1::Image {
                encoding: v1::ImageEncoding::RawRgb8 as i32,
                width: f.width as u32,
                height: f.height as u32,
                data: f.rgb.clone(),
            }
        })
        .collect())
}

/// On-CPU nanoseconds of the calling thread (Linux schedstat), if available.
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

/// On-CPU nanoseconds of every live thread of this process.
fn process_cpu_ns() -> Option<u64> {
    let mut total = 0u64;
    for t in std::fs::read_dir("/proc/self/task").ok()? {
        let path = t.ok()?.path().join("schedstat");
        if let Ok(s) = std::fs::read_to_string(path) {
            total += s.split_whitespace().next()?.parse::<u64>().ok()?;
        }
    }
    Some(total)
}

fn cpu_ms(a: Option<u64>, b: Option<u64>) -> Option<f64> {
    Some(b?.saturating_sub(a?) as f64 / 1e6)
}

/// The 1-minute load average (context for wall-clock figures).
fn load_average() -> Value {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map(|v| json!(v))
        .unwrap_or(Value::Null)
}

fn percentiles(mut ms: Vec<f64>) -> Value {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let i = ((ms.len() as f64 - 1.0) * q).round() as usize;
        round4(ms[i.min(ms.len() - 1)])
    };
    json!({"p50_ms": at(0.5), "p95_ms": at(0.95), "p99_ms": at(0.99),
           "mean_ms": round4(ms.iter().sum::<f64>() / ms.len() as f64), "n": ms.len()})
}

/// Latency of Detect for six 224x224 views on one core (one worker, one intra-op
/// thread): end to end over gRPC (loopback, raw RGB), the backend call alone
/// (preprocess, model, post-process) and the ONNX Runtime run alone.
pub async fn bench(model_dir: Option<&Path>, iters: usize) -> Result<Value, PerceptionError> {
    let iters = iters.clamp(1, MAX_BENCH_ITERS);
    let mut cfg = PerceptionConfig {
        workers: 1,
        intra_threads: 1,
        max_images: BATCH,
        ..PerceptionConfig::default()
    };
    if let Some(d) = model_dir {
        cfg.model_dir = d.to_path_buf();
    }
    cfg.server.max_message_bytes = 64 << 20;
    let seg = {
        // Every iteration sends the same six views: sharing would measure a cache.
        let opts = NaviSegOptions {
            share: false,
            ..cfg.navi_seg_options()
        };
        let dir = cfg.model_dir.clone();
        tokio::task::spawn_blocking(move || NaviSeg::load(&dir, opts))
            .await
            .map_err(|e| PerceptionError::Internal(e.to_string()))??
    };
    let seg = Arc::new(seg);
    let images = tokio::task::spawn_blocking(|| scan_views(2026))
        .await
        .map_err(|e| PerceptionError::Internal(e.to_string()))??;
    let phrases = vec!["doorway".to_string(), "the kitchen counter".to_string()];

    // In-process model alone, on a blocking thread.
    let load_before = load_average();
    let ((model_ms, model_cpu), (backend_ms, backend_cpu)) = {
        let seg = seg.clone();
        let rgb: Vec<RgbImage> = images
            .iter()
            .map(|i| RgbImage::new(i.width, i.height, i.data.clone()))
            .collect::<Result<_, _>>()
            .map_err(|e| PerceptionError::Internal(e.to_string()))?;
        let phrases = phrases.clone();
        type Times = (Vec<f64>, Vec<f64>);
        tokio::task::spawn_blocking(move || -> Result<(Times, Times), PerceptionError> {
            use navi_perception::Backend;
            let mut model = (Vec::with_capacity(iters), Vec::with_capacity(iters));
            let mut backend = (Vec::with_capacity(iters), Vec::with_capacity(iters));
            for k in 0..iters + 3 {
                let input = seg.preprocess(&rgb)?;
                let (t, c) = (Instant::now(), thread_cpu_ns());
                let _ = seg.run_model(input, rgb.len())?;
                let m = (t.elapsed().as_secs_f64() * 1e3, cpu_ms(c, thread_cpu_ns()));
                let (t, c) = (Instant::now(), thread_cpu_ns());
                let _ = seg.detect(&rgb, &phrases, 0.0)?;
                let b = (t.elapsed().as_secs_f64() * 1e3, cpu_ms(c, thread_cpu_ns()));
                if k >= 3 {
                    model.0.push(m.0);
                    backend.0.push(b.0);
                    if let (Some(mc), Some(bc)) = (m.1, b.1) {
                        model.1.push(mc);
                        backend.1.push(bc);
                    }
                }
            }
            Ok((model, backend))
        })
        .await
        .map_err(|e| PerceptionError::Internal(e.to_string()))??
    };

    // End to end over gRPC.
    let mut registry = Registry::new(navi_perception::navi_seg::NAME);
    registry.register(seg.clone())?;
    let svc = PerceptionService::with_registry(cfg.clone(), registry)?;
    let listener = navi_service::runner::bind(&cfg.server).await?;
    let addr = listener
        .local_addr()
        .map_err(|e| PerceptionError::Internal(e.to_string()))?;
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let server_cfg = cfg.server.clone();
    let server = tokio::spawn(async move {
        serve_service(svc, &server_cfg, listener, async {
            let _ = rx.await;
        })
        .await
    });
    let channel = navi_service::runner::endpoint(&format!("http://{addr}"))
        .map_err(|e| PerceptionError::Internal(e.to_string()))?
        .connect()
        .await
        .map_err(|e| PerceptionError::Internal(e.to_string()))?;
    let mut client = v1::perception_client::PerceptionClient::new(channel)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let mut grpc = Vec::with_capacity(iters);
    let mut detections = 0usize;
    let mut cpu_start = None;
    for k in 0..iters + 3 {
        if k == 3 {
            cpu_start = process_cpu_ns();
        }
        let req = v1::DetectRequest {
            images: images.clone(),
            phrases: phrases.clone(),
            backend: String::new(),
            min_score: 0.0,
        };
        let t = Instant::now();
        let resp = client
            .detect(req)
            .await
            .map_err(|s| PerceptionError::Internal(format!("detect: {s}")))?
            .into_inner();
        let ms = t.elapsed().as_secs_f64() * 1e3;
        if k >= 3 {
            grpc.push(ms);
            detections += resp
                .results
                .iter()
                .map(|r| r.detections.len())
                .sum::<usize>();
        }
    }
    // On-CPU time of every thread of this process (client and server) per call.
    let grpc_cpu = match (cpu_start, process_cpu_ns()) {
        (Some(a), Some(b)) => json!(round4(b.saturating_sub(a) as f64 / 1e6 / iters as f64)),
        _ => Value::Null,
    };
    let _ = tx.send(());
    server
        .await
        .map_err(|e| PerceptionError::Internal(e.to_string()))??;
    let card = seg.card();
    Ok(json!({
        "views": BATCH,
        "view_size": [images[0].width, images[0].height],
        "encoding": "raw_rgb8",
        "phrases": phrases,
        "iters": iters,
        "workers": 1,
        "intra_threads": 1,
        "model": {"name": card.name, "version": card.version,
                  "input": [card.input.width, card.input.height]},
        "grpc_detect": percentiles(grpc),
        "backend_detect": percentiles(backend_ms),
        "model_only": percentiles(model_ms),
        // Wall time includes waiting for a core on a busy machine; on-CPU time does not.
        "grpc_detect_cpu_ms_mean": grpc_cpu,
        "backend_detect_cpu": if backend_cpu.is_empty() { Value::Null } else { percentiles(backend_cpu) },
        "model_only_cpu": if model_cpu.is_empty() { Value::Null } else { percentiles(model_cpu) },
        "load_average": [load_before, load_average()],
        "detections_per_call": round4(detections as f64 / iters as f64),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confusion_iou_and_accuracy_by_hand() {
        // truth:     0 1 1 2 2 2
        // predicted: 0 1 2 2 2 1
        let mut c = Confusion::new(3);
        c.add(&[0, 1, 1, 2, 2, 2], &[0, 1, 2, 2, 2, 1]);
        // class 1: tp 1, truth 2, predicted 2 -> 1 / 3; class 2: tp 2, union 4 -> 0.5.
        assert!((c.iou(1).expect("iou") - 1.0 / 3.0).abs() < 1e-12);
        assert!((c.iou(2).expect("iou") - 0.5).abs() < 1e-12);
        assert_eq!(c.iou(0), Some(1.0));
        // Without class 0: 3 of 5 correct.
        assert!((c.accuracy_without(0) - 0.6).abs() < 1e-12);
        let empty = Confusion::new(2);
        assert_eq!(empty.iou(1), None);
    }

    #[test]
    fn percentiles_pick_ranks() {
        let v = percentiles((1..=100).map(f64::from).collect());
        assert_eq!(v["p50_ms"], 51.0);
        assert_eq!(v["p99_ms"], 99.0);
        assert_eq!(v["n"], 100);
    }
}
