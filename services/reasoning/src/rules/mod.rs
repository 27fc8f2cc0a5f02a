//! navi-rules: the built-in rule-based backbone. A baseline that needs no model, and
//! says so in every rationale: decomposition by parsing English, view ranking by the
//! sub-goal's direction word (plus perception evidence when an [`Evidence`] source
//! is plugged in), verification from the association and the place description.

pub mod decompose;

/// Revision of navi-rules' answers. Bump it whenever a change can alter an answer:
/// the VLM emulator's default model id carries it, and response-cache keys include
/// the model id, so cached answers of older rules are never served for newer ones.
pub const REVISION: u32 = 8;

/// The emulator's default model id, `navi-vlm-emulator-r<REVISION>`.
pub fn emulator_model_id() -> String {
    format!("navi-vlm-emulator-r{REVISION}")
}

pub use decompose::{ClauseOutcome, ClauseTrace, Decomposition, decompose, decompose_traced};

use crate::error::ReasoningError;
use crate::model::{RankedView, Refinement, Signature, Verification};
use navi_domain::{AssociationKind, CompletionType, Direction, SubGoal, Verdict, View};

/// What perception says about one view, for the sub-goal's visual query.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewEvidence {
    /// Best detection confidence of the visual query in this view, 0..1 (`None`: the
    /// query was not asked or maps to nothing perception knows).
    pub phrase_score: Option<f32>,
    /// Fraction of the image the best detection of the query covers.
    pub phrase_area: Option<f32>,
    /// Box of the best detection of the query, pixels (x_min, y_min, x_max, y_max).
    pub phrase_box: Option<[f32; 4]>,
    /// The bottom edge of that box as a fraction of the image height (1: the bottom
    /// row). For a thing standing on the floor it is where it meets the floor: the
    /// lower it is, the closer the thing.
    pub phrase_bottom: Option<f32>,
    /// Best doorway detection (room changes go through one).
    pub door_score: Option<f32>,
    pub door_area: Option<f32>,
    pub door_box: Option<[f32; 4]>,
    /// Fraction of the lower image that is traversable floor, 0..1.
    pub floor_fraction: Option<f32>,
    /// Scene label of the view ("bedroom"), when confident.
    pub scene_label: Option<String>,
    /// Room-type distribution, most likely first.
    pub rooms: Vec<(String, f32)>,
    /// Object classes visible in the view.
    pub objects: Vec<String>,
}

/// A source of perception evidence (the perception service, once it exists).
#[tonic::async_trait]
pub trait Evidence: Send + Sync {
    /// One entry per view, in order.
    async fn views(&self, query: &str, views: &[View])
    -> Result<Vec<ViewEvidence>, ReasoningError>;
    /// False for [`NoEvidence`]: rationales then say the ranking is direction-only.
    fn is_available(&self) -> bool {
        true
    }
}

/// No perception: every view gets empty evidence.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoEvidence;

#[tonic::async_trait]
impl Evidence for NoEvidence {
    async fn views(
        &self,
        _query: &str,
        views: &[View],
    ) -> Result<Vec<ViewEvidence>, ReasoningError> {
        Ok(vec![ViewEvidence::default(); views.len()])
    }
    fn is_available(&self) -> bool {
        false
    }
}

/// The yaw (counter-clockwise, relative to the scan's first view) a direction word
/// points to.
pub fn direction_yaw_deg(d: Direction) -> f64 {
    match d {
        Direction::Left => 90.0,
        Direction::Right => -90.0,
        Direction::SlightLeft => 30.0,
        Direction::SlightRight => -30.0,
        Direction::Back => 180.0,
        Direction::None | Direction::Forward | Direction::Up | Direction::Down => 0.0,
    }
}

fn angle_between_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

fn direction_name(d: Direction) -> &'static str {
    match d {
        Direction::None => "none",
        Direction::Forward => "forward",
        Direction::Left => "left",
        Direction::Right => "right",
        Direction::SlightLeft => "slight left",
        Direction::SlightRight => "slight right",
        Direction::Back => "back",
        Direction::Up => "up",
        Direction::Down => "down",
    }
}

/// Whether a sub-goal is about changing rooms (so doorways are what to head for).
fn is_room_change(g: &SubGoal) -> bool {
    matches!(
        g.completion,
        CompletionType::RoomEnter
            | CompletionType::RoomExit
            | CompletionType::PortalTraverse
            | CompletionType::PortalStop
    )
}

