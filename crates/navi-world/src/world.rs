//! World description and floor-plan generation from a seed.

use std::collections::HashMap;

use navi_episodes::route::{Landmark, PortalKind, RoomType, Side};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::WorldError;
use crate::furnish;
use crate::geometry::{self, Geometry};
use crate::labels::Category;
use crate::nav::NavGrid;
use crate::texture::{self, Material, Texture};

/// Thickness of the gap (wall) between two rooms, metres.
pub const WALL_THICKNESS_M: f32 = 0.12;
/// Default agent radius used for the world's navigation grid, metres.
pub const DEFAULT_AGENT_RADIUS_M: f32 = 0.1;

/// What kind of building to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WorldKind {
    Home,
    Office,
}

/// Parameters of world generation. The same config always yields the same world.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WorldConfig {
    pub seed: u64,
    pub kind: WorldKind,
    /// Minimum number of rooms, the hallway included (>= 5).
    pub rooms_min: usize,
    /// Maximum number of rooms, the hallway included (<= 12).
    pub rooms_max: usize,
    /// Agent radius the navigation grid is inflated by, metres.
    pub agent_radius_m: f32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            seed: 0,
            kind: WorldKind::Home,
            rooms_min: 5,
            rooms_max: 12,
            agent_radius_m: DEFAULT_AGENT_RADIUS_M,
        }
    }
}

impl WorldConfig {
    /// A home or office config with default room counts.
    pub fn new(seed: u64, kind: WorldKind) -> Self {
        WorldConfig {
            seed,
            kind,
            ..Default::default()
        }
    }
}

/// Axis-aligned rectangle on the floor plane (x, z), metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Rect {
    pub x0: f32,
    pub z0: f32,
    pub x1: f32,
    pub z1: f32,
}

impl Rect {
    pub fn new(x0: f32, z0: f32, x1: f32, z1: f32) -> Self {
        Rect {
            x0: x0.min(x1),
            z0: z0.min(z1),
            x1: x0.max(x1),
            z1: z0.max(z1),
        }
    }
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }
    pub fn depth(&self) -> f32 {
        self.z1 - self.z0
    }
    pub fn center(&self) -> [f32; 2] {
        [(self.x0 + self.x1) * 0.5, (self.z0 + self.z1) * 0.5]
    }
    pub fn contains(&self, x: f32, z: f32) -> bool {
        x >= self.x0 && x <= self.x1 && z >= self.z0 && z <= self.z1
    }
    pub fn expand(&self, m: f32) -> Rect {
        Rect {
            x0: self.x0 - m,
            z0: self.z0 - m,
            x1: self.x1 + m,
            z1: self.z1 + m,
        }
    }
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.z0 < o.z1 && o.z0 < self.z1
    }
    pub fn inside(&self, o: &Rect) -> bool {
        self.x0 >= o.x0 && self.x1 <= o.x1 && self.z0 >= o.z0 && self.z1 <= o.z1
    }
    /// Euclidean distance from a point to the rectangle (0 inside).
    pub fn distance(&self, x: f32, z: f32) -> f32 {
        let dx = (self.x0 - x).max(0.0).max(x - self.x1);
        let dz = (self.z0 - z).max(0.0).max(z - self.z1);
        (dx * dx + dz * dz).sqrt()
    }
}

/// Which wall of a room (by the coordinate it lies at).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WallSide {
    MinZ,
    MaxZ,
    MinX,
    MaxX,
}

pub const WALL_SIDES: [WallSide; 4] = [
    WallSide::MinZ,
    WallSide::MaxZ,
    WallSide::MinX,
    WallSide::MaxX,
];

impl WallSide {
    /// Unit vector from this wall into the room (x, z).
    pub fn inward(self) -> [f32; 2] {
        match self {
            WallSide::MinZ => [0.0, 1.0],
            WallSide::MaxZ => [0.0, -1.0],
            WallSide::MinX => [1.0, 0.0],
            WallSide::MaxX => [-1.0, 0.0],
        }
    }
}

