//! `NAVI_PLACE_*` settings (plus the global `NAVI_REDIS_URL`).

use crate::associate::Thresholds;
use crate::matchview::MatchViewParams;
use navi_domain::ImageLimits;
use navi_service::{ConfigError, EnvSource, GlobalConfig, ServerConfig};
use std::path::PathBuf;
use std::time::Duration;

/// A user-supplied ONNX VPR model.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxModelConfig {
    pub path: PathBuf,
    pub input_width: u32,
    pub input_height: u32,
}

#[derive(Debug, Clone)]
pub struct PlaceConfig {
    pub server: ServerConfig,
    /// Redis for descriptor caching; None = no cache.
    pub redis_url: Option<String>,
    pub cache_prefix: String,
    pub cache_ttl: Duration,
    pub cache_max_value_bytes: usize,
    /// None = the no-weights `bow-orb` backend.
    pub onnx_model: Option<OnnxModelConfig>,
    /// Concurrent blocking vision jobs.
    pub workers: usize,
    pub image_limits: ImageLimits,
    pub max_candidates: usize,
    pub max_keyframes: usize,
    pub thresholds: Thresholds,
    pub match_view: MatchViewParams,
}

impl Default for PlaceConfig {
    fn default() -> Self {
        PlaceConfig {
            server: ServerConfig::ephemeral(),
            redis_url: None,
            cache_prefix: "navi:place:".into(),
            cache_ttl: Duration::from_secs(7 * 24 * 3600),
            cache_max_value_bytes: 2 * 1024 * 1024,
            onnx_model: None,
            workers: 2,
            image_limits: ImageLimits {
                max_width: 2048,
                max_height: 2048,
                max_bytes: 12 * 1024 * 1024,
            },
            max_candidates: 256,
            max_keyframes: 64,
            thresholds: Thresholds::default(),
            match_view: MatchViewParams::default(),
        }
    }
}

impl PlaceConfig {
    pub const DEFAULT_PORT: u16 = 50064;

