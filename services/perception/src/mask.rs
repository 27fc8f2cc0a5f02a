//! Binary masks as `common.proto` encodes them: row-major, one bit per pixel, most
//! significant bit first, rows packed back to back (no per-row padding), so `bits`
//! holds `ceil(width * height / 8)` bytes.

use crate::PerceptionError;
use navi_proto::v1;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mask {
    pub width: u32,
    pub height: u32,
    pub bits: Vec<u8>,
}

impl Mask {
    /// Bytes needed for a `width` x `height` mask.
    pub fn byte_len(width: u32, height: u32) -> usize {
        (width as usize * height as usize).div_ceil(8)
    }

    /// An all-false mask.
    pub fn empty(width: u32, height: u32) -> Self {
        Mask {
            width,
            height,
            bits: vec![0; Self::byte_len(width, height)],
        }
    }

    /// The mask of the pixels (row-major) for which `on` holds.
    pub fn from_pixels<T>(width: u32, height: u32, pixels: &[T], on: impl Fn(&T) -> bool) -> Self {
        let mut m = Self::empty(width, height);
        for (i, p) in pixels
            .iter()
            .take(width as usize * height as usize)
            .enumerate()
        {
            if on(p) {
                m.bits[i / 8] |= 0x80 >> (i % 8);
            }
        }
        m
    }

    pub fn get(&self, x: u32, y: u32) -> bool {
        if x >= self.width || y >= self.height {
            return false;
        }
        let i = y as usize * self.width as usize + x as usize;
        self.bits[i / 8] & (0x80 >> (i % 8)) != 0
    }

    /// Number of set pixels.
    pub fn count(&self) -> usize {
        // Trailing bits past width*height are always zero (see `from_pixels`).
        self.bits.iter().map(|b| b.count_ones() as usize).sum()
    }

    pub fn to_wire(&self) -> v1::Mask {
        v1::Mask {
            width: self.width,
            height: self.height,
            bits: self.bits.clone(),
        }
    }

    /// A wire mask, checked: its byte length must match its size.
    pub fn from_wire(m: v1::Mask) -> Result<Self, PerceptionError> {
        let want = Self::byte_len(m.width, m.height);
        if m.bits.len() != want {
            return Err(PerceptionError::invalid(
                "mask.bits",
                format!(
                    "a {}x{} mask needs {want} bytes, got {}",
                    m.width,
                    m.height,
                    m.bits.len()
                ),
            ));
        }
        Ok(Mask {
            width: m.width,
            height: m.height,
            bits: m.bits,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_are_row_major_msb_first_without_row_padding() {
        // 3x3, set (0,0), (2,0) and (1,2): indices 0, 2, 7.
        let px = [1u8, 0, 1, 0, 0, 0, 0, 1, 0];
        let m = Mask::from_pixels(3, 3, &px, |p| *p == 1);
        assert_eq!(m.bits, vec![0b1010_0001, 0b0000_0000]);
        assert!(m.get(0, 0) && m.get(2, 0) && m.get(1, 2));
        assert!(!m.get(1, 0) && !m.get(2, 2) && !m.get(3, 0));
        assert_eq!(m.count(), 3);
        let back = Mask::from_wire(m.to_wire()).expect("round trip");
        assert_eq!(back, m);
        let bad = v1::Mask {
            width: 3,
            height: 3,
            bits: vec![0],
        };
        assert!(Mask::from_wire(bad).is_err());
    }
}
