//! Dataset export helper: random navigable views with RGB and semantic labels.

use navi_episodes::route::RoomType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::WorldError;
use crate::motion::Pose;
use crate::render::{RenderConfig, Renderer};
use crate::world::World;

/// One exported view (privileged: labels and pose are ground truth).
#[derive(Debug, Clone)]
pub struct LabelledView {
    pub pose: Pose,
    pub room: Option<RoomType>,
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub labels: Vec<u8>,
    pub depth_m: Vec<f32>,
}

/// Sample `n` random navigable poses (deterministic in `seed`) and render each.
pub fn sample_labelled_views(
    world: &World,
    n: usize,
    seed: u64,
    cfg: &RenderConfig,
) -> Result<Vec<LabelledView>, WorldError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut r = Renderer::new(cfg.clone())?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let p = world
            .nav()
            .sample_navigable(&mut rng)
            .ok_or_else(|| WorldError::Sampling("no navigable cell".into()))?;
        let pose = Pose {
            position: p,
            yaw_rad: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
        };
        let f = r.render(world, &pose);
        out.push(LabelledView {
            pose,
            room: f.room,
            width: f.width,
            height: f.height,
            rgb: f.rgb.clone(),
            labels: f.labels.clone(),
            depth_m: f.depth_m.clone(),
        });
    }
    Ok(out)
}
