//! SelectTarget's parts: floor grounding of a scan, the perception fallback ranking,
//! aiming at a detected doorway or object, and the optional refinement.

use super::memory::CycleLog;
use super::motion::turn;
use super::ports::Ports;
use super::{AgentError, Episode, Selection, rpc, verify};
use crate::body::Body;
use crate::ground::Grounding;
use navi_proto::v1;
use std::time::Instant;

impl Episode<'_, '_> {
    /// SelectTarget over this stop's scan: the backbone's best-ranked view not
    /// rejected here, with free floor ahead where one has it, and the point to head
    /// for in it; then the body faces it.
    pub(super) async fn select(&mut self, sub_goal: &v1::SubGoal) -> Result<Selection, AgentError> {
        let t = Instant::now();
        let mut excluded = self.mem.graph.rejected(&self.st.here, sub_goal.index);
        if excluded.len() >= self.st.scan.views.len() {
            // Every direction failed here: forget them and try again rather than stop.
            self.mem.graph.clear_rejected(&self.st.here, sub_goal.index);
            self.mem
                .log
                .decide("select", "reset", "every view was rejected here");
            excluded.clear();
        }
        let (grounded, masks) =
            ground_scan(&mut self.ports, &self.st.scan, &mut self.mem.log).await;
        let open = |v: u32| !matches!(grounded.get(v as usize), Some(Grounding::Blocked));
        if self.cfg.direction_first && self.st.walked != Some(self.st.g) {
            let n = self.st.scan.views.len() as u32;
            let usable: Vec<u32> = direction_views(sub_goal, n)
                .into_iter()
                .filter(|v| !excluded.contains(v) && open(*v))
                .collect();
            if !usable.is_empty() && usable.len() < n as usize {
                self.mem.log.decide(
                    "steer",
                    format!("views {usable:?}"),
                    "the sub-goal's first move goes the way its direction word says",
                );
                excluded = (0..n).filter(|v| !usable.contains(v)).collect();
            }
        }
        let ranked = self.rank(sub_goal, &excluded, &grounded).await?;
        let allowed = |r: &&v1::RankedView| r.view_index < 6 && !excluded.contains(&r.view_index);
        // The best-ranked view with free floor ahead; when every one is blocked, the
        // best-ranked view anyway (local navigation turns away from walls).
        let pick = ranked
            .iter()
            .filter(allowed)
            .find(|r| open(r.view_index))
            .or_else(|| ranked.iter().find(allowed));
        let view = pick.map(|r| r.view_index).unwrap_or(0);
        let mut sel = Selection {
            view,
            point: match grounded.get(view as usize) {
                Some(Grounding::Floor { x_px, y_px }) => Some(v1::Point2 {
                    x_px: *x_px,
                    y_px: *y_px,
                }),
                _ => None,
            },
            aimed: false,
        };
        // Head for the doorway or the thing itself when perception sees it there.
        let image = self
            .st
            .scan
            .views
            .get(view as usize)
            .and_then(|v| v.image.clone());
        if let (Some(phrase), Some(img), Some(mask)) =
            (aim_phrase(sub_goal), image, masks.get(view as usize))
        {
            let opening = self.cfg.aim_at_threshold && passes_through(sub_goal);
            match aim_at(&mut self.ports, &img, mask, &phrase, opening).await {
                Ok((p, strength)) => {
                    self.mem.log.decide(
                        "aim",
                        format!("{phrase} at ({:.0}, {:.0})", p.x_px, p.y_px),
                        format!("detected, strength {strength:.2}"),
                    );
                    sel.point = Some(p);
                    sel.aimed = true;
                }
                Err(why) => self
                    .mem
                    .log
                    .decide("aim", "none", format!("{phrase}: {why}")),
            }
        }
        let reason = pick.map(|r| r.reason.clone()).unwrap_or_default();
        self.mem
            .log
            .decide("select", format!("view {view}"), reason);
        let c0 = self.body.count;
        if self.cfg.refine {
            sel.point = self.refine_target(sub_goal, view).await?;
        } else {
            let target = view as i32 * self.heading.steps_per_view;
            turn(&mut self.body, &mut self.heading, target).await?;
        }
        self.out.spend.face += self.body.count - c0;
        self.mem.log.time("select", t, 0);
        Ok(sel)
    }

