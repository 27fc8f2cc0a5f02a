//! Local features: ORB keypoints and binary descriptors (OpenCV), brute-force Hamming
//! matching with a ratio test (plain Rust, on the wire representation), and geometric
//! verification (OpenCV USAC).
//!
//! Estimator choice (see shared/design/TOOLCHAIN.md: plain RANSAC in OpenCV 4.6 was
//! visibly imprecise, the USAC variants exact), every one deterministic, so that the
//! same descriptors always give the same inliers and hence the same decision whether
//! they came from the cache or were recomputed:
//! - Visit against anchor: the scans come from the same level camera at the same
//!   height, so the relative pose is a yaw plus a translation in the floor plane.
//!   [`planar_motion`] fits that 3-degree-of-freedom essential matrix (own 3-point
//!   linear solver, fixed-seed RANSAC, least-squares refit), and [`yaw_rotation`] the
//!   1-degree-of-freedom pure rotation that the planar model cannot represent (a
//!   re-scan on the very spot). A general fundamental matrix (USAC, 7 degrees of
//!   freedom) was tried first: it fits 8-10 "inliers" to any 15 random matches, which
//!   drowned the difference between a revisit and a look-alike room.
//! - MatchView (transferring a tracked point into the current image): an OpenCV USAC
//!   homography with a fixed random state, the only model that maps a point (not a
//!   line) between views; keyframes of one edge are close in viewpoint and the tracked
//!   point lies on a dominant surface.
//!
//! Everything here is blocking CPU work.

use crate::PlaceError;
use navi_domain::RgbImage;
use opencv::core::{self, KeyPoint, Mat, MatTraitConst, MatTraitConstManual, Point2f, Vector};
use opencv::prelude::*;
use opencv::{calib3d, features2d, imgproc};

/// Bytes of one ORB descriptor.
pub const ORB_BYTES: usize = 32;

/// A 256-bit ORB descriptor as four words, for fast Hamming distances.
pub type Orb = [u64; 4];

pub fn orb_from_bytes(b: &[u8]) -> Orb {
    let mut out = [0u64; 4];
    for (i, w) in out.iter_mut().enumerate() {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(&b[i * 8..i * 8 + 8]);
        *w = u64::from_le_bytes(bytes);
    }
    out
}

pub fn orb_to_bytes(d: &Orb, out: &mut Vec<u8>) {
    for w in d {
        out.extend_from_slice(&w.to_le_bytes());
    }
}

#[inline]
pub fn hamming(a: &Orb, b: &Orb) -> u32 {
    (a[0] ^ b[0]).count_ones()
        + (a[1] ^ b[1]).count_ones()
        + (a[2] ^ b[2]).count_ones()
        + (a[3] ^ b[3]).count_ones()
}

/// ORB keypoints (working-image pixels) and their descriptors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LocalFeatures {
    pub points: Vec<[f32; 2]>,
    pub descriptors: Vec<Orb>,
}

/// ORB settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbParams {
    pub max_keypoints: usize,
    pub fast_threshold: i32,
    pub levels: i32,
}

impl Default for OrbParams {
    fn default() -> Self {
        // Eight pyramid levels (scale 1.2, a range of 3.6): a revisit up to 1 m away
        // sees nearby surfaces at up to about three times the scale; six levels lost
        // them (train calibration F1 0.928 -> 0.935 with the joint fit).
        OrbParams {
            max_keypoints: 300,
            fast_threshold: 12,
            levels: 8,
        }
    }
}

/// An RGB image scaled so that its longer side is at most `max_side_px`, as a
/// single-channel 8-bit Mat, plus the scale from original to working pixels.
pub struct WorkImage {
    pub gray: Mat,
    pub rgb_small: RgbImage,
    pub scale: f32,
}

