//! Global (whole-view) descriptors behind the [`PlaceDescriptor`] trait.
//!
//! - [`BowOrb`] (backend `bow-orb`, no weights): a bag of binary words over the view's
//!   ORB descriptors (tf-idf, Hellinger-normalised) concatenated with a coarse
//!   colour/layout signature (a 4x3 grid of standardised colour statistics). The
//!   vocabulary, idf weights and colour statistics are a small file shipped under
//!   `assets/` and regenerated bit-for-bit by [`Vocabulary::build_from_frames`] over
//!   train-scene renders (`crates/navi-eval/examples/place_vocab.rs`).
//! - [`OnnxDescriptor`] (backend `onnx:<name>`): a user-supplied VPR model (CosPlace,
//!   EigenPlaces, ...) taking f32 `[1,3,H,W]` ImageNet-normalised RGB and giving `[1,D]`.
//!
//! Every descriptor is L2-normalised, so the dot product is the cosine similarity.

use crate::PlaceError;
use crate::features::{LocalFeatures, ORB_BYTES, Orb, hamming, orb_from_bytes, orb_to_bytes};
use navi_domain::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

/// What a descriptor backend sees of one view: the working-resolution image and its
/// ORB features (computed once, shared with verification).
pub struct ViewInput<'a> {
    pub rgb: &'a RgbImage,
    pub orb: &'a LocalFeatures,
}