    /// RankViews over the scan; an unusable answer falls back on the perception
    /// ranking by free floor.
    async fn rank(
        &mut self,
        sub_goal: &v1::SubGoal,
        excluded: &[u32],
        grounded: &[Grounding],
    ) -> Result<Vec<v1::RankedView>, AgentError> {
        let reply = self
            .ports
            .reasoning
            .rank_views(v1::RankViewsRequest {
                backbone: self.cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                scan: Some(self.st.scan.clone()),
                memory_summary: self.mem.graph.summary(),
                excluded_views: excluded.to_vec(),
            })
            .await;
        match reply {
            Ok(r) => {
                self.mem.log.call(&mut self.out, "rank_views", &r.call);
                Ok(r.ranked)
            }
            Err(status) if verify::is_bad_answer(&status) => {
                self.out.fell_back(&status);
                self.mem.log.decide(
                    "fallback",
                    "rank by floor",
                    format!(
                        "rank_views failed ({}): views ranked by free floor",
                        status.message()
                    ),
                );
                Ok(rank_by_floor(grounded, self.st.scan.views.len()))
            }
            Err(status) => Err(rpc("reasoning")(status)),
        }
    }

    /// The terminal target just committed, walked up to before the STOP: a thing or a
    /// doorway seen covering a few percent of a view is metres away. The body faces
    /// the view where perception sees `target`'s phrase most prominently and runs one
    /// segment to the floor under it (the last action kept for the STOP). Nothing
    /// happens for a room, without perception, or when nothing is seen.
    #[tracing::instrument(name = "approach", skip_all)]
    pub(super) async fn approach(&mut self, target: &v1::SubGoal) -> Result<(), AgentError> {
        use v1::CompletionType as C;
        if !matches!(
            v1::CompletionType::try_from(target.completion),
            Ok(C::ObjectStop | C::PortalStop)
        ) {
            return Ok(());
        }
        let Some(phrase) = aim_phrase(target) else {
            return Ok(());
        };
        let (_, masks) = ground_scan(&mut self.ports, &self.st.scan, &mut self.mem.log).await;
        let mut best: Option<(u32, v1::Point2, f32)> = None;
        for (i, mask) in masks.iter().enumerate().take(self.st.scan.views.len()) {
            let Some(img) = self.st.scan.views[i].image.clone() else {
                continue;
            };
            if let Ok((p, strength)) = aim_at(&mut self.ports, &img, mask, &phrase, false).await
                && best.as_ref().is_none_or(|b| strength > b.2)
            {
                best = Some((i as u32, p, strength));
            }
        }
        let Some((view, point, strength)) = best else {
            self.mem.log.decide(
                "approach",
                "none",
                format!("{phrase} not detected in the scan"),
            );
            return Ok(());
        };
        let c0 = self.body.count;
        let facing = view as i32 * self.heading.steps_per_view;
        turn(&mut self.body, &mut self.heading, facing).await?;
        self.out.spend.face += self.body.count - c0;
        if self.body.actions_remaining() <= 1 {
            return Ok(());
        }
        let c0 = self.body.count;
        let seg =
            super::motion::execute_local(&mut self.ports, &mut self.body, self.cfg, Some(point), 1)
                .await?;
        self.out.spend.segment += self.body.count - c0;
        self.mem.log.decide(
            "approach",
            format!("view {view}"),
            format!(
                "{phrase} at ({:.0}, {:.0}), strength {strength:.2}: {} after {} actions",
                point.x_px,
                point.y_px,
                seg.how,
                seg.actions.len()
            ),
        );
        Ok(())
    }

