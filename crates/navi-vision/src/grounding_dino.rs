//! Open-vocabulary detection with a user-supplied GroundingDINO ONNX export (the
//! 6-input export) and its BERT `vocab.txt`. Plain blocking API: run it on a blocking
//! pool.
//!
//! Model signature (checked when the model is loaded, inputs bound by name):
//! - `img` f32 [B,3,H,W], ImageNet-normalised RGB. H, W may be fixed by the export
//!   (the image is then stretched to them) or dynamic (the image is resized keeping its
//!   aspect ratio: shorter side [`GroundingDinoConfig::short_side_px`], longer side at
//!   most [`GroundingDinoConfig::long_side_max_px`], as upstream's 800 / 1333);
//! - `input_ids` i64 [B,L], `attention_mask` bool [B,L], `position_ids` i64 [B,L],
//!   `token_type_ids` i64 [B,L], `text_token_mask` bool [B,L,L] (the two masks may
//!   also be i64 0/1 in some exports; both are accepted);
//! - outputs `logits` [B,Q,T] (pre-sigmoid token logits, T >= L, Q = 900 and T = 256
//!   upstream; read from the output, not assumed) and `boxes` [B,Q,4] (cx, cy, w, h
//!   normalised to the image).
//!
//! Text: the phrases are written as the caption "cat . dog ." (lower-cased), BERT
//! word-piece tokenised with [CLS] and [SEP]. Position ids restart at 0 after each "."
//! and `text_token_mask` is block-diagonal per phrase (each phrase's tokens and its "."
//! attend to each other; [CLS] and [SEP] attend to themselves), as upstream's
//! sub-sentence mask. '.' and '?' are upstream's separators, so inside a phrase they
//! are replaced by spaces.
//!
//! Post-processing: per query, each phrase scores the highest sigmoid logit over its
//! tokens; the query's phrase is the best-scoring one, kept when that score exceeds both
//! the box threshold (0.35) and the text threshold (0.25). Boxes become pixels of the
//! original image (clipped to it), then greedy NMS runs per phrase.

use crate::VisionError;
use crate::onnx::{OnnxError, session_from_memory};
use crate::wordpiece::{CLS_TOKEN, SEP_TOKEN, WordPiece, WordPieceError};
use navi_domain::RgbImage;
use ort::value::{DynValue, Tensor, TensorElementType};
use std::ops::Range;
use std::path::Path;
use std::sync::Mutex;

/// Longest caption, tokens including [CLS] and [SEP] (upstream's maximum text length).
pub const MAX_TEXT_TOKENS: usize = 256;
/// Most phrases one call may ask for (each takes at least two tokens).
pub const MAX_PHRASES: usize = 127;
/// Most bytes of phrase text in one call.
pub const MAX_PHRASE_BYTES: usize = 32 * 1024;
/// Most images in one call.
pub const MAX_BATCH: usize = 16;
/// Largest model file accepted, bytes (the Swin-T export is about 700 MB).
pub const MAX_MODEL_BYTES: u64 = 2 * 1024 * 1024 * 1024;
/// Largest model input side accepted, pixels.
pub const MAX_INPUT_SIDE_PX: u32 = 2048;

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];
const SEPARATOR: &str = ".";

pub const INPUT_IMAGE: &str = "img";
pub const INPUT_IDS: &str = "input_ids";
pub const INPUT_ATTENTION_MASK: &str = "attention_mask";
pub const INPUT_POSITION_IDS: &str = "position_ids";
pub const INPUT_TOKEN_TYPE_IDS: &str = "token_type_ids";
pub const INPUT_TEXT_TOKEN_MASK: &str = "text_token_mask";
pub const OUTPUT_LOGITS: &str = "logits";
pub const OUTPUT_BOXES: &str = "boxes";

