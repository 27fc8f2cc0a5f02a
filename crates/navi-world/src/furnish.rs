//! Room surfaces and furniture recipes: every object is a composition of boxes built
//! in a local frame (x along the wall, z out from the wall, y up) and then placed
//! against a wall or free-standing, clear of doorways.

use navi_episodes::route::RoomType;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::labels::Category;
use crate::texture::{COLOURS, Material, colour_rgb};
use crate::world::{BoxPart, Object, Portal, Rect, Room, TexCache, WALL_SIDES, WallSide};

/// Minimum gap between two obstacle footprints, metres (keeps rooms walkable).
const CLEARANCE_M: f32 = 0.45;

fn pick<'a, T>(rng: &mut ChaCha8Rng, items: &'a [T]) -> &'a T {
    &items[rng.random_range(0..items.len())]
}

/// Floor/wall materials and colours for a room type.
pub(crate) fn room_surfaces(
    t: RoomType,
    rng: &mut ChaCha8Rng,
) -> (Material, Material, [u8; 3], [u8; 3]) {
    use Material::*;
    let woods: [[u8; 3]; 4] = [
        [150, 100, 60],
        [185, 140, 95],
        [105, 70, 45],
        [170, 120, 80],
    ];
    let carpets: [[u8; 3]; 5] = [
        [120, 110, 100],
        [90, 100, 130],
        [140, 90, 80],
        [160, 150, 120],
        [90, 110, 90],
    ];
    let tiles: [[u8; 3]; 4] = [
        [210, 210, 205],
        [180, 190, 200],
        [200, 180, 150],
        [120, 120, 125],
    ];
    let walls: [[u8; 3]; 6] = [
        [215, 205, 180],
        [200, 210, 220],
        [205, 220, 200],
        [225, 215, 170],
        [225, 200, 200],
        [220, 220, 215],
    ];
    let floor = match t {
        RoomType::Bedroom | RoomType::Office => {
            if rng.random::<f32>() < 0.5 {
                (Carpet, *pick(rng, &carpets))
            } else {
                (Wood, *pick(rng, &woods))
            }
        }
        RoomType::Kitchen | RoomType::Bathroom | RoomType::Laundry => (Tiles, *pick(rng, &tiles)),
        RoomType::LivingRoom | RoomType::Library => {
            if rng.random::<f32>() < 0.7 {
                (Wood, *pick(rng, &woods))
            } else {
                (Carpet, *pick(rng, &carpets))
            }
        }
        RoomType::DiningRoom | RoomType::StairsLanding => (Wood, *pick(rng, &woods)),
        RoomType::Hallway => {
            if rng.random::<f32>() < 0.6 {
                (Wood, *pick(rng, &woods))
            } else {
                (Tiles, *pick(rng, &tiles))
            }
        }
        RoomType::Storage => (Concrete, [150, 150, 148]),
        RoomType::EntranceHall => {
            if rng.random::<f32>() < 0.5 {
                (Marble, [215, 212, 205])
            } else {
                (Tiles, *pick(rng, &tiles))
            }
        }
    };
    let wall = match t {
        RoomType::Bathroom => (
            Tiles,
            *pick(rng, &[[225, 230, 235], [200, 220, 215], [230, 225, 210]]),
        ),
        RoomType::Kitchen => {
            if rng.random::<f32>() < 0.5 {
                (Tiles, [230, 228, 220])
            } else {
                (Plaster, *pick(rng, &walls))
            }
        }
        RoomType::Storage | RoomType::Laundry => {
            if rng.random::<f32>() < 0.5 {
                (Concrete, [175, 175, 170])
            } else {
                (Brick, [165, 85, 60])
            }
        }
        RoomType::LivingRoom | RoomType::DiningRoom => {
            let r: f32 = rng.random();
            if r < 0.25 {
                (Brick, *pick(rng, &[[165, 85, 60], [190, 160, 140]]))
            } else if r < 0.7 {
                (Wallpaper, *pick(rng, &walls))
            } else {
                (Plaster, *pick(rng, &walls))
            }
        }
        _ => {
            if rng.random::<f32>() < 0.5 {
                (Wallpaper, *pick(rng, &walls))
            } else {
                (Plaster, *pick(rng, &walls))
            }
        }
    };
    (floor.0, wall.0, floor.1, wall.1)
}

/// Area in front of a portal (inside `room`) that furniture must keep clear.
pub(crate) fn portal_keepout(p: &Portal, room: &Rect) -> Rect {
    let depth = 1.1;
    let pad = 0.45;
    let r = p.passage;
    if p.crosses_z {
        if (room.z1 - r.z0).abs() < 1e-3 {
            Rect::new(r.x0 - pad, room.z1 - depth, r.x1 + pad, room.z1)
        } else {
            Rect::new(r.x0 - pad, room.z0, r.x1 + pad, room.z0 + depth)
        }
    } else if (room.x1 - r.x0).abs() < 1e-3 {
        Rect::new(room.x1 - depth, r.z0 - pad, room.x1, r.z1 + pad)
    } else {
        Rect::new(room.x0, r.z0 - pad, room.x0 + depth, r.z1 + pad)
    }
}

/// One box in an object's local frame.
#[derive(Clone, Copy)]
struct LPart {
    x0: f32,
    x1: f32,
    y0: f32,
    y1: f32,
    z0: f32,
    z1: f32,
    tex: u16,
    tile_m: f32,
}

fn lp(x0: f32, x1: f32, y0: f32, y1: f32, z0: f32, z1: f32, tex: u16) -> LPart {
    LPart {
        x0,
        x1,
        y0,
        y1,
        z0,
        z1,
        tex,
        tile_m: 0.5,
    }
}

/// An object before placement.
struct Spec {
    cat: Category,
    w: f32,
    d: f32,
    h: f32,
    parts: Vec<LPart>,
    colour: &'static str,
    material: Material,
    size_t: f32,
}

/// Maps local coordinates of a footprint to world coordinates.
#[derive(Clone, Copy)]
struct Frame {
    fp: Rect,
    side: WallSide,
}

impl Frame {
    fn world_xz(&self, x: f32, z: f32) -> [f32; 2] {
        let f = &self.fp;
        match self.side {
            WallSide::MinZ => [f.x0 + x, f.z0 + z],
            WallSide::MaxZ => [f.x1 - x, f.z1 - z],
            WallSide::MinX => [f.x0 + z, f.z1 - x],
            WallSide::MaxX => [f.x1 - z, f.z0 + x],
        }
    }
    fn part(&self, p: &LPart, label: u8, y_off: f32) -> BoxPart {
        let a = self.world_xz(p.x0, p.z0);
        let b = self.world_xz(p.x1, p.z1);
        BoxPart {
            min: [a[0].min(b[0]), p.y0 + y_off, a[1].min(b[1])],
            max: [a[0].max(b[0]), p.y1 + y_off, a[1].max(b[1])],
            tex: p.tex,
            tile_m: p.tile_m,
            label,
        }
    }
}

