//! Evaluation of place association on the built-in simulator (evaluator side), and
//! the train-scene renders the shipped vocabulary is built from.
//!
//! The simulator's privileged poses are used only to BUILD labelled pairs: where the
//! two scans are taken and whether they are the same place. The association itself
//! sees only the rendered RGB of the two six-view scans, exactly as the service does.
//!
//! Pairs (one anchor scan, one query scan, the query starting at a random yaw):
//! - `revisit`: the query within 1 m (geodesic) of the anchor: label Same;
//! - `look_alike`: the anchor in a room, the query at the corresponding spot of a
//!   look-alike room elsewhere (same room type and `style_seed`: same size, textures
//!   and furnishing recipe), jittered by up to 0.5 m: label not Same;
//! - `neighbour`: the query 3-5 m (euclidean, and more than 3 m geodesic) away from
//!   the anchor, usually in the same room: label not Same.
//!
//! Scoring: only a Same decision is a positive; Ambiguous and New both count as "not
//! Same" (Ambiguous never advances the instruction), and the Ambiguous rate is
//! reported separately.

use navi_domain::{AnchorId, Association, RgbImage};
use navi_place::PlaceError;
use navi_place::associate::{self, Thresholds};
use navi_place::descriptor::{
    BowOrb, PlaceDescriptor, VOCAB_SCENES, VOCAB_SEED, VOCAB_VIEWS_PER_SCENE, Vocabulary,
};
use navi_place::features::OrbParams;
use navi_place::visit::{self, Visit};
use navi_sim::benchmark::{self, Split};
use navi_world::{Pose, RenderConfig, Renderer, World};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::time::Instant;

/// The kind of a labelled pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PairKind {
    Revisit,
    LookAlike,
    Neighbour,
}

impl PairKind {
    pub fn is_same(self) -> bool {
        self == PairKind::Revisit
    }
}

/// A labelled pair of scan poses (evaluator side only).
#[derive(Debug, Clone, Copy)]
pub struct PairSpec {
    pub kind: PairKind,
    pub scene: u64,
    pub anchor: Pose,
    pub query: Pose,
}

fn scan_images(renderer: &mut Renderer, world: &World, pose: &Pose) -> Vec<RgbImage> {
    (0..6)
        .map(|i| {
            let p = Pose::new(
                pose.position[0],
                pose.position[2],
                pose.yaw_rad + (i as f32 * 60.0).to_radians(),
            );
            let f = renderer.render(world, &p);
            RgbImage {
                width: f.width as u32,
                height: f.height as u32,
                data: f.rgb.clone(),
            }
        })
        .collect()
}

fn world_of(split: Split, seed: u64, scene: u64) -> Result<World, PlaceError> {
    benchmark::build_world(&benchmark::scene_id(split, seed, scene))
        .map_err(|e| PlaceError::World(e.to_string()))
}

fn renderer() -> Result<Renderer, PlaceError> {
    Renderer::new(RenderConfig::default()).map_err(|e| PlaceError::World(e.to_string()))
}

/// Single views from train scenes (random navigable poses): the vocabulary's data.
pub fn train_views(seed: u64, scenes: u64, per_scene: usize) -> Result<Vec<RgbImage>, PlaceError> {
    let mut r = renderer()?;
    let mut out = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7EA1);
    for s in 0..scenes {
        let world = world_of(Split::Train, seed, s % Split::Train.scenes())?;
        for _ in 0..per_scene {
            let Some(p) = world.nav().sample_navigable(&mut rng) else {
                continue;
            };
            let pose = Pose::new(p[0], p[2], rng.random_range(0.0..std::f32::consts::TAU));
            let f = r.render(&world, &pose);
            out.push(RgbImage {
                width: f.width as u32,
                height: f.height as u32,
                data: f.rgb.clone(),
            });
        }
    }
    Ok(out)
}

/// Renders views of train scenes (never val_unseen) and builds the `bow-orb`
/// vocabulary from them: the exact procedure behind the shipped file.
pub fn vocabulary_from_train() -> Result<Vocabulary, PlaceError> {
    let frames = train_views(VOCAB_SEED, VOCAB_SCENES, VOCAB_VIEWS_PER_SCENE)?;
    Vocabulary::build_from_frames(&frames)
}

fn random_yaw(rng: &mut ChaCha8Rng) -> f32 {
    rng.random_range(0.0..std::f32::consts::TAU)
}

