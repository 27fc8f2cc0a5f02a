//! Floor grounding of a chosen view: where on the traversable floor local navigation
//! should head for. The mask comes from perception (FloorMask on the RGB view); the
//! point is on the floor, as far ahead as a band of columns near the centre stays
//! free, just inside the boundary where the floor meets what stands on it (edges there
//! give the tracker texture, where open floor often has little).

use navi_proto::v1;

/// Tuning of [`floor_point`].
#[derive(Debug, Clone, Copy)]
pub struct GroundParams {
    /// Half width of the band of columns that must be free, as a fraction of the width.
    pub band_half_frac: f32,
    /// Columns considered, as a fraction of the width either side of the centre.
    pub search_half_frac: f32,
    /// The target never sits above this row (fraction of the height): points near
    /// the horizon barely move as the body walks, and the tracker loses them.
    pub min_row_frac: f32,
    /// Nor below this one (it would leave the view within a step or two).
    pub max_row_frac: f32,
    /// A band whose free floor ends below this row has no room to walk.
    pub blocked_row_frac: f32,
    /// Pixels inside the boundary the point goes.
    pub inset_px: f32,
}

impl Default for GroundParams {
    fn default() -> Self {
        GroundParams {
            band_half_frac: 0.06,
            search_half_frac: 0.25,
            min_row_frac: 0.56,
            max_row_frac: 0.75,
            blocked_row_frac: 0.82,
            inset_px: 4.0,
        }
    }
}

/// Where to head for in a view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Grounding {
    /// A point on the free floor ahead, pixels.
    Floor { x_px: f32, y_px: f32 },
    /// No band near the centre has free floor in front of it.
    Blocked,
    /// The mask could not be read (wrong size).
    Unusable,
}

fn bit(mask: &v1::Mask, x: u32, y: u32) -> bool {
    let i = y as usize * mask.width as usize + x as usize;
    mask.bits
        .get(i / 8)
        .is_some_and(|b| b & (0x80 >> (i % 8)) != 0)
}

/// The row where the floor run that starts near the bottom of column `x` ends (the
/// farthest free row); `h` when the column has no floor near the bottom.
fn free_top(mask: &v1::Mask, x: u32) -> u32 {
    let h = mask.height;
    // The body's own feet are often not labelled floor: start within the bottom 12 %.
    let start = (h.saturating_sub(1)..h)
        .chain((h - h.div_ceil(8)..h.saturating_sub(1)).rev())
        .find(|&y| bit(mask, x, y));
    let Some(mut y) = start else {
        return h;
    };
    // Walk up, tolerating gaps of two rows (mask noise).
    let mut top = y;
    let mut gap = 0;
    while y > 0 {
        y -= 1;
        if bit(mask, x, y) {
            top = y;
            gap = 0;
        } else {
            gap += 1;
            if gap > 2 {
                break;
            }
        }
    }
    top
}

/// Chooses the target point on the floor of a view from its floor mask.
pub fn floor_point(mask: &v1::Mask, p: &GroundParams) -> Grounding {
    let (w, h) = (mask.width, mask.height);
    if w == 0 || h == 0 || mask.bits.len() != (w as usize * h as usize).div_ceil(8) {
        return Grounding::Unusable;
    }
    let tops: Vec<u32> = (0..w).map(|x| free_top(mask, x)).collect();
    let band = ((w as f32 * p.band_half_frac).round() as i64).max(1);
    let search = (w as f32 * p.search_half_frac).round() as i64;
    let cx = i64::from(w / 2);
    // (score, x, row the whole band reaches)
    let mut best: Option<(f32, i64, u32)> = None;
    for x in (cx - search).max(band)..=(cx + search).min(i64::from(w) - 1 - band) {
        let reach = ((x - band)..=(x + band))
            .map(|c| tops[c as usize])
            .max()
            .unwrap_or(h);
        // Farther free floor is better; leaving the centre costs a little.
        let score = (h - reach.min(h)) as f32 - 0.3 * (x - cx).abs() as f32;
        if best.is_none_or(|b| score > b.0) {
            best = Some((score, x, reach));
        }
    }
    let Some((_, x, reach)) = best else {
        return Grounding::Blocked;
    };
    let hf = h as f32;
    if reach as f32 >= hf * p.blocked_row_frac {
        return Grounding::Blocked;
    }
    let y = (reach as f32 + p.inset_px).clamp(hf * p.min_row_frac, hf * p.max_row_frac);
    Grounding::Floor {
        x_px: x as f32,
        y_px: y,
    }
}