fn footprint_for(side: WallSide, along: f32, w: f32, d: f32, room: &Rect) -> Rect {
    let m = 0.01;
    match side {
        WallSide::MinZ => Rect::new(
            room.x0 + along,
            room.z0 + m,
            room.x0 + along + w,
            room.z0 + m + d,
        ),
        WallSide::MaxZ => Rect::new(
            room.x0 + along,
            room.z1 - m - d,
            room.x0 + along + w,
            room.z1 - m,
        ),
        WallSide::MinX => Rect::new(
            room.x0 + m,
            room.z0 + along,
            room.x0 + m + d,
            room.z0 + along + w,
        ),
        WallSide::MaxX => Rect::new(
            room.x1 - m - d,
            room.z0 + along,
            room.x1 - m,
            room.z0 + along + w,
        ),
    }
}

fn wall_len(side: WallSide, room: &Rect) -> f32 {
    match side {
        WallSide::MinZ | WallSide::MaxZ => room.width(),
        WallSide::MinX | WallSide::MaxX => room.depth(),
    }
}

fn size_word(t: f32) -> Option<&'static str> {
    if t < 0.25 {
        Some("small")
    } else if t > 0.75 {
        Some("large")
    } else {
        None
    }
}

/// Random value in [lo, hi] and its position t in [0, 1].
fn range(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> (f32, f32) {
    let t: f32 = rng.random();
    (lo + (hi - lo) * t, t)
}

struct Ctx<'a> {
    rng: &'a mut ChaCha8Rng,
    tex: &'a mut TexCache,
}

