//! `NAVI_SIM_*` settings.

use navi_service::{ConfigError, EnvSource, ServerConfig};
use std::path::PathBuf;
use std::time::Duration;

/// How frames travel to the agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameEncoding {
    /// Raw RGB8: cheapest on loopback.
    Raw,
    Png,
}

impl std::str::FromStr for FrameEncoding {
    type Err = ();
    fn from_str(s: &str) -> Result<Self, ()> {
        match s {
            "raw" => Ok(FrameEncoding::Raw),
            "png" => Ok(FrameEncoding::Png),
            _ => Err(()),
        }
    }
}

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub server: ServerConfig,
    /// Base seed of the built-in benchmark.
    pub seed: u64,
    /// Episodes per built-in split.
    pub episodes_per_split: usize,
    /// Extra R2R-CE files: `name=path` pairs (`NAVI_SIM_DATASETS`, comma-separated).
    pub datasets: Vec<(String, PathBuf)>,
    pub max_sessions: usize,
    pub idle_timeout: Duration,
    pub max_actions: u32,
    pub forward_step_m: f32,
    pub turn_step_deg: f32,
    pub width: u32,
    pub height: u32,
    pub hfov_deg: f32,
    /// Camera height above the floor, metres (BodySpec says it to the agent).
    pub camera_height_m: f32,
    pub sensor_noise_std: f32,
    /// Slide along obstacles (Habitat's default) or stop at contact (a robot).
    pub sliding: bool,
    /// Every surface in one flat colour (`World::plain_surfaces`): an evaluation of
    /// the agent on untextured worlds.
    pub plain_surfaces: bool,
    /// Gaussian actuation noise: std of the forward distance (m) and of the heading
    /// error per action (degrees); 0 and 0 is none.
    pub actuation_forward_std_m: f32,
    pub actuation_turn_std_deg: f32,
    pub success_radius_m: f32,
    pub frame_encoding: FrameEncoding,
    /// Worlds kept built in memory.
    pub world_cache: usize,
    /// Most episodes one `ListEpisodes` page holds (a smaller page size asked for
    /// wins); the rest come with `next_page_token`.
    pub max_page_size: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            server: ServerConfig::ephemeral(),
            seed: 2026,
            episodes_per_split: 100,
            datasets: Vec::new(),
            max_sessions: 512,
            idle_timeout: Duration::from_secs(600),
            max_actions: 500,
            forward_step_m: 0.25,
            // The paper's R2R-CE protocol (VLN-CE's 15 stays an option).
            turn_step_deg: 10.0,
            width: 224,
            height: 224,
            hfov_deg: 90.0,
            camera_height_m: 1.25,
            sensor_noise_std: 0.0,
            sliding: true,
            plain_surfaces: false,
            actuation_forward_std_m: 0.0,
            actuation_turn_std_deg: 0.0,
            success_radius_m: 3.0,
            frame_encoding: FrameEncoding::Raw,
            world_cache: 16,
            max_page_size: 1000,
        }
    }
}

impl SimConfig {
    pub const DEFAULT_PORT: u16 = 50061;

