//! Recovery: going back along the explored branch with MatchView correction, and the
//! out-and-back primitive the backtracking evaluation runs.

use super::memory::{Memory, visit};
use super::motion::{
    Heading, Motion, Recording, actions_before_keyframe, replay_back, rotation_steps, scan, turn,
};
use super::ports::Ports;
use super::select::ground_scan;
use super::{AgentError, Episode, Services, rpc};
use crate::body::Body;
use navi_domain::{Action, AnchorId};
use navi_proto::v1;
use std::time::Instant;

impl Episode<'_, '_> {
    /// Back along the branch, newest edge first, as long as every return is
    /// confirmed; each start's direction is rejected there. The first edge back starts
    /// from the scan just taken on arrival; each later one from the scan at the
    /// return, whose base is the reverse of the departure heading of the edge just
    /// undone.
    pub(super) async fn return_along_branch(
        &mut self,
        sub_goal: &v1::SubGoal,
    ) -> Result<(), AgentError> {
        self.out.backtracks += 1;
        let t = Instant::now();
        let before = self.body.actions.len();
        let c0 = self.body.count;
        let mut behind = self.heading.full() / 2;
        while let Some((e, start_view)) = self.st.branch.pop() {
            let Some(edge) = self.mem.graph.edges.get(e) else {
                break;
            };
            let (parent, acts, kfs) = (
                edge.from.clone(),
                edge.actions.clone(),
                edge.keyframes.clone(),
            );
            self.mem.graph.reject(&parent, sub_goal.index, start_view);
            let leg = Leg {
                from: &parent,
                actions: &acts,
                keyframes: &kfs,
                behind,
                correct: true,
            };
            let reached = backtrack(
                &mut self.body,
                &mut self.ports,
                &mut self.heading,
                &mut self.mem,
                &leg,
            )
            .await?;
            let Some((to, scan)) = reached else {
                break;
            };
            behind = -(start_view as i32) * self.heading.steps_per_view;
            let confirmed = to == parent;
            self.st.here = to;
            self.st.scan = scan;
            if !confirmed {
                break;
            }
        }
        self.st.branch.clear();
        self.st.hops_used = 0;
        self.mem
            .log
            .time("backtrack", t, self.body.actions.len() - before);
        self.out.spend.recovery += self.body.count - c0;
        Ok(())
    }
}

/// Longest branch kept for backtracking; older edges are forgotten.
const MAX_BRANCH_EDGES: usize = 8;

pub(super) fn push_branch(branch: &mut Vec<(usize, u32)>, edge: usize, view: u32) {
    branch.push((edge, view));
    if branch.len() > MAX_BRANCH_EDGES {
        branch.remove(0);
    }
}

/// Backtrack along one edge (`from` -> here): face `behind` (turn steps from the base
/// of the scan taken here: the reverse of the edge's arrival heading) and replay the
/// segment backwards, scan, and match the scan's view toward the departure direction against
/// the edge's keyframes (MatchView). A match on a later keyframe means the body is
/// still part-way along the edge: it replays the rest and scans again, once. No
/// reliable correspondence ends the recovery there. The return is accepted only on
/// SAME with `from`; otherwise the stop is placed in the graph as what it is. Returns
/// the anchor reached and its scan, or `None` when the action budget ran out.
/// One edge to go back along: its start anchor, the motion and keyframes it
/// recorded, the heading (turn steps from the base of the scan here) opposite its
/// arrival, and whether MatchView may correct the return.
struct Leg<'a> {
    from: &'a AnchorId,
    actions: &'a [Action],
    keyframes: &'a [v1::Image],
    behind: i32,
    correct: bool,
}