/// A navigable point inside a room (not in a portal passage), away from walls.
fn sample_in_room(world: &World, rng: &mut ChaCha8Rng) -> Option<[f32; 3]> {
    for _ in 0..200 {
        let p = world.nav().sample_navigable(rng)?;
        if let Some(ri) = world.room_index_at(p[0], p[2]) {
            let r = world.rooms()[ri].rect;
            if r.expand(-0.4).contains(p[0], p[2]) {
                return Some(p);
            }
        }
    }
    None
}

fn revisit(world: &World, rng: &mut ChaCha8Rng) -> Option<(Pose, Pose)> {
    let a = sample_in_room(world, rng)?;
    for _ in 0..200 {
        let r = rng.random_range(0.0f32..1.0);
        let th = random_yaw(rng);
        let q = [a[0] + r * th.cos(), 0.0, a[2] + r * th.sin()];
        if !world.nav().is_navigable(q[0], q[2]) {
            continue;
        }
        if world
            .nav()
            .geodesic_distance(a, q)
            .is_some_and(|d| d <= 1.0)
        {
            return Some((
                Pose::new(a[0], a[2], random_yaw(rng)),
                Pose::new(q[0], q[2], random_yaw(rng)),
            ));
        }
    }
    None
}

fn neighbour(world: &World, rng: &mut ChaCha8Rng) -> Option<(Pose, Pose)> {
    let a = sample_in_room(world, rng)?;
    for _ in 0..400 {
        let r = rng.random_range(3.0f32..5.0);
        let th = random_yaw(rng);
        let q = [a[0] + r * th.cos(), 0.0, a[2] + r * th.sin()];
        if !world.nav().is_navigable(q[0], q[2]) || world.room_index_at(q[0], q[2]).is_none() {
            continue;
        }
        if world.nav().geodesic_distance(a, q).is_some_and(|d| d > 3.0) {
            return Some((
                Pose::new(a[0], a[2], random_yaw(rng)),
                Pose::new(q[0], q[2], random_yaw(rng)),
            ));
        }
    }
    None
}

/// Pairs of distinct rooms with the same type and style seed.
fn look_alike_rooms(world: &World) -> Vec<(usize, usize)> {
    let rooms = world.rooms();
    let mut out = Vec::new();
    for i in 0..rooms.len() {
        for j in 0..rooms.len() {
            if i != j
                && rooms[i].room_type == rooms[j].room_type
                && rooms[i].style_seed == rooms[j].style_seed
            {
                out.push((i, j));
            }
        }
    }
    out
}

fn look_alike(world: &World, rng: &mut ChaCha8Rng) -> Option<(Pose, Pose)> {
    let pairs = look_alike_rooms(world);
    if pairs.is_empty() {
        return None;
    }
    for _ in 0..200 {
        let (ia, ib) = pairs[rng.random_range(0..pairs.len())];
        let (ra, rb) = (world.rooms()[ia].rect, world.rooms()[ib].rect);
        let a = [
            rng.random_range(ra.x0 + 0.4..(ra.x1 - 0.4).max(ra.x0 + 0.41)),
            0.0,
            rng.random_range(ra.z0 + 0.4..(ra.z1 - 0.4).max(ra.z0 + 0.41)),
        ];
        if !world.nav().is_navigable(a[0], a[2]) || world.room_index_at(a[0], a[2]) != Some(ia) {
            continue;
        }
        let j = rng.random_range(0.0f32..0.5);
        let th = random_yaw(rng);
        let q = [
            a[0] - ra.x0 + rb.x0 + j * th.cos(),
            0.0,
            a[2] - ra.z0 + rb.z0 + j * th.sin(),
        ];
        if !world.nav().is_navigable(q[0], q[2]) || world.room_index_at(q[0], q[2]) != Some(ib) {
            continue;
        }
        return Some((
            Pose::new(a[0], a[2], random_yaw(rng)),
            Pose::new(q[0], q[2], random_yaw(rng)),
        ));
    }
    None
}