#[derive(Debug, thiserror::Error)]
pub enum GroundingDinoError {
    #[error(transparent)]
    Onnx(#[from] OnnxError),
    #[error("onnx runtime: {0}")]
    Runtime(String),
    #[error("vocabulary: {0}")]
    Vocabulary(#[from] WordPieceError),
    #[error("model lacks the input {name:?} (its inputs are {available:?})")]
    MissingInput {
        name: String,
        available: Vec<String>,
    },
    #[error("model lacks the output {name:?} (its outputs are {available:?})")]
    MissingOutput {
        name: String,
        available: Vec<String>,
    },
    #[error("model has the input {name:?}, which a GroundingDINO export does not")]
    UnexpectedInput { name: String },
    #[error("model input {name:?} is {found}, expected {expected}")]
    InputSignature {
        name: String,
        expected: String,
        found: String,
    },
    #[error("model output is malformed: {0}")]
    BadOutput(String),
    #[error("invalid grounding-dino config: {0}")]
    Config(String),
    #[error("model file {path}: {reason}")]
    ModelFile { path: String, reason: String },
    #[error("no phrases to detect")]
    NoPhrases,
    #[error("{count} phrases, more than the {max} allowed")]
    TooManyPhrases { count: usize, max: usize },
    #[error("phrase {index} ({phrase:?}) has no tokens")]
    EmptyPhrase { index: usize, phrase: String },
    #[error("phrases are {bytes} bytes, more than the {max} allowed")]
    PhrasesTooLong { bytes: usize, max: usize },
    #[error("caption is {tokens} tokens, more than the {max} allowed")]
    CaptionTooLong { tokens: usize, max: usize },
    #[error("{count} images, expected 1..={max}")]
    BatchSize { count: usize, max: usize },
    #[error(transparent)]
    Image(#[from] VisionError),
    #[error("model session lock poisoned")]
    Poisoned,
}

impl GroundingDinoError {
    /// Whether the caller's request is at fault (phrases, images), not the model.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Self::NoPhrases
                | Self::TooManyPhrases { .. }
                | Self::EmptyPhrase { .. }
                | Self::CaptionTooLong { .. }
                | Self::PhrasesTooLong { .. }
                | Self::BatchSize { .. }
                | Self::Vocabulary(WordPieceError::TextTooLong { .. })
        )
    }
}

impl From<ort::Error> for GroundingDinoError {
    fn from(e: ort::Error) -> Self {
        GroundingDinoError::Runtime(e.to_string())
    }
}

/// Thresholds, bounds and resizing. `Default` is upstream's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundingDinoConfig {
    /// A query is kept when its best phrase scores above this (0.35).
    pub box_threshold: f32,
    /// ... and above this (0.25).
    pub text_threshold: f32,
    /// Same-phrase boxes overlapping more than this IoU are suppressed (0.5).
    pub nms_iou: f32,
    /// Most detections returned per image, best first (100).
    pub max_detections: usize,
    /// Most phrases per call (32, at most [`MAX_PHRASES`]).
    pub max_phrases: usize,
    /// Longest caption in tokens (256, at most [`MAX_TEXT_TOKENS`]).
    pub max_text_tokens: usize,
    /// Shorter side of the model input when the export's H, W are dynamic (800).
    pub short_side_px: u32,
    /// Cap on the longer side in that case (1333).
    pub long_side_max_px: u32,
    /// Lower-case the caption (true: the upstream vocabulary is uncased).
    pub lower_case: bool,
    /// Intra-op threads of the session (1).
    pub threads: usize,
}

impl Default for GroundingDinoConfig {
    fn default() -> Self {
        GroundingDinoConfig {
            box_threshold: 0.35,
            text_threshold: 0.25,
            nms_iou: 0.5,
            max_detections: 100,
            max_phrases: 32,
            max_text_tokens: MAX_TEXT_TOKENS,
            short_side_px: 800,
            long_side_max_px: 1333,
            lower_case: true,
            threads: 1,
        }
    }
}

impl GroundingDinoConfig {
    pub fn validate(&self) -> Result<(), GroundingDinoError> {
        let bad = |m: String| Err(GroundingDinoError::Config(m));
        for (name, v) in [
            ("box_threshold", self.box_threshold),
            ("text_threshold", self.text_threshold),
            ("nms_iou", self.nms_iou),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(format!("{name} {v} outside [0, 1]"));
            }
        }
        if !(1..=1000).contains(&self.max_detections) {
            return bad(format!(
                "max_detections {} outside 1..=1000",
                self.max_detections
            ));
        }
        if !(1..=MAX_PHRASES).contains(&self.max_phrases) {
            return bad(format!(
                "max_phrases {} outside 1..={MAX_PHRASES}",
                self.max_phrases
            ));
        }
        if !(3..=MAX_TEXT_TOKENS).contains(&self.max_text_tokens) {
            return bad(format!(
                "max_text_tokens {} outside 3..={MAX_TEXT_TOKENS}",
                self.max_text_tokens
            ));
        }
        if self.short_side_px < 32
            || self.short_side_px > self.long_side_max_px
            || self.long_side_max_px > MAX_INPUT_SIDE_PX
        {
            return bad(format!(
                "sides {} / {} px: need 32 <= short <= long <= {MAX_INPUT_SIDE_PX}",
                self.short_side_px, self.long_side_max_px
            ));
        }
        if !(1..=64).contains(&self.threads) {
            return bad(format!("threads {} outside 1..=64", self.threads));
        }
        Ok(())
    }
}

/// An axis-aligned box in pixels of an image, origin top-left.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelBox {
    pub x_min: f32,
    pub y_min: f32,
    pub x_max: f32,
    pub y_max: f32,
}

impl PixelBox {
    pub fn width(&self) -> f32 {
        (self.x_max - self.x_min).max(0.0)
    }

    pub fn height(&self) -> f32 {
        (self.y_max - self.y_min).max(0.0)
    }

    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }

    /// Intersection over union (0 when both are empty).
    pub fn iou(&self, other: &PixelBox) -> f32 {
        let w = (self.x_max.min(other.x_max) - self.x_min.max(other.x_min)).max(0.0);
        let h = (self.y_max.min(other.y_max) - self.y_min.max(other.y_min)).max(0.0);
        let inter = w * h;
        let union = self.area() + other.area() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// Whether the box is finite, non-empty and inside a `width` x `height` image.
    pub fn is_inside(&self, width: u32, height: u32) -> bool {
        [self.x_min, self.y_min, self.x_max, self.y_max]
            .iter()
            .all(|v| v.is_finite())
            && self.x_min >= 0.0
            && self.y_min >= 0.0
            && self.x_max <= width as f32
            && self.y_max <= height as f32
            && self.x_min < self.x_max
            && self.y_min < self.y_max
    }
}

