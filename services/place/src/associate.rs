//! Association, coarse to fine: (1) global-descriptor retrieval with cyclic view
//! alignment over every candidate, (2) ORB matching with a ratio test and
//! geometric verification of the six aligned view pairs for the best few candidates
//! and shifts: per pair (planar-motion essential matrix or pure yaw rotation, see
//! `features`) to pick the shift, then jointly: one floor-plane motion for the whole
//! scan, fitted to the aligned pairs and to each visit view's second-most overlapping
//! anchor view, with positive depth, (3) a semantic check when both sides carry a
//! signature. Same needs enough jointly verified inliers spread over enough views.
//! The decision rule and its thresholds are in [`Thresholds`]; their defaults come
//! from `calibrate` on train scenes (`navi_eval::place`, crates/navi-eval/src/place.rs).

use crate::PlaceError;
use crate::descriptor::dot;
use crate::features::{
    Intrinsics, JointFit, Match, PairMatches, joint_planar, match_ratio, planar_motion,
    yaw_rotation,
};
use crate::visit::{Semantics, Visit};
use navi_domain::{AnchorId, Association, Scan};

/// Decision thresholds and matcher settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Thresholds {
    /// Candidates (best by retrieval) that get geometric verification.
    pub verify_top_k: usize,
    /// Cyclic shifts (best by retrieval) verified per candidate.
    pub verify_shifts: usize,
    /// Shifts scoring within this margin of the best one are verified too.
    pub shift_margin: f32,
    /// Candidates below this retrieval score are not verified (they cannot be Same).
    pub verify_min_retrieval: f32,
    /// Same needs at least this many jointly verified inliers (one motion for the
    /// whole scan, see [`joint_verification`])...
    pub same_min_inliers: u32,
    /// ... in at least this many of the six visit views ...
    pub same_min_views: u32,
    /// ... a view counting when it has at least this many of them ...
    pub view_min_inliers: u32,
    /// ... and at least this retrieval score.
    pub same_min_retrieval: f32,
    /// A second candidate with this fraction of the best one's inliers makes the
    /// decision Ambiguous.
    pub runner_up_ratio: f32,
    /// Without a Same, a candidate with more inliers than this, or a retrieval score
    /// of at least `ambiguous_min_retrieval`, makes the decision Ambiguous, not New.
    pub ambiguous_min_inliers: u32,
    pub ambiguous_min_retrieval: f32,
    /// Semantic agreement (0..1) below which a Same is vetoed (signatures on both).
    pub semantic_min_agreement: f32,
    /// Lowe ratio and Hamming bound of ORB matching.
    pub match_ratio: f32,
    pub match_max_hamming: u32,
    /// Epipolar (Sampson) distance bound of the planar-motion fits, working pixels.
    pub planar_threshold_px: f64,
    /// Per-pair fits whose yaw differs from the best pair's by more than this do not
    /// count when the shift is chosen.
    pub yaw_tolerance_deg: f32,
    /// Horizontal field of view of the camera (the body's), degrees.
    pub hfov_deg: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        // Calibrated on TRAIN pairs only: `cargo run --release -p navi-place --example
        // place_eval -- calibrate 2400 2026` (1200 pairs of the train scenes of
        // benchmark seed 2026 and 1200 of seed 2027). The F1-best Same rule there
        // (F1 0.929) is: at least 46 jointly verified inliers, at least 4 views with 3
        // or more of them, retrieval at least 0.45 (3 of the 1200 train revisits
        // score below). The Ambiguous band starts above the neighbour negatives' 95th
        // percentile of inliers (30) and at the negatives' 99th percentile of
        // retrieval (0.82, rounded down).
        Thresholds {
            verify_top_k: 4,
            verify_shifts: 2,
            shift_margin: 0.02,
            verify_min_retrieval: 0.2,
            same_min_inliers: 46,
            same_min_views: 4,
            view_min_inliers: 3,
            same_min_retrieval: 0.45,
            runner_up_ratio: 0.8,
            ambiguous_min_inliers: 31,
            ambiguous_min_retrieval: 0.8,
            semantic_min_agreement: 0.25,
            match_ratio: 0.85,
            match_max_hamming: 64,
            planar_threshold_px: 1.5,
            yaw_tolerance_deg: 180.0,
            hfov_deg: 90.0,
        }
    }
}

