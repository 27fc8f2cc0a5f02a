#![allow(clippy::unwrap_used)]

use std::collections::HashSet;

use navi_episodes::route::{PortalKind, RoomType};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::labels::{CATEGORIES, LABEL_CEILING, LABEL_DOOR, LABEL_FLOOR, LABEL_WALL};
use crate::motion::{Action, MotionConfig, Pose, step};
use crate::texture::{TEX_SIZE, Texture};
use crate::world::Rect;
use crate::*;

fn world(seed: u64, kind: WorldKind) -> World {
    World::generate(&WorldConfig::new(seed, kind)).unwrap()
}

fn single_room() -> World {
    World::from_plan(
        &[(RoomType::Bedroom, Rect::new(0.0, 0.0, 4.0, 4.0))],
        &[],
        2.5,
        0.1,
    )
}

#[test]
fn generation_is_deterministic() {
    for kind in [WorldKind::Home, WorldKind::Office] {
        let a = world(42, kind);
        let b = world(42, kind);
        assert_eq!(a.rooms().len(), b.rooms().len());
        for (ra, rb) in a.rooms().iter().zip(b.rooms()) {
            assert_eq!(ra.rect, rb.rect);
            assert_eq!(ra.room_type, rb.room_type);
        }
        assert_eq!(a.objects().len(), b.objects().len());
        for (oa, ob) in a.objects().iter().zip(b.objects()) {
            assert_eq!(oa.category, ob.category);
            assert_eq!(oa.parts, ob.parts);
            assert_eq!(oa.attributes(), ob.attributes());
        }
        let pose = Pose {
            position: a
                .nav()
                .sample_navigable(&mut ChaCha8Rng::seed_from_u64(1))
                .unwrap(),
            yaw_rad: 0.3,
        };
        let mut r1 = Renderer::new(RenderConfig::default()).unwrap();
        let mut r2 = Renderer::new(RenderConfig::default()).unwrap();
        assert_eq!(r1.render(&a, &pose).rgb, r2.render(&b, &pose).rgb);
    }
    let c = world(43, WorldKind::Home);
    let a = world(42, WorldKind::Home);
    let same = a.rooms().len() == c.rooms().len()
        && a.rooms()
            .iter()
            .zip(c.rooms())
            .all(|(x, y)| x.rect == y.rect);
    assert!(!same, "different seeds should give different worlds");
}

#[test]
fn sizes_are_in_range_and_rooms_reachable() {
    let mut cats = HashSet::new();
    let mut kinds = HashSet::new();
    let mut look_alike = 0;
    for seed in 0..30u64 {
        let kind = if seed.is_multiple_of(3) {
            WorldKind::Office
        } else {
            WorldKind::Home
        };
        let w = world(seed, kind);
        let n = w.rooms().len();
        assert!((5..=12).contains(&n), "seed {seed}: {n} rooms");
        for r in w.rooms() {
            assert!((2.5..=3.0).contains(&r.ceiling_m));
            let (a, b) = (r.rect.width(), r.rect.depth());
            if r.room_type == RoomType::Hallway {
                assert!(
                    (1.2..=2.0).contains(&a.min(b)),
                    "corridor width {}",
                    a.min(b)
                );
            } else {
                assert!(
                    (3.0..=7.0).contains(&a) && (3.0..=7.0).contains(&b),
                    "seed {seed} {:?} {a}x{b}",
                    r.room_type
                );
            }
        }
        for p in w.portals() {
            assert!(
                (0.9..=1.6).contains(&p.width_m()),
                "portal width {}",
                p.width_m()
            );
            kinds.insert(p.kind);
        }
        for o in w.objects() {
            cats.insert(o.category);
            assert!(!o.attributes().is_empty());
        }
        // Every room reachable from the hallway.
        let hall = w
            .rooms()
            .iter()
            .find(|r| r.room_type == RoomType::Hallway)
            .unwrap();
        let c = hall.rect.center();
        let start = w.nav().snap_to_navigable([c[0], 0.0, c[1]], 1.0).unwrap();
        let field = w.nav().distance_field(start).unwrap();
        for (i, r) in w.rooms().iter().enumerate() {
            let mut reached = false;
            let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
            for _ in 0..2000 {
                let x = rng.random_range(r.rect.x0..r.rect.x1);
                let z = rng.random_range(r.rect.z0..r.rect.z1);
                if w.nav().is_navigable(x, z) && field.distance(x, z).is_finite() {
                    reached = true;
                    break;
                }
            }
            assert!(
                reached,
                "seed {seed}: room {i} {:?} unreachable",
                r.room_type
            );
        }
        for (i, a) in w.rooms().iter().enumerate() {
            for b in w.rooms().iter().skip(i + 1) {
                if a.room_type == b.room_type && a.style_seed == b.style_seed {
                    look_alike += 1;
                }
            }
        }
    }
    assert!(cats.len() >= 20, "only {} categories: {cats:?}", cats.len());
    assert_eq!(kinds.len(), 3, "all portal kinds used");
    assert!(look_alike >= 5, "look-alike rooms: {look_alike}");
    assert!(CATEGORIES.len() >= 20);
}

