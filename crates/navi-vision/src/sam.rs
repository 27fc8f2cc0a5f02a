//! Promptable segmentation with user-supplied SAM or MobileSAM ONNX exports (an image
//! encoder and a prompt decoder, as the upstream and samexporter-style scripts write
//! them). Plain blocking API: run it on a blocking pool.
//!
//! Encoder: one input f32 [1,3,S,S] (S = 1024): the image resized so its longest side
//! is S, normalised with SAM's pixel mean/std (on 0-255 values), zero-padded at the
//! bottom and right. Its name varies between exports (`input_image` in samexporter,
//! `images`, `image` or `x` elsewhere), so by default the encoder's only input is used;
//! [`SamConfig::encoder_input`] names it explicitly. The output is `image_embeddings`
//! [1,256,64,64] (the only output is taken when none has that name).
//!
//! Decoder inputs (by name): `image_embeddings`, `point_coords` f32 [1,N,2] (in the S
//! frame), `point_labels` f32 [1,N] (1 positive, 0 negative, 2/3 box corners, -1 pad),
//! `mask_input` f32 [1,1,4G,4G] (zeros), `has_mask_input` f32 [1] (0), `orig_im_size`
//! f32 [2] (h, w). Outputs `masks` [1,M,h,w] (logits, threshold 0), `iou_predictions`
//! [1,M] and, in upstream exports, `low_res_masks` [1,M,4G,4G]. When `low_res_masks` is
//! there the mask is rebuilt from it (upscale to S, crop the resized image, resize to
//! the original size, all bilinear) because the upstream export freezes the crop to the
//! aspect ratio of its tracing image; otherwise `masks` is used (resized if needed).
//! Of the M masks, the one with the highest predicted IoU is returned.

use crate::VisionError;
use crate::grounding_dino::PixelBox;
use crate::onnx::{OnnxError, session_from_memory};
use navi_domain::RgbImage;
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Rect, Size};
use opencv::imgproc;
use ort::value::{DynValue, Tensor, TensorElementType, ValueType};
use std::path::Path;
use std::sync::Mutex;

/// SAM's encoder input side.
pub const DEFAULT_IMAGE_SIZE: u32 = 1024;
/// SAM's pixel mean and std (RGB, 0-255 scale).
pub const PIXEL_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
pub const PIXEL_STD: [f32; 3] = [58.395, 57.12, 57.375];
/// Most prompt points (besides the box corners).
pub const MAX_PROMPT_POINTS: usize = 32;
/// Most boxes in one [`Sam::segment_boxes`] call.
pub const MAX_BOXES: usize = 64;
/// Largest model file accepted, bytes (SAM ViT-H's encoder is about 2.5 GB).
pub const MAX_MODEL_BYTES: u64 = 3 * 1024 * 1024 * 1024;
/// Largest embedding accepted, values.
pub const MAX_EMBEDDING_VALUES: usize = 16 * 1024 * 1024;

pub const ENCODER_OUTPUT: &str = "image_embeddings";
pub const DECODER_INPUTS: [&str; 6] = [
    "image_embeddings",
    "point_coords",
    "point_labels",
    "mask_input",
    "has_mask_input",
    "orig_im_size",
];
pub const OUTPUT_MASKS: &str = "masks";
pub const OUTPUT_IOU: &str = "iou_predictions";
pub const OUTPUT_LOW_RES: &str = "low_res_masks";

#[derive(Debug, thiserror::Error)]
pub enum SamError {
    #[error(transparent)]
    Onnx(#[from] OnnxError),
    #[error("onnx runtime: {0}")]
    Runtime(String),
    #[error("{model} lacks the input {name:?} (its inputs are {available:?})")]
    MissingInput {
        model: &'static str,
        name: String,
        available: Vec<String>,
    },
    #[error("{model} lacks the output {name:?} (its outputs are {available:?})")]
    MissingOutput {
        model: &'static str,
        name: String,
        available: Vec<String>,
    },
    #[error("{model} input {name:?} is {found}, expected {expected}")]
    InputSignature {
        model: &'static str,
        name: String,
        expected: String,
        found: String,
    },
    #[error("model output is malformed: {0}")]
    BadOutput(String),
    #[error("invalid sam config: {0}")]
    Config(String),
    #[error("model file {path}: {reason}")]
    ModelFile { path: String, reason: String },
    #[error("bad prompt: {0}")]
    BadPrompt(String),
    #[error("{count} boxes, more than the {max} allowed")]
    TooManyBoxes { count: usize, max: usize },
    #[error(transparent)]
    Image(#[from] VisionError),
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("model session lock poisoned")]
    Poisoned,
}

impl SamError {
    /// Whether the caller's request is at fault (prompt, box count), not the model.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Self::BadPrompt(_) | Self::TooManyBoxes { .. })
    }
}

