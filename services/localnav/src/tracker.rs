//! Point tracking with OpenCV: pyramidal Lucas-Kanade on a small cluster of good
//! features around the target point, a forward-backward check and a patch
//! correlation check per feature, and a robust estimate of where the point went.
//!
//! The point is never tracked directly (a floor point rarely is a corner). Frames
//! are smoothed first (sensor noise, aliased far textures). When the body's last
//! command is known, a one-parameter motion family is searched for the hypothesis
//! under which the cluster's patches match best (a turn: rotation about the camera's
//! vertical axis, either way; a step forward: expansion, or ground-plane flow) and
//! Lucas-Kanade starts from it on a shallow pyramid, both ways; without a hint it
//! runs on the full pyramid from zero flow. The point then moves with the model that
//! explains the survivors: the fitted rotation after a turn (exact at any depth);
//! otherwise a homography fitted (least median of squares) on the survivors nearest
//! the point, or median flow with a median scale. Features that disagree are
//! dropped, so the cluster settles on the point's surface; it is re-seeded from
//! good features near the point when it thins, and from the band above the point
//! near the bottom edge.
//!
//! Loss rule, evaluated on every frame (first match wins):
//! 1. fewer than `min_features` features survive (tracked both ways, inside the
//!    image, forward-backward error at most `fb_max_px`, patch correlation at least
//!    `min_ncc`): [`LossCause::ForwardBackward`] when most failed the
//!    forward-backward check, [`LossCause::Appearance`] when most failed the
//!    correlation, [`LossCause::TooFewFeatures`] otherwise;
//! 2. the survivors disagree: less than `min_inlier_ratio` of them fit the motion
//!    model: [`LossCause::Inconsistent`];
//! 3. the local scale change of one step is implausible: [`LossCause::Scale`].
//!
//! Exits: when at least `min_exit_features` consistent survivors put the point past
//! an edge, the point has left through that edge while validly tracked (the
//! features beyond the edge left with it). Only that, through the bottom edge, is
//! a bottom exit. A cluster that mostly left through a side with the point (by the
//! best motion hypothesis) is reported as leaving through that side, never as a
//! bottom exit.
//!
//! Everything here is blocking CPU work.

use crate::error::LocalNavError;
use navi_domain::RgbImage;
use opencv::core::{
    Mat, MatTraitConst, MatTraitConstManual, Point2f, Rect, Size, TermCriteria, Vector,
};
use opencv::{imgproc, video};
use std::fmt;

/// Tuning of the tracker. The defaults suit 224x224 to 640x480 frames.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Half size of the square window around the point where features are seeded.
    pub window_half_px: i32,
    /// Features kept in the cluster at most.
    pub max_features: usize,
    /// Below this many surviving features the track is lost.
    pub min_features: usize,
    /// Consistent survivors needed to declare a bottom exit.
    pub min_exit_features: usize,
    /// Re-seed from nearby features when the cluster has fewer than this.
    pub reseed_below: usize,
    /// Forward-backward error above which a feature is dropped, pixels.
    pub fb_max_px: f32,
    /// A feature agrees with the consensus when its prediction lies within
    /// `residual_px + residual_frac * |offset|` of it.
    pub residual_px: f32,
    pub residual_frac: f32,
    /// Fraction of survivors that must agree.
    pub min_inlier_ratio: f32,
    /// Survivors nearest to the point that depth-dependent motions are fitted on.
    pub local_features: usize,
    /// Normalised cross-correlation a feature's patch must keep between frames.
    pub min_ncc: f32,
    /// Side of that patch, pixels (odd).
    pub ncc_patch_px: i32,
    /// Largest plausible scale change in one step (and its inverse).
    pub max_scale_step: f32,
    /// Lucas-Kanade window side and pyramid levels.
    pub lk_window_px: i32,
    pub lk_levels: i32,
    /// Lucas-Kanade's minimum eigenvalue (normalised by the window area): features
    /// on edges (the aperture problem) slide along them and are refused below it.
    pub lk_min_eigen: f64,
    /// Gaussian smoothing applied to every frame before tracking (0 = none): it
    /// suppresses sensor noise and the aliasing of fine textures seen far away.
    pub blur_sigma_px: f64,
    /// goodFeaturesToTrack quality level and minimum distance.
    pub quality_level: f64,
    pub min_distance_px: f64,
    /// Where the window around the point gives too few features (plain surfaces),
    /// seed from a window up to [`MAX_WINDOW_GROWTH`] times as large, at the start
    /// and while tracking. Off: the start widens once and tracking reseeds at
    /// `window_half_px` (the tracker before 2026-12-22).
    pub widen_on_plain: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            window_half_px: 20,
            max_features: 30,
            min_features: 5,
            min_exit_features: 3,
            reseed_below: 18,
            fb_max_px: 1.0,
            residual_px: 2.5,
            residual_frac: 0.2,
            min_inlier_ratio: 0.5,
            local_features: 12,
            min_ncc: 0.6,
            ncc_patch_px: 9,
            max_scale_step: 3.0,
            lk_window_px: 21,
            lk_levels: 3,
            lk_min_eigen: 1e-3,
            blur_sigma_px: 1.0,
            quality_level: 0.01,
            min_distance_px: 3.0,
            widen_on_plain: true,
        }
    }
}

/// An image edge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Edge {
    Left,
    Right,
    Top,
    Bottom,
}

/// Why a track was lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LossCause {
    /// Not enough texture around the point to start.
    NoTexture {
        features: usize,
        needed: usize,
    },
    TooFewFeatures {
        valid: usize,
        needed: usize,
    },
    ForwardBackward {
        valid: usize,
        median_fb_px: f32,
    },
    Appearance {
        valid: usize,
        median_ncc: f32,
    },
    Inconsistent {
        inlier_ratio: f32,
    },
    Scale {
        scale: f32,
    },
}

impl fmt::Display for LossCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LossCause::NoTexture { features, needed } => write!(
                f,
                "only {features} trackable features around the point, {needed} needed"
            ),
            LossCause::TooFewFeatures { valid, needed } => {
                write!(f, "only {valid} features still tracked, {needed} needed")
            }
            LossCause::ForwardBackward {
                valid,
                median_fb_px,
            } => write!(
                f,
                "forward-backward error too large (median {median_fb_px:.2} px, {valid} features left)"
            ),
            LossCause::Appearance { valid, median_ncc } => write!(
                f,
                "tracked patches no longer match (median correlation {median_ncc:.2}, {valid} features left)"
            ),
            LossCause::Inconsistent { inlier_ratio } => write!(
                f,
                "feature flow inconsistent ({:.0}% agree)",
                inlier_ratio * 100.0
            ),
            LossCause::Scale { scale } => write!(f, "implausible scale change {scale:.2}"),
        }
    }
}

