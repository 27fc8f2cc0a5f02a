//! `NAVI_LOCALNAV_*` settings.

use crate::tracker::TrackerConfig;
use navi_domain::ImageLimits;
use navi_service::{ConfigError, EnvSource, ServerConfig};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct LocalNavConfig {
    pub server: ServerConfig,
    /// Concurrent segment streams; one more is refused with RESOURCE_EXHAUSTED.
    pub max_segments: usize,
    /// Frames processed at once (the bounded pool for OpenCV / ONNX work).
    pub workers: usize,
    /// Step bound of a segment whose start leaves `max_steps` at 0, and the largest a
    /// client may ask for.
    pub default_max_steps: u32,
    pub max_steps_limit: u32,
    /// Wall-time bound of a segment whose start leaves `timeout_ms` at 0, and the
    /// largest a client may ask for.
    pub default_timeout: Duration,
    pub max_timeout: Duration,
    /// Time a new stream may take to send its SegmentStart.
    pub start_timeout: Duration,
    /// Time a running segment waits for the client's next frame after a reply; then
    /// the stream ends DEADLINE_EXCEEDED and frees its slot.
    pub idle_timeout: Duration,
    /// Servo heading tolerance when the start leaves `align_tolerance_deg` at 0.
    pub align_tolerance_deg: f64,
    /// Bounds on every image a client sends.
    pub image_limits: ImageLimits,
    /// A ViNT ONNX export; without it the `vint` policy is refused.
    pub vint_model: Option<PathBuf>,
    pub vint_threads: usize,
    pub tracker: TrackerConfig,
}

impl Default for LocalNavConfig {
    fn default() -> Self {
        LocalNavConfig {
            server: ServerConfig::ephemeral(),
            max_segments: 256,
            workers: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(2),
            default_max_steps: 150,
            max_steps_limit: 2000,
            default_timeout: Duration::from_secs(120),
            max_timeout: Duration::from_secs(600),
            start_timeout: Duration::from_secs(30),
            idle_timeout: Duration::from_secs(30),
            align_tolerance_deg: 6.0,
            image_limits: ImageLimits {
                max_width: 2048,
                max_height: 2048,
                max_bytes: 8 * 1024 * 1024,
            },
            vint_model: None,
            vint_threads: 1,
            tracker: TrackerConfig::default(),
        }
    }
}

impl LocalNavConfig {
    pub const DEFAULT_PORT: u16 = 50054;