impl From<ort::Error> for SamError {
    fn from(e: ort::Error) -> Self {
        SamError::Runtime(e.to_string())
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct SamConfig {
    /// The encoder's input name; `None` takes its only input.
    pub encoder_input: Option<String>,
    /// Encoder input side when the export leaves it dynamic (1024); a fixed side in the
    /// export wins.
    pub image_size: u32,
    /// Mask logits above this are foreground (0).
    pub mask_threshold: f32,
    /// Intra-op threads of each session (1).
    pub threads: usize,
}

impl Default for SamConfig {
    fn default() -> Self {
        SamConfig {
            encoder_input: None,
            image_size: DEFAULT_IMAGE_SIZE,
            mask_threshold: 0.0,
            threads: 1,
        }
    }
}

/// A binary mask, row-major, one byte (0 or 1) per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BinaryMask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl BinaryMask {
    pub fn get(&self, x: u32, y: u32) -> bool {
        x < self.width && y < self.height && self.data[(y * self.width + x) as usize] != 0
    }

    /// Foreground pixels.
    pub fn area_px(&self) -> usize {
        self.data.iter().filter(|v| **v != 0).count()
    }

    /// The tight box around the foreground (pixel edges), `None` when empty.
    pub fn bounding_box(&self) -> Option<PixelBox> {
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for y in 0..self.height {
            for x in 0..self.width {
                if self.data[(y * self.width + x) as usize] != 0 {
                    x0 = x0.min(x);
                    y0 = y0.min(y);
                    x1 = x1.max(x + 1);
                    y1 = y1.max(y + 1);
                }
            }
        }
        (x0 != u32::MAX).then_some(PixelBox {
            x_min: x0 as f32,
            y_min: y0 as f32,
            x_max: x1 as f32,
            y_max: y1 as f32,
        })
    }

    /// One bit per pixel, row-major, most significant bit first (the wire `Mask`).
    pub fn to_packed_bits(&self) -> Vec<u8> {
        let mut out = vec![0u8; self.data.len().div_ceil(8)];
        for (i, v) in self.data.iter().enumerate() {
            if *v != 0 {
                out[i / 8] |= 0x80 >> (i % 8);
            }
        }
        out
    }
}

/// The encoder's output for one image, reusable for any number of prompts.
#[derive(Debug, Clone)]
pub struct SamEmbedding {
    values: Vec<f32>,
    shape: Vec<usize>,
    width: u32,
    height: u32,
    resized_w: u32,
    resized_h: u32,
}

impl SamEmbedding {
    /// Original image width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    /// The embedding's shape ([1,256,64,64] upstream).
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
}

/// A prompt point in pixels of the original image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SamPoint {
    pub x_px: f32,
    pub y_px: f32,
    /// Foreground (true) or background (false).
    pub positive: bool,
}

/// Points and/or a box, in pixels of the original image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SamPrompt {
    pub points: Vec<SamPoint>,
    pub bbox: Option<PixelBox>,
}

/// The chosen mask at the original image size.
#[derive(Debug, Clone, PartialEq)]
pub struct SamMask {
    pub mask: BinaryMask,
    /// The decoder's predicted IoU for it.
    pub iou_prediction: f32,
    /// Which of the decoder's masks it is.
    pub mask_index: usize,
    /// How many masks the decoder offered.
    pub candidates: usize,
}

struct Decoder {
    session: ort::session::Session,
    mask_input_hw: Option<(usize, usize)>,
    has_low_res: bool,
}

/// A loaded encoder/decoder pair.
pub struct Sam {
    encoder: Mutex<ort::session::Session>,
    decoder: Mutex<Decoder>,
    encoder_input: String,
    encoder_output: String,
    image_size: u32,
    config: SamConfig,
}

impl std::fmt::Debug for Sam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sam")
            .field("encoder_input", &self.encoder_input)
            .field("encoder_output", &self.encoder_output)
            .field("image_size", &self.image_size)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

fn names(outlets: &[ort::value::Outlet]) -> Vec<String> {
    outlets.iter().map(|o| o.name().to_string()).collect()
}