/// Evidence about one candidate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CandidateEvidence {
    pub anchor: AnchorId,
    /// Mean cosine of the aligned views' global descriptors at the best shift.
    pub retrieval_score: f32,
    /// The visit's view i matches the anchor's view (i + view_shift) mod 6.
    pub view_shift: i32,
    /// Jointly verified inliers (one motion for the whole scan; 0 when not verified).
    pub inliers: u32,
    /// Visit views with at least `view_min_inliers` of them.
    pub views: u32,
    pub verified: bool,
    /// Per visit view, when verified.
    pub pairs: Vec<PairCheck>,
    /// 0..1 when both signatures exist, -1 when the check was not possible.
    pub semantic_agreement: f32,
}

pub const SEMANTICS_NOT_CHECKED: f32 = -1.0;

/// Mean cosine of the six view pairs under every cyclic shift k (the visit's view i
/// against the anchor's view (i + k) mod 6).
pub fn shift_scores(visit: &Visit, anchor: &Visit) -> [f32; 6] {
    let n = Scan::VIEWS;
    let mut out = [0f32; 6];
    for (k, o) in out.iter_mut().enumerate() {
        *o = (0..n)
            .map(|i| dot(&visit.views[i].global, &anchor.views[(i + k) % n].global))
            .sum::<f32>()
            / n as f32;
    }
    out
}

/// Shifts ordered by retrieval score, best first (ties: smaller shift first).
fn ranked_shifts(scores: &[f32; 6]) -> [usize; 6] {
    let mut idx = [0, 1, 2, 3, 4, 5];
    idx.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    idx
}

/// Best cyclic alignment of two visits' global descriptors: (score, shift).
pub fn cyclic_alignment(visit: &Visit, anchor: &Visit) -> (f32, i32) {
    let s = shift_scores(visit, anchor);
    let k = ranked_shifts(&s)[0];
    (s[k], k as i32)
}

/// What geometric verification found for one visit view.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PairCheck {
    /// Tentative matches with the aligned anchor view.
    pub matches: u32,
    /// Inliers of the pair's own motion (planar or pure rotation).
    pub inliers: u32,
    /// Relative yaw of that fit, degrees.
    pub yaw_deg: f32,
    /// Inliers of the scan's one motion in this view (aligned anchor view and its
    /// neighbour together); 0 until [`joint_verification`].
    pub joint_inliers: u32,
}

/// The six aligned view pairs under one shift: per-pair checks, and what the joint
/// fit needs (tentative matches, per-pair motion hypotheses, intrinsics).
pub struct ShiftCheck {
    pub shift: usize,
    pub pairs: Vec<PairCheck>,
    matches: Vec<PairMatches>,
    yaws: Vec<f64>,
    dirs: Vec<f64>,
    intrinsics: Option<(Intrinsics, Intrinsics)>,
}

/// How the yaw and the translation direction seen by a view pair turn with the view
/// index, in the fit's conventions (the visit's camera first, the anchor's second):
/// pair (visit view i, anchor view i + shift + delta) sees the scan's motion with
/// its yaw turned by `delta` steps and its direction by `i + delta` steps.
const YAW_STEP_SIGN: f64 = 1.0;
const DIR_STEP_SIGN: f64 = -1.0;
/// Per-pair fits with at least this many inliers propose joint hypotheses.
const HYPOTHESIS_MIN_INLIERS: usize = 8;
/// Relative inverse depth (|t| / depth) below which a joint inlier counts as behind
/// a camera; the small tolerance keeps the points of a pure rotation (zero depth
/// signal) and measurement noise.
const MIN_INVERSE_DEPTH: f64 = -0.02;

