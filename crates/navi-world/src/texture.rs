//! Procedural surface textures: small power-of-two RGB tiles generated from a seed,
//! with deliberate high-frequency detail so corner detectors and trackers find
//! features on every surface.

/// Texture side in texels (power of two).
pub const TEX_SIZE: usize = 64;
/// log2 of [`TEX_SIZE`].
pub const TEX_SHIFT: u32 = 6;
/// Mask for wrapping texel coordinates.
pub const TEX_MASK: i32 = (TEX_SIZE as i32) - 1;

/// Surface material of a texture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Material {
    Wood,
    Tiles,
    Carpet,
    Wallpaper,
    Brick,
    Concrete,
    Marble,
    Fabric,
    Metal,
    Ceramic,
    Plastic,
    Foliage,
    Canvas,
    Books,
    Screen,
    Plaster,
}

impl Material {
    /// Adjective an instruction can use for an object made of this material.
    pub fn adjective(self) -> Option<&'static str> {
        match self {
            Material::Wood => Some("wooden"),
            Material::Metal => Some("metal"),
            Material::Fabric | Material::Carpet => Some("fabric"),
            Material::Marble => Some("marble"),
            Material::Ceramic | Material::Tiles => Some("ceramic"),
            Material::Plastic => Some("plastic"),
            Material::Brick => Some("brick"),
            Material::Concrete => Some("concrete"),
            _ => None,
        }
    }
}

/// One RGB texture tile, `TEX_SIZE` x `TEX_SIZE`, row-major.
#[derive(Debug, Clone)]
pub struct Texture {
    pub texels: Vec<[u8; 3]>,
    /// Mean colour, used by the top-down map.
    pub mean: [u8; 3],
}

fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Deterministic hash of a lattice point to [0, 1).
fn hash01(seed: u64, x: i64, y: i64) -> f32 {
    let h = mix64(seed ^ mix64((x as u64).wrapping_mul(0x1F1F_1F1F) ^ mix64(y as u64)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Periodic value noise with lattice `period` (must divide TEX_SIZE), in [0,1).
fn value_noise(seed: u64, x: f32, y: f32, period: i64) -> f32 {
    let xi = x.floor();
    let yi = y.floor();
    let fx = x - xi;
    let fy = y - yi;
    let (xi, yi) = (xi as i64, yi as i64);
    let w = |v: i64| v.rem_euclid(period);
    let a = hash01(seed, w(xi), w(yi));
    let b = hash01(seed, w(xi + 1), w(yi));
    let c = hash01(seed, w(xi), w(yi + 1));
    let d = hash01(seed, w(xi + 1), w(yi + 1));
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let top = a + (b - a) * sx;
    let bot = c + (d - c) * sx;
    top + (bot - top) * sy
}

/// Fractal noise, tileable over the texture, in roughly [0,1).
fn fbm(seed: u64, u: usize, v: usize, base_cells: i64, octaves: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut cells = base_cells;
    let mut norm = 0.0;
    for o in 0..octaves {
        let scale = cells as f32 / TEX_SIZE as f32;
        sum += amp
            * value_noise(
                seed.wrapping_add(o as u64 * 7919),
                u as f32 * scale,
                v as f32 * scale,
                cells,
            );
        norm += amp;
        amp *= 0.5;
        cells = (cells * 2).min(TEX_SIZE as i64);
    }
    sum / norm
}

fn scale_rgb(c: [u8; 3], f: f32) -> [u8; 3] {
    let s = |x: u8| (x as f32 * f).clamp(0.0, 255.0) as u8;
    [s(c[0]), s(c[1]), s(c[2])]
}

fn lerp_rgb(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    let l = |x: u8, y: u8| (x as f32 + (y as f32 - x as f32) * t).clamp(0.0, 255.0) as u8;
    [l(a[0], b[0]), l(a[1], b[1]), l(a[2], b[2])]
}

/// Generate a texture for `material` around `base` colour, deterministic in `seed`.
pub fn generate(material: Material, base: [u8; 3], seed: u64) -> Texture {
    let n = TEX_SIZE;
    let mut texels = vec![[0u8; 3]; n * n];
    for v in 0..n {
        for u in 0..n {
            let speck = hash01(seed ^ 0xABCD, u as i64, v as i64);
            let c = match material {
                Material::Wood => {
                    // Planks 16 texels wide along v, staggered seams, grain along u.
                    let plank = (v / 16) as i64;
                    let seam_off = (hash01(seed, plank, 3) * n as f32) as usize;
                    let pv = hash01(seed, plank, 1);
                    let grain = fbm(seed.wrapping_add(plank as u64), u, v * 4, 4, 3);
                    let ring = ((grain * 18.0).sin() * 0.5 + 0.5) * 0.25;
                    let mut f = 0.8 + 0.3 * pv - ring + 0.12 * (speck - 0.5);
                    if v.is_multiple_of(16) || (u + seam_off).is_multiple_of(n) {
                        f *= 0.45;
                    }
                    scale_rgb(base, f)
                }
                Material::Tiles => {
                    let (tu, tv) = (u / 16, v / 16);
                    let tile_var = hash01(seed, tu as i64, tv as i64);
                    if u.is_multiple_of(16) || v.is_multiple_of(16) {
                        scale_rgb(base, 0.45)
                    } else {
                        let f = 0.85 + 0.25 * tile_var + 0.18 * (speck - 0.5);
                        scale_rgb(base, f)
                    }
                }
                Material::Carpet => {
                    let nz = fbm(seed, u, v, 8, 3);
                    let loop_pat = if (u + v) % 4 < 2 { 1.0 } else { 0.9 };
                    let f = (0.7 + 0.5 * nz) * loop_pat + 0.35 * (speck - 0.5);
                    scale_rgb(base, f)
                }
                Material::Wallpaper => {
                    // Diamond motif plus stripes and fine noise.
                    let cu = (u % 16) as i32 - 8;
                    let cv = (v % 16) as i32 - 8;
                    let motif = (cu.abs() + cv.abs()) < 4;
                    let stripe = u.is_multiple_of(8);
                    let mut f = 0.95 + 0.1 * (speck - 0.5);
                    if motif {
                        f *= 0.7;
                    }
                    if stripe {
                        f *= 0.85;
                    }
                    scale_rgb(base, f)
                }
                Material::Brick => {
                    let row = v / 8;
                    let off = if row.is_multiple_of(2) { 0 } else { 8 };
                    let col = (u + off) / 16;
                    let mortar = v.is_multiple_of(8) || (u + off).is_multiple_of(16);
                    if mortar {
                        lerp_rgb([200, 195, 185], base, 0.2)
                    } else {
                        let bv = hash01(seed, col as i64, row as i64);
                        let f = 0.75 + 0.4 * bv + 0.2 * (speck - 0.5);
                        scale_rgb(base, f)
                    }
                }
                Material::Concrete | Material::Plaster => {
                    let nz = fbm(seed, u, v, 4, 4);
                    let amp = if material == Material::Concrete {
                        0.5
                    } else {
                        0.25
                    };
                    let mut f = 1.0 - amp * 0.5 + amp * nz + 0.2 * (speck - 0.5);
                    if speck > 0.97 {
                        f *= 0.6;
                    }
                    scale_rgb(base, f)
                }
                Material::Marble => {
                    let t = fbm(seed, u, v, 4, 4);
                    let vein = ((u as f32 * 0.1 + v as f32 * 0.05 + t * 8.0).sin()).abs();
                    let f = if vein < 0.08 { 0.55 } else { 0.95 + 0.1 * t };
                    scale_rgb(base, f + 0.08 * (speck - 0.5))
                }
                Material::Fabric => {
                    let weave = if (u % 2) ^ (v % 2) == 0 { 1.0 } else { 0.86 };
                    let nz = fbm(seed, u, v, 8, 2);
                    scale_rgb(base, weave * (0.8 + 0.35 * nz) + 0.15 * (speck - 0.5))
                }
                Material::Metal => {
                    let line = hash01(seed, 0, v as i64);
                    scale_rgb(base, 0.85 + 0.25 * line + 0.08 * (speck - 0.5))
                }
                Material::Ceramic | Material::Plastic => {
                    let nz = fbm(seed, u, v, 4, 2);
                    let mut f = 0.92 + 0.12 * nz + 0.06 * (speck - 0.5);
                    if speck > 0.985 {
                        f *= 0.8;
                    }
                    scale_rgb(base, f)
                }
                Material::Foliage => {
                    let nz = fbm(seed, u, v, 16, 2);
                    let leaf = hash01(seed, (u / 4) as i64, (v / 4) as i64);
                    let f = 0.5 + 0.6 * nz * leaf + 0.3 * (speck - 0.5);
                    scale_rgb(base, f)
                }
                Material::Canvas => {
                    // Abstract painting: blocks of random colour.
                    let bu = (u / 8) as i64;
                    let bv = (v / 8) as i64;
                    let h = hash01(seed, bu / 2, bv);
                    let palette = [
                        base,
                        [200, 60, 40],
                        [40, 90, 170],
                        [230, 200, 80],
                        [60, 140, 80],
                        [240, 240, 230],
                    ];
                    let idx = ((h * palette.len() as f32) as usize).min(palette.len() - 1);
                    scale_rgb(palette[idx], 0.85 + 0.3 * speck)
                }
                Material::Books => {
                    // Book spines: vertical stripes of varying colour along u.
                    let book = (u / 4) as i64;
                    let h = hash01(seed, book, 0);
                    let palette = [
                        [150, 40, 40],
                        [40, 60, 130],
                        [40, 110, 60],
                        [200, 170, 90],
                        [90, 60, 40],
                        [220, 220, 210],
                    ];
                    let idx = ((h * palette.len() as f32) as usize).min(palette.len() - 1);
                    let mut f = 0.8 + 0.3 * hash01(seed, book, 1);
                    if u.is_multiple_of(4) {
                        f *= 0.4;
                    }
                    if v % 16 == 3 {
                        f *= 0.7;
                    }
                    scale_rgb(palette[idx], f)
                }
                Material::Screen => {
                    let f = 0.8 + 0.4 * (v as f32 / n as f32) + 0.1 * (speck - 0.5);
                    scale_rgb(base, f)
                }
            };
            texels[v * n + u] = c;
        }
    }
    let mut acc = [0u64; 3];
    for t in &texels {
        for k in 0..3 {
            acc[k] += t[k] as u64;
        }
    }
    let cnt = texels.len() as u64;
    let mean = [
        (acc[0] / cnt) as u8,
        (acc[1] / cnt) as u8,
        (acc[2] / cnt) as u8,
    ];
    Texture { texels, mean }
}

/// Named colours an instruction can use, with their RGB.
pub const COLOURS: &[(&str, [u8; 3])] = &[
    ("white", [225, 222, 215]),
    ("black", [40, 40, 42]),
    ("grey", [130, 130, 132]),
    ("brown", [120, 80, 50]),
    ("beige", [205, 185, 150]),
    ("red", [170, 45, 40]),
    ("blue", [50, 80, 160]),
    ("green", [60, 130, 70]),
    ("yellow", [215, 185, 60]),
    ("orange", [210, 120, 45]),
    ("pink", [215, 140, 160]),
    ("purple", [110, 60, 130]),
];

/// RGB of a named colour (grey if unknown).
pub fn colour_rgb(name: &str) -> [u8; 3] {
    COLOURS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, c)| *c)
        .unwrap_or([130, 130, 132])
}
