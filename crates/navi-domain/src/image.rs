//! Encoded and decoded camera images, with the bounds every service applies.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageEncoding {
    Jpeg,
    Png,
    RawRgb8,
}

/// Bounds on images accepted from the outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLimits {
    pub max_width: u32,
    pub max_height: u32,
    pub max_bytes: usize,
}

impl Default for ImageLimits {
    fn default() -> Self {
        // 4K frames are the largest a robot camera is expected to send.
        ImageLimits {
            max_width: 4096,
            max_height: 4096,
            max_bytes: 16 * 1024 * 1024,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ImageError {
    #[error("image has zero width or height")]
    Empty,
    #[error("image is {width}x{height}, larger than the {max_width}x{max_height} limit")]
    TooLarge {
        width: u32,
        height: u32,
        max_width: u32,
        max_height: u32,
    },
    #[error("image payload is {bytes} bytes, larger than the {max_bytes} byte limit")]
    PayloadTooLarge { bytes: usize, max_bytes: usize },
    #[error("raw rgb8 image of {width}x{height} needs {expected} bytes, got {actual}")]
    SizeMismatch {
        width: u32,
        height: u32,
        expected: usize,
        actual: usize,
    },
    #[error("image header: {0}")]
    Header(#[from] crate::image_header::HeaderError),
    #[error("image declared {declared_w}x{declared_h} but its header says {actual_w}x{actual_h}")]
    DimensionMismatch {
        declared_w: u32,
        declared_h: u32,
        actual_w: u32,
        actual_h: u32,
    },
}

/// An image as it travels: encoded bytes with its declared size.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedImage {
    pub encoding: ImageEncoding,
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl EncodedImage {
    /// Checks the declared size and payload against `limits`. Decoding (and the check
    /// that the decoded size matches) is the job of the vision crate.
    /// For an encoded image, that its header is well formed, of the declared
    /// encoding and of the declared size (`image_header::probe`, pure Rust, no
    /// decoding): what a service that never decodes (reasoning) checks before
    /// passing an image on. Raw images have no header.
    pub fn check_header(&self) -> Result<(), ImageError> {
        if self.encoding == ImageEncoding::RawRgb8 {
            return Ok(());
        }
        let (w, h) = crate::image_header::probe(self.encoding, &self.data)?;
        if (w, h) != (self.width, self.height) {
            return Err(ImageError::DimensionMismatch {
                declared_w: self.width,
                declared_h: self.height,
                actual_w: w,
                actual_h: h,
            });
        }
        Ok(())
    }

    pub fn validate(&self, limits: &ImageLimits) -> Result<(), ImageError> {
        if self.width == 0 || self.height == 0 {
            return Err(ImageError::Empty);
        }
        if self.width > limits.max_width || self.height > limits.max_height {
            return Err(ImageError::TooLarge {
                width: self.width,
                height: self.height,
                max_width: limits.max_width,
                max_height: limits.max_height,
            });
        }
        if self.data.len() > limits.max_bytes {
            return Err(ImageError::PayloadTooLarge {
                bytes: self.data.len(),
                max_bytes: limits.max_bytes,
            });
        }
        if self.encoding == ImageEncoding::RawRgb8 {
            let expected = self.width as usize * self.height as usize * 3;
            if self.data.len() != expected {
                return Err(ImageError::SizeMismatch {
                    width: self.width,
                    height: self.height,
                    expected,
                    actual: self.data.len(),
                });
            }
        }
        Ok(())
    }

    pub fn from_rgb(img: RgbImage) -> Self {
        EncodedImage {
            encoding: ImageEncoding::RawRgb8,
            width: img.width,
            height: img.height,
            data: img.data,
        }
    }
}

/// A decoded 8-bit RGB image, row-major, tightly packed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self, ImageError> {
        if width == 0 || height == 0 {
            return Err(ImageError::Empty);
        }
        let expected = width as usize * height as usize * 3;
        if data.len() != expected {
            return Err(ImageError::SizeMismatch {
                width,
                height,
                expected,
                actual: data.len(),
            });
        }
        Ok(RgbImage {
            width,
            height,
            data,
        })
    }
}

/// One view of a scan, with its yaw relative to the first view (counter-clockwise
/// positive). Relative only: there is no world frame on the agent side.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub image: EncodedImage,
    pub yaw_in_scan_deg: f64,
}

/// The six-view scan taken at one stop.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    pub views: Vec<View>,
}

