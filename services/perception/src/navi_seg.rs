//! `navi-seg`: the default backend, a small segmentation network with a room-type
//! head trained on the simulator and shipped as `assets/navi-seg/navi-seg.onnx` with
//! its model card `assets/navi-seg/model.json`.
//!
//! Contract: input `image` f32 `[B, 3, H, W]` RGB in [0, 1] (no mean/std), resized
//! from the request image with area interpolation; outputs (bound by the names the
//! card gives) `seg` f32 `[B, C, h, w]` class logits, class index = simulator label
//! value, and `room` f32 `[B, R]` room-type logits. Classes, room types and the input
//! size come from the card, never from code.

use crate::PerceptionError;
use crate::backend::{Backend, DetectOutput, Detection, LabelScore, SceneLabels};
use crate::lexicon::{self, Resolution};
use crate::mask::Mask;
use crate::segmentation::{LabelMap, softmax};
use navi_domain::RgbImage;
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Size};
use opencv::imgproc;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

pub const NAME: &str = "navi-seg";
pub const MODEL_FILE: &str = "navi-seg.onnx";
pub const CARD_FILE: &str = "model.json";
/// Bounds on what a model file may declare.
const MAX_MODEL_BYTES: u64 = 256 * 1024 * 1024;
const MAX_CARD_BYTES: u64 = 1024 * 1024;
const MAX_INPUT_SIDE: u32 = 1024;

#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct InputSpec {
    pub name: String,
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct OutputSpec {
    pub seg: String,
    pub room: String,
}

/// `model.json`: what the network is, as its trainer wrote it.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct ModelCard {
    pub name: String,
    #[serde(default)]
    pub version: serde_json::Value,
    pub input: InputSpec,
    pub outputs: OutputSpec,
    pub classes: Vec<String>,
    pub room_types: Vec<String>,
    #[serde(default)]
    pub metrics: serde_json::Value,
    #[serde(default)]
    pub training: serde_json::Value,
}

impl ModelCard {
    pub fn parse(bytes: &[u8]) -> Result<ModelCard, PerceptionError> {
        let card: ModelCard = serde_json::from_slice(bytes)
            .map_err(|e| PerceptionError::Model(format!("model card: {e}")))?;
        card.validate()?;
        Ok(card)
    }

    fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |m: String| Err(PerceptionError::Model(format!("model card: {m}")));
        let (w, h) = (self.input.width, self.input.height);
        if w == 0 || h == 0 || w > MAX_INPUT_SIDE || h > MAX_INPUT_SIDE {
            return bad(format!("input {w}x{h} outside 1..={MAX_INPUT_SIDE}"));
        }
        if self.classes.len() < 2 || self.classes.len() > 256 {
            return bad(format!("{} classes (2..=256)", self.classes.len()));
        }
        if !self.classes.iter().any(|c| c == "floor") {
            return bad("no \"floor\" class".into());
        }
        if self.room_types.is_empty() || self.room_types.len() > 256 {
            return bad(format!("{} room types (1..=256)", self.room_types.len()));
        }
        for (what, list) in [("class", &self.classes), ("room type", &self.room_types)] {
            let mut seen = std::collections::HashSet::new();
            if let Some(d) = list.iter().find(|c| !seen.insert(c.as_str())) {
                return bad(format!("duplicate {what} {d:?}"));
            }
        }
        Ok(())
    }

    /// Index of a class by name.
    pub fn class_index(&self, name: &str) -> Option<u8> {
        self.classes.iter().position(|c| c == name).map(|i| i as u8)
    }
}

/// Where the shipped model is looked for: `dir` as configured, resolved against the
/// current directory first, then against the workspace root this crate was built in
/// (so tests and `cargo run` find `assets/navi-seg` from any member directory).
pub fn resolve_dir(dir: &Path) -> PathBuf {
    if dir.is_absolute() || dir.join(CARD_FILE).exists() {
        return dir.to_path_buf();
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let built = root.join(dir);
    if built.join(CARD_FILE).exists() {
        built
    } else {
        dir.to_path_buf()
    }
}

/// The default model directory, relative to the workspace root.
pub const DEFAULT_DIR: &str = "assets/navi-seg";

/// Inference and post-processing settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NaviSegOptions {
    /// ONNX Runtime intra-op threads per session (1: inference stays on the worker).
    pub intra_threads: usize,
    /// Sessions (one per concurrent worker).
    pub sessions: usize,
    /// Smallest instance, as a fraction of the image area.
    pub min_instance_area: f32,
    /// At most this many instances per phrase and image (largest first).
    pub max_instances: usize,
    /// Smallest area fraction for an object to be listed in SceneLabels.
    pub min_object_area: f32,
    /// Share one inference between calls on the same images (off for benchmarks).
    pub share: bool,
}

