//! Episode sampling (start, goal, reference path, semantic route) and the oracle
//! shortest-path follower.

use navi_episodes::route::{Landmark, PortalKind, Route, RouteLeg, Side, StopTarget, Turn};
use rand::Rng;

use crate::WorldError;
use crate::labels::Category;
use crate::motion::{Action, MotionConfig, Pose, step, wrap_angle, yaw_towards};
use crate::nav::{DistanceField, path_length};
use crate::world::World;

/// Constraints on sampled episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSpec {
    pub min_geodesic_m: f32,
    pub max_geodesic_m: f32,
    pub min_rooms: usize,
    pub max_rooms: usize,
    /// Spacing of reference-path points, metres.
    pub reference_spacing_m: f32,
}

impl Default for EpisodeSpec {
    fn default() -> Self {
        EpisodeSpec {
            min_geodesic_m: 5.0,
            max_geodesic_m: 20.0,
            min_rooms: 2,
            max_rooms: 5,
            reference_spacing_m: 0.5,
        }
    }
}

/// What an episode's goal is placed at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalTarget {
    /// In front of `world.objects()[i]`.
    Object(usize),
    /// In the passage of `world.portals()[i]`.
    Portal(usize),
    /// Near the centre of `world.rooms()[i]`.
    Room(usize),
}

/// A sampled navigation episode (evaluator side: contains the goal and the path).
#[derive(Debug, Clone)]
pub struct Episode {
    pub start: Pose,
    pub goal: [f32; 3],
    /// Index into `world.objects()` of the stop object, if the target is an object.
    pub goal_object: Option<usize>,
    /// What the episode ends at.
    pub target: GoalTarget,
    /// Points along the shortest path, start and goal included.
    pub reference_path: Vec<[f32; 3]>,
    pub geodesic_distance_m: f32,
    /// Room indices traversed, in order.
    pub rooms: Vec<usize>,
    pub route: Route,
}

/// Resample a polyline at roughly `spacing` metres (ends included).
pub fn resample(path: &[[f32; 3]], spacing: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    let Some(first) = path.first() else {
        return out;
    };
    out.push(*first);
    let total = path_length(path);
    let n = (total / spacing).round().max(1.0) as usize;
    let step = total / n as f32;
    for k in 1..n {
        out.push(point_at(path, step * k as f32));
    }
    if let Some(l) = path.last() {
        out.push(*l);
    }
    out
}

