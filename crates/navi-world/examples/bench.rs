//! Render benchmark: `cargo run --release -p navi-world --example bench [frames]`.

use navi_world::{RenderConfig, World, WorldConfig, WorldKind, bench_render};

fn main() -> Result<(), navi_world::WorldError> {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(5000);
    let cfg = RenderConfig::default();
    let mut total = 0.0;
    let seeds = [1u64, 2, 3, 4];
    for &seed in &seeds {
        let kind = if seed.is_multiple_of(2) {
            WorldKind::Office
        } else {
            WorldKind::Home
        };
        let world = World::generate(&WorldConfig::new(seed, kind))?;
        let fps = bench_render(&world, &cfg, n)?;
        println!(
            "seed {seed} ({kind:?}, {} rooms, {} objects): {fps:.0} frames/s at {}x{}",
            world.rooms().len(),
            world.objects().len(),
            cfg.width,
            cfg.height
        );
        total += fps;
    }
    println!("mean: {:.0} frames/s", total / seeds.len() as f64);
    Ok(())
}