impl Default for NaviSegOptions {
    fn default() -> Self {
        NaviSegOptions {
            intra_threads: 1,
            sessions: 1,
            min_instance_area: 0.002,
            max_instances: 16,
            min_object_area: 0.002,
            share: true,
        }
    }
}

/// Per image: the label map at the request image's size and the room distribution.
#[derive(Debug, Clone, PartialEq)]
pub struct SegOutput {
    pub labels: LabelMap,
    pub room_probs: Vec<f32>,
}

pub struct NaviSeg {
    card: ModelCard,
    sessions: Vec<Mutex<ort::session::Session>>,
    opts: NaviSegOptions,
    floor: u8,
    /// Classes a Detect phrase may name (void is never one).
    detectable: Vec<String>,
    recent: Mutex<VecDeque<Arc<Flight>>>,
    runs: AtomicU64,
    /// Evaluation-only: answers from the simulator's truth instead of the model.
    oracle: Option<Arc<dyn OracleLabels>>,
    oracle_misses: AtomicU64,
}

/// Evaluation-only ground truth of a frame (the error ladder's oracle perception):
/// the label map, in the model card's class indices (which are the simulator's
/// label values), at the image's size, and the room type by name. Implemented by
/// the in-process cluster over the simulator's store of rendered frames; never
/// configured by a served perception process.
pub trait OracleLabels: Send + Sync {
    fn lookup(&self, image: &RgbImage) -> Option<(Vec<u8>, Option<String>)>;
}

/// One batch's inference, shared by the requests that carry the same images: a scan
/// usually arrives as Detect, SceneLabels and FloorMask at once, and is segmented once.
struct Flight {
    key: u64,
    images: Vec<RgbImage>,
    result: OnceLock<Result<Arc<Vec<SegOutput>>, String>>,
}

/// Batches kept for sharing, and the largest batch kept (pixels).
const RECENT_BATCHES: usize = 4;
const MAX_SHARED_PIXELS: usize = 6 * 640 * 480;

fn batch_key(images: &[RgbImage]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for i in images {
        (i.width, i.height).hash(&mut h);
        i.data.hash(&mut h);
    }
    h.finish()
}

/// Sets an error on the flight if its leader leaves without a result (a panic), so
/// that followers never wait forever.
struct LeaderGuard<'a>(&'a Flight);

impl Drop for LeaderGuard<'_> {
    fn drop(&mut self) {
        let _ = self.0.result.set(Err("inference was abandoned".into()));
    }
}

impl std::fmt::Debug for NaviSeg {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NaviSeg")
            .field("card", &self.card.name)
            .field("sessions", &self.sessions.len())
            .finish()
    }
}

fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, PerceptionError> {
    let meta = std::fs::metadata(path)
        .map_err(|e| PerceptionError::Model(format!("{}: {e}", path.display())))?;
    if meta.len() > max {
        return Err(PerceptionError::Model(format!(
            "{} is {} bytes, more than {max}",
            path.display(),
            meta.len()
        )));
    }
    std::fs::read(path).map_err(|e| PerceptionError::Model(format!("{}: {e}", path.display())))
}

impl NaviSeg {
    /// Loads `navi-seg.onnx` and `model.json` from `dir` (see [`resolve_dir`]).
    pub fn load(dir: &Path, opts: NaviSegOptions) -> Result<NaviSeg, PerceptionError> {
        let dir = resolve_dir(dir);
        let card = ModelCard::parse(&read_bounded(&dir.join(CARD_FILE), MAX_CARD_BYTES)?)?;
        let model = read_bounded(&dir.join(MODEL_FILE), MAX_MODEL_BYTES)?;
        Self::from_parts(&model, card, opts)
    }