fn pair_offsets(i: usize, delta: i32) -> (f64, f64) {
    let step = (360.0 / Scan::VIEWS as f64).to_radians();
    (
        YAW_STEP_SIGN * delta as f64 * step,
        DIR_STEP_SIGN * (i as f64 + delta as f64) * step,
    )
}

fn scan_intrinsics(v: &Visit, t: &Thresholds) -> Option<Intrinsics> {
    Intrinsics::estimate(
        v.views.iter().flat_map(|w| w.local.points.iter().copied()),
        t.hfov_deg,
    )
}

/// Tentative matches between the visit's and one anchor's views, computed once per
/// view pair (shifts and the neighbouring-view pairs of the joint fit share them).
pub struct MatchCache<'a> {
    visit: &'a Visit,
    anchor: &'a Visit,
    pairs: Vec<Option<Vec<Match>>>,
}

impl<'a> MatchCache<'a> {
    pub fn new(visit: &'a Visit, anchor: &'a Visit) -> Self {
        MatchCache {
            visit,
            anchor,
            pairs: vec![None; visit.views.len() * anchor.views.len()],
        }
    }

    fn get(&mut self, i: usize, j: usize, t: &Thresholds) -> &[Match] {
        let slot = &mut self.pairs[i * self.anchor.views.len() + j];
        slot.get_or_insert_with(|| {
            match_ratio(
                &self.visit.views[i].local.descriptors,
                &self.anchor.views[j].local.descriptors,
                t.match_ratio,
                t.match_max_hamming,
            )
        })
    }
}

/// Per-pair verification of the six view pairs aligned by `shift`.
pub fn aligned_pairs(cache: &mut MatchCache<'_>, shift: i32, t: &Thresholds) -> ShiftCheck {
    let (visit, anchor) = (cache.visit, cache.anchor);
    let n = Scan::VIEWS;
    let k = shift.rem_euclid(n as i32) as usize;
    let mut out = ShiftCheck {
        shift: k,
        pairs: Vec::new(),
        matches: Vec::new(),
        yaws: Vec::new(),
        dirs: Vec::new(),
        intrinsics: None,
    };
    let (Some(ka), Some(kb)) = (scan_intrinsics(visit, t), scan_intrinsics(anchor, t)) else {
        return out;
    };
    out.intrinsics = Some((ka, kb));
    for i in 0..n {
        let a = &visit.views[i].local;
        let b = &anchor.views[(i + k) % n].local;
        let m = cache.get(i, (i + k) % n, t);
        let planar = planar_motion(
            &a.points,
            &b.points,
            m,
            &ka,
            &kb,
            t.planar_threshold_px,
            200,
        );
        let rotation = yaw_rotation(&a.points, &b.points, m, &ka, &kb, t.planar_threshold_px);
        let (yaw_off, dir_off) = pair_offsets(i, 0);
        for f in planar.iter().chain(rotation.iter()) {
            if f.inliers >= HYPOTHESIS_MIN_INLIERS {
                out.yaws.push(f.yaw_rad - yaw_off);
                if let Some(d) = f.dir_rad {
                    out.dirs.push(d - dir_off);
                }
            }
        }
        // Whichever explains more: translation (planar motion) or none (rotation).
        let fit = match (planar, rotation) {
            (Some(p), Some(r)) => Some(if r.inliers > p.inliers { r } else { p }),
            (p, r) => p.or(r),
        };
        let mut pm = PairMatches::new(&a.points, &b.points, m, &ka, &kb);
        (pm.yaw_offset, pm.dir_offset) = (yaw_off, dir_off);
        out.matches.push(pm);
        out.pairs.push(PairCheck {
            matches: m.len() as u32,
            inliers: fit.map_or(0, |f| f.inliers as u32),
            yaw_deg: fit.map_or(0.0, |f| f.yaw_rad.to_degrees() as f32),
            joint_inliers: 0,
        });
    }
    out
}

