//! Top-down map of a world plan with polylines and markers, written as PNG.

use std::io::BufWriter;
use std::path::Path;

use navi_episodes::route::RoomType;

use crate::WorldError;
use crate::world::World;

/// An RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl RgbImage {
    pub fn new(width: usize, height: usize, fill: [u8; 3]) -> RgbImage {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&fill);
        }
        RgbImage {
            width,
            height,
            data,
        }
    }
    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }
    /// Write as an 8-bit RGB PNG.
    pub fn write_png(&self, path: &Path) -> Result<(), WorldError> {
        write_rgb_png(path, self.width, self.height, &self.data)
    }
}

/// Write RGB bytes (3 per pixel) as a PNG file.
pub fn write_rgb_png(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[u8],
) -> Result<(), WorldError> {
    let file = std::fs::File::create(path)?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(rgb)?;
    w.finish()?;
    Ok(())
}

/// Tint of a room type on the map.
pub fn room_tint(t: RoomType) -> [u8; 3] {
    match t {
        RoomType::Bedroom => [200, 210, 240],
        RoomType::Kitchen => [250, 225, 180],
        RoomType::Bathroom => [190, 235, 235],
        RoomType::LivingRoom => [215, 240, 200],
        RoomType::DiningRoom => [245, 210, 210],
        RoomType::Hallway => [230, 230, 230],
        RoomType::Office => [225, 215, 245],
        RoomType::Library => [235, 220, 190],
        RoomType::Storage => [200, 200, 190],
        RoomType::Laundry => [210, 235, 250],
        RoomType::EntranceHall => [250, 240, 200],
        RoomType::StairsLanding => [220, 200, 180],
    }
}

/// Top-down map renderer.
#[derive(Debug, Clone)]
pub struct TopDownMap {
    pub image: RgbImage,
    px_per_m: f32,
    origin: [f32; 2],
}

impl TopDownMap {
    /// Draw walls (dark), rooms tinted by type, portals, and furniture footprints.
    pub fn new(world: &World, px_per_m: f32) -> TopDownMap {
        let b = world.bounds();
        let w = (b.width() * px_per_m).ceil() as usize;
        let h = (b.depth() * px_per_m).ceil() as usize;
        let mut map = TopDownMap {
            image: RgbImage::new(w, h, [60, 60, 64]),
            px_per_m,
            origin: [b.x0, b.z0],
        };
        for r in world.rooms() {
            map.fill_rect(
                r.rect.x0,
                r.rect.z0,
                r.rect.x1,
                r.rect.z1,
                room_tint(r.room_type),
            );
        }
        for p in world.portals() {
            map.fill_rect(
                p.passage.x0,
                p.passage.z0,
                p.passage.x1,
                p.passage.z1,
                [250, 250, 250],
            );
        }
        for o in world.objects() {
            let c = world
                .textures()
                .get(o.parts.first().map(|p| p.tex as usize).unwrap_or(0))
                .map(|t| t.mean)
                .unwrap_or([120, 120, 120]);
            let f = o.footprint;
            let col = if o.obstacle {
                c
            } else {
                [
                    (c[0] as u16 / 2 + 100) as u8,
                    (c[1] as u16 / 2 + 100) as u8,
                    (c[2] as u16 / 2 + 100) as u8,
                ]
            };
            map.fill_rect(f.x0, f.z0, f.x1, f.z1, col);
        }
        for (_, part, _) in world.fixtures() {
            map.fill_rect(
                part.min[0],
                part.min[2],
                part.max[0],
                part.max[2],
                [140, 90, 50],
            );
        }
        map
    }

    fn to_px(&self, x: f32, z: f32) -> (f32, f32) {
        (
            (x - self.origin[0]) * self.px_per_m,
            (z - self.origin[1]) * self.px_per_m,
        )
    }

    fn fill_rect(&mut self, x0: f32, z0: f32, x1: f32, z1: f32, c: [u8; 3]) {
        let (a, b) = self.to_px(x0, z0);
        let (cx, d) = self.to_px(x1, z1);
        for y in b.round() as i64..d.round() as i64 {
            for x in a.round() as i64..cx.round() as i64 {
                self.image.put(x, y, c);
            }
        }
    }

    /// Draw a polyline (floor points) with `thickness_px`.
    pub fn polyline(&mut self, pts: &[[f32; 3]], colour: [u8; 3], thickness_px: i64) {
        for w in pts.windows(2) {
            let (x0, y0) = self.to_px(w[0][0], w[0][2]);
            let (x1, y1) = self.to_px(w[1][0], w[1][2]);
            let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
            for k in 0..=n {
                let t = k as f32 / n as f32;
                let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
                for dy in -thickness_px / 2..=thickness_px / 2 {
                    for dx in -thickness_px / 2..=thickness_px / 2 {
                        self.image.put(x as i64 + dx, y as i64 + dy, colour);
                    }
                }
            }
        }
    }

    /// Draw a filled disc marker.
    pub fn marker(&mut self, p: [f32; 3], colour: [u8; 3], radius_px: i64) {
        let (x, y) = self.to_px(p[0], p[2]);
        for dy in -radius_px..=radius_px {
            for dx in -radius_px..=radius_px {
                if dx * dx + dy * dy <= radius_px * radius_px {
                    self.image.put(x as i64 + dx, y as i64 + dy, colour);
                }
            }
        }
    }

    /// Draw a heading arrow of `len_m` from a pose.
    pub fn arrow(&mut self, p: [f32; 3], yaw_rad: f32, len_m: f32, colour: [u8; 3]) {
        let e = [
            p[0] - yaw_rad.sin() * len_m,
            0.0,
            p[2] - yaw_rad.cos() * len_m,
        ];
        self.polyline(&[p, e], colour, 2);
    }
}