use rand::Rng;

#[test]
fn wall_in_view_has_wall_label_and_depth() {
    let w = single_room();
    let mut r = Renderer::new(RenderConfig::default()).unwrap();
    // At (2, 3) facing -z (yaw 0): the wall z = 0 is 3 m ahead.
    let f = r.render(&w, &Pose::new(2.0, 3.0, 0.0));
    let (cx, cy) = (112, 112);
    let i = cy * 224 + cx;
    assert_eq!(f.labels[i], LABEL_WALL);
    assert!((f.depth_m[i] - 3.0).abs() < 0.02, "depth {}", f.depth_m[i]);
    assert_eq!(f.labels[220 * 224 + 112], LABEL_FLOOR);
    assert_eq!(f.labels[3 * 224 + 112], LABEL_CEILING);
    assert_eq!(f.room, Some(RoomType::Bedroom));
    // Turning left by 90 degrees looks at the wall x = 0, 2 m away.
    let f = r.render(&w, &Pose::new(2.0, 3.0, std::f32::consts::FRAC_PI_2));
    assert_eq!(f.labels[i], LABEL_WALL);
    assert!((f.depth_m[i] - 2.0).abs() < 0.02, "depth {}", f.depth_m[i]);
    // No void pixels inside a closed room.
    assert!(f.labels.iter().all(|&l| l != 0));
    // Walls, floor and ceiling get different shading.
    let mean = |lbl: u8| {
        let v: Vec<u32> = f
            .labels
            .iter()
            .zip(f.rgb.chunks(3))
            .filter(|(l, _)| **l == lbl)
            .map(|(_, c)| c[0] as u32 + c[1] as u32 + c[2] as u32)
            .collect();
        v.iter().sum::<u32>() as f32 / v.len().max(1) as f32
    };
    assert!((mean(LABEL_FLOOR) - mean(LABEL_WALL)).abs() > 5.0);
}

#[test]
fn perspective_correct_texturing_and_depth() {
    let mut w = single_room();
    let wall_tex = w.rooms()[0].wall_tex as usize;
    // Texel colour encodes its u coordinate.
    let texels: Vec<[u8; 3]> = (0..TEX_SIZE * TEX_SIZE)
        .map(|k| [((k % TEX_SIZE) * 4) as u8, 0, 128])
        .collect();
    w.textures_mut()[wall_tex] = Texture {
        texels,
        mean: [0, 0, 0],
    };
    let yaw = 35f32.to_radians();
    let cam = [3.0f32, 1.25, 2.5];
    let mut r = Renderer::new(RenderConfig::default()).unwrap();
    let f = r.render(&w, &Pose::new(cam[0], cam[2], yaw));
    let fpx = 112.0 / (45f32.to_radians()).tan();
    let shade = 205u32; // +z facing wall
    let (mut ok, mut total, mut depth_ok) = (0, 0, 0);
    for py in 0..224 {
        for px in 0..224 {
            let xc = (px as f32 + 0.5 - 112.0) / fpx;
            let yc = -(py as f32 + 0.5 - 112.0) / fpx;
            let d = [xc * yaw.cos() - yaw.sin(), yc, -xc * yaw.sin() - yaw.cos()];
            if d[2] >= -1e-3 {
                continue;
            }
            let t = -cam[2] / d[2];
            let x = cam[0] + t * d[0];
            let y = cam[1] + t * d[1];
            if !(0.05..3.95).contains(&x) || !(0.05..2.45).contains(&y) {
                continue;
            }
            let i = py * 224 + px;
            if f.labels[i] != LABEL_WALL {
                continue;
            }
            total += 1;
            let tu = ((x * TEX_SIZE as f32).floor() as i64).rem_euclid(TEX_SIZE as i64) as u32;
            let got = f.rgb[i * 3] as i64;
            let near = [tu.wrapping_sub(1) % 64, tu, (tu + 1) % 64]
                .iter()
                .any(|&u| ((u * 4 * shade) >> 8) as i64 == got);
            if near {
                ok += 1;
            }
            if (f.depth_m[i] - t).abs() < 0.01 * t {
                depth_ok += 1;
            }
        }
    }
    assert!(total > 5000, "wall pixels {total}");
    assert!(
        ok as f32 > 0.97 * total as f32,
        "texture match {ok}/{total}"
    );
    assert!(
        depth_ok as f32 > 0.99 * total as f32,
        "depth match {depth_ok}/{total}"
    );
}