/// A global place descriptor backend.
pub trait PlaceDescriptor: Send + Sync {
    /// The backend id; part of the cache key and of every visit descriptor.
    fn backend(&self) -> &str;
    /// An L2-normalised descriptor of one view. Blocking CPU work.
    fn describe(&self, view: &ViewInput<'_>) -> Result<Vec<f32>, PlaceError>;
}

pub fn l2_normalise(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 1e-12 {
        for x in v.iter_mut() {
            *x /= n;
        }
    }
}

pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

// ---- colour / layout signature ----

/// Grid of the colour signature: columns x rows.
pub const GRID_COLS: usize = 4;
pub const GRID_ROWS: usize = 3;
const CELL_FEATURES: usize = 4;
pub const COLOUR_DIMS: usize = GRID_COLS * GRID_ROWS * CELL_FEATURES;

/// Raw (unstandardised) colour statistics per grid cell: mean intensity, two
/// opponent-colour means and the intensity standard deviation.
pub fn colour_raw(img: &RgbImage) -> Vec<f32> {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut out = vec![0.0f32; COLOUR_DIMS];
    for gy in 0..GRID_ROWS {
        for gx in 0..GRID_COLS {
            let (x0, x1) = (
                gx * w / GRID_COLS,
                ((gx + 1) * w / GRID_COLS).max(gx * w / GRID_COLS + 1),
            );
            let (y0, y1) = (
                gy * h / GRID_ROWS,
                ((gy + 1) * h / GRID_ROWS).max(gy * h / GRID_ROWS + 1),
            );
            let (mut si, mut so1, mut so2, mut sii, mut n) = (0f64, 0f64, 0f64, 0f64, 0f64);
            for y in y0..y1.min(h) {
                let row = &img.data[y * w * 3..(y + 1) * w * 3];
                for x in x0..x1.min(w) {
                    let (r, g, b) = (
                        row[x * 3] as f64,
                        row[x * 3 + 1] as f64,
                        row[x * 3 + 2] as f64,
                    );
                    let i = (r + g + b) / 3.0;
                    si += i;
                    sii += i * i;
                    so1 += r - b;
                    so2 += g - (r + b) * 0.5;
                    n += 1.0;
                }
            }
            let n = n.max(1.0);
            let mean = si / n;
            let var = (sii / n - mean * mean).max(0.0);
            let c = (gy * GRID_COLS + gx) * CELL_FEATURES;
            out[c] = mean as f32;
            out[c + 1] = (so1 / n) as f32;
            out[c + 2] = (so2 / n) as f32;
            out[c + 3] = var.sqrt() as f32;
        }
    }
    out
}

// ---- vocabulary ----

const VOCAB_MAGIC: &[u8; 8] = b"NAVIVOC1";

/// Binary words, idf weights and colour statistics of the `bow-orb` backend.
#[derive(Debug, Clone, PartialEq)]
pub struct Vocabulary {
    pub words: Vec<Orb>,
    pub idf: Vec<f32>,
    pub colour_mean: Vec<f32>,
    pub colour_std: Vec<f32>,
}

/// The shipped vocabulary (`assets/bow_orb_v1.bin`, built by `examples/place_vocab.rs`).
pub const SHIPPED_VOCABULARY: &[u8] = include_bytes!("../assets/bow_orb_v1.bin");

/// Parameters of the shipped vocabulary build.
pub const VOCAB_WORDS: usize = 128;
pub const VOCAB_SEED: u64 = 2026;
pub const VOCAB_SCENES: u64 = 24;
pub const VOCAB_VIEWS_PER_SCENE: usize = 10;

impl Vocabulary {
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        out.extend_from_slice(VOCAB_MAGIC);
        out.extend_from_slice(&(self.words.len() as u32).to_le_bytes());
        out.extend_from_slice(&(COLOUR_DIMS as u32).to_le_bytes());
        for w in &self.words {
            orb_to_bytes(w, &mut out);
        }
        for v in self
            .idf
            .iter()
            .chain(&self.colour_mean)
            .chain(&self.colour_std)
        {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn from_bytes(b: &[u8]) -> Result<Vocabulary, PlaceError> {
        let bad = |r: &str| PlaceError::Internal(format!("vocabulary file: {r}"));
        if b.len() < 16 || &b[..8] != VOCAB_MAGIC {
            return Err(bad("bad magic"));
        }
        let k = u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize;
        let c = u32::from_le_bytes([b[12], b[13], b[14], b[15]]) as usize;
        if c != COLOUR_DIMS || k == 0 || k > 65_536 {
            return Err(bad("unexpected dimensions"));
        }
        let need = 16 + k * ORB_BYTES + (k + 2 * c) * 4;
        if b.len() != need {
            return Err(bad("wrong length"));
        }
        let words = (0..k)
            .map(|i| orb_from_bytes(&b[16 + i * ORB_BYTES..16 + (i + 1) * ORB_BYTES]))
            .collect();
        let floats: Vec<f32> = b[16 + k * ORB_BYTES..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Vocabulary {
            words,
            idf: floats[..k].to_vec(),
            colour_mean: floats[k..k + c].to_vec(),
            colour_std: floats[k + c..].to_vec(),
        })
    }

    pub fn shipped() -> Result<Vocabulary, PlaceError> {
        Self::from_bytes(SHIPPED_VOCABULARY)
    }

    /// The nearest word of `d`.
    pub fn word(&self, d: &Orb) -> usize {
        let mut best = (u32::MAX, 0usize);
        for (i, w) in self.words.iter().enumerate() {
            let h = hamming(d, w);
            if h < best.0 {
                best = (h, i);
            }
        }
        best.1
    }

    /// Binary k-means ("k-majority") over `descriptors` of `images` training images,
    /// deterministic for a given seed; idf over images; colour statistics over views.
    pub fn build(per_image: &[Vec<Orb>], colour: &[Vec<f32>], k: usize, seed: u64) -> Vocabulary {
        let all: Vec<Orb> = per_image.iter().flatten().copied().collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut words: Vec<Orb> = Vec::with_capacity(k);
        let mut tries = 0;
        while words.len() < k && !all.is_empty() && tries < k * 100 {
            tries += 1;
            let d = all[rng.random_range(0..all.len())];
            if !words.contains(&d) {
                words.push(d);
            }
        }
        let mut assign = vec![0usize; all.len()];
        for _ in 0..10 {
            let vocab = Vocabulary {
                words: words.clone(),
                idf: Vec::new(),
                colour_mean: Vec::new(),
                colour_std: Vec::new(),
            };
            for (a, d) in assign.iter_mut().zip(&all) {
                *a = vocab.word(d);
            }
            let mut counts = vec![[0u32; 256]; words.len()];
            let mut sizes = vec![0u32; words.len()];
            for (a, d) in assign.iter().zip(&all) {
                sizes[*a] += 1;
                for bit in 0..256 {
                    if d[bit / 64] >> (bit % 64) & 1 == 1 {
                        counts[*a][bit] += 1;
                    }
                }
            }
            for (w, (c, s)) in words.iter_mut().zip(counts.iter().zip(&sizes)) {
                if *s == 0 {
                    continue;
                }
                let mut nw = [0u64; 4];
                for bit in 0..256 {
                    if c[bit] * 2 > *s {
                        nw[bit / 64] |= 1 << (bit % 64);
                    }
                }
                *w = nw;
            }
        }
        let vocab = Vocabulary {
            words,
            idf: Vec::new(),
            colour_mean: Vec::new(),
            colour_std: Vec::new(),
        };
        let mut df = vec![0u32; vocab.words.len()];
        for img in per_image {
            let mut seen = vec![false; vocab.words.len()];
            for d in img {
                seen[vocab.word(d)] = true;
            }
            for (c, s) in df.iter_mut().zip(seen) {
                *c += s as u32;
            }
        }
        let n = per_image.len().max(1) as f32;
        let idf = df
            .iter()
            .map(|&c| (n / (c as f32 + 1.0)).ln().max(0.05))
            .collect();
        let mut mean = vec![0f64; COLOUR_DIMS];
        let mut sq = vec![0f64; COLOUR_DIMS];
        for c in colour {
            for i in 0..COLOUR_DIMS {
                mean[i] += c[i] as f64;
                sq[i] += (c[i] as f64) * (c[i] as f64);
            }
        }
        let m = colour.len().max(1) as f64;
        let colour_mean: Vec<f32> = mean.iter().map(|s| (s / m) as f32).collect();
        let colour_std = mean
            .iter()
            .zip(&sq)
            .map(|(s, q)| ((q / m - (s / m) * (s / m)).max(0.0).sqrt() as f32).max(1.0))
            .collect();
        Vocabulary {
            idf,
            colour_mean,
            colour_std,
            ..vocab
        }
    }

    /// Builds the vocabulary from `frames`: the shipped file is this over
    /// [`VOCAB_VIEWS_PER_SCENE`] renders of each of [`VOCAB_SCENES`] train scenes from
    /// [`VOCAB_SEED`] (`navi_eval::place::vocabulary_from_train`).
    pub fn build_from_frames(frames: &[RgbImage]) -> Result<Vocabulary, PlaceError> {
        let mut per_image = Vec::with_capacity(frames.len());
        let mut colour = Vec::with_capacity(frames.len());
        // Fixed here (not the visit default) so that the shipped file stays valid.
        let params = crate::features::OrbParams {
            max_keypoints: 300,
            fast_threshold: 12,
            levels: 6,
        };
        for f in frames {
            let work = crate::features::work_image(f, crate::visit::WORK_MAX_SIDE_PX)?;
            per_image.push(crate::features::orb(&work.gray, &params)?.descriptors);
            colour.push(colour_raw(&work.rgb_small));
        }
        Ok(Self::build(&per_image, &colour, VOCAB_WORDS, VOCAB_SEED))
    }
}

/// The no-weights default backend: bag of binary words + colour/layout signature.
pub struct BowOrb {
    vocab: Vocabulary,
}

impl BowOrb {
    pub const BACKEND: &'static str = "bow-orb";