    /// Turns to `view`, takes frames at -`side`, 0 and +`side` turn steps around it,
    /// asks the backbone to refine, and faces the refined pick. Returns the target
    /// point.
    #[tracing::instrument(name = "refine", skip_all)]
    async fn refine_target(
        &mut self,
        sub_goal: &v1::SubGoal,
        view: u32,
    ) -> Result<Option<v1::Point2>, AgentError> {
        let spec = self.body.spec();
        let side = (30.0 / spec.turn_step_deg).round().max(1.0) as i32;
        let centre = view as i32 * self.heading.steps_per_view;
        let mut views = Vec::with_capacity(3);
        for offset in [-side, 0, side] {
            turn(&mut self.body, &mut self.heading, centre + offset).await?;
            if self.body.episode_over() {
                return Ok(None);
            }
            views.push(v1::View {
                image: Some(self.body.frame().clone()),
                yaw_in_scan_deg: f64::from(offset) * spec.turn_step_deg,
            });
        }
        let r = self
            .ports
            .reasoning
            .refine_view(v1::RefineViewRequest {
                backbone: self.cfg.backbone.clone(),
                sub_goal: Some(sub_goal.clone()),
                views,
            })
            .await
            .map_err(rpc("reasoning"))?;
        self.mem.log.call(&mut self.out, "refine", &r.call);
        let offset = [-side, 0, side][r.best_index.min(2) as usize];
        turn(&mut self.body, &mut self.heading, centre + offset).await?;
        self.mem
            .log
            .decide("refine", format!("offset {offset}"), r.reason);
        Ok(r.target_point)
    }
}

/// Grounds every view of a scan on its floor (one FloorMask call for the six). An
/// unavailable or failing perception service leaves the views ungrounded: the loop
/// then heads straight ahead, as it does without perception.
#[tracing::instrument(name = "ground", skip_all)]
pub(super) async fn ground_scan(
    ports: &mut Ports<'_>,
    scan: &v1::Scan,
    log: &mut CycleLog,
) -> (Vec<Grounding>, Vec<v1::Mask>) {
    let Some(perception) = ports.perception.as_deref_mut() else {
        return (Vec::new(), Vec::new());
    };
    let images: Vec<v1::Image> = scan.views.iter().filter_map(|v| v.image.clone()).collect();
    match perception.floor_mask(v1::FloorMaskRequest { images }).await {
        Ok(r) => {
            let p = crate::ground::GroundParams::default();
            let masks = r.masks;
            let g: Vec<_> = masks
                .iter()
                .map(|m| crate::ground::floor_point(m, &p))
                .collect();
            let blocked = g.iter().filter(|g| matches!(g, Grounding::Blocked)).count();
            log.decide(
                "ground",
                format!("{blocked} of {} blocked", g.len()),
                "floor masks",
            );
            (g, masks)
        }
        Err(e) => {
            tracing::warn!(error = %e, "floor grounding unavailable");
            log.decide("ground", "unavailable", e.message().to_string());
            (Vec::new(), Vec::new())
        }
    }
}

/// What a sub-goal heads for in its chosen view, as a detector phrase: a doorway for
/// room changes, its visual query for things to reach; `None` for the rest.
fn aim_phrase(g: &v1::SubGoal) -> Option<String> {
    use v1::CompletionType as C;
    match v1::CompletionType::try_from(g.completion).ok()? {
        C::RoomEnter | C::RoomExit | C::PortalTraverse | C::PortalStop => Some("doorway".into()),
        C::ObjectReach | C::ObjectStop if !g.visual_query.trim().is_empty() => {
            Some(g.visual_query.clone())
        }
        _ => None,
    }
}

/// The views of an `n`-view scan (view `i` at `i * 360 / n` degrees, counter-clockwise
/// from the heading the scan began at) within half a view's spacing of the way the
/// sub-goal's direction word points; all of them when it names no way to turn.
pub(super) fn direction_views(g: &v1::SubGoal, n: u32) -> Vec<u32> {
    use v1::Direction as D;
    let want = match v1::Direction::try_from(g.direction) {
        Ok(D::Forward) => 0.0,
        Ok(D::Left) => 90.0,
        Ok(D::Right) => -90.0,
        Ok(D::SlightLeft) => 30.0,
        Ok(D::SlightRight) => -30.0,
        Ok(D::Back) => 180.0,
        _ => return (0..n).collect(),
    };
    let spacing = 360.0 / n.max(1) as f64;
    (0..n)
        .filter(|i| {
            let d = (*i as f64 * spacing - want).rem_euclid(360.0);
            d.min(360.0 - d) <= spacing / 2.0 + 1e-6
        })
        .collect()
}

/// Whether reaching the target means going through it (a doorway on the way).
pub(super) fn passes_through(g: &v1::SubGoal) -> bool {
    use v1::CompletionType as C;
    matches!(
        v1::CompletionType::try_from(g.completion),
        Ok(C::RoomEnter | C::RoomExit | C::PortalTraverse)
    )
}