impl Scan {
    pub const VIEWS: usize = 6;
    pub const VIEW_SPACING_DEG: f64 = 60.0;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(encoding: ImageEncoding, w: u32, h: u32, n: usize) -> EncodedImage {
        EncodedImage {
            encoding,
            width: w,
            height: h,
            data: vec![0; n],
        }
    }

    #[test]
    fn validation_table() {
        let limits = ImageLimits {
            max_width: 100,
            max_height: 100,
            max_bytes: 40_000,
        };
        let cases: Vec<(EncodedImage, Result<(), ImageError>)> = vec![
            (img(ImageEncoding::RawRgb8, 10, 10, 300), Ok(())),
            (
                img(ImageEncoding::RawRgb8, 0, 10, 0),
                Err(ImageError::Empty),
            ),
            (
                img(ImageEncoding::RawRgb8, 10, 10, 299),
                Err(ImageError::SizeMismatch {
                    width: 10,
                    height: 10,
                    expected: 300,
                    actual: 299,
                }),
            ),
            (
                img(ImageEncoding::Jpeg, 101, 10, 5),
                Err(ImageError::TooLarge {
                    width: 101,
                    height: 10,
                    max_width: 100,
                    max_height: 100,
                }),
            ),
            (
                img(ImageEncoding::Png, 10, 10, 40_001),
                Err(ImageError::PayloadTooLarge {
                    bytes: 40_001,
                    max_bytes: 40_000,
                }),
            ),
            (img(ImageEncoding::Jpeg, 10, 10, 17), Ok(())),
        ];
        for (image, expected) in cases {
            assert_eq!(image.validate(&limits), expected, "{image:?}");
        }
    }
}

/// Side of the blocks [`view_signature`] averages over, pixels.
const SIGNATURE_BLOCK_PX: u32 = 8;

/// Mean absolute difference of two view signatures (grey levels of 255) below which
/// they show the same view. A forward step of 0.25 m changes a signature by several
/// levels; sensor noise of standard deviation s changes it by about 0.08 s.
pub const STILL_VIEW_MAD: f32 = 0.5;

/// Block means of the grey image: a small signature of a view that sensor noise
/// barely moves, to tell whether the body moved between two frames.
pub fn view_signature(rgb: &RgbImage) -> Vec<f32> {
    let b = SIGNATURE_BLOCK_PX;
    let (bw, bh) = (rgb.width.div_ceil(b), rgb.height.div_ceil(b));
    let mut sum = vec![0.0f32; (bw * bh) as usize];
    let mut n = vec![0u32; (bw * bh) as usize];
    for (i, px) in rgb.data.chunks_exact(3).enumerate() {
        let (x, y) = (i as u32 % rgb.width, i as u32 / rgb.width);
        let k = ((y / b) * bw + x / b) as usize;
        sum[k] += (f32::from(px[0]) + f32::from(px[1]) + f32::from(px[2])) / 3.0;
        n[k] += 1;
    }
    sum.iter()
        .zip(&n)
        .map(|(s, c)| s / (*c).max(1) as f32)
        .collect()
}

/// Whether two view signatures show the same view (differently sized ones never do).
pub fn same_view(a: &[f32], b: &[f32]) -> bool {
    !a.is_empty()
        && a.len() == b.len()
        && a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f32>() / (a.len() as f32)
            < STILL_VIEW_MAD
}

#[cfg(test)]
mod signature_tests {
    use super::*;

    #[test]
    fn a_view_is_the_same_as_itself_and_not_as_a_shifted_one() {
        let (w, h) = (64u32, 48u32);
        let img = |shift: u32| RgbImage {
            width: w,
            height: h,
            data: (0..w * h)
                .flat_map(|i| {
                    // Stripes as wide as a signature block: a half-block shift
                    // changes every block mean by half the stripe contrast.
                    let v = ((((i % w) + shift) / 8 % 2) * 200) as u8;
                    [v, v, v]
                })
                .collect(),
        };
        let a = view_signature(&img(0));
        assert!(same_view(&a, &view_signature(&img(0))));
        assert!(!same_view(&a, &view_signature(&img(4))));
        assert!(!same_view(&a, &[]));
    }
}