#[test]
fn collision_stops_agent_at_walls() {
    let w = single_room();
    let cfg = MotionConfig::r2r_ce();
    let mut pose = Pose::new(2.0, 2.0, 0.0);
    let mut collided = false;
    for _ in 0..20 {
        let o = step(w.nav(), &pose, Action::MoveForward, &cfg);
        collided |= o.collided;
        pose = o.pose;
    }
    assert!(collided);
    assert!(
        pose.position[2] > 0.05 && pose.position[2] < 0.3,
        "z = {}",
        pose.position[2]
    );
    // Oblique approach slides along the wall.
    let mut pose = Pose::new(2.0, 2.0, 20f32.to_radians());
    for _ in 0..20 {
        pose = step(w.nav(), &pose, Action::MoveForward, &cfg).pose;
    }
    assert!(
        pose.position[2] < 0.3 && pose.position[0] < 1.0,
        "slid to {:?}",
        pose.position
    );
    // Turns change yaw by the step.
    let o = step(w.nav(), &Pose::new(2.0, 2.0, 0.0), Action::TurnLeft, &cfg);
    assert!((o.pose.yaw_rad - 15f32.to_radians()).abs() < 1e-5);
    assert!(!o.collided);
    let q = o.pose.rotation_quat();
    assert!((q[1] - (7.5f32.to_radians()).sin()).abs() < 1e-6);
}

#[test]
fn collision_with_furniture_and_between_rooms() {
    let w = world(5, WorldKind::Home);
    let cfg = MotionConfig::r2r_ce();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let p = w.nav().sample_navigable(&mut rng).unwrap();
        let mut pose = Pose {
            position: p,
            yaw_rad: rng.random_range(-3.0..3.0),
        };
        for _ in 0..40 {
            pose = step(w.nav(), &pose, Action::MoveForward, &cfg).pose;
            assert!(w.nav().is_navigable(pose.position[0], pose.position[2]));
            for o in w.objects().iter().filter(|o| o.obstacle) {
                assert!(!o.footprint.contains(pose.position[0], pose.position[2]));
            }
        }
    }
}

fn l_world() -> World {
    // Horizontal corridor A and vertical corridor B joined by a full-width passage.
    World::from_plan(
        &[
            (RoomType::Hallway, Rect::new(0.0, 0.0, 6.0, 1.5)),
            (RoomType::Hallway, Rect::new(4.5, 1.62, 6.0, 7.0)),
        ],
        &[(
            PortalKind::Archway,
            [0, 1],
            Rect::new(4.5, 1.5, 6.0, 1.62),
            true,
        )],
        2.6,
        0.1,
    )
}