/// One detection: which phrase, how sure, where.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundedDetection {
    /// Index into the phrases of the call.
    pub phrase_index: usize,
    /// The phrase as the caller wrote it (trimmed).
    pub phrase: String,
    /// Sigmoid score of the phrase's best token, in (0, 1).
    pub score: f32,
    pub bbox: PixelBox,
}

/// The text inputs of one caption (batch of one), flattened row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct TextInputs {
    /// The caption as tokenised ("cat . dog .").
    pub caption: String,
    pub tokens: Vec<String>,
    pub input_ids: Vec<i64>,
    pub attention_mask: Vec<bool>,
    pub position_ids: Vec<i64>,
    pub token_type_ids: Vec<i64>,
    /// [L, L].
    pub text_token_mask: Vec<bool>,
    /// Token positions of each phrase, without its "." separator.
    pub phrase_tokens: Vec<Range<usize>>,
    /// The phrases as the caller wrote them (trimmed).
    pub phrases: Vec<String>,
}

impl TextInputs {
    /// L, tokens including [CLS] and [SEP].
    pub fn len(&self) -> usize {
        self.input_ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.input_ids.is_empty()
    }
}

/// Builds the caption and the five text inputs for `phrases`.
pub fn encode_phrases<S: AsRef<str>>(
    tokenizer: &WordPiece,
    phrases: &[S],
    max_phrases: usize,
    max_tokens: usize,
) -> Result<TextInputs, GroundingDinoError> {
    if phrases.is_empty() {
        return Err(GroundingDinoError::NoPhrases);
    }
    if phrases.len() > max_phrases {
        return Err(GroundingDinoError::TooManyPhrases {
            count: phrases.len(),
            max: max_phrases,
        });
    }
    let total_bytes: usize = phrases.iter().map(|p| p.as_ref().len()).sum();
    if total_bytes > MAX_PHRASE_BYTES {
        return Err(GroundingDinoError::PhrasesTooLong {
            bytes: total_bytes,
            max: MAX_PHRASE_BYTES,
        });
    }
    let cls = tokenizer.require(CLS_TOKEN)? as i64;
    let sep = tokenizer.require(SEP_TOKEN)? as i64;
    let dot = tokenizer.require(SEPARATOR)? as i64;
    let mut parsed = Vec::with_capacity(phrases.len());
    for (index, phrase) in phrases.iter().enumerate() {
        let original = phrase.as_ref().trim();
        let cleaned: String = original
            .chars()
            .map(|c| if c == '.' || c == '?' { ' ' } else { c })
            .collect();
        let cleaned = cleaned.split_whitespace().collect::<Vec<_>>().join(" ");
        let pieces = tokenizer.pieces(&cleaned)?;
        if pieces.is_empty() {
            return Err(GroundingDinoError::EmptyPhrase {
                index,
                phrase: original.to_string(),
            });
        }
        parsed.push((original.to_string(), cleaned, pieces));
    }
    let total = 2 + parsed.iter().map(|(_, _, p)| p.len() + 1).sum::<usize>();
    if total > max_tokens {
        return Err(GroundingDinoError::CaptionTooLong {
            tokens: total,
            max: max_tokens,
        });
    }
    let mut tokens = Vec::with_capacity(total);
    let mut ids = Vec::with_capacity(total);
    let mut position_ids = Vec::with_capacity(total);
    tokens.push(CLS_TOKEN.to_string());
    ids.push(cls);
    position_ids.push(0i64);
    let mut blocks: Vec<Range<usize>> = Vec::with_capacity(parsed.len());
    let mut phrase_tokens = Vec::with_capacity(parsed.len());
    let mut caption_parts = Vec::with_capacity(parsed.len());
    let mut kept = Vec::with_capacity(parsed.len());
    for (original, cleaned, pieces) in parsed {
        let start = ids.len();
        for (k, p) in pieces.iter().enumerate() {
            ids.push(p.id as i64);
            tokens.push(p.text.clone());
            position_ids.push(k as i64);
        }
        phrase_tokens.push(start..ids.len());
        ids.push(dot);
        tokens.push(SEPARATOR.to_string());
        position_ids.push(pieces.len() as i64);
        blocks.push(start..ids.len());
        caption_parts.push(if tokenizer.lower_case() {
            cleaned.to_lowercase()
        } else {
            cleaned
        });
        kept.push(original);
    }
    ids.push(sep);
    tokens.push(SEP_TOKEN.to_string());
    position_ids.push(0);
    let l = ids.len();
    let mut mask = vec![false; l * l];
    for i in 0..l {
        mask[i * l + i] = true;
    }
    for b in &blocks {
        for i in b.clone() {
            for j in b.clone() {
                mask[i * l + j] = true;
            }
        }
    }
    Ok(TextInputs {
        caption: caption_parts
            .iter()
            .map(|p| format!("{p} ."))
            .collect::<Vec<_>>()
            .join(" "),
        tokens,
        input_ids: ids,
        attention_mask: vec![true; l],
        position_ids,
        token_type_ids: vec![0; l],
        text_token_mask: mask,
        phrase_tokens,
        phrases: kept,
    })
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Selects detections from one image's outputs: `logits` [Q, T] and `boxes` [Q, 4]
/// (normalised cx, cy, w, h), for an original image of `width` x `height` pixels.
/// Thresholds, NMS and the detection bound come from `config`. `slots` (T) must be at
/// least `text.len()`, otherwise nothing is selected.
pub fn select_detections(
    logits: &[f32],
    slots: usize,
    boxes: &[f32],
    text: &TextInputs,
    width: u32,
    height: u32,
    config: &GroundingDinoConfig,
) -> Vec<GroundedDetection> {
    let queries = boxes.len() / 4;
    if slots < text.len() {
        // The logits cannot cover the caption; `GroundingDino` reports this as an error.
        return Vec::new();
    }
    let mut found = Vec::new();
    for q in 0..queries.min(logits.len() / slots.max(1)) {
        let row = &logits[q * slots..(q + 1) * slots];
        let mut best: Option<(usize, f32)> = None;
        for (p, range) in text.phrase_tokens.iter().enumerate() {
            let m = row[range.clone()]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
            if m.is_nan() {
                continue;
            }
            if best.is_none_or(|(_, b)| m > b) {
                best = Some((p, m));
            }
        }
        let Some((p, logit)) = best else { continue };
        let score = sigmoid(logit);
        if !(score > config.box_threshold && score > config.text_threshold) {
            continue;
        }
        let b = &boxes[q * 4..q * 4 + 4];
        if b.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let (w, h) = (width as f32, height as f32);
        let bbox = PixelBox {
            x_min: ((b[0] - b[2] / 2.0) * w).clamp(0.0, w),
            y_min: ((b[1] - b[3] / 2.0) * h).clamp(0.0, h),
            x_max: ((b[0] + b[2] / 2.0) * w).clamp(0.0, w),
            y_max: ((b[1] + b[3] / 2.0) * h).clamp(0.0, h),
        };
        if bbox.width() <= 0.0 || bbox.height() <= 0.0 {
            continue;
        }
        found.push(GroundedDetection {
            phrase_index: p,
            phrase: text.phrases[p].clone(),
            score,
            bbox,
        });
    }
    let mut kept = nms_per_phrase(found, config.nms_iou);
    kept.truncate(config.max_detections);
    kept
}

/// Greedy non-maximum suppression within each phrase: best score first, a box is
/// dropped when its IoU with a kept box of the same phrase exceeds `iou`. The result
/// is sorted by score, best first.
pub fn nms_per_phrase(mut dets: Vec<GroundedDetection>, iou: f32) -> Vec<GroundedDetection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<GroundedDetection> = Vec::with_capacity(dets.len());
    for d in dets {
        let suppressed = kept
            .iter()
            .any(|k| k.phrase_index == d.phrase_index && k.bbox.iou(&d.bbox) > iou);
        if !suppressed {
            kept.push(d);
        }
    }
    kept
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MaskType {
    Bool,
    I64,
}

/// A loaded GroundingDINO export with its vocabulary.
pub struct GroundingDino {
    session: Mutex<ort::session::Session>,
    tokenizer: WordPiece,
    config: GroundingDinoConfig,
    /// Fixed (H, W) of `img`, if the export fixes them.
    fixed_hw: Option<(u32, u32)>,
    /// Fixed batch size, if the export fixes it.
    fixed_batch: Option<usize>,
    attention_mask_type: MaskType,
    text_mask_type: MaskType,
}

impl std::fmt::Debug for GroundingDino {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GroundingDino")
            .field("config", &self.config)
            .field("fixed_hw", &self.fixed_hw)
            .field("fixed_batch", &self.fixed_batch)
            .field("vocabulary", &self.tokenizer.len())
            .finish_non_exhaustive()
    }
}