impl Ctx<'_> {
    fn t(&mut self, m: Material, colour: [u8; 3]) -> u16 {
        // Painted (white) wood: smooth paint instead of visible grain.
        let m = if m == Material::Wood && colour.iter().all(|&c| c > 200) {
            Material::Plastic
        } else {
            m
        };
        self.tex.get(m, colour, 10)
    }
    fn colour(&mut self, names: &[&'static str]) -> &'static str {
        names[self.rng.random_range(0..names.len())]
    }
}

const WOOD_COLOURS: [&str; 4] = ["brown", "beige", "black", "white"];

fn wood_rgb(name: &str) -> [u8; 3] {
    match name {
        "brown" => [125, 82, 50],
        "beige" => [190, 150, 105],
        "black" => [55, 45, 40],
        _ => colour_rgb(name),
    }
}

fn legs(parts: &mut Vec<LPart>, w: f32, d: f32, h: f32, s: f32, tex: u16) {
    for (x, z) in [(0.0, 0.0), (w - s, 0.0), (0.0, d - s), (w - s, d - s)] {
        parts.push(lp(x, x + s, 0.0, h, z, z + s, tex));
    }
}

fn spec_bed(c: &mut Ctx) -> Spec {
    let double = c.rng.random::<f32>() < 0.6;
    let (w, t) = if double {
        range(c.rng, 1.4, 1.9)
    } else {
        range(c.rng, 0.9, 1.05)
    };
    let d = 2.05;
    let wood_name = c.colour(&WOOD_COLOURS);
    let wood = c.t(Material::Wood, wood_rgb(wood_name));
    let blanket_name = c.colour(&["white", "blue", "beige", "grey", "red", "green", "pink"]);
    let blanket = c.t(Material::Fabric, colour_rgb(blanket_name));
    let sheet = c.t(Material::Fabric, [235, 235, 230]);
    let parts = vec![
        lp(0.0, w, 0.0, 0.32, 0.0, d, wood),
        lp(0.0, w, 0.0, 1.0, 0.0, 0.08, wood),
        lp(0.03, w - 0.03, 0.32, 0.52, 0.08, d - 0.02, sheet),
        lp(0.1, w - 0.1, 0.52, 0.64, 0.12, 0.5, sheet),
        lp(0.0, w, 0.3, 0.56, 0.75, d, blanket),
    ];
    let t = if double { 0.5 + 0.5 * t } else { 0.0 };
    Spec {
        cat: Category::Bed,
        w,
        d,
        h: 1.0,
        parts,
        colour: blanket_name,
        material: Material::Fabric,
        size_t: t,
    }
}

fn spec_sofa(c: &mut Ctx, arm: bool) -> Spec {
    let (w, t) = if arm {
        range(c.rng, 0.8, 0.95)
    } else {
        range(c.rng, 1.6, 2.4)
    };
    let d = c.rng.random_range(0.82..0.95);
    let name = c.colour(&["grey", "blue", "beige", "red", "green", "brown", "black"]);
    let f = c.t(Material::Fabric, colour_rgb(name));
    let dark = c.t(Material::Wood, [50, 40, 35]);
    let mut parts = vec![
        lp(0.0, w, 0.08, 0.42, 0.0, d, f),
        lp(0.0, w, 0.42, 0.88, 0.0, 0.22, f),
        lp(0.0, 0.18, 0.42, 0.62, 0.22, d, f),
        lp(w - 0.18, w, 0.42, 0.62, 0.22, d, f),
    ];
    legs(&mut parts, w, d, 0.08, 0.06, dark);
    let cat = if arm {
        Category::Armchair
    } else {
        Category::Sofa
    };
    Spec {
        cat,
        w,
        d,
        h: 0.88,
        parts,
        colour: name,
        material: Material::Fabric,
        size_t: t,
    }
}

fn spec_table(c: &mut Ctx, cat: Category) -> Spec {
    let (w, d, h, t) = match cat {
        Category::CoffeeTable => {
            let (w, t) = range(c.rng, 0.9, 1.25);
            (w, c.rng.random_range(0.5..0.65), 0.42, t)
        }
        Category::Desk => {
            let (w, t) = range(c.rng, 1.2, 1.6);
            (w, c.rng.random_range(0.6..0.75), 0.75, t)
        }
        _ => {
            let (w, t) = range(c.rng, 1.4, 2.0);
            (w, c.rng.random_range(0.8..1.0), 0.75, t)
        }
    };
    let name = c.colour(&WOOD_COLOURS);
    let wood = c.t(Material::Wood, wood_rgb(name));
    let mut parts = vec![lp(0.0, w, h - 0.04, h, 0.0, d, wood)];
    if cat == Category::Desk {
        parts.push(lp(0.0, 0.04, 0.0, h - 0.04, 0.0, d, wood));
        parts.push(lp(w - 0.04, w, 0.0, h - 0.04, 0.0, d, wood));
        parts.push(lp(0.04, w - 0.04, 0.3, h - 0.04, 0.0, 0.03, wood));
        let black = c.t(Material::Plastic, [35, 35, 38]);
        let screen = c.t(Material::Screen, [30, 40, 60]);
        let mx = w * 0.5;
        parts.push(lp(mx - 0.05, mx + 0.05, h, h + 0.12, 0.1, 0.16, black));
        parts.push(lp(
            mx - 0.28,
            mx + 0.28,
            h + 0.1,
            h + 0.45,
            0.1,
            0.13,
            screen,
        ));
    } else {
        legs(&mut parts, w, d, h - 0.04, 0.06, wood);
    }
    Spec {
        cat,
        w,
        d,
        h,
        parts,
        colour: name,
        material: Material::Wood,
        size_t: t,
    }
}

fn spec_chair(c: &mut Ctx, wood_name: &'static str) -> Spec {
    let w = 0.45;
    let d = 0.45;
    let wood = c.t(Material::Wood, wood_rgb(wood_name));
    let mut parts = vec![
        lp(0.0, w, 0.42, 0.46, 0.0, d, wood),
        lp(0.0, w, 0.46, 0.92, 0.0, 0.04, wood),
    ];
    legs(&mut parts, w, d, 0.42, 0.04, wood);
    Spec {
        cat: Category::Chair,
        w,
        d,
        h: 0.92,
        parts,
        colour: wood_name,
        material: Material::Wood,
        size_t: 0.5,
    }
}

fn spec_cabinet_like(
    c: &mut Ctx,
    cat: Category,
    w_range: (f32, f32),
    d: f32,
    h_range: (f32, f32),
) -> Spec {
    let (w, t) = range(c.rng, w_range.0, w_range.1);
    let h = c.rng.random_range(h_range.0..=h_range.1);
    let name = c.colour(&WOOD_COLOURS);
    let wood = c.t(Material::Wood, wood_rgb(name));
    let metal = c.t(Material::Metal, [170, 170, 175]);
    let dark = c.t(Material::Wood, [40, 35, 30]);
    let mut parts = vec![lp(0.0, w, 0.0, h, 0.0, d, wood)];
    let doors = ((w / 0.5).round() as usize).max(1);
    let dw = w / doors as f32;
    for i in 0..doors {
        let x = i as f32 * dw;
        if i > 0 {
            parts.push(lp(x - 0.01, x + 0.01, 0.05, h - 0.05, d, d + 0.005, dark));
        }
        let hx = x + dw * 0.5;
        parts.push(lp(
            hx - 0.06,
            hx + 0.06,
            h * 0.6,
            h * 0.6 + 0.03,
            d,
            d + 0.025,
            metal,
        ));
    }
    Spec {
        cat,
        w,
        d,
        h,
        parts,
        colour: name,
        material: Material::Wood,
        size_t: t,
    }
}

fn spec_counter(c: &mut Ctx, wall_len: f32, ceiling: f32) -> Spec {
    let (w, t) = range(c.rng, 1.6, 3.2_f32.min(wall_len - 0.6).max(1.6));
    let d = 0.6;
    let body_name = c.colour(&["white", "brown", "beige", "grey", "blue", "green"]);
    let body = c.t(Material::Wood, wood_rgb(body_name));
    let top_rgb = *pick(c.rng, &[[225, 225, 220], [60, 60, 62], [150, 150, 150]]);
    let top = c.t(Material::Marble, top_rgb);
    let metal = c.t(Material::Metal, [170, 170, 175]);
    let dark = c.t(Material::Wood, [40, 35, 30]);
    let mut parts = vec![
        lp(0.0, w, 0.0, 0.86, 0.0, d - 0.02, body),
        lp(0.0, w, 0.86, 0.9, 0.0, d, top),
    ];
    let n = ((w / 0.6).floor() as usize).max(1);
    let dw = w / n as f32;
    for i in 0..n {
        let x = i as f32 * dw;
        if i > 0 {
            parts.push(lp(x - 0.01, x + 0.01, 0.05, 0.8, d - 0.02, d - 0.01, dark));
        }
        parts.push(lp(
            x + dw * 0.5 - 0.08,
            x + dw * 0.5 + 0.08,
            0.72,
            0.75,
            d - 0.02,
            d + 0.005,
            metal,
        ));
    }
    // Upper wall cabinets.
    let top_y = (ceiling - 0.3).min(2.3);
    parts.push(lp(0.0, w, 1.5, top_y, 0.0, 0.35, body));
    for i in 1..n {
        let x = i as f32 * dw;
        parts.push(lp(x - 0.01, x + 0.01, 1.52, top_y - 0.02, 0.35, 0.36, dark));
    }
    Spec {
        cat: Category::Counter,
        w,
        d,
        h: 0.9,
        parts,
        colour: body_name,
        material: Material::Wood,
        size_t: t,
    }
}

fn spec_appliance(c: &mut Ctx, cat: Category) -> Spec {
    let metal_names = ["white", "grey", "black"];
    let name = c.colour(&metal_names);
    let rgb = match name {
        "white" => [230, 230, 228],
        "grey" => [165, 168, 172],
        _ => [45, 45, 48],
    };
    let body = c.t(Material::Metal, rgb);
    let dark = c.t(Material::Plastic, [30, 30, 32]);
    let handle = c.t(Material::Metal, [120, 120, 125]);
    let glass = c.t(Material::Screen, [40, 50, 60]);
    match cat {
        Category::Fridge => {
            let (w, t) = range(c.rng, 0.6, 0.85);
            let h = c.rng.random_range(1.75..=2.0);
            let d = 0.66;
            let parts = vec![
                lp(0.0, w, 0.0, h, 0.0, d, body),
                lp(
                    0.02,
                    w - 0.02,
                    h * 0.62,
                    h * 0.62 + 0.02,
                    d,
                    d + 0.005,
                    dark,
                ),
                lp(w - 0.1, w - 0.07, h * 0.68, h * 0.9, d, d + 0.04, handle),
                lp(w - 0.1, w - 0.07, h * 0.3, h * 0.55, d, d + 0.04, handle),
            ];
            Spec {
                cat,
                w,
                d,
                h,
                parts,
                colour: name,
                material: Material::Metal,
                size_t: t,
            }
        }
        Category::Stove => {
            let w = 0.6;
            let d = 0.6;
            let mut parts = vec![
                lp(0.0, w, 0.0, 0.88, 0.0, d, body),
                lp(0.0, w, 0.88, 0.9, 0.0, d, dark),
                lp(0.08, w - 0.08, 0.2, 0.6, d, d + 0.01, glass),
                lp(0.05, w - 0.05, 0.68, 0.7, d, d + 0.04, handle),
            ];
            for (x, z) in [(0.08, 0.08), (0.35, 0.08), (0.08, 0.35), (0.35, 0.35)] {
                parts.push(lp(x, x + 0.17, 0.9, 0.915, z, z + 0.17, handle));
            }
            Spec {
                cat,
                w,
                d,
                h: 0.9,
                parts,
                colour: name,
                material: Material::Metal,
                size_t: 0.5,
            }
        }
        _ => {
            // Washing machine: white box, round-ish door as a dark square, control strip.
            let w = 0.6;
            let d = 0.6;
            let white = c.t(Material::Plastic, [232, 232, 230]);
            let parts = vec![
                lp(0.0, w, 0.0, 0.85, 0.0, d, white),
                lp(0.12, w - 0.12, 0.2, 0.56, d, d + 0.02, glass),
                lp(0.0, w, 0.72, 0.85, d, d + 0.01, handle),
            ];
            Spec {
                cat: Category::WashingMachine,
                w,
                d,
                h: 0.85,
                parts,
                colour: "white",
                material: Material::Plastic,
                size_t: 0.5,
            }
        }
    }
}

fn spec_sink(c: &mut Ctx, bathroom: bool) -> Spec {
    let ceramic = c.t(Material::Ceramic, [236, 236, 234]);
    let metal = c.t(Material::Metal, [185, 185, 190]);
    let dark = c.t(Material::Ceramic, [150, 155, 160]);
    if bathroom {
        let w = c.rng.random_range(0.5..0.62);
        let d = 0.45;
        let mx = w * 0.5;
        let parts = vec![
            lp(mx - 0.09, mx + 0.09, 0.0, 0.7, 0.05, 0.25, ceramic),
            lp(0.0, w, 0.7, 0.85, 0.0, d, ceramic),
            lp(0.06, w - 0.06, 0.85, 0.86, 0.1, d - 0.05, dark),
            lp(mx - 0.02, mx + 0.02, 0.85, 1.0, 0.02, 0.06, metal),
            lp(mx - 0.02, mx + 0.02, 0.96, 1.0, 0.06, 0.16, metal),
        ];
        Spec {
            cat: Category::Sink,
            w,
            d,
            h: 1.0,
            parts,
            colour: "white",
            material: Material::Ceramic,
            size_t: 0.5,
        }
    } else {
        let (w, t) = range(c.rng, 0.6, 0.9);
        let d = 0.6;
        let name = c.colour(&["white", "brown", "grey"]);
        let body = c.t(Material::Wood, wood_rgb(name));
        let mx = w * 0.5;
        let parts = vec![
            lp(0.0, w, 0.0, 0.86, 0.0, d - 0.02, body),
            lp(0.0, w, 0.86, 0.9, 0.0, d, metal),
            lp(0.07, w - 0.07, 0.9, 0.905, 0.12, d - 0.06, dark),
            lp(mx - 0.02, mx + 0.02, 0.9, 1.2, 0.03, 0.07, metal),
            lp(mx - 0.02, mx + 0.02, 1.16, 1.2, 0.07, 0.25, metal),
        ];
        Spec {
            cat: Category::Sink,
            w,
            d,
            h: 1.2,
            parts,
            colour: "grey",
            material: Material::Metal,
            size_t: t,
        }
    }
}

fn spec_toilet(c: &mut Ctx) -> Spec {
    let ceramic = c.t(Material::Ceramic, [238, 238, 236]);
    let w = 0.42;
    let d = 0.7;
    let parts = vec![
        lp(0.0, w, 0.35, 0.8, 0.0, 0.2, ceramic),
        lp(0.05, w - 0.05, 0.0, 0.4, 0.18, d, ceramic),
        lp(0.03, w - 0.03, 0.4, 0.43, 0.2, d, ceramic),
    ];
    Spec {
        cat: Category::Toilet,
        w,
        d,
        h: 0.8,
        parts,
        colour: "white",
        material: Material::Ceramic,
        size_t: 0.5,
    }
}

fn spec_bathtub(c: &mut Ctx) -> Spec {
    let ceramic = c.t(Material::Ceramic, [238, 238, 236]);
    let inner = c.t(Material::Ceramic, [205, 215, 222]);
    let (w, t) = range(c.rng, 1.5, 1.75);
    let d = c.rng.random_range(0.7..0.8);
    let h = 0.56;
    let s = 0.08;
    let parts = vec![
        lp(0.0, w, 0.0, 0.12, 0.0, d, inner),
        lp(0.0, w, 0.0, h, 0.0, s, ceramic),
        lp(0.0, w, 0.0, h, d - s, d, ceramic),
        lp(0.0, s, 0.0, h, s, d - s, ceramic),
        lp(w - s, w, 0.0, h, s, d - s, ceramic),
    ];
    Spec {
        cat: Category::Bathtub,
        w,
        d,
        h,
        parts,
        colour: "white",
        material: Material::Ceramic,
        size_t: t,
    }
}

fn spec_bookshelf(c: &mut Ctx, ceiling: f32) -> Spec {
    let (w, t) = range(c.rng, 0.8, 1.6);
    let d = c.rng.random_range(0.3..0.36);
    let h = c.rng.random_range(1.8..=2.2_f32.min(ceiling - 0.2));
    let name = c.colour(&WOOD_COLOURS);
    let wood = c.t(Material::Wood, wood_rgb(name));
    let books = c
        .tex
        .get(Material::Books, [0, 0, 0], c.rng.random_range(0..3));
    let mut parts = vec![
        lp(0.0, 0.03, 0.0, h, 0.0, d, wood),
        lp(w - 0.03, w, 0.0, h, 0.0, d, wood),
        lp(0.03, w - 0.03, 0.0, h, 0.0, 0.02, wood),
    ];
    let mut y = 0.0;
    while y + 0.03 < h {
        parts.push(lp(0.03, w - 0.03, y, y + 0.03, 0.02, d, wood));
        if y + 0.35 < h {
            let gap = c.rng.random_range(0.0..0.25);
            let mut b = lp(
                0.03,
                w - 0.03 - gap,
                y + 0.03,
                y + 0.3,
                0.03,
                d - 0.03,
                books,
            );
            b.tile_m = 0.3;
            parts.push(b);
        }
        y += 0.38;
    }
    parts.push(lp(0.0, w, h - 0.03, h, 0.0, d, wood));
    Spec {
        cat: Category::Bookshelf,
        w,
        d,
        h,
        parts,
        colour: name,
        material: Material::Wood,
        size_t: t,
    }
}

fn spec_shelf(c: &mut Ctx) -> Spec {
    let (w, t) = range(c.rng, 1.0, 2.0);
    let d = c.rng.random_range(0.4..0.5);
    let h = 1.8;
    let name = c.colour(&["grey", "black"]);
    let metal = c.t(Material::Metal, colour_rgb(name));
    let carton = c.t(Material::Concrete, [170, 130, 85]);
    let mut parts = Vec::new();
    legs(&mut parts, w, d, h, 0.04, metal);
    for y in [0.1, 0.6, 1.1, 1.6] {
        parts.push(lp(0.0, w, y, y + 0.03, 0.0, d, metal));
        let mut x = 0.05;
        while x + 0.3 < w {
            let bw = c.rng.random_range(0.25..0.45f32).min(w - 0.05 - x);
            if c.rng.random::<f32>() < 0.7 {
                let bh = c.rng.random_range(0.18..0.4);
                parts.push(lp(
                    x,
                    x + bw,
                    y + 0.03,
                    y + 0.03 + bh,
                    0.04,
                    d - 0.04,
                    carton,
                ));
            }
            x += bw + 0.05;
        }
    }
    Spec {
        cat: Category::Shelf,
        w,
        d,
        h,
        parts,
        colour: name,
        material: Material::Metal,
        size_t: t,
    }
}

fn spec_plant(c: &mut Ctx) -> Spec {
    let (s, t) = range(c.rng, 0.3, 0.45);
    let pot_name = c.colour(&["orange", "white", "grey", "black", "blue"]);
    let pot = c.t(Material::Ceramic, colour_rgb(pot_name));
    let leaf = *pick(c.rng, &[[60, 130, 60], [80, 150, 60], [45, 110, 70]]);
    let green = c.t(Material::Foliage, leaf);
    let ph = c.rng.random_range(0.28..0.4);
    let total = 0.9 + 0.6 * t;
    let w = s * 1.4;
    let d = w;
    let cx = w * 0.5;
    let mut parts = vec![lp(
        cx - s * 0.5,
        cx + s * 0.5,
        0.0,
        ph,
        cx - s * 0.5,
        cx + s * 0.5,
        pot,
    )];
    let layers = 3;
    let lh = (total - ph) / layers as f32;
    for i in 0..layers {
        let r = w * 0.5 * (1.0 - 0.28 * i as f32);
        let y0 = ph + i as f32 * lh;
        parts.push(lp(cx - r, cx + r, y0, y0 + lh, cx - r, cx + r, green));
    }
    Spec {
        cat: Category::Plant,
        w,
        d,
        h: total,
        parts,
        colour: "green",
        material: Material::Foliage,
        size_t: t,
    }
}

fn spec_lamp(c: &mut Ctx) -> Spec {
    let name = c.colour(&["white", "beige", "yellow", "black"]);
    let shade = c.t(Material::Fabric, colour_rgb(name));
    let metal = c.t(Material::Metal, [60, 60, 62]);
    let w = 0.42;
    let h = c.rng.random_range(1.4..1.7);
    let cx = w * 0.5;
    let parts = vec![
        lp(cx - 0.15, cx + 0.15, 0.0, 0.03, cx - 0.15, cx + 0.15, metal),
        lp(
            cx - 0.02,
            cx + 0.02,
            0.03,
            h - 0.3,
            cx - 0.02,
            cx + 0.02,
            metal,
        ),
        lp(0.0, w, h - 0.32, h, 0.0, w, shade),
    ];
    Spec {
        cat: Category::Lamp,
        w,
        d: w,
        h,
        parts,
        colour: name,
        material: Material::Fabric,
        size_t: 0.5,
    }
}

fn spec_rug(c: &mut Ctx, room: &Rect) -> Spec {
    let (w, t) = range(c.rng, 1.4, (room.width() - 1.4).clamp(1.4, 3.0));
    let d = c
        .rng
        .random_range(1.0..=(room.depth() - 1.4).clamp(1.0, 2.2));
    let name = c.colour(&["red", "blue", "beige", "grey", "green", "purple"]);
    let carpet = c.t(Material::Carpet, colour_rgb(name));
    let border = c.t(Material::Carpet, [200, 190, 160]);
    let parts = vec![
        lp(0.0, w, 0.0, 0.008, 0.0, d, border),
        lp(0.1, w - 0.1, 0.0, 0.012, 0.1, d - 0.1, carpet),
    ];
    Spec {
        cat: Category::Rug,
        w,
        d,
        h: 0.012,
        parts,
        colour: name,
        material: Material::Carpet,
        size_t: t,
    }
}

fn spec_wardrobe(c: &mut Ctx, ceiling: f32) -> Spec {
    let mut s = spec_cabinet_like(
        c,
        Category::Wardrobe,
        (1.0, 2.0),
        0.6,
        (2.0, 2.2_f32.min(ceiling - 0.15)),
    );
    // Taller handles for wardrobes.
    for p in s.parts.iter_mut().skip(1) {
        if p.y1 - p.y0 < 0.05 {
            p.y0 = s.h * 0.45;
            p.y1 = s.h * 0.6;
            let cx = (p.x0 + p.x1) * 0.5;
            p.x0 = cx - 0.015;
            p.x1 = cx + 0.015;
        }
    }
    s
}

fn spec_painting(c: &mut Ctx) -> Spec {
    let (w, t) = range(c.rng, 0.5, 1.2);
    let h = c.rng.random_range(0.4..0.9);
    let frame_name = c.colour(&["black", "brown", "white"]);
    let frame = c.t(Material::Wood, wood_rgb(frame_name));
    let (cname, crgb) = *pick(c.rng, &COLOURS[4..]);
    let canvas = c.tex.get(Material::Canvas, crgb, c.rng.random_range(0..4));
    let f = 0.05;
    let mut canvas_part = lp(f, w - f, f, h - f, 0.0, 0.025, canvas);
    canvas_part.tile_m = w.max(h);
    let parts = vec![
        canvas_part,
        lp(0.0, w, 0.0, f, 0.0, 0.04, frame),
        lp(0.0, w, h - f, h, 0.0, 0.04, frame),
        lp(0.0, f, f, h - f, 0.0, 0.04, frame),
        lp(w - f, w, f, h - f, 0.0, 0.04, frame),
    ];
    Spec {
        cat: Category::Painting,
        w,
        d: 0.04,
        h,
        parts,
        colour: cname,
        material: Material::Canvas,
        size_t: t,
    }
}

fn spec_clock(c: &mut Ctx) -> Spec {
    let name = c.colour(&["white", "black"]);
    let rim = c.t(Material::Plastic, colour_rgb(name));
    let face = c.t(Material::Plastic, [240, 238, 230]);
    let hand = c.t(Material::Plastic, [20, 20, 20]);
    let s = c.rng.random_range(0.28..0.38);
    let parts = vec![
        lp(0.0, s, 0.0, s, 0.0, 0.04, rim),
        lp(0.03, s - 0.03, 0.03, s - 0.03, 0.04, 0.05, face),
        lp(
            s * 0.5 - 0.01,
            s * 0.5 + 0.01,
            s * 0.5,
            s - 0.06,
            0.05,
            0.055,
            hand,
        ),
        lp(
            s * 0.5,
            s - 0.07,
            s * 0.5 - 0.01,
            s * 0.5 + 0.01,
            0.05,
            0.055,
            hand,
        ),
    ];
    Spec {
        cat: Category::Clock,
        w: s,
        d: 0.055,
        h: s,
        parts,
        colour: name,
        material: Material::Plastic,
        size_t: 0.5,
    }
}

fn spec_stairs(c: &mut Ctx, ceiling: f32, max_len: f32) -> Option<Spec> {
    let rise = 0.18;
    let run = 0.28;
    let n =
        (((ceiling - 0.3) / rise).floor() as usize).min(((max_len - 0.8) / run).floor() as usize);
    if n < 6 {
        return None;
    }
    let w = n as f32 * run;
    let d = c.rng.random_range(1.0..1.2);
    let (name, m, rgb) = *pick(
        c.rng,
        &[
            ("brown", Material::Wood, [125, 82, 50]),
            ("grey", Material::Concrete, [160, 160, 158]),
        ],
    );
    let step = c.t(m, rgb);
    let rail = c.t(Material::Metal, [50, 50, 52]);
    let mut parts = Vec::new();
    for i in 0..n {
        parts.push(lp(
            i as f32 * run,
            w,
            i as f32 * rise,
            (i + 1) as f32 * rise,
            0.0,
            d,
            step,
        ));
    }
    // Railing along the open side.
    parts.push(lp(0.0, w, 0.9, 0.95, d - 0.05, d, rail));
    parts.push(lp(0.0, 0.05, 0.0, 0.95, d - 0.05, d, rail));
    Some(Spec {
        cat: Category::Stairs,
        w,
        d,
        h: n as f32 * rise,
        parts,
        colour: name,
        material: m,
        size_t: 0.5,
    })
}

/// Placement state of one room.
struct Placer<'a> {
    room_idx: usize,
    room: &'a Room,
    /// Obstacle footprints and portal keep-outs (clearance applies).
    blocked: Vec<Rect>,
    /// Things at the walls (paintings, clocks) and tall furniture footprints.
    wall_items: Vec<Rect>,
    /// Footprints of tall furniture (for wall decoration overlap).
    tall: Vec<Rect>,
    rugs: Vec<Rect>,
    openings: &'a [Rect],
    keepouts: usize,
}

