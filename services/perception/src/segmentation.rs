//! From class scores to answers: softmax, bilinear upsampling to the request image,
//! the per-pixel label map, and instances as connected components of one class.

use crate::PerceptionError;
use crate::backend::BoxPx;
use crate::mask::Mask;
use opencv::core::{CV_32S, Mat, MatTraitConst, MatTraitConstManual};
use opencv::imgproc;

/// In-place softmax over `classes` planes of `plane` values each (`[C, H*W]`).
/// Pixels go in tiles small enough to stay in cache across the three passes, and
/// every inner loop runs over contiguous pixels of one plane (so it vectorises).
pub fn softmax_planes(scores: &mut [f32], classes: usize, plane: usize) {
    const TILE: usize = 256;
    let mut max = [0f32; TILE];
    let mut sum = [0f32; TILE];
    let mut start = 0;
    while start < plane {
        let n = TILE.min(plane - start);
        let (max, sum) = (&mut max[..n], &mut sum[..n]);
        max.fill(f32::NEG_INFINITY);
        sum.fill(0.0);
        for c in 0..classes {
            let row = &scores[c * plane + start..][..n];
            for (m, v) in max.iter_mut().zip(row) {
                *m = m.max(*v);
            }
        }
        for c in 0..classes {
            let row = &mut scores[c * plane + start..][..n];
            for ((v, m), s) in row.iter_mut().zip(max.iter()).zip(sum.iter_mut()) {
                *v = exp_nonpositive(*v - m);
                *s += *v;
            }
        }
        sum.iter_mut().for_each(|s| *s = 1.0 / *s);
        for c in 0..classes {
            let row = &mut scores[c * plane + start..][..n];
            for (v, s) in row.iter_mut().zip(sum.iter()) {
                *v *= s;
            }
        }
        start += n;
    }
}

/// `e^x` for `x <= 0` (softmax after subtracting the maximum), to about 1e-5
/// relative: 2^(x log2 e) split into an integer power, built in the exponent bits,
/// and a degree-6 polynomial for the fraction in [-1/2, 1/2]. The integer comes from
/// the 1.5 * 2^23 rounding trick rather than a float-to-int cast, so the loops that
/// call it vectorise; libm's `expf` was most of the post-processing time.
#[inline]
fn exp_nonpositive(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23
    let t = (x * std::f32::consts::LOG2_E).max(-126.0);
    let r = t + ROUND;
    let n = r - ROUND; // round(t)
    let f = t - n; // [-0.5, 0.5]
    let ni = r.to_bits() as i32 - ROUND.to_bits() as i32;
    let p = 1.0
        + f * (std::f32::consts::LN_2
            + f * (0.240_226_5
                + f * (0.055_504_11
                    + f * (0.009_618_129 + f * (0.001_333_355_8 + f * 0.000_154_035_3)))));
    f32::from_bits(((ni + 127) as u32) << 23) * p
}

/// Softmax of one vector.
pub fn softmax(v: &[f32]) -> Vec<f32> {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = v.iter().map(|x| (x - max).exp()).collect();
    let sum: f32 = e.iter().sum();
    e.iter().map(|x| x / sum).collect()
}

/// The winning class of every pixel of the request image and its probability.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelMap {
    pub width: u32,
    pub height: u32,
    /// Class index per pixel, row-major.
    pub labels: Vec<u8>,
    /// Probability of that class per pixel.
    pub confidence: Vec<f32>,
}

/// Source sample positions of a half-pixel-centred bilinear resize along one axis.
fn taps(src: usize, dst: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f32 / dst as f32;
    (0..dst)
        .map(|d| {
            let s = ((d as f32 + 0.5) * scale - 0.5).clamp(0.0, (src - 1) as f32);
            let i0 = s.floor() as usize;
            let i1 = (i0 + 1).min(src - 1);
            (i0, i1, s - i0 as f32)
        })
        .collect()
}

impl LabelMap {
    /// From class logits (`[C, h, w]`, planar) at the model's resolution: softmax per
    /// pixel, then as [`LabelMap::from_probs`].
    pub fn from_logits(
        logits: &[f32],
        classes: usize,
        h: usize,
        w: usize,
        out_w: u32,
        out_h: u32,
    ) -> LabelMap {
        let mut probs = logits.to_vec();
        Self::from_logits_in_place(&mut probs, classes, h, w, out_w, out_h)
    }

    /// [`LabelMap::from_logits`], overwriting `logits` with the probabilities.
    pub fn from_logits_in_place(
        logits: &mut [f32],
        classes: usize,
        h: usize,
        w: usize,
        out_w: u32,
        out_h: u32,
    ) -> LabelMap {
        softmax_planes(logits, classes, h * w);
        Self::from_probs(logits, classes, h, w, out_w, out_h)
    }

