//! Render geometry: every surface of the world is an axis-aligned textured rectangle
//! (quad), grouped per room so the renderer can cull whole rooms through portals.

use crate::labels::{LABEL_CEILING, LABEL_DOOR, LABEL_FLOOR, LABEL_WALL};
use crate::texture::TEX_SIZE;
use crate::world::{BoxPart, Portal, Rect, World};
use navi_episodes::route::PortalKind;

/// Offset added to texture coordinates so they stay positive (texels).
const UV_OFFSET: f32 = 65536.0;

/// Outward normal direction of a quad.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Normal {
    PosX,
    NegX,
    PosY,
    NegY,
    PosZ,
    NegZ,
}

/// A textured axis-aligned rectangle.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Quad {
    pub(crate) p: [[f32; 3]; 4],
    /// Texture coordinates in texels.
    pub(crate) uv: [[f32; 2]; 4],
    pub(crate) normal: Normal,
    /// Coordinate of the quad's plane along its normal axis.
    pub(crate) plane: f32,
    pub(crate) tex: u16,
    pub(crate) label: u8,
    /// Flat shading factor, 0..=256.
    pub(crate) shade: u16,
}

impl Quad {
    /// Whether the quad faces a camera at `c`.
    #[inline]
    pub(crate) fn faces(&self, c: [f32; 3]) -> bool {
        match self.normal {
            Normal::PosX => c[0] > self.plane,
            Normal::NegX => c[0] < self.plane,
            Normal::PosY => c[1] > self.plane,
            Normal::NegY => c[1] < self.plane,
            Normal::PosZ => c[2] > self.plane,
            Normal::NegZ => c[2] < self.plane,
        }
    }
}

/// Geometry of one object (or fixture) with its bounding box.
#[derive(Debug, Clone, Default)]
pub(crate) struct ObjGeom {
    pub(crate) min: [f32; 3],
    pub(crate) max: [f32; 3],
    pub(crate) quads: Vec<Quad>,
}