    pub fn new(vocab: Vocabulary) -> Self {
        BowOrb { vocab }
    }

    pub fn shipped() -> Result<Self, PlaceError> {
        Ok(BowOrb::new(Vocabulary::shipped()?))
    }

    pub fn dims(&self) -> usize {
        self.vocab.words.len() + COLOUR_DIMS
    }
}

impl PlaceDescriptor for BowOrb {
    fn backend(&self) -> &str {
        Self::BACKEND
    }

    fn describe(&self, view: &ViewInput<'_>) -> Result<Vec<f32>, PlaceError> {
        let k = self.vocab.words.len();
        let mut bow = vec![0f32; k];
        for d in &view.orb.descriptors {
            bow[self.vocab.word(d)] += 1.0;
        }
        for (b, idf) in bow.iter_mut().zip(&self.vocab.idf) {
            *b = (*b * idf).sqrt();
        }
        l2_normalise(&mut bow);
        let mut col = colour_raw(view.rgb);
        for ((c, m), s) in col
            .iter_mut()
            .zip(&self.vocab.colour_mean)
            .zip(&self.vocab.colour_std)
        {
            *c = (*c - m) / s;
        }
        l2_normalise(&mut col);
        // Equal weight: the cosine of the whole is the mean of the two cosines.
        let half = std::f32::consts::FRAC_1_SQRT_2;
        Ok(bow.iter().chain(&col).map(|v| v * half).collect())
    }
}

/// A user-supplied VPR model: f32 `[1,3,H,W]` ImageNet-normalised RGB in, `[1,D]` out.
pub struct OnnxDescriptor {
    backend: String,
    session: Mutex<ort::session::Session>,
    input_name: String,
    width: u32,
    height: u32,
    max_dims: usize,
}

const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

impl OnnxDescriptor {
    /// Loads `model` (bytes); `name` labels the backend (`onnx:<name>`), `width` x
    /// `height` is the model's input size, `max_dims` bounds the output.
    pub fn from_memory(
        model: &[u8],
        name: &str,
        width: u32,
        height: u32,
        max_dims: usize,
    ) -> Result<Self, PlaceError> {
        let session = navi_vision::onnx::session_from_memory(model, 1)
            .map_err(|e| PlaceError::Model(e.to_string()))?;
        let input_name = session
            .inputs()
            .first()
            .map(|i| i.name().to_string())
            .ok_or_else(|| PlaceError::Model("model has no input".into()))?;
        if width == 0 || height == 0 || width > 1024 || height > 1024 {
            return Err(PlaceError::Model(format!(
                "model input {width}x{height} outside 1..=1024"
            )));
        }
        Ok(OnnxDescriptor {
            backend: format!("onnx:{name}"),
            session: Mutex::new(session),
            input_name,
            width,
            height,
            max_dims,
        })
    }

