//! Decoding, validating and encoding images with OpenCV.

use crate::VisionError;
use navi_domain::{EncodedImage, ImageEncoding, ImageError, ImageLimits, RgbImage};
use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Vector, VectorToVec};
use opencv::{imgcodecs, imgproc};

/// The smallest width and height [`decode`] accepts. The services' vision code
/// (image pyramids, feature windows, resizes to model inputs) is not defined on
/// smaller frames, and OpenCV answers them with assertion failures; no camera sends
/// them.
pub const MIN_SIDE_PX: u32 = 16;

/// Validates `img` against `limits` and decodes it to RGB. The true size is read from
/// the encoded header ([`EncodedImage::check_header`]) and must match the declared one
/// before any decoder runs, so a small payload cannot make the decoder allocate for a
/// frame larger than the limits; the decoded size is checked again after.
pub fn decode(img: &EncodedImage, limits: &ImageLimits) -> Result<RgbImage, VisionError> {
    img.validate(limits)?;
    if img.width < MIN_SIDE_PX || img.height < MIN_SIDE_PX {
        return Err(VisionError::TooSmall {
            width: img.width,
            height: img.height,
            min: MIN_SIDE_PX,
        });
    }
    if img.encoding == ImageEncoding::RawRgb8 {
        return Ok(RgbImage::new(img.width, img.height, img.data.clone())?);
    }
    img.check_header().map_err(|e| match e {
        ImageError::DimensionMismatch {
            declared_w,
            declared_h,
            actual_w,
            actual_h,
        } => VisionError::DimensionMismatch {
            declared_w,
            declared_h,
            actual_w,
            actual_h,
        },
        other => VisionError::Decode {
            encoding: img.encoding,
            reason: match other {
                ImageError::Header(h) => h.to_string(),
                o => o.to_string(),
            },
        },
    })?;
    let buf = Vector::<u8>::from_slice(&img.data);
    let bgr = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(|e| {
        // OpenCV's text names its own source lines; the client gets ours.
        tracing::debug!(encoding = ?img.encoding, error = %e.message, "imdecode failed");
        VisionError::Decode {
            encoding: img.encoding,
            reason: "not a decodable image".into(),
        }
    })?;
    if bgr.empty() {
        return Err(VisionError::Decode {
            encoding: img.encoding,
            reason: "not a decodable image".into(),
        });
    }
    let (w, h) = (bgr.cols() as u32, bgr.rows() as u32);
    if w != img.width || h != img.height {
        return Err(VisionError::DimensionMismatch {
            declared_w: img.width,
            declared_h: img.height,
            actual_w: w,
            actual_h: h,
        });
    }
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB)?;
    let data = rgb.data_bytes()?.to_vec();
    Ok(RgbImage::new(w, h, data)?)
}

fn to_bgr_mat(img: &RgbImage) -> Result<Mat, VisionError> {
    let flat = Mat::from_slice(&img.data)?;
    let rgb = flat.reshape(3, img.height as i32)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    Ok(bgr)
}

/// JPEG at `quality` (1-100).
pub fn encode_jpeg(img: &RgbImage, quality: i32) -> Result<EncodedImage, VisionError> {
    let bgr = to_bgr_mat(img)?;
    let mut out = Vector::<u8>::new();
    let params =
        Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality.clamp(1, 100)]);
    imgcodecs::imencode(".jpg", &bgr, &mut out, &params)?;
    Ok(EncodedImage {
        encoding: ImageEncoding::Jpeg,
        width: img.width,
        height: img.height,
        data: out.to_vec(),
    })
}

/// Lossless PNG.
pub fn encode_png(img: &RgbImage) -> Result<EncodedImage, VisionError> {
    let bgr = to_bgr_mat(img)?;
    let mut out = Vector::<u8>::new();
    imgcodecs::imencode(".png", &bgr, &mut out, &Vector::new())?;
    Ok(EncodedImage {
        encoding: ImageEncoding::Png,
        width: img.width,
        height: img.height,
        data: out.to_vec(),
    })
}

/// `img` resized to `width` x `height` with bilinear interpolation (OpenCV
/// `INTER_LINEAR`, half-pixel centres), or a copy when the size already matches.
pub fn resize_rgb(img: &RgbImage, width: u32, height: u32) -> Result<RgbImage, VisionError> {
    if (img.width, img.height) == (width, height) {
        return Ok(img.clone());
    }
    let flat = Mat::from_slice(&img.data)?;
    let rgb = flat.reshape(3, img.height as i32)?;
    let mut out = Mat::default();
    imgproc::resize(
        &rgb,
        &mut out,
        opencv::core::Size::new(width as i32, height as i32),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )?;
    let out = if out.is_continuous() {
        out
    } else {
        out.try_clone()?
    };
    Ok(RgbImage::new(width, height, out.data_bytes()?.to_vec())?)
}