fn tensor_f32(t: &ValueType) -> Option<&[i64]> {
    match t {
        ValueType::Tensor { ty, shape, .. } if *ty == TensorElementType::Float32 => Some(shape),
        _ => None,
    }
}

fn read_model(path: &Path) -> Result<Vec<u8>, SamError> {
    let err = |reason: String| SamError::ModelFile {
        path: path.display().to_string(),
        reason,
    };
    let size = std::fs::metadata(path)
        .map_err(|e| err(e.to_string()))?
        .len();
    if size > MAX_MODEL_BYTES {
        return Err(err(format!(
            "{size} bytes, more than the {MAX_MODEL_BYTES} limit"
        )));
    }
    std::fs::read(path).map_err(|e| err(e.to_string()))
}

/// Size after resizing the longest side to `target` (upstream's rounding).
pub fn resized_size(width: u32, height: u32, target: u32) -> (u32, u32) {
    let scale = target as f64 / width.max(height).max(1) as f64;
    let w = (width as f64 * scale + 0.5).floor() as u32;
    let h = (height as f64 * scale + 0.5).floor() as u32;
    (w.clamp(1, target), h.clamp(1, target))
}

fn plane_mat(values: &[f32], rows: usize) -> Result<Mat, SamError> {
    Ok(Mat::from_slice(values)?
        .reshape(1, rows as i32)?
        .try_clone()?)
}

fn resize_plane(src: &Mat, w: u32, h: u32) -> Result<Mat, SamError> {
    let mut out = Mat::default();
    imgproc::resize(
        src,
        &mut out,
        Size::new(w as i32, h as i32),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )?;
    Ok(out)
}

fn threshold(m: &Mat, t: f32) -> Result<Vec<u8>, SamError> {
    let m = if m.is_continuous() {
        m.clone()
    } else {
        m.try_clone()?
    };
    Ok(m.data_typed::<f32>()?
        .iter()
        .map(|v| u8::from(*v > t))
        .collect())
}

impl Sam {
    /// Loads an encoder and a decoder from bytes and checks their signatures.
    pub fn new(encoder: &[u8], decoder: &[u8], config: SamConfig) -> Result<Self, SamError> {
        if !(64..=2048).contains(&config.image_size) {
            return Err(SamError::Config(format!(
                "image_size {} outside 64..=2048",
                config.image_size
            )));
        }
        if !config.mask_threshold.is_finite() {
            return Err(SamError::Config("mask_threshold is not finite".into()));
        }
        if !(1..=64).contains(&config.threads) {
            return Err(SamError::Config(format!(
                "threads {} outside 1..=64",
                config.threads
            )));
        }
        let enc = session_from_memory(encoder, config.threads)?;
        let enc_inputs = names(enc.inputs());
        let input = match &config.encoder_input {
            Some(name) => enc
                .inputs()
                .iter()
                .find(|i| i.name() == name)
                .ok_or_else(|| SamError::MissingInput {
                    model: "encoder",
                    name: name.clone(),
                    available: enc_inputs.clone(),
                })?,
            None => match enc.inputs() {
                [only] => only,
                _ => {
                    return Err(SamError::Config(format!(
                        "the encoder has inputs {enc_inputs:?}: name the image input"
                    )));
                }
            },
        };
        let expected = "f32 [1,3,S,S] (normalised and padded; encoders with embedded \
                        pre-processing are not supported)";
        let shape = tensor_f32(input.dtype())
            .filter(|s| s.len() == 4 && (s[1] == 3 || s[1] < 0))
            .ok_or_else(|| SamError::InputSignature {
                model: "encoder",
                name: input.name().to_string(),
                expected: expected.into(),
                found: input.dtype().to_string(),
            })?;
        let image_size = match (shape[2], shape[3]) {
            (h, w) if h > 0 && w > 0 && h == w && h <= 2048 => h as u32,
            (h, w) if h <= 0 && w <= 0 => config.image_size,
            _ => {
                return Err(SamError::InputSignature {
                    model: "encoder",
                    name: input.name().to_string(),
                    expected: "a square input of at most 2048 px".into(),
                    found: input.dtype().to_string(),
                });
            }
        };
        let encoder_input = input.name().to_string();
        let enc_outputs = names(enc.outputs());
        let encoder_output = if enc_outputs.iter().any(|o| o == ENCODER_OUTPUT) {
            ENCODER_OUTPUT.to_string()
        } else if enc_outputs.len() == 1 {
            enc_outputs[0].clone()
        } else {
            return Err(SamError::MissingOutput {
                model: "encoder",
                name: ENCODER_OUTPUT.into(),
                available: enc_outputs,
            });
        };

        let dec = session_from_memory(decoder, config.threads)?;
        let dec_inputs = names(dec.inputs());
        let mut mask_input_hw = None;
        for name in DECODER_INPUTS {
            let i = dec
                .inputs()
                .iter()
                .find(|i| i.name() == name)
                .ok_or_else(|| SamError::MissingInput {
                    model: "decoder",
                    name: name.to_string(),
                    available: dec_inputs.clone(),
                })?;
            let Some(shape) = tensor_f32(i.dtype()) else {
                return Err(SamError::InputSignature {
                    model: "decoder",
                    name: name.to_string(),
                    expected: "an f32 tensor".into(),
                    found: i.dtype().to_string(),
                });
            };
            if name == "mask_input" && shape.len() == 4 && shape[2] > 0 && shape[3] > 0 {
                mask_input_hw = Some((shape[2] as usize, shape[3] as usize));
            }
        }
        if let Some(extra) = dec_inputs
            .iter()
            .find(|n| !DECODER_INPUTS.contains(&n.as_str()))
        {
            return Err(SamError::InputSignature {
                model: "decoder",
                name: extra.clone(),
                expected: format!("only the inputs {DECODER_INPUTS:?}"),
                found: "an extra input".into(),
            });
        }
        let dec_outputs = names(dec.outputs());
        for name in [OUTPUT_MASKS, OUTPUT_IOU] {
            if !dec_outputs.iter().any(|o| o == name) {
                return Err(SamError::MissingOutput {
                    model: "decoder",
                    name: name.to_string(),
                    available: dec_outputs,
                });
            }
        }
        let has_low_res = dec_outputs.iter().any(|o| o == OUTPUT_LOW_RES);
        Ok(Sam {
            encoder: Mutex::new(enc),
            decoder: Mutex::new(Decoder {
                session: dec,
                mask_input_hw,
                has_low_res,
            }),
            encoder_input,
            encoder_output,
            image_size,
            config,
        })
    }