pub fn work_image(img: &RgbImage, max_side_px: u32) -> Result<WorkImage, PlaceError> {
    let flat = Mat::from_slice(&img.data)?;
    let rgb = flat.reshape(3, img.height as i32)?;
    let longer = img.width.max(img.height);
    let (rgb_mat, scale) = if longer > max_side_px {
        let scale = max_side_px as f32 / longer as f32;
        let w = ((img.width as f32 * scale).round() as i32).max(1);
        let h = ((img.height as f32 * scale).round() as i32).max(1);
        let mut small = Mat::default();
        imgproc::resize(
            &rgb,
            &mut small,
            core::Size::new(w, h),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        (small, scale)
    } else {
        (rgb.try_clone()?, 1.0)
    };
    let mut gray = Mat::default();
    imgproc::cvt_color_def(&rgb_mat, &mut gray, imgproc::COLOR_RGB2GRAY)?;
    let rgb_small = RgbImage::new(
        rgb_mat.cols() as u32,
        rgb_mat.rows() as u32,
        rgb_mat.data_bytes()?.to_vec(),
    )?;
    Ok(WorkImage {
        gray,
        rgb_small,
        scale,
    })
}

/// Detects ORB keypoints and computes descriptors on a grayscale image.
pub fn orb(gray: &Mat, params: &OrbParams) -> Result<LocalFeatures, PlaceError> {
    let mut detector = features2d::ORB::create(
        params.max_keypoints as i32,
        1.2,
        params.levels,
        15,
        0,
        2,
        features2d::ORB_ScoreType::HARRIS_SCORE,
        15,
        params.fast_threshold,
    )?;
    let mut kps = Vector::<KeyPoint>::new();
    let mut desc = Mat::default();
    detector.detect_and_compute(gray, &core::no_array(), &mut kps, &mut desc, false)?;
    let mut out = LocalFeatures::default();
    if kps.is_empty() || desc.empty() {
        return Ok(out);
    }
    let bytes = desc.data_bytes()?;
    let n = (desc.rows() as usize).min(kps.len());
    if desc.cols() as usize != ORB_BYTES {
        return Err(PlaceError::Internal(format!(
            "orb descriptors have {} bytes",
            desc.cols()
        )));
    }
    for i in 0..n {
        let kp = kps.get(i)?;
        out.points.push([kp.pt().x, kp.pt().y]);
        out.descriptors
            .push(orb_from_bytes(&bytes[i * ORB_BYTES..(i + 1) * ORB_BYTES]));
    }
    Ok(out)
}

/// One tentative correspondence: index into A, index into B.
pub type Match = (usize, usize);

/// For every descriptor of `a`, its nearest neighbour in `b` if it passes Lowe's ratio
/// test (`best < ratio * second`) and `best <= max_distance`; each descriptor of `b`
/// is used at most once (the closer claim wins).
pub fn match_ratio(a: &[Orb], b: &[Orb], ratio: f32, max_distance: u32) -> Vec<Match> {
    let mut claims: Vec<Option<(usize, u32)>> = vec![None; b.len()];
    for (i, da) in a.iter().enumerate() {
        let (mut best, mut second, mut best_j) = (u32::MAX, u32::MAX, usize::MAX);
        for (j, db) in b.iter().enumerate() {
            let d = hamming(da, db);
            if d < best {
                second = best;
                best = d;
                best_j = j;
            } else if d < second {
                second = d;
            }
        }
        if best_j == usize::MAX || best > max_distance {
            continue;
        }
        if second != u32::MAX && best as f32 >= ratio * second as f32 {
            continue;
        }
        match claims[best_j] {
            Some((_, d)) if d <= best => {}
            _ => claims[best_j] = Some((i, best)),
        }
    }
    let mut out: Vec<Match> = claims
        .iter()
        .enumerate()
        .filter_map(|(j, c)| c.map(|(i, _)| (i, j)))
        .collect();
    out.sort_unstable();
    out
}

fn point_vectors(
    pa: &[[f32; 2]],
    pb: &[[f32; 2]],
    matches: &[Match],
) -> (Vector<Point2f>, Vector<Point2f>) {
    let a: Vector<Point2f> = matches
        .iter()
        .map(|&(i, _)| Point2f::new(pa[i][0], pa[i][1]))
        .collect();
    let b: Vector<Point2f> = matches
        .iter()
        .map(|&(_, j)| Point2f::new(pb[j][0], pb[j][1]))
        .collect();
    (a, b)
}

fn usac(threshold_px: f64, max_iterations: i32) -> Result<calib3d::UsacParams, PlaceError> {
    let mut p = calib3d::UsacParams::default()?;
    p.threshold = threshold_px;
    p.confidence = 0.999;
    p.max_iterations = max_iterations;
    p.is_parallel = false;
    // A fixed state: the same input always gives the same model.
    p.random_generator_state = 0x5EED;
    Ok(p)
}

fn count_mask(mask: &Mat) -> Result<usize, PlaceError> {
    if mask.empty() {
        return Ok(0);
    }
    Ok(mask.data_bytes()?.iter().filter(|&&m| m != 0).count())
}

/// A homography mapping points of A onto B, with its inlier count.
pub struct HomographyFit {
    pub h: [[f64; 3]; 3],
    pub inliers: usize,
}

impl HomographyFit {
    /// Maps a point of A into B; None when it lands at infinity.
    pub fn map(&self, p: [f32; 2]) -> Option<[f32; 2]> {
        let h = &self.h;
        let (x, y) = (p[0] as f64, p[1] as f64);
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        if w.abs() < 1e-9 {
            return None;
        }
        let u = (h[0][0] * x + h[0][1] * y + h[0][2]) / w;
        let v = (h[1][0] * x + h[1][1] * y + h[1][2]) / w;
        (u.is_finite() && v.is_finite()).then_some([u as f32, v as f32])
    }

    /// Rejects homographies that flip or collapse the image (a sign of a bad fit).
    pub fn is_plausible(&self) -> bool {
        let h = &self.h;
        let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
        det > 0.1 && det < 10.0 && h[2][0].abs() < 0.01 && h[2][1].abs() < 0.01
    }
}

pub fn homography(
    pa: &[[f32; 2]],
    pb: &[[f32; 2]],
    matches: &[Match],
    threshold_px: f64,
) -> Result<Option<HomographyFit>, PlaceError> {
    if matches.len() < 8 {
        return Ok(None);
    }
    let (a, b) = point_vectors(pa, pb, matches);
    let mut mask = Mat::default();
    let h = match calib3d::find_homography_1(&a, &b, &mut mask, usac(threshold_px, 2000)?) {
        Ok(h) if !h.empty() => h,
        _ => return Ok(None),
    };
    let mut m = [[0.0f64; 3]; 3];
    for (r, row) in m.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = *h.at_2d::<f64>(r as i32, c as i32)?;
        }
    }
    Ok(Some(HomographyFit {
        h: m,
        inliers: count_mask(&mask)?,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hamming_and_byte_round_trip() {
        let bytes: Vec<u8> = (0..32u8).collect();
        let d = orb_from_bytes(&bytes);
        let mut back = Vec::new();
        orb_to_bytes(&d, &mut back);
        assert_eq!(back, bytes);
        assert_eq!(hamming(&d, &d), 0);
        let mut e = d;
        e[2] ^= 0b1011;
        assert_eq!(hamming(&d, &e), 3);
    }

    #[test]
    fn ratio_test_keeps_distinct_and_drops_ambiguous() {
        let a = [[0u64; 4], [u64::MAX, 0, 0, 0]];
        // b0 is a's exact copy; b1 and b2 are equally close to a1 -> ambiguous.
        let b = [[0u64; 4], [u64::MAX, 1, 0, 0], [u64::MAX, 2, 0, 0]];
        let m = match_ratio(&a, &b, 0.8, 64);
        assert_eq!(m, vec![(0, 0)]);
    }
}

/// Pinhole intrinsics of the working frame (square pixels, no skew).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub f_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl Intrinsics {
    /// Intrinsics from the camera's horizontal field of view, with the principal point
    /// at the image centre, the centre estimated from the extent of the keypoints
    /// (ORB leaves the same margin on every side). The wire format carries keypoints
    /// but not the image size, hence the estimate.
    pub fn estimate(points: impl Iterator<Item = [f32; 2]>, hfov_deg: f64) -> Option<Self> {
        let (mut x0, mut x1, mut y0, mut y1) = (f32::MAX, f32::MIN, f32::MAX, f32::MIN);
        let mut n = 0;
        for p in points {
            x0 = x0.min(p[0]);
            x1 = x1.max(p[0]);
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
            n += 1;
        }
        if n < 16 || x1 - x0 < 8.0 || y1 - y0 < 8.0 {
            return None;
        }
        let cx = (x0 + x1) as f64 * 0.5;
        let cy = (y0 + y1) as f64 * 0.5;
        let f = cx / (hfov_deg.to_radians() * 0.5).tan();
        Some(Intrinsics {
            f_px: f,
            cx_px: cx,
            cy_px: cy,
        })
    }

    fn normalise(&self, p: [f32; 2]) -> [f64; 2] {
        [
            (p[0] as f64 - self.cx_px) / self.f_px,
            (p[1] as f64 - self.cy_px) / self.f_px,
        ]
    }
}

/// A planar-motion essential matrix: both cameras level at the same height, so the
/// relative pose is a yaw and a translation in the floor plane, and
/// E = [[0, a, 0], [b, 0, d], [0, e, 0]] (3 degrees of freedom instead of the
/// fundamental matrix's 7, which is what makes chance agreement rare).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarFit {
    pub inliers: usize,
    /// Relative yaw of the second camera with respect to the first.
    pub yaw_rad: f64,
    /// Direction of the floor-plane translation, `atan2(tz, tx)` in the second
    /// camera's frame (modulo pi: E has no sign); None for the pure-rotation model.
    pub dir_rad: Option<f64>,
}