/// Geometry of one room: shell (floor, walls, ceiling, passages) and objects.
#[derive(Debug, Clone, Default)]
pub(crate) struct RoomGeom {
    pub(crate) shell: Vec<Quad>,
    pub(crate) objects: Vec<ObjGeom>,
    /// Indices of the portals of this room.
    pub(crate) portals: Vec<usize>,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct Geometry {
    pub(crate) rooms: Vec<RoomGeom>,
}

fn shade_for(n: Normal) -> u16 {
    match n {
        Normal::PosY => 250,
        Normal::NegY => 215,
        Normal::PosX => 235,
        Normal::NegX => 175,
        Normal::PosZ => 205,
        Normal::NegZ => 150,
    }
}

/// Axis-aligned quad: `n` normal, `plane` coordinate, (a0..a1, b0..b1) the in-plane
/// ranges over the quad's two in-plane axes: x-normal (z, y); y-normal (x, z); z-normal (x, y).
#[allow(clippy::too_many_arguments)]
pub(crate) fn quad(
    n: Normal,
    plane: f32,
    a: (f32, f32),
    b: (f32, f32),
    tex: u16,
    tile_m: f32,
    label: u8,
) -> Quad {
    let s = TEX_SIZE as f32 / tile_m;
    let corners = [(a.0, b.0), (a.1, b.0), (a.1, b.1), (a.0, b.1)];
    let mut p = [[0.0; 3]; 4];
    let mut uv = [[0.0; 2]; 4];
    for (i, (ca, cb)) in corners.iter().enumerate() {
        p[i] = match n {
            Normal::PosX | Normal::NegX => [plane, *cb, *ca],
            Normal::PosY | Normal::NegY => [*ca, plane, *cb],
            Normal::PosZ | Normal::NegZ => [*ca, *cb, plane],
        };
        uv[i] = match n {
            // Vertical faces: u along the face, v downwards from the top.
            Normal::PosX | Normal::NegX | Normal::PosZ | Normal::NegZ => {
                [UV_OFFSET + ca * s, UV_OFFSET - cb * s]
            }
            Normal::PosY | Normal::NegY => [UV_OFFSET + ca * s, UV_OFFSET + cb * s],
        };
    }
    Quad {
        p,
        uv,
        normal: n,
        plane,
        tex,
        label,
        shade: shade_for(n),
    }
}

/// The visible faces of a box (bottom face omitted when it sits on the floor).
pub(crate) fn box_quads(b: &BoxPart, out: &mut Vec<Quad>) {
    let (mn, mx) = (b.min, b.max);
    let (t, tile, l) = (b.tex, b.tile_m, b.label);
    out.push(quad(
        Normal::PosY,
        mx[1],
        (mn[0], mx[0]),
        (mn[2], mx[2]),
        t,
        tile,
        l,
    ));
    if mn[1] > 0.005 {
        out.push(quad(
            Normal::NegY,
            mn[1],
            (mn[0], mx[0]),
            (mn[2], mx[2]),
            t,
            tile,
            l,
        ));
    }
    out.push(quad(
        Normal::PosX,
        mx[0],
        (mn[2], mx[2]),
        (mn[1], mx[1]),
        t,
        tile,
        l,
    ));
    out.push(quad(
        Normal::NegX,
        mn[0],
        (mn[2], mx[2]),
        (mn[1], mx[1]),
        t,
        tile,
        l,
    ));
    out.push(quad(
        Normal::PosZ,
        mx[2],
        (mn[0], mx[0]),
        (mn[1], mx[1]),
        t,
        tile,
        l,
    ));
    out.push(quad(
        Normal::NegZ,
        mn[2],
        (mn[0], mx[0]),
        (mn[1], mx[1]),
        t,
        tile,
        l,
    ));
}

fn obj_geom(parts: &[BoxPart]) -> ObjGeom {
    let mut g = ObjGeom {
        min: [f32::MAX; 3],
        max: [f32::MIN; 3],
        quads: Vec::new(),
    };
    for p in parts {
        for k in 0..3 {
            g.min[k] = g.min[k].min(p.min[k]);
            g.max[k] = g.max[k].max(p.max[k]);
        }
        box_quads(p, &mut g.quads);
    }
    g
}

/// Openings of a wall: (along0, along1, height) sorted by along0.
fn openings(
    portals: &[(usize, &Portal)],
    on_wall: impl Fn(&Portal) -> bool,
    crosses_z: bool,
) -> Vec<(f32, f32, f32)> {
    let mut v: Vec<(f32, f32, f32)> = portals
        .iter()
        .filter(|(_, p)| p.crosses_z == crosses_z && on_wall(p))
        .map(|(_, p)| {
            if crosses_z {
                (p.passage.x0, p.passage.x1, p.height_m)
            } else {
                (p.passage.z0, p.passage.z1, p.height_m)
            }
        })
        .collect();
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    v
}

#[allow(clippy::too_many_arguments)]
fn wall_with_openings(
    out: &mut Vec<Quad>,
    n: Normal,
    plane: f32,
    a0: f32,
    a1: f32,
    ceil: f32,
    ops: &[(f32, f32, f32)],
    tex: u16,
) {
    let tile = 1.0;
    let mut cur = a0;
    for &(o0, o1, h) in ops {
        if o0 > cur {
            out.push(quad(
                n,
                plane,
                (cur, o0),
                (0.0, ceil),
                tex,
                tile,
                LABEL_WALL,
            ));
        }
        if h < ceil {
            out.push(quad(n, plane, (o0, o1), (h, ceil), tex, tile, LABEL_WALL));
        }
        cur = o1;
    }
    if a1 > cur {
        out.push(quad(
            n,
            plane,
            (cur, a1),
            (0.0, ceil),
            tex,
            tile,
            LABEL_WALL,
        ));
    }
}

fn passage_quads(p: &Portal, floor_tex: u16, out: &mut Vec<Quad>) {
    let r = p.passage;
    let h = p.height_m;
    let t = p.frame_tex;
    out.push(quad(
        Normal::PosY,
        0.0,
        (r.x0, r.x1),
        (r.z0, r.z1),
        floor_tex,
        1.0,
        LABEL_FLOOR,
    ));
    out.push(quad(
        Normal::NegY,
        h,
        (r.x0, r.x1),
        (r.z0, r.z1),
        t,
        1.0,
        LABEL_DOOR,
    ));
    if p.crosses_z {
        out.push(quad(
            Normal::PosX,
            r.x0,
            (r.z0, r.z1),
            (0.0, h),
            t,
            1.0,
            LABEL_DOOR,
        ));
        out.push(quad(
            Normal::NegX,
            r.x1,
            (r.z0, r.z1),
            (0.0, h),
            t,
            1.0,
            LABEL_DOOR,
        ));
    } else {
        out.push(quad(
            Normal::PosZ,
            r.z0,
            (r.x0, r.x1),
            (0.0, h),
            t,
            1.0,
            LABEL_DOOR,
        ));
        out.push(quad(
            Normal::NegZ,
            r.z1,
            (r.x0, r.x1),
            (0.0, h),
            t,
            1.0,
            LABEL_DOOR,
        ));
    }
}

/// Door casing boxes on the wall face of `room` around the opening.
fn casing(p: &Portal, room: &Rect, out: &mut Vec<BoxPart>) {
    if p.kind == PortalKind::Archway {
        return;
    }
    let r = p.passage;
    let h = p.height_m;
    let w = 0.07;
    let t = 0.02;
    let mk = |min: [f32; 3], max: [f32; 3]| BoxPart {
        min,
        max,
        tex: p.frame_tex,
        tile_m: 1.0,
        label: LABEL_DOOR,
    };
    if p.crosses_z {
        let (z0, z1) = if (room.z1 - r.z0).abs() < 1e-3 {
            (room.z1 - t, room.z1)
        } else {
            (room.z0, room.z0 + t)
        };
        out.push(mk([r.x0 - w, 0.0, z0], [r.x0, h + w, z1]));
        out.push(mk([r.x1, 0.0, z0], [r.x1 + w, h + w, z1]));
        out.push(mk([r.x0, h, z0], [r.x1, h + w, z1]));
    } else {
        let (x0, x1) = if (room.x1 - r.x0).abs() < 1e-3 {
            (room.x1 - t, room.x1)
        } else {
            (room.x0, room.x0 + t)
        };
        out.push(mk([x0, 0.0, r.z0 - w], [x1, h + w, r.z0]));
        out.push(mk([x0, 0.0, r.z1], [x1, h + w, r.z1 + w]));
        out.push(mk([x0, h, r.z0], [x1, h + w, r.z1]));
    }
}

/// Build the render geometry of a world.
pub(crate) fn build(world: &World) -> Geometry {
    let eps = 1e-3;
    let mut rooms = Vec::new();
    for (ri, room) in world.rooms().iter().enumerate() {
        let r = room.rect;
        let ceil = room.ceiling_m;
        let mine: Vec<(usize, &Portal)> = world
            .portals()
            .iter()
            .enumerate()
            .filter(|(_, p)| p.rooms.contains(&ri))
            .collect();
        let mut shell = Vec::new();
        shell.push(quad(
            Normal::PosY,
            0.0,
            (r.x0, r.x1),
            (r.z0, r.z1),
            room.floor_tex,
            1.0,
            LABEL_FLOOR,
        ));
        shell.push(quad(
            Normal::NegY,
            ceil,
            (r.x0, r.x1),
            (r.z0, r.z1),
            room.ceiling_tex,
            1.5,
            LABEL_CEILING,
        ));
        let wt = room.wall_tex;
        let ops = openings(&mine, |p| (p.passage.z1 - r.z0).abs() < eps, true);
        wall_with_openings(&mut shell, Normal::PosZ, r.z0, r.x0, r.x1, ceil, &ops, wt);
        let ops = openings(&mine, |p| (p.passage.z0 - r.z1).abs() < eps, true);
        wall_with_openings(&mut shell, Normal::NegZ, r.z1, r.x0, r.x1, ceil, &ops, wt);
        let ops = openings(&mine, |p| (p.passage.x1 - r.x0).abs() < eps, false);
        wall_with_openings(&mut shell, Normal::PosX, r.x0, r.z0, r.z1, ceil, &ops, wt);
        let ops = openings(&mine, |p| (p.passage.x0 - r.x1).abs() < eps, false);
        wall_with_openings(&mut shell, Normal::NegX, r.x1, r.z0, r.z1, ceil, &ops, wt);
        let mut objects = Vec::new();
        let mut trims = Vec::new();
        for (_, p) in &mine {
            passage_quads(p, room.floor_tex, &mut shell);
            casing(p, &r, &mut trims);
        }
        if !trims.is_empty() {
            objects.push(obj_geom(&trims));
        }
        for (fr, part, _) in world.fixtures() {
            if *fr == ri {
                objects.push(obj_geom(std::slice::from_ref(part)));
            }
        }
        for o in world.objects().iter().filter(|o| o.room == ri) {
            objects.push(obj_geom(&o.parts));
        }
        rooms.push(RoomGeom {
            shell,
            objects,
            portals: mine.iter().map(|(i, _)| *i).collect(),
        });
    }
    Geometry { rooms }
}
