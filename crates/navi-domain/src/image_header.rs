//! The true size of an encoded image, read from its header in pure Rust before any
//! decoder sees the bytes.
//!
//! A few hundred bytes of JPEG or PNG can declare a 20000x20000 frame; a decoder
//! allocates for the size in the header, not for the size the client declared. So
//! [`probe`] reads the PNG `IHDR` chunk or the JPEG `SOFn` segment (skipping the
//! segments before it by their lengths), checks the signature against the declared
//! encoding, and refuses a truncated stream, all without allocating. It must never
//! call a decoder.

use crate::ImageEncoding;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
/// The whole `IEND` chunk: zero length, type, CRC.
const PNG_IEND: [u8; 12] = [0, 0, 0, 0, b'I', b'E', b'N', b'D', 0xAE, 0x42, 0x60, 0x82];
const JPEG_SOI: [u8; 2] = [0xFF, 0xD8];
const JPEG_EOI: [u8; 2] = [0xFF, 0xD9];

/// Why a header was refused; the text is ours, safe to show to a client.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    #[error("bytes are a {found:?} image, not {declared:?}")]
    WrongEncoding {
        declared: ImageEncoding,
        found: ImageEncoding,
    },
    #[error("not a {0:?} image (no signature)")]
    NoSignature(ImageEncoding),
    #[error("header is truncated")]
    Truncated,
    #[error("data is truncated (no end marker)")]
    NoEnd,
    #[error("malformed header: {0}")]
    Malformed(&'static str),
    #[error("unsupported header: {0}")]
    Unsupported(&'static str),
}

/// The `(width, height)` that a decoder of `data` would produce, read from the header
/// of a `encoding` stream. Raw RGB has no header: its size is the declared one, which
/// `EncodedImage::validate` already checks against the byte count.
pub fn probe(encoding: ImageEncoding, data: &[u8]) -> Result<(u32, u32), HeaderError> {
    let found = sniff(data);
    match (encoding, found) {
        (ImageEncoding::RawRgb8, _) => Err(HeaderError::Unsupported("raw rgb8 has no header")),
        (declared, Some(found)) if declared != found => {
            Err(HeaderError::WrongEncoding { declared, found })
        }
        (declared, None) => Err(HeaderError::NoSignature(declared)),
        (ImageEncoding::Png, Some(_)) => png(data),
        (ImageEncoding::Jpeg, Some(_)) => jpeg(data),
    }
}

fn sniff(data: &[u8]) -> Option<ImageEncoding> {
    if data.starts_with(&PNG_SIGNATURE) {
        Some(ImageEncoding::Png)
    } else if data.starts_with(&JPEG_SOI) {
        Some(ImageEncoding::Jpeg)
    } else {
        None
    }
}

fn be_u16(data: &[u8], at: usize) -> Option<u16> {
    let b = data.get(at..at.checked_add(2)?)?;
    Some(u16::from_be_bytes([b[0], b[1]]))
}

fn be_u32(data: &[u8], at: usize) -> Option<u32> {
    let b = data.get(at..at.checked_add(4)?)?;
    Some(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
}

fn png(data: &[u8]) -> Result<(u32, u32), HeaderError> {
    // Signature, then the first chunk, which must be IHDR: length 13, type, width,
    // height (PNG 1.2 section 11.2.2).
    let len = be_u32(data, 8).ok_or(HeaderError::Truncated)?;
    let kind = data.get(12..16).ok_or(HeaderError::Truncated)?;
    if kind != b"IHDR" {
        return Err(HeaderError::Malformed("first png chunk is not IHDR"));
    }
    if len != 13 {
        return Err(HeaderError::Malformed("png IHDR length is not 13"));
    }
    let width = be_u32(data, 16).ok_or(HeaderError::Truncated)?;
    let height = be_u32(data, 20).ok_or(HeaderError::Truncated)?;
    // Bit depth .. interlace, then the CRC: the IHDR chunk must be whole.
    if data.len() < 33 {
        return Err(HeaderError::Truncated);
    }
    if !data.ends_with(&PNG_IEND) {
        return Err(HeaderError::NoEnd);
    }
    Ok((width, height))
}

fn jpeg(data: &[u8]) -> Result<(u32, u32), HeaderError> {
    // Trailing zero padding after EOI is common in camera firmware; anything else after
    // the end means the stream was cut (or is not one JPEG).
    let end = data.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    if !data[..end].ends_with(&JPEG_EOI) {
        return Err(HeaderError::NoEnd);
    }
    let mut at = JPEG_SOI.len();
    loop {
        if *data.get(at).ok_or(HeaderError::Truncated)? != 0xFF {
            return Err(HeaderError::Malformed("expected a jpeg marker"));
        }
        // Any number of 0xFF fill bytes may precede a marker (T.81 B.1.1.2).
        while data.get(at) == Some(&0xFF) {
            at += 1;
        }
        let marker = *data.get(at).ok_or(HeaderError::Truncated)?;
        at += 1;
        match marker {
            // Standalone markers: no length.
            0x01 | 0xD0..=0xD7 => continue,
            0xD8 => return Err(HeaderError::Malformed("second jpeg start marker")),
            0xD9 => return Err(HeaderError::Malformed("jpeg ends before its frame header")),
            0xDA => return Err(HeaderError::Malformed("jpeg scan before its frame header")),
            _ => {}
        }
        let len = usize::from(be_u16(data, at).ok_or(HeaderError::Truncated)?);
        if len < 2 {
            return Err(HeaderError::Malformed("jpeg segment length below 2"));
        }
        let is_sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_sof {
            // Length, precision, height, width, components (T.81 B.2.2).
            if len < 8 {
                return Err(HeaderError::Malformed("jpeg frame header too short"));
            }
            let height = be_u16(data, at + 3).ok_or(HeaderError::Truncated)?;
            let width = be_u16(data, at + 5).ok_or(HeaderError::Truncated)?;
            if at + len > data.len() {
                return Err(HeaderError::Truncated);
            }
            if height == 0 {
                // The height would come later in a DNL segment; nobody sends that.
                return Err(HeaderError::Unsupported("jpeg height defined by DNL"));
            }
            return Ok((u32::from(width), u32::from(height)));
        }
        at += len;
        if at >= data.len() {
            return Err(HeaderError::Truncated);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG with only IHDR and IEND (CRCs are not checked here).
    fn png_header(width: u32, height: u32) -> Vec<u8> {
        let mut v = PNG_SIGNATURE.to_vec();
        v.extend_from_slice(&13u32.to_be_bytes());
        v.extend_from_slice(b"IHDR");
        v.extend_from_slice(&width.to_be_bytes());
        v.extend_from_slice(&height.to_be_bytes());
        v.extend_from_slice(&[8, 2, 0, 0, 0]);
        v.extend_from_slice(&[0; 4]);
        v.extend_from_slice(&PNG_IEND);
        v
    }

    /// SOI, an APP0 segment to skip, a baseline SOF0, EOI.
    fn jpeg_header(width: u16, height: u16) -> Vec<u8> {
        let mut v = JPEG_SOI.to_vec();
        v.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x10]);
        v.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
        v.extend_from_slice(&[0xFF, 0xFF, 0xC0, 0x00, 0x11, 0x08]);
        v.extend_from_slice(&height.to_be_bytes());
        v.extend_from_slice(&width.to_be_bytes());
        v.extend_from_slice(&[3, 1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1]);
        v.extend_from_slice(&JPEG_EOI);
        v
    }

    #[test]
    fn an_encoded_image_is_checked_against_its_header() {
        use crate::{EncodedImage, ImageError};
        let img = |encoding, width, height, data: Vec<u8>| EncodedImage {
            encoding,
            width,
            height,
            data,
        };
        assert_eq!(
            img(ImageEncoding::Png, 224, 224, png_header(224, 224)).check_header(),
            Ok(())
        );
        // A bomb: small declared, huge in the header.
        assert!(matches!(
            img(ImageEncoding::Jpeg, 224, 224, jpeg_header(20000, 20000)).check_header(),
            Err(ImageError::DimensionMismatch {
                actual_w: 20000,
                ..
            })
        ));
        // Bytes that are no image at all, and a PNG labelled JPEG.
        assert!(matches!(
            img(ImageEncoding::Jpeg, 4, 4, vec![7; 64]).check_header(),
            Err(ImageError::Header(_))
        ));
        assert!(matches!(
            img(ImageEncoding::Jpeg, 224, 224, png_header(224, 224)).check_header(),
            Err(ImageError::Header(HeaderError::WrongEncoding { .. }))
        ));
        assert_eq!(
            img(ImageEncoding::RawRgb8, 1, 1, vec![0; 3]).check_header(),
            Ok(())
        );
    }

    #[test]
    fn probe_reads_the_size_in_the_header() {
        assert_eq!(
            probe(ImageEncoding::Png, &png_header(20000, 20000)),
            Ok((20000, 20000))
        );
        assert_eq!(
            probe(ImageEncoding::Jpeg, &jpeg_header(20000, 20000)),
            Ok((20000, 20000))
        );
        assert_eq!(
            probe(ImageEncoding::Jpeg, &jpeg_header(224, 160)),
            Ok((224, 160))
        );
        let mut padded = jpeg_header(64, 48);
        padded.extend_from_slice(&[0; 7]);
        assert_eq!(probe(ImageEncoding::Jpeg, &padded), Ok((64, 48)));
    }

    #[test]
    fn probe_refuses_bad_headers() {
        let jpeg = jpeg_header(64, 48);
        let png = png_header(64, 48);
        let dnl = jpeg_header(64, 0);
        let mut not_ihdr = png.clone();
        not_ihdr[12..16].copy_from_slice(b"IDAT");
        let cases: Vec<(&str, ImageEncoding, Vec<u8>, HeaderError)> = vec![
            (
                "png labelled jpeg",
                ImageEncoding::Jpeg,
                png.clone(),
                HeaderError::WrongEncoding {
                    declared: ImageEncoding::Jpeg,
                    found: ImageEncoding::Png,
                },
            ),
            (
                "jpeg labelled png",
                ImageEncoding::Png,
                jpeg.clone(),
                HeaderError::WrongEncoding {
                    declared: ImageEncoding::Png,
                    found: ImageEncoding::Jpeg,
                },
            ),
            (
                "garbage",
                ImageEncoding::Png,
                b"not a png".to_vec(),
                HeaderError::NoSignature(ImageEncoding::Png),
            ),
            (
                "empty",
                ImageEncoding::Jpeg,
                Vec::new(),
                HeaderError::NoSignature(ImageEncoding::Jpeg),
            ),
            (
                "jpeg without eoi",
                ImageEncoding::Jpeg,
                jpeg[..jpeg.len() - 2].to_vec(),
                HeaderError::NoEnd,
            ),
            (
                "jpeg cut in the frame header, eoi glued on",
                ImageEncoding::Jpeg,
                [&jpeg[..24], &JPEG_EOI[..]].concat(),
                HeaderError::Truncated,
            ),
            (
                "jpeg of soi and eoi",
                ImageEncoding::Jpeg,
                [&JPEG_SOI[..], &JPEG_EOI[..]].concat(),
                HeaderError::Malformed("jpeg ends before its frame header"),
            ),
            (
                "jpeg with dnl height",
                ImageEncoding::Jpeg,
                dnl,
                HeaderError::Unsupported("jpeg height defined by DNL"),
            ),
            (
                "png without iend",
                ImageEncoding::Png,
                png[..png.len() - 12].to_vec(),
                HeaderError::NoEnd,
            ),
            (
                "png cut in ihdr",
                ImageEncoding::Png,
                png[..20].to_vec(),
                HeaderError::Truncated,
            ),
            (
                "png whose first chunk is not ihdr",
                ImageEncoding::Png,
                not_ihdr,
                HeaderError::Malformed("first png chunk is not IHDR"),
            ),
        ];
        for (name, encoding, data, expected) in cases {
            assert_eq!(probe(encoding, &data), Err(expected), "{name}");
        }
    }
}