    /// From class probabilities `probs` (`[C, h, w]`, planar) at the model's
    /// resolution, upsampled bilinearly (half-pixel centres) to `out_w` x `out_h`,
    /// then the argmax. `classes` must be at most 256.
    ///
    /// Where the four source pixels of an output pixel share their winning class, a
    /// blend with non-negative weights keeps it winning, so only its probability is
    /// blended; the full class vector is blended only along class boundaries.
    pub fn from_probs(
        probs: &[f32],
        classes: usize,
        h: usize,
        w: usize,
        out_w: u32,
        out_h: u32,
    ) -> LabelMap {
        let plane = h * w;
        let mut best = vec![0u8; plane];
        let mut best_p = vec![f32::NEG_INFINITY; plane];
        for c in 0..classes {
            let pl = &probs[c * plane..(c + 1) * plane];
            for ((b, bp), v) in best.iter_mut().zip(best_p.iter_mut()).zip(pl) {
                if *v > *bp {
                    *bp = *v;
                    *b = c as u8;
                }
            }
        }
        let (ow, oh) = (out_w as usize, out_h as usize);
        let xs = taps(w, ow);
        let ys = taps(h, oh);
        let mut labels = vec![0u8; ow * oh];
        let mut confidence = vec![0f32; ow * oh];
        for (oy, &(y0, y1, fy)) in ys.iter().enumerate() {
            for (ox, &(x0, x1, fx)) in xs.iter().enumerate() {
                let idx = [y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1];
                let wt = [
                    (1.0 - fy) * (1.0 - fx),
                    (1.0 - fy) * fx,
                    fy * (1.0 - fx),
                    fy * fx,
                ];
                let l = best[idx[0]];
                let (label, p) = if idx.iter().all(|i| best[*i] == l) {
                    (l, (0..4).map(|k| wt[k] * best_p[idx[k]]).sum())
                } else {
                    let (mut bl, mut bp) = (0u8, f32::NEG_INFINITY);
                    for c in 0..classes {
                        let pl = &probs[c * plane..(c + 1) * plane];
                        let v: f32 = (0..4).map(|k| wt[k] * pl[idx[k]]).sum();
                        if v > bp {
                            bp = v;
                            bl = c as u8;
                        }
                    }
                    (bl, bp)
                };
                labels[oy * ow + ox] = label;
                confidence[oy * ow + ox] = p;
            }
        }
        LabelMap {
            width: out_w,
            height: out_h,
            labels,
            confidence,
        }
    }

    pub fn pixels(&self) -> usize {
        self.labels.len()
    }

    /// The pixels of `class`.
    pub fn mask_of(&self, class: u8) -> Mask {
        Mask::from_pixels(self.width, self.height, &self.labels, |l| *l == class)
    }

    /// Per class: pixel count and summed confidence.
    pub fn class_stats(&self, classes: usize) -> Vec<(usize, f64)> {
        let mut out = vec![(0usize, 0f64); classes];
        for (l, p) in self.labels.iter().zip(&self.confidence) {
            if let Some(s) = out.get_mut(*l as usize) {
                s.0 += 1;
                s.1 += *p as f64;
            }
        }
        out
    }

    /// Connected components (8-connectivity) of `class` with at least `min_area_px`
    /// pixels, largest first: box, mask and mean class probability.
    pub fn instances(
        &self,
        class: u8,
        min_area_px: usize,
    ) -> Result<Vec<Instance>, PerceptionError> {
        let h = self.height as usize;
        if !self.labels.contains(&class) {
            return Ok(Vec::new());
        }
        let binary: Vec<u8> = self
            .labels
            .iter()
            .map(|l| if *l == class { 255 } else { 0 })
            .collect();
        let flat = Mat::from_slice(&binary)?;
        let img = flat.reshape(1, h as i32)?;
        let mut cc = Mat::default();
        let mut stats = Mat::default();
        let mut centroids = Mat::default();
        let n = imgproc::connected_components_with_stats(
            &img,
            &mut cc,
            &mut stats,
            &mut centroids,
            8,
            CV_32S,
        )? as usize;
        let ids = cc.data_typed::<i32>()?;
        // Component 0 is the background.
        let mut sums = vec![0f64; n];
        for (id, p) in ids.iter().zip(&self.confidence) {
            if *id > 0 {
                sums[*id as usize] += *p as f64;
            }
        }
        let mut out = Vec::new();
        for (k, sum) in sums.iter().enumerate().skip(1) {
            let stat =
                |i: i32| -> Result<i32, PerceptionError> { Ok(*stats.at_2d::<i32>(k as i32, i)?) };
            let area = stat(imgproc::CC_STAT_AREA)? as usize;
            if area < min_area_px.max(1) {
                continue;
            }
            let (left, top) = (stat(imgproc::CC_STAT_LEFT)?, stat(imgproc::CC_STAT_TOP)?);
            let (bw, bh) = (
                stat(imgproc::CC_STAT_WIDTH)?,
                stat(imgproc::CC_STAT_HEIGHT)?,
            );
            out.push(Instance {
                box_px: BoxPx {
                    x_min: left as f32,
                    y_min: top as f32,
                    x_max: (left + bw) as f32,
                    y_max: (top + bh) as f32,
                },
                mask: Mask::from_pixels(self.width, self.height, ids, |id| *id == k as i32),
                score: (sum / area as f64) as f32,
                area_px: area,
            });
        }
        out.sort_by_key(|i| std::cmp::Reverse(i.area_px));
        Ok(out)
    }
}