    /// A backend from model bytes and its card (tests, embedding).
    pub fn from_parts(
        model: &[u8],
        card: ModelCard,
        opts: NaviSegOptions,
    ) -> Result<NaviSeg, PerceptionError> {
        card.validate()?;
        let mut sessions = Vec::new();
        for _ in 0..opts.sessions.max(1) {
            let s = navi_vision::onnx::session_from_memory(model, opts.intra_threads.max(1))
                .map_err(|e| PerceptionError::Model(e.to_string()))?;
            sessions.push(Mutex::new(s));
        }
        {
            let s = sessions[0]
                .lock()
                .map_err(|_| PerceptionError::Internal("model session poisoned".into()))?;
            let has_in = s.inputs().iter().any(|i| i.name() == card.input.name);
            if !has_in {
                return Err(PerceptionError::Model(format!(
                    "model has no input {:?} (has {:?})",
                    card.input.name,
                    s.inputs().iter().map(|i| i.name()).collect::<Vec<_>>()
                )));
            }
            for want in [&card.outputs.seg, &card.outputs.room] {
                if !s.outputs().iter().any(|o| o.name() == want) {
                    return Err(PerceptionError::Model(format!(
                        "model has no output {want:?} (has {:?})",
                        s.outputs().iter().map(|o| o.name()).collect::<Vec<_>>()
                    )));
                }
            }
        }
        let floor = card
            .class_index("floor")
            .ok_or_else(|| PerceptionError::Model("no floor class".into()))?;
        let detectable = card
            .classes
            .iter()
            .filter(|c| *c != "void")
            .cloned()
            .collect();
        Ok(NaviSeg {
            card,
            sessions,
            opts,
            floor,
            detectable,
            recent: Mutex::new(VecDeque::new()),
            runs: AtomicU64::new(0),
            oracle: None,
            oracle_misses: AtomicU64::new(0),
        })
    }

    /// Answers from `oracle` instead of the model (the oracle-perception rung of the
    /// error ladder); an image the oracle does not know is segmented by the model
    /// and counted in [`NaviSeg::oracle_misses`].
    pub fn with_oracle(mut self, oracle: Arc<dyn OracleLabels>) -> Self {
        self.oracle = Some(oracle);
        self
    }

    /// Images the oracle did not know (segmented by the model instead).
    pub fn oracle_misses(&self) -> u64 {
        self.oracle_misses.load(Ordering::Relaxed)
    }