impl Placer<'_> {
    fn free_of_obstacles(&self, fp: &Rect) -> bool {
        fp.inside(&self.room.rect)
            && self.blocked.iter().enumerate().all(|(i, b)| {
                let clearance = if i < self.keepouts { 0.0 } else { CLEARANCE_M };
                !fp.overlaps(&b.expand(clearance))
            })
    }

    fn emit(&self, spec: &Spec, frame: Frame, y_off: f32, objects: &mut Vec<Object>) {
        let label = spec.cat.label();
        let parts = spec
            .parts
            .iter()
            .map(|p| frame.part(p, label, y_off))
            .collect();
        let front = frame.side.inward();
        objects.push(Object {
            category: spec.cat,
            room: self.room_idx,
            parts,
            footprint: frame.fp,
            obstacle: spec.cat.is_obstacle(),
            height_m: spec.h + y_off,
            front,
            colour: spec.colour,
            material: spec.material,
            size: size_word(spec.size_t),
        });
    }

    /// Try to place against a wall; `corner` prefers positions at wall ends.
    fn against_wall(
        &mut self,
        rng: &mut ChaCha8Rng,
        spec: &Spec,
        sides: &[WallSide],
        corner: bool,
        objects: &mut Vec<Object>,
    ) -> Option<Frame> {
        for _ in 0..40 {
            let side = *pick(rng, sides);
            let len = wall_len(side, &self.room.rect);
            if spec.w + 0.04 > len {
                continue;
            }
            let along = if corner {
                if rng.random::<bool>() {
                    0.02
                } else {
                    len - spec.w - 0.02
                }
            } else {
                rng.random_range(0.02..=len - spec.w - 0.02)
            };
            let fp = footprint_for(side, along, spec.w, spec.d, &self.room.rect);
            if !self.free_of_obstacles(&fp) || spec.d > wall_len(perp(side), &self.room.rect) - 1.0
            {
                continue;
            }
            let frame = Frame { fp, side };
            self.emit(spec, frame, 0.0, objects);
            self.blocked.push(fp);
            if spec.h > 1.1 {
                self.tall.push(fp);
            }
            return Some(frame);
        }
        None
    }

    /// Free-standing placement near the room centre; `group` is the footprint padding.
    fn free_standing(
        &mut self,
        rng: &mut ChaCha8Rng,
        w: f32,
        d: f32,
        pad: [f32; 2],
    ) -> Option<Rect> {
        let r = self.room.rect;
        let gw = w + 2.0 * pad[0];
        let gd = d + 2.0 * pad[1];
        if gw + 1.2 > r.width() || gd + 1.2 > r.depth() {
            return None;
        }
        for _ in 0..40 {
            let cx = rng.random_range(r.x0 + 0.6 + gw * 0.5..=r.x1 - 0.6 - gw * 0.5);
            let cz = rng.random_range(r.z0 + 0.6 + gd * 0.5..=r.z1 - 0.6 - gd * 0.5);
            let group = Rect::new(cx - gw * 0.5, cz - gd * 0.5, cx + gw * 0.5, cz + gd * 0.5);
            if self.free_of_obstacles(&group) {
                self.blocked.push(group);
                return Some(Rect::new(
                    cx - w * 0.5,
                    cz - d * 0.5,
                    cx + w * 0.5,
                    cz + d * 0.5,
                ));
            }
        }
        None
    }

    fn on_wall(
        &mut self,
        rng: &mut ChaCha8Rng,
        spec: &Spec,
        y_center: f32,
        objects: &mut Vec<Object>,
    ) {
        for _ in 0..30 {
            let side = *pick(rng, &WALL_SIDES);
            let len = wall_len(side, &self.room.rect);
            if spec.w + 0.4 > len {
                continue;
            }
            let along = rng.random_range(0.2..=len - spec.w - 0.2);
            let fp = footprint_for(side, along, spec.w, spec.d, &self.room.rect);
            let fp = Rect::new(fp.x0, fp.z0, fp.x1, fp.z1);
            let probe = fp.expand(0.05);
            if self.openings.iter().any(|o| o.expand(0.1).overlaps(&probe))
                || self.tall.iter().any(|t| t.overlaps(&probe))
                || self
                    .wall_items
                    .iter()
                    .any(|t| t.expand(0.3).overlaps(&probe))
            {
                continue;
            }
            let frame = Frame { fp, side };
            self.emit(spec, frame, y_center - spec.h * 0.5, objects);
            self.wall_items.push(fp);
            return;
        }
    }
}