#[tracing::instrument(name = "backtrack", skip_all)]
async fn backtrack(
    body: &mut Recording<'_>,
    ports: &mut Ports<'_>,
    heading: &mut Heading,
    mem: &mut Memory,
    leg: &Leg<'_>,
) -> Result<Option<(AnchorId, v1::Scan)>, AgentError> {
    let Leg {
        from,
        actions,
        keyframes,
        behind,
        correct,
    } = *leg;
    turn(body, heading, behind).await?;
    replay_back(body, actions).await?;
    if body.episode_over() {
        return Ok(None);
    }
    let mut scan_here = scan(body, heading).await?;
    // The replay undoes the segment's turns, so the body faces opposite its departure
    // heading and the scan's view 3 (180 deg) looks the way the edge set out.
    let toward_departure = scan_here.views.get(3).and_then(|v| v.image.clone());
    let matched = match toward_departure {
        Some(current) if correct && !keyframes.is_empty() => {
            let reply = ports
                .place
                .match_view(v1::MatchViewRequest {
                    current: Some(current),
                    keyframes: keyframes
                        .iter()
                        .take(64)
                        .enumerate()
                        .map(|(i, k)| v1::Keyframe {
                            index: i as u32,
                            image: Some(k.clone()),
                            target_point: None,
                        })
                        .collect(),
                })
                .await
                .map_err(rpc("place"))?;
            reply.result
        }
        _ => None,
    };
    use v1::match_view_response::Result as Mv;
    match &matched {
        Some(Mv::Matched(m)) => {
            let k = m.keyframe_index as usize;
            let rest = actions_before_keyframe(k, actions.len());
            mem.log.decide(
                "match_view",
                format!("keyframe {k}"),
                format!(
                    "{} inliers, quality {:.2}; {rest} of {} segment actions still to undo",
                    m.inliers,
                    m.quality,
                    actions.len()
                ),
            );
            if rest > 0 {
                // Face the reverse of the heading the edge had at keyframe k (the
                // scan's base turned by the rotation up to there), undo the rest;
                // the body then faces the scan's base again.
                let part = &actions[..rest];
                turn(body, heading, rotation_steps(part)).await?;
                replay_back(body, part).await?;
                if body.episode_over() {
                    return Ok(None);
                }
                scan_here = scan(body, heading).await?;
            }
        }
        Some(Mv::None(n)) => {
            mem.log.decide(
                "match_view",
                "no correspondence",
                format!("recovery stops here: {}", n.reason),
            );
        }
        None => {}
    }
    let (assoc, v) = visit(ports, &mut mem.graph, &scan_here, true).await?;
    let back_same = matches!(
        &assoc.decision,
        Some(v1::associate_response::Decision::Same(s)) if s.anchor_id == from.0
    );
    let here = if back_same {
        from.clone()
    } else {
        mem.place(&assoc, v, &scan_here).0
    };
    mem.log.decide(
        "backtrack",
        if back_same { "same" } else { "elsewhere" },
        format!("returning to {}", from.0),
    );
    Ok(Some((here, scan_here)))
}

/// What [`out_and_back`] saw.
#[derive(Debug, Clone)]
pub struct OutAndBack {
    /// The return was confirmed: SAME with the start anchor.
    pub confirmed: bool,
    /// The decisions of the recovery (match_view, backtrack), in order.
    pub decisions: Vec<(String, String, String)>,
}

/// The recovery primitive on its own: anchors the start, walks `forward` steps toward
/// the view with the most free floor (keyframes as a segment takes them), anchors the far end, then backtracks to the
/// start as the loop does. For tests and the backtracking evaluation.
pub async fn out_and_back(
    body: &mut dyn Body,
    services: &mut Services,
    forward: u32,
    correct: bool,
) -> Result<OutAndBack, AgentError> {
    let mut body = Recording::new(body);
    let body = &mut body;
    let mut heading = Heading::for_spec(&body.spec());
    let mut mem = Memory::default();
    let ports = &mut services.ports();
    let start_scan = scan(body, &mut heading).await?;
    let (assoc, v) = visit(ports, &mut mem.graph, &start_scan, true).await?;
    let (start, _) = mem.place(&assoc, v, &start_scan);
    // Out along the view with the farthest free floor, as a segment would go.
    let (grounded, _) = ground_scan(ports, &start_scan, &mut mem.log).await;
    let view = grounded
        .iter()
        .enumerate()
        .filter_map(|(i, g)| match g {
            crate::ground::Grounding::Floor { y_px, .. } => Some((i, *y_px)),
            _ => None,
        })
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i as i32)
        .unwrap_or(0);
    let towards = view * heading.steps_per_view;
    turn(body, &mut heading, towards).await?;
    let mut motion = Motion::new(body.frame());
    let mut keyframes = vec![body.frame().clone()];
    for _ in 0..forward {
        if body.episode_over() {
            break;
        }
        let img = body.act(Action::MoveForward).await?.clone();
        if motion.push(Action::MoveForward, &img) && motion.actions.len().is_multiple_of(4) {
            keyframes.push(img);
        }
    }
    let actions = motion.actions;
    keyframes.push(body.frame().clone());
    let far_scan = scan(body, &mut heading).await?;
    let (assoc, v) = visit(ports, &mut mem.graph, &far_scan, true).await?;
    let (far, _) = mem.place(&assoc, v, &far_scan);
    mem.edge(&start, &far, actions.clone(), keyframes.clone());
    mem.log.decisions.clear();
    let leg = Leg {
        from: &start,
        actions: &actions,
        keyframes: &keyframes,
        behind: heading.full() / 2,
        correct,
    };
    let reached = backtrack(body, ports, &mut heading, &mut mem, &leg).await?;
    Ok(OutAndBack {
        confirmed: reached.is_some_and(|(a, _)| a == start),
        decisions: mem
            .log
            .decisions
            .iter()
            .map(|d| (d.kind.clone(), d.outcome.clone(), d.rationale.clone()))
            .collect(),
    })
}