fn planar_row(x1: [f64; 2], x2: [f64; 2]) -> [f64; 4] {
    // x2^T E x1 = a x2 y1 + b y2 x1 + d y2 + e y1
    [x2[0] * x1[1], x2[1] * x1[0], x2[1], x1[1]]
}

fn det3(m: [[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// The null vector of three 4-vectors (generalised cross product).
fn null3(r: [[f64; 4]; 3]) -> Option<[f64; 4]> {
    let mut out = [0.0; 4];
    for (k, o) in out.iter_mut().enumerate() {
        let mut m = [[0.0; 3]; 3];
        for (i, row) in r.iter().enumerate() {
            let mut c = 0;
            for (j, v) in row.iter().enumerate() {
                if j != k {
                    m[i][c] = *v;
                    c += 1;
                }
            }
        }
        *o = if k % 2 == 0 { det3(m) } else { -det3(m) };
    }
    let n = out.iter().map(|v| v * v).sum::<f64>().sqrt();
    (n > 1e-12).then(|| out.map(|v| v / n))
}

/// Smallest-eigenvalue eigenvector of a symmetric 4x4 matrix (Jacobi rotations).
// A Jacobi rotation updates rows p and q (and columns p and q) together: indexing
// reads more plainly than iterator gymnastics here.
#[allow(clippy::needless_range_loop)]
fn smallest_eigenvector(mut a: [[f64; 4]; 4]) -> [f64; 4] {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..30 {
        for p in 0..3 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-15 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut best = 0;
    for i in 1..4 {
        if a[i][i] < a[best][best] {
            best = i;
        }
    }
    [v[0][best], v[1][best], v[2][best], v[3][best]]
}

/// Sampson distance (squared, normalised units) of a correspondence to E.
fn sampson(e: &[f64; 4], x1: [f64; 2], x2: [f64; 2]) -> f64 {
    let [a, b, d, ee] = *e;
    // E x1 = (a y1, b x1 + d, e y1); E^T x2 = (b y2, a x2 + e, d y2)
    let ex1 = [a * x1[1], b * x1[0] + d];
    let etx2 = [b * x2[1], a * x2[0] + ee];
    let r = a * x2[0] * x1[1] + b * x2[1] * x1[0] + d * x2[1] + ee * x1[1];
    let den = ex1[0] * ex1[0] + ex1[1] * ex1[1] + etx2[0] * etx2[0] + etx2[1] * etx2[1];
    if den < 1e-18 { f64::MAX } else { r * r / den }
}

fn yaw_of(e: &[f64; 4]) -> f64 {
    // a = -tz, e = tx, (b, d) = [[tz, tx], [-tx, tz]] (cos, sin)
    let (tz, tx) = (-e[0], e[3]);
    let (b, d) = (e[1], e[2]);
    let n = tz * tz + tx * tx;
    if n < 1e-12 {
        // Pure rotation: E ~ [[0,0,0],[cos..]] degenerates; take the (b, d) angle.
        return d.atan2(b);
    }
    let c = (tz * b - tx * d) / n;
    let s = (tx * b + tz * d) / n;
    s.atan2(c)
}

/// RANSAC (deterministic sampling, fixed iterations) over the 3-point linear solver of
/// the planar-motion essential matrix, then a least-squares refit on the inliers.
pub fn planar_motion(
    pa: &[[f32; 2]],
    pb: &[[f32; 2]],
    matches: &[Match],
    ka: &Intrinsics,
    kb: &Intrinsics,
    threshold_px: f64,
    iterations: usize,
) -> Option<PlanarFit> {
    if matches.len() < 6 {
        return None;
    }
    let x1: Vec<[f64; 2]> = matches.iter().map(|&(i, _)| ka.normalise(pa[i])).collect();
    let x2: Vec<[f64; 2]> = matches.iter().map(|&(_, j)| kb.normalise(pb[j])).collect();
    planar_motion_normalised(&x1, &x2, threshold_px / ka.f_px.max(1.0), iterations)
}

/// [`planar_motion`] on normalised coordinates; `threshold` in normalised units.
fn planar_motion_normalised(
    x1: &[[f64; 2]],
    x2: &[[f64; 2]],
    threshold: f64,
    iterations: usize,
) -> Option<PlanarFit> {
    use rand::{Rng, SeedableRng};
    if x1.len() < 6 || x1.len() != x2.len() {
        return None;
    }
    let thr = threshold * threshold;
    let n = x1.len();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x91A4 ^ n as u64);
    let count = |e: &[f64; 4]| (0..n).filter(|&k| sampson(e, x1[k], x2[k]) < thr).count();
    let mut best: Option<([f64; 4], usize)> = None;
    for _ in 0..iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        let k = rng.random_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let Some(e) = null3([
            planar_row(x1[i], x2[i]),
            planar_row(x1[j], x2[j]),
            planar_row(x1[k], x2[k]),
        ]) else {
            continue;
        };
        let c = count(&e);
        if best.as_ref().is_none_or(|b| c > b.1) {
            best = Some((e, c));
        }
    }
    let (mut e, mut inl) = best?;
    // Refit on the inliers (least squares), keep it if it explains at least as much.
    for _ in 0..2 {
        let mut ata = [[0.0f64; 4]; 4];
        for k in 0..n {
            if sampson(&e, x1[k], x2[k]) < thr {
                let r = planar_row(x1[k], x2[k]);
                for p in 0..4 {
                    for q in 0..4 {
                        ata[p][q] += r[p] * r[q];
                    }
                }
            }
        }
        let refit = smallest_eigenvector(ata);
        let c = count(&refit);
        if c >= inl {
            e = refit;
            inl = c;
        } else {
            break;
        }
    }
    Some(PlanarFit {
        inliers: inl,
        yaw_rad: yaw_of(&e),
        dir_rad: Some((-e[0]).atan2(e[3])),
    })
}

/// The pure-rotation (yaw only) model: the planar-motion essential matrix vanishes
/// when the camera does not translate (a re-scan on the very same spot), so that case
/// is checked separately. One degree of freedom: the yaw is the difference of the
/// azimuths, `atan(x2) - atan(x1)` in normalised coordinates.
pub fn yaw_rotation(
    pa: &[[f32; 2]],
    pb: &[[f32; 2]],
    matches: &[Match],
    ka: &Intrinsics,
    kb: &Intrinsics,
    threshold_px: f64,
) -> Option<PlanarFit> {
    if matches.len() < 4 {
        return None;
    }
    let x1: Vec<[f64; 2]> = matches.iter().map(|&(i, _)| ka.normalise(pa[i])).collect();
    let x2: Vec<[f64; 2]> = matches.iter().map(|&(_, j)| kb.normalise(pb[j])).collect();
    let thr = threshold_px / kb.f_px.max(1.0);
    let count = |yaw: f64| {
        let (c, s) = (yaw.cos(), yaw.sin());
        (0..x1.len())
            .filter(|&k| {
                let z = c - s * x1[k][0];
                if z <= 1e-6 {
                    return false;
                }
                let (u, v) = ((c * x1[k][0] + s) / z, x1[k][1] / z);
                (u - x2[k][0]).abs() < thr && (v - x2[k][1]).abs() < thr
            })
            .count()
    };
    let mut best: Option<PlanarFit> = None;
    // Every match proposes its own yaw (at most 64 of them, evenly spread).
    let step = x1.len().div_ceil(64).max(1);
    for k in (0..x1.len()).step_by(step) {
        let yaw = x2[k][0].atan() - x1[k][0].atan();
        let c = count(yaw);
        if best.as_ref().is_none_or(|b| c > b.inliers) {
            best = Some(PlanarFit {
                inliers: c,
                yaw_rad: yaw,
                dir_rad: None,
            });
        }
    }
    best
}

/// The planar-motion essential matrix `[a, b, d, e]` of a yaw and a unit translation
/// direction `atan2(tz, tx)` (both in the second camera's frame).
pub fn planar_essential(yaw_rad: f64, dir_rad: f64) -> [f64; 4] {
    let (c, s) = (yaw_rad.cos(), yaw_rad.sin());
    let (tx, tz) = (dir_rad.cos(), dir_rad.sin());
    [-tz, tz * c + tx * s, tz * s - tx * c, tx]
}

/// The tentative correspondences of one view pair of two scans, in normalised
/// coordinates, with where the pair sits in the scans: one floor-plane motion (yaw,
/// direction) of the whole scan is seen by this pair as (yaw + `yaw_offset`,
/// direction + `dir_offset`).
#[derive(Debug, Clone, Default)]
pub struct PairMatches {
    pub x1: Vec<[f64; 2]>,
    pub x2: Vec<[f64; 2]>,
    pub yaw_offset: f64,
    pub dir_offset: f64,
}

impl PairMatches {
    pub fn new(
        pa: &[[f32; 2]],
        pb: &[[f32; 2]],
        matches: &[Match],
        ka: &Intrinsics,
        kb: &Intrinsics,
    ) -> Self {
        PairMatches {
            x1: matches.iter().map(|&(i, _)| ka.normalise(pa[i])).collect(),
            x2: matches.iter().map(|&(_, j)| kb.normalise(pb[j])).collect(),
            yaw_offset: 0.0,
            dir_offset: 0.0,
        }
    }
}

/// One rigid floor-plane motion shared by all the view pairs of two scans.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFit {
    pub yaw_rad: f64,
    pub dir_rad: f64,
    /// Inliers per pair.
    pub per_pair: Vec<u32>,
}

impl JointFit {
    pub fn inliers(&self) -> u32 {
        self.per_pair.iter().sum()
    }
}

/// Relative inverse depth `|t| / Z` of a correspondence under a planar motion (yaw,
/// translation direction t = (cos dir, 0, sin dir) in the second camera): from
/// x2 ~ R x1 + rho t. Its sign is the sign of t (E has none); None when the match
/// carries no depth (on the epipole or at infinity).
pub fn inverse_depth(x1: [f64; 2], x2: [f64; 2], yaw_rad: f64, dir_rad: f64) -> Option<f64> {
    let (c, s) = (yaw_rad.cos(), yaw_rad.sin());
    let (tx, tz) = (dir_rad.cos(), dir_rad.sin());
    // u = R x1 with R = Ry(yaw): (c x + s, y, -s x + c)
    let u = [c * x1[0] + s, x1[1], -s * x1[0] + c];
    // x2x (u_z + rho tz) = u_x + rho tx ; x2y (u_z + rho tz) = u_y
    // least squares over both rows: rho * (x2x tz - tx, x2y tz) = (u_x - x2x u_z, u_y - x2y u_z)
    let a = [x2[0] * tz - tx, x2[1] * tz];
    let b = [u[0] - x2[0] * u[2], u[1] - x2[1] * u[2]];
    let den = a[0] * a[0] + a[1] * a[1];
    (den > 1e-9).then(|| (a[0] * b[0] + a[1] * b[1]) / den)
}

/// Fits one planar motion (yaw, translation direction) to all view pairs at once: the
/// six cameras of a scan sit on one spot and turn together, so a true revisit is a
/// single motion, whereas chance and aliased matches (repeated textures, look-alike
/// rooms) each fit their own. A correspondence is an inlier when it is within
/// `threshold` (Sampson, normalised units) of its pair's epipolar geometry and its
/// relative inverse depth (see [`inverse_depth`]) is at least `min_inverse_depth`:
/// in front of both cameras, up to a small tolerance for pure rotations. The
/// translation direction therefore matters modulo 2 pi, not pi. Hypotheses: the given
/// yaws crossed with the given directions and their opposites (both in the frame of
/// a pair with zero offsets, near-duplicates merged), then a local grid refinement
/// around the best; deterministic.
pub fn joint_planar(
    pairs: &[PairMatches],
    yaws: &[f64],
    dirs: &[f64],
    threshold: f64,
    min_inverse_depth: f64,
) -> Option<JointFit> {
    if yaws.is_empty() || pairs.iter().all(|p| p.x1.is_empty()) {
        return None;
    }
    let thr = threshold * threshold;
    let count = |yaw: f64, dir: f64| -> Vec<u32> {
        pairs
            .iter()
            .map(|p| {
                let (y, d) = (yaw + p.yaw_offset, dir + p.dir_offset);
                let e = planar_essential(y, d);
                p.x1.iter()
                    .zip(&p.x2)
                    .filter(|(x1, x2)| {
                        sampson(&e, **x1, **x2) < thr
                            && inverse_depth(**x1, **x2, y, d)
                                .is_none_or(|r| r >= min_inverse_depth)
                    })
                    .count() as u32
            })
            .collect()
    };
    type Best = Option<(u32, f64, f64, Vec<u32>)>;
    let consider = |best: &mut Best, yaw: f64, dir: f64| {
        let c = count(yaw, dir);
        let n: u32 = c.iter().sum();
        if best.as_ref().is_none_or(|b| n > b.0) {
            *best = Some((n, yaw, dir, c));
        }
    };
    let dedup = |v: &[f64], tol_deg: f64| -> Vec<f64> {
        let mut out: Vec<f64> = Vec::new();
        for &x in v {
            let near = |y: f64| {
                let d = (x - y).rem_euclid(std::f64::consts::TAU);
                d.min(std::f64::consts::TAU - d) < tol_deg.to_radians()
            };
            if !out.iter().any(|&y| near(y)) {
                out.push(x);
            }
        }
        out
    };
    let yaws = dedup(yaws, 0.5);
    let mut dirs2: Vec<f64> = dirs
        .iter()
        .flat_map(|&d| [d, d + std::f64::consts::PI])
        .collect();
    if dirs2.is_empty() {
        dirs2 = vec![
            0.0,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::PI,
            -std::f64::consts::FRAC_PI_2,
        ];
    }
    let dirs = dedup(&dirs2, 3.0);
    let mut best: Best = None;
    for &y in &yaws {
        for &d in &dirs {
            consider(&mut best, y, d);
        }
    }
    // Local refinement: coarse to fine around the best hypothesis.
    for (dy, dd) in [(2.0f64, 20.0f64), (0.7, 7.0), (0.25, 2.5)] {
        let (_, y0, d0, _) = best.clone()?;
        for a in -2..=2 {
            for b in -2..=2 {
                if a != 0 || b != 0 {
                    consider(
                        &mut best,
                        y0 + (a as f64 * dy).to_radians(),
                        d0 + (b as f64 * dd).to_radians(),
                    );
                }
            }
        }
    }
    let (_, yaw_rad, dir_rad, per_pair) = best?;
    Some(JointFit {
        yaw_rad,
        dir_rad,
        per_pair,
    })
}

#[cfg(test)]
mod planar_tests {
    use super::*;

    #[test]
    fn planar_motion_recovers_yaw_and_rejects_noise() {
        let k = Intrinsics {
            f_px: 112.0,
            cx_px: 112.0,
            cy_px: 112.0,
        };
        // Points in front of camera 1; camera 2 yawed by 0.2 rad and moved 0.5 m.
        let yaw: f64 = 0.2;
        let (c, s) = (yaw.cos(), yaw.sin());
        let t = [0.3, 0.0, -0.4];
        let mut pa = Vec::new();
        let mut pb = Vec::new();
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as f64 / (1u64 << 31) as f64
        };
        for _ in 0..60 {
            let p = [rnd() * 4.0 - 2.0, rnd() * 2.0 - 1.0, 2.0 + rnd() * 4.0];
            // x2 = R x1 + t, R = Ry(yaw)
            let q = [
                c * p[0] + s * p[2] + t[0],
                p[1] + t[1],
                -s * p[0] + c * p[2] + t[2],
            ];
            pa.push([
                (112.0 + 112.0 * p[0] / p[2]) as f32,
                (112.0 + 112.0 * p[1] / p[2]) as f32,
            ]);
            pb.push([
                (112.0 + 112.0 * q[0] / q[2]) as f32,
                (112.0 + 112.0 * q[1] / q[2]) as f32,
            ]);
        }
        let matches: Vec<Match> = (0..60).map(|i| (i, i)).collect();
        let fit = planar_motion(&pa, &pb, &matches, &k, &k, 1.0, 200).expect("fit");
        assert!(fit.inliers >= 58, "{fit:?}");
        assert!((fit.yaw_rad - yaw).abs() < 0.02, "{fit:?}");
        // Shuffled correspondences: chance agreement only.
        let shuffled: Vec<Match> = (0..60).map(|i| (i, (i * 7 + 3) % 60)).collect();
        let noise = planar_motion(&pa, &pb, &shuffled, &k, &k, 1.0, 200).expect("fit");
        assert!(noise.inliers < 12, "{noise:?}");
        // A pure rotation: the planar model degenerates, the rotation model holds.
        let rot: Vec<[f32; 2]> = pa
            .iter()
            .map(|p| {
                let (x, y) = ((p[0] as f64 - 112.0) / 112.0, (p[1] as f64 - 112.0) / 112.0);
                let z = c - s * x;
                [
                    (112.0 + 112.0 * (c * x + s) / z) as f32,
                    (112.0 + 112.0 * y / z) as f32,
                ]
            })
            .collect();
        let fit = yaw_rotation(&pa, &rot, &matches, &k, &k, 1.0).expect("fit");
        assert_eq!(fit.inliers, 60);
        assert!((fit.yaw_rad - yaw).abs() < 1e-3, "{fit:?}");
        let noise = yaw_rotation(&pa, &rot, &shuffled, &k, &k, 1.0).expect("fit");
        assert!(noise.inliers < 5, "{noise:?}");
    }

    /// Six view pairs of one scan motion (yaw, direction), pair i seeing the
    /// direction turned by `-60 i` degrees; `extra` turns pair i's true direction by a
    /// further `extra * i` (then no single motion explains the scan).
    fn scan_pairs(yaw: f64, dir: f64, extra: f64) -> Vec<PairMatches> {
        let mut state = 777u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 33) as f64 / (1u64 << 31) as f64
        };
        let (c, s) = (yaw.cos(), yaw.sin());
        (0..6)
            .map(|i| {
                let dir_offset = -(i as f64) * 60f64.to_radians();
                let d = dir + dir_offset + extra * i as f64;
                let t = [0.8 * d.cos(), 0.0, 0.8 * d.sin()];
                let mut pm = PairMatches {
                    dir_offset,
                    ..PairMatches::default()
                };
                while pm.x1.len() < 30 {
                    let p = [rnd() * 3.0 - 1.5, rnd() * 2.0 - 1.0, 1.5 + rnd() * 2.5];
                    let q = [
                        c * p[0] + s * p[2] + t[0],
                        p[1],
                        -s * p[0] + c * p[2] + t[2],
                    ];
                    if q[2] < 0.5 {
                        continue;
                    }
                    pm.x1.push([p[0] / p[2], p[1] / p[2]]);
                    pm.x2.push([q[0] / q[2], q[1] / q[2]]);
                }
                pm
            })
            .collect()
    }

    #[test]
    fn joint_planar_finds_the_one_motion_of_a_scan() {
        let (yaw, dir) = (0.15f64, 0.7f64);
        let pairs = scan_pairs(yaw, dir, 0.0);
        // Rough hypotheses (as per-pair fits give them); the refinement does the rest.
        // The threshold of the service: 1.5 px at f = 112 px.
        let fit =
            joint_planar(&pairs, &[yaw + 0.01], &[dir + 0.05], 1.5 / 112.0, -0.02).expect("fit");
        assert!(fit.inliers() >= 170, "{fit:?}");
        assert!(fit.per_pair.iter().all(|&c| c >= 25), "{fit:?}");
        assert!((fit.yaw_rad - yaw).abs() < 0.01, "{fit:?}");
        // Every pair moving its own way: one motion explains a pair or two, far below
        // the 180 of the consistent scan.
        let pairs = scan_pairs(yaw, dir, 1.3);
        let dirs: Vec<f64> = (0..6).map(|i| dir + 1.3 * i as f64).collect();
        let fit = joint_planar(&pairs, &[yaw], &dirs, 1.5 / 112.0, -0.02).expect("fit");
        assert!(fit.inliers() < 90, "{fit:?}");
    }

    #[test]
    fn inverse_depth_is_positive_in_front_and_flips_with_the_direction() {
        let (yaw, dir) = (-0.2f64, 2.0f64);
        let pairs = scan_pairs(yaw, dir, 0.0);
        let p = &pairs[0];
        for (x1, x2) in p.x1.iter().zip(&p.x2) {
            let r = inverse_depth(*x1, *x2, yaw, dir).expect("depth");
            assert!(r > 0.0, "{r}");
            let back = inverse_depth(*x1, *x2, yaw, dir + std::f64::consts::PI).expect("depth");
            assert!((back + r).abs() < 1e-9, "{back} {r}");
        }
    }
}
