//! Debug the oracle on one episode: `cargo run -p navi-world --example oracle_debug SEED`.
use navi_world::{
    EpisodeSpec, MotionConfig, TopDownMap, World, WorldConfig, WorldKind, oracle_actions,
    sample_episode, step,
};
use rand::SeedableRng;

fn main() -> Result<(), navi_world::WorldError> {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(8);
    let w = World::generate(&WorldConfig::new(
        1000 + seed,
        if seed.is_multiple_of(3) {
            WorldKind::Office
        } else {
            WorldKind::Home
        },
    ))?;
    let e = sample_episode(
        &w,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        &EpisodeSpec::default(),
    )?;
    let cfg = if seed % 5 == 4 {
        MotionConfig::paper_robot()
    } else if seed.is_multiple_of(2) {
        MotionConfig::r2r_ce()
    } else {
        MotionConfig::default()
    };
    let actions = oracle_actions(&w, &e.start, e.goal, &cfg, 500);
    let mut pose = e.start;
    let mut traj = vec![pose.position];
    for a in &actions {
        let o = step(w.nav(), &pose, *a, &cfg);
        pose = o.pose;
        traj.push(pose.position);
    }
    println!(
        "actions {} geo {:.2} end {:?} goal {:?} dist {:?}",
        actions.len(),
        e.geodesic_distance_m,
        pose.position,
        e.goal,
        w.nav().geodesic_distance(pose.position, e.goal)
    );
    let mut map = TopDownMap::new(&w, 30.0);
    map.polyline(&e.reference_path, [0, 0, 255], 3);
    map.polyline(&traj, [255, 0, 0], 1);
    map.marker(e.goal, [0, 200, 0], 5);
    map.image
        .write_png(std::path::Path::new("/tmp/navi-world-oracle.png"))?;
    Ok(())
}