#[test]
fn geodesic_distance_l_corridor() {
    let w = l_world();
    let a = [1.0f32, 0.0, 0.75];
    let b = [5.25f32, 0.0, 6.0];
    assert!(!w.nav().line_of_sight(a, b));
    // Hand computation: wrap around a disk of the agent radius at the inner corner.
    let c = [4.5f32, 1.5];
    let r = 0.1f32;
    let da = ((a[0] - c[0]).powi(2) + (a[2] - c[1]).powi(2)).sqrt();
    let db = ((b[0] - c[0]).powi(2) + (b[2] - c[1]).powi(2)).sqrt();
    let ang_a = (a[2] - c[1]).atan2(a[0] - c[0]);
    let ang_b = (b[2] - c[1]).atan2(b[0] - c[0]);
    let between = (ang_a - ang_b).abs();
    let arc = between - (r / da).acos() - (r / db).acos();
    let expected = (da * da - r * r).sqrt() + (db * db - r * r).sqrt() + r * arc.max(0.0);
    let got = w.nav().geodesic_distance(a, b).unwrap();
    eprintln!("L-corridor geodesic {got:.4} m, hand {expected:.4} m");
    assert!(
        (got - expected).abs() < 0.06,
        "geodesic {got} vs hand {expected}"
    );
    // Straight corridor: Euclidean.
    let d = w
        .nav()
        .geodesic_distance([0.5, 0.0, 0.75], [5.5, 0.0, 0.75])
        .unwrap();
    assert!((d - 5.0).abs() < 0.02, "straight {d}");
    // Field distance (8-neighbour) within a few percent.
    let field = w.nav().distance_field(b).unwrap();
    let fd = field.distance(a[0], a[2]);
    assert!(fd >= got - 0.05 && fd < got * 1.09, "field {fd} vs {got}");
    let on_field = w.nav().geodesic_on_field(&field, a).unwrap();
    assert!((on_field - got).abs() < 1e-4);
    let path = w.nav().shortest_path(a, b).unwrap();
    assert!(path.len() >= 3);
    for p in &path {
        assert!(w.nav().is_navigable(p[0], p[2]), "{p:?} not navigable");
    }
}

#[test]
fn episodes_satisfy_constraints_and_are_deterministic() {
    let spec = EpisodeSpec::default();
    for seed in 0..10u64 {
        let w = world(
            seed,
            if seed.is_multiple_of(2) {
                WorldKind::Home
            } else {
                WorldKind::Office
            },
        );
        let e1 = sample_episode(&w, &mut ChaCha8Rng::seed_from_u64(seed), &spec).unwrap();
        let e2 = sample_episode(&w, &mut ChaCha8Rng::seed_from_u64(seed), &spec).unwrap();
        assert_eq!(e1.reference_path, e2.reference_path);
        assert_eq!(e1.route, e2.route);
        assert!((5.0..=20.0).contains(&e1.geodesic_distance_m));
        assert!((2..=5).contains(&e1.rooms.len()));
        assert_eq!(e1.route.legs.len(), e1.rooms.len());
        assert!(e1.route.legs[0].entered_via.is_none());
        assert!(e1.route.legs[1..].iter().all(|l| l.entered_via.is_some()));
        let walked: f32 = e1.route.legs.iter().map(|l| l.length_m).sum();
        assert!((walked - e1.geodesic_distance_m).abs() < 1.0);
        for pair in e1.reference_path.windows(2) {
            let d = ((pair[1][0] - pair[0][0]).powi(2) + (pair[1][2] - pair[0][2]).powi(2)).sqrt();
            assert!(d <= 1.0 + 1e-3 && d > 0.1, "spacing {d}");
        }
        if let Some(oi) = e1.goal_object {
            let o = &w.objects()[oi];
            let dist = o.footprint.distance(e1.goal[0], e1.goal[2]);
            assert!(dist < 1.4, "goal {dist} m from object");
        }
    }
}

fn run_oracle(w: &World, e: &Episode, cfg: &MotionConfig) -> (f32, f32) {
    let actions = oracle_actions(w, &e.start, e.goal, cfg, 500);
    assert_eq!(actions.last(), Some(&Action::Stop));
    let mut pose = e.start;
    let mut len = 0.0;
    for a in &actions {
        let o = step(w.nav(), &pose, *a, cfg);
        len += ((o.pose.position[0] - pose.position[0]).powi(2)
            + (o.pose.position[2] - pose.position[2]).powi(2))
        .sqrt();
        pose = o.pose;
    }
    let d = w
        .nav()
        .geodesic_distance(pose.position, e.goal)
        .unwrap_or(f32::INFINITY);
    (d, len)
}

