//! Frames as JPEG for the store (views of visits, keyframes of edges), and back.

use navi_proto::v1;

/// JPEG quality of stored views: enough to look at and to match keyframes.
const QUALITY: u8 = 85;

fn rgb_of(img: &v1::Image) -> Option<Vec<u8>> {
    let n = img.width as usize * img.height as usize * 3;
    match v1::ImageEncoding::try_from(img.encoding).ok()? {
        v1::ImageEncoding::RawRgb8 => (img.data.len() == n).then(|| img.data.clone()),
        v1::ImageEncoding::Png => {
            let mut dec = png::Decoder::new(std::io::Cursor::new(&img.data[..]));
            dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
            let mut reader = dec.read_info().ok()?;
            let mut buf = vec![0; reader.output_buffer_size()?];
            let info = reader.next_frame(&mut buf).ok()?;
            if info.width != img.width || info.height != img.height {
                return None;
            }
            match info.color_type {
                png::ColorType::Rgb => Some(buf[..n].to_vec()),
                png::ColorType::Rgba => Some(
                    buf[..info.buffer_size()]
                        .chunks_exact(4)
                        .flat_map(|p| [p[0], p[1], p[2]])
                        .collect(),
                ),
                _ => None,
            }
        }
        _ => None,
    }
}

/// The frame as JPEG; `None` for a frame that does not decode.
pub fn jpeg_of(img: &v1::Image) -> Option<Vec<u8>> {
    navi_service::cpu::metered("orchestrator.jpeg", || encode_jpeg(img))
}

fn encode_jpeg(img: &v1::Image) -> Option<Vec<u8>> {
    if img.encoding == v1::ImageEncoding::Jpeg as i32 {
        return Some(img.data.clone());
    }
    let rgb = rgb_of(img)?;
    let mut out = Vec::new();
    let enc = jpeg_encoder::Encoder::new(&mut out, QUALITY);
    enc.encode(
        &rgb,
        u16::try_from(img.width).ok()?,
        u16::try_from(img.height).ok()?,
        jpeg_encoder::ColorType::Rgb,
    )
    .ok()?;
    Some(out)
}

/// Width and height from a JPEG's start-of-frame marker.
pub fn jpeg_size(data: &[u8]) -> Option<(u32, u32)> {
    let mut i = 2;
    if data.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    while i + 9 < data.len() {
        if data[i] != 0xFF {
            return None;
        }
        let marker = data[i + 1];
        let len = u16::from_be_bytes([data[i + 2], data[i + 3]]) as usize;
        if matches!(marker, 0xC0..=0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF) {
            let h = u16::from_be_bytes([data[i + 5], data[i + 6]]);
            let w = u16::from_be_bytes([data[i + 7], data[i + 8]]);
            return Some((u32::from(w), u32::from(h)));
        }
        i += 2 + len;
    }
    None
}

/// A stored JPEG as a frame (size read from the file; 0x0 when unreadable, which the
/// services then refuse as they refuse any bad image).
pub fn image_of_jpeg(data: &[u8]) -> v1::Image {
    let (width, height) = jpeg_size(data).unwrap_or((0, 0));
    v1::Image {
        encoding: v1::ImageEncoding::Jpeg as i32,
        width,
        height,
        data: data.to_vec(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_frames_round_trip_through_jpeg_with_their_size() {
        let (w, h) = (40u32, 24u32);
        let data: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
        let raw = v1::Image {
            encoding: v1::ImageEncoding::RawRgb8 as i32,
            width: w,
            height: h,
            data,
        };
        let j = jpeg_of(&raw).expect("jpeg");
        assert_eq!(jpeg_size(&j), Some((w, h)));
        let back = image_of_jpeg(&j);
        assert_eq!((back.width, back.height), (w, h));
        let bad = v1::Image {
            data: vec![1, 2, 3],
            ..raw
        };
        assert!(jpeg_of(&bad).is_none());
        assert_eq!(jpeg_size(&[0, 1, 2]), None);
    }
}