/// Ranks views (given by their yaws) for a sub-goal; excluded views are left out.
/// With perception evidence, the view showing the visual query (or, for room
/// changes, a doorway) wins over the direction word; without, direction alone ranks.
pub fn rank_views(
    sub_goal: &SubGoal,
    yaws_deg: &[f64],
    excluded: &[u32],
    evidence: &[ViewEvidence],
) -> Vec<RankedView> {
    let want = direction_yaw_deg(sub_goal.direction);
    let with_evidence = evidence
        .iter()
        .any(|e| e.phrase_score.is_some() || e.door_score.is_some());
    let portal = is_room_change(sub_goal);
    // The room a room change heads for: a view that shows that room's own furniture
    // (a stove through the doorway) is the way into it.
    let heading_for = portal.then(|| target_room(sub_goal)).flatten();
    let mut ranked: Vec<(f32, RankedView)> = yaws_deg
        .iter()
        .enumerate()
        .filter(|(i, _)| !excluded.contains(&(*i as u32)))
        .map(|(i, yaw)| {
            let off = angle_between_deg(*yaw, want);
            let dir_score = (1.0 - off / 180.0) as f32;
            let ev = evidence.get(i).cloned().unwrap_or_default();
            let dir_name = direction_name(sub_goal.direction);
            let (score, reason) = if with_evidence {
                let phrase = ev.phrase_score.unwrap_or(0.0).clamp(0.0, 1.0);
                let door = if portal {
                    ev.door_score.unwrap_or(0.0).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let floor = ev.floor_fraction.unwrap_or(0.0).clamp(0.0, 1.0);
                let seen = phrase.max(door);
                // A direction word is a strong prior: the first clause of most
                // instructions is a turn. Evidence decides among nearby views and
                // overrides the direction only when it is clear.
                let w_dir = if sub_goal.direction == Direction::None {
                    0.1
                } else {
                    0.3
                };
                let furnished = heading_for.is_some_and(|r| {
                    furnishing_views(r, std::slice::from_ref(&ev)) > 0
                });
                let s = (1.0 - w_dir - 0.15) * seen
                    + w_dir * dir_score
                    + 0.15 * floor
                    + if furnished { 0.3 } else { 0.0 };
                let what = if door > phrase {
                    "a doorway".to_string()
                } else {
                    format!("'{}'", sub_goal.visual_query)
                };
                let through = match heading_for {
                    Some(r) if furnished => format!("; the {r}'s furniture is in view"),
                    _ => String::new(),
                };
                (
                    s,
                    format!(
                        "navi-rules: {what} detected at {seen:.2}, floor {floor:.2}; view at {yaw:.0} deg is {off:.0} deg from the {dir_name} direction{through}"
                    ),
                )
            } else {
                (
                    dir_score,
                    format!(
                        "navi-rules, direction-only (no perception evidence): view at {yaw:.0} deg is {off:.0} deg from the sub-goal direction {dir_name} ({want:.0} deg)"
                    ),
                )
            };
            (
                score,
                RankedView {
                    view_index: i as u32,
                    score: score.clamp(0.0, 1.0),
                    reason,
                },
            )
        })
        .collect();
    // Sorted on the unclamped score, so that evidence above 1 still orders views.
    ranked.sort_by(|a, b| {
        b.0.total_cmp(&a.0)
            .then(a.1.view_index.cmp(&b.1.view_index))
    });
    ranked.into_iter().map(|(_, r)| r).collect()
}

/// The room type a room change is complete in: the entered room, or for an exit
/// that names where it leads ("leave the kitchen into the hall"), that room.
fn target_room(g: &SubGoal) -> Option<&'static str> {
    let rooms: Vec<&'static str> = g.entities.iter().filter_map(|e| room_type_of(e)).collect();
    match g.completion {
        CompletionType::RoomExit => rooms.get(1).copied(),
        _ => rooms.last().copied(),
    }
}