/// Calls `f` for each of `n` labelled pairs of `split` (half revisits, a quarter
/// look-alike rooms, a quarter neighbours; neighbours replace look-alikes in scenes
/// without look-alike rooms), spread evenly over the split's scenes.
pub fn for_each_pair(
    split: Split,
    seed: u64,
    n: usize,
    mut f: impl FnMut(&PairSpec, &World) -> Result<(), PlaceError>,
) -> Result<usize, PlaceError> {
    let scenes = split.scenes();
    let per_scene = n.div_ceil(scenes as usize).max(1);
    let mut made = 0;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9A1C_E5EE);
    'scenes: for s in 0..scenes {
        let world = world_of(split, seed, s)?;
        let mut made_here = 0;
        let mut attempts = 0;
        while made_here < per_scene && attempts < per_scene * 20 {
            if made >= n {
                break 'scenes;
            }
            attempts += 1;
            let kind = match made % 4 {
                0 | 2 => PairKind::Revisit,
                1 => PairKind::LookAlike,
                _ => PairKind::Neighbour,
            };
            let sampled = match kind {
                PairKind::Revisit => revisit(&world, &mut rng).map(|p| (kind, p)),
                PairKind::LookAlike => look_alike(&world, &mut rng)
                    .map(|p| (kind, p))
                    .or_else(|| neighbour(&world, &mut rng).map(|p| (PairKind::Neighbour, p))),
                PairKind::Neighbour => neighbour(&world, &mut rng).map(|p| (kind, p)),
            };
            let Some((kind, (anchor, query))) = sampled else {
                continue;
            };
            f(
                &PairSpec {
                    kind,
                    scene: s,
                    anchor,
                    query,
                },
                &world,
            )?;
            made += 1;
            made_here += 1;
        }
    }
    Ok(made)
}

/// Builds the visit of one scan (blocking, in-process, no cache).
pub fn visit_of(
    images: &[RgbImage],
    descriptor: &dyn PlaceDescriptor,
    orb: &OrbParams,
) -> Result<Visit, PlaceError> {
    let yaws: Vec<f64> = (0..6).map(|i| i as f64 * 60.0).collect();
    visit::describe_views(images, &yaws, descriptor, orb, String::new())
}

/// One evaluated pair.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PairResult {
    pub kind: PairKind,
    pub scene: u64,
    pub decision: &'static str,
    pub retrieval_score: f32,
    /// Jointly verified inliers, and the visit views holding enough of them.
    pub inliers: u32,
    pub views: u32,
    pub view_shift: i32,
    pub expected_shift: i32,
    pub pairs: Vec<associate::PairCheck>,
}

fn expected_shift(anchor: &Pose, query: &Pose) -> i32 {
    // The query's view i (yaw q0 + 60 i) looks where the anchor's view i + k does.
    let d = (query.yaw_rad - anchor.yaw_rad).to_degrees();
    ((d / 60.0).round() as i32).rem_euclid(6)
}

/// Runs BuildVisit + Associate on every pair (single candidate: the pair's anchor).
pub fn run_pairs(
    split: Split,
    seed: u64,
    n: usize,
    t: &Thresholds,
) -> Result<Vec<PairResult>, PlaceError> {
    let descriptor = BowOrb::shipped()?;
    let orb = OrbParams::default();
    let mut r = renderer()?;
    let mut out = Vec::with_capacity(n);
    for_each_pair(split, seed, n, |spec, world| {
        let a = visit_of(&scan_images(&mut r, world, &spec.anchor), &descriptor, &orb)?;
        let q = visit_of(&scan_images(&mut r, world, &spec.query), &descriptor, &orb)?;
        let res = associate::associate(&q, &[(AnchorId("anchor".into()), a)], t)?;
        let ev = &res.evidence[0];
        out.push(PairResult {
            kind: spec.kind,
            scene: spec.scene,
            decision: match res.association {
                Association::Same { .. } => "same",
                Association::New => "new",
                Association::Ambiguous { .. } => "ambiguous",
            },
            retrieval_score: ev.retrieval_score,
            inliers: ev.inliers,
            views: ev.views,
            view_shift: ev.view_shift,
            expected_shift: expected_shift(&spec.anchor, &spec.query),
            pairs: ev.pairs.clone(),
        });
        Ok(())
    })?;
    Ok(out)
}

