//! The `grounding-dino` backend: user-supplied GroundingDINO (open-vocabulary boxes)
//! and optionally SAM / MobileSAM (a mask inside each box) ONNX exports, through the
//! runners in `navi_vision::{grounding_dino, sam}`.
//!
//! Phrases go to GroundingDINO as the client wrote them: the model is open-vocabulary,
//! so nothing is unmapped and a detection's label is its phrase. Without SAM a
//! detection's mask is its box. FloorMask is the union of the "floor" detections;
//! SceneLabels needs a room-type head, which this backend does not have.

use crate::PerceptionError;
use crate::backend::{Backend, BoxPx, DetectOutput, Detection, SceneLabels};
use crate::config::{GroundingDinoConfig, PerceptionConfig};
use crate::mask::Mask;
use navi_domain::RgbImage;
use navi_vision::grounding_dino::{self as gd, GroundingDino, GroundingDinoError, PixelBox};
use navi_vision::sam::{self, Sam, SamError};
use std::sync::Arc;

pub const NAME: &str = "grounding-dino";
/// The phrase FloorMask asks for.
const FLOOR: &str = "floor";

pub struct GroundingDinoBackend {
    dino: GroundingDino,
    sam: Option<Sam>,
    max_instances: usize,
}

impl std::fmt::Debug for GroundingDinoBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GroundingDinoBackend")
            .field("dino", &self.dino)
            .field("sam", &self.sam.is_some())
            .finish()
    }
}

fn dino_error(e: GroundingDinoError) -> PerceptionError {
    if e.is_bad_input() {
        PerceptionError::invalid("phrases", e.to_string())
    } else {
        PerceptionError::Model(format!("grounding-dino: {e}"))
    }
}

fn sam_error(e: SamError) -> PerceptionError {
    PerceptionError::Model(format!("sam: {e}"))
}

/// Loads the configured files as a backend.
pub fn load(
    cfg: &GroundingDinoConfig,
    service: &PerceptionConfig,
) -> Result<Arc<dyn Backend>, PerceptionError> {
    let dino = GroundingDino::from_files(
        &cfg.model,
        &cfg.vocab,
        gd::GroundingDinoConfig {
            box_threshold: cfg.box_threshold,
            text_threshold: cfg.text_threshold,
            max_phrases: service.max_phrases.clamp(1, gd::MAX_PHRASES),
            threads: service.intra_threads,
            ..gd::GroundingDinoConfig::default()
        },
    )
    .map_err(|e| PerceptionError::Model(format!("grounding-dino {}: {e}", cfg.model.display())))?;
    let sam = match &cfg.sam {
        None => None,
        Some(s) => Some(
            Sam::from_files(
                &s.encoder,
                &s.decoder,
                sam::SamConfig {
                    threads: service.intra_threads,
                    ..sam::SamConfig::default()
                },
            )
            .map_err(|e| PerceptionError::Model(format!("sam {}: {e}", s.encoder.display())))?,
        ),
    };
    Ok(Arc::new(GroundingDinoBackend::new(
        dino,
        sam,
        service.max_instances,
    )))
}

/// The pixels whose centres lie inside `b`.
fn box_mask(width: u32, height: u32, b: &PixelBox) -> Mask {
    let mut m = Mask::empty(width, height);
    let x0 = (b.x_min - 0.5).ceil().max(0.0) as u32;
    let x1 = ((b.x_max - 0.5).ceil().max(0.0) as u32).min(width);
    let y0 = (b.y_min - 0.5).ceil().max(0.0) as u32;
    let y1 = ((b.y_max - 0.5).ceil().max(0.0) as u32).min(height);
    for y in y0..y1 {
        for x in x0..x1 {
            let i = (y * width + x) as usize;
            m.bits[i / 8] |= 0x80 >> (i % 8);
        }
    }
    m
}

impl GroundingDinoBackend {
    pub fn new(dino: GroundingDino, sam: Option<Sam>, max_instances: usize) -> Self {
        GroundingDinoBackend {
            dino,
            sam,
            max_instances: max_instances.max(1),
        }
    }

    pub fn has_sam(&self) -> bool {
        self.sam.is_some()
    }