#[test]
fn oracle_reaches_goal_on_many_episodes() {
    let spec = EpisodeSpec::default();
    let mut spl_sum = 0.0;
    let mut n = 0;
    let mut close = 0;
    for seed in 0..50u64 {
        let w = world(
            1000 + seed,
            if seed.is_multiple_of(3) {
                WorldKind::Office
            } else {
                WorldKind::Home
            },
        );
        let e = sample_episode(&w, &mut ChaCha8Rng::seed_from_u64(seed), &spec).unwrap();
        let cfg = if seed % 5 == 4 {
            MotionConfig::paper_robot()
        } else if seed.is_multiple_of(2) {
            MotionConfig::r2r_ce()
        } else {
            MotionConfig::default()
        };
        let (d, len) = run_oracle(&w, &e, &cfg);
        assert!(d < 3.0, "seed {seed}: ended {d} m from goal");
        if d < 0.5 {
            close += 1;
        }
        let success = if d < 3.0 { 1.0 } else { 0.0 };
        spl_sum += success * e.geodesic_distance_m / len.max(e.geodesic_distance_m);
        n += 1;
    }
    let spl = spl_sum / n as f32;
    eprintln!("oracle: SPL {spl:.3}, {close}/{n} within 0.5 m");
    assert!(spl > 0.9, "SPL {spl}");
    assert!(close >= 48, "only {close}/50 within 0.5 m");
}

