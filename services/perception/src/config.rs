//! `NAVI_PERCEPTION_*` settings.

use crate::navi_seg::{DEFAULT_DIR, NaviSegOptions};
use navi_domain::ImageLimits;
use navi_service::{ConfigError, EnvSource, ServerConfig};
use std::path::PathBuf;

/// User-supplied GroundingDINO (and optionally SAM) ONNX files.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundingDinoConfig {
    /// The 6-input GroundingDINO export.
    pub model: PathBuf,
    /// BERT `vocab.txt` for the word-piece tokeniser.
    pub vocab: PathBuf,
    pub box_threshold: f32,
    pub text_threshold: f32,
    /// SAM / MobileSAM encoder and decoder: masks refined inside each box.
    pub sam: Option<SamConfig>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SamConfig {
    pub encoder: PathBuf,
    pub decoder: PathBuf,
}

#[derive(Debug, Clone)]
pub struct PerceptionConfig {
    pub server: ServerConfig,
    /// Directory of `navi-seg.onnx` and `model.json`.
    pub model_dir: PathBuf,
    /// Backend of requests that name none.
    pub default_backend: String,
    /// Concurrent blocking inference jobs (and ONNX sessions per backend).
    pub workers: usize,
    /// ONNX Runtime intra-op threads per session.
    pub intra_threads: usize,
    pub image_limits: ImageLimits,
    /// Images per request (a scan is six).
    pub max_images: usize,
    pub max_phrases: usize,
    pub max_phrase_bytes: usize,
    /// Smallest instance, as a fraction of the image area.
    pub min_instance_area: f32,
    /// Instances per phrase and image.
    pub max_instances: usize,
    /// None: no `grounding-dino` backend.
    pub grounding_dino: Option<GroundingDinoConfig>,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        let seg = NaviSegOptions::default();
        PerceptionConfig {
            server: ServerConfig::ephemeral(),
            model_dir: PathBuf::from(DEFAULT_DIR),
            default_backend: crate::navi_seg::NAME.into(),
            workers: 2,
            intra_threads: 1,
            image_limits: ImageLimits {
                max_width: 2048,
                max_height: 2048,
                max_bytes: 12 * 1024 * 1024,
            },
            max_images: 6,
            max_phrases: 16,
            max_phrase_bytes: 256,
            min_instance_area: seg.min_instance_area,
            max_instances: seg.max_instances,
            grounding_dino: None,
        }
    }
}

impl PerceptionConfig {
    pub const DEFAULT_PORT: u16 = 50052;

    pub fn from_source(src: &EnvSource) -> Result<Self, ConfigError> {
        let s = src.section("PERCEPTION");
        let d = PerceptionConfig::default();
        let gdino_model: Option<String> = s.opt("GDINO_MODEL")?;
        let gdino_vocab: Option<String> = s.opt("GDINO_VOCAB")?;
        let box_threshold = s.bounded("GDINO_BOX_THRESHOLD", 0.35f32, 0.0, 1.0)?;
        let text_threshold = s.bounded("GDINO_TEXT_THRESHOLD", 0.25f32, 0.0, 1.0)?;
        let sam_encoder: Option<String> = s.opt("SAM_ENCODER")?;
        let sam_decoder: Option<String> = s.opt("SAM_DECODER")?;
        let sam = match (sam_encoder, sam_decoder) {
            (Some(e), Some(d)) => Some(SamConfig {
                encoder: e.into(),
                decoder: d.into(),
            }),
            (None, None) => None,
            (Some(_), None) | (None, Some(_)) => {
                return Err(ConfigError::Missing {
                    var: "NAVI_PERCEPTION_SAM_ENCODER and NAVI_PERCEPTION_SAM_DECODER (both or neither)"
                        .into(),
                });
            }
        };
        let grounding_dino = match (gdino_model, gdino_vocab) {
            (Some(model), Some(vocab)) => Some(GroundingDinoConfig {
                model: model.into(),
                vocab: vocab.into(),
                box_threshold,
                text_threshold,
                sam,
            }),
            (None, None) if sam.is_none() => None,
            (None, None) => {
                return Err(ConfigError::Missing {
                    var: "NAVI_PERCEPTION_GDINO_MODEL (SAM refines GroundingDINO boxes)".into(),
                });
            }
            (Some(_), None) => {
                return Err(ConfigError::Missing {
                    var: "NAVI_PERCEPTION_GDINO_VOCAB".into(),
                });
            }
            (None, Some(_)) => {
                return Err(ConfigError::Missing {
                    var: "NAVI_PERCEPTION_GDINO_MODEL".into(),
                });
            }
        };
        let cfg = PerceptionConfig {
            server: ServerConfig::from_section(&s, Self::DEFAULT_PORT)?,
            model_dir: s
                .get("MODEL_DIR", d.model_dir.display().to_string())?
                .into(),
            default_backend: s.get("DEFAULT_BACKEND", d.default_backend)?,
            workers: s.bounded("WORKERS", d.workers, 1, 64)?,
            intra_threads: s.bounded("INTRA_THREADS", d.intra_threads, 1, 64)?,
            image_limits: ImageLimits {
                max_width: s.bounded("MAX_IMAGE_WIDTH", d.image_limits.max_width, 16, 8192)?,
                max_height: s.bounded("MAX_IMAGE_HEIGHT", d.image_limits.max_height, 16, 8192)?,
                max_bytes: s.bounded(
                    "MAX_IMAGE_BYTES",
                    d.image_limits.max_bytes,
                    1024,
                    64 * 1024 * 1024,
                )?,
            },
            max_images: s.bounded("MAX_IMAGES", d.max_images, 1, 64)?,
            max_phrases: s.bounded("MAX_PHRASES", d.max_phrases, 1, 256)?,
            max_phrase_bytes: s.bounded("MAX_PHRASE_BYTES", d.max_phrase_bytes, 8, 4096)?,
            min_instance_area: s.bounded("MIN_INSTANCE_AREA", d.min_instance_area, 0.0, 1.0)?,
            max_instances: s.bounded("MAX_INSTANCES", d.max_instances, 1, 1024)?,
            grounding_dino,
        };
        if !["navi-seg", "grounding-dino"].contains(&cfg.default_backend.as_str()) {
            return Err(ConfigError::Malformed {
                var: "NAVI_PERCEPTION_DEFAULT_BACKEND".into(),
                value: cfg.default_backend,
                expected: "navi-seg or grounding-dino".into(),
            });
        }
        if cfg.default_backend == "grounding-dino" && cfg.grounding_dino.is_none() {
            return Err(ConfigError::Missing {
                var: "NAVI_PERCEPTION_GDINO_MODEL (the default backend is grounding-dino)".into(),
            });
        }
        s.finish()?;
        Ok(cfg)
    }

