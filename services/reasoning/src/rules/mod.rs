//! navi-rules: the built-in rule-based backbone. A baseline that needs no model, and
//! says so in every rationale: decomposition by parsing English, view ranking by the
//! sub-goal's direction word (plus perception evidence when an [`Evidence`] source
//! is plugged in), verification from the association and the place description.

pub mod decompose;

pub use decompose::{ClauseOutcome, ClauseTrace, Decomposition, decompose, decompose_traced};

use crate::error::ReasoningError;
use crate::model::{RankedView, Refinement, Signature, Verification};
use navi_domain::{AssociationKind, CompletionType, Direction, SubGoal, Verdict, View};

/// What perception says about one view, for the sub-goal's visual query.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewEvidence {
    /// Best detection confidence of the visual query in this view, 0..1.
    pub phrase_score: Option<f32>,
    /// Fraction of the lower image that is traversable floor, 0..1.
    pub floor_fraction: Option<f32>,
    /// Scene label of the view ("bedroom"), when known.
    pub scene_label: Option<String>,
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

/// Ranks views (given by their yaws) for a sub-goal; excluded views are left out.
pub fn rank_views(
    sub_goal: &SubGoal,
    yaws_deg: &[f64],
    excluded: &[u32],
    evidence: &[ViewEvidence],
) -> Vec<RankedView> {
    let want = direction_yaw_deg(sub_goal.direction);
    let with_evidence = evidence.iter().any(|e| e.phrase_score.is_some());
    let mut ranked: Vec<RankedView> = yaws_deg
        .iter()
        .enumerate()
        .filter(|(i, _)| !excluded.contains(&(*i as u32)))
        .map(|(i, yaw)| {
            let off = angle_between_deg(*yaw, want);
            let dir_score = (1.0 - off / 180.0) as f32;
            let ev = evidence.get(i).cloned().unwrap_or_default();
            let (score, reason) = match ev.phrase_score {
                Some(p) if with_evidence => {
                    let floor = ev.floor_fraction.unwrap_or(0.0);
                    let s = 0.6 * p.clamp(0.0, 1.0) + 0.3 * dir_score + 0.1 * floor.clamp(0.0, 1.0);
                    (
                        s,
                        format!(
                            "navi-rules: '{}' detected at {p:.2}; view at {yaw:.0} deg is {off:.0} deg from the {} direction",
                            sub_goal.visual_query,
                            direction_name(sub_goal.direction)
                        ),
                    )
                }
                _ => (
                    dir_score,
                    format!(
                        "navi-rules, direction-only (no perception evidence): view at {yaw:.0} deg is {off:.0} deg from the sub-goal direction {} ({want:.0} deg)",
                        direction_name(sub_goal.direction)
                    ),
                ),
            };
            RankedView {
                view_index: i as u32,
                score: score.clamp(0.0, 1.0),
                reason,
            }
        })
        .collect();
    ranked.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.view_index.cmp(&b.view_index))
    });
    ranked
}

/// Picks among the refinement views by direction (and evidence when present); the
/// target point is the centre of the lower half of the chosen view, where the floor
/// ahead usually is.
pub fn refine(
    sub_goal: &SubGoal,
    views: &[(f64, u32, u32)],
    evidence: &[ViewEvidence],
) -> Refinement {
    let yaws: Vec<f64> = views.iter().map(|v| v.0).collect();
    let ranked = rank_views(sub_goal, &yaws, &[], evidence);
    let best = ranked.first().map(|r| r.view_index).unwrap_or(0);
    let (_, w, h) = views.get(best as usize).copied().unwrap_or((0.0, 0, 0));
    Refinement {
        best_index: best,
        target_point_px: (w > 0 && h > 0).then(|| (w as f32 / 2.0, h as f32 * 0.75)),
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

/// Verifies progress from the association and the place description.
pub fn verify(
    sub_goal: &SubGoal,
    association: AssociationKind,
    semantics: Option<&Signature>,
) -> Verification {
    let v = |verdict, rationale: String| Verification {
        verdict,
        rationale: format!("navi-rules: {rationale}"),
    };
    if association == AssociationKind::Ambiguous {
        return v(
            Verdict::Uncertain,
            "the place is ambiguous, which never advances the instruction".into(),
        );
    }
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
        (None, false) => v(
            Verdict::Uncertain,
            "no perception evidence and no place description to check the target against".into(),
        ),
    }
}

/// Describes a place from per-view evidence (scene labels); without perception it
/// says it knows nothing.
pub fn describe(evidence: &[ViewEvidence]) -> Signature {
    let mut labels: Vec<(String, usize)> = Vec::new();
    for l in evidence.iter().filter_map(|e| e.scene_label.clone()) {
        match labels.iter_mut().find(|(k, _)| *k == l) {
            Some((_, n)) => *n += 1,
            None => labels.push((l, 1)),
        }
    }
    labels.sort_by_key(|l| std::cmp::Reverse(l.1));
    match labels.first() {
        Some((room, n)) => Signature {
            room_type: room.clone(),
            room_confidence: *n as f32 / evidence.len().max(1) as f32,
            objects: Vec::new(),
            description: format!(
                "navi-rules: scene labels say {room} in {n} of {} views",
                evidence.len()
            ),
        },
        None => Signature {
            room_type: "unknown".into(),
            room_confidence: 0.0,
            objects: Vec::new(),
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
    fn verification_table() {
        let sig = Signature {
            room_type: "bathroom".into(),
            room_confidence: 0.8,
            objects: vec!["white sink".into()],
            description: String::new(),
        };
        let g = goal(Direction::None, "sink");
        let cases = [
            (AssociationKind::Ambiguous, Some(&sig), Verdict::Uncertain),
            (AssociationKind::New, Some(&sig), Verdict::Commit),
            (AssociationKind::Same, Some(&sig), Verdict::Intermediate),
            (AssociationKind::New, None, Verdict::Uncertain),
        ];
        for (a, s, want) in cases {
            assert_eq!(verify(&g, a, s).verdict, want, "{a:?}");
        }
        let mut turn = goal(Direction::Left, "");
        turn.entities.clear();
        turn.completion = CompletionType::DirectionFollow;
        assert_eq!(
            verify(&turn, AssociationKind::New, None).verdict,
            Verdict::Commit
        );
    }
}
