//! CPU rasterizer: convex textured polygons with a depth test, near-plane clipping,
//! back-face culling, perspective-correct texturing and flat shading. Rooms are culled
//! through portals: a room seen through a doorway is drawn only inside the doorway's
//! screen rectangle. RGB, depth and semantic labels are written in the same pass.

use navi_episodes::route::RoomType;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::WorldError;
use crate::geometry::{ObjGeom, Quad};
use crate::labels::LABEL_VOID;
use crate::motion::Pose;
use crate::texture::{TEX_MASK, TEX_SHIFT, Texture};
use crate::world::World;

/// Camera and sensor settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderConfig {
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f32,
    /// Camera height above the floor, metres.
    pub camera_height_m: f32,
    /// Standard deviation of additive Gaussian RGB noise (0-255 units); None = clean.
    pub noise_std: Option<f32>,
    /// Seed of the sensor-noise generator.
    pub noise_seed: u64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            width: 224,
            height: 224,
            hfov_deg: 90.0,
            camera_height_m: 1.25,
            noise_std: None,
            noise_seed: 0,
        }
    }
}

/// One rendered observation. `rgb` is what an agent may see; `depth_m` (camera-space
/// z in metres, `f32::INFINITY` where nothing was hit), `labels` and `room` are
/// privileged and must reach an agent only through an explicit evaluator-side API.
#[derive(Debug, Clone)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    /// Row-major RGB, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    pub depth_m: Vec<f32>,
    /// Per-pixel semantic label (see [`crate::labels`]).
    pub labels: Vec<u8>,
    /// Room type at the camera position.
    pub room: Option<RoomType>,
}

/// Near clipping plane, metres.
const NEAR_M: f32 = 0.05;
/// Maximum portal recursion depth.
const MAX_PORTAL_DEPTH: usize = 8;

#[derive(Clone, Copy, Default)]
struct CV {
    x: f32,
    y: f32,
    z: f32,
    u: f32,
    v: f32,
}

/// Screen-space vertex: position, 1/z, u/z, v/z.
#[derive(Clone, Copy, Default)]
struct SV {
    x: f32,
    y: f32,
    iz: f32,
    uz: f32,
    vz: f32,
}

/// Integer scissor rectangle [x0, x1) x [y0, y1).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Scissor {
    x0: i32,
    y0: i32,
    x1: i32,
    y1: i32,
}

impl Scissor {
    fn intersect(&self, o: &Scissor) -> Scissor {
        Scissor {
            x0: self.x0.max(o.x0),
            y0: self.y0.max(o.y0),
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
        }
    }
    fn is_empty(&self) -> bool {
        self.x0 >= self.x1 || self.y0 >= self.y1
    }
}

struct Camera {
    pos: [f32; 3],
    sin: f32,
    cos: f32,
    f: f32,
    cx: f32,
    cy: f32,
}

impl Camera {
    #[inline]
    fn to_cam(&self, p: [f32; 3]) -> [f32; 3] {
        let dx = p[0] - self.pos[0];
        let dy = p[1] - self.pos[1];
        let dz = p[2] - self.pos[2];
        [
            dx * self.cos - dz * self.sin,
            dy,
            -dx * self.sin - dz * self.cos,
        ]
    }
    #[inline]
    fn project(&self, c: &CV) -> SV {
        let iz = 1.0 / c.z;
        SV {
            x: self.cx + self.f * c.x * iz,
            y: self.cy - self.f * c.y * iz,
            iz,
            uz: c.u * iz,
            vz: c.v * iz,
        }
    }
    /// Screen bounding rectangle of a box; None when entirely behind the camera,
    /// `full` when it straddles the near plane.
    fn box_rect(&self, mn: [f32; 3], mx: [f32; 3], full: Scissor) -> Option<Scissor> {
        let mut any_front = false;
        let mut any_behind = false;
        let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for i in 0..8 {
            let p = [
                if i & 1 == 0 { mn[0] } else { mx[0] },
                if i & 2 == 0 { mn[1] } else { mx[1] },
                if i & 4 == 0 { mn[2] } else { mx[2] },
            ];
            let c = self.to_cam(p);
            if c[2] < NEAR_M {
                any_behind = true;
                continue;
            }
            any_front = true;
            let sx = self.cx + self.f * c[0] / c[2];
            let sy = self.cy - self.f * c[1] / c[2];
            x0 = x0.min(sx);
            y0 = y0.min(sy);
            x1 = x1.max(sx);
            y1 = y1.max(sy);
        }
        if !any_front {
            return None;
        }
        if any_behind {
            return Some(full);
        }
        Some(Scissor {
            x0: x0.floor() as i32 - 1,
            y0: y0.floor() as i32 - 1,
            x1: x1.ceil() as i32 + 1,
            y1: y1.ceil() as i32 + 1,
        })
    }
}