    /// The navi-seg options these settings imply.
    pub fn navi_seg_options(&self) -> NaviSegOptions {
        NaviSegOptions {
            intra_threads: self.intra_threads,
            sessions: self.workers,
            min_instance_area: self.min_instance_area,
            max_instances: self.max_instances,
            ..NaviSegOptions::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_values_name_their_variable() {
        for (pairs, var) in [
            (
                vec![("NAVI_PERCEPTION_WORKERS", "0")],
                "NAVI_PERCEPTION_WORKERS",
            ),
            (
                vec![("NAVI_PERCEPTION_MAX_IMAGES", "six")],
                "NAVI_PERCEPTION_MAX_IMAGES",
            ),
            (
                vec![("NAVI_PERCEPTION_MIN_INSTANCE_AREA", "2")],
                "NAVI_PERCEPTION_MIN_INSTANCE_AREA",
            ),
            (
                vec![("NAVI_PERCEPTION_DEFAULT_BACKEND", "yolo")],
                "NAVI_PERCEPTION_DEFAULT_BACKEND",
            ),
            (
                vec![("NAVI_PERCEPTION_GDINO_MODEL", "/m.onnx")],
                "NAVI_PERCEPTION_GDINO_VOCAB",
            ),
            (
                vec![("NAVI_PERCEPTION_SAM_ENCODER", "/e.onnx")],
                "NAVI_PERCEPTION_SAM_DECODER",
            ),
            (
                vec![("NAVI_PERCEPTION_MODELDIR", "x")],
                "NAVI_PERCEPTION_MODELDIR",
            ),
        ] {
            let err = PerceptionConfig::from_source(&EnvSource::from_pairs(pairs)).expect_err(var);
            assert!(err.to_string().contains(var), "{err}");
        }
        let ok = PerceptionConfig::from_source(&EnvSource::from_pairs([
            ("NAVI_PERCEPTION_INTRA_THREADS", "2"),
            ("NAVI_PERCEPTION_MODEL_DIR", "/models/seg"),
            ("NAVI_PERCEPTION_GDINO_MODEL", "/m/gdino.onnx"),
            ("NAVI_PERCEPTION_GDINO_VOCAB", "/m/vocab.txt"),
        ]))
        .expect("valid");
        assert_eq!(ok.intra_threads, 2);
        assert_eq!(ok.model_dir, PathBuf::from("/models/seg"));
        let g = ok.grounding_dino.expect("gdino");
        assert_eq!(g.box_threshold, 0.35);
        assert!(g.sam.is_none());
        let d = PerceptionConfig::from_source(&EnvSource::default()).expect("defaults");
        assert_eq!(d.server.listen.port(), PerceptionConfig::DEFAULT_PORT);
        assert_eq!(d.max_images, 6);
    }
}