    /// The oracle's answer for one image, or `None` when it does not know it.
    fn oracle_answer(&self, img: &RgbImage) -> Option<SegOutput> {
        let oracle = self.oracle.as_ref()?;
        let known = oracle
            .lookup(img)
            .filter(|(labels, _)| labels.len() == img.width as usize * img.height as usize);
        let Some((labels, room)) = known else {
            self.oracle_misses.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        let n = self.card.room_types.len();
        let room_probs = match room
            .as_deref()
            .and_then(|r| self.card.room_types.iter().position(|t| t == r))
        {
            Some(i) => (0..n).map(|j| if j == i { 1.0 } else { 0.0 }).collect(),
            None => vec![1.0 / n.max(1) as f32; n],
        };
        let pixels = labels.len();
        Some(SegOutput {
            labels: LabelMap {
                width: img.width,
                height: img.height,
                labels,
                confidence: vec![1.0; pixels],
            },
            room_probs,
        })
    }

    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    pub fn options(&self) -> &NaviSegOptions {
        &self.opts
    }

    /// Batches segmented so far (shared calls count once).
    pub fn inference_runs(&self) -> u64 {
        self.runs.load(Ordering::Relaxed)
    }

    /// The input tensor of a batch: area-resized, RGB / 255, planar.
    pub fn preprocess(&self, images: &[RgbImage]) -> Result<Vec<f32>, PerceptionError> {
        let (w, h) = (
            self.card.input.width as usize,
            self.card.input.height as usize,
        );
        let plane = w * h;
        let mut out = vec![0f32; images.len() * 3 * plane];
        for (b, img) in images.iter().enumerate() {
            let resized = resize_area(img, w as u32, h as u32)?;
            let dst = &mut out[b * 3 * plane..(b + 1) * 3 * plane];
            for (p, px) in resized.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    dst[c * plane + p] = px[c] as f32 / 255.0;
                }
            }
        }
        Ok(out)
    }

    /// The raw model outputs for a batch, in one ORT call: seg logits `[B, C, h, w]`
    /// (with `h`, `w`) and room logits `[B, R]`.
    pub fn run_model(&self, input: Vec<f32>, batch: usize) -> Result<RawOutput, PerceptionError> {
        let (w, h) = (
            self.card.input.width as usize,
            self.card.input.height as usize,
        );
        let model = |e: ort::Error| PerceptionError::Model(e.to_string());
        let tensor = ort::value::Tensor::from_array(([batch, 3, h, w], input)).map_err(model)?;
        let mut session = self.session()?;
        let outputs = session
            .run(ort::inputs![self.card.input.name.as_str() => tensor])
            .map_err(model)?;
        let classes = self.card.classes.len();
        let rooms = self.card.room_types.len();
        let seg = outputs
            .get(&self.card.outputs.seg)
            .ok_or_else(|| PerceptionError::Model("no seg output".into()))?;
        let (shape, seg) = seg.try_extract_tensor::<f32>().map_err(model)?;
        let dims: Vec<i64> = shape.iter().copied().collect();
        if dims.len() != 4
            || dims[0] != batch as i64
            || dims[1] != classes as i64
            || dims[2] <= 0
            || dims[3] <= 0
            || dims[2] > MAX_INPUT_SIDE as i64
            || dims[3] > MAX_INPUT_SIDE as i64
        {
            return Err(PerceptionError::Model(format!(
                "seg output {dims:?}, expected [{batch}, {classes}, h, w]"
            )));
        }
        let room = outputs
            .get(&self.card.outputs.room)
            .ok_or_else(|| PerceptionError::Model("no room output".into()))?;
        let (rshape, room) = room.try_extract_tensor::<f32>().map_err(model)?;
        let rdims: Vec<i64> = rshape.iter().copied().collect();
        if rdims != [batch as i64, rooms as i64] {
            return Err(PerceptionError::Model(format!(
                "room output {rdims:?}, expected [{batch}, {rooms}]"
            )));
        }
        if seg.iter().chain(room.iter()).any(|v| !v.is_finite()) {
            return Err(PerceptionError::Model("model output is not finite".into()));
        }
        Ok(RawOutput {
            seg: seg.to_vec(),
            seg_h: dims[2] as usize,
            seg_w: dims[3] as usize,
            room: room.to_vec(),
        })
    }

    /// A free session, or the first one (the service's pool bounds concurrency to the
    /// number of sessions, so waiting here is rare).
    fn session(&self) -> Result<std::sync::MutexGuard<'_, ort::session::Session>, PerceptionError> {
        for s in &self.sessions {
            if let Ok(g) = s.try_lock() {
                return Ok(g);
            }
        }
        self.sessions[0]
            .lock()
            .map_err(|_| PerceptionError::Internal("model session poisoned".into()))
    }

    /// Segments a batch (one ORT call): label maps at each image's size and room
    /// distributions.
    pub fn infer(&self, images: &[RgbImage]) -> Result<Vec<SegOutput>, PerceptionError> {
        if images.is_empty() {
            return Ok(Vec::new());
        }
        if self.oracle.is_some() {
            // Known frames from the oracle, the others (one batch) from the model.
            let mut out: Vec<Option<SegOutput>> =
                images.iter().map(|i| self.oracle_answer(i)).collect();
            let unknown: Vec<RgbImage> = images
                .iter()
                .zip(&out)
                .filter(|(_, o)| o.is_none())
                .map(|(i, _)| i.clone())
                .collect();
            let mut model = if unknown.is_empty() {
                Vec::new()
            } else {
                self.runs.fetch_add(1, Ordering::Relaxed);
                let raw = self.run_model(self.preprocess(&unknown)?, unknown.len())?;
                self.postprocess(&unknown, raw)
            }
            .into_iter();
            for o in out.iter_mut().filter(|o| o.is_none()) {
                *o = model.next();
            }
            return out
                .into_iter()
                .map(|o| o.ok_or_else(|| PerceptionError::Internal("oracle batch".into())))
                .collect();
        }
        self.runs.fetch_add(1, Ordering::Relaxed);
        let input = self.preprocess(images)?;
        let raw = self.run_model(input, images.len())?;
        Ok(self.postprocess(images, raw))
    }

    /// [`NaviSeg::infer`], shared with concurrent and recent calls on the same images
    /// (compared in full, not by hash alone). Failures are not kept.
    pub fn infer_shared(
        &self,
        images: &[RgbImage],
    ) -> Result<Arc<Vec<SegOutput>>, PerceptionError> {
        let pixels: usize = images.iter().map(|i| i.data.len() / 3).sum();
        if !self.opts.share || pixels > MAX_SHARED_PIXELS {
            return Ok(Arc::new(self.infer(images)?));
        }
        let key = batch_key(images);
        let (flight, leader) = {
            let mut recent = self
                .recent
                .lock()
                .map_err(|_| PerceptionError::Internal("inference cache poisoned".into()))?;
            match recent
                .iter()
                .find(|f| f.key == key && f.images.as_slice() == images)
            {
                Some(f) => (f.clone(), false),
                None => {
                    let f = Arc::new(Flight {
                        key,
                        images: images.to_vec(),
                        result: OnceLock::new(),
                    });
                    recent.push_front(f.clone());
                    recent.truncate(RECENT_BATCHES);
                    (f, true)
                }
            }
        };
        if leader {
            let guard = LeaderGuard(&flight);
            let r = self.infer(images).map(Arc::new);
            let _ = flight
                .result
                .set(r.as_ref().map(Arc::clone).map_err(|e| e.to_string()));
            drop(guard);
            if r.is_err()
                && let Ok(mut recent) = self.recent.lock()
            {
                recent.retain(|f| !Arc::ptr_eq(f, &flight));
            }
            return r;
        }
        match flight.result.wait() {
            Ok(out) => Ok(out.clone()),
            Err(msg) => Err(PerceptionError::Model(msg.clone())),
        }
    }

    fn postprocess(&self, images: &[RgbImage], raw: RawOutput) -> Vec<SegOutput> {
        let classes = self.card.classes.len();
        let rooms = self.card.room_types.len();
        let plane = raw.seg_h * raw.seg_w;
        let mut seg = raw.seg;
        images
            .iter()
            .enumerate()
            .map(|(b, img)| {
                let scores = &mut seg[b * classes * plane..(b + 1) * classes * plane];
                SegOutput {
                    labels: LabelMap::from_logits_in_place(
                        scores, classes, raw.seg_h, raw.seg_w, img.width, img.height,
                    ),
                    room_probs: softmax(&raw.room[b * rooms..(b + 1) * rooms]),
                }
            })
            .collect()
    }

    fn min_area_px(&self, map: &LabelMap) -> usize {
        ((self.opts.min_instance_area as f64 * map.pixels() as f64).round() as usize).max(1)
    }

    /// Detections of already resolved phrases in segmented images.
    pub fn detections(
        &self,
        segs: &[SegOutput],
        resolved: &[(String, Vec<u8>)],
        min_score: f32,
    ) -> Result<Vec<Vec<Detection>>, PerceptionError> {
        segs.iter()
            .map(|s| {
                let mut out = Vec::new();
                for (phrase, classes) in resolved {
                    let mut found = Vec::new();
                    for &c in classes {
                        for inst in s.labels.instances(c, self.min_area_px(&s.labels))? {
                            if inst.score >= min_score {
                                found.push((c, inst));
                            }
                        }
                    }
                    found.sort_by_key(|f| std::cmp::Reverse(f.1.area_px));
                    found.truncate(self.opts.max_instances);
                    out.extend(found.into_iter().map(|(c, inst)| Detection {
                        phrase: phrase.clone(),
                        label: self.card.classes[c as usize].clone(),
                        score: inst.score,
                        box_px: inst.box_px,
                        mask: inst.mask,
                    }));
                }
                Ok(out)
            })
            .collect()
    }

    /// SceneLabels of one segmented image.
    pub fn labels_of(&self, s: &SegOutput) -> SceneLabels {
        let mut room_types: Vec<LabelScore> = self
            .card
            .room_types
            .iter()
            .zip(&s.room_probs)
            .map(|(r, p)| LabelScore {
                label: r.clone(),
                score: *p,
                area_fraction: 0.0,
            })
            .collect();
        room_types.sort_by(|a, b| b.score.total_cmp(&a.score));
        let n = s.labels.pixels().max(1) as f64;
        let mut objects: Vec<LabelScore> = s
            .labels
            .class_stats(self.card.classes.len())
            .into_iter()
            .enumerate()
            .filter(|(c, (count, _))| {
                *count > 0
                    && is_object(&self.card.classes[*c])
                    && *count as f64 / n >= self.opts.min_object_area as f64
            })
            .map(|(c, (count, sum))| LabelScore {
                label: self.card.classes[c].clone(),
                score: (sum / count as f64) as f32,
                area_fraction: (count as f64 / n) as f32,
            })
            .collect();
        objects.sort_by(|a, b| b.area_fraction.total_cmp(&a.area_fraction));
        SceneLabels {
            room_types,
            objects,
        }
    }
}

