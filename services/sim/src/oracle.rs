//! Evaluation-only ground truth of rendered frames, for the error ladder's oracle
//! perception: the label map and room type of each frame this simulator rendered,
//! kept by a hash of the exact RGB bytes it sent, in a bounded store. Nothing here is
//! reachable over the Environment contract; an in-process perception backend built
//! for the ablation reads it, so the agent side and its wire stay unchanged.

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;

/// FNV-1a over the frame's bytes and size.
pub fn frame_key(width: u32, height: u32, rgb: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in width
        .to_le_bytes()
        .iter()
        .chain(height.to_le_bytes().iter())
        .chain(rgb)
    {
        h = (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// What the simulator knows of one frame it rendered (privileged).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTruth {
    /// Simulator label per pixel, row-major, at the frame's size.
    pub labels: Vec<u8>,
    /// Room type at the camera (`living_room`), when inside a room.
    pub room: Option<String>,
}

/// The most recent `capacity` frames' truth, oldest evicted first.
pub struct FrameLabelStore {
    capacity: usize,
    inner: Mutex<(HashMap<u64, FrameTruth>, VecDeque<u64>)>,
}

impl FrameLabelStore {
    pub fn new(capacity: usize) -> FrameLabelStore {
        FrameLabelStore {
            capacity: capacity.max(1),
            inner: Mutex::new((HashMap::new(), VecDeque::new())),
        }
    }

    pub fn record(&self, width: u32, height: u32, rgb: &[u8], truth: FrameTruth) {
        let key = frame_key(width, height, rgb);
        let Ok(mut g) = self.inner.lock() else {
            return;
        };
        let (map, order) = &mut *g;
        if map.insert(key, truth).is_none() {
            order.push_back(key);
        }
        while order.len() > self.capacity {
            if let Some(old) = order.pop_front() {
                map.remove(&old);
            }
        }
    }

    pub fn lookup(&self, width: u32, height: u32, rgb: &[u8]) -> Option<FrameTruth> {
        let key = frame_key(width, height, rgb);
        self.inner.lock().ok()?.0.get(&key).cloned()
    }

    pub fn len(&self) -> usize {
        self.inner.lock().map(|g| g.0.len()).unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_found_by_their_bytes_and_the_oldest_go_first() {
        let s = FrameLabelStore::new(2);
        let t = |l: u8| FrameTruth {
            labels: vec![l; 4],
            room: None,
        };
        s.record(2, 2, &[1; 12], t(1));
        s.record(2, 2, &[2; 12], t(2));
        assert_eq!(s.lookup(2, 2, &[1; 12]), Some(t(1)));
        assert_eq!(
            s.lookup(1, 4, &[1; 12]),
            None,
            "the size is part of the key"
        );
        s.record(2, 2, &[3; 12], t(3));
        assert_eq!(s.len(), 2);
        assert_eq!(s.lookup(2, 2, &[1; 12]), None);
        assert_eq!(s.lookup(2, 2, &[3; 12]), Some(t(3)));
    }
}