/// Where on the floor to head for in a view: under the detected query (or doorway),
/// else `None` (the caller's default point ahead).
fn target_point(sub_goal: &SubGoal, ev: &ViewEvidence, w: u32, h: u32) -> Option<(f32, f32)> {
    let phrase = ev
        .phrase_box
        .filter(|_| ev.phrase_score.unwrap_or(0.0) >= 0.3);
    let door = ev
        .door_box
        .filter(|_| is_room_change(sub_goal) && ev.door_score.unwrap_or(0.0) >= 0.3);
    let b = match (phrase, door) {
        (Some(_), Some(d)) if ev.door_score > ev.phrase_score => d,
        (Some(p), _) => p,
        (None, Some(d)) => d,
        (None, None) => return None,
    };
    let (w, h) = (w as f32, h as f32);
    let x = ((b[0] + b[2]) / 2.0).clamp(0.0, w - 1.0);
    // The bottom of the box is where the thing meets the floor; never aim above the
    // horizon or into the robot's feet.
    // Local navigation tracks points best in the middle band of the image: lower
    // points leave the view before arrival.
    let y = b[3].clamp(h * 0.55, h * 0.66);
    Some((x, y))
}

/// Picks among the refinement views by evidence and direction; the target point
/// lies under the detected query or doorway when there is one.
pub fn refine(
    sub_goal: &SubGoal,
    views: &[(f64, u32, u32)],
    evidence: &[ViewEvidence],
) -> Refinement {
    // The three views are -30, 0 and +30 deg around the coarse pick; the direction
    // word still nudges toward its side (a "left" pick at 60 deg refines to 90).
    let yaws: Vec<f64> = views.iter().map(|v| v.0).collect();
    let ranked = rank_views(sub_goal, &yaws, &[], evidence);
    let best = ranked.first().map(|r| r.view_index).unwrap_or(0);
    let (_, w, h) = views.get(best as usize).copied().unwrap_or((0.0, 0, 0));
    let point = evidence
        .get(best as usize)
        .and_then(|ev| target_point(sub_goal, ev, w, h));
    Refinement {
        best_index: best,
        target_point_px: point.or_else(|| {
            let perceived = evidence
                .iter()
                .any(|e| e.phrase_score.is_some() || e.door_score.is_some());
            (w > 0 && h > 0 && !perceived).then(|| (w as f32 / 2.0, h as f32 * 0.62))
        }),
        reason: ranked
            .first()
            .map(|r| r.reason.clone())
            .unwrap_or_else(|| "navi-rules: no views".into()),
    }
}

fn words(s: &str) -> Vec<String> {
    s.split(|c: char| !c.is_alphanumeric())
        .filter(|w| w.len() > 2)
        .map(str::to_lowercase)
        .collect()
}

/// Room names of instructions onto the perception model's room types.
const ROOM_WORDS: [(&str, &str); 40] = [
    ("bedroom", "bedroom"),
    ("bed room", "bedroom"),
    ("nursery", "bedroom"),
    ("guest room", "bedroom"),
    ("kitchen", "kitchen"),
    ("pantry", "kitchen"),
    ("bathroom", "bathroom"),
    ("washroom", "bathroom"),
    ("restroom", "bathroom"),
    ("powder room", "bathroom"),
    ("toilet room", "bathroom"),
    ("living room", "living_room"),
    ("living area", "living_room"),
    ("sitting room", "living_room"),
    ("family room", "living_room"),
    ("lounge", "living_room"),
    ("tv room", "living_room"),
    ("dining room", "dining_room"),
    ("dining area", "dining_room"),
    ("hallway", "hallway"),
    ("corridor", "hallway"),
    ("passage", "hallway"),
    ("walkway", "hallway"),
    ("office", "office"),
    ("study", "office"),
    ("library", "library"),
    ("reading room", "library"),
    ("storage", "storage"),
    ("storeroom", "storage"),
    ("closet", "storage"),
    ("laundry", "laundry"),
    ("utility room", "laundry"),
    ("entrance hall", "entrance_hall"),
    ("entryway", "entrance_hall"),
    ("foyer", "entrance_hall"),
    ("lobby", "entrance_hall"),
    ("stair landing", "stairs_landing"),
    ("landing", "stairs_landing"),
    ("hall", "hallway"),
    ("den", "living_room"),
];

/// The room type an entity names ("the lounge" is living_room), if any. Longer names
/// win ("entrance hall" before "hall").
pub fn room_type_of(entity: &str) -> Option<&'static str> {
    let e = format!(" {} ", words_all(entity).join(" "));
    let mut best: Option<(&str, usize)> = None;
    for (name, room) in ROOM_WORDS {
        if e.contains(&format!(" {name} ")) && best.is_none_or(|(_, n)| name.len() > n) {
            best = Some((room, name.len()));
        }
    }
    best.map(|(r, _)| r)
}