/// State of the track after a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackState {
    Tracking,
    /// The point left the image through this edge while validly tracked.
    Exited(Edge),
    Lost(LossCause),
}

/// What the tracker reports for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackUpdate {
    /// Point estimate in pixels (may lie outside the image on an exit).
    pub point: [f32; 2],
    /// 0..1: share of the cluster that agreed, scaled by how full the cluster is.
    pub quality: f32,
    pub state: TrackState,
    /// Features in the cluster after the update.
    pub features: usize,
}

/// What the tracker is told about the camera's motion since the last frame (the
/// action the body was commanded, nothing measured). It seeds Lucas-Kanade: a
/// one-parameter family of image motions is searched for the hypothesis under
/// which the cluster's patches match best, and LK refines from there. The search
/// includes "no motion" (a blocked body), so a wrong hint costs nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionHint {
    Unknown,
    /// Rotation about the camera's vertical axis, left or right, with the focal
    /// length in pixels.
    Turn {
        left: bool,
        focal_px: f32,
    },
    /// Translation along the optical axis: expansion about the image centre.
    Forward,
}

/// The image motion of a level camera rotating by `yaw_rad` (positive = left)
/// about its vertical axis, for the pixel `p`; `c` is the principal point.
pub fn rotate_pixel(p: Point2f, yaw_rad: f32, focal_px: f32, c: Point2f) -> Point2f {
    let bearing = ((p.x - c.x) / focal_px).atan();
    // Turning left moves the scene to the right: bearings grow.
    let lim = std::f32::consts::FRAC_PI_2 - 0.05;
    let b = (bearing + yaw_rad).clamp(-lim, lim);
    Point2f::new(
        c.x + focal_px * b.tan(),
        c.y + (p.y - c.y) * bearing.cos() / b.cos(),
    )
}

/// Expansion by `scale` about `c`.
pub fn expand_pixel(p: Point2f, scale: f32, c: Point2f) -> Point2f {
    Point2f::new(c.x + (p.x - c.x) * scale, c.y + (p.y - c.y) * scale)
}

/// One hypothesis of image motion between two frames.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// A turn by `deg` (positive = left).
    Yaw { deg: f32, focal_px: f32 },
    /// Expansion about the principal point (a surface facing the camera).
    Expand { scale: f32 },
    /// Forward motion over a ground plane: offsets from the principal point grow
    /// by 1 / (1 - rate * dy), dy the row below the horizon.
    Ground { rate: f32 },
}

impl Motion {
    fn apply(self, p: Point2f, c: Point2f, inverse: bool) -> Point2f {
        match self {
            Motion::Yaw { deg, focal_px } => {
                let d = if inverse { -deg } else { deg };
                rotate_pixel(p, d.to_radians(), focal_px, c)
            }
            Motion::Expand { scale } => {
                expand_pixel(p, if inverse { 1.0 / scale } else { scale }, c)
            }
            Motion::Ground { rate } => {
                let dy = p.y - c.y;
                let k = if inverse {
                    1.0 / (1.0 + rate * dy)
                } else {
                    1.0 / (1.0 - rate * dy).max(0.05)
                };
                expand_pixel(p, k, c)
            }
        }
    }
}

/// A borrowed 8-bit grey image for sub-pixel sampling.
struct Plane<'a> {
    data: &'a [u8],
    w: i32,
    h: i32,
}

impl<'a> Plane<'a> {
    fn of(m: &'a Mat) -> Result<Self, LocalNavError> {
        Ok(Plane {
            data: m.data_bytes()?,
            w: m.cols(),
            h: m.rows(),
        })
    }