    pub fn from_source(src: &EnvSource) -> Result<Self, ConfigError> {
        let global = GlobalConfig::from_source(src)?;
        let s = src.section("PLACE");
        let d = PlaceConfig::default();
        let dt = d.thresholds;
        let onnx_model = match s.opt::<String>("ONNX_MODEL")? {
            None => None,
            Some(path) => Some(OnnxModelConfig {
                path: PathBuf::from(path),
                input_width: s.bounded("ONNX_INPUT_WIDTH", 224, 8, 1024)?,
                input_height: s.bounded("ONNX_INPUT_HEIGHT", 224, 8, 1024)?,
            }),
        };
        if onnx_model.is_none() {
            // Read so that setting them without a model is not "unknown".
            let _: Option<u32> = s.opt("ONNX_INPUT_WIDTH")?;
            let _: Option<u32> = s.opt("ONNX_INPUT_HEIGHT")?;
        }
        let cfg = PlaceConfig {
            server: ServerConfig::from_section(&s, Self::DEFAULT_PORT)?,
            redis_url: global.redis_url.filter(|u| !u.is_empty()),
            cache_prefix: s.get("CACHE_PREFIX", d.cache_prefix)?,
            cache_ttl: s.millis("CACHE_TTL_MS", d.cache_ttl)?,
            cache_max_value_bytes: s.bounded(
                "CACHE_MAX_VALUE_BYTES",
                d.cache_max_value_bytes,
                1024,
                64 * 1024 * 1024,
            )?,
            onnx_model,
            workers: s.bounded("WORKERS", d.workers, 1, 256)?,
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
            max_candidates: s.bounded("MAX_CANDIDATES", d.max_candidates, 1, 10_000)?,
            max_keyframes: s.bounded("MAX_KEYFRAMES", d.max_keyframes, 1, 1024)?,
            thresholds: Thresholds {
                verify_top_k: s.bounded("VERIFY_TOP_K", dt.verify_top_k, 1, 64)?,
                verify_shifts: s.bounded("VERIFY_SHIFTS", dt.verify_shifts, 1, 6)?,
                shift_margin: s.bounded("SHIFT_MARGIN", dt.shift_margin, 0.0, 2.0)?,
                verify_min_retrieval: s.bounded(
                    "VERIFY_MIN_RETRIEVAL",
                    dt.verify_min_retrieval,
                    -1.0,
                    1.0,
                )?,
                same_min_inliers: s.bounded("SAME_MIN_INLIERS", dt.same_min_inliers, 1, 100_000)?,
                same_min_views: s.bounded("SAME_MIN_VIEWS", dt.same_min_views, 0, 6)?,
                view_min_inliers: s.bounded("VIEW_MIN_INLIERS", dt.view_min_inliers, 1, 10_000)?,
                same_min_retrieval: s.bounded(
                    "SAME_MIN_RETRIEVAL",
                    dt.same_min_retrieval,
                    -1.0,
                    1.0,
                )?,
                runner_up_ratio: s.bounded("RUNNER_UP_RATIO", dt.runner_up_ratio, 0.0, 1.0)?,
                ambiguous_min_inliers: s.bounded(
                    "AMBIGUOUS_MIN_INLIERS",
                    dt.ambiguous_min_inliers,
                    0,
                    100_000,
                )?,
                ambiguous_min_retrieval: s.bounded(
                    "AMBIGUOUS_MIN_RETRIEVAL",
                    dt.ambiguous_min_retrieval,
                    -1.0,
                    2.0,
                )?,
                semantic_min_agreement: s.bounded(
                    "SEMANTIC_MIN_AGREEMENT",
                    dt.semantic_min_agreement,
                    0.0,
                    1.0,
                )?,
                match_ratio: s.bounded("MATCH_RATIO", dt.match_ratio, 0.1, 1.0)?,
                match_max_hamming: s.bounded("MATCH_MAX_HAMMING", dt.match_max_hamming, 1, 256)?,
                planar_threshold_px: s.bounded(
                    "PLANAR_THRESHOLD_PX",
                    dt.planar_threshold_px,
                    0.1,
                    20.0,
                )?,
                yaw_tolerance_deg: s.bounded(
                    "YAW_TOLERANCE_DEG",
                    dt.yaw_tolerance_deg,
                    0.5,
                    180.0,
                )?,
                hfov_deg: s.bounded("HFOV_DEG", dt.hfov_deg, 10.0, 170.0)?,
            },
            match_view: MatchViewParams {
                min_inliers: s.bounded(
                    "MATCHVIEW_MIN_INLIERS",
                    d.match_view.min_inliers,
                    4,
                    10_000,
                )?,
                ..d.match_view
            },
        };
        if cfg.thresholds.ambiguous_min_inliers > cfg.thresholds.same_min_inliers {
            return Err(ConfigError::Malformed {
                var: "NAVI_PLACE_AMBIGUOUS_MIN_INLIERS".into(),
                value: cfg.thresholds.ambiguous_min_inliers.to_string(),
                expected: "at most NAVI_PLACE_SAME_MIN_INLIERS".into(),
            });
        }
        s.finish()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_values_name_their_variable() {
        for (var, value) in [
            ("NAVI_PLACE_WORKERS", "0"),
            ("NAVI_PLACE_SAME_MIN_INLIERS", "many"),
            ("NAVI_PLACE_SAME_MIN_VIEWS", "7"),
            ("NAVI_PLACE_MATCH_RATIO", "3"),
            ("NAVI_PLACE_CACHE_TTL_MS", "1h"),
            ("NAVI_PLACE_AMBIGUOUS_MIN_INLIERS", "99999"),
            ("NAVI_PLACE_THRESHOLD", "1"),
        ] {
            let err =
                PlaceConfig::from_source(&EnvSource::from_pairs([(var, value)])).expect_err(var);
            assert!(err.to_string().contains(var), "{err}");
        }
        let ok = PlaceConfig::from_source(&EnvSource::from_pairs([
            ("NAVI_REDIS_URL", "redis://127.0.0.1:6379"),
            ("NAVI_PLACE_SAME_MIN_INLIERS", "80"),
            ("NAVI_PLACE_CACHE_TTL_MS", "60000"),
        ]))
        .expect("valid");
        assert_eq!(ok.thresholds.same_min_inliers, 80);
        assert_eq!(ok.cache_ttl, Duration::from_secs(60));
        assert_eq!(ok.redis_url.as_deref(), Some("redis://127.0.0.1:6379"));
    }
}