    /// Reads both models from files (each at most [`MAX_MODEL_BYTES`]).
    pub fn from_files(encoder: &Path, decoder: &Path, config: SamConfig) -> Result<Self, SamError> {
        Self::new(&read_model(encoder)?, &read_model(decoder)?, config)
    }

    /// The encoder input side S.
    pub fn image_size(&self) -> u32 {
        self.image_size
    }

    /// The encoder input name in use.
    pub fn encoder_input(&self) -> &str {
        &self.encoder_input
    }

    /// The encoder input tensor for `image`: [1,3,S,S], CHW.
    pub fn preprocess(&self, image: &RgbImage) -> Result<Vec<f32>, SamError> {
        let s = self.image_size;
        let (rw, rh) = resized_size(image.width, image.height, s);
        let resized = crate::image::resize_rgb(image, rw, rh)?;
        let plane = (s * s) as usize;
        let mut out = vec![0f32; 3 * plane];
        for y in 0..rh as usize {
            for x in 0..rw as usize {
                let px = &resized.data[(y * rw as usize + x) * 3..][..3];
                for c in 0..3 {
                    out[c * plane + y * s as usize + x] =
                        (px[c] as f32 - PIXEL_MEAN[c]) / PIXEL_STD[c];
                }
            }
        }
        Ok(out)
    }

    /// Runs the encoder on `image`.
    pub fn embed(&self, image: &RgbImage) -> Result<SamEmbedding, SamError> {
        let s = self.image_size as usize;
        let input = Tensor::from_array(([1usize, 3, s, s], self.preprocess(image)?))?;
        let mut enc = self.encoder.lock().map_err(|_| SamError::Poisoned)?;
        let outputs = enc.run(vec![(self.encoder_input.as_str(), input.into_dyn())])?;
        let out = outputs
            .get(&self.encoder_output)
            .ok_or_else(|| SamError::BadOutput(format!("no {:?} output", self.encoder_output)))?;
        let (shape, values) = out.try_extract_tensor::<f32>()?;
        let shape: Vec<usize> = shape.iter().map(|d| *d as usize).collect();
        if shape.len() != 4 || shape[0] != 1 || values.len() > MAX_EMBEDDING_VALUES {
            return Err(SamError::BadOutput(format!(
                "image embeddings {shape:?}, expected [1,C,G,G] of at most \
                 {MAX_EMBEDDING_VALUES} values"
            )));
        }
        if values.iter().any(|v| !v.is_finite()) {
            return Err(SamError::BadOutput(
                "image embeddings are not finite".into(),
            ));
        }
        let (resized_w, resized_h) = resized_size(image.width, image.height, self.image_size);
        Ok(SamEmbedding {
            values: values.to_vec(),
            shape,
            width: image.width,
            height: image.height,
            resized_w,
            resized_h,
        })
    }