/// The floor point under the most prominent detection of `phrase` in `view`
/// (score times the square root of its area), when perception sees it and the floor
/// under it is open; with `opening` (a doorway to go through), also when its box
/// reaches the body's feet ([`crate::ground::point_in_opening`]); otherwise why not
/// (the caller keeps its floor point).
async fn aim_at(
    ports: &mut Ports<'_>,
    view: &v1::Image,
    mask: &v1::Mask,
    phrase: &str,
    opening: bool,
) -> Result<(v1::Point2, f32), String> {
    let Some(perception) = ports.perception.as_deref_mut() else {
        return Err("no perception service".into());
    };
    let r = perception
        .detect(v1::DetectRequest {
            images: vec![view.clone()],
            phrases: vec![phrase.to_string()],
            backend: String::new(),
            min_score: 0.3,
        })
        .await
        .map_err(|s| format!("detect failed: {}", s.message()))?;
    let area = |b: &v1::BoxPx| {
        ((b.x_max - b.x_min).max(0.0) * (b.y_max - b.y_min).max(0.0))
            / (view.width.max(1) * view.height.max(1)) as f32
    };
    let best = r
        .results
        .first()
        .into_iter()
        .flat_map(|res| res.detections.iter())
        .filter_map(|d| d.r#box.as_ref().map(|b| (d.score * area(b).sqrt(), b)))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .ok_or_else(|| "not detected in the chosen view".to_string())?;
    let params = crate::ground::GroundParams::default();
    let point = crate::ground::point_under_box(mask, best.1, &params).or_else(|| {
        opening
            .then(|| crate::ground::point_in_opening(best.1, view.width, view.height, &params))
            .flatten()
    });
    match point {
        Some(Grounding::Floor { x_px, y_px }) => Ok((v1::Point2 { x_px, y_px }, best.0)),
        _ => Err(format!(
            "detected at x {:.0}-{:.0}, y {:.0}-{:.0}, but the floor under it does not reach out from the body",
            best.1.x_min, best.1.x_max, best.1.y_min, best.1.y_max
        )),
    }
}

/// The perception ranking a failed RankViews falls back on: views with free floor
/// ahead, the farthest-reaching first, then the rest in order.
pub(super) fn rank_by_floor(grounded: &[Grounding], views: usize) -> Vec<v1::RankedView> {
    let reach = |i: usize| match grounded.get(i) {
        Some(Grounding::Floor { y_px, .. }) => Some(*y_px),
        _ => None,
    };
    let mut order: Vec<usize> = (0..views).collect();
    order.sort_by(|a, b| match (reach(*a), reach(*b)) {
        (Some(x), Some(y)) => x.total_cmp(&y),
        (Some(_), None) => std::cmp::Ordering::Less,
        (None, Some(_)) => std::cmp::Ordering::Greater,
        (None, None) => a.cmp(b),
    });
    order
        .into_iter()
        .enumerate()
        .map(|(rank, i)| v1::RankedView {
            view_index: i as u32,
            score: 1.0 - rank as f32 / views.max(1) as f32,
            reason: "fallback: ranked by free floor ahead (the backbone's ranking failed)".into(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toward(direction: v1::Direction) -> v1::SubGoal {
        v1::SubGoal {
            direction: direction as i32,
            ..Default::default()
        }
    }

    #[test]
    fn a_direction_word_keeps_the_views_it_points_to() {
        use v1::Direction as D;
        // Six views 60 degrees apart, counter-clockwise: left (90) lies between 60 and
        // 120, right (270) between 240 and 300, slight left (30) between 0 and 60.
        assert_eq!(direction_views(&toward(D::Left), 6), vec![1, 2]);
        assert_eq!(direction_views(&toward(D::Right), 6), vec![4, 5]);
        assert_eq!(direction_views(&toward(D::SlightLeft), 6), vec![0, 1]);
        assert_eq!(direction_views(&toward(D::SlightRight), 6), vec![0, 5]);
        assert_eq!(direction_views(&toward(D::Forward), 6), vec![0]);
        assert_eq!(direction_views(&toward(D::Back), 6), vec![3]);
        assert_eq!(
            direction_views(&toward(D::None), 6),
            (0..6).collect::<Vec<_>>()
        );
        // Eight views 45 degrees apart: left is exactly view 2.
        assert_eq!(direction_views(&toward(D::Left), 8), vec![2]);
    }
}