    fn tensor(&self, img: &RgbImage) -> Result<Vec<f32>, PlaceError> {
        let (w, h) = (self.width as usize, self.height as usize);
        let (sw, sh) = (img.width as usize, img.height as usize);
        let mut out = vec![0f32; 3 * w * h];
        // Nearest-neighbour resampling (the model sees a few hundred pixels a side).
        for y in 0..h {
            let sy = (y * sh / h).min(sh - 1);
            for x in 0..w {
                let sx = (x * sw / w).min(sw - 1);
                let p = &img.data[(sy * sw + sx) * 3..(sy * sw + sx) * 3 + 3];
                for c in 0..3 {
                    out[c * w * h + y * w + x] =
                        (p[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
                }
            }
        }
        Ok(out)
    }
}

impl PlaceDescriptor for OnnxDescriptor {
    fn backend(&self) -> &str {
        &self.backend
    }

    fn describe(&self, view: &ViewInput<'_>) -> Result<Vec<f32>, PlaceError> {
        let data = self.tensor(view.rgb)?;
        let shape = [1usize, 3, self.height as usize, self.width as usize];
        let input = ort::value::Tensor::from_array((shape, data))
            .map_err(|e| PlaceError::Model(e.to_string()))?;
        let mut session = self
            .session
            .lock()
            .map_err(|_| PlaceError::Internal("model session poisoned".into()))?;
        let outputs = session
            .run(ort::inputs![self.input_name.as_str() => input])
            .map_err(|e| PlaceError::Model(e.to_string()))?;
        let (_, out) = outputs[0]
            .try_extract_tensor::<f32>()
            .map_err(|e| PlaceError::Model(e.to_string()))?;
        if out.is_empty() || out.len() > self.max_dims {
            return Err(PlaceError::Model(format!(
                "model output has {} values (1..={})",
                out.len(),
                self.max_dims
            )));
        }
        if out.iter().any(|v| !v.is_finite()) {
            return Err(PlaceError::Model("model output is not finite".into()));
        }
        let mut v = out.to_vec();
        l2_normalise(&mut v);
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_vocabulary_parses_and_round_trips() {
        let v = Vocabulary::shipped().expect("shipped vocabulary");
        assert_eq!(v.words.len(), VOCAB_WORDS);
        assert_eq!(Vocabulary::from_bytes(&v.to_bytes()).expect("parse"), v);
        assert!(Vocabulary::from_bytes(b"NAVIVOC1 garbage").is_err());
    }

    #[test]
    fn colour_signature_sees_layout() {
        let mut data = vec![0u8; 40 * 30 * 3];
        for y in 0..30 {
            for x in 20..40 {
                data[(y * 40 + x) * 3] = 255;
            }
        }
        let img = RgbImage::new(40, 30, data).expect("img");
        let c = colour_raw(&img);
        assert_eq!(c.len(), COLOUR_DIMS);
        // left half dark, right half red
        assert_eq!(c[0], 0.0);
        assert!(c[(GRID_COLS - 1) * CELL_FEATURES + 1] > 200.0);
    }
}