/// Reusable renderer with its own buffers.
#[derive(Debug)]
pub struct Renderer {
    cfg: RenderConfig,
    frame: Frame,
    inv_z: Vec<f32>,
    noise: Vec<i16>,
    rng: ChaCha8Rng,
}

fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random::<f32>().max(1e-7);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

impl Renderer {
    pub fn new(cfg: RenderConfig) -> Result<Renderer, WorldError> {
        if cfg.width == 0 || cfg.height == 0 || cfg.width > 4096 || cfg.height > 4096 {
            return Err(WorldError::InvalidConfig(format!(
                "bad image size {}x{}",
                cfg.width, cfg.height
            )));
        }
        if !(10.0..=170.0).contains(&cfg.hfov_deg) {
            return Err(WorldError::InvalidConfig(format!(
                "hfov_deg {} outside 10..=170",
                cfg.hfov_deg
            )));
        }
        let n = cfg.width * cfg.height;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.noise_seed);
        let noise = match cfg.noise_std {
            Some(s) if s > 0.0 => (0..65536)
                .map(|_| (gaussian(&mut rng) * s).round().clamp(-255.0, 255.0) as i16)
                .collect(),
            _ => Vec::new(),
        };
        Ok(Renderer {
            frame: Frame {
                width: cfg.width,
                height: cfg.height,
                rgb: vec![0; n * 3],
                depth_m: vec![f32::INFINITY; n],
                labels: vec![0; n],
                room: None,
            },
            inv_z: vec![0.0; n],
            noise,
            rng,
            cfg,
        })
    }

    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    /// The last rendered frame.
    pub fn frame(&self) -> &Frame {
        &self.frame
    }

    /// Render the view from `pose` (camera at the configured height) into the buffers.
    pub fn render(&mut self, world: &World, pose: &Pose) -> &Frame {
        let (w, h) = (self.cfg.width, self.cfg.height);
        self.inv_z.fill(0.0);
        self.frame.rgb.fill(0);
        self.frame.depth_m.fill(f32::INFINITY);
        self.frame.labels.fill(LABEL_VOID);
        let half_w = w as f32 * 0.5;
        let cam = Camera {
            pos: [pose.position[0], self.cfg.camera_height_m, pose.position[2]],
            sin: pose.yaw_rad.sin(),
            cos: pose.yaw_rad.cos(),
            f: half_w / (self.cfg.hfov_deg.to_radians() * 0.5).tan(),
            cx: half_w,
            cy: h as f32 * 0.5,
        };
        let full = Scissor {
            x0: 0,
            y0: 0,
            x1: w as i32,
            y1: h as i32,
        };
        let (x, z) = (pose.position[0], pose.position[2]);
        self.frame.room = world.room_at(x, z);
        let textures = world.textures();
        let mut stack: Vec<(usize, Scissor, u64, usize)> = Vec::with_capacity(32);
        let bit = |r: usize| if r < 64 { 1u64 << r } else { 0 };
        if let Some(r) = world.room_index_at(x, z) {
            stack.push((r, full, bit(r), 0));
        } else if let Some(p) = world.portal_index_at(x, z) {
            let [a, b] = world.portals()[p].rooms;
            stack.push((a, full, bit(a) | bit(b), 0));
            stack.push((b, full, bit(a) | bit(b), 0));
        } else {
            for r in 0..world.rooms().len() {
                stack.push((r, full, u64::MAX, MAX_PORTAL_DEPTH));
            }
        }
        let mut raster = Raster {
            w,
            inv_z: &mut self.inv_z,
            frame: &mut self.frame,
            textures,
        };
        while let Some((ri, sc, mask, depth)) = stack.pop() {
            let g = &world.geom.rooms[ri];
            for q in &g.shell {
                raster.quad(&cam, q, sc);
            }
            for o in &g.objects {
                draw_object(&mut raster, &cam, o, sc);
            }
            if depth >= MAX_PORTAL_DEPTH {
                continue;
            }
            for &pi in &g.portals {
                let p = &world.portals()[pi];
                let other = p.other(ri);
                if mask & bit(other) != 0 {
                    continue;
                }
                let pr = p.passage;
                if let Some(r) = cam.box_rect([pr.x0, 0.0, pr.z0], [pr.x1, p.height_m, pr.z1], sc) {
                    let r = r.intersect(&sc);
                    if !r.is_empty() {
                        stack.push((other, r, mask | bit(other), depth + 1));
                    }
                }
            }
        }
        if !self.noise.is_empty() {
            let mut pos = self.rng.random_range(0..self.noise.len());
            let len = self.noise.len();
            for c in self.frame.rgb.iter_mut() {
                *c = (*c as i16 + self.noise[pos]).clamp(0, 255) as u8;
                pos += 1;
                if pos == len {
                    pos = 0;
                }
            }
        }
        &self.frame
    }
}