/// Accuracy, precision, recall and F1 of Same over `results`.
pub fn score(results: &[PairResult]) -> serde_json::Value {
    let (mut tp, mut fp, mut fne, mut tn, mut amb, mut shift_ok) = (0, 0, 0, 0, 0, 0);
    let mut by_kind = serde_json::Map::new();
    for kind in [PairKind::Revisit, PairKind::LookAlike, PairKind::Neighbour] {
        let of: Vec<&PairResult> = results.iter().filter(|r| r.kind == kind).collect();
        let count = |d: &str| of.iter().filter(|r| r.decision == d).count();
        by_kind.insert(
            serde_json::to_value(kind)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            json!({"pairs": of.len(), "same": count("same"), "new": count("new"), "ambiguous": count("ambiguous")}),
        );
    }
    for r in results {
        let same = r.decision == "same";
        amb += (r.decision == "ambiguous") as usize;
        match (r.kind.is_same(), same) {
            (true, true) => {
                tp += 1;
                shift_ok += (r.view_shift == r.expected_shift) as usize;
            }
            (true, false) => fne += 1,
            (false, true) => fp += 1,
            (false, false) => tn += 1,
        }
    }
    let n = results.len().max(1) as f64;
    let precision = if tp + fp == 0 {
        0.0
    } else {
        tp as f64 / (tp + fp) as f64
    };
    let recall = if tp + fne == 0 {
        0.0
    } else {
        tp as f64 / (tp + fne) as f64
    };
    let f1 = if precision + recall == 0.0 {
        0.0
    } else {
        2.0 * precision * recall / (precision + recall)
    };
    json!({
        "pairs": results.len(),
        "positives": tp + fne,
        "negatives": fp + tn,
        "accuracy": (tp + tn) as f64 / n,
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "ambiguous_rate": amb as f64 / n,
        "view_shift_accuracy": if tp == 0 { 0.0 } else { shift_ok as f64 / tp as f64 },
        "confusion": {"tp": tp, "fp": fp, "fn": fne, "tn": tn},
        "by_kind": by_kind,
    })
}

/// `navi eval place --json`: `pairs` labelled pairs on val_unseen scenes of the
/// benchmark `seed`, scored with the default (calibrated) thresholds.
pub fn evaluate(pairs: usize, seed: u64) -> Result<serde_json::Value, PlaceError> {
    evaluate_with(pairs, seed, &Thresholds::default())
}

pub fn evaluate_with(
    pairs: usize,
    seed: u64,
    t: &Thresholds,
) -> Result<serde_json::Value, PlaceError> {
    let started = Instant::now();
    let results = run_pairs(Split::ValUnseen, seed, pairs, t)?;
    let mut v = score(&results);
    v["split"] = json!("val_unseen");
    v["seed"] = json!(seed);
    v["backend"] = json!(BowOrb::BACKEND);
    v["thresholds"] = serde_json::to_value(t).unwrap_or_default();
    v["wall_s"] = json!(started.elapsed().as_secs_f64());
    Ok(v)
}