fn words_all(s: &str) -> Vec<String> {
    s.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// The room the views agree on, with the share of views that say so.
pub fn place_room(evidence: &[ViewEvidence]) -> Option<(String, f32)> {
    let mut votes: Vec<(String, usize)> = Vec::new();
    for l in evidence.iter().filter_map(|e| e.scene_label.clone()) {
        match votes.iter_mut().find(|(k, _)| *k == l) {
            Some((_, n)) => *n += 1,
            None => votes.push((l, 1)),
        }
    }
    votes.sort_by_key(|v| std::cmp::Reverse(v.1));
    votes
        .into_iter()
        .next()
        .map(|(r, n)| (r, n as f32 / evidence.len().max(1) as f32))
}

/// Furniture that only one room type has, by the perception model's class names: a
/// bed says bedroom more reliably than a room-type head that sees a wall.
const ROOM_FURNISHINGS: [(&str, &[&str]); 9] = [
    ("bedroom", &["bed", "wardrobe"]),
    ("kitchen", &["stove", "fridge", "counter"]),
    ("bathroom", &["toilet", "bathtub"]),
    ("living_room", &["sofa", "tv", "coffee_table"]),
    ("dining_room", &["dining_table"]),
    ("laundry", &["washing_machine"]),
    ("office", &["desk"]),
    ("library", &["bookshelf"]),
    ("stairs_landing", &["stairs"]),
];
/// Views that must show a room type's own furniture for it to count as that room.
const FURNISHING_VIEWS: usize = 2;

/// In how many views the furniture only `room` has is visible.
fn furnishing_views(room: &str, evidence: &[ViewEvidence]) -> usize {
    let Some((_, things)) = ROOM_FURNISHINGS.iter().find(|(r, _)| *r == room) else {
        return 0;
    };
    evidence
        .iter()
        .filter(|e| e.objects.iter().any(|o| things.contains(&o.as_str())))
        .count()
}

/// A detection of the query counts as "reached" from this fraction of the image.
const REACH_AREA: f32 = 0.015;
/// ... and as "stop at it" from this fraction.
const STOP_AREA: f32 = 0.03;
/// A detection of a stop target or waypoint counts from this confidence.
const DETECTED: f32 = 0.5;
/// Share of the six views that must agree on the room.
const ROOM_SHARE: f32 = 0.5;
/// A room's own furniture places the body in it unless this share of the views
/// agrees on another room: a stove seen from a hallway, through its doorway, is not
/// the kitchen.
const OTHER_ROOM_SHARE: f32 = 0.67;
/// A stop target whose box reaches this low in a view stands within about 3 m of a
/// camera 1.25 m above the floor with a 90 degree vertical field of view (the row
/// 0.72 of the height is 24 degrees below the horizon): near enough to stop at
/// however small it looks. Things that hang on walls end higher and are judged by
/// their area alone, and so are things that lie flat on the floor (their near edge
/// is not where they are).
const NEAR_BOTTOM: f32 = 0.72;
const FLAT_ON_THE_FLOOR: [&str; 4] = ["rug", "carpet", "mat", "doormat"];

/// Verifies progress from perception evidence over the visit's views when there is
/// some, else from the place description.
pub fn verify(
    sub_goal: &SubGoal,
    association: AssociationKind,
    semantics: Option<&Signature>,
    evidence: &[ViewEvidence],
) -> Verification {
    let v = |verdict, rationale: String| Verification {
        verdict,
        rationale: format!("navi-rules: {rationale}"),
    };
    if association == AssociationKind::Ambiguous {
        // Not a reason to turn back either: an ambiguous stop is one the graph cannot
        // tell from another; the sub-goal goes on from here.
        return v(
            Verdict::Intermediate,
            "the place is ambiguous, which never advances the instruction; going on".into(),
        );
    }
    let perceived = evidence
        .iter()
        .any(|e| e.scene_label.is_some() || e.phrase_score.is_some() || !e.rooms.is_empty());
    if perceived {
        return verify_from_evidence(sub_goal, association, evidence)
            .map(|(verdict, why)| v(verdict, why))
            .unwrap_or_else(|| verify_from_description(sub_goal, association, semantics));
    }
    verify_from_description(sub_goal, association, semantics)
}

fn verify_from_evidence(
    g: &SubGoal,
    association: AssociationKind,
    evidence: &[ViewEvidence],
) -> Option<(Verdict, String)> {
    let rooms: Vec<&'static str> = g.entities.iter().filter_map(|e| room_type_of(e)).collect();
    let here = place_room(evidence);
    let here_name = here
        .as_ref()
        .map(|(r, s)| format!("{r} ({:.0} % of views)", s * 100.0))
        .unwrap_or_else(|| "unknown".into());
    let elsewhere = |r: &str| {
        here.as_ref()
            .is_some_and(|(h, s)| h != r && *s >= OTHER_ROOM_SHARE)
    };
    let furnished = |r: &str| furnishing_views(r, evidence) >= FURNISHING_VIEWS && !elsewhere(r);
    let in_room = |r: &str| {
        here.as_ref()
            .is_some_and(|(h, s)| h == r && *s >= ROOM_SHARE)
            || furnished(r)
    };
    let miss = |why: String| {
        if association == AssociationKind::Same {
            (Verdict::Wrong, format!("{why}, at a place visited before"))
        } else {
            (Verdict::Intermediate, why)
        }
    };
    match g.completion {
        CompletionType::RoomEnter | CompletionType::RoomExit if !rooms.is_empty() => {
            let (exited, target) = if g.completion == CompletionType::RoomExit {
                (rooms.first().copied(), rooms.get(1).copied())
            } else {
                (None, rooms.last().copied())
            };
            if let Some(t) = target {
                return Some(if in_room(t) {
                    (
                        Verdict::Commit,
                        format!(
                            "scene labels place this in {here_name}, the sub-goal's {t}; {} views show its furniture",
                            furnishing_views(t, evidence)
                        ),
                    )
                } else {
                    miss(format!("scene labels say {here_name}, not {t}"))
                });
            }
            let x = exited?;
            Some(match &here {
                Some((h, s)) if h != x && *s >= ROOM_SHARE => (
                    Verdict::Commit,
                    format!("scene labels say {here_name}: out of the {x}"),
                ),
                _ => miss(format!(
                    "scene labels say {here_name}: not yet out of the {x}"
                )),
            })
        }
        CompletionType::ObjectReach | CompletionType::ObjectStop | CompletionType::PortalStop => {
            let need = if g.completion == CompletionType::ObjectReach {
                REACH_AREA
            } else {
                STOP_AREA
            };
            let door = g.completion == CompletionType::PortalStop;
            let best = evidence
                .iter()
                .map(|e| {
                    if door {
                        (e.door_score.unwrap_or(0.0), e.door_area.unwrap_or(0.0))
                    } else {
                        (e.phrase_score.unwrap_or(0.0), e.phrase_area.unwrap_or(0.0))
                    }
                })
                .max_by(|a, b| (a.0 * a.1.sqrt()).total_cmp(&(b.0 * b.1.sqrt())));
            // A confident detection that meets the floor low in its view is close.
            let flat = words(&g.visual_query)
                .iter()
                .any(|w| FLAT_ON_THE_FLOOR.contains(&w.as_str()));
            let near = !door
                && !flat
                && evidence.iter().any(|e| {
                    e.phrase_score.unwrap_or(0.0) >= DETECTED
                        && e.phrase_bottom.is_some_and(|b| b >= NEAR_BOTTOM)
                        && e.phrase_area.unwrap_or(0.0) >= REACH_AREA / 3.0
                });
            let what = if door {
                "a doorway".to_string()
            } else {
                format!("'{}'", g.visual_query)
            };
            if !door && evidence.iter().all(|e| e.phrase_score.is_none()) {
                // The query maps to nothing perception knows: fall back on words.
                return None;
            }
            Some(match best {
                Some((s, a)) if s >= DETECTED && a >= need => (
                    Verdict::Commit,
                    format!(
                        "{what} detected at {s:.2} covering {:.1} % of a view",
                        a * 100.0
                    ),
                ),
                _ if near => (
                    Verdict::Commit,
                    format!("{what} detected standing on the floor low in a view: close by"),
                ),
                Some((s, a)) if s >= DETECTED => (
                    Verdict::Intermediate,
                    format!(
                        "{what} in sight at {s:.2} but small ({:.1} % of a view): not there yet",
                        a * 100.0
                    ),
                ),
                _ => miss(format!("{what} not detected here")),
            })
        }
        CompletionType::PortalTraverse => {
            if let Some(t) = rooms.last() {
                return Some(if in_room(t) {
                    (
                        Verdict::Commit,
                        format!("through: scene labels say {here_name}"),
                    )
                } else {
                    miss(format!("scene labels say {here_name}, not {t}"))
                });
            }
            Some((
                Verdict::Commit,
                "a portal traversal without a named room completes on arrival".into(),
            ))
        }
        _ => None,
    }
}

fn verify_from_description(
    sub_goal: &SubGoal,
    association: AssociationKind,
    semantics: Option<&Signature>,
) -> Verification {
    let v = |verdict, rationale: String| Verification {
        verdict,
        rationale: format!("navi-rules: {rationale}"),
    };
    let target: Vec<String> = if sub_goal.visual_query.is_empty() {
        sub_goal.entities.iter().flat_map(|e| words(e)).collect()
    } else {
        words(&sub_goal.visual_query)
    };
    let seen: Vec<String> = semantics
        .map(|s| {
            let mut w = words(&s.room_type);
            for o in &s.objects {
                w.extend(words(o));
            }
            w.extend(words(&s.description));
            w
        })
        .unwrap_or_default();
    let hit = target.iter().find(|t| seen.contains(t));
    match (hit, semantics.is_some()) {
        (Some(t), _) if association == AssociationKind::Same => v(
            Verdict::Intermediate,
            format!("'{t}' is described here, but this is a place visited before"),
        ),
        (Some(t), _) => v(
            Verdict::Commit,
            format!("the place description mentions '{t}' of the sub-goal"),
        ),
        (None, _)
            if target.is_empty() && sub_goal.completion == CompletionType::DirectionFollow =>
        {
            v(
                Verdict::Commit,
                "a direction-only sub-goal is complete on arrival".into(),
            )
        }
        (None, true) if association == AssociationKind::Same => v(
            Verdict::Wrong,
            "back at a known place that does not show the sub-goal's target".into(),
        ),
        (None, true) => v(
            Verdict::Intermediate,
            "a new place, but its description does not show the sub-goal's target".into(),
        ),
        // Nothing can check this target: waiting for evidence that never comes would
        // spend the episode, so arrival completes it, and says so.
        (None, false) => v(
            Verdict::Commit,
            "nothing to check the target against (no evidence, no place description): complete on arrival, unverified".into(),
        ),
    }
}

/// Describes a place from per-view evidence (scene labels and visible objects);
/// without perception it says it knows nothing.
pub fn describe(evidence: &[ViewEvidence]) -> Signature {
    let mut objects: Vec<String> = Vec::new();
    for o in evidence.iter().flat_map(|e| e.objects.iter()) {
        if !objects.contains(o) {
            objects.push(o.clone());
        }
    }
    match place_room(evidence) {
        Some((room, share)) => Signature {
            description: format!(
                "navi-rules: scene labels say {room} in {:.0} of {} views; visible: {}",
                share * evidence.len() as f32,
                evidence.len(),
                if objects.is_empty() {
                    "nothing known".to_string()
                } else {
                    objects.join(", ")
                }
            ),
            room_type: room,
            room_confidence: share,
            objects,
        },
        None => Signature {
            room_type: "unknown".into(),
            room_confidence: 0.0,
            objects,
            description: "navi-rules has no perception evidence: no description".into(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(direction: Direction, query: &str) -> SubGoal {
        SubGoal {
            index: 0,
            text: "x".into(),
            completion: CompletionType::ObjectReach,
            entities: vec![query.to_string()],
            direction,
            relation: String::new(),
            ordinal: None,
            visual_query: query.into(),
            terminal: false,
        }
    }

    #[test]
    fn ranking_follows_the_direction_and_skips_excluded_views() {
        let yaws = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0];
        let r = rank_views(&goal(Direction::Left, "door"), &yaws, &[1], &[]);
        let order: Vec<u32> = r.iter().map(|v| v.view_index).collect();
        assert_eq!(order.len(), 5);
        assert!(matches!(order[0], 2), "{order:?}");
        assert!(r[0].reason.contains("direction-only"));
        let right = rank_views(&goal(Direction::Right, "door"), &yaws, &[], &[]);
        assert!(matches!(right[0].view_index, 4 | 5), "{right:?}");
        let back = rank_views(&goal(Direction::Back, "door"), &yaws, &[], &[]);
        assert_eq!(back[0].view_index, 3);
    }

    #[test]
    fn evidence_outweighs_direction() {
        let yaws = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0];
        let mut ev = vec![
            ViewEvidence {
                phrase_score: Some(0.0),
                ..Default::default()
            };
            6
        ];
        ev[3].phrase_score = Some(0.9);
        let r = rank_views(&goal(Direction::Forward, "sink"), &yaws, &[], &ev);
        assert_eq!(r[0].view_index, 3);
    }

    #[test]
    fn a_room_change_heads_for_the_doorway_showing_the_target_room() {
        let yaws = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0];
        let door = ViewEvidence {
            door_score: Some(0.9),
            phrase_score: Some(0.0),
            floor_fraction: Some(0.4),
            ..Default::default()
        };
        let mut ev = vec![door.clone(); 6];
        ev[4].objects = vec!["stove".into()];
        let mut g = goal(Direction::Forward, "kitchen");
        g.completion = CompletionType::RoomEnter;
        let r = rank_views(&g, &yaws, &[], &ev);
        assert_eq!(r[0].view_index, 4, "{r:?}");
        assert!(
            r[0].reason.contains("kitchen's furniture"),
            "{}",
            r[0].reason
        );
        // Without a stove in view, the direction word decides among equal doorways.
        ev[4].objects.clear();
        assert_eq!(rank_views(&g, &yaws, &[], &ev)[0].view_index, 0);
    }

    #[test]
    fn a_stop_target_meeting_the_floor_low_in_view_is_close_enough() {
        let mut g = goal(Direction::None, "armchair");
        g.completion = CompletionType::ObjectStop;
        let seen = |area: f32, bottom: f32| ViewEvidence {
            phrase_score: Some(0.9),
            phrase_area: Some(area),
            phrase_bottom: Some(bottom),
            ..Default::default()
        };
        let verdict = |e: ViewEvidence| verify(&g, AssociationKind::New, None, &[e]).verdict;
        // Small and high in the view: far away.
        assert_eq!(verdict(seen(0.011, 0.6)), Verdict::Intermediate);
        // Just as small but down near the bottom: close, however small it looks.
        assert_eq!(verdict(seen(0.011, 0.8)), Verdict::Commit);
        // A speck low in the view is not enough.
        assert_eq!(verdict(seen(0.001, 0.8)), Verdict::Intermediate);
        // A rug's near edge is low in the view from metres away.
        let mut rug = goal(Direction::None, "fabric rug");
        rug.completion = CompletionType::ObjectStop;
        let v = verify(&rug, AssociationKind::New, None, &[seen(0.011, 0.8)]);
        assert_eq!(v.verdict, Verdict::Intermediate);
    }

    #[test]
    fn verification_table() {
        let sig = Signature {
            room_type: "bathroom".into(),
            room_confidence: 0.8,
            objects: vec!["white sink".into()],
            description: String::new(),
        };
        let g = goal(Direction::None, "sink");
        let cases = [
            (
                AssociationKind::Ambiguous,
                Some(&sig),
                Verdict::Intermediate,
            ),
            (AssociationKind::New, Some(&sig), Verdict::Commit),
            (AssociationKind::Same, Some(&sig), Verdict::Intermediate),
            (AssociationKind::New, None, Verdict::Commit),
        ];
        for (a, s, want) in cases {
            assert_eq!(verify(&g, a, s, &[]).verdict, want, "{a:?}");
        }
        let mut turn = goal(Direction::Left, "");
        turn.entities.clear();
        turn.completion = CompletionType::DirectionFollow;
        assert_eq!(
            verify(&turn, AssociationKind::New, None, &[]).verdict,
            Verdict::Commit
        );
    }

    #[test]
    fn room_names_map_onto_room_types() {
        let cases = [
            ("the lounge", Some("living_room")),
            ("living room", Some("living_room")),
            ("the entrance hall", Some("entrance_hall")),
            ("hall", Some("hallway")),
            ("the stair landing", Some("stairs_landing")),
            ("washroom", Some("bathroom")),
            ("the study", Some("office")),
            ("storage area", Some("storage")),
            ("dining area", Some("dining_room")),
            ("the sofa", None),
            ("hallmark card", None),
        ];
        for (e, want) in cases {
            assert_eq!(room_type_of(e), want, "{e}");
        }
    }

    fn room_views(labels: &[&str]) -> Vec<ViewEvidence> {
        labels
            .iter()
            .map(|l| ViewEvidence {
                scene_label: (!l.is_empty()).then(|| l.to_string()),
                rooms: vec![(l.to_string(), 0.8)],
                phrase_score: Some(0.0),
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn room_sub_goals_are_verified_from_scene_labels() {
        let mut enter = goal(Direction::None, "bedroom");
        enter.completion = CompletionType::RoomEnter;
        enter.entities = vec!["the bedroom".into()];
        let inside = room_views(&["bedroom", "bedroom", "bedroom", "hallway", "bedroom", ""]);
        let outside = room_views(&["hallway", "hallway", "bedroom", "hallway", "", ""]);
        let v = |g: &SubGoal, a, ev: &[ViewEvidence]| verify(g, a, None, ev).verdict;
        assert_eq!(v(&enter, AssociationKind::New, &inside), Verdict::Commit);
        assert_eq!(
            v(&enter, AssociationKind::New, &outside),
            Verdict::Intermediate
        );
        assert_eq!(v(&enter, AssociationKind::Same, &outside), Verdict::Wrong);
        assert_eq!(
            v(&enter, AssociationKind::Ambiguous, &inside),
            Verdict::Intermediate
        );
        // The room head says hallway, but two views show a bed: the bedroom.
        let mut furnished = outside.clone();
        furnished[0].objects = vec!["bed".into()];
        furnished[1].objects = vec!["lamp".into(), "wardrobe".into()];
        assert_eq!(v(&enter, AssociationKind::New, &furnished), Verdict::Commit);
        furnished[1].objects = vec!["lamp".into()];
        assert_eq!(
            v(&enter, AssociationKind::New, &furnished),
            Verdict::Intermediate,
            "one view with a bed is not enough"
        );
        // Five of six views agree on the hallway: the bed is seen through a doorway.
        let mut seen_through =
            room_views(&["hallway", "hallway", "hallway", "hallway", "hallway", ""]);
        seen_through[0].objects = vec!["bed".into()];
        seen_through[1].objects = vec!["wardrobe".into()];
        assert_eq!(
            v(&enter, AssociationKind::New, &seen_through),
            Verdict::Intermediate,
            "furniture seen from a room the views agree on is not the room"
        );
        let mut exit = enter.clone();
        exit.completion = CompletionType::RoomExit;
        exit.entities = vec!["the bedroom".into()];
        assert_eq!(v(&exit, AssociationKind::New, &outside), Verdict::Commit);
        assert_eq!(
            v(&exit, AssociationKind::New, &inside),
            Verdict::Intermediate
        );
        // "exit the bedroom into the hallway": the second room is the target.
        exit.entities.push("the hallway".into());
        assert_eq!(v(&exit, AssociationKind::New, &outside), Verdict::Commit);
    }

    #[test]
    fn object_stops_need_the_object_close_enough() {
        let mut g = goal(Direction::None, "sink");
        g.completion = CompletionType::ObjectStop;
        let seen = |score: f32, area: f32| {
            let mut ev = vec![
                ViewEvidence {
                    phrase_score: Some(0.0),
                    ..Default::default()
                };
                6
            ];
            ev[2].phrase_score = Some(score);
            ev[2].phrase_area = Some(area);
            ev
        };
        let v = |ev: &[ViewEvidence]| verify(&g, AssociationKind::New, None, ev).verdict;
        assert_eq!(v(&seen(0.9, 0.08)), Verdict::Commit);
        assert_eq!(v(&seen(0.9, 0.005)), Verdict::Intermediate);
        assert_eq!(v(&seen(0.2, 0.08)), Verdict::Intermediate);
        // A query perception does not know falls back on the description; with none,
        // nothing can check it, and arrival completes it (saying so).
        let unmapped = vec![ViewEvidence::default(); 6];
        let r = verify(&g, AssociationKind::New, None, &unmapped);
        assert_eq!(r.verdict, Verdict::Commit);
        assert!(r.rationale.contains("unverified"), "{}", r.rationale);
    }

    #[test]
    fn refinement_aims_under_the_detection() {
        let mut g = goal(Direction::Left, "sofa");
        g.completion = CompletionType::ObjectStop;
        let mut ev = vec![
            ViewEvidence {
                phrase_score: Some(0.0),
                ..Default::default()
            };
            3
        ];
        ev[2].phrase_score = Some(0.9);
        ev[2].phrase_box = Some([150.0, 100.0, 210.0, 170.0]);
        let views = [(-30.0, 224, 224), (0.0, 224, 224), (30.0, 224, 224)];
        let r = refine(&g, &views, &ev);
        assert_eq!(r.best_index, 2);
        assert_eq!(r.target_point_px, Some((180.0, 224.0 * 0.66)));
        // Nothing detected: no point, the caller's default applies.
        ev[2].phrase_score = Some(0.0);
        let r = refine(&g, &views, &ev);
        assert_eq!(r.target_point_px, None);
    }
}