/// Structure classes are not "objects" of a scene.
fn is_object(class: &str) -> bool {
    !matches!(class, "void" | "floor" | "wall" | "ceiling")
}

/// Model outputs before post-processing.
#[derive(Debug, Clone)]
pub struct RawOutput {
    pub seg: Vec<f32>,
    pub seg_h: usize,
    pub seg_w: usize,
    pub room: Vec<f32>,
}

/// Area-interpolated resize of an RGB image to `w` x `h` (packed RGB bytes).
pub fn resize_area(img: &RgbImage, w: u32, h: u32) -> Result<Vec<u8>, PerceptionError> {
    if img.width == w && img.height == h {
        return Ok(img.data.clone());
    }
    let flat = Mat::from_slice(&img.data)?;
    let src = flat.reshape(3, img.height as i32)?;
    let mut dst = Mat::default();
    imgproc::resize(
        &src,
        &mut dst,
        Size::new(w as i32, h as i32),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )?;
    Ok(dst.data_bytes()?.to_vec())
}

/// Resolves phrases against a backend's classes: (phrase, class indices) for the
/// mapped ones, and the unmapped phrases.
pub fn resolve_phrases(
    phrases: &[String],
    known: &[String],
) -> (Vec<(String, Vec<u8>)>, Vec<String>) {
    let mut mapped = Vec::new();
    let mut unmapped = Vec::new();
    for p in phrases {
        match lexicon::resolve(p).restrict_to(known) {
            Resolution::Mapped { classes, .. } => {
                let idx = classes
                    .iter()
                    .filter_map(|c| known.iter().position(|k| k == c))
                    .map(|i| i as u8)
                    .collect();
                mapped.push((p.clone(), idx));
            }
            Resolution::Unmapped { .. } => unmapped.push(p.clone()),
        }
    }
    (mapped, unmapped)
}