fn type_name(t: &ort::value::ValueType) -> String {
    t.to_string()
}

impl GroundingDino {
    /// Loads the export from bytes and the vocabulary from the text of `vocab.txt`.
    pub fn new(
        model: &[u8],
        vocab_txt: &str,
        config: GroundingDinoConfig,
    ) -> Result<Self, GroundingDinoError> {
        config.validate()?;
        let tokenizer = WordPiece::from_vocab_txt(vocab_txt, config.lower_case)?;
        for t in [CLS_TOKEN, SEP_TOKEN, SEPARATOR] {
            tokenizer.require(t)?;
        }
        let session = session_from_memory(model, config.threads)?;
        let available: Vec<String> = session
            .inputs()
            .iter()
            .map(|i| i.name().to_string())
            .collect();
        let find = |name: &str| {
            session
                .inputs()
                .iter()
                .find(|i| i.name() == name)
                .ok_or_else(|| GroundingDinoError::MissingInput {
                    name: name.to_string(),
                    available: available.clone(),
                })
        };
        let signature = |name: &str, expected: &str, found: &ort::value::ValueType| {
            GroundingDinoError::InputSignature {
                name: name.to_string(),
                expected: expected.to_string(),
                found: type_name(found),
            }
        };
        let img = find(INPUT_IMAGE)?;
        let img_shape: Vec<i64> = match img.dtype() {
            t @ ort::value::ValueType::Tensor { ty, shape, .. } => {
                if *ty != TensorElementType::Float32 || shape.len() != 4 {
                    return Err(signature(INPUT_IMAGE, "f32 [B,3,H,W]", t));
                }
                shape.to_vec()
            }
            t => return Err(signature(INPUT_IMAGE, "f32 [B,3,H,W]", t)),
        };
        if img_shape[1] > 0 && img_shape[1] != 3 {
            return Err(signature(INPUT_IMAGE, "f32 [B,3,H,W]", img.dtype()));
        }
        let fixed_hw = if img_shape[2] > 0 && img_shape[3] > 0 {
            let (h, w) = (img_shape[2] as u32, img_shape[3] as u32);
            if h > MAX_INPUT_SIDE_PX || w > MAX_INPUT_SIDE_PX {
                return Err(GroundingDinoError::Config(format!(
                    "model input {w}x{h} is larger than {MAX_INPUT_SIDE_PX} px a side"
                )));
            }
            Some((h, w))
        } else {
            None
        };
        let mut batch_dims = vec![img_shape[0]];
        let mut check = |name: &str, rank: usize, allow_bool: bool| {
            let input = find(name)?;
            let expected = if allow_bool {
                format!("bool (or i64) of rank {rank}")
            } else {
                format!("i64 of rank {rank}")
            };
            match input.dtype() {
                ort::value::ValueType::Tensor { ty, shape, .. } if shape.len() == rank => {
                    batch_dims.push(shape[0]);
                    match ty {
                        TensorElementType::Int64 => Ok(MaskType::I64),
                        TensorElementType::Bool if allow_bool => Ok(MaskType::Bool),
                        _ => Err(signature(name, &expected, input.dtype())),
                    }
                }
                t => Err(signature(name, &expected, t)),
            }
        };
        check(INPUT_IDS, 2, false)?;
        let attention_mask_type = check(INPUT_ATTENTION_MASK, 2, true)?;
        check(INPUT_POSITION_IDS, 2, false)?;
        check(INPUT_TOKEN_TYPE_IDS, 2, false)?;
        let text_mask_type = check(INPUT_TEXT_TOKEN_MASK, 3, true)?;
        let known = [
            INPUT_IMAGE,
            INPUT_IDS,
            INPUT_ATTENTION_MASK,
            INPUT_POSITION_IDS,
            INPUT_TOKEN_TYPE_IDS,
            INPUT_TEXT_TOKEN_MASK,
        ];
        if let Some(extra) = available.iter().find(|n| !known.contains(&n.as_str())) {
            return Err(GroundingDinoError::UnexpectedInput {
                name: extra.clone(),
            });
        }
        let outputs: Vec<String> = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        for name in [OUTPUT_LOGITS, OUTPUT_BOXES] {
            if !outputs.iter().any(|o| o == name) {
                return Err(GroundingDinoError::MissingOutput {
                    name: name.to_string(),
                    available: outputs,
                });
            }
        }
        let fixed_batch = batch_dims.iter().find(|d| **d > 0).map(|d| *d as usize);
        if fixed_batch.is_some_and(|b| b > MAX_BATCH) {
            return Err(GroundingDinoError::Config(format!(
                "model fixes a batch of {fixed_batch:?}, more than {MAX_BATCH}"
            )));
        }
        Ok(GroundingDino {
            session: Mutex::new(session),
            tokenizer,
            config,
            fixed_hw,
            fixed_batch,
            attention_mask_type,
            text_mask_type,
        })
    }