/// Joint verification of a shift: one floor-plane motion (yaw, translation
/// direction) for all six aligned pairs, with every inlier in front of both cameras;
/// then, since the residual yaw leaves part of each visit view in the neighbouring
/// anchor view, that view is matched too and the motion refitted on all twelve
/// pairs. Fills `joint_inliers` per visit view and returns the fit.
pub fn joint_verification(
    cache: &mut MatchCache<'_>,
    check: &mut ShiftCheck,
    t: &Thresholds,
) -> Option<JointFit> {
    let n = Scan::VIEWS;
    let (visit, anchor) = (cache.visit, cache.anchor);
    let (ka, kb) = check.intrinsics?;
    let thr = t.planar_threshold_px / ka.f_px.max(1.0);
    let first = joint_planar(
        &check.matches,
        &check.yaws,
        &check.dirs,
        thr,
        MIN_INVERSE_DEPTH,
    )?;
    let delta: i32 = if YAW_STEP_SIGN * first.yaw_rad > 0.0 {
        -1
    } else {
        1
    };
    let mut all = check.matches.clone();
    for i in 0..n {
        let j = (i as i32 + check.shift as i32 + delta).rem_euclid(n as i32) as usize;
        let m = cache.get(i, j, t);
        let mut pm = PairMatches::new(
            &visit.views[i].local.points,
            &anchor.views[j].local.points,
            m,
            &ka,
            &kb,
        );
        (pm.yaw_offset, pm.dir_offset) = pair_offsets(i, delta);
        all.push(pm);
    }
    let joint = joint_planar(
        &all,
        &[first.yaw_rad],
        &[first.dir_rad],
        thr,
        MIN_INVERSE_DEPTH,
    )
    .unwrap_or(first);
    for (p, c) in check.pairs.iter_mut().zip(&joint.per_pair) {
        p.joint_inliers = *c;
    }
    for (p, c) in check.pairs.iter_mut().zip(joint.per_pair.iter().skip(n)) {
        p.joint_inliers += *c;
    }
    Some(joint)
}

/// Inliers of the pairs that agree on one relative yaw: the six views of a scan turn
/// together, so a true revisit gives the same yaw in every pair, while chance fits
/// scatter. The reference yaw is that of the pair with most inliers; pairs within
/// `yaw_tolerance_deg` of it (and within +-40 degrees, the most a best shift can
/// leave) count.
pub fn consistent_inliers(pairs: &[PairCheck], t: &Thresholds) -> u32 {
    let Some(best) = pairs
        .iter()
        .filter(|p| p.yaw_deg.abs() <= 90.0)
        .max_by_key(|p| p.inliers)
    else {
        return 0;
    };
    pairs
        .iter()
        .filter(|p| (p.yaw_deg - best.yaw_deg).abs() <= t.yaw_tolerance_deg)
        .map(|p| p.inliers)
        .sum()
}

/// Agreement of two semantic signatures in 0..1, or None when either is missing.
pub fn semantic_agreement(a: Option<&Semantics>, b: Option<&Semantics>) -> Option<f32> {
    let (a, b) = (a?, b?);
    let mut terms = Vec::new();
    if !a.room_type.is_empty() && !b.room_type.is_empty() {
        let same = a.room_type == b.room_type;
        let conf = a.room_confidence.min(b.room_confidence);
        // A confident disagreement counts fully; an unsure one only partly.
        terms.push(if same { 1.0 } else { 1.0 - conf });
    }
    if !a.objects.is_empty() && !b.objects.is_empty() {
        let inter = a.objects.iter().filter(|o| b.objects.contains(o)).count();
        let union = a.objects.len() + b.objects.len() - inter;
        terms.push(inter as f32 / union.max(1) as f32);
    }
    if terms.is_empty() {
        return None;
    }
    Some(terms.iter().sum::<f32>() / terms.len() as f32)
}