/// One room of the floor plan.
#[derive(Debug, Clone)]
pub struct Room {
    pub room_type: RoomType,
    /// Interior floor rectangle (walls lie outside it).
    pub rect: Rect,
    pub ceiling_m: f32,
    /// Rooms that share a style seed (same textures, same furnishing recipe) look alike.
    pub style_seed: u64,
    pub floor_material: Material,
    pub wall_material: Material,
    pub(crate) floor_tex: u16,
    pub(crate) wall_tex: u16,
    pub(crate) ceiling_tex: u16,
}

/// A passage between two rooms through the wall gap.
#[derive(Debug, Clone)]
pub struct Portal {
    pub kind: PortalKind,
    pub rooms: [usize; 2],
    /// The passage through the wall (the opening's footprint).
    pub passage: Rect,
    /// True when the wall runs along x (the passage is crossed along z).
    pub crosses_z: bool,
    /// Height of the opening, metres.
    pub height_m: f32,
    pub attributes: Vec<String>,
    pub(crate) frame_tex: u16,
}

impl Portal {
    /// Width of the opening, metres.
    pub fn width_m(&self) -> f32 {
        if self.crosses_z {
            self.passage.width()
        } else {
            self.passage.depth()
        }
    }
    /// The room on the other side from `room`.
    pub fn other(&self, room: usize) -> usize {
        if self.rooms[0] == room {
            self.rooms[1]
        } else {
            self.rooms[0]
        }
    }
}

/// An axis-aligned textured box, part of an object or fixture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxPart {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub(crate) tex: u16,
    /// Texture repeat, metres per tile.
    pub(crate) tile_m: f32,
    pub label: u8,
}

/// A piece of furniture or decoration.
#[derive(Debug, Clone)]
pub struct Object {
    pub category: Category,
    pub room: usize,
    pub parts: Vec<BoxPart>,
    /// Floor footprint (for paintings/clocks, the thin strip at the wall).
    pub footprint: Rect,
    /// Whether the footprint blocks walking.
    pub obstacle: bool,
    pub height_m: f32,
    /// Unit vector (x, z) the object faces (into the room).
    pub front: [f32; 2],
    pub colour: &'static str,
    pub material: Material,
    /// "small" / "large" when the instance is at an end of its category's size range.
    pub size: Option<&'static str>,
}

impl Object {
    /// Adjectives that are true of the object: colour, material, size.
    pub fn attributes(&self) -> Vec<String> {
        let mut v = vec![self.colour.to_string()];
        if let Some(m) = self.material.adjective() {
            v.push(m.to_string());
        }
        if let Some(s) = self.size {
            v.push(s.to_string());
        }
        v
    }
    /// This object as a route landmark on `side`.
    pub fn landmark(&self, side: Side) -> Landmark {
        Landmark {
            category: self.category.name().to_string(),
            attributes: self.attributes(),
            side,
        }
    }
    /// Centre of the footprint.
    pub fn center(&self) -> [f32; 2] {
        self.footprint.center()
    }
}

/// Deterministic texture registry of a world.
#[derive(Debug, Default)]
pub(crate) struct TexCache {
    seed: u64,
    map: HashMap<(Material, [u8; 3], u32), u16>,
    pub(crate) list: Vec<Texture>,
}

impl TexCache {
    pub(crate) fn new(seed: u64) -> Self {
        TexCache {
            seed,
            map: HashMap::new(),
            list: Vec::new(),
        }
    }
    pub(crate) fn get(&mut self, material: Material, colour: [u8; 3], variant: u32) -> u16 {
        if let Some(&i) = self.map.get(&(material, colour, variant)) {
            return i;
        }
        let s = self.seed
            ^ (u64::from(colour[0]) << 8 | u64::from(colour[1]) << 16 | u64::from(colour[2]) << 24)
            ^ ((material as u64) << 40)
            ^ (u64::from(variant) << 48);
        let t = texture::generate(material, colour, s);
        let idx = self.list.len() as u16;
        self.list.push(t);
        self.map.insert((material, colour, variant), idx);
        idx
    }
}