    fn detect_one(
        &self,
        img: &RgbImage,
        dets: Vec<gd::GroundedDetection>,
        phrases: &[String],
        min_score: f32,
    ) -> Result<Vec<Detection>, PerceptionError> {
        // Best first (as the runner returns them), at most max_instances per phrase,
        // and at most as many boxes as SAM takes in one call.
        let mut per_phrase = vec![0usize; phrases.len()];
        let mut kept = Vec::new();
        for d in dets {
            if d.score < min_score || d.phrase_index >= phrases.len() {
                continue;
            }
            if per_phrase[d.phrase_index] >= self.max_instances || kept.len() >= sam::MAX_BOXES {
                continue;
            }
            per_phrase[d.phrase_index] += 1;
            kept.push(d);
        }
        let masks: Vec<Mask> = match &self.sam {
            Some(s) if !kept.is_empty() => {
                let boxes: Vec<PixelBox> = kept.iter().map(|d| d.bbox).collect();
                s.segment_boxes(img, &boxes)
                    .map_err(sam_error)?
                    .into_iter()
                    .map(|m| {
                        if (m.mask.width, m.mask.height) != (img.width, img.height) {
                            return Err(PerceptionError::Model(format!(
                                "sam mask is {}x{}, the image {}x{}",
                                m.mask.width, m.mask.height, img.width, img.height
                            )));
                        }
                        Ok(Mask {
                            width: img.width,
                            height: img.height,
                            bits: m.mask.to_packed_bits(),
                        })
                    })
                    .collect::<Result<_, _>>()?
            }
            _ => kept
                .iter()
                .map(|d| box_mask(img.width, img.height, &d.bbox))
                .collect(),
        };
        Ok(kept
            .into_iter()
            .zip(masks)
            .map(|(d, mask)| Detection {
                phrase: phrases[d.phrase_index].clone(),
                label: d.phrase.clone(),
                score: d.score,
                box_px: BoxPx {
                    x_min: d.bbox.x_min,
                    y_min: d.bbox.y_min,
                    x_max: d.bbox.x_max,
                    y_max: d.bbox.y_max,
                },
                mask,
            })
            .collect())
    }
}

impl Backend for GroundingDinoBackend {
    fn name(&self) -> &str {
        NAME
    }

    fn classes(&self) -> &[String] {
        &[]
    }

    fn detect(
        &self,
        images: &[RgbImage],
        phrases: &[String],
        min_score: f32,
    ) -> Result<DetectOutput, PerceptionError> {
        let mut per_image = Vec::with_capacity(images.len());
        for chunk in images.chunks(gd::MAX_BATCH) {
            let dets = self.dino.detect_batch(chunk, phrases).map_err(dino_error)?;
            if dets.len() != chunk.len() {
                return Err(PerceptionError::Model(format!(
                    "grounding-dino answered {} images of {}",
                    dets.len(),
                    chunk.len()
                )));
            }
            for (img, d) in chunk.iter().zip(dets) {
                per_image.push(self.detect_one(img, d, phrases, min_score)?);
            }
        }
        Ok(DetectOutput {
            per_image,
            unmapped: Vec::new(),
        })
    }

    fn floor_mask(&self, images: &[RgbImage]) -> Result<Vec<Mask>, PerceptionError> {
        let out = self.detect(images, &[FLOOR.to_string()], 0.0)?;
        Ok(images
            .iter()
            .zip(out.per_image)
            .map(|(img, dets)| {
                let mut m = Mask::empty(img.width, img.height);
                for d in dets {
                    for (a, b) in m.bits.iter_mut().zip(&d.mask.bits) {
                        *a |= *b;
                    }
                }
                m
            })
            .collect())
    }

    fn scene_labels(&self, _images: &[RgbImage]) -> Result<Vec<SceneLabels>, PerceptionError> {
        Err(PerceptionError::Unsupported {
            backend: NAME.into(),
            reason: "no room-type head: SceneLabels needs navi-seg as the default backend".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_masks_cover_the_pixel_centres_inside() {
        let b = PixelBox {
            x_min: 1.0,
            y_min: 0.4,
            x_max: 3.6,
            y_max: 2.0,
        };
        let m = box_mask(5, 3, &b);
        // x in {1, 2, 3}, y in {0, 1}.
        assert_eq!(m.count(), 6);
        assert!(m.get(1, 0) && m.get(3, 1) && !m.get(0, 0) && !m.get(4, 1) && !m.get(1, 2));
    }
}