/// One connected region of a class.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    pub box_px: BoxPx,
    pub mask: Mask,
    /// Mean probability of the class over the region.
    pub score: f32,
    pub area_px: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_sums_to_one() {
        let mut s = vec![1.0, 2.0, 3.0, 0.0, 0.0, 0.0];
        softmax_planes(&mut s, 2, 3);
        for p in 0..3 {
            assert!((s[p] + s[3 + p] - 1.0).abs() < 1e-6);
        }
        assert!(s[2] > s[1] && s[1] > s[0]);
        let v = softmax(&[0.0, (3.0f32).ln()]);
        assert!((v[1] - 0.75).abs() < 1e-6);
    }

    #[test]
    fn fast_exp_matches_libm() {
        let mut worst = 0f32;
        for i in 0..=20_000 {
            let x = -(i as f32) * 0.004; // 0 .. -80
            let (a, b) = (exp_nonpositive(x), x.exp());
            worst = worst.max((a - b).abs() / b.max(f32::MIN_POSITIVE));
        }
        assert!(worst < 2e-5, "worst relative error {worst}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!(exp_nonpositive(-200.0) >= 0.0 && exp_nonpositive(-200.0) < 1e-37);
    }

    /// Full bilinear blend of every class at every output pixel, then the argmax.
    fn reference(probs: &[f32], c: usize, h: usize, w: usize, ow: usize, oh: usize) -> LabelMap {
        let (xs, ys) = (taps(w, ow), taps(h, oh));
        let mut labels = Vec::new();
        let mut confidence = Vec::new();
        for &(y0, y1, fy) in &ys {
            for &(x0, x1, fx) in &xs {
                let v = |k: usize| {
                    let p = &probs[k * h * w..];
                    (1.0 - fy) * ((1.0 - fx) * p[y0 * w + x0] + fx * p[y0 * w + x1])
                        + fy * ((1.0 - fx) * p[y1 * w + x0] + fx * p[y1 * w + x1])
                };
                let best = (0..c)
                    .max_by(|a, b| v(*a).total_cmp(&v(*b)))
                    .expect("class");
                labels.push(best as u8);
                confidence.push(v(best));
            }
        }
        LabelMap {
            width: ow as u32,
            height: oh as u32,
            labels,
            confidence,
        }
    }

    #[test]
    fn the_boundary_shortcut_equals_the_full_blend() {
        // Blocky logits (regions with boundaries) plus a little texture.
        let (c, h, w) = (4usize, 9usize, 11usize);
        let logits: Vec<f32> = (0..c * h * w)
            .map(|i| {
                let (k, p) = (i / (h * w), i % (h * w));
                let (y, x) = (p / w, p % w);
                let region = (y / 3 + x / 4) % c;
                (if region == k { 3.0 } else { 0.0 }) + ((i * 37 % 11) as f32) * 0.05
            })
            .collect();
        let mut probs = logits.clone();
        softmax_planes(&mut probs, c, h * w);
        for (ow, oh) in [(22usize, 18usize), (11, 9), (17, 13), (5, 4)] {
            let fast = LabelMap::from_logits(&logits, c, h, w, ow as u32, oh as u32);
            let want = reference(&probs, c, h, w, ow, oh);
            assert_eq!(fast.labels, want.labels, "{ow}x{oh}");
            for (a, b) in fast.confidence.iter().zip(&want.confidence) {
                assert!((a - b).abs() < 1e-5, "{ow}x{oh}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn upsampling_keeps_regions_and_components_are_separate() {
        // 2 classes at 4x4: class 1 in the left column and in the right column.
        let mut p = vec![0f32; 2 * 16];
        for y in 0..4 {
            for x in 0..4 {
                let one = x == 0 || x == 3;
                p[y * 4 + x] = if one { 0.1 } else { 0.9 };
                p[16 + y * 4 + x] = if one { 0.9 } else { 0.1 };
            }
        }
        let m = LabelMap::from_probs(&p, 2, 4, 4, 8, 8);
        assert_eq!((m.width, m.height), (8, 8));
        assert_eq!(m.labels[0], 1);
        assert_eq!(m.labels[3], 0);
        assert_eq!(m.labels[7], 1);
        let inst = m.instances(1, 1).expect("components");
        assert_eq!(inst.len(), 2);
        for i in &inst {
            assert_eq!(i.box_px.y_min, 0.0);
            assert_eq!(i.box_px.y_max, 8.0);
            assert!(i.score > 0.5 && i.score <= 0.9 + 1e-6, "{}", i.score);
            assert_eq!(i.mask.count(), i.area_px);
        }
        let xs: Vec<f32> = inst.iter().map(|i| i.box_px.x_min).collect();
        assert!(xs.contains(&0.0));
        // An area bound above both regions removes them.
        assert!(m.instances(1, 64).expect("cc").is_empty());
        let stats = m.class_stats(2);
        assert_eq!(stats[0].0 + stats[1].0, 64);
    }
}