fn perp(side: WallSide) -> WallSide {
    match side {
        WallSide::MinZ | WallSide::MaxZ => WallSide::MinX,
        WallSide::MinX | WallSide::MaxX => WallSide::MinZ,
    }
}

/// Furniture kinds a room recipe can ask for.
#[derive(Clone, Copy)]
enum Item {
    Rug,
    Bed,
    Sofa,
    Armchair,
    CoffeeTable,
    DiningSet,
    Counter,
    Fridge,
    Stove,
    KitchenSink,
    BathSink,
    Toilet,
    Bathtub,
    Bookshelf,
    DeskSet,
    Plant,
    TvSet,
    Painting,
    Lamp,
    Wardrobe,
    Washer,
    Clock,
    Stairs,
    Shelf,
    Cabinet,
    Nightstand,
}

fn recipe(t: RoomType) -> Vec<(Item, f32, u32)> {
    use Item::*;
    match t {
        RoomType::Bedroom => vec![
            (Rug, 0.6, 1),
            (Bed, 1.0, 1),
            (Wardrobe, 0.9, 1),
            (Nightstand, 0.8, 2),
            (DeskSet, 0.3, 1),
            (Lamp, 0.5, 1),
            (Plant, 0.4, 1),
            (Armchair, 0.2, 1),
            (Painting, 0.8, 2),
            (Clock, 0.2, 1),
        ],
        RoomType::Kitchen => vec![
            (Counter, 1.0, 1),
            (Fridge, 1.0, 1),
            (Stove, 1.0, 1),
            (KitchenSink, 1.0, 1),
            (Counter, 0.5, 1),
            (DiningSet, 0.4, 1),
            (Cabinet, 0.3, 1),
            (Plant, 0.3, 1),
            (Clock, 0.5, 1),
            (Painting, 0.3, 1),
        ],
        RoomType::Bathroom => vec![
            (Rug, 0.5, 1),
            (Bathtub, 0.8, 1),
            (Toilet, 1.0, 1),
            (BathSink, 1.0, 1),
            (Cabinet, 0.4, 1),
            (Plant, 0.3, 1),
            (Painting, 0.2, 1),
        ],
        RoomType::LivingRoom => vec![
            (Rug, 0.8, 1),
            (Sofa, 1.0, 1),
            (TvSet, 0.8, 1),
            (CoffeeTable, 0.8, 1),
            (Armchair, 0.7, 2),
            (Bookshelf, 0.5, 1),
            (Lamp, 0.6, 1),
            (Plant, 0.8, 2),
            (Painting, 0.9, 2),
            (Clock, 0.3, 1),
        ],
        RoomType::DiningRoom => vec![
            (Rug, 0.5, 1),
            (DiningSet, 1.0, 1),
            (Cabinet, 0.7, 1),
            (Plant, 0.6, 2),
            (Lamp, 0.3, 1),
            (Painting, 0.8, 2),
            (Clock, 0.4, 1),
        ],
        RoomType::Hallway => vec![(Painting, 0.9, 3), (Clock, 0.3, 1)],
        RoomType::Office => vec![
            (DeskSet, 1.0, 2),
            (Bookshelf, 0.6, 1),
            (Cabinet, 0.6, 1),
            (Shelf, 0.2, 1),
            (Plant, 0.7, 1),
            (Armchair, 0.3, 1),
            (Lamp, 0.3, 1),
            (Painting, 0.6, 1),
            (Clock, 0.3, 1),
        ],
        RoomType::Library => vec![
            (Rug, 0.6, 1),
            (Bookshelf, 1.0, 6),
            (DeskSet, 0.6, 1),
            (Armchair, 0.8, 2),
            (CoffeeTable, 0.3, 1),
            (Lamp, 0.6, 1),
            (Plant, 0.4, 1),
            (Clock, 0.3, 1),
        ],
        RoomType::Storage => vec![(Shelf, 1.0, 4), (Cabinet, 0.7, 2), (Washer, 0.1, 1)],
        RoomType::Laundry => vec![
            (Washer, 1.0, 2),
            (KitchenSink, 0.7, 1),
            (Shelf, 0.6, 1),
            (Cabinet, 0.5, 1),
            (Plant, 0.1, 1),
            (Clock, 0.3, 1),
        ],
        RoomType::EntranceHall => vec![
            (Rug, 0.7, 1),
            (Cabinet, 0.8, 1),
            (Wardrobe, 0.3, 1),
            (Plant, 0.7, 2),
            (Armchair, 0.3, 1),
            (Lamp, 0.3, 1),
            (Painting, 0.8, 2),
            (Clock, 0.5, 1),
        ],
        RoomType::StairsLanding => vec![
            (Stairs, 1.0, 1),
            (Plant, 0.6, 1),
            (Cabinet, 0.3, 1),
            (Painting, 0.7, 2),
            (Clock, 0.3, 1),
        ],
    }
}