/// A generated indoor world: rooms, portals, objects, textures, render geometry and
/// the navigation grid. Evaluator/simulator side only.
#[derive(Debug)]
pub struct World {
    config: WorldConfig,
    rooms: Vec<Room>,
    portals: Vec<Portal>,
    objects: Vec<Object>,
    /// Door leaves and door frames (label door); some are obstacles.
    fixtures: Vec<(usize, BoxPart, bool)>,
    textures: Vec<Texture>,
    bounds: Rect,
    pub(crate) geom: Geometry,
    nav: NavGrid,
}

struct LayoutRoom {
    t: RoomType,
    rect: Rect,
    style_seed: u64,
}

fn dims_for(t: RoomType, rng: &mut ChaCha8Rng) -> (f32, f32) {
    let (w, d) = match t {
        RoomType::LivingRoom => ((4.5, 7.0), (4.0, 7.0)),
        RoomType::Kitchen => ((3.2, 5.0), (3.2, 5.0)),
        RoomType::Bathroom => ((3.0, 3.8), (3.0, 4.0)),
        RoomType::Bedroom => ((3.5, 5.0), (3.5, 5.0)),
        RoomType::DiningRoom => ((3.5, 5.5), (3.5, 5.0)),
        RoomType::Office => ((3.2, 5.0), (3.2, 5.0)),
        RoomType::Library => ((4.0, 6.5), (4.0, 6.0)),
        RoomType::Storage => ((3.0, 4.0), (3.0, 4.0)),
        RoomType::Laundry => ((3.0, 3.6), (3.0, 4.0)),
        RoomType::EntranceHall => ((3.0, 5.0), (3.0, 5.0)),
        RoomType::StairsLanding => ((4.6, 6.0), (3.2, 5.0)),
        RoomType::Hallway => ((3.0, 7.0), (1.2, 2.0)),
    };
    (rng.random_range(w.0..=w.1), rng.random_range(d.0..=d.1))
}

fn choose_types(kind: WorldKind, count: usize, rng: &mut ChaCha8Rng) -> Vec<RoomType> {
    use RoomType::*;
    let (mandatory, pool): (Vec<RoomType>, Vec<RoomType>) = match kind {
        WorldKind::Home => (
            vec![LivingRoom, Kitchen, Bathroom, Bedroom],
            vec![
                Bedroom, DiningRoom, Bedroom, Bathroom, Office, Laundry, Storage, Library, Bedroom,
                DiningRoom,
            ],
        ),
        WorldKind::Office => (
            vec![Office, Office, Kitchen, Bathroom],
            vec![
                Office, Office, Library, Storage, DiningRoom, Office, Bathroom, Office, LivingRoom,
                Storage,
            ],
        ),
    };
    let mut out: Vec<RoomType> = mandatory.into_iter().take(count).collect();
    let mut pool = pool;
    while out.len() < count {
        if pool.is_empty() {
            out.push(if kind == WorldKind::Home {
                Bedroom
            } else {
                Office
            });
        } else {
            let i = rng.random_range(0..pool.len());
            out.push(pool.swap_remove(i));
        }
    }
    // Shuffle (Fisher-Yates) so room order varies.
    for i in (1..out.len()).rev() {
        let j = rng.random_range(0..=i);
        out.swap(i, j);
    }
    out
}

fn portal_kind_for(t: RoomType, rng: &mut ChaCha8Rng) -> PortalKind {
    let r: f32 = rng.random();
    match t {
        RoomType::LivingRoom
        | RoomType::DiningRoom
        | RoomType::Kitchen
        | RoomType::EntranceHall
        | RoomType::StairsLanding => {
            if r < 0.45 {
                PortalKind::Archway
            } else if r < 0.8 {
                PortalKind::Doorway
            } else {
                PortalKind::Door
            }
        }
        _ => {
            if r < 0.65 {
                PortalKind::Door
            } else {
                PortalKind::Doorway
            }
        }
    }
}