/// Point at arc length `s` along a polyline.
fn point_at(path: &[[f32; 3]], s: f32) -> [f32; 3] {
    let mut acc = 0.0;
    for w in path.windows(2) {
        let l = ((w[1][0] - w[0][0]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt();
        if acc + l >= s && l > 0.0 {
            let t = (s - acc) / l;
            return [
                w[0][0] + (w[1][0] - w[0][0]) * t,
                0.0,
                w[0][2] + (w[1][2] - w[0][2]) * t,
            ];
        }
        acc += l;
    }
    path.last().copied().unwrap_or([0.0; 3])
}

fn heading_between(path: &[[f32; 3]], s0: f32, s1: f32) -> f32 {
    let a = point_at(path, s0);
    let b = point_at(path, s1);
    yaw_towards(b[0] - a[0], b[2] - a[2])
}

fn classify_turn(delta: f32) -> Turn {
    let d = wrap_angle(delta).to_degrees();
    let a = d.abs();
    if a <= 25.0 {
        Turn::Straight
    } else if a > 145.0 {
        Turn::Around
    } else if a <= 65.0 {
        if d > 0.0 {
            Turn::SlightLeft
        } else {
            Turn::SlightRight
        }
    } else if d > 0.0 {
        Turn::Left
    } else {
        Turn::Right
    }
}

/// Candidate goal in front of an object: (object index, goal point).
fn object_goal(world: &World, oi: usize, dist_m: f32) -> Option<[f32; 3]> {
    let o = &world.objects()[oi];
    let fp = o.footprint;
    let c = fp.center();
    let f = o.front;
    // Centre of the front edge of the footprint, then `dist_m` further out.
    let half = if f[0].abs() > 0.5 {
        fp.width() * 0.5
    } else {
        fp.depth() * 0.5
    };
    let edge = [c[0] + f[0] * half, c[1] + f[1] * half];
    let g = [edge[0] + f[0] * dist_m, 0.0, edge[1] + f[1] * dist_m];
    let s = world.nav().snap_to_navigable(g, 0.3)?;
    Some(s)
}

fn good_target(c: Category) -> bool {
    !matches!(c, Category::Chair)
}

/// Sample an episode. Deterministic given the world and the rng state.
pub fn sample_episode<R: Rng + ?Sized>(
    world: &World,
    rng: &mut R,
    spec: &EpisodeSpec,
) -> Result<Episode, WorldError> {
    let nav = world.nav();
    // Distinctive targets: categories that occur once in their room.
    let objs = world.objects();
    let targets: Vec<usize> = (0..objs.len())
        .filter(|&i| {
            good_target(objs[i].category)
                && objs
                    .iter()
                    .filter(|o| o.room == objs[i].room && o.category == objs[i].category)
                    .count()
                    == 1
        })
        .collect();
    for _attempt in 0..60 {
        // Goal: mostly in front of an object, sometimes a doorway or just a room.
        let roll: f32 = rng.random();
        let (goal, target) = if !targets.is_empty() && roll < 0.8 {
            let oi = targets[rng.random_range(0..targets.len())];
            let d = rng.random_range(0.5..=1.0);
            match object_goal(world, oi, d) {
                Some(g) => (g, GoalTarget::Object(oi)),
                None => continue,
            }
        } else if roll < 0.9 && !world.portals().is_empty() {
            let pi = rng.random_range(0..world.portals().len());
            let c = world.portals()[pi].passage.center();
            match nav.snap_to_navigable([c[0], 0.0, c[1]], 0.3) {
                Some(g) => (g, GoalTarget::Portal(pi)),
                None => continue,
            }
        } else {
            let ri = rng.random_range(0..world.rooms().len());
            let r = world.rooms()[ri].rect;
            let c = r.center();
            match nav.snap_to_navigable([c[0], 0.0, c[1]], 1.0) {
                Some(g) => (g, GoalTarget::Room(ri)),
                None => continue,
            }
        };
        let goal_object = match target {
            GoalTarget::Object(oi) => Some(oi),
            _ => None,
        };
        let Some(field) = nav.distance_field(goal) else {
            continue;
        };
        for _ in 0..25 {
            let Some(s) = nav.sample_navigable(rng) else {
                break;
            };
            let d = field.distance(s[0], s[2]);
            if !(d >= spec.min_geodesic_m && d <= spec.max_geodesic_m * 1.05) {
                continue;
            }
            let Some(path) = nav.path_on_field(&field, s) else {
                continue;
            };
            let len = path_length(&path);
            if len < spec.min_geodesic_m || len > spec.max_geodesic_m {
                continue;
            }
            let rooms = rooms_along(world, &path);
            if rooms.len() < spec.min_rooms || rooms.len() > spec.max_rooms {
                continue;
            }
            let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
            let start = Pose {
                position: s,
                yaw_rad: yaw,
            };
            let route = describe_route(world, &path, &rooms, start.yaw_rad, target);
            return Ok(Episode {
                start,
                goal,
                goal_object,
                target,
                reference_path: resample(&path, spec.reference_spacing_m),
                geodesic_distance_m: len,
                rooms,
                route,
            });
        }
    }
    Err(WorldError::Sampling(
        "no episode satisfying the constraints found".into(),
    ))
}

/// Rooms traversed by a path (consecutive duplicates removed, wall gaps ignored).
pub fn rooms_along(world: &World, path: &[[f32; 3]]) -> Vec<usize> {
    let total = path_length(path);
    let n = (total / 0.1).ceil().max(1.0) as usize;
    let mut rooms: Vec<usize> = Vec::new();
    for k in 0..=n {
        let p = point_at(path, total * k as f32 / n as f32);
        if let Some(r) = world.room_index_at(p[0], p[2])
            && rooms.last() != Some(&r)
        {
            rooms.push(r);
        }
    }
    rooms
}

/// Build the semantic route of a path through `rooms`.
pub fn describe_route(
    world: &World,
    path: &[[f32; 3]],
    rooms: &[usize],
    start_yaw: f32,
    target: GoalTarget,
) -> Route {
    let goal_object = match target {
        GoalTarget::Object(oi) => Some(oi),
        _ => None,
    };
    let total = path_length(path);
    let n = (total / 0.1).ceil().max(1.0) as usize;
    let ds = total / n as f32;
    // Room index per sample and arc length of each transition.
    let samples: Vec<(f32, [f32; 3], Option<usize>)> = (0..=n)
        .map(|k| {
            let s = ds * k as f32;
            let p = point_at(path, s);
            (s, p, world.room_index_at(p[0], p[2]))
        })
        .collect();
    let mut legs: Vec<RouteLeg> = Vec::new();
    let mut leg_ranges: Vec<(f32, f32)> = Vec::new();
    let mut cur: Option<usize> = None;
    for (s, _, r) in &samples {
        if let Some(r) = r
            && cur != Some(*r)
        {
            if let Some(last) = leg_ranges.last_mut() {
                last.1 = *s;
            }
            leg_ranges.push((*s, total));
            cur = Some(*r);
        }
    }
    for (li, &ri) in rooms.iter().enumerate() {
        let (s0, s1) = leg_ranges.get(li).copied().unwrap_or((0.0, total));
        let (entered_via, turn) = if li == 0 {
            let h = heading_between(path, 0.0, 1.0f32.min(total));
            (None, classify_turn(h - start_yaw))
        } else {
            let prev = rooms[li - 1];
            let kind = world
                .portals()
                .iter()
                .filter(|p| p.rooms.contains(&prev) && p.rooms.contains(&ri))
                .min_by(|a, b| {
                    let pa = point_at(path, s0);
                    let ca = a.passage.distance(pa[0], pa[2]);
                    let cb = b.passage.distance(pa[0], pa[2]);
                    ca.total_cmp(&cb)
                })
                .map(|p| p.kind)
                .unwrap_or(PortalKind::Doorway);
            let before =
                heading_between(path, (s0 - 2.0).max(0.0), (s0 - 1.0).max(0.0).max(s0 - 1.0));
            let after = heading_between(path, s0, (s0 + 1.0).min(total));
            let t = if s0 < 1.2 {
                Turn::Straight
            } else {
                classify_turn(after - before)
            };
            (Some(kind), t)
        };
        // Landmarks passed in this room.
        let mut marks: Vec<(f32, f32, Landmark)> = Vec::new();
        for (oi, o) in world.objects().iter().enumerate() {
            if o.room != ri || Some(oi) == goal_object {
                continue;
            }
            let mut best = (f32::MAX, 0.0f32, [0.0f32; 3]);
            for (s, p, _) in samples.iter().filter(|(s, _, _)| *s >= s0 && *s <= s1) {
                let d = o.footprint.distance(p[0], p[2]);
                if d < best.0 {
                    best = (d, *s, *p);
                }
            }
            if best.0 > 1.2 {
                continue;
            }
            let h = heading_between(path, best.1, (best.1 + 0.3).min(total));
            let f = [-h.sin(), -h.cos()];
            let c = o.center();
            let v = [c[0] - best.2[0], c[1] - best.2[2]];
            let right = v[0] * (-f[1]) + v[1] * f[0];
            let side = if best.0 < 0.01 {
                Side::Ahead
            } else if right > 0.0 {
                Side::Right
            } else {
                Side::Left
            };
            let size = o.footprint.width() * o.footprint.depth() * o.height_m.max(0.1);
            marks.push((best.1, size, o.landmark(side)));
        }
        // Keep the three most salient distinct categories, in the order passed.
        marks.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut kept: Vec<(f32, Landmark)> = Vec::new();
        for (s, _, l) in marks {
            if kept.len() >= 3 || kept.iter().any(|(_, k)| k.category == l.category) {
                continue;
            }
            kept.push((s, l));
        }
        kept.sort_by(|a, b| a.0.total_cmp(&b.0));
        legs.push(RouteLeg {
            room: world.rooms()[ri].room_type,
            entered_via,
            turn_on_entry: turn,
            landmarks_passed: kept.into_iter().map(|(_, l)| l).collect(),
            length_m: (s1 - s0).max(0.0),
        });
    }
    let stop = match target {
        GoalTarget::Object(oi) => StopTarget::Object(world.objects()[oi].landmark(Side::Ahead)),
        GoalTarget::Portal(pi) => {
            let p = &world.portals()[pi];
            StopTarget::Portal {
                kind: p.kind,
                attributes: p.attributes.clone(),
            }
        }
        GoalTarget::Room(ri) => StopTarget::Room(world.rooms()[ri].room_type),
    };
    Route { legs, stop }
}

/// Stop radius used by the oracle for a motion config, metres.
pub fn oracle_stop_radius_m(cfg: &MotionConfig) -> f32 {
    (cfg.forward_step_m * 0.6).clamp(0.2, 0.5)
}

fn oracle_waypoint(world: &World, field: &DistanceField, p: [f32; 3]) -> [f32; 3] {
    let nav = world.nav();
    let cells = field.descent(p[0], p[2], 80);
    let mut best = cells.first().copied().unwrap_or(field.goal());
    let mut k = 3;
    while k < cells.len() {
        if nav.line_of_sight(p, cells[k]) {
            best = cells[k];
        } else {
            break;
        }
        k += 4;
    }
    if let Some(l) = cells.last()
        && nav.line_of_sight(p, *l)
    {
        best = *l;
    }
    best
}

/// Greedy shortest-path follower: turn toward the next visible waypoint on the
/// geodesic path and move forward; when a forward step from the current heading makes
/// no progress (e.g. grazing a door jamb), pick the quantised heading whose forward
/// step best reduces the geodesic distance. Stops within the stop radius of the goal.
/// Actions are planned with the noise-free motion model.
pub fn oracle_actions(
    world: &World,
    start: &Pose,
    goal: [f32; 3],
    cfg: &MotionConfig,
    max_actions: usize,
) -> Vec<Action> {
    let nav = world.nav();
    let mut actions = Vec::new();
    let Some(field) = nav.distance_field(goal) else {
        actions.push(Action::Stop);
        return actions;
    };
    let stop_r = oracle_stop_radius_m(cfg);
    let turn = cfg.turn_step_deg.to_radians();
    let half_turn = turn * 0.5 + 1e-3;
    let n_headings = ((std::f32::consts::TAU / turn).round() as i32).max(1);
    let mut pose = *start;
    let mut forced: Option<f32> = None;
    while actions.len() + 1 < max_actions {
        let p = pose.position;
        let d = field.distance(p[0], p[2]);
        if d <= stop_r || !d.is_finite() {
            break;
        }
        let want = match forced {
            Some(y) => y,
            None => {
                let wp = oracle_waypoint(world, &field, p);
                yaw_towards(wp[0] - p[0], wp[2] - p[2])
            }
        };
        let delta = wrap_angle(want - pose.yaw_rad);
        let action = if delta > half_turn {
            Action::TurnLeft
        } else if delta < -half_turn {
            Action::TurnRight
        } else {
            let out = step(nav, &pose, Action::MoveForward, cfg);
            let nd = field.distance(out.pose.position[0], out.pose.position[2]);
            if nd < d - 0.1 * cfg.forward_step_m {
                forced = None;
                Action::MoveForward
            } else {
                // Search the quantised headings for the best forward progress.
                let mut best: Option<(f32, f32)> = None;
                for k in 0..n_headings {
                    let yaw = wrap_angle(pose.yaw_rad + k as f32 * turn);
                    let o = step(
                        nav,
                        &Pose {
                            position: p,
                            yaw_rad: yaw,
                        },
                        Action::MoveForward,
                        cfg,
                    );
                    let kd = field.distance(o.pose.position[0], o.pose.position[2]);
                    if kd < d - 0.1 * cfg.forward_step_m && best.is_none_or(|(bd, _)| kd < bd) {
                        best = Some((kd, yaw));
                    }
                }
                match best {
                    Some((_, yaw)) if wrap_angle(yaw - pose.yaw_rad).abs() < 1e-4 => {
                        Action::MoveForward
                    }
                    Some((_, yaw)) => {
                        forced = Some(yaw);
                        if wrap_angle(yaw - pose.yaw_rad) > 0.0 {
                            Action::TurnLeft
                        } else {
                            Action::TurnRight
                        }
                    }
                    None => break,
                }
            }
        };
        actions.push(action);
        pose = step(nav, &pose, action, cfg).pose;
    }
    actions.push(Action::Stop);
    actions
}