    /// The best mask for a box, e.g. a detection.
    pub fn segment_box(&self, emb: &SamEmbedding, bbox: &PixelBox) -> Result<SamMask, SamError> {
        self.segment(
            emb,
            &SamPrompt {
                points: Vec::new(),
                bbox: Some(*bbox),
            },
        )
    }

    /// Embeds `image` once and segments each box (at most [`MAX_BOXES`]).
    pub fn segment_boxes(
        &self,
        image: &RgbImage,
        boxes: &[PixelBox],
    ) -> Result<Vec<SamMask>, SamError> {
        if boxes.len() > MAX_BOXES {
            return Err(SamError::TooManyBoxes {
                count: boxes.len(),
                max: MAX_BOXES,
            });
        }
        if boxes.is_empty() {
            return Ok(Vec::new());
        }
        let emb = self.embed(image)?;
        boxes.iter().map(|b| self.segment_box(&emb, b)).collect()
    }

    /// The decoder's point inputs for `prompt`: coordinates in the S frame and labels.
    pub fn prompt_inputs(
        &self,
        emb: &SamEmbedding,
        prompt: &SamPrompt,
    ) -> Result<(Vec<f32>, Vec<f32>), SamError> {
        if prompt.points.is_empty() && prompt.bbox.is_none() {
            return Err(SamError::BadPrompt("no points and no box".into()));
        }
        if prompt.points.len() > MAX_PROMPT_POINTS {
            return Err(SamError::BadPrompt(format!(
                "{} points, more than {MAX_PROMPT_POINTS}",
                prompt.points.len()
            )));
        }
        let (w, h) = (emb.width as f32, emb.height as f32);
        let sx = emb.resized_w as f32 / w;
        let sy = emb.resized_h as f32 / h;
        let mut coords = Vec::new();
        let mut labels = Vec::new();
        for p in &prompt.points {
            if !(p.x_px.is_finite() && p.y_px.is_finite()) {
                return Err(SamError::BadPrompt(format!("point {p:?} is not finite")));
            }
            coords.extend([p.x_px.clamp(0.0, w) * sx, p.y_px.clamp(0.0, h) * sy]);
            labels.push(if p.positive { 1.0 } else { 0.0 });
        }
        match &prompt.bbox {
            Some(b) => {
                let c = PixelBox {
                    x_min: b.x_min.clamp(0.0, w),
                    y_min: b.y_min.clamp(0.0, h),
                    x_max: b.x_max.clamp(0.0, w),
                    y_max: b.y_max.clamp(0.0, h),
                };
                let finite = [b.x_min, b.y_min, b.x_max, b.y_max]
                    .iter()
                    .all(|v| v.is_finite());
                if !finite || c.width() <= 0.0 || c.height() <= 0.0 {
                    return Err(SamError::BadPrompt(format!(
                        "box {b:?} is empty inside the {}x{} image",
                        emb.width, emb.height
                    )));
                }
                coords.extend([c.x_min * sx, c.y_min * sy, c.x_max * sx, c.y_max * sy]);
                labels.extend([2.0, 3.0]);
            }
            None => {
                coords.extend([0.0, 0.0]);
                labels.push(-1.0);
            }
        }
        Ok((coords, labels))
    }