fn portal_width(kind: PortalKind, rng: &mut ChaCha8Rng) -> f32 {
    match kind {
        PortalKind::Door => rng.random_range(0.9..=1.05),
        PortalKind::Doorway => rng.random_range(0.9..=1.25),
        PortalKind::Archway => rng.random_range(1.2..=1.6),
    }
}

impl World {
    /// Generate a world from `config`. Deterministic: the same config gives the same world.
    #[allow(clippy::needless_range_loop)]
    pub fn generate(config: &WorldConfig) -> Result<World, WorldError> {
        if config.rooms_min < 5 || config.rooms_max > 12 || config.rooms_min > config.rooms_max {
            return Err(WorldError::InvalidConfig(format!(
                "rooms_min..rooms_max must lie within 5..=12, got {}..{}",
                config.rooms_min, config.rooms_max
            )));
        }
        if !(0.0..=0.5).contains(&config.agent_radius_m) {
            return Err(WorldError::InvalidConfig(
                "agent_radius_m must be within 0..=0.5".into(),
            ));
        }
        let mut rng =
            ChaCha8Rng::seed_from_u64(config.seed ^ 0x005E_ED0F_u64.wrapping_mul(0x9E37_79B9));
        let n_total = rng.random_range(config.rooms_min..=config.rooms_max);
        let n_other = n_total - 1;
        let t = WALL_THICKNESS_M;
        let ceiling_m: f32 = rng.random_range(2.5..=3.0);

        // End rooms at the west/east ends of the corridor spine.
        let mut west: Option<RoomType> = None;
        let mut east: Option<RoomType> = None;
        if n_other >= 5 && rng.random::<f32>() < 0.75 {
            west = Some(RoomType::EntranceHall);
        }
        if n_other >= 6 && rng.random::<f32>() < 0.6 {
            east = Some(if rng.random::<f32>() < 0.6 {
                RoomType::StairsLanding
            } else {
                RoomType::LivingRoom
            });
        }
        let n_row = n_other - usize::from(west.is_some()) - usize::from(east.is_some());
        let mut types = choose_types(config.kind, n_row, &mut rng);
        if east == Some(RoomType::LivingRoom) && config.kind == WorldKind::Home {
            // Avoid two living rooms in small homes: turn the row's living room into a dining room.
            for ty in types.iter_mut() {
                if *ty == RoomType::LivingRoom {
                    *ty = RoomType::DiningRoom;
                    break;
                }
            }
        }
        let corridor_w: f32 = rng.random_range(1.2..=2.0);
        let cz0 = 0.0f32;
        let cz1 = corridor_w;

        // Look-alike bookkeeping: first instance of a type sets the template.
        let mut templates: HashMap<RoomType, (f32, f32, u64)> = HashMap::new();
        let look_alike_p = if config.kind == WorldKind::Office {
            0.8
        } else {
            0.6
        };
        let mut layout: Vec<LayoutRoom> = Vec::new();
        let n_north = n_row.div_ceil(2);
        let mut xs = [0.0f32, 0.0f32];
        for (i, ty) in types.iter().enumerate() {
            let row = if i < n_north { 0 } else { 1 };
            let (mut w, mut d) = dims_for(*ty, &mut rng);
            let mut style: u64 = rng.random();
            if let Some(&(tw, td, ts)) = templates.get(ty) {
                if rng.random::<f32>() < look_alike_p {
                    w = tw;
                    d = td;
                    style = ts;
                }
            } else {
                templates.insert(*ty, (w, d, style));
            }
            let x0 = xs[row];
            xs[row] += w + t;
            let rect = if row == 0 {
                Rect::new(x0, cz0 - t - d, x0 + w, cz0 - t)
            } else {
                Rect::new(x0, cz1 + t, x0 + w, cz1 + t + d)
            };
            layout.push(LayoutRoom {
                t: *ty,
                rect,
                style_seed: style,
            });
        }
        let corridor_x1 = xs[0].max(xs[1]) - t;
        let corridor_idx = layout.len();
        layout.push(LayoutRoom {
            t: RoomType::Hallway,
            rect: Rect::new(0.0, cz0, corridor_x1, cz1),
            style_seed: rng.random(),
        });
        let mut west_idx = None;
        let mut east_idx = None;
        if let Some(ty) = west {
            let (w, d) = dims_for(ty, &mut rng);
            let d = d.max(corridor_w + 0.6);
            let cc = (cz0 + cz1) * 0.5;
            west_idx = Some(layout.len());
            layout.push(LayoutRoom {
                t: ty,
                rect: Rect::new(-t - w, cc - d * 0.5, -t, cc + d * 0.5),
                style_seed: rng.random(),
            });
        }
        if let Some(ty) = east {
            let (w, d) = dims_for(ty, &mut rng);
            let d = d.max(corridor_w + 0.6);
            let cc = (cz0 + cz1) * 0.5;
            east_idx = Some(layout.len());
            layout.push(LayoutRoom {
                t: ty,
                rect: Rect::new(
                    corridor_x1 + t,
                    cc - d * 0.5,
                    corridor_x1 + t + w,
                    cc + d * 0.5,
                ),
                style_seed: rng.random(),
            });
        }

        // Portals.
        struct PortalSpec {
            kind: PortalKind,
            rooms: [usize; 2],
            passage: Rect,
            crosses_z: bool,
        }
        let mut specs: Vec<PortalSpec> = Vec::new();
        for i in 0..n_row {
            let r = layout[i].rect;
            let kind = portal_kind_for(layout[i].t, &mut rng);
            let w = portal_width(kind, &mut rng).min(r.width() - 0.8);
            let a0 = rng.random_range(r.x0 + 0.35..=r.x1 - 0.35 - w);
            let passage = if i < n_north {
                Rect::new(a0, cz0 - t, a0 + w, cz0)
            } else {
                Rect::new(a0, cz1, a0 + w, cz1 + t)
            };
            specs.push(PortalSpec {
                kind,
                rooms: [i, corridor_idx],
                passage,
                crosses_z: true,
            });
        }
        // Connecting doors between neighbours in the same row.
        for i in 0..n_row.saturating_sub(1) {
            let same_row = (i < n_north) == (i + 1 < n_north);
            if !same_row || rng.random::<f32>() >= 0.35 {
                continue;
            }
            let (a, b) = (layout[i].rect, layout[i + 1].rect);
            let z0 = a.z0.max(b.z0) + 0.35;
            let z1 = a.z1.min(b.z1) - 0.35;
            let kind = if rng.random::<f32>() < 0.5 {
                PortalKind::Door
            } else {
                PortalKind::Doorway
            };
            let w = portal_width(kind, &mut rng).min(1.0);
            if z1 - z0 < w {
                continue;
            }
            let p0 = rng.random_range(z0..=z1 - w);
            specs.push(PortalSpec {
                kind,
                rooms: [i, i + 1],
                passage: Rect::new(a.x1, p0, b.x0, p0 + w),
                crosses_z: false,
            });
        }
        for (end_idx, is_west) in [(west_idx, true), (east_idx, false)] {
            if let Some(e) = end_idx {
                let kind = portal_kind_for(layout[e].t, &mut rng);
                let w = portal_width(kind, &mut rng).min(corridor_w - 0.1);
                let p0 = rng.random_range(cz0 + 0.05..=cz1 - 0.05 - w);
                let passage = if is_west {
                    Rect::new(-t, p0, 0.0, p0 + w)
                } else {
                    Rect::new(corridor_x1, p0, corridor_x1 + t, p0 + w)
                };
                specs.push(PortalSpec {
                    kind,
                    rooms: [e, corridor_idx],
                    passage,
                    crosses_z: false,
                });
            }
        }

        // Normalise coordinates: everything positive with a 0.5 m margin.
        let mut minx = f32::MAX;
        let mut minz = f32::MAX;
        let mut maxx = f32::MIN;
        let mut maxz = f32::MIN;
        for l in &layout {
            minx = minx.min(l.rect.x0);
            minz = minz.min(l.rect.z0);
            maxx = maxx.max(l.rect.x1);
            maxz = maxz.max(l.rect.z1);
        }
        let (ox, oz) = (0.5 - minx + t, 0.5 - minz + t);
        let shift = |r: Rect| Rect::new(r.x0 + ox, r.z0 + oz, r.x1 + ox, r.z1 + oz);
        let bounds = Rect::new(0.0, 0.0, maxx + ox + 0.5 + t, maxz + oz + 0.5 + t);

        // Surfaces and textures.
        let mut tex = TexCache::new(config.seed);
        let mut rooms: Vec<Room> = Vec::new();
        for l in &layout {
            let mut srng = ChaCha8Rng::seed_from_u64(l.style_seed);
            let (fm, wm, fcol, wcol) = furnish::room_surfaces(l.t, &mut srng);
            let floor_tex = tex.get(fm, fcol, 0);
            let wall_tex = tex.get(wm, wcol, 1);
            let ceiling_tex = tex.get(Material::Plaster, [235, 233, 228], 2);
            rooms.push(Room {
                room_type: l.t,
                rect: shift(l.rect),
                ceiling_m,
                style_seed: l.style_seed,
                floor_material: fm,
                wall_material: wm,
                floor_tex,
                wall_tex,
                ceiling_tex,
            });
        }
        let mut portals: Vec<Portal> = Vec::new();
        let mut fixtures: Vec<(usize, BoxPart, bool)> = Vec::new();
        for s in specs {
            let passage = shift(s.passage);
            let height_m = match s.kind {
                PortalKind::Archway => (ceiling_m - 0.25).min(2.4),
                _ => rng.random_range(2.05..=2.15),
            };
            let (frame_colour, frame_name) = if rng.random::<f32>() < 0.5 {
                ([225, 222, 215], "white")
            } else {
                ([120, 80, 50], "brown")
            };
            let frame_tex = tex.get(Material::Wood, frame_colour, 3);
            let mut attributes = Vec::new();
            if s.kind == PortalKind::Door {
                attributes.push(frame_name.to_string());
                attributes.push("wooden".to_string());
                attributes.push("open".to_string());
            }
            let portal = Portal {
                kind: s.kind,
                rooms: s.rooms,
                passage,
                crosses_z: s.crosses_z,
                height_m,
                attributes,
                frame_tex,
            };
            // Door leaf opened 90 degrees into the non-hallway room, beside the opening.
            if s.kind == PortalKind::Door {
                let leaf_room = if rooms[s.rooms[0]].room_type == RoomType::Hallway {
                    s.rooms[1]
                } else {
                    s.rooms[0]
                };
                let rr = rooms[leaf_room].rect;
                let w = portal.width_m() - 0.02;
                let hinge_low = rng.random::<bool>();
                let fp = if portal.crosses_z {
                    let (za, zb) = if (rr.z1 - passage.z0).abs() < 1e-3 {
                        (rr.z1 - w, rr.z1)
                    } else {
                        (rr.z0, rr.z0 + w)
                    };
                    if hinge_low {
                        Rect::new(passage.x0 - 0.06, za, passage.x0 - 0.02, zb)
                    } else {
                        Rect::new(passage.x1 + 0.02, za, passage.x1 + 0.06, zb)
                    }
                } else {
                    let (xa, xb) = if (rr.x1 - passage.x0).abs() < 1e-3 {
                        (rr.x1 - w, rr.x1)
                    } else {
                        (rr.x0, rr.x0 + w)
                    };
                    if hinge_low {
                        Rect::new(xa, passage.z0 - 0.06, xb, passage.z0 - 0.02)
                    } else {
                        Rect::new(xa, passage.z1 + 0.02, xb, passage.z1 + 0.06)
                    }
                };
                let leaf_tex = tex.get(Material::Wood, frame_colour, 4);
                fixtures.push((
                    leaf_room,
                    BoxPart {
                        min: [fp.x0, 0.01, fp.z0],
                        max: [fp.x1, height_m - 0.02, fp.z1],
                        tex: leaf_tex,
                        tile_m: 1.0,
                        label: crate::labels::LABEL_DOOR,
                    },
                    true,
                ));
            }
            portals.push(portal);
        }

        // Furniture.
        let mut objects: Vec<Object> = Vec::new();
        for (ri, room) in rooms.iter().enumerate() {
            let mut keepouts: Vec<Rect> = Vec::new();
            for p in portals.iter().filter(|p| p.rooms.contains(&ri)) {
                keepouts.push(furnish::portal_keepout(p, &room.rect));
            }
            for (fr, part, _) in fixtures.iter().filter(|(fr, _, _)| *fr == ri) {
                let _ = fr;
                keepouts.push(
                    Rect::new(part.min[0], part.min[2], part.max[0], part.max[2]).expand(0.3),
                );
            }
            let openings: Vec<Rect> = portals
                .iter()
                .filter(|p| p.rooms.contains(&ri))
                .map(|p| p.passage.expand(0.15))
                .collect();
            let mut frng = ChaCha8Rng::seed_from_u64(room.style_seed ^ 0xF0F0);
            furnish::furnish_room(
                ri,
                room,
                &keepouts,
                &openings,
                &mut frng,
                &mut tex,
                &mut objects,
            );
        }

        let mut world = World {
            config: config.clone(),
            rooms,
            portals,
            objects,
            fixtures,
            textures: Vec::new(),
            bounds,
            geom: Geometry::default(),
            nav: NavGrid::empty(),
        };
        // Connectivity guarantee: drop obstacles in rooms whose portals/centres are not
        // mutually reachable until everything is connected.
        loop {
            let nav = NavGrid::build(&world, config.agent_radius_m);
            match nav.first_disconnected_room(&world) {
                None => {
                    world.nav = nav;
                    break;
                }
                Some(ri) => {
                    let pos = world
                        .objects
                        .iter()
                        .rposition(|o| o.room == ri && o.obstacle);
                    match pos {
                        Some(p) => {
                            world.objects.remove(p);
                        }
                        None => {
                            return Err(WorldError::Generation(format!(
                                "room {ri} unreachable even without furniture"
                            )));
                        }
                    }
                }
            }
        }
        world.textures = tex.list;
        world.geom = geometry::build(&world);
        Ok(world)
    }