    pub fn from_source(src: &EnvSource) -> Result<Self, ConfigError> {
        let s = src.section("SIM");
        let d = SimConfig::default();
        let datasets_raw: Option<String> = s.opt("DATASETS")?;
        let mut datasets = Vec::new();
        for item in datasets_raw
            .iter()
            .flat_map(|v| v.split(','))
            .map(str::trim)
            .filter(|v| !v.is_empty())
        {
            let Some((name, path)) = item.split_once('=') else {
                return Err(ConfigError::Malformed {
                    var: "NAVI_SIM_DATASETS".into(),
                    value: item.into(),
                    expected: "name=path pairs separated by commas".into(),
                });
            };
            datasets.push((name.trim().to_string(), PathBuf::from(path.trim())));
        }
        let frame_encoding = match s.opt::<String>("FRAME_ENCODING")? {
            None => d.frame_encoding,
            Some(v) => v.parse().map_err(|()| ConfigError::Malformed {
                var: "NAVI_SIM_FRAME_ENCODING".into(),
                value: v.clone(),
                expected: "raw or png".into(),
            })?,
        };
        let cfg = SimConfig {
            server: ServerConfig::from_section(&s, Self::DEFAULT_PORT)?,
            seed: s.get("SEED", d.seed)?,
            episodes_per_split: s.bounded(
                "EPISODES_PER_SPLIT",
                d.episodes_per_split,
                1,
                100_000,
            )?,
            datasets,
            max_sessions: s.bounded("MAX_SESSIONS", d.max_sessions, 1, 100_000)?,
            idle_timeout: s.millis("IDLE_TIMEOUT_MS", d.idle_timeout)?,
            max_actions: s.bounded("MAX_ACTIONS", d.max_actions, 1, 100_000)?,
            forward_step_m: s.bounded("FORWARD_STEP_M", d.forward_step_m, 0.01, 5.0)?,
            turn_step_deg: s.bounded("TURN_STEP_DEG", d.turn_step_deg, 0.5, 180.0)?,
            width: s.bounded("WIDTH", d.width, 16, 2048)?,
            height: s.bounded("HEIGHT", d.height, 16, 2048)?,
            hfov_deg: s.bounded("HFOV_DEG", d.hfov_deg, 10.0, 170.0)?,
            camera_height_m: s.bounded("CAMERA_HEIGHT_M", d.camera_height_m, 0.2, 3.0)?,
            sensor_noise_std: s.bounded("SENSOR_NOISE_STD", d.sensor_noise_std, 0.0, 64.0)?,
            sliding: s.get("SLIDING", d.sliding)?,
            plain_surfaces: s.get("PLAIN_SURFACES", d.plain_surfaces)?,
            actuation_forward_std_m: s.bounded(
                "ACTUATION_FORWARD_STD_M",
                d.actuation_forward_std_m,
                0.0,
                1.0,
            )?,
            actuation_turn_std_deg: s.bounded(
                "ACTUATION_TURN_STD_DEG",
                d.actuation_turn_std_deg,
                0.0,
                45.0,
            )?,
            success_radius_m: s.bounded("SUCCESS_RADIUS_M", d.success_radius_m, 0.1, 50.0)?,
            frame_encoding,
            max_page_size: s.bounded("MAX_PAGE_SIZE", d.max_page_size, 1, 1000)?,
            world_cache: s.bounded("WORLD_CACHE", d.world_cache, 1, 1024)?,
        };
        s.finish()?;
        Ok(cfg)
    }

    pub fn motion(&self) -> navi_world::MotionConfig {
        navi_world::MotionConfig {
            forward_step_m: self.forward_step_m,
            turn_step_deg: self.turn_step_deg,
            actuation_noise: (self.actuation_forward_std_m > 0.0
                || self.actuation_turn_std_deg > 0.0)
                .then_some(navi_world::ActuationNoise {
                    forward_std_m: self.actuation_forward_std_m,
                    turn_std_deg: self.actuation_turn_std_deg,
                }),
            sliding: self.sliding,
        }
    }

    pub fn render(&self) -> navi_world::RenderConfig {
        navi_world::RenderConfig {
            width: self.width as usize,
            height: self.height as usize,
            hfov_deg: self.hfov_deg,
            camera_height_m: self.camera_height_m,
            noise_std: (self.sensor_noise_std > 0.0).then_some(self.sensor_noise_std),
            noise_seed: self.seed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_values_name_their_variable() {
        for (var, value) in [
            ("NAVI_SIM_MAX_ACTIONS", "0"),
            ("NAVI_SIM_HFOV_DEG", "400"),
            ("NAVI_SIM_FORWARD_STEP_M", "abc"),
            ("NAVI_SIM_FRAME_ENCODING", "bmp"),
            ("NAVI_SIM_DATASETS", "nopath"),
            ("NAVI_SIM_WIDHT", "10"),
        ] {
            let err =
                SimConfig::from_source(&EnvSource::from_pairs([(var, value)])).expect_err(var);
            assert!(err.to_string().contains(var), "{err}");
        }
        let ok = SimConfig::from_source(&EnvSource::from_pairs([
            ("NAVI_SIM_TURN_STEP_DEG", "30"),
            ("NAVI_SIM_DATASETS", "opennav=/data/a.json.gz, mine=/b.json"),
        ]))
        .expect("valid");
        assert_eq!(ok.turn_step_deg, 30.0);
        assert_eq!(ok.datasets.len(), 2);
    }
}