    /// Reads the model (at most [`MAX_MODEL_BYTES`]) and the vocabulary from files.
    pub fn from_files(
        model: &Path,
        vocab: &Path,
        config: GroundingDinoConfig,
    ) -> Result<Self, GroundingDinoError> {
        let read = |path: &Path, max: u64| -> Result<Vec<u8>, GroundingDinoError> {
            let file_err = |reason: String| GroundingDinoError::ModelFile {
                path: path.display().to_string(),
                reason,
            };
            let size = std::fs::metadata(path)
                .map_err(|e| file_err(e.to_string()))?
                .len();
            if size > max {
                return Err(file_err(format!("{size} bytes, more than the {max} limit")));
            }
            std::fs::read(path).map_err(|e| file_err(e.to_string()))
        };
        let model_bytes = read(model, MAX_MODEL_BYTES)?;
        let vocab_bytes = read(vocab, crate::wordpiece::MAX_VOCAB_BYTES as u64)?;
        let vocab_txt =
            String::from_utf8(vocab_bytes).map_err(|_| GroundingDinoError::ModelFile {
                path: vocab.display().to_string(),
                reason: "not UTF-8".into(),
            })?;
        Self::new(&model_bytes, &vocab_txt, config)
    }

    pub fn config(&self) -> &GroundingDinoConfig {
        &self.config
    }

    pub fn tokenizer(&self) -> &WordPiece {
        &self.tokenizer
    }

    /// The text inputs this model would get for `phrases` (bounded by the config).
    pub fn encode(&self, phrases: &[impl AsRef<str>]) -> Result<TextInputs, GroundingDinoError> {
        encode_phrases(
            &self.tokenizer,
            phrases,
            self.config.max_phrases,
            self.config.max_text_tokens,
        )
    }

    /// The model input size (width, height) for an image of `width` x `height`.
    pub fn input_size(&self, width: u32, height: u32) -> (u32, u32) {
        if let Some((h, w)) = self.fixed_hw {
            return (w, h);
        }
        let (short, max) = (
            self.config.short_side_px as f64,
            self.config.long_side_max_px as f64,
        );
        let (w, h) = (width.max(1) as f64, height.max(1) as f64);
        let (lo, hi) = (w.min(h), w.max(h));
        let size = if hi / lo * short > max {
            (max * lo / hi).round()
        } else {
            short
        };
        let (ow, oh) = if w < h {
            (size, (size * h / w).floor())
        } else {
            ((size * w / h).floor(), size)
        };
        (
            (ow as u32).clamp(1, MAX_INPUT_SIDE_PX),
            (oh as u32).clamp(1, MAX_INPUT_SIDE_PX),
        )
    }