fn draw_object(raster: &mut Raster, cam: &Camera, o: &ObjGeom, sc: Scissor) {
    if let Some(r) = cam.box_rect(o.min, o.max, sc) {
        let r = r.intersect(&sc);
        if r.is_empty() {
            return;
        }
        for q in &o.quads {
            raster.quad(cam, q, r);
        }
    }
}

struct Raster<'a> {
    w: usize,
    inv_z: &'a mut Vec<f32>,
    frame: &'a mut Frame,
    textures: &'a [Texture],
}

impl Raster<'_> {
    #[inline]
    #[allow(clippy::needless_range_loop)]
    fn quad(&mut self, cam: &Camera, q: &Quad, sc: Scissor) {
        if !q.faces(cam.pos) {
            return;
        }
        let mut cv = [CV::default(); 4];
        let mut behind = 0;
        for i in 0..4 {
            let c = cam.to_cam(q.p[i]);
            cv[i] = CV {
                x: c[0],
                y: c[1],
                z: c[2],
                u: q.uv[i][0],
                v: q.uv[i][1],
            };
            if c[2] < NEAR_M {
                behind += 1;
            }
        }
        if behind == 4 {
            return;
        }
        let mut sv = [SV::default(); 8];
        let n = if behind == 0 {
            for i in 0..4 {
                sv[i] = cam.project(&cv[i]);
            }
            4
        } else {
            // Sutherland-Hodgman against z = NEAR.
            let mut out = [CV::default(); 8];
            let mut k = 0;
            for i in 0..4 {
                let a = cv[i];
                let b = cv[(i + 1) % 4];
                let ain = a.z >= NEAR_M;
                let bin = b.z >= NEAR_M;
                if ain {
                    out[k] = a;
                    k += 1;
                }
                if ain != bin {
                    let t = (NEAR_M - a.z) / (b.z - a.z);
                    out[k] = CV {
                        x: a.x + (b.x - a.x) * t,
                        y: a.y + (b.y - a.y) * t,
                        z: NEAR_M,
                        u: a.u + (b.u - a.u) * t,
                        v: a.v + (b.v - a.v) * t,
                    };
                    k += 1;
                }
            }
            for i in 0..k {
                sv[i] = cam.project(&out[i]);
            }
            k
        };
        if n < 3 {
            return;
        }
        self.polygon(&sv[..n], q, sc);
    }

    fn polygon(&mut self, v: &[SV], q: &Quad, sc: Scissor) {
        let n = v.len();
        // Bounding rows.
        let mut ymin = f32::MAX;
        let mut ymax = f32::MIN;
        let mut xmin = f32::MAX;
        let mut xmax = f32::MIN;
        for p in v {
            ymin = ymin.min(p.y);
            ymax = ymax.max(p.y);
            xmin = xmin.min(p.x);
            xmax = xmax.max(p.x);
        }
        let y_start = ((ymin - 0.5).ceil() as i32).max(sc.y0);
        let y_end = ((ymax - 0.5).ceil() as i32).min(sc.y1);
        if y_start >= y_end
            || (xmax - 0.5).ceil() as i32 <= sc.x0
            || (xmin - 0.5).ceil() as i32 >= sc.x1
        {
            return;
        }
        // Attribute gradients from the largest fan triangle (the polygon is planar, so
        // 1/z, u/z and v/z are affine in screen space over the whole polygon).
        let mut best = 0.0f32;
        let mut bi = 1;
        for i in 1..n - 1 {
            let a = (v[i].x - v[0].x) * (v[i + 1].y - v[0].y)
                - (v[i + 1].x - v[0].x) * (v[i].y - v[0].y);
            if a.abs() > best.abs() {
                best = a;
                bi = i;
            }
        }
        if best.abs() < 1e-6 {
            return;
        }
        let (p0, p1, p2) = (v[0], v[bi], v[bi + 1]);
        let inv = 1.0 / best;
        let grad = |a0: f32, a1: f32, a2: f32| -> (f32, f32) {
            let dx = ((a1 - a0) * (p2.y - p0.y) - (a2 - a0) * (p1.y - p0.y)) * inv;
            let dy = ((a2 - a0) * (p1.x - p0.x) - (a1 - a0) * (p2.x - p0.x)) * inv;
            (dx, dy)
        };
        let (izx, izy) = grad(p0.iz, p1.iz, p2.iz);
        let (uzx, uzy) = grad(p0.uz, p1.uz, p2.uz);
        let (vzx, vzy) = grad(p0.vz, p1.vz, p2.vz);
        let tex = &self.textures[q.tex as usize].texels;
        let shade = q.shade as u32;
        let label = q.label;
        let w = self.w;
        for y in y_start..y_end {
            let yc = y as f32 + 0.5;
            let mut xl = f32::MAX;
            let mut xr = f32::MIN;
            for i in 0..n {
                let a = v[i];
                let b = v[if i + 1 == n { 0 } else { i + 1 }];
                if (a.y <= yc && yc < b.y) || (b.y <= yc && yc < a.y) {
                    let x = a.x + (yc - a.y) * (b.x - a.x) / (b.y - a.y);
                    xl = xl.min(x);
                    xr = xr.max(x);
                }
            }
            if xl > xr {
                continue;
            }
            let x0 = ((xl - 0.5).ceil() as i32).max(sc.x0);
            let x1 = ((xr - 0.5).ceil() as i32).min(sc.x1);
            if x0 >= x1 {
                continue;
            }
            let fx = x0 as f32 + 0.5 - p0.x;
            let fy = yc - p0.y;
            let mut iz = p0.iz + izx * fx + izy * fy;
            let mut uz = p0.uz + uzx * fx + uzy * fy;
            let mut vz = p0.vz + vzx * fx + vzy * fy;
            let row = y as usize * w;
            let (a, b) = (row + x0 as usize, row + x1 as usize);
            let zs = &mut self.inv_z[a..b];
            let ds = &mut self.frame.depth_m[a..b];
            let ls = &mut self.frame.labels[a..b];
            let cs = &mut self.frame.rgb[a * 3..b * 3];
            for (((zb, db), lb), cb) in zs
                .iter_mut()
                .zip(ds.iter_mut())
                .zip(ls.iter_mut())
                .zip(cs.chunks_exact_mut(3))
            {
                if iz > *zb {
                    *zb = iz;
                    let z = 1.0 / iz;
                    *db = z;
                    *lb = label;
                    let tu = (uz * z) as i32 & TEX_MASK;
                    let tv = (vz * z) as i32 & TEX_MASK;
                    let t = tex[((tv << TEX_SHIFT) | tu) as usize];
                    cb[0] = ((t[0] as u32 * shade) >> 8) as u8;
                    cb[1] = ((t[1] as u32 * shade) >> 8) as u8;
                    cb[2] = ((t[2] as u32 * shade) >> 8) as u8;
                }
                iz += izx;
                uz += uzx;
                vz += vzx;
            }
        }
    }
}

/// Render `n` frames along a deterministic walk through `world` and return frames/s.
pub fn bench_render(world: &World, cfg: &RenderConfig, n: usize) -> Result<f64, WorldError> {
    let mut r = Renderer::new(cfg.clone())?;
    let nav = world.nav();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let poses: Vec<Pose> = (0..64)
        .filter_map(|_| {
            nav.sample_navigable(&mut rng).map(|p| Pose {
                position: p,
                yaw_rad: rng.random_range(0.0..std::f32::consts::TAU),
            })
        })
        .collect();
    if poses.is_empty() {
        return Err(WorldError::Sampling(
            "no navigable pose for benchmark".into(),
        ));
    }
    let t0 = std::time::Instant::now();
    let mut sink = 0u64;
    for i in 0..n {
        let f = r.render(world, &poses[i % poses.len()]);
        sink = sink.wrapping_add(f.rgb[i % f.rgb.len()] as u64);
    }
    let dt = t0.elapsed().as_secs_f64().max(1e-9);
    std::hint::black_box(sink);
    Ok(n as f64 / dt)
}
