//! MatchView: which keyframe of an edge the current view matches, how well, and
//! where the keyframe's tracked point lies in the current image (via a USAC
//! homography). "No reliable correspondence" is an explicit answer.

use crate::PlaceError;
use crate::features::{self, OrbParams, homography, match_ratio};
use navi_domain::RgbImage;

/// MatchView settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MatchViewParams {
    pub max_keypoints: usize,
    pub min_inliers: u32,
    /// Inliers / tentative matches below this are unreliable.
    pub min_inlier_ratio: f32,
    pub homography_threshold_px: f64,
    pub match_ratio: f32,
    pub match_max_hamming: u32,
}

impl Default for MatchViewParams {
    fn default() -> Self {
        MatchViewParams {
            max_keypoints: 500,
            min_inliers: 15,
            min_inlier_ratio: 0.25,
            homography_threshold_px: 3.0,
            match_ratio: 0.8,
            match_max_hamming: 64,
        }
    }
}

/// A keyframe of an edge, decoded.
pub struct KeyframeInput {
    pub index: u32,
    pub image: RgbImage,
    /// Original-image pixels.
    pub target_point: Option<[f32; 2]>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum MatchViewOutcome {
    Matched {
        keyframe_index: u32,
        /// Inlier ratio times a saturating inlier-count term, 0..1.
        quality: f32,
        inliers: u32,
        /// The keyframe's target in current-image pixels (None when the keyframe had
        /// no target).
        target_point: Option<[f32; 2]>,
    },
    NoCorrespondence {
        reason: String,
    },
}

/// Matches `current` against `keyframes` (blocking).
pub fn match_view(
    current: &RgbImage,
    keyframes: &[KeyframeInput],
    p: &MatchViewParams,
) -> Result<MatchViewOutcome, PlaceError> {
    let orb = OrbParams {
        max_keypoints: p.max_keypoints,
        ..OrbParams::default()
    };
    let cur_work = features::work_image(current, crate::visit::WORK_MAX_SIDE_PX)?;
    let cur = features::orb(&cur_work.gray, &orb)?;
    if cur.points.len() < 8 {
        return Ok(MatchViewOutcome::NoCorrespondence {
            reason: format!("current view has only {} keypoints", cur.points.len()),
        });
    }
    // (inliers, ratio, keyframe position, fit, scale of keyframe)
    let mut best: Option<(u32, f32, usize, features::HomographyFit, f32)> = None;
    for (k, kf) in keyframes.iter().enumerate() {
        let work = features::work_image(&kf.image, crate::visit::WORK_MAX_SIDE_PX)?;
        let f = features::orb(&work.gray, &orb)?;
        let m = match_ratio(
            &f.descriptors,
            &cur.descriptors,
            p.match_ratio,
            p.match_max_hamming,
        );
        let Some(fit) = homography(&f.points, &cur.points, &m, p.homography_threshold_px)? else {
            continue;
        };
        if !fit.is_plausible() {
            continue;
        }
        let inl = fit.inliers as u32;
        let ratio = fit.inliers as f32 / m.len().max(1) as f32;
        if best.as_ref().is_none_or(|b| inl > b.0) {
            best = Some((inl, ratio, k, fit, work.scale));
        }
    }
    let Some((inliers, ratio, k, fit, kf_scale)) = best else {
        return Ok(MatchViewOutcome::NoCorrespondence {
            reason: "no keyframe yields a plausible homography".into(),
        });
    };
    if inliers < p.min_inliers || ratio < p.min_inlier_ratio {
        return Ok(MatchViewOutcome::NoCorrespondence {
            reason: format!(
                "best keyframe has {inliers} inliers (ratio {ratio:.2}); need {} and {:.2}",
                p.min_inliers, p.min_inlier_ratio
            ),
        });
    }
    let kf = &keyframes[k];
    let target_point = match kf.target_point {
        None => None,
        Some(t) => {
            let mapped = fit
                .map([t[0] * kf_scale, t[1] * kf_scale])
                .map(|q| [q[0] / cur_work.scale, q[1] / cur_work.scale]);
            match mapped {
                Some(q)
                    if q[0] >= 0.0
                        && q[1] >= 0.0
                        && q[0] < current.width as f32
                        && q[1] < current.height as f32 =>
                {
                    Some(q)
                }
                _ => {
                    return Ok(MatchViewOutcome::NoCorrespondence {
                        reason: "the keyframe's target maps outside the current view".into(),
                    });
                }
            }
        }
    };
    let quality = ratio * (inliers as f32 / (inliers as f32 + 30.0)) * 2.0;
    Ok(MatchViewOutcome::Matched {
        keyframe_index: kf.index,
        quality: quality.clamp(0.0, 1.0),
        inliers,
        target_point,
    })
}