/// Where on the floor to head for a detected thing: under the middle of its box,
/// where it meets the floor (or the farthest free floor below it, when something
/// stands in between), kept inside the rows a segment can track. `None` when the
/// floor under the box does not reach out from the body (a wall or furniture close
/// ahead in those columns): the caller falls back on [`floor_point`].
pub fn point_under_box(mask: &v1::Mask, box_px: &v1::BoxPx, p: &GroundParams) -> Option<Grounding> {
    let (w, h) = (mask.width, mask.height);
    if w == 0 || h == 0 || mask.bits.len() != (w as usize * h as usize).div_ceil(8) {
        return None;
    }
    let band = ((w as f32 * p.band_half_frac).round() as i64).max(1);
    let cx = ((box_px.x_min + box_px.x_max) / 2.0).round() as i64;
    let x = cx.clamp(band, i64::from(w) - 1 - band);
    let reach = ((x - band)..=(x + band))
        .map(|c| free_top(mask, c as u32))
        .max()
        .unwrap_or(h);
    let hf = h as f32;
    if reach as f32 >= hf * p.blocked_row_frac {
        return None;
    }
    // Not beyond where the free floor ends, nor above the thing's own foot.
    let y = (reach as f32 + p.inset_px)
        .max(box_px.y_max)
        .clamp(hf * p.min_row_frac, hf * p.max_row_frac);
    Some(Grounding::Floor {
        x_px: x as f32,
        y_px: y,
    })
}