#[test]
fn top_down_map_png_and_export() {
    let w = world(7, WorldKind::Home);
    let e = sample_episode(
        &w,
        &mut ChaCha8Rng::seed_from_u64(7),
        &EpisodeSpec::default(),
    )
    .unwrap();
    let mut map = TopDownMap::new(&w, 20.0);
    map.polyline(&e.reference_path, [0, 0, 255], 3);
    map.marker(e.goal, [0, 200, 0], 5);
    map.arrow(e.start.position, e.start.yaw_rad, 0.5, [255, 0, 0]);
    let dir = std::env::temp_dir().join(format!("navi-world-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("map.png");
    map.image.write_png(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).unwrap();

    let views = sample_labelled_views(
        &w,
        12,
        3,
        &RenderConfig {
            width: 64,
            height: 48,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(views.len(), 12);
    let mut labels = HashSet::new();
    for v in &views {
        assert_eq!(v.rgb.len(), 64 * 48 * 3);
        assert!(v.room.is_some());
        labels.extend(v.labels.iter().copied());
    }
    assert!(labels.contains(&LABEL_FLOOR) && labels.contains(&LABEL_WALL));
    assert!(
        labels
            .iter()
            .any(|&l| l >= crate::labels::LABEL_OBJECT_BASE),
        "no object pixels in {labels:?}"
    );
}

#[test]
fn doors_are_labelled_and_visible_through_portals() {
    let w = world(3, WorldKind::Home);
    let mut r = Renderer::new(RenderConfig::default()).unwrap();
    let mut saw_door = false;
    let mut saw_other_room = false;
    for p in w.portals() {
        // Stand 1.5 m in front of the portal inside its first room, facing it.
        let room = &w.rooms()[p.rooms[0]].rect;
        let c = p.passage.center();
        let (x, z, yaw) = if p.crosses_z {
            if (room.z1 - p.passage.z0).abs() < 1e-3 {
                (c[0], room.z1 - 1.5, std::f32::consts::PI)
            } else {
                (c[0], room.z0 + 1.5, 0.0)
            }
        } else if (room.x1 - p.passage.x0).abs() < 1e-3 {
            (room.x1 - 1.5, c[1], -std::f32::consts::FRAC_PI_2)
        } else {
            (room.x0 + 1.5, c[1], std::f32::consts::FRAC_PI_2)
        };
        let f = r.render(&w, &Pose::new(x, z, yaw));
        saw_door |= f.labels.contains(&LABEL_DOOR);
        // The centre pixel looks through the opening: its depth is beyond the wall.
        let i = 112 * 224 + 112;
        if f.depth_m[i] > 1.8 {
            saw_other_room = true;
        }
    }
    assert!(saw_door && saw_other_room);
}

#[test]
fn sensor_noise_changes_pixels_deterministically() {
    let w = single_room();
    let cfg = RenderConfig {
        noise_std: Some(5.0),
        noise_seed: 9,
        ..Default::default()
    };
    let mut a = Renderer::new(cfg.clone()).unwrap();
    let mut b = Renderer::new(cfg).unwrap();
    let mut clean = Renderer::new(RenderConfig::default()).unwrap();
    let pose = Pose::new(2.0, 2.0, 0.5);
    let fa = a.render(&w, &pose).rgb.clone();
    assert_eq!(fa, b.render(&w, &pose).rgb);
    assert_ne!(fa, clean.render(&w, &pose).rgb);
}

/// Count Shi-Tomasi corners (min-eigenvalue of the 5x5 structure tensor, local
/// maxima above a threshold) in an RGB frame.
fn corner_count(rgb: &[u8], w: usize, h: usize) -> usize {
    let g: Vec<f32> = rgb
        .chunks(3)
        .map(|c| 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32)
        .collect();
    let mut resp = vec![0.0f32; w * h];
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    let (px, py) = ((x as i64 + dx) as usize, (y as i64 + dy) as usize);
                    let ix = (g[py * w + px + 1] - g[py * w + px - 1]) * 0.5;
                    let iy = (g[(py + 1) * w + px] - g[(py - 1) * w + px]) * 0.5;
                    sxx += ix * ix;
                    syy += iy * iy;
                    sxy += ix * iy;
                }
            }
            let tr = sxx + syy;
            let det = sxx * syy - sxy * sxy;
            resp[y * w + x] = 0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt());
        }
    }
    let mut n = 0;
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let r = resp[y * w + x];
            if r < 500.0 {
                continue;
            }
            let mut is_max = true;
            for dy in -3i64..=3 {
                for dx in -3i64..=3 {
                    if (dx != 0 || dy != 0)
                        && resp[(y as i64 + dy) as usize * w + (x as i64 + dx) as usize] > r
                    {
                        is_max = false;
                    }
                }
            }
            if is_max {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn views_have_trackable_corners() {
    let w = world(11, WorldKind::Home);
    let mut r = Renderer::new(RenderConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut counts = Vec::new();
    for _ in 0..10 {
        let p = w.nav().sample_navigable(&mut rng).unwrap();
        let f = r.render(
            &w,
            &Pose {
                position: p,
                yaw_rad: rng.random_range(-3.0..3.0),
            },
        );
        counts.push(corner_count(&f.rgb, 224, 224));
    }
    counts.sort();
    eprintln!("corners per 224x224 view (sorted): {counts:?}");
    assert!(counts[0] >= 100, "too few corners: {counts:?}");
}

/// Mean absolute difference between horizontally adjacent pixels: texture shows as
/// fine detail, a flat surface has none.
fn fine_detail(rgb: &[u8], width: usize) -> f64 {
    let mut sum = 0u64;
    let mut n = 0u64;
    for row in rgb.chunks_exact(width * 3) {
        for px in row.chunks_exact(3).collect::<Vec<_>>().windows(2) {
            sum += px[0]
                .iter()
                .zip(px[1])
                .map(|(a, b)| u64::from(a.abs_diff(*b)))
                .sum::<u64>();
            n += 1;
        }
    }
    sum as f64 / n as f64
}

#[test]
fn plain_surfaces_remove_the_texture_and_keep_the_geometry() {
    let textured = world(42, WorldKind::Home);
    let mut plain = world(42, WorldKind::Home);
    plain.plain_surfaces();
    let pose = Pose {
        position: textured
            .nav()
            .sample_navigable(&mut ChaCha8Rng::seed_from_u64(3))
            .expect("a generated home has navigable floor"),
        yaw_rad: 1.1,
    };
    let cfg = RenderConfig::default();
    let width = cfg.width;
    let mut r = Renderer::new(cfg).expect("the default render config is valid");
    let a = r.render(&textured, &pose).clone();
    let b = r.render(&plain, &pose).clone();
    assert_eq!(a.labels, b.labels, "the same surfaces are seen");
    let (da, db) = (fine_detail(&a.rgb, width), fine_detail(&b.rgb, width));
    assert!(db < 0.5 * da, "texture detail {da:.2} -> {db:.2}");
}