    pub fn from_source(src: &EnvSource) -> Result<Self, ConfigError> {
        let s = src.section("LOCALNAV");
        let d = LocalNavConfig::default();
        let dt = &d.tracker;
        let max_side: u32 = s.bounded("MAX_IMAGE_SIDE", d.image_limits.max_width, 16, 8192)?;
        let cfg = LocalNavConfig {
            server: ServerConfig::from_section(&s, Self::DEFAULT_PORT)?,
            max_segments: s.bounded("MAX_SEGMENTS", d.max_segments, 1, 100_000)?,
            workers: s.bounded("WORKERS", d.workers, 1, 1024)?,
            default_max_steps: s.bounded("DEFAULT_MAX_STEPS", d.default_max_steps, 1, 100_000)?,
            max_steps_limit: s.bounded("MAX_STEPS_LIMIT", d.max_steps_limit, 1, 100_000)?,
            default_timeout: s.millis("DEFAULT_TIMEOUT_MS", d.default_timeout)?,
            max_timeout: s.millis("MAX_TIMEOUT_MS", d.max_timeout)?,
            start_timeout: s.millis("START_TIMEOUT_MS", d.start_timeout)?,
            idle_timeout: s.millis("IDLE_TIMEOUT_MS", d.idle_timeout)?,
            align_tolerance_deg: s.bounded(
                "ALIGN_TOLERANCE_DEG",
                d.align_tolerance_deg,
                0.1,
                45.0,
            )?,
            image_limits: ImageLimits {
                max_width: max_side,
                max_height: max_side,
                max_bytes: s.bounded(
                    "MAX_IMAGE_BYTES",
                    d.image_limits.max_bytes,
                    1024,
                    256 * 1024 * 1024,
                )?,
            },
            vint_model: s.opt("VINT_MODEL")?,
            vint_threads: s.bounded("VINT_THREADS", d.vint_threads, 1, 64)?,
            tracker: TrackerConfig {
                window_half_px: s.bounded("TRACK_WINDOW_HALF_PX", dt.window_half_px, 4, 256)?,
                max_features: s.bounded("TRACK_MAX_FEATURES", dt.max_features, 4, 500)?,
                min_features: s.bounded("TRACK_MIN_FEATURES", dt.min_features, 3, 100)?,
                fb_max_px: s.bounded("TRACK_FB_MAX_PX", dt.fb_max_px, 0.05, 20.0)?,
                widen_on_plain: s.get("TRACK_WIDEN_ON_PLAIN", dt.widen_on_plain)?,
                ..dt.clone()
            },
        };
        s.finish()?;
        let invalid = |var: &str, value: String, expected: &str| ConfigError::Malformed {
            var: var.into(),
            value,
            expected: expected.into(),
        };
        if cfg.default_max_steps > cfg.max_steps_limit {
            return Err(invalid(
                "NAVI_LOCALNAV_DEFAULT_MAX_STEPS",
                cfg.default_max_steps.to_string(),
                "at most NAVI_LOCALNAV_MAX_STEPS_LIMIT",
            ));
        }
        if cfg.default_timeout > cfg.max_timeout || cfg.default_timeout.is_zero() {
            return Err(invalid(
                "NAVI_LOCALNAV_DEFAULT_TIMEOUT_MS",
                cfg.default_timeout.as_millis().to_string(),
                "a positive value of at most NAVI_LOCALNAV_MAX_TIMEOUT_MS",
            ));
        }
        if cfg.idle_timeout.is_zero() {
            return Err(invalid(
                "NAVI_LOCALNAV_IDLE_TIMEOUT_MS",
                "0".into(),
                "a positive value",
            ));
        }
        if cfg.tracker.min_features > cfg.tracker.max_features {
            return Err(invalid(
                "NAVI_LOCALNAV_TRACK_MIN_FEATURES",
                cfg.tracker.min_features.to_string(),
                "at most NAVI_LOCALNAV_TRACK_MAX_FEATURES",
            ));
        }
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_values_name_their_variable() {
        for (var, value) in [
            ("NAVI_LOCALNAV_MAX_SEGMENTS", "0"),
            ("NAVI_LOCALNAV_ALIGN_TOLERANCE_DEG", "90"),
            ("NAVI_LOCALNAV_DEFAULT_MAX_STEPS", "5000"),
            ("NAVI_LOCALNAV_DEFAULT_TIMEOUT_MS", "0"),
            ("NAVI_LOCALNAV_IDLE_TIMEOUT_MS", "0"),
            ("NAVI_LOCALNAV_TRACK_FB_MAX_PX", "x"),
            ("NAVI_LOCALNAV_WORKRES", "2"),
        ] {
            let err =
                LocalNavConfig::from_source(&EnvSource::from_pairs([(var, value)])).expect_err(var);
            assert!(err.to_string().contains(var), "{err}");
        }
    }

    #[test]
    fn values_are_read() {
        let cfg = LocalNavConfig::from_source(&EnvSource::from_pairs([
            ("NAVI_LOCALNAV_WORKERS", "3"),
            ("NAVI_LOCALNAV_MAX_IMAGE_SIDE", "640"),
            ("NAVI_LOCALNAV_VINT_MODEL", "/models/vint.onnx"),
        ]))
        .expect("valid");
        assert_eq!(cfg.workers, 3);
        assert_eq!(cfg.image_limits.max_height, 640);
        assert_eq!(cfg.vint_model, Some(PathBuf::from("/models/vint.onnx")));
        assert_eq!(cfg.server.listen.port(), LocalNavConfig::DEFAULT_PORT);
    }
}