/// Where to head for through an opening (a doorway) whose box already reaches the
/// body's feet: the body stands at its threshold, where the floor mask has nothing
/// to say (the opening is labelled as the opening, not as floor). The point is in
/// the opening's middle column, at the middle of the rows a segment tracks, so the
/// segment walks through it. `None` for a sliver at the side of the view or a box
/// whose foot is not at the body.
pub fn point_in_opening(box_px: &v1::BoxPx, w: u32, h: u32, p: &GroundParams) -> Option<Grounding> {
    let (wf, hf) = (w as f32, h as f32);
    if w == 0 || h == 0 || box_px.y_max < hf * p.blocked_row_frac {
        return None;
    }
    if box_px.x_max - box_px.x_min < wf * p.band_half_frac {
        return None;
    }
    let band = (wf * p.band_half_frac).round().max(1.0);
    let x = ((box_px.x_min + box_px.x_max) / 2.0).clamp(band, wf - 1.0 - band);
    Some(Grounding::Floor {
        x_px: x.round(),
        y_px: hf * (p.min_row_frac + p.max_row_frac) / 2.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(w: u32, h: u32, floor: impl Fn(u32, u32) -> bool) -> v1::Mask {
        let mut bits = vec![0u8; (w as usize * h as usize).div_ceil(8)];
        for y in 0..h {
            for x in 0..w {
                if floor(x, y) {
                    let i = (y * w + x) as usize;
                    bits[i / 8] |= 0x80 >> (i % 8);
                }
            }
        }
        v1::Mask {
            width: w,
            height: h,
            bits,
        }
    }

    #[test]
    fn open_floor_gives_a_point_ahead_near_the_centre() {
        let m = mask(224, 224, |_, y| y >= 120);
        match floor_point(&m, &GroundParams::default()) {
            Grounding::Floor { x_px, y_px } => {
                assert_eq!(x_px, 112.0, "centred when nothing prefers a side");
                assert!(
                    (124.0..=130.0).contains(&y_px),
                    "just inside the boundary: {y_px}"
                );
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_point_goes_where_the_floor_reaches_farthest() {
        // A corridor of floor on the right, an obstacle close ahead elsewhere.
        let m = mask(224, 224, |x, y| {
            y >= 200 || ((140..180).contains(&x) && y >= 125)
        });
        match floor_point(&m, &GroundParams::default()) {
            Grounding::Floor { x_px, y_px } => {
                assert!((140.0..180.0).contains(&x_px), "in the corridor: {x_px}");
                assert!(y_px < 140.0, "far along it: {y_px}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_wall_close_ahead_is_blocked_and_a_bad_mask_unusable() {
        let m = mask(224, 224, |_, y| y >= 205);
        assert_eq!(
            floor_point(&m, &GroundParams::default()),
            Grounding::Blocked
        );
        let none = mask(224, 224, |_, _| false);
        assert_eq!(
            floor_point(&none, &GroundParams::default()),
            Grounding::Blocked
        );
        let mut bad = mask(224, 224, |_, _| true);
        bad.bits.pop();
        assert_eq!(
            floor_point(&bad, &GroundParams::default()),
            Grounding::Unusable
        );
    }

    #[test]
    fn the_point_never_rises_to_the_horizon() {
        let m = mask(224, 224, |_, y| y >= 100);
        match floor_point(&m, &GroundParams::default()) {
            Grounding::Floor { y_px, .. } => assert!(y_px >= 224.0 * 0.56, "{y_px}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_detected_door_is_approached_under_its_middle() {
        // Open floor everywhere ahead; a door on the right whose foot is at row 140.
        let m = mask(224, 224, |_, y| y >= 110);
        let door = v1::BoxPx {
            x_min: 160.0,
            y_min: 60.0,
            x_max: 200.0,
            y_max: 140.0,
        };
        match point_under_box(&m, &door, &GroundParams::default()) {
            Some(Grounding::Floor { x_px, y_px }) => {
                assert_eq!(x_px, 180.0);
                assert_eq!(y_px, 140.0, "at the door's foot");
            }
            other => panic!("{other:?}"),
        }
        // A door at the left edge is approached from inside the image.
        let left = v1::BoxPx {
            x_min: 0.0,
            y_min: 60.0,
            x_max: 10.0,
            y_max: 140.0,
        };
        match point_under_box(&m, &left, &GroundParams::default()) {
            Some(Grounding::Floor { x_px, .. }) => assert!(x_px >= 13.0, "{x_px}"),
            other => panic!("{other:?}"),
        }
        // Under a box with a wall close ahead there is nowhere to go.
        let walled = mask(224, 224, |x, y| y >= 210 || (x < 100 && y >= 110));
        assert_eq!(
            point_under_box(&walled, &door, &GroundParams::default()),
            None
        );
    }

    #[test]
    fn an_opening_at_the_feet_is_walked_through_its_middle() {
        let (w, h) = (224, 224);
        let p = GroundParams::default();
        let b = |x_min: f32, x_max: f32, y_max: f32| v1::BoxPx {
            x_min,
            y_min: 0.0,
            x_max,
            y_max,
        };
        match point_in_opening(&b(146.0, 176.0, 224.0), w, h, &p) {
            Some(Grounding::Floor { x_px, y_px }) => {
                assert_eq!(x_px, 161.0);
                assert!((h as f32 * p.min_row_frac..=h as f32 * p.max_row_frac).contains(&y_px));
            }
            other => panic!("{other:?}"),
        }
        // The middle of a wide opening at the edge stays inside the tracked columns.
        match point_in_opening(&b(200.0, 224.0, 224.0), w, h, &p) {
            Some(Grounding::Floor { x_px, .. }) => assert!(x_px <= 224.0 - 13.0, "{x_px}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            point_in_opening(&b(0.0, 3.0, 224.0), w, h, &p),
            None,
            "a sliver at the side"
        );
        assert_eq!(
            point_in_opening(&b(90.0, 130.0, 150.0), w, h, &p),
            None,
            "a doorway ahead, not at the feet: the floor under it decides"
        );
    }
}