/// Furnish one room. Deterministic in `rng`.
pub(crate) fn furnish_room(
    room_idx: usize,
    room: &Room,
    keepouts: &[Rect],
    openings: &[Rect],
    rng: &mut ChaCha8Rng,
    tex: &mut TexCache,
    objects: &mut Vec<Object>,
) {
    let mut placer = Placer {
        room_idx,
        room,
        blocked: keepouts.to_vec(),
        wall_items: Vec::new(),
        tall: Vec::new(),
        rugs: Vec::new(),
        openings,
        keepouts: keepouts.len(),
    };
    let ceiling = room.ceiling_m;
    let rect = room.rect;
    let all_sides = WALL_SIDES;
    for (item, p, max_count) in recipe(room.room_type) {
        let count = if max_count > 1 {
            rng.random_range(1..=max_count)
        } else {
            1
        };
        for _ in 0..count {
            if rng.random::<f32>() >= p {
                continue;
            }
            let mut c = Ctx {
                rng: &mut *rng,
                tex: &mut *tex,
            };
            match item {
                Item::Rug => {
                    let spec = spec_rug(&mut c, &rect);
                    let (w, d) = (spec.w, spec.d);
                    if w + 0.8 > rect.width() || d + 0.8 > rect.depth() {
                        continue;
                    }
                    let cx = rng.random_range(rect.x0 + 0.4 + w * 0.5..=rect.x1 - 0.4 - w * 0.5);
                    let cz = rng.random_range(rect.z0 + 0.4 + d * 0.5..=rect.z1 - 0.4 - d * 0.5);
                    let fp = Rect::new(cx - w * 0.5, cz - d * 0.5, cx + w * 0.5, cz + d * 0.5);
                    if placer.rugs.iter().any(|r| r.overlaps(&fp)) {
                        continue;
                    }
                    placer.rugs.push(fp);
                    placer.emit(
                        &spec,
                        Frame {
                            fp,
                            side: WallSide::MinZ,
                        },
                        0.0,
                        objects,
                    );
                }
                Item::DiningSet | Item::CoffeeTable => {
                    let cat = if matches!(item, Item::DiningSet) {
                        Category::DiningTable
                    } else {
                        Category::CoffeeTable
                    };
                    let spec = spec_table(&mut c, cat);
                    let rotate = rng.random::<bool>();
                    let (fw, fd) = if rotate {
                        (spec.d, spec.w)
                    } else {
                        (spec.w, spec.d)
                    };
                    let pad = if cat == Category::DiningTable {
                        if rotate { [0.45, 0.0] } else { [0.0, 0.45] }
                    } else {
                        [0.0, 0.0]
                    };
                    if let Some(fp) = placer.free_standing(rng, fw, fd, pad) {
                        let side = if rotate {
                            WallSide::MinX
                        } else {
                            WallSide::MinZ
                        };
                        placer.emit(&spec, Frame { fp, side }, 0.0, objects);
                        if cat == Category::DiningTable {
                            let mut c = Ctx {
                                rng: &mut *rng,
                                tex: &mut *tex,
                            };
                            let chair = spec_chair(&mut c, spec.colour);
                            let n = if spec.w > 1.6 { 3 } else { 2 };
                            for k in 0..n {
                                let t = (k as f32 + 0.5) / n as f32;
                                for far in [false, true] {
                                    // Chairs face the table, backs away from it.
                                    let (cfp, cside) = if !rotate {
                                        let cx = fp.x0 + t * fp.width();
                                        if far {
                                            (
                                                Rect::new(
                                                    cx - 0.225,
                                                    fp.z1 - 0.05,
                                                    cx + 0.225,
                                                    fp.z1 + 0.4,
                                                ),
                                                WallSide::MaxZ,
                                            )
                                        } else {
                                            (
                                                Rect::new(
                                                    cx - 0.225,
                                                    fp.z0 - 0.4,
                                                    cx + 0.225,
                                                    fp.z0 + 0.05,
                                                ),
                                                WallSide::MinZ,
                                            )
                                        }
                                    } else {
                                        let cz = fp.z0 + t * fp.depth();
                                        if far {
                                            (
                                                Rect::new(
                                                    fp.x1 - 0.05,
                                                    cz - 0.225,
                                                    fp.x1 + 0.4,
                                                    cz + 0.225,
                                                ),
                                                WallSide::MaxX,
                                            )
                                        } else {
                                            (
                                                Rect::new(
                                                    fp.x0 - 0.4,
                                                    cz - 0.225,
                                                    fp.x0 + 0.05,
                                                    cz + 0.225,
                                                ),
                                                WallSide::MinX,
                                            )
                                        }
                                    };
                                    placer.emit(
                                        &chair,
                                        Frame {
                                            fp: cfp,
                                            side: cside,
                                        },
                                        0.0,
                                        objects,
                                    );
                                }
                            }
                        }
                    }
                }
                Item::DeskSet => {
                    let spec = spec_table(&mut c, Category::Desk);
                    // Reserve room for the chair in front of the desk.
                    let mut group = Spec {
                        parts: Vec::new(),
                        d: spec.d + 0.5,
                        ..spec_clone_dims(&spec)
                    };
                    group.parts.clear();
                    let sides = all_sides;
                    for _ in 0..30 {
                        let side = *pick(rng, &sides);
                        let len = wall_len(side, &rect);
                        if spec.w + 0.04 > len {
                            continue;
                        }
                        let along = rng.random_range(0.02..=len - spec.w - 0.02);
                        let gfp = footprint_for(side, along, spec.w, group.d, &rect);
                        if !placer.free_of_obstacles(&gfp) {
                            continue;
                        }
                        placer.blocked.push(gfp);
                        let dfp = footprint_for(side, along, spec.w, spec.d, &rect);
                        placer.emit(&spec, Frame { fp: dfp, side }, 0.0, objects);
                        let mut c = Ctx {
                            rng: &mut *rng,
                            tex: &mut *tex,
                        };
                        let chair = spec_chair(&mut c, spec.colour);
                        let cfp = footprint_for(
                            side,
                            along + spec.w * 0.5 - 0.225,
                            0.45,
                            spec.d + 0.45,
                            &rect,
                        );
                        // The chair occupies the last 0.5 m of the group strip; its back faces away from the desk.
                        let cfp = match side {
                            WallSide::MinZ => Rect::new(cfp.x0, cfp.z1 - 0.5, cfp.x1, cfp.z1),
                            WallSide::MaxZ => Rect::new(cfp.x0, cfp.z0, cfp.x1, cfp.z0 + 0.5),
                            WallSide::MinX => Rect::new(cfp.x1 - 0.5, cfp.z0, cfp.x1, cfp.z1),
                            WallSide::MaxX => Rect::new(cfp.x0, cfp.z0, cfp.x0 + 0.5, cfp.z1),
                        };
                        let back_side = match side {
                            WallSide::MinZ => WallSide::MaxZ,
                            WallSide::MaxZ => WallSide::MinZ,
                            WallSide::MinX => WallSide::MaxX,
                            WallSide::MaxX => WallSide::MinX,
                        };
                        placer.emit(
                            &chair,
                            Frame {
                                fp: cfp,
                                side: back_side,
                            },
                            0.0,
                            objects,
                        );
                        break;
                    }
                }
                Item::TvSet => {
                    let stand = spec_cabinet_like(
                        &mut c,
                        Category::Cabinet,
                        (1.2, 1.8),
                        0.42,
                        (0.45, 0.55),
                    );
                    if let Some(frame) =
                        placer.against_wall(rng, &stand, &all_sides, false, objects)
                    {
                        let mut c = Ctx {
                            rng: &mut *rng,
                            tex: &mut *tex,
                        };
                        let (tw, _) = range(c.rng, 0.9, (stand.w - 0.1).min(1.4));
                        let th = tw * 0.58;
                        let black = c.t(Material::Plastic, [30, 30, 32]);
                        let screen = c.t(Material::Screen, [25, 30, 45]);
                        let x0 = (stand.w - tw) * 0.5;
                        let y0 = stand.h + 0.08;
                        let tv = Spec {
                            cat: Category::Tv,
                            w: stand.w,
                            d: stand.d,
                            h: y0 + th,
                            parts: vec![
                                lp(
                                    stand.w * 0.5 - 0.1,
                                    stand.w * 0.5 + 0.1,
                                    stand.h,
                                    y0,
                                    0.1,
                                    0.25,
                                    black,
                                ),
                                lp(x0, x0 + tw, y0, y0 + th, 0.1, 0.14, black),
                                LPart {
                                    tile_m: tw,
                                    ..lp(
                                        x0 + 0.03,
                                        x0 + tw - 0.03,
                                        y0 + 0.03,
                                        y0 + th - 0.03,
                                        0.14,
                                        0.145,
                                        screen,
                                    )
                                },
                            ],
                            colour: "black",
                            material: Material::Plastic,
                            size_t: (tw - 0.9) / 0.5,
                        };
                        placer.emit(&tv, frame, 0.0, objects);
                    }
                }
                Item::Painting | Item::Clock => {
                    let spec = if matches!(item, Item::Painting) {
                        spec_painting(&mut c)
                    } else {
                        spec_clock(&mut c)
                    };
                    let yc = if matches!(item, Item::Painting) {
                        1.55
                    } else {
                        (ceiling - 0.5).min(2.05)
                    };
                    placer.on_wall(rng, &spec, yc, objects);
                }
                _ => {
                    let (spec, corner, sides): (Option<Spec>, bool, Vec<WallSide>) = match item {
                        Item::Bed => (Some(spec_bed(&mut c)), false, all_sides.to_vec()),
                        Item::Sofa => (Some(spec_sofa(&mut c, false)), false, all_sides.to_vec()),
                        Item::Armchair => (Some(spec_sofa(&mut c, true)), true, all_sides.to_vec()),
                        Item::Counter => {
                            let len = rect.width().max(rect.depth());
                            (
                                Some(spec_counter(&mut c, len, ceiling)),
                                true,
                                all_sides.to_vec(),
                            )
                        }
                        Item::Fridge => (
                            Some(spec_appliance(&mut c, Category::Fridge)),
                            true,
                            all_sides.to_vec(),
                        ),
                        Item::Stove => (
                            Some(spec_appliance(&mut c, Category::Stove)),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::Washer => (
                            Some(spec_appliance(&mut c, Category::WashingMachine)),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::KitchenSink => {
                            (Some(spec_sink(&mut c, false)), false, all_sides.to_vec())
                        }
                        Item::BathSink => {
                            (Some(spec_sink(&mut c, true)), false, all_sides.to_vec())
                        }
                        Item::Toilet => (Some(spec_toilet(&mut c)), false, all_sides.to_vec()),
                        Item::Bathtub => (Some(spec_bathtub(&mut c)), true, all_sides.to_vec()),
                        Item::Bookshelf => (
                            Some(spec_bookshelf(&mut c, ceiling)),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::Shelf => (Some(spec_shelf(&mut c)), false, all_sides.to_vec()),
                        Item::Plant => (Some(spec_plant(&mut c)), true, all_sides.to_vec()),
                        Item::Lamp => (Some(spec_lamp(&mut c)), true, all_sides.to_vec()),
                        Item::Wardrobe => (
                            Some(spec_wardrobe(&mut c, ceiling)),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::Cabinet => (
                            Some(spec_cabinet_like(
                                &mut c,
                                Category::Cabinet,
                                (0.6, 1.2),
                                0.45,
                                (0.6, 0.9),
                            )),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::Nightstand => (
                            Some(spec_cabinet_like(
                                &mut c,
                                Category::Cabinet,
                                (0.4, 0.5),
                                0.4,
                                (0.45, 0.55),
                            )),
                            false,
                            all_sides.to_vec(),
                        ),
                        Item::Stairs => {
                            let len = rect.width().max(rect.depth());
                            let sides = if rect.width() >= rect.depth() {
                                vec![WallSide::MinZ, WallSide::MaxZ]
                            } else {
                                vec![WallSide::MinX, WallSide::MaxX]
                            };
                            (spec_stairs(&mut c, ceiling, len), true, sides)
                        }
                        _ => (None, false, Vec::new()),
                    };
                    if let Some(spec) = spec {
                        placer.against_wall(rng, &spec, &sides, corner, objects);
                    }
                }
            }
        }
    }
}

fn spec_clone_dims(s: &Spec) -> Spec {
    Spec {
        cat: s.cat,
        w: s.w,
        d: s.d,
        h: s.h,
        parts: Vec::new(),
        colour: s.colour,
        material: s.material,
        size_t: s.size_t,
    }
}
