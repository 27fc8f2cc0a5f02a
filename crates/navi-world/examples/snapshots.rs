//! Write a montage of views (one row per room, four headings), its label
//! visualisation and a top-down map to /tmp:
//! `cargo run --release -p navi-world --example snapshots [seed] [home|office]`.

use std::path::PathBuf;

use navi_world::{
    EpisodeSpec, Pose, RenderConfig, Renderer, RgbImage, TopDownMap, World, WorldConfig, WorldKind,
    sample_episode,
};
use rand::SeedableRng;

fn blit(dst: &mut RgbImage, src: &[u8], w: usize, h: usize, ox: usize, oy: usize) {
    for y in 0..h {
        let d = ((oy + y) * dst.width + ox) * 3;
        dst.data[d..d + w * 3].copy_from_slice(&src[y * w * 3..(y + 1) * w * 3]);
    }
}

fn main() -> Result<(), navi_world::WorldError> {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let kind = if std::env::args().nth(2).as_deref() == Some("office") {
        WorldKind::Office
    } else {
        WorldKind::Home
    };
    let world = World::generate(&WorldConfig::new(seed, kind))?;
    let (w, h) = (224, 168);
    let mut r = Renderer::new(RenderConfig {
        width: w,
        height: h,
        ..Default::default()
    })?;
    let rows = world.rooms().len().min(6);
    let first = std::env::args()
        .nth(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(0usize);
    let mut montage = RgbImage::new(w * 4, h * rows, [0, 0, 0]);
    let mut labels = RgbImage::new(w * 4, h * rows, [0, 0, 0]);
    let mut map = TopDownMap::new(&world, 30.0);
    for (row, i) in (first..world.rooms().len()).take(rows).enumerate() {
        let room = &world.rooms()[i];
        let c = room.rect.center();
        let Some(p) = world.nav().snap_to_navigable([c[0], 0.0, c[1]], 2.0) else {
            continue;
        };
        println!(
            "row {row}: room {i} {:?} {:.1}x{:.1}",
            room.room_type,
            room.rect.width(),
            room.rect.depth()
        );
        for k in 0..4 {
            let pose = Pose {
                position: p,
                yaw_rad: k as f32 * std::f32::consts::FRAC_PI_2,
            };
            let f = r.render(&world, &pose);
            blit(&mut montage, &f.rgb, w, h, k * w, row * h);
            let lab: Vec<u8> = f
                .labels
                .iter()
                .flat_map(|&l| {
                    let v = (l as u32).wrapping_mul(2_654_435_761);
                    [(v >> 8) as u8, (v >> 16) as u8, (v >> 24) as u8]
                })
                .collect();
            blit(&mut labels, &lab, w, h, k * w, row * h);
        }
        map.marker(p, [255, 0, 0], 4);
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    if let Ok(ep) = sample_episode(&world, &mut rng, &EpisodeSpec::default()) {
        map.polyline(&ep.reference_path, [0, 0, 255], 3);
        map.marker(ep.goal, [0, 160, 0], 6);
        println!(
            "episode: {:.2} m, route {:?}",
            ep.geodesic_distance_m, ep.route
        );
    }
    montage.write_png(&PathBuf::from(format!(
        "/tmp/navi-world-{seed}-montage.png"
    )))?;
    labels.write_png(&PathBuf::from(format!("/tmp/navi-world-{seed}-labels.png")))?;
    map.image
        .write_png(&PathBuf::from(format!("/tmp/navi-world-{seed}-map.png")))?;
    Ok(())
}