/// The outcome of Associate: the decision and the evidence per candidate (sorted,
/// strongest first).
#[derive(Debug, Clone, PartialEq)]
pub struct AssociateOutcome {
    pub association: Association,
    pub evidence: Vec<CandidateEvidence>,
}

/// Associates `visit` with `candidates` (blocking CPU work).
pub fn associate(
    visit: &Visit,
    candidates: &[(AnchorId, Visit)],
    t: &Thresholds,
) -> Result<AssociateOutcome, PlaceError> {
    let mut evidence: Vec<CandidateEvidence> = candidates
        .iter()
        .map(|(id, anchor)| {
            let (score, shift) = cyclic_alignment(visit, anchor);
            CandidateEvidence {
                anchor: id.clone(),
                retrieval_score: score,
                view_shift: shift,
                inliers: 0,
                views: 0,
                verified: false,
                pairs: Vec::new(),
                semantic_agreement: semantic_agreement(
                    visit.semantics.as_ref(),
                    anchor.semantics.as_ref(),
                )
                .unwrap_or(SEMANTICS_NOT_CHECKED),
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..evidence.len()).collect();
    order.sort_by(|&a, &b| {
        evidence[b]
            .retrieval_score
            .total_cmp(&evidence[a].retrieval_score)
            .then(a.cmp(&b))
    });
    for &i in order.iter().take(t.verify_top_k) {
        if evidence[i].retrieval_score < t.verify_min_retrieval {
            continue;
        }
        // The global descriptors pick the shift only coarsely (a scan may start at
        // any yaw, so neighbouring shifts can score alike): verify the best few and
        // keep the geometrically strongest.
        let anchor = &candidates[i].1;
        let mut cache = MatchCache::new(visit, anchor);
        let scores = shift_scores(visit, anchor);
        let mut best: Option<(u32, ShiftCheck)> = None;
        let ranked = ranked_shifts(&scores);
        let top = scores[ranked[0]];
        // At least `verify_shifts`, plus any other shift the descriptors cannot tell
        // from the best one (a weak global descriptor must not pick the shift alone).
        let verify = ranked
            .iter()
            .enumerate()
            .take_while(|&(r, &k)| r < t.verify_shifts.max(1) || scores[k] >= top - t.shift_margin)
            .map(|(_, &k)| k);
        for k in verify {
            let check = aligned_pairs(&mut cache, k as i32, t);
            let inl = consistent_inliers(&check.pairs, t);
            if best.as_ref().is_none_or(|b| inl > b.0) {
                best = Some((inl, check));
            }
        }
        // The joint fit (the evidence the decision uses) only for the chosen shift.
        if let Some((_, mut check)) = best {
            if joint_verification(&mut cache, &mut check, t).is_some() {
                evidence[i].inliers = check.pairs.iter().map(|p| p.joint_inliers).sum();
                evidence[i].views = check
                    .pairs
                    .iter()
                    .filter(|p| p.joint_inliers >= t.view_min_inliers)
                    .count() as u32;
            }
            evidence[i].view_shift = check.shift as i32;
            evidence[i].pairs = check.pairs;
        }
        evidence[i].verified = true;
    }
    evidence.sort_by(|a, b| {
        b.inliers
            .cmp(&a.inliers)
            .then(b.retrieval_score.total_cmp(&a.retrieval_score))
            .then(a.anchor.cmp(&b.anchor))
    });
    let association = decide(&evidence, t);
    Ok(AssociateOutcome {
        association,
        evidence,
    })
}

fn vetoed(c: &CandidateEvidence, t: &Thresholds) -> bool {
    c.semantic_agreement != SEMANTICS_NOT_CHECKED && c.semantic_agreement < t.semantic_min_agreement
}

/// The decision rule over evidence sorted strongest first.
pub fn decide(evidence: &[CandidateEvidence], t: &Thresholds) -> Association {
    let same_ok = |c: &CandidateEvidence| {
        c.verified
            && c.inliers >= t.same_min_inliers
            && c.views >= t.same_min_views
            && c.retrieval_score >= t.same_min_retrieval
    };
    if let Some(best) = evidence.first().filter(|b| same_ok(b) && !vetoed(b, t)) {
        let rivals: Vec<&CandidateEvidence> = evidence[1..]
            .iter()
            .filter(|c| same_ok(c) && c.inliers as f32 >= t.runner_up_ratio * best.inliers as f32)
            .collect();
        if rivals.is_empty() {
            return Association::Same {
                anchor: best.anchor.clone(),
                view_shift: best.view_shift,
            };
        }
        let mut ids = vec![best.anchor.clone()];
        ids.extend(rivals.iter().map(|c| c.anchor.clone()));
        return Association::Ambiguous { candidates: ids };
    }
    let weak: Vec<AnchorId> = evidence
        .iter()
        .filter(|c| {
            c.inliers >= t.ambiguous_min_inliers || c.retrieval_score >= t.ambiguous_min_retrieval
        })
        .take(5)
        .map(|c| c.anchor.clone())
        .collect();
    if weak.is_empty() {
        Association::New
    } else {
        Association::Ambiguous { candidates: weak }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(id: &str, r: f32, inl: u32, sem: f32) -> CandidateEvidence {
        CandidateEvidence {
            anchor: AnchorId(id.into()),
            retrieval_score: r,
            view_shift: 2,
            inliers: inl,
            views: 6,
            verified: true,
            pairs: Vec::new(),
            semantic_agreement: sem,
        }
    }

    #[test]
    fn decision_table() {
        let t = Thresholds::default();
        let hi = t.same_min_inliers + 40;
        let lo = t.ambiguous_min_inliers.saturating_sub(1);
        let n = SEMANTICS_NOT_CHECKED;
        let cases: Vec<(Vec<CandidateEvidence>, &str)> = vec![
            (vec![ev("a", 0.9, hi, n)], "same:a"),
            (
                vec![ev("a", 0.9, hi, n), ev("b", 0.9, hi - 5, n)],
                "ambiguous",
            ),
            (vec![ev("a", 0.9, hi, n), ev("b", 0.5, lo, n)], "same:a"),
            (vec![ev("a", 0.1, lo, n)], "new"),
            (vec![ev("a", 0.9, hi, 0.0)], "ambiguous"),
            (vec![ev("a", 0.9, hi, 1.0)], "same:a"),
            // Enough inliers, but in too few views: not Same (Ambiguous here).
            (
                vec![CandidateEvidence {
                    views: t.same_min_views.saturating_sub(1),
                    ..ev("a", 0.9, hi, n)
                }],
                "ambiguous",
            ),
            (
                vec![ev("a", 0.3, t.ambiguous_min_inliers + 1, n)],
                "ambiguous",
            ),
            (vec![], "new"),
        ];
        for (evidence, want) in cases {
            let got = match decide(&evidence, &t) {
                Association::Same { anchor, .. } => format!("same:{anchor}"),
                Association::New => "new".into(),
                Association::Ambiguous { .. } => "ambiguous".into(),
            };
            assert_eq!(got, want, "{evidence:?}");
        }
    }

    #[test]
    fn semantic_agreement_table() {
        let s = |room: &str, conf: f32, objs: &[&str]| Semantics {
            room_type: room.into(),
            room_confidence: conf,
            objects: objs.iter().map(|o| o.to_string()).collect(),
        };
        let kitchen = s("kitchen", 0.9, &["sink", "stove"]);
        assert_eq!(semantic_agreement(Some(&kitchen), None), None);
        assert_eq!(
            semantic_agreement(Some(&kitchen), Some(&kitchen)),
            Some(1.0)
        );
        let bedroom = s("bedroom", 0.9, &["bed"]);
        let a = semantic_agreement(Some(&kitchen), Some(&bedroom)).expect("both");
        assert!(a < 0.1, "{a}");
    }
}