impl Backend for NaviSeg {
    fn name(&self) -> &str {
        NAME
    }

    fn classes(&self) -> &[String] {
        &self.card.classes
    }

    fn detect(
        &self,
        images: &[RgbImage],
        phrases: &[String],
        min_score: f32,
    ) -> Result<DetectOutput, PerceptionError> {
        let (mapped, unmapped) = resolve_phrases(phrases, &self.detectable);
        // Class indices are positions in `detectable`; map them to the card's.
        let mapped: Vec<(String, Vec<u8>)> = mapped
            .into_iter()
            .map(|(p, idx)| {
                let cls = idx
                    .into_iter()
                    .filter_map(|i| self.card.class_index(&self.detectable[i as usize]))
                    .collect();
                (p, cls)
            })
            .collect();
        if mapped.is_empty() {
            return Ok(DetectOutput {
                per_image: vec![Vec::new(); images.len()],
                unmapped,
            });
        }
        let segs = self.infer_shared(images)?;
        Ok(DetectOutput {
            per_image: self.detections(&segs, &mapped, min_score)?,
            unmapped,
        })
    }

    fn floor_mask(&self, images: &[RgbImage]) -> Result<Vec<Mask>, PerceptionError> {
        Ok(self
            .infer_shared(images)?
            .iter()
            .map(|s| s.labels.mask_of(self.floor))
            .collect())
    }

    fn scene_labels(&self, images: &[RgbImage]) -> Result<Vec<SceneLabels>, PerceptionError> {
        Ok(self
            .infer_shared(images)?
            .iter()
            .map(|s| self.labels_of(s))
            .collect())
    }
}
