//! The last few compressed frames perception decoded, kept decoded: a VLM call's
//! views reach perception once per kind of evidence (detections, scene labels,
//! floor) and again for the next call on the same scan, and a PNG or JPEG decode
//! costs far more than recognising bytes already seen. Entries are matched on the
//! whole encoded payload (a hash picks the candidate, the bytes must be equal), and
//! the cache holds at most [`Decoded::CAPACITY`] frames and [`Decoded::BUDGET_BYTES`]
//! of encoded and decoded bytes together; raw frames, and frames larger than an
//! eighth of the budget, are not kept.

use navi_domain::{EncodedImage, ImageEncoding, RgbImage};
use std::collections::VecDeque;
use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::{Arc, Mutex};

struct Entry {
    hash: u64,
    encoded: Arc<EncodedImage>,
    rgb: Arc<RgbImage>,
}

impl Entry {
    fn bytes(&self) -> usize {
        self.encoded.data.len() + self.rgb.data.len()
    }
}

#[derive(Default)]
pub struct Decoded {
    recent: Mutex<VecDeque<Entry>>,
}

fn hash_of(img: &EncodedImage) -> u64 {
    let mut h = DefaultHasher::new();
    img.encoding.hash(&mut h);
    img.width.hash(&mut h);
    img.height.hash(&mut h);
    img.data.hash(&mut h);
    h.finish()
}

impl Decoded {
    /// Frames kept (a scan's six views a few times over; about 10 MB at 224 px).
    pub const CAPACITY: usize = 48;
    /// Bytes kept, encoded and decoded together.
    pub const BUDGET_BYTES: usize = 32 << 20;

    /// `img` decoded, by `decode` unless it was decoded lately.
    pub fn get_or_decode<E>(
        &self,
        img: &EncodedImage,
        decode: impl FnOnce(&EncodedImage) -> Result<RgbImage, E>,
    ) -> Result<RgbImage, E> {
        if img.encoding == ImageEncoding::RawRgb8 {
            return decode(img);
        }
        let hash = hash_of(img);
        if let Ok(recent) = self.recent.lock()
            && let Some(e) = recent.iter().find(|e| e.hash == hash && *e.encoded == *img)
        {
            return Ok((*e.rgb).clone());
        }
        let rgb = decode(img)?;
        let entry = Entry {
            hash,
            encoded: Arc::new(img.clone()),
            rgb: Arc::new(rgb.clone()),
        };
        if entry.bytes() <= Self::BUDGET_BYTES / 8
            && let Ok(mut recent) = self.recent.lock()
        {
            recent.push_back(entry);
            let mut held: usize = recent.iter().map(Entry::bytes).sum();
            while recent.len() > Self::CAPACITY || held > Self::BUDGET_BYTES {
                match recent.pop_front() {
                    Some(e) => held -= e.bytes(),
                    None => break,
                }
            }
        }
        Ok(rgb)
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.recent.lock().map(|r| r.len()).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(seed: u8) -> EncodedImage {
        EncodedImage {
            encoding: ImageEncoding::Png,
            width: 2,
            height: 1,
            data: vec![seed, 1, 2, 3],
        }
    }

    fn fake_decode(
        calls: &std::cell::Cell<u32>,
    ) -> impl Fn(&EncodedImage) -> Result<RgbImage, String> + '_ {
        move |img| {
            calls.set(calls.get() + 1);
            Ok(RgbImage {
                width: img.width,
                height: img.height,
                data: vec![img.data[0]; 6],
            })
        }
    }

    #[test]
    fn a_frame_seen_lately_is_decoded_once_and_the_cache_stays_bounded() {
        let cache = Decoded::default();
        let calls = std::cell::Cell::new(0);
        let a = cache
            .get_or_decode(&png(7), fake_decode(&calls))
            .expect("a");
        let again = cache
            .get_or_decode(&png(7), fake_decode(&calls))
            .expect("a again");
        assert_eq!((a.clone(), calls.get()), (again, 1));
        // Other bytes are another frame.
        let b = cache
            .get_or_decode(&png(8), fake_decode(&calls))
            .expect("b");
        assert_eq!((b.data[0], calls.get()), (8, 2));
        // A failed decode is not kept.
        let err = cache.get_or_decode(&png(9), |_| Err::<RgbImage, _>("bad".to_string()));
        assert!(err.is_err() && cache.len() == 2);
        for i in 0..200u8 {
            cache
                .get_or_decode(&png(i), fake_decode(&calls))
                .expect("fill");
        }
        assert_eq!(cache.len(), Decoded::CAPACITY);
        // Raw frames are never kept.
        let raw = EncodedImage {
            encoding: ImageEncoding::RawRgb8,
            ..png(1)
        };
        let before = calls.get();
        cache.get_or_decode(&raw, fake_decode(&calls)).expect("raw");
        cache.get_or_decode(&raw, fake_decode(&calls)).expect("raw");
        assert_eq!(calls.get(), before + 2);
        // A frame larger than an eighth of the budget is decoded every time.
        let big = |img: &EncodedImage| -> Result<RgbImage, String> {
            Ok(RgbImage {
                width: img.width,
                height: img.height,
                data: vec![0; Decoded::BUDGET_BYTES / 4],
            })
        };
        let cache = Decoded::default();
        cache.get_or_decode(&png(1), big).expect("big");
        assert_eq!(cache.len(), 0);
    }
}