    /// Detects `phrases` in `image`.
    pub fn detect(
        &self,
        image: &RgbImage,
        phrases: &[impl AsRef<str>],
    ) -> Result<Vec<GroundedDetection>, GroundingDinoError> {
        let mut all = self.detect_batch(std::slice::from_ref(image), phrases)?;
        Ok(all.pop().unwrap_or_default())
    }

    /// Detects `phrases` in each of `images` (1..=[`MAX_BATCH`]); one result per image,
    /// same order. Images of one size go through the model as one batch when the export
    /// allows it.
    pub fn detect_batch(
        &self,
        images: &[RgbImage],
        phrases: &[impl AsRef<str>],
    ) -> Result<Vec<Vec<GroundedDetection>>, GroundingDinoError> {
        if images.is_empty() || images.len() > MAX_BATCH {
            return Err(GroundingDinoError::BatchSize {
                count: images.len(),
                max: MAX_BATCH,
            });
        }
        let text = self.encode(phrases)?;
        let same_size = images
            .iter()
            .all(|i| (i.width, i.height) == (images[0].width, images[0].height));
        let chunk = match (same_size, self.fixed_batch) {
            (false, _) => 1,
            (true, Some(b)) => b,
            (true, None) => images.len(),
        };
        let mut out = Vec::with_capacity(images.len());
        for group in images.chunks(chunk) {
            out.extend(self.run(group, &text)?);
        }
        Ok(out)
    }

