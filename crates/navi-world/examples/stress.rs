//! Generate many worlds and episodes: `cargo run --release -p navi-world --example stress [n]`.
use navi_world::{EpisodeSpec, World, WorldConfig, WorldKind, sample_episode};
use rand::SeedableRng;

fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(300);
    let t0 = std::time::Instant::now();
    let mut fails = 0;
    for seed in 0..n {
        let kind = if seed % 2 == 1 {
            WorldKind::Office
        } else {
            WorldKind::Home
        };
        match World::generate(&WorldConfig::new(seed, kind)) {
            Ok(w) => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                if let Err(e) = sample_episode(&w, &mut rng, &EpisodeSpec::default()) {
                    println!("seed {seed}: episode: {e}");
                    fails += 1;
                }
            }
            Err(e) => {
                println!("seed {seed}: world: {e}");
                fails += 1;
            }
        }
    }
    println!(
        "{n} worlds+episodes, {fails} failures, {:.1} ms each",
        t0.elapsed().as_secs_f64() * 1000.0 / n as f64
    );
}