    pub fn config(&self) -> &WorldConfig {
        &self.config
    }
    pub fn rooms(&self) -> &[Room] {
        &self.rooms
    }
    pub fn portals(&self) -> &[Portal] {
        &self.portals
    }
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }
    /// Door leaves (room, box, blocks walking).
    pub fn fixtures(&self) -> &[(usize, BoxPart, bool)] {
        &self.fixtures
    }
    /// Paints every surface in its texture's mean colour: untextured walls, floors and
    /// furniture, as in a plainer renderer than this one (the held-out world's plain
    /// surfaces), where point tracking and feature matching find little to hold.
    /// Geometry, labels and episodes are unchanged.
    pub fn plain_surfaces(&mut self) {
        for t in &mut self.textures {
            let mean = t.mean;
            t.texels.iter_mut().for_each(|x| *x = mean);
        }
    }

    pub(crate) fn textures(&self) -> &[Texture] {
        &self.textures
    }
    #[cfg(test)]
    pub(crate) fn textures_mut(&mut self) -> &mut Vec<Texture> {
        &mut self.textures
    }
    /// Floor-plane bounds of the whole world.
    pub fn bounds(&self) -> Rect {
        self.bounds
    }
    /// Navigation grid for the configured agent radius.
    pub fn nav(&self) -> &NavGrid {
        &self.nav
    }
    /// Index of the room whose interior contains (x, z), if any (None in wall gaps).
    pub fn room_index_at(&self, x: f32, z: f32) -> Option<usize> {
        self.rooms.iter().position(|r| r.rect.contains(x, z))
    }
    /// Room type at (x, z); inside a portal passage, the room on the nearer side.
    pub fn room_at(&self, x: f32, z: f32) -> Option<RoomType> {
        if let Some(i) = self.room_index_at(x, z) {
            return Some(self.rooms[i].room_type);
        }
        self.portal_index_at(x, z).map(|p| {
            let pr = &self.portals[p];
            let a = &self.rooms[pr.rooms[0]].rect;
            let b = &self.rooms[pr.rooms[1]].rect;
            if a.distance(x, z) <= b.distance(x, z) {
                self.rooms[pr.rooms[0]].room_type
            } else {
                self.rooms[pr.rooms[1]].room_type
            }
        })
    }
    /// Index of the portal whose passage contains (x, z).
    pub fn portal_index_at(&self, x: f32, z: f32) -> Option<usize> {
        self.portals.iter().position(|p| p.passage.contains(x, z))
    }
    /// Footprints that block walking (furniture and open door leaves).
    pub fn obstacle_footprints(&self) -> Vec<Rect> {
        let mut v: Vec<Rect> = self
            .objects
            .iter()
            .filter(|o| o.obstacle)
            .map(|o| o.footprint)
            .collect();
        for (_, part, blocks) in &self.fixtures {
            if *blocks {
                v.push(Rect::new(
                    part.min[0],
                    part.min[2],
                    part.max[0],
                    part.max[2],
                ));
            }
        }
        v
    }

    /// Build a tiny hand-made world (for tests and examples): rooms and portals given
    /// explicitly, no furniture.
    pub fn from_plan(
        rooms: &[(RoomType, Rect)],
        portals: &[(PortalKind, [usize; 2], Rect, bool)],
        ceiling_m: f32,
        agent_radius_m: f32,
    ) -> World {
        let mut tex = TexCache::new(7);
        let rooms: Vec<Room> = rooms
            .iter()
            .map(|(t, r)| Room {
                room_type: *t,
                rect: *r,
                ceiling_m,
                style_seed: 0,
                floor_material: Material::Wood,
                wall_material: Material::Wallpaper,
                floor_tex: tex.get(Material::Wood, [150, 100, 60], 0),
                wall_tex: tex.get(Material::Wallpaper, [200, 190, 170], 1),
                ceiling_tex: tex.get(Material::Plaster, [235, 233, 228], 2),
            })
            .collect();
        let frame_tex = tex.get(Material::Wood, [225, 222, 215], 3);
        let portals: Vec<Portal> = portals
            .iter()
            .map(|(k, rs, p, cz)| Portal {
                kind: *k,
                rooms: *rs,
                passage: *p,
                crosses_z: *cz,
                height_m: 2.1,
                attributes: vec![],
                frame_tex,
            })
            .collect();
        let mut bounds = Rect {
            x0: f32::MAX,
            z0: f32::MAX,
            x1: f32::MIN,
            z1: f32::MIN,
        };
        for r in &rooms {
            bounds = Rect {
                x0: bounds.x0.min(r.rect.x0),
                z0: bounds.z0.min(r.rect.z0),
                x1: bounds.x1.max(r.rect.x1),
                z1: bounds.z1.max(r.rect.z1),
            };
        }
        let bounds = bounds.expand(0.5);
        let cfg = WorldConfig {
            seed: 0,
            kind: WorldKind::Home,
            rooms_min: 5,
            rooms_max: 12,
            agent_radius_m,
        };
        let mut world = World {
            config: cfg,
            rooms,
            portals,
            objects: Vec::new(),
            fixtures: Vec::new(),
            textures: Vec::new(),
            bounds,
            geom: Geometry::default(),
            nav: NavGrid::empty(),
        };
        world.nav = NavGrid::build(&world, agent_radius_m);
        world.textures = tex.list;
        world.geom = geometry::build(&world);
        world
    }
}
