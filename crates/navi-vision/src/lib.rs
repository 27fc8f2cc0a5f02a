//! ONNX Runtime and OpenCV for Navi: loading the runtime library the project ships
//! (never downloaded), decoding and validating camera images, and runners for
//! user-supplied GroundingDINO ([`grounding_dino`]) and SAM / MobileSAM ([`sam`])
//! exports. Model files and vocabularies are always given by the caller; nothing is
//! fetched at run time.
//!
//! Everything here is blocking CPU work: async callers must run it on a blocking pool
//! (`spawn_blocking` or a bounded worker pool), never on the async runtime.

pub mod grounding_dino;
/// The header probe lives in navi-domain (pure Rust), so services without OpenCV can
/// check images too.
pub use navi_domain::image_header as header;
pub mod image;
pub mod onnx;
pub mod sam;
pub mod wordpiece;

pub use image::{MIN_SIDE_PX, decode, encode_jpeg, encode_png, resize_rgb};
pub use onnx::{OnnxError, ort_environment};

#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error(transparent)]
    Image(#[from] navi_domain::ImageError),
    #[error("cannot decode {encoding:?} image: {reason}")]
    Decode {
        encoding: navi_domain::ImageEncoding,
        reason: String,
    },
    #[error("image is {width}x{height}, smaller than the {min}x{min} minimum")]
    TooSmall { width: u32, height: u32, min: u32 },
    #[error("image declares {declared_w}x{declared_h} but decodes to {actual_w}x{actual_h}")]
    DimensionMismatch {
        declared_w: u32,
        declared_h: u32,
        actual_w: u32,
        actual_h: u32,
    },
    #[error("opencv: {0}")]
    OpenCv(#[from] opencv::Error),
}