    /// The best mask for `prompt` on an embedded image.
    pub fn segment(&self, emb: &SamEmbedding, prompt: &SamPrompt) -> Result<SamMask, SamError> {
        let (coords, labels) = self.prompt_inputs(emb, prompt)?;
        let n = labels.len();
        let mut dec = self.decoder.lock().map_err(|_| SamError::Poisoned)?;
        let (mh, mw) = dec.mask_input_hw.unwrap_or((
            4 * emb.shape.get(2).copied().unwrap_or(64),
            4 * emb.shape.get(3).copied().unwrap_or(64),
        ));
        let inputs: Vec<(&str, DynValue)> = vec![
            (
                "image_embeddings",
                Tensor::from_array((emb.shape.clone(), emb.values.clone()))?.into_dyn(),
            ),
            (
                "point_coords",
                Tensor::from_array(([1usize, n, 2], coords))?.into_dyn(),
            ),
            (
                "point_labels",
                Tensor::from_array(([1usize, n], labels))?.into_dyn(),
            ),
            (
                "mask_input",
                Tensor::from_array(([1usize, 1, mh, mw], vec![0f32; mh * mw]))?.into_dyn(),
            ),
            (
                "has_mask_input",
                Tensor::from_array(([1usize], vec![0f32]))?.into_dyn(),
            ),
            (
                "orig_im_size",
                Tensor::from_array(([2usize], vec![emb.height as f32, emb.width as f32]))?
                    .into_dyn(),
            ),
        ];
        let has_low_res = dec.has_low_res;
        let outputs = dec.session.run(inputs)?;
        let get = |name: &str| {
            outputs
                .get(name)
                .ok_or_else(|| SamError::BadOutput(format!("no {name:?} output")))
        };
        let (_, iou) = get(OUTPUT_IOU)?.try_extract_tensor::<f32>()?;
        let (best, best_iou) = iou
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or_else(|| SamError::BadOutput("no finite iou prediction".into()))?;
        let candidates = iou.len();
        let (w, h) = (emb.width, emb.height);
        let logits = if has_low_res {
            let (shape, low) = get(OUTPUT_LOW_RES)?.try_extract_tensor::<f32>()?;
            let plane = self.mask_plane(shape, low, best, candidates)?;
            let s = self.image_size;
            let up = resize_plane(&plane_mat(plane, shape[2] as usize)?, s, s)?;
            let crop = Mat::roi(
                &up,
                Rect::new(0, 0, emb.resized_w as i32, emb.resized_h as i32),
            )?
            .try_clone()?;
            resize_plane(&crop, w, h)?
        } else {
            let (shape, masks) = get(OUTPUT_MASKS)?.try_extract_tensor::<f32>()?;
            let plane = self.mask_plane(shape, masks, best, candidates)?;
            let m = plane_mat(plane, shape[2] as usize)?;
            if (shape[3] as u32, shape[2] as u32) == (w, h) {
                m
            } else {
                resize_plane(&m, w, h)?
            }
        };
        let data = threshold(&logits, self.config.mask_threshold)?;
        Ok(SamMask {
            mask: BinaryMask {
                width: w,
                height: h,
                data,
            },
            iou_prediction: best_iou,
            mask_index: best,
            candidates,
        })
    }

    fn mask_plane<'a>(
        &self,
        shape: &[i64],
        values: &'a [f32],
        index: usize,
        candidates: usize,
    ) -> Result<&'a [f32], SamError> {
        if shape.len() != 4 || shape[0] != 1 || shape[1] as usize != candidates {
            return Err(SamError::BadOutput(format!(
                "masks {shape:?} for {candidates} iou predictions"
            )));
        }
        let plane = (shape[2] * shape[3]) as usize;
        if plane == 0 || plane > MAX_EMBEDDING_VALUES {
            return Err(SamError::BadOutput(format!("masks {shape:?}")));
        }
        Ok(&values[index * plane..(index + 1) * plane])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn longest_side_resize_rounds_like_upstream() {
        assert_eq!(resized_size(640, 480, 1024), (1024, 768));
        assert_eq!(resized_size(480, 640, 1024), (768, 1024));
        assert_eq!(resized_size(1000, 333, 1024), (1024, 341));
        assert_eq!(resized_size(100, 100, 1024), (1024, 1024));
    }

    #[test]
    fn masks_pack_msb_first_and_find_their_box() {
        let mut data = vec![0u8; 4 * 3];
        data[1] = 1; // (1, 0)
        data[4 + 2] = 1; // (2, 1)
        let m = BinaryMask {
            width: 4,
            height: 3,
            data,
        };
        assert_eq!(m.to_packed_bits(), vec![0b0100_0010, 0b0000_0000]);
        assert_eq!(m.area_px(), 2);
        assert!(m.get(2, 1) && !m.get(0, 0) && !m.get(9, 9));
        assert_eq!(
            m.bounding_box(),
            Some(PixelBox {
                x_min: 1.0,
                y_min: 0.0,
                x_max: 3.0,
                y_max: 2.0
            })
        );
        let empty = BinaryMask {
            width: 2,
            height: 2,
            data: vec![0; 4],
        };
        assert_eq!(empty.bounding_box(), None);
    }
}