/// Calibration on TRAIN scenes (never val_unseen): `pairs` labelled pairs, half from
/// the train scenes of benchmark `seed` and half from those of `seed + 1`, every pair
/// verified; then a grid search for the F1-best Same rule (jointly verified inliers,
/// verified views, retrieval), and the percentiles the Ambiguous band is read from.
/// Reported, not applied: the chosen values are the defaults of [`Thresholds`].
pub fn calibrate(pairs: usize, seed: u64) -> Result<serde_json::Value, PlaceError> {
    // Verification on every pair, thresholds out of the way: raw evidence.
    let raw = Thresholds {
        verify_min_retrieval: -1.0,
        ..Thresholds::default()
    };
    let mut results = run_pairs(Split::Train, seed, pairs / 2, &raw)?;
    results.extend(run_pairs(Split::Train, seed + 1, pairs - pairs / 2, &raw)?);
    let views =
        |r: &PairResult, min: u32| r.pairs.iter().filter(|p| p.joint_inliers >= min).count() as u32;
    let mut best = (f64::NEG_INFINITY, 0u32, 0u32, 0u32, 0f32);
    for inl in (10..=300).step_by(2) {
        for (vm, v) in [3u32, 5, 8]
            .into_iter()
            .flat_map(|m| (0..=6u32).map(move |v| (m, v)))
        {
            for r10 in 0..=10 {
                let ret = r10 as f32 * 0.05;
                let (mut tp, mut fp, mut fne) = (0f64, 0f64, 0f64);
                for r in &results {
                    let same = r.inliers >= inl && views(r, vm) >= v && r.retrieval_score >= ret;
                    match (r.kind.is_same(), same) {
                        (true, true) => tp += 1.0,
                        (false, true) => fp += 1.0,
                        (true, false) => fne += 1.0,
                        _ => {}
                    }
                }
                let f1 = if tp == 0.0 {
                    0.0
                } else {
                    2.0 * tp / (2.0 * tp + fp + fne)
                };
                if f1 > best.0 + 1e-9 {
                    best = (f1, inl, v, vm, ret);
                }
            }
        }
    }
    let mut neg_inliers: Vec<u32> = results
        .iter()
        .filter(|r| !r.kind.is_same())
        .map(|r| r.inliers)
        .collect();
    neg_inliers.sort_unstable();
    let q = |v: &[u32], p: f64| {
        v.get(((v.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0)
    };
    let mut pos_inliers: Vec<u32> = results
        .iter()
        .filter(|r| r.kind.is_same())
        .map(|r| r.inliers)
        .collect();
    pos_inliers.sort_unstable();
    let mut neg_ret: Vec<f32> = results
        .iter()
        .filter(|r| !r.kind.is_same())
        .map(|r| r.retrieval_score)
        .collect();
    neg_ret.sort_by(f32::total_cmp);
    let neg_ret_q = |p: f64| {
        neg_ret
            .get(((neg_ret.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let mut neighbour_inliers: Vec<u32> = results
        .iter()
        .filter(|r| r.kind == PairKind::Neighbour)
        .map(|r| r.inliers)
        .collect();
    neighbour_inliers.sort_unstable();
    Ok(json!({
        "split": "train",
        "pairs": results.len(),
        "seed": seed,
        "best_f1": best.0,
        "seeds": [seed, seed + 1],
        "same_min_inliers": best.1,
        "same_min_views": best.2,
        "view_min_inliers": best.3,
        "same_min_retrieval": best.4,
        "negative_inliers_p50_p90_p95_p99": [q(&neg_inliers, 0.5), q(&neg_inliers, 0.9), q(&neg_inliers, 0.95), q(&neg_inliers, 0.99)],
        "neighbour_inliers_p95": q(&neighbour_inliers, 0.95),
        "positive_inliers_p10_p50_p90": [q(&pos_inliers, 0.1), q(&pos_inliers, 0.5), q(&pos_inliers, 0.9)],
        "negative_retrieval_p50_p90_p99": [neg_ret_q(0.5), neg_ret_q(0.9), neg_ret_q(0.99)],
        "results": results,
    }))
}

/// Latency of BuildVisit + Associate against `anchors` anchors, per visit, on the
/// calling thread (OpenCV limited to one thread): `visits` query scans, each a
/// revisit of one of the anchors, on val_unseen scenes.
pub fn bench(anchors: usize, visits: usize, seed: u64) -> Result<serde_json::Value, PlaceError> {
    opencv::core::set_num_threads(1)?;
    let descriptor = BowOrb::shipped()?;
    let orb = OrbParams::default();
    let t = Thresholds::default();
    let mut r = renderer()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xBE7C);
    let world = world_of(Split::ValUnseen, seed, 0)?;
    let mut anchor_poses = Vec::new();
    let mut cands = Vec::new();
    while cands.len() < anchors {
        let Some(p) = sample_in_room(&world, &mut rng) else {
            return Err(PlaceError::World("no navigable point".into()));
        };
        let pose = Pose::new(p[0], p[2], random_yaw(&mut rng));
        let v = visit_of(&scan_images(&mut r, &world, &pose), &descriptor, &orb)?;
        cands.push((AnchorId(format!("a{}", cands.len())), v));
        anchor_poses.push(pose);
    }
    let mut build_ms = Vec::new();
    let mut assoc_ms = Vec::new();
    let mut total_ms = Vec::new();
    for i in 0..visits {
        let a = anchor_poses[i % anchor_poses.len()];
        let query = Pose::new(a.position[0] + 0.3, a.position[2], random_yaw(&mut rng));
        let images = scan_images(&mut r, &world, &query);
        let t0 = Instant::now();
        let v = visit_of(&images, &descriptor, &orb)?;
        let t1 = Instant::now();
        let _ = associate::associate(&v, &cands, &t)?;
        let t2 = Instant::now();
        build_ms.push((t1 - t0).as_secs_f64() * 1e3);
        assoc_ms.push((t2 - t1).as_secs_f64() * 1e3);
        total_ms.push((t2 - t0).as_secs_f64() * 1e3);
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| {
            v.get(((v.len() as f64 - 1.0) * p).round() as usize)
                .copied()
                .unwrap_or(0.0)
        };
        json!({"mean": v.iter().sum::<f64>() / v.len().max(1) as f64, "p50": q(0.5), "p90": q(0.9), "max": q(1.0)})
    };
    Ok(json!({
        "anchors": anchors,
        "visits": visits,
        "image": "224x224 rgb, six views",
        "opencv_threads": 1,
        "build_visit_ms": stats(&mut build_ms),
        "associate_ms": stats(&mut assoc_ms),
        "per_visit_ms": stats(&mut total_ms),
    }))
}