    fn at(&self, x: f32, y: f32) -> f32 {
        let x = x.clamp(0.0, (self.w - 1) as f32);
        let y = y.clamp(0.0, (self.h - 1) as f32);
        let (x0, y0) = (x.floor() as i32, y.floor() as i32);
        let (x1, y1) = ((x0 + 1).min(self.w - 1), (y0 + 1).min(self.h - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let px = |xx: i32, yy: i32| self.data[(yy * self.w + xx) as usize] as f32;
        let top = px(x0, y0) * (1.0 - fx) + px(x1, y0) * fx;
        let bottom = px(x0, y1) * (1.0 - fx) + px(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// The zero-mean, unit-norm patch of side `2r+1` around `c` (None when flat).
    fn patch(&self, c: Point2f, r: i32) -> Option<Vec<f32>> {
        let mut v = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
        for dy in -r..=r {
            for dx in -r..=r {
                v.push(self.at(c.x + dx as f32, c.y + dy as f32));
            }
        }
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        let mut norm = 0.0;
        for x in &mut v {
            *x -= mean;
            norm += *x * *x;
        }
        if norm < 1.0 {
            return None;
        }
        let inv = 1.0 / norm.sqrt();
        v.iter_mut().for_each(|x| *x *= inv);
        Some(v)
    }
}

/// Converts an RGB image to the 8-bit grey Mat the tracker works on.
pub fn to_gray(img: &RgbImage) -> Result<Mat, LocalNavError> {
    let flat = Mat::from_slice(&img.data)?;
    let rgb = flat.reshape(3, img.height as i32)?;
    let mut gray = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut gray, imgproc::COLOR_RGB2GRAY)?;
    Ok(gray)
}

/// Tracks one point through a sequence of grey frames of a fixed size.
pub struct PointTracker {
    cfg: TrackerConfig,
    width: i32,
    height: i32,
    prev: Mat,
    point: Point2f,
    feats: Vec<Point2f>,
    /// point - feature, per feature.
    offsets: Vec<Point2f>,
    /// Half size of the window the cluster is seeded from: `window_half_px`, or a
    /// multiple of it (up to [`MAX_WINDOW_GROWTH`]) where the surfaces around the
    /// point are too plain to give enough features nearer.
    half: i32,
}

/// How far the seeding window may grow around a point on plain surfaces, in
/// multiples of `window_half_px`.
pub const MAX_WINDOW_GROWTH: i32 = 3;

fn median(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Normalised cross-correlation of two equally sized 8-bit patches.
fn ncc(a: &[u8], b: &[u8]) -> f32 {
    let n = a.len().min(b.len()) as f32;
    if n == 0.0 {
        return 0.0;
    }
    let ma = a.iter().map(|v| *v as f32).sum::<f32>() / n;
    let mb = b.iter().map(|v| *v as f32).sum::<f32>() / n;
    let (mut ab, mut aa, mut bb) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in a.iter().zip(b) {
        let (x, y) = (*x as f32 - ma, *y as f32 - mb);
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa <= 1e-3 || bb <= 1e-3 {
        // Flat patches: identical flats correlate, anything else does not.
        return if (ma - mb).abs() < 2.0 { 1.0 } else { 0.0 };
    }
    ab / (aa * bb).sqrt()
}

fn patch(img: &Mat, centre: Point2f, side: i32) -> Result<Vec<u8>, LocalNavError> {
    let mut out = Mat::default();
    imgproc::get_rect_sub_pix(img, Size::new(side, side), centre, &mut out, -1)?;
    Ok(out.data_bytes()?.to_vec())
}

fn smooth(gray: Mat, sigma: f64) -> Result<Mat, LocalNavError> {
    if sigma <= 0.0 {
        return Ok(gray);
    }
    let mut out = Mat::default();
    imgproc::gaussian_blur(
        &gray,
        &mut out,
        Size::new(0, 0),
        sigma,
        sigma,
        opencv::core::BORDER_REFLECT_101,
    )?;
    Ok(out)
}

fn dist(a: Point2f, b: Point2f) -> f32 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

impl PointTracker {
    /// Starts a track at `point` in `gray`. When the point has too little texture
    /// around it the returned update is already [`TrackState::Lost`].
    pub fn start(
        cfg: TrackerConfig,
        gray: Mat,
        point: [f32; 2],
    ) -> Result<(PointTracker, TrackUpdate), LocalNavError> {
        let (width, height) = (gray.cols(), gray.rows());
        let gray = smooth(gray, cfg.blur_sigma_px)?;
        let cfg_half = cfg.window_half_px;
        let mut t = PointTracker {
            cfg,
            width,
            height,
            prev: gray,
            point: Point2f::new(point[0], point[1]),
            feats: Vec::new(),
            offsets: Vec::new(),
            half: cfg_half,
        };
        if t.cfg.widen_on_plain {
            // Widen the window while it is too bare (plain surfaces).
            for grow in 1..=MAX_WINDOW_GROWTH {
                t.half = cfg_half * grow;
                t.reseed(t.half)?;
                if t.feats.len() >= t.thin() {
                    break;
                }
            }
        } else {
            // Before 2026-12-22: the start's window widened once, tracking reseeded
            // at the configured size.
            for grow in [1, 2] {
                t.reseed(cfg_half * grow)?;
                if t.feats.len() >= t.cfg.min_features {
                    break;
                }
            }
        }
        let n = t.feats.len();
        let state = if n < t.cfg.min_features {
            TrackState::Lost(LossCause::NoTexture {
                features: n,
                needed: t.cfg.min_features,
            })
        } else {
            TrackState::Tracking
        };
        let update = TrackUpdate {
            point,
            quality: t.fullness(n),
            state,
            features: n,
        };
        Ok((t, update))
    }

    pub fn point(&self) -> [f32; 2] {
        [self.point.x, self.point.y]
    }

    pub fn size(&self) -> (i32, i32) {
        (self.width, self.height)
    }

    pub fn features(&self) -> usize {
        self.feats.len()
    }

    /// Fewer features than this after seeding: the surfaces around the point are
    /// plain, and the window grows.
    fn thin(&self) -> usize {
        (self.cfg.reseed_below / 2).max(self.cfg.min_features)
    }

    fn fullness(&self, n: usize) -> f32 {
        (n as f32 / self.cfg.reseed_below.max(1) as f32).min(1.0)
    }

    fn inside(&self, p: Point2f) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width as f32 && p.y < self.height as f32
    }

    /// The edge a point has crossed. Pixel centres are at integer coordinates (the
    /// OpenCV convention), so the image spans [-0.5, size - 0.5] on each axis.
    fn exit_edge(&self, p: Point2f) -> Option<Edge> {
        let (x1, y1) = (self.width as f32 - 0.5, self.height as f32 - 0.5);
        let in_x = p.x >= -0.5 && p.x <= x1;
        if p.y > y1 && in_x {
            Some(Edge::Bottom)
        } else if p.x < -0.5 {
            Some(Edge::Left)
        } else if p.x > x1 {
            Some(Edge::Right)
        } else if p.y < -0.5 {
            Some(Edge::Top)
        } else if p.y > y1 {
            Some(Edge::Bottom)
        } else {
            None
        }
    }

    /// Adds good features from the window of half size `half` around the point,
    /// away from the features already held, up to `max_features`.
    fn reseed(&mut self, half: i32) -> Result<(), LocalNavError> {
        let (px, py) = (self.point.x.round() as i32, self.point.y.round() as i32);
        // Half again as far above the point: near the bottom edge those features
        // outlive the point, which is what a bottom exit is judged by.
        self.reseed_in(px - half, py - half * 3 / 2, px + half + 1, py + half + 1)
    }

    /// Near the bottom edge the features below the point are about to leave with
    /// it: drop those and seed the band above the point, so that a bottom exit is
    /// still judged by enough features.
    fn reseed_above(&mut self, half: i32) -> Result<(), LocalNavError> {
        let keep_below = self.height as f32 - 0.5 * self.cfg.lk_window_px as f32;
        let mut k = 0;
        while k < self.feats.len() {
            if self.feats[k].y > keep_below {
                self.feats.swap_remove(k);
                self.offsets.swap_remove(k);
            } else {
                k += 1;
            }
        }
        let (px, py) = (self.point.x.round() as i32, self.point.y.round() as i32);
        self.reseed_in(px - half, py - 3 * half, px + half + 1, py)
    }

    fn reseed_in(&mut self, x0: i32, y0: i32, x1: i32, y1: i32) -> Result<(), LocalNavError> {
        let room = self.cfg.max_features.saturating_sub(self.feats.len());
        if room == 0 {
            return Ok(());
        }
        let x0 = x0.clamp(0, self.width);
        let y0 = y0.clamp(0, self.height);
        let x1 = x1.clamp(0, self.width);
        let y1 = y1.clamp(0, self.height);
        // goodFeaturesToTrack needs a few pixels for its derivative windows.
        if x1 - x0 < 7 || y1 - y0 < 7 {
            return Ok(());
        }
        let roi = Mat::roi(&self.prev, Rect::new(x0, y0, x1 - x0, y1 - y0))?;
        let mut corners = Vector::<Point2f>::new();
        imgproc::good_features_to_track(
            &roi,
            &mut corners,
            (room + self.feats.len()) as i32,
            self.cfg.quality_level,
            self.cfg.min_distance_px,
            &opencv::core::no_array(),
            3,
            false,
            0.04,
        )?;
        let min_d = self.cfg.min_distance_px as f32;
        for c in corners.iter() {
            if self.feats.len() >= self.cfg.max_features {
                break;
            }
            let p = Point2f::new(c.x + x0 as f32, c.y + y0 as f32);
            if self.feats.iter().any(|f| dist(*f, p) < min_d) {
                continue;
            }
            self.feats.push(p);
            self.offsets
                .push(Point2f::new(self.point.x - p.x, self.point.y - p.y));
        }
        Ok(())
    }

    fn lk(
        &self,
        from: &Mat,
        to: &Mat,
        pts: &Vector<Point2f>,
        guess: Option<Vector<Point2f>>,
        levels: i32,
    ) -> Result<(Vector<Point2f>, Vector<u8>), LocalNavError> {
        let flags = if guess.is_some() {
            video::OPTFLOW_USE_INITIAL_FLOW
        } else {
            0
        };
        let mut next = guess.unwrap_or_default();
        let mut status = Vector::<u8>::new();
        let mut err = Vector::<f32>::new();
        video::calc_optical_flow_pyr_lk(
            from,
            to,
            pts,
            &mut next,
            &mut status,
            &mut err,
            Size::new(self.cfg.lk_window_px, self.cfg.lk_window_px),
            levels,
            TermCriteria::new(
                opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
                30,
                0.01,
            )?,
            flags,
            self.cfg.lk_min_eigen,
        )?;
        Ok((next, status))
    }

    /// The initial flow for Lucas-Kanade under `hint`: the hypothesis of the
    /// hint's motion families whose predicted patches correlate best with `gray`
    /// (coarse grid, then a finer one around the best).
    fn seed_flow(&self, gray: &Mat, hint: MotionHint) -> Result<Option<Motion>, LocalNavError> {
        // Turns: yaw in degrees, both directions (a body may not do as told), ties
        // going to the commanded one. Forward: expansion (a surface facing the
        // camera) or ground-plane flow (the floor), each with its own strength.
        let coarse: Vec<Motion> = match hint {
            MotionHint::Unknown => return Ok(None),
            MotionHint::Turn { left, focal_px } => {
                let sign = if left { 1.0 } else { -1.0 };
                let mut v = vec![Motion::Yaw { deg: 0.0, focal_px }];
                for d in 1..=25 {
                    v.push(Motion::Yaw {
                        deg: sign * 2.0 * d as f32,
                        focal_px,
                    });
                }
                for d in 1..=25 {
                    v.push(Motion::Yaw {
                        deg: -sign * 2.0 * d as f32,
                        focal_px,
                    });
                }
                v
            }
            MotionHint::Forward => {
                let mut v: Vec<Motion> = (0..=15)
                    .map(|k| Motion::Expand {
                        scale: 1.0 + 0.04 * k as f32,
                    })
                    .collect();
                v.extend((1..=24).map(|k| Motion::Ground {
                    rate: 0.0005 * k as f32,
                }));
                v
            }
        };
        let fine = |m: Motion| -> Vec<Motion> {
            match m {
                Motion::Yaw { deg, focal_px } => (-3..=3)
                    .map(|k| Motion::Yaw {
                        deg: deg + 0.5 * k as f32,
                        focal_px,
                    })
                    .collect(),
                Motion::Expand { scale } => (-3..=3)
                    .map(|k| Motion::Expand {
                        scale: scale + 0.01 * k as f32,
                    })
                    .collect(),
                Motion::Ground { rate } => (-4..=4)
                    .map(|k| Motion::Ground {
                        rate: (rate + 0.0001 * k as f32).max(0.0),
                    })
                    .collect(),
            }
        };
        let (prev, cur) = (Plane::of(&self.prev)?, Plane::of(gray)?);
        let r = 3;
        let step = (self.feats.len() / 24).max(1);
        let refs: Vec<(Point2f, Vec<f32>)> = self
            .feats
            .iter()
            .step_by(step)
            .filter_map(|f| prev.patch(*f, r).map(|p| (*f, p)))
            .collect();
        if refs.len() < self.cfg.min_exit_features {
            return Ok(None);
        }
        let margin = r as f32;
        let (w, h) = (self.width as f32, self.height as f32);
        let c = self.principal_point();
        let score = |m: Motion| -> Option<f32> {
            let (mut sum, mut n) = (0.0f32, 0usize);
            for (f, reference) in &refs {
                let q = m.apply(*f, c, false);
                if q.x < margin || q.y < margin || q.x > w - 1.0 - margin || q.y > h - 1.0 - margin
                {
                    continue;
                }
                if let Some(p) = cur.patch(q, r) {
                    sum += reference.iter().zip(&p).map(|(a, b)| a * b).sum::<f32>();
                }
                n += 1;
            }
            // The mean correlation, shrunk toward zero by a few pseudo-features so
            // that a hypothesis pushing most features out of the image is not
            // chosen on the strength of a lucky few (but can win on a solid few).
            (n >= self.cfg.min_exit_features).then(|| sum / (n + 4) as f32)
        };
        let mut best: Option<(f32, Motion)> = None;
        let consider = |m: Motion, best: &mut Option<(f32, Motion)>| {
            if let Some(sc) = score(m)
                && best.is_none_or(|(s, _)| sc > s + 1e-4)
            {
                *best = Some((sc, m));
            }
        };
        for m in coarse {
            consider(m, &mut best);
        }
        let Some((_, centre)) = best else {
            return Ok(None);
        };
        for m in fine(centre) {
            consider(m, &mut best);
        }
        // A weak best match is no better than no guess.
        Ok(best.filter(|(score, _)| *score >= 0.3).map(|(_, m)| m))
    }

    fn principal_point(&self) -> Point2f {
        Point2f::new(
            self.width as f32 * 0.5 - 0.5,
            self.height as f32 * 0.5 - 0.5,
        )
    }

    /// Tracks the point into `gray` (same size as the first frame). `hint` is the
    /// motion the body was commanded since the last frame.
    pub fn step(&mut self, gray: Mat, hint: MotionHint) -> Result<TrackUpdate, LocalNavError> {
        if gray.cols() != self.width || gray.rows() != self.height {
            return Err(LocalNavError::invalid(
                "frame.rgb",
                format!(
                    "frame is {}x{}, the segment started at {}x{}",
                    gray.cols(),
                    gray.rows(),
                    self.width,
                    self.height
                ),
            ));
        }
        let cfg = self.cfg.clone();
        let gray = smooth(gray, cfg.blur_sigma_px)?;
        if self.feats.is_empty() {
            self.prev = gray;
            return Ok(self.lose(LossCause::TooFewFeatures {
                valid: 0,
                needed: cfg.min_features,
            }));
        }
        let pts = Vector::<Point2f>::from_slice(&self.feats);
        // With a motion hypothesis both passes start from its prediction (forward,
        // and inverse for the way back) and need only a shallow pyramid; without
        // one, the full pyramid from zero flow.
        let seed = self.seed_flow(&gray, hint)?;
        let (fwd, st_f, back, st_b) = match seed {
            Some(m) => {
                let c = self.principal_point();
                let guess = pts.iter().map(|p| m.apply(p, c, false)).collect();
                let (fwd, st_f) = self.lk(&self.prev, &gray, &pts, Some(guess), 1)?;
                let guess_back = fwd.iter().map(|q| m.apply(q, c, true)).collect();
                let (back, st_b) = self.lk(&gray, &self.prev, &fwd, Some(guess_back), 1)?;
                (fwd, st_f, back, st_b)
            }
            None => {
                let levels = self.cfg.lk_levels;
                let (fwd, st_f) = self.lk(&self.prev, &gray, &pts, None, levels)?;
                let (back, st_b) = self.lk(&gray, &self.prev, &fwd, None, levels)?;
                (fwd, st_f, back, st_b)
            }
        };

        // Survivors: tracked both ways, inside the image, forward-backward
        // consistent, and still looking like themselves.
        let n = self.feats.len();
        let (mut left_image, mut fb_failed, mut ncc_failed) = (0usize, 0usize, 0usize);
        let mut fb_all = Vec::with_capacity(n);
        let mut ncc_all = Vec::with_capacity(n);
        let mut valid: Vec<(usize, Point2f)> = Vec::with_capacity(n);
        for i in 0..n {
            let q = fwd.get(i)?;
            if let Some(m) = seed
                && !self.inside(m.apply(self.feats[i], self.principal_point(), false))
            {
                left_image += 1;
                continue;
            }
            if st_f.get(i)? != 1 || !q.x.is_finite() || !q.y.is_finite() {
                continue;
            }
            if !self.inside(q) {
                left_image += 1;
                continue;
            }
            let fb = dist(back.get(i)?, self.feats[i]);
            if st_b.get(i)? != 1 || !fb.is_finite() || fb > cfg.fb_max_px {
                fb_failed += 1;
                fb_all.push(if fb.is_finite() { fb } else { f32::MAX });
                continue;
            }
            fb_all.push(fb);
            let c = ncc(
                &patch(&self.prev, self.feats[i], cfg.ncc_patch_px)?,
                &patch(&gray, q, cfg.ncc_patch_px)?,
            );
            ncc_all.push(c);
            if c < cfg.min_ncc {
                ncc_failed += 1;
                continue;
            }
            valid.push((i, q));
        }
        let median_fb_px = median(&mut fb_all);
        let median_ncc = median(&mut ncc_all);

        // The motion model: a pure rotation when the body turned, otherwise a local
        // homography (exact for the floor and any other plane), and median flow
        // with a scale when neither explains the survivors.
        let good = |f: &Fit| f.inlier_ratio(valid.len()) >= cfg.min_inlier_ratio;
        let rotation = match hint {
            MotionHint::Turn { focal_px, .. } => self.fit_rotation(&valid, focal_px).filter(good),
            _ => None,
        };
        // Other motions depend on depth: fit them on the survivors nearest to the
        // point (most likely on its surface), then keep only the features of the
        // whole cluster that agree, so the cluster settles on the point's surface.
        let mut local = valid.clone();
        local.sort_by(|a, b| {
            dist(self.feats[a.0], self.point).total_cmp(&dist(self.feats[b.0], self.point))
        });
        local.truncate(cfg.local_features.max(cfg.min_features));
        let fit = match rotation {
            Some(f) => Some(f),
            None => {
                let similarity = self.fit_similarity(&local, &valid);
                let homography = self.fit_homography(&local, &valid)?.filter(|h| {
                    good(h)
                        && similarity.as_ref().is_none_or(|s| {
                            dist(s.estimate, h.estimate) <= cfg.window_half_px as f32
                        })
                });
                homography.or(similarity)
            }
        };
        let consistent = fit
            .as_ref()
            .is_some_and(|f| f.inlier_ratio(valid.len()) >= cfg.min_inlier_ratio);
        let plausible_scale = fit
            .as_ref()
            .is_none_or(|f| f.scale <= cfg.max_scale_step && f.scale >= 1.0 / cfg.max_scale_step);

        // The exit exception: enough consistent survivors carry the point past an
        // edge (the features beyond it have left the image with it).
        if let Some(f) = &fit
            && consistent
            && plausible_scale
            && f.inliers.len() >= cfg.min_exit_features
            && let Some(edge) = self.exit_edge(f.estimate)
        {
            self.prev = gray;
            self.point = f.estimate;
            return Ok(TrackUpdate {
                point: [f.estimate.x, f.estimate.y],
                quality: f.inlier_ratio(valid.len()) * self.fullness(f.inliers.len()),
                state: TrackState::Exited(edge),
                features: f.inliers.len(),
            });
        }

        let inliers = fit.as_ref().map(|f| f.inliers.len()).unwrap_or(0);
        let cause = if valid.len() < cfg.min_features {
            Some(
                if fb_failed * 2 > n - left_image && fb_failed >= cfg.min_features {
                    LossCause::ForwardBackward {
                        valid: valid.len(),
                        median_fb_px,
                    }
                } else if ncc_failed * 2 > ncc_all.len() && ncc_failed >= cfg.min_features {
                    LossCause::Appearance {
                        valid: valid.len(),
                        median_ncc,
                    }
                } else {
                    LossCause::TooFewFeatures {
                        valid: valid.len(),
                        needed: cfg.min_features,
                    }
                },
            )
        } else if !consistent {
            Some(LossCause::Inconsistent {
                inlier_ratio: fit
                    .as_ref()
                    .map(|f| f.inlier_ratio(valid.len()))
                    .unwrap_or(0.0),
            })
        } else if !plausible_scale {
            Some(LossCause::Scale {
                scale: fit.as_ref().map(|f| f.scale).unwrap_or(1.0),
            })
        } else if inliers < cfg.min_features {
            Some(LossCause::TooFewFeatures {
                valid: inliers,
                needed: cfg.min_features,
            })
        } else {
            None
        };
        // A cluster that left through a side with the point, by the motion that
        // best explains the frame, is a point that left the frame (not a bottom
        // exit: that needs the point validly tracked).
        if cause.is_some()
            && left_image * 2 > n
            && let Some(m) = seed
        {
            let p = m.apply(self.point, self.principal_point(), false);
            if let Some(edge) = self.exit_edge(p).filter(|e| *e != Edge::Bottom) {
                self.prev = gray;
                self.point = p;
                return Ok(TrackUpdate {
                    point: [p.x, p.y],
                    quality: 0.0,
                    state: TrackState::Exited(edge),
                    features: 0,
                });
            }
        }
        let (Some(fit), None) = (fit, cause) else {
            self.prev = gray;
            return Ok(self.lose(cause.unwrap_or(LossCause::TooFewFeatures {
                valid: 0,
                needed: cfg.min_features,
            })));
        };

        let estimate = fit.estimate;
        let quality = fit.inlier_ratio(valid.len()) * self.fullness(fit.inliers.len());
        self.point = estimate;
        // Keep the agreeing features, re-anchored on the estimate; drop those that
        // drifted far from the point.
        let far = 2.5 * self.half as f32;
        self.feats.clear();
        self.offsets.clear();
        for q in fit.inliers {
            let o = Point2f::new(estimate.x - q.x, estimate.y - q.y);
            if o.x.hypot(o.y) <= far {
                self.feats.push(q);
                self.offsets.push(o);
            }
        }
        self.prev = gray;
        if estimate.y > self.height as f32 - 2.5 * cfg.window_half_px as f32 {
            self.reseed_above(self.half)?;
        }
        if self.feats.len() < cfg.reseed_below {
            self.reseed(self.half)?;
            // Still thin: the surfaces here are plain; seed from farther for the rest
            // of the track.
            if cfg.widen_on_plain
                && self.feats.len() < self.thin()
                && self.half < cfg.window_half_px * MAX_WINDOW_GROWTH
            {
                self.half += cfg.window_half_px;
                self.reseed(self.half)?;
            }
        }
        Ok(TrackUpdate {
            point: [estimate.x, estimate.y],
            quality,
            state: TrackState::Tracking,
            features: self.feats.len(),
        })
    }

    fn lose(&mut self, cause: LossCause) -> TrackUpdate {
        self.feats.clear();
        self.offsets.clear();
        TrackUpdate {
            point: [self.point.x, self.point.y],
            quality: 0.0,
            state: TrackState::Lost(cause),
            features: 0,
        }
    }

    /// Median flow with a median scale: each survivor predicts the point from its
    /// offset; the estimate is the component-wise median of the agreeing ones.
    fn fit_similarity(
        &self,
        local: &[(usize, Point2f)],
        valid: &[(usize, Point2f)],
    ) -> Option<Fit> {
        if local.is_empty() {
            return None;
        }
        let mut ratios = Vec::new();
        for (a, (i, qi)) in local.iter().enumerate() {
            for (j, qj) in &local[a + 1..] {
                let d0 = dist(self.feats[*i], self.feats[*j]);
                if d0 >= 6.0 {
                    ratios.push(dist(*qi, *qj) / d0);
                }
            }
        }
        let scale = if ratios.is_empty() {
            1.0
        } else {
            median(&mut ratios)
        };
        let predict = |(i, q): &(usize, Point2f)| {
            let o = self.offsets[*i];
            Point2f::new(q.x + o.x * scale, q.y + o.y * scale)
        };
        let rough = median_point(&local.iter().map(predict).collect::<Vec<_>>());
        let agrees = |(i, q): &(usize, Point2f)| {
            let o = self.offsets[*i];
            let bound = self.cfg.residual_px + self.cfg.residual_frac * o.x.hypot(o.y) * scale;
            dist(predict(&(*i, *q)), rough) <= bound
        };
        let agreeing: Vec<Point2f> = local.iter().filter(|v| agrees(v)).map(predict).collect();
        if agreeing.is_empty() {
            return None;
        }
        Some(Fit {
            estimate: median_point(&agreeing),
            inliers: valid
                .iter()
                .filter(|v| agrees(v))
                .map(|(_, q)| *q)
                .collect(),
            scale,
        })
    }

    /// A homography from the survivors (least median of squares), applied to the
    /// point. Needs eight survivors; the scale reported is that of the local
    /// Jacobian at the point.
    fn fit_homography(
        &self,
        local: &[(usize, Point2f)],
        valid: &[(usize, Point2f)],
    ) -> Result<Option<Fit>, LocalNavError> {
        if local.len() < 8 {
            return Ok(None);
        }
        let src: Vector<Point2f> = local.iter().map(|(i, _)| self.feats[*i]).collect();
        let dst: Vector<Point2f> = local.iter().map(|(_, q)| *q).collect();
        let mut mask = Vector::<u8>::new();
        let h =
            opencv::calib3d::find_homography(&src, &dst, &mut mask, opencv::calib3d::LMEDS, 3.0)?;
        if h.empty() || h.rows() != 3 || h.cols() != 3 {
            return Ok(None);
        }
        let mut m = [0.0f64; 9];
        for (k, v) in m.iter_mut().enumerate() {
            *v = *h.at_2d::<f64>(k as i32 / 3, k as i32 % 3)?;
        }
        let apply = |p: Point2f| -> Option<Point2f> {
            let (x, y) = (p.x as f64, p.y as f64);
            let w = m[6] * x + m[7] * y + m[8];
            if w.abs() < 1e-9 {
                return None;
            }
            let q = Point2f::new(
                ((m[0] * x + m[1] * y + m[2]) / w) as f32,
                ((m[3] * x + m[4] * y + m[5]) / w) as f32,
            );
            (q.x.is_finite() && q.y.is_finite()).then_some(q)
        };
        let Some(estimate) = apply(self.point) else {
            return Ok(None);
        };
        let bound = self.cfg.residual_px;
        let inliers: Vec<Point2f> = valid
            .iter()
            .filter(|(i, q)| apply(self.feats[*i]).is_some_and(|r| dist(r, *q) <= bound))
            .map(|(_, q)| *q)
            .collect();
        // Local scale: how a unit step around the point maps.
        let scale = match (
            apply(Point2f::new(self.point.x + 1.0, self.point.y)),
            apply(Point2f::new(self.point.x, self.point.y + 1.0)),
        ) {
            (Some(a), Some(b)) => (dist(a, estimate) * dist(b, estimate)).sqrt(),
            _ => return Ok(None),
        };
        Ok(Some(Fit {
            estimate,
            inliers,
            scale,
        }))
    }

    /// Pure rotation about the camera's vertical axis: one yaw explains every
    /// feature at any depth; the point moves by the median yaw of the survivors.
    fn fit_rotation(&self, valid: &[(usize, Point2f)], focal_px: f32) -> Option<Fit> {
        if valid.is_empty() || focal_px <= 0.0 {
            return None;
        }
        let c = self.principal_point();
        let bearing = |p: Point2f| ((p.x - c.x) / focal_px).atan();
        let mut yaws: Vec<f32> = valid
            .iter()
            .map(|(i, q)| bearing(*q) - bearing(self.feats[*i]))
            .collect();
        let yaw = median(&mut yaws);
        let bound = 1.5 * self.cfg.residual_px;
        let inliers: Vec<Point2f> = valid
            .iter()
            .filter(|(i, q)| dist(rotate_pixel(self.feats[*i], yaw, focal_px, c), *q) <= bound)
            .map(|(_, q)| *q)
            .collect();
        if inliers.is_empty() {
            return None;
        }
        Some(Fit {
            estimate: rotate_pixel(self.point, yaw, focal_px, c),
            inliers,
            scale: 1.0,
        })
    }
}

/// A motion model fitted to the survivors.
#[derive(Debug)]
struct Fit {
    estimate: Point2f,
    /// Positions of the agreeing features in the new frame.
    inliers: Vec<Point2f>,
    scale: f32,
}

impl Fit {
    fn inlier_ratio(&self, valid: usize) -> f32 {
        if valid == 0 {
            0.0
        } else {
            self.inliers.len() as f32 / valid as f32
        }
    }
}

fn median_point(v: &[Point2f]) -> Point2f {
    let mut xs: Vec<f32> = v.iter().map(|p| p.x).collect();
    let mut ys: Vec<f32> = v.iter().map(|p| p.y).collect();
    Point2f::new(median(&mut xs), median(&mut ys))
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::MatTrait;

    /// A smooth random texture (grey), `w` x `h`.
    pub(crate) fn texture(w: i32, h: i32, seed: u64) -> Mat {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let bytes: Vec<u8> = (0..w * h)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 56) as u8
            })
            .collect();
        let flat = Mat::from_slice(&bytes).expect("mat");
        let img = flat
            .reshape(1, h)
            .expect("reshape")
            .try_clone()
            .expect("own");
        let mut blurred = Mat::default();
        imgproc::gaussian_blur_def(&img, &mut blurred, Size::new(5, 5), 1.5).expect("blur");
        blurred
    }

    /// The `w` x `h` view of `big` whose top-left corner is at (x, y).
    fn view(big: &Mat, x: i32, y: i32, w: i32, h: i32) -> Mat {
        Mat::roi(big, Rect::new(x, y, w, h))
            .expect("roi")
            .try_clone()
            .expect("clone")
    }

    #[test]
    fn median_flow_follows_a_shifted_texture() {
        let big = texture(400, 400, 3);
        let (w, h) = (160, 120);
        // The camera moves left/up by (2, 1) px per frame: content moves right/down.
        let (mut x, mut y) = (120, 140);
        let (mut tr, u) = PointTracker::start(
            TrackerConfig::default(),
            view(&big, x, y, w, h),
            [80.0, 60.0],
        )
        .expect("start");
        assert_eq!(u.state, TrackState::Tracking);
        for k in 1..=20 {
            x -= 2;
            y -= 1;
            let u = tr
                .step(view(&big, x, y, w, h), MotionHint::Unknown)
                .expect("step");
            assert_eq!(u.state, TrackState::Tracking, "frame {k}");
            let expected = [80.0 + 2.0 * k as f32, 60.0 + k as f32];
            assert!(
                (u.point[0] - expected[0]).abs() < 0.5 && (u.point[1] - expected[1]).abs() < 0.5,
                "frame {k}: {:?} vs {expected:?}",
                u.point
            );
            assert!(u.quality > 0.5, "quality {}", u.quality);
        }
    }

    #[test]
    fn a_point_moving_down_exits_through_the_bottom() {
        let big = texture(400, 600, 5);
        let (w, h) = (160, 120);
        let mut y = 300;
        let (mut tr, _) = PointTracker::start(
            TrackerConfig::default(),
            view(&big, 100, y, w, h),
            [80.0, 70.0],
        )
        .expect("start");
        let mut last = None;
        for _ in 0..20 {
            y -= 6;
            let u = tr
                .step(view(&big, 100, y, w, h), MotionHint::Unknown)
                .expect("step");
            if u.state != TrackState::Tracking {
                last = Some(u);
                break;
            }
        }
        let u = last.expect("the point leaves within 20 frames");
        assert_eq!(u.state, TrackState::Exited(Edge::Bottom), "{u:?}");
        assert!(u.point[1] > h as f32 - 0.5 && (u.point[0] - 80.0).abs() < 1.0);
    }

    #[test]
    fn a_point_moving_left_leaves_the_frame() {
        let big = texture(600, 300, 9);
        let (w, h) = (160, 120);
        let mut x = 100;
        let (mut tr, _) = PointTracker::start(
            TrackerConfig::default(),
            view(&big, x, 90, w, h),
            [30.0, 60.0],
        )
        .expect("start");
        let mut end = None;
        for _ in 0..20 {
            x += 5;
            let u = tr
                .step(view(&big, x, 90, w, h), MotionHint::Unknown)
                .expect("step");
            if u.state != TrackState::Tracking {
                end = Some(u.state);
                break;
            }
        }
        assert_eq!(end, Some(TrackState::Exited(Edge::Left)));
    }

    #[test]
    fn an_unrelated_frame_loses_the_track() {
        let a = texture(160, 120, 1);
        let b = texture(160, 120, 2);
        let (mut tr, _) =
            PointTracker::start(TrackerConfig::default(), a, [80.0, 60.0]).expect("start");
        let u = tr.step(b, MotionHint::Unknown).expect("step");
        assert!(matches!(u.state, TrackState::Lost(_)), "{u:?}");
        assert_eq!(u.quality, 0.0);
    }

    #[test]
    fn a_bare_point_cannot_start() {
        let flat = Mat::new_rows_cols_with_default(
            120,
            160,
            opencv::core::CV_8UC1,
            opencv::core::Scalar::all(90.0),
        )
        .expect("flat");
        let (_, u) =
            PointTracker::start(TrackerConfig::default(), flat, [80.0, 60.0]).expect("start");
        assert!(matches!(
            u.state,
            TrackState::Lost(LossCause::NoTexture { .. })
        ));
    }

    #[test]
    fn zoom_is_followed_with_scale() {
        // Zoom in about (100, 80) by 4% per frame: the point (110, 86) moves away from
        // the centre by 4% of its offset.
        let base = texture(200, 160, 21);
        let centre = (100.0_f32, 80.0_f32);
        let mut p = [110.0_f32, 86.0_f32];
        let (mut tr, _) =
            PointTracker::start(TrackerConfig::default(), base.clone(), p).expect("start");
        let mut s = 1.0_f64;
        for k in 1..=8 {
            s *= 1.04;
            let m = imgproc::get_rotation_matrix_2d(
                opencv::core::Point2f::new(centre.0, centre.1),
                0.0,
                s,
            )
            .expect("matrix");
            let mut zoomed = Mat::default();
            imgproc::warp_affine_def(&base, &mut zoomed, &m, Size::new(200, 160)).expect("warp");
            p = [
                centre.0 + (110.0 - centre.0) * s as f32,
                centre.1 + (86.0 - centre.1) * s as f32,
            ];
            let u = tr.step(zoomed, MotionHint::Forward).expect("step");
            assert_eq!(u.state, TrackState::Tracking, "frame {k}");
            assert!(
                (u.point[0] - p[0]).abs() < 1.0 && (u.point[1] - p[1]).abs() < 1.0,
                "frame {k}: {:?} vs {p:?}",
                u.point
            );
        }
    }

    #[test]
    fn a_turn_moves_pixels_along_the_rotation_model() {
        let c = Point2f::new(111.5, 111.5);
        let f = 112.0;
        // The principal point moves by f * tan(yaw), rows stay on the horizon.
        let p = rotate_pixel(Point2f::new(111.5, 111.5), 10f32.to_radians(), f, c);
        assert!((p.x - (111.5 + f * 10f32.to_radians().tan())).abs() < 1e-3);
        assert!((p.y - 111.5).abs() < 1e-4);
        // Off-axis rows move vertically: cos(b) / cos(b + yaw).
        let q = rotate_pixel(Point2f::new(11.5, 200.0), 15f32.to_radians(), f, c);
        let b = (-100.0f32 / f).atan();
        let expected_y = 111.5 + 88.5 * b.cos() / (b + 15f32.to_radians()).cos();
        assert!((q.y - expected_y).abs() < 1e-3, "{q:?}");
        // Turning back undoes the turn.
        let back = rotate_pixel(q, -15f32.to_radians(), f, c);
        assert!((back.x - 11.5).abs() < 1e-3 && (back.y - 200.0).abs() < 1e-3);
    }

    #[test]
    fn a_turn_hint_finds_large_rotations() {
        // A 20 degree turn to the left of a camera with a 90 degree HFOV: about 40 px
        // at the centre, beyond what plain pyramidal LK recovers on a fine texture.
        let (w, h) = (224, 160);
        let prev = texture(w, h, 31);
        let f = 112.0;
        let c = Point2f::new(111.5, 79.5);
        let yaw = 20f32.to_radians();
        let mut map_x =
            Mat::new_rows_cols_with_default(h, w, opencv::core::CV_32FC1, 0.into()).expect("map");
        let mut map_y = map_x.clone();
        for y in 0..h {
            for x in 0..w {
                let src = rotate_pixel(Point2f::new(x as f32, y as f32), -yaw, f, c);
                *map_x.at_2d_mut::<f32>(y, x).expect("x") = src.x;
                *map_y.at_2d_mut::<f32>(y, x).expect("y") = src.y;
            }
        }
        let mut cur = Mat::default();
        imgproc::remap(
            &prev,
            &mut cur,
            &map_x,
            &map_y,
            imgproc::INTER_LINEAR,
            opencv::core::BORDER_REFLECT_101,
            opencv::core::Scalar::default(),
        )
        .expect("remap");
        let p = Point2f::new(60.0, 110.0);
        let expected = rotate_pixel(p, yaw, f, c);
        let cfg = TrackerConfig {
            blur_sigma_px: 0.0,
            ..TrackerConfig::default()
        };
        let (mut tr, _) = PointTracker::start(cfg, prev, [p.x, p.y]).expect("start");
        let u = tr
            .step(
                cur,
                MotionHint::Turn {
                    left: true,
                    focal_px: f,
                },
            )
            .expect("step");
        assert_eq!(u.state, TrackState::Tracking, "{u:?}");
        assert!(
            (u.point[0] - expected.x).abs() < 0.5 && (u.point[1] - expected.y).abs() < 0.5,
            "{u:?} vs {expected:?}"
        );
    }

    /// Warps `img` by `motion` (the new frame of a camera that moved so).
    fn warp(img: &Mat, motion: Motion) -> Mat {
        let (w, h) = (img.cols(), img.rows());
        let c = Point2f::new(w as f32 * 0.5 - 0.5, h as f32 * 0.5 - 0.5);
        let mut map_x =
            Mat::new_rows_cols_with_default(h, w, opencv::core::CV_32FC1, 0.into()).expect("map");
        let mut map_y = map_x.clone();
        for y in 0..h {
            for x in 0..w {
                let src = motion.apply(Point2f::new(x as f32, y as f32), c, true);
                *map_x.at_2d_mut::<f32>(y, x).expect("x") = src.x;
                *map_y.at_2d_mut::<f32>(y, x).expect("y") = src.y;
            }
        }
        let mut out = Mat::default();
        imgproc::remap(
            img,
            &mut out,
            &map_x,
            &map_y,
            imgproc::INTER_LINEAR,
            opencv::core::BORDER_REFLECT_101,
            opencv::core::Scalar::default(),
        )
        .expect("remap");
        out
    }

    #[test]
    fn ground_plane_flow_is_followed_to_the_bottom_exit() {
        // A textured floor seen by a level camera (f = 112 px, 1.25 m high) that
        // steps 0.25 m forward per frame: rate = 0.25 / (112 * 1.25).
        let rate = 0.25 / (112.0 * 1.25);
        let (w, h) = (224, 224);
        let mut frame = texture(w, h, 77);
        let c = Point2f::new(111.5, 111.5);
        let mut truth = Point2f::new(120.0, 170.0);
        let (mut tr, _) =
            PointTracker::start(TrackerConfig::default(), frame.clone(), [truth.x, truth.y])
                .expect("start");
        let m = Motion::Ground { rate };
        for k in 1..=12 {
            frame = warp(&frame, m);
            truth = m.apply(truth, c, false);
            let u = tr.step(frame.clone(), MotionHint::Forward).expect("step");
            if truth.y > h as f32 - 0.5 {
                assert_eq!(
                    u.state,
                    TrackState::Exited(Edge::Bottom),
                    "frame {k}: {u:?}"
                );
                return;
            }
            assert_eq!(u.state, TrackState::Tracking, "frame {k}: {u:?}");
            assert!(
                dist(Point2f::new(u.point[0], u.point[1]), truth) < 1.0,
                "frame {k}: {:?} vs {truth:?}",
                u.point
            );
        }
        panic!("the point never reached the bottom");
    }
}
