//! Association, coarse to fine: (1) global-descriptor retrieval with cyclic view
//! alignment over every candidate, (2) ORB matching with a ratio test and
//! geometric verification of the six aligned view pairs (planar-motion essential
//! matrix or pure yaw rotation, see `features`) for the best few candidates and
//! shifts, (3) a semantic check when both sides carry a signature. The decision
//! rule and its thresholds are in [`Thresholds`]; their defaults come from
//! `calibrate` on train scenes (see `evaluation.rs`).

use crate::PlaceError;
use crate::descriptor::dot;
use crate::features::{Intrinsics, match_ratio, planar_motion, yaw_rotation};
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
    /// Same needs at least this many verified inliers over the six aligned pairs...
    pub same_min_inliers: u32,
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
    /// Epipolar (Sampson) distance bound of the planar-motion fit, working pixels.
    pub planar_threshold_px: f64,
    /// Pairs whose fitted yaw differs from the best pair's by more than this do not
    /// count.
    pub yaw_tolerance_deg: f32,
    /// Horizontal field of view of the camera (the body's), degrees.
    pub hfov_deg: f64,
}

impl Default for Thresholds {
    fn default() -> Self {
        // Calibrated on 600 TRAIN pairs (seed 2026): `cargo run --release -p navi-place
        // --example place_eval -- calibrate 600 2026`. The F1-best Same rule there is
        // inliers >= 60 (F1 0.923; retrieval adds nothing above 0.0..0.4, 0.3 is kept
        // as a floor for many-candidate retrieval). The Ambiguous band starts above
        // the neighbour negatives' 95th percentile of inliers (44) and the negatives'
        // 99th percentile of retrieval (0.85, rounded down).
        Thresholds {
            verify_top_k: 4,
            verify_shifts: 2,
            shift_margin: 0.02,
            verify_min_retrieval: 0.2,
            same_min_inliers: 60,
            same_min_retrieval: 0.3,
            runner_up_ratio: 0.8,
            ambiguous_min_inliers: 45,
            ambiguous_min_retrieval: 0.8,
            semantic_min_agreement: 0.25,
            match_ratio: 0.8,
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
    /// Verified inliers summed over the six aligned pairs (0 when not verified).
    pub inliers: u32,
    pub verified: bool,
    /// Per aligned view pair, when verified.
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

/// What geometric verification found for one aligned view pair.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PairCheck {
    pub matches: u32,
    pub inliers: u32,
    /// Relative yaw of the planar-motion fit, degrees.
    pub yaw_deg: f32,
}

/// Planar-motion verification of the six view pairs aligned by `shift`.
pub fn aligned_pairs(visit: &Visit, anchor: &Visit, shift: i32, t: &Thresholds) -> Vec<PairCheck> {
    let n = Scan::VIEWS;
    let intr = |v: &Visit| {
        Intrinsics::estimate(
            v.views.iter().flat_map(|w| w.local.points.iter().copied()),
            t.hfov_deg,
        )
    };
    let (Some(ka), Some(kb)) = (intr(visit), intr(anchor)) else {
        return Vec::new();
    };
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let a = &visit.views[i].local;
        let b = &anchor.views[(i + shift.rem_euclid(n as i32) as usize) % n].local;
        let m = match_ratio(
            &a.descriptors,
            &b.descriptors,
            t.match_ratio,
            t.match_max_hamming,
        );
        let planar = planar_motion(
            &a.points,
            &b.points,
            &m,
            &ka,
            &kb,
            t.planar_threshold_px,
            200,
        );
        let rotation = yaw_rotation(&a.points, &b.points, &m, &ka, &kb, t.planar_threshold_px);
        // Whichever explains more: translation (planar motion) or none (rotation).
        let fit = match (planar, rotation) {
            (Some(p), Some(r)) => Some(if r.inliers > p.inliers { r } else { p }),
            (p, r) => p.or(r),
        };
        out.push(PairCheck {
            matches: m.len() as u32,
            inliers: fit.map_or(0, |f| f.inliers as u32),
            yaw_deg: fit.map_or(0.0, |f| f.yaw_rad.to_degrees() as f32),
        });
    }
    out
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
        let scores = shift_scores(visit, &candidates[i].1);
        let mut best: Option<(u32, i32, Vec<PairCheck>)> = None;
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
            let pairs = aligned_pairs(visit, &candidates[i].1, k as i32, t);
            let inl = consistent_inliers(&pairs, t);
            if best.as_ref().is_none_or(|b| inl > b.0) {
                best = Some((inl, k as i32, pairs));
            }
        }
        if let Some((inl, k, pairs)) = best {
            evidence[i].inliers = inl;
            evidence[i].view_shift = k;
            evidence[i].pairs = pairs;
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
        c.verified && c.inliers >= t.same_min_inliers && c.retrieval_score >= t.same_min_retrieval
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
