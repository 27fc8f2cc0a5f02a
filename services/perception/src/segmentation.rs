//! From class scores to answers: softmax, bilinear upsampling to the request image,
//! the per-pixel label map, and instances as connected components of one class.

use crate::PerceptionError;
use crate::backend::BoxPx;
use crate::mask::Mask;
use opencv::core::{CV_32S, Mat, MatTraitConst, MatTraitConstManual};
use opencv::imgproc;

/// In-place softmax over `classes` planes of `plane` values each (`[C, H*W]`).
pub fn softmax_planes(scores: &mut [f32], classes: usize, plane: usize) {
    for p in 0..plane {
        let mut max = f32::NEG_INFINITY;
        for c in 0..classes {
            max = max.max(scores[c * plane + p]);
        }
        let mut sum = 0.0f32;
        for c in 0..classes {
            let e = (scores[c * plane + p] - max).exp();
            scores[c * plane + p] = e;
            sum += e;
        }
        let inv = 1.0 / sum;
        for c in 0..classes {
            scores[c * plane + p] *= inv;
        }
    }
}

/// `e^x` for `x <= 0` (softmax after subtracting the maximum), to about 1e-5
/// relative: 2^(x log2 e) split into an integer power (built in the exponent bits)
/// and a degree-6 polynomial for the fraction. Branch-free, so the per-pixel loop
/// vectorises; libm's `expf` was most of the post-processing time.
#[inline]
fn exp_nonpositive(x: f32) -> f32 {
    let t = (x * std::f32::consts::LOG2_E).max(-126.0);
    let n = t.floor();
    let f = t - n; // [0, 1)
    // 2^f on [0, 1): Taylor-like minimax coefficients of e^(f ln 2).
    let p = 1.0
        + f * (0.693_147_2
            + f * (0.240_226_5
                + f * (0.055_504_11
                    + f * (0.009_618_129 + f * (0.001_333_355_8 + f * 0.000_154_035_3)))));
    f32::from_bits((((n as i32) + 127) as u32) << 23) * p
}

/// Softmax of one vector.
pub fn softmax(v: &[f32]) -> Vec<f32> {
    let max = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = v.iter().map(|x| (x - max).exp()).collect();
    let sum: f32 = e.iter().sum();
    e.iter().map(|x| x / sum).collect()
}

/// `[C, P]` planar to `[P, C]` interleaved.
fn interleave(planar: &[f32], classes: usize, plane: usize) -> Vec<f32> {
    let mut out = vec![0f32; plane * classes];
    for c in 0..classes {
        for (p, v) in planar[c * plane..(c + 1) * plane].iter().enumerate() {
            out[p * classes + c] = *v;
        }
    }
    out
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
        let mut inter = interleave(logits, classes, h * w);
        for px in inter.chunks_exact_mut(classes) {
            let max = px.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0;
            for v in px.iter_mut() {
                *v = exp_nonpositive(*v - max);
                sum += *v;
            }
            let inv = 1.0 / sum;
            px.iter_mut().for_each(|v| *v *= inv);
        }
        Self::upsample(&inter, classes, h, w, out_w, out_h)
    }

    /// From class probabilities `probs` (`[C, h, w]`, planar) at the model's
    /// resolution, upsampled bilinearly (half-pixel centres) to `out_w` x `out_h`.
    /// `classes` must be at most 256.
    pub fn from_probs(
        probs: &[f32],
        classes: usize,
        h: usize,
        w: usize,
        out_w: u32,
        out_h: u32,
    ) -> LabelMap {
        Self::upsample(
            &interleave(probs, classes, h * w),
            classes,
            h,
            w,
            out_w,
            out_h,
        )
    }

    /// Separable bilinear upsampling of interleaved (`[h, w, C]`) probabilities, then
    /// the argmax: per output row the two source rows are blended once, then each
    /// pixel blends two class vectors.
    fn upsample(
        inter: &[f32],
        classes: usize,
        h: usize,
        w: usize,
        out_w: u32,
        out_h: u32,
    ) -> LabelMap {
        let (ow, oh) = (out_w as usize, out_h as usize);
        let xs = taps(w, ow);
        let ys = taps(h, oh);
        let mut labels = vec![0u8; ow * oh];
        let mut confidence = vec![0f32; ow * oh];
        let row_len = w * classes;
        let mut row = vec![0f32; row_len];
        let mut px = vec![0f32; classes];
        for (oy, &(y0, y1, fy)) in ys.iter().enumerate() {
            let r0 = &inter[y0 * row_len..][..row_len];
            let r1 = &inter[y1 * row_len..][..row_len];
            for ((o, a), b) in row.iter_mut().zip(r0).zip(r1) {
                *o = a + fy * (b - a);
            }
            for (ox, &(x0, x1, fx)) in xs.iter().enumerate() {
                let a = &row[x0 * classes..][..classes];
                let b = &row[x1 * classes..][..classes];
                for ((o, a), b) in px.iter_mut().zip(a).zip(b) {
                    *o = a + fx * (b - a);
                }
                let (mut best, mut best_p) = (0usize, f32::NEG_INFINITY);
                for (k, p) in px.iter().enumerate() {
                    if *p > best_p {
                        best = k;
                        best_p = *p;
                    }
                }
                labels[oy * ow + ox] = best as u8;
                confidence[oy * ow + ox] = best_p;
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

    #[test]
    fn logits_and_probabilities_give_the_same_map() {
        let logits: Vec<f32> = (0..3 * 5 * 7)
            .map(|i| ((i * 37 % 11) as f32) * 0.3)
            .collect();
        let mut probs = logits.clone();
        softmax_planes(&mut probs, 3, 35);
        let a = LabelMap::from_logits(&logits, 3, 5, 7, 13, 9);
        let b = LabelMap::from_probs(&probs, 3, 5, 7, 13, 9);
        assert_eq!(a.labels, b.labels);
        for (x, y) in a.confidence.iter().zip(&b.confidence) {
            assert!((x - y).abs() < 1e-5);
        }
        // Same size: the identity (every tap on a source pixel).
        let same = LabelMap::from_probs(&probs, 3, 5, 7, 7, 5);
        for p in 0..35 {
            let best = (0..3)
                .max_by(|i, j| probs[i * 35 + p].total_cmp(&probs[j * 35 + p]))
                .expect("class");
            assert_eq!(same.labels[p] as usize, best);
            assert!((same.confidence[p] - probs[best * 35 + p]).abs() < 1e-6);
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