    fn image_tensor(
        &self,
        images: &[RgbImage],
    ) -> Result<(Vec<f32>, u32, u32), GroundingDinoError> {
        let (w, h) = self.input_size(images[0].width, images[0].height);
        let plane = (w * h) as usize;
        let mut data = vec![0f32; images.len() * 3 * plane];
        for (b, img) in images.iter().enumerate() {
            let resized = crate::image::resize_rgb(img, w, h)?;
            let base = b * 3 * plane;
            for (i, px) in resized.data.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    data[base + c * plane + i] = (px[c] as f32 / 255.0 - MEAN[c]) / STD[c];
                }
            }
        }
        Ok((data, w, h))
    }

    fn mask_value(kind: MaskType, shape: Vec<usize>, v: Vec<bool>) -> Result<DynValue, ort::Error> {
        Ok(match kind {
            MaskType::Bool => Tensor::from_array((shape, v))?.into_dyn(),
            MaskType::I64 => {
                Tensor::from_array((shape, v.into_iter().map(i64::from).collect::<Vec<_>>()))?
                    .into_dyn()
            }
        })
    }

    fn run(
        &self,
        images: &[RgbImage],
        text: &TextInputs,
    ) -> Result<Vec<Vec<GroundedDetection>>, GroundingDinoError> {
        // A fixed batch larger than the group is filled with copies of its last image,
        // whose results are dropped.
        let b = self.fixed_batch.unwrap_or(images.len()).max(images.len());
        let l = text.len();
        let (mut pixels, w, h) = self.image_tensor(images)?;
        let per_image = pixels.len() / images.len();
        let last = pixels[pixels.len() - per_image..].to_vec();
        for _ in images.len()..b {
            pixels.extend_from_slice(&last);
        }
        let rep = |v: &[i64]| v.repeat(b);
        let inputs: Vec<(String, DynValue)> = vec![
            (
                INPUT_IMAGE.into(),
                Tensor::from_array(([b, 3, h as usize, w as usize], pixels))?.into_dyn(),
            ),
            (
                INPUT_IDS.into(),
                Tensor::from_array(([b, l], rep(&text.input_ids)))?.into_dyn(),
            ),
            (
                INPUT_ATTENTION_MASK.into(),
                Self::mask_value(
                    self.attention_mask_type,
                    vec![b, l],
                    text.attention_mask.repeat(b),
                )?,
            ),
            (
                INPUT_POSITION_IDS.into(),
                Tensor::from_array(([b, l], rep(&text.position_ids)))?.into_dyn(),
            ),
            (
                INPUT_TOKEN_TYPE_IDS.into(),
                Tensor::from_array(([b, l], rep(&text.token_type_ids)))?.into_dyn(),
            ),
            (
                INPUT_TEXT_TOKEN_MASK.into(),
                Self::mask_value(
                    self.text_mask_type,
                    vec![b, l, l],
                    text.text_token_mask.repeat(b),
                )?,
            ),
        ];
        let mut session = self
            .session
            .lock()
            .map_err(|_| GroundingDinoError::Poisoned)?;
        let outputs = session.run(inputs)?;
        let get = |name: &str| {
            outputs
                .get(name)
                .ok_or_else(|| GroundingDinoError::BadOutput(format!("no {name:?} output")))
        };
        let (lshape, logits) = get(OUTPUT_LOGITS)?.try_extract_tensor::<f32>()?;
        let (bshape, boxes) = get(OUTPUT_BOXES)?.try_extract_tensor::<f32>()?;
        let (lshape, bshape): (Vec<i64>, Vec<i64>) = (lshape.to_vec(), bshape.to_vec());
        if lshape.len() != 3 || bshape.len() != 3 || bshape[2] != 4 {
            return Err(GroundingDinoError::BadOutput(format!(
                "logits {lshape:?} and boxes {bshape:?}, expected [B,Q,T] and [B,Q,4]"
            )));
        }
        let (ob, q, slots) = (lshape[0] as usize, lshape[1] as usize, lshape[2] as usize);
        if ob != b || bshape[0] as usize != b || bshape[1] as usize != q {
            return Err(GroundingDinoError::BadOutput(format!(
                "logits {lshape:?} and boxes {bshape:?} for a batch of {b}"
            )));
        }
        if slots < l {
            return Err(GroundingDinoError::BadOutput(format!(
                "logits have {slots} token slots for a caption of {l} tokens"
            )));
        }
        let mut out = Vec::with_capacity(b);
        for (k, img) in images.iter().enumerate() {
            out.push(select_detections(
                &logits[k * q * slots..(k + 1) * q * slots],
                slots,
                &boxes[k * q * 4..(k + 1) * q * 4],
                text,
                img.width,
                img.height,
                &self.config,
            ));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VOCAB: &str =
        "[PAD]\n[UNK]\n[CLS]\n[SEP]\n.\n?\ncat\ndog\nwooden\ndoor\n##s\ngreen\nplant\n";

    fn tok() -> WordPiece {
        WordPiece::from_vocab_txt(VOCAB, true).expect("vocab")
    }

    #[test]
    fn caption_inputs_follow_the_sub_sentence_rule() {
        let t = encode_phrases(&tok(), &["cat", "Wooden doors"], 8, 256).expect("encode");
        assert_eq!(t.caption, "cat . wooden doors .");
        assert_eq!(
            t.tokens,
            ["[CLS]", "cat", ".", "wooden", "door", "##s", ".", "[SEP]"]
        );
        assert_eq!(t.input_ids, vec![2, 6, 4, 8, 9, 10, 4, 3]);
        assert_eq!(t.position_ids, vec![0, 0, 1, 0, 1, 2, 3, 0]);
        assert_eq!(t.token_type_ids, vec![0; 8]);
        assert_eq!(t.attention_mask, vec![true; 8]);
        assert_eq!(t.phrase_tokens, vec![1..2, 3..6]);
        assert_eq!(t.phrases, vec!["cat", "Wooden doors"]);
        // Hand-written block-diagonal mask.
        let expected: [[u8; 8]; 8] = [
            [1, 0, 0, 0, 0, 0, 0, 0],
            [0, 1, 1, 0, 0, 0, 0, 0],
            [0, 1, 1, 0, 0, 0, 0, 0],
            [0, 0, 0, 1, 1, 1, 1, 0],
            [0, 0, 0, 1, 1, 1, 1, 0],
            [0, 0, 0, 1, 1, 1, 1, 0],
            [0, 0, 0, 1, 1, 1, 1, 0],
            [0, 0, 0, 0, 0, 0, 0, 1],
        ];
        for (i, row) in expected.iter().enumerate() {
            for (j, want) in row.iter().enumerate() {
                assert_eq!(t.text_token_mask[i * 8 + j], *want == 1, "mask[{i}][{j}]");
            }
        }
    }

    #[test]
    fn separators_inside_phrases_and_bounds() {
        let t = encode_phrases(&tok(), &["green plant.", "cat?dog"], 8, 256).expect("encode");
        assert_eq!(t.caption, "green plant . cat dog .");
        assert_eq!(t.phrase_tokens, vec![1..3, 4..6]);
        assert!(matches!(
            encode_phrases::<&str>(&tok(), &[], 8, 256),
            Err(GroundingDinoError::NoPhrases)
        ));
        assert!(matches!(
            encode_phrases(&tok(), &["cat", " . "], 8, 256),
            Err(GroundingDinoError::EmptyPhrase { index: 1, .. })
        ));
        assert!(matches!(
            encode_phrases(&tok(), &["cat"; 9], 8, 256),
            Err(GroundingDinoError::TooManyPhrases { count: 9, max: 8 })
        ));
        // [CLS] + 3 x (cat .) + [SEP] = 8 tokens: fits 8, not 7.
        assert!(encode_phrases(&tok(), &["cat"; 3], 8, 8).is_ok());
        let err = encode_phrases(&tok(), &["cat"; 3], 8, 7).expect_err("too long");
        assert!(
            matches!(err, GroundingDinoError::CaptionTooLong { max: 7, .. }),
            "{err}"
        );
        assert!(err.is_bad_input());
        let long = "cat ".repeat(300);
        assert!(matches!(
            encode_phrases(&tok(), &[long.as_str()], 8, 256),
            Err(GroundingDinoError::CaptionTooLong { .. })
        ));
        // Unknown words still count as tokens ([UNK]).
        let u = encode_phrases(&tok(), &["zebra"], 8, 256).expect("unk");
        assert_eq!(u.input_ids, vec![2, 1, 4, 3]);
    }

    fn logit(p: f32) -> f32 {
        (p / (1.0 - p)).ln()
    }

    #[test]
    fn selection_thresholds_phrases_and_pixels() {
        let text = encode_phrases(&tok(), &["cat", "wooden door"], 8, 256).expect("encode");
        // Tokens: [CLS] cat . wooden door . [SEP]; slots T = 10 (padded with -inf).
        let slots = 10;
        let ninf = f32::NEG_INFINITY;
        let row = |cat: f32, wooden: f32, door: f32, special: f32| {
            let mut r = vec![ninf; slots];
            r[..7].copy_from_slice(&[
                special,
                logit(cat),
                special,
                logit(wooden),
                logit(door),
                special,
                special,
            ]);
            r
        };
        let rows = [
            // q0: door wins (0.8) over cat (0.6).
            row(0.6, 0.3, 0.8, logit(0.99)),
            // q1: best is 0.34 < box threshold: dropped although [CLS] is high.
            row(0.34, 0.2, 0.1, logit(0.99)),
            // q2: cat 0.5, a different place.
            row(0.5, 0.1, 0.1, ninf),
            // q3: cat 0.45 overlapping q2 heavily: suppressed by NMS.
            row(0.45, 0.1, 0.1, ninf),
            // q4: door 0.4 overlapping q2 as much, but another phrase: kept.
            row(0.1, 0.4, 0.2, ninf),
        ];
        let logits: Vec<f32> = rows.concat();
        let boxes = vec![
            0.5, 0.5, 0.2, 0.4, // q0
            0.5, 0.5, 0.2, 0.2, // q1
            0.2, 0.2, 0.2, 0.2, // q2
            0.21, 0.2, 0.2, 0.2, // q3
            0.2, 0.21, 0.2, 0.2, // q4
        ];
        let cfg = GroundingDinoConfig::default();
        let d = select_detections(&logits, slots, &boxes, &text, 200, 100, &cfg);
        let summary: Vec<(usize, String, f32)> = d
            .iter()
            .map(|d| (d.phrase_index, d.phrase.clone(), (d.score * 100.0).round()))
            .collect();
        assert_eq!(
            summary,
            vec![
                (1, "wooden door".to_string(), 80.0),
                (0, "cat".to_string(), 50.0),
                (1, "wooden door".to_string(), 40.0),
            ]
        );
        let b = d[0].bbox;
        for (got, want) in [
            (b.x_min, 80.0),
            (b.y_min, 30.0),
            (b.x_max, 120.0),
            (b.y_max, 70.0),
        ] {
            assert!((got - want).abs() < 1e-3, "{b:?}");
        }
        // Thresholds are strict and configurable.
        let none = GroundingDinoConfig {
            box_threshold: 1.0,
            ..cfg.clone()
        };
        assert!(select_detections(&logits, slots, &boxes, &text, 200, 100, &none).is_empty());
        let strict_text = GroundingDinoConfig {
            text_threshold: 0.6,
            ..cfg.clone()
        };
        let d2 = select_detections(&logits, slots, &boxes, &text, 200, 100, &strict_text);
        assert_eq!(d2.len(), 1);
        let one = GroundingDinoConfig {
            max_detections: 1,
            ..cfg.clone()
        };
        assert_eq!(
            select_detections(&logits, slots, &boxes, &text, 200, 100, &one).len(),
            1
        );
    }

    #[test]
    fn boxes_are_clipped_and_degenerate_ones_dropped() {
        let text = encode_phrases(&tok(), &["cat"], 8, 256).expect("encode");
        let slots = 4;
        let hi = logit(0.9);
        let logits = vec![0.0, hi, 0.0, 0.0, 0.0, hi, 0.0, 0.0, 0.0, hi, 0.0, 0.0];
        let boxes = vec![
            0.95,
            0.05,
            0.3,
            0.3, // sticks out top-right: clipped
            1.5,
            0.5,
            0.2,
            0.2, // entirely outside: dropped
            0.5,
            0.5,
            f32::NAN,
            0.1, // not finite: dropped
        ];
        let d = select_detections(
            &logits,
            slots,
            &boxes,
            &text,
            100,
            50,
            &GroundingDinoConfig::default(),
        );
        assert_eq!(d.len(), 1);
        let b = d[0].bbox;
        assert!(b.is_inside(100, 50), "{b:?}");
        assert!((b.x_max - 100.0).abs() < 1e-4 && b.y_min == 0.0, "{b:?}");
    }

    #[test]
    fn pixel_box_iou() {
        let a = PixelBox {
            x_min: 0.0,
            y_min: 0.0,
            x_max: 10.0,
            y_max: 10.0,
        };
        let b = PixelBox { x_min: 5.0, ..a };
        assert!((a.iou(&b) - 0.5).abs() < 1e-6);
        assert_eq!(a.iou(&a), 1.0);
        let empty = PixelBox { x_max: 0.0, ..a };
        assert_eq!(empty.iou(&empty), 0.0);
    }

    #[test]
    fn config_is_validated() {
        assert!(GroundingDinoConfig::default().validate().is_ok());
        for bad in [
            GroundingDinoConfig {
                box_threshold: 1.5,
                ..Default::default()
            },
            GroundingDinoConfig {
                max_text_tokens: 512,
                ..Default::default()
            },
            GroundingDinoConfig {
                max_phrases: 0,
                ..Default::default()
            },
            GroundingDinoConfig {
                short_side_px: 4000,
                ..Default::default()
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(GroundingDinoError::Config(_))),
                "{bad:?}"
            );
        }
    }
}
