//! The built-in benchmark: deterministic worlds and R2R-CE episodes from seeds.
//!
//! Splits follow R2R: `train` and `val_seen` share scenes (different episodes),
//! `val_unseen` uses scenes no training episode ever sees. Scene ids are
//! `navi-sim/<kind>/<seed>`, so a scene is rebuilt from its id alone.

use navi_episodes::format::{
    Episode as R2rEpisode, EpisodeFile, EpisodeId, EpisodeInfo, Goal, GroundTruth, GtEntry,
    Instruction, TrajectoryId, yaw_to_quaternion,
};
use navi_world::{EpisodeSpec, MotionConfig, World, WorldConfig, WorldKind};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[derive(Debug, thiserror::Error)]
pub enum BenchmarkError {
    #[error("unknown split {0:?} (train, val_seen, val_unseen)")]
    UnknownSplit(String),
    #[error("scene {0:?} is not a built-in scene (navi-sim/<home|office>/<seed>)")]
    ForeignScene(String),
    #[error("world: {0}")]
    World(#[from] navi_world::WorldError),
    #[error("instruction: {0}")]
    Instruction(#[from] navi_episodes::EpisodesError),
    #[error("episode {episode}: {reason}")]
    Episode { episode: u64, reason: String },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Train,
    ValSeen,
    ValUnseen,
}

impl Split {
    pub fn parse(s: &str) -> Result<Split, BenchmarkError> {
        match s {
            "train" => Ok(Split::Train),
            "val_seen" => Ok(Split::ValSeen),
            "val_unseen" => Ok(Split::ValUnseen),
            other => Err(BenchmarkError::UnknownSplit(other.to_string())),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::ValSeen => "val_seen",
            Split::ValUnseen => "val_unseen",
        }
    }

    /// Number of distinct scenes of the split.
    pub fn scenes(self) -> u64 {
        match self {
            Split::Train | Split::ValSeen => 60,
            Split::ValUnseen => 11,
        }
    }

    fn scene_pool(self) -> u64 {
        match self {
            Split::Train | Split::ValSeen => 0,
            Split::ValUnseen => 1,
        }
    }

    fn episode_tag(self) -> u64 {
        match self {
            Split::Train => 11,
            Split::ValSeen => 12,
            Split::ValUnseen => 13,
        }
    }
}

fn mix(a: u64, b: u64) -> u64 {
    // splitmix64 of the pair: independent streams per (seed, purpose).
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The scene id of the `index`-th scene of a split.
pub fn scene_id(split: Split, seed: u64, index: u64) -> String {
    let scene_seed = mix(mix(seed, 0x5CE0E + split.scene_pool()), index) % 1_000_000_000;
    // Roughly one office for every two homes.
    let kind = if index % 3 == 2 { "office" } else { "home" };
    format!("navi-sim/{kind}/{scene_seed}")
}

/// The world configuration a built-in scene id stands for.
pub fn world_config(scene_id: &str) -> Result<WorldConfig, BenchmarkError> {
    let foreign = || BenchmarkError::ForeignScene(scene_id.to_string());
    let mut parts = scene_id.split('/');
    if parts.next() != Some("navi-sim") {
        return Err(foreign());
    }
    let kind = match parts.next() {
        Some("home") => WorldKind::Home,
        Some("office") => WorldKind::Office,
        _ => return Err(foreign()),
    };
    let seed: u64 = parts
        .next()
        .and_then(|s| s.parse().ok())
        .ok_or_else(foreign)?;
    if parts.next().is_some() {
        return Err(foreign());
    }
    Ok(WorldConfig::new(seed, kind))
}

/// Builds the world of a built-in scene.
pub fn build_world(scene_id: &str) -> Result<World, BenchmarkError> {
    Ok(World::generate(&world_config(scene_id)?)?)
}

/// Generates `n` episodes of a split, with their ground truth (the oracle follower's
/// actions under `motion`, and the locations they pass through).
pub fn generate(
    split: Split,
    n: usize,
    seed: u64,
    motion: &MotionConfig,
    max_actions: usize,
) -> Result<(EpisodeFile, GroundTruth), BenchmarkError> {
    let mut episodes = Vec::with_capacity(n);
    let mut gt = GroundTruth::new();
    let mut worlds: Vec<Option<World>> = (0..split.scenes()).map(|_| None).collect();
    for i in 0..n as u64 {
        let scene_index = (i % split.scenes()) as usize;
        let world = match &mut worlds[scene_index] {
            Some(w) => w,
            slot => slot.insert(build_world(&scene_id(split, seed, scene_index as u64))?),
        };
        let (episode, entry) = generate_one_in(world, split, i, seed, motion, max_actions)?;
        gt.insert(i.to_string(), entry);
        episodes.push(episode);
    }
    Ok((
        EpisodeFile {
            episodes,
            instruction_vocab: None,
            extra: Default::default(),
        },
        gt,
    ))
}

/// The scene of the `i`-th episode of a split.
pub fn episode_scene(split: Split, i: u64, seed: u64) -> String {
    scene_id(split, seed, i % split.scenes())
}

/// Generates only the `i`-th episode of a split (identical to `generate`'s).
pub fn generate_one(
    split: Split,
    i: u64,
    seed: u64,
    motion: &MotionConfig,
    max_actions: usize,
) -> Result<(R2rEpisode, GtEntry, World), BenchmarkError> {
    let world = build_world(&episode_scene(split, i, seed))?;
    let (e, g) = generate_one_in(&world, split, i, seed, motion, max_actions)?;
    Ok((e, g, world))
}

fn generate_one_in(
    world: &World,
    split: Split,
    i: u64,
    seed: u64,
    motion: &MotionConfig,
    max_actions: usize,
) -> Result<(R2rEpisode, GtEntry), BenchmarkError> {
    let scene = episode_scene(split, i, seed);
    let spec = EpisodeSpec::default();
    let mut rng = ChaCha8Rng::seed_from_u64(mix(mix(seed, split.episode_tag()), i));
    let ep = navi_world::sample_episode(world, &mut rng, &spec)?;
    let instruction = navi_episodes::instruction::generate(&ep.route, &mut rng)?;
    let actions = navi_world::oracle_actions(world, &ep.start, ep.goal, motion, max_actions);
    let mut pose = ep.start;
    let mut locations = vec![pose.position];
    let mut codes = Vec::with_capacity(actions.len());
    let mut forward_steps = 0;
    for a in &actions {
        let outcome = navi_world::step(world.nav(), &pose, *a, motion);
        pose = outcome.pose;
        codes.push(match a {
            navi_world::Action::Stop => navi_episodes::format::Action::Stop,
            navi_world::Action::MoveForward => {
                forward_steps += 1;
                locations.push(pose.position);
                navi_episodes::format::Action::Forward
            }
            navi_world::Action::TurnLeft => navi_episodes::format::Action::Left,
            navi_world::Action::TurnRight => navi_episodes::format::Action::Right,
        });
    }
    if codes.last() != Some(&navi_episodes::format::Action::Stop) {
        return Err(BenchmarkError::Episode {
            episode: i,
            reason: format!("oracle did not stop within {max_actions} actions"),
        });
    }
    let entry = GtEntry {
        locations,
        actions: codes,
        forward_steps,
        extra: Default::default(),
    };
    let episode = R2rEpisode {
        episode_id: EpisodeId::from(i),
        trajectory_id: TrajectoryId::from(i),
        scene_id: scene,
        start_position: ep.start.position,
        start_rotation: yaw_to_quaternion(ep.start.yaw_rad),
        info: EpisodeInfo {
            geodesic_distance: ep.geodesic_distance_m,
            extra: Default::default(),
        },
        goals: vec![Goal {
            position: ep.goal,
            radius: 3.0,
            extra: Default::default(),
        }],
        instruction: Instruction {
            instruction_text: instruction.text,
            instruction_tokens: None,
            extra: Default::default(),
        },
        reference_path: ep.reference_path.clone(),
        extra: Default::default(),
    };
    Ok((episode, entry))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_ids_round_trip_and_splits_are_disjoint() {
        for split in [Split::Train, Split::ValUnseen] {
            for i in 0..split.scenes() {
                let id = scene_id(split, 7, i);
                assert!(world_config(&id).is_ok(), "{id}");
            }
        }
        let train: std::collections::HashSet<String> = (0..Split::Train.scenes())
            .map(|i| scene_id(Split::Train, 7, i))
            .collect();
        for i in 0..Split::ValUnseen.scenes() {
            assert!(!train.contains(&scene_id(Split::ValUnseen, 7, i)));
        }
        assert_eq!(scene_id(Split::Train, 7, 3), scene_id(Split::ValSeen, 7, 3));
    }

    #[test]
    fn foreign_scenes_are_named_in_the_error() {
        for bad in [
            "mp3d/x8F5xyUWy9e/x8F5xyUWy9e.glb",
            "navi-sim/castle/1",
            "navi-sim/home/x",
            "navi-sim/home/1/2",
        ] {
            let err = world_config(bad).expect_err(bad);
            assert!(err.to_string().contains(bad));
        }
        assert!(Split::parse("test").is_err());
    }
}
