//! Navigation grid: occupancy from walls and furniture footprints, inflated by the
//! agent radius, with geodesic distance fields (8-neighbour Dijkstra) and smoothed
//! shortest paths.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use rand::Rng;

use crate::world::World;

/// Grid resolution, metres per cell.
pub const CELL_M: f32 = 0.05;

/// Occupancy grid of the floor. A cell is navigable when a disk of the agent radius
/// around its centre lies in free floor (rooms and portal passages minus furniture),
/// and it belongs to the main connected component.
#[derive(Debug, Clone)]
pub struct NavGrid {
    origin: [f32; 2],
    nx: usize,
    nz: usize,
    radius_m: f32,
    free: Vec<bool>,
    /// Per room: (navigable cells in the main component, free cells cut off from it).
    room_stats: Vec<(usize, usize)>,
}

/// Geodesic distance from a goal to every navigable cell.
#[derive(Debug, Clone)]
pub struct DistanceField {
    origin: [f32; 2],
    nx: usize,
    nz: usize,
    dist: Vec<f32>,
    /// Next cell towards the goal (u32::MAX at the goal / unreachable).
    next: Vec<u32>,
    goal: [f32; 3],
    goal_cell: usize,
}

const NEIGHBOURS: [(i32, i32, f32); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f32::consts::SQRT_2),
    (1, -1, std::f32::consts::SQRT_2),
    (-1, 1, std::f32::consts::SQRT_2),
    (-1, -1, std::f32::consts::SQRT_2),
];

impl NavGrid {
    pub(crate) fn empty() -> NavGrid {
        NavGrid {
            origin: [0.0, 0.0],
            nx: 0,
            nz: 0,
            radius_m: 0.0,
            free: Vec::new(),
            room_stats: Vec::new(),
        }
    }

    /// Build the grid for `world` and an agent of `radius_m`.
    pub fn build(world: &World, radius_m: f32) -> NavGrid {
        let b = world.bounds();
        let nx = (b.width() / CELL_M).ceil() as usize + 1;
        let nz = (b.depth() / CELL_M).ceil() as usize + 1;
        let origin = [b.x0, b.z0];
        let n = nx * nz;
        let mut raw = vec![false; n];
        let center = |i: usize, j: usize| {
            [
                origin[0] + (i as f32 + 0.5) * CELL_M,
                origin[1] + (j as f32 + 0.5) * CELL_M,
            ]
        };
        let mut cell_room = vec![u16::MAX; n];
        for j in 0..nz {
            for i in 0..nx {
                let [x, z] = center(i, j);
                if let Some(r) = world.room_index_at(x, z) {
                    raw[j * nx + i] = true;
                    cell_room[j * nx + i] = r as u16;
                } else if world.portal_index_at(x, z).is_some() {
                    raw[j * nx + i] = true;
                }
            }
        }
        let half = CELL_M * 0.5;
        for fp in world.obstacle_footprints() {
            let e = fp.expand(half * 0.5);
            let i0 = (((e.x0 - origin[0]) / CELL_M).floor().max(0.0)) as usize;
            let i1 = ((((e.x1 - origin[0]) / CELL_M).ceil()) as usize).min(nx);
            let j0 = (((e.z0 - origin[1]) / CELL_M).floor().max(0.0)) as usize;
            let j1 = ((((e.z1 - origin[1]) / CELL_M).ceil()) as usize).min(nz);
            for j in j0..j1 {
                for i in i0..i1 {
                    let [x, z] = center(i, j);
                    if e.contains(x, z) {
                        raw[j * nx + i] = false;
                    }
                }
            }
        }
        // Inflate by the radius.
        let rc = (radius_m / CELL_M).ceil() as i32;
        let mut disk = Vec::new();
        for dj in -rc..=rc {
            for di in -rc..=rc {
                if ((di * di + dj * dj) as f32).sqrt() * CELL_M <= radius_m + 1e-4
                    && (di != 0 || dj != 0)
                {
                    disk.push((di, dj));
                }
            }
        }
        let mut free = vec![false; n];
        for j in 0..nz {
            for i in 0..nx {
                if !raw[j * nx + i] {
                    continue;
                }
                let ok = disk.iter().all(|&(di, dj)| {
                    let (ii, jj) = (i as i32 + di, j as i32 + dj);
                    ii >= 0
                        && jj >= 0
                        && (ii as usize) < nx
                        && (jj as usize) < nz
                        && raw[jj as usize * nx + ii as usize]
                });
                free[j * nx + i] = ok;
            }
        }
        // Keep the largest 8-connected component.
        let mut comp = vec![u32::MAX; n];
        let mut sizes: Vec<usize> = Vec::new();
        let mut queue = VecDeque::new();
        for s in 0..n {
            if !free[s] || comp[s] != u32::MAX {
                continue;
            }
            let id = sizes.len() as u32;
            let mut size = 0;
            comp[s] = id;
            queue.push_back(s);
            while let Some(c) = queue.pop_front() {
                size += 1;
                let (ci, cj) = ((c % nx) as i32, (c / nx) as i32);
                for &(di, dj, _) in &NEIGHBOURS {
                    let (ii, jj) = (ci + di, cj + dj);
                    if ii < 0 || jj < 0 || ii as usize >= nx || jj as usize >= nz {
                        continue;
                    }
                    let k = jj as usize * nx + ii as usize;
                    if free[k] && comp[k] == u32::MAX {
                        comp[k] = id;
                        queue.push_back(k);
                    }
                }
            }
            sizes.push(size);
        }
        let main = sizes
            .iter()
            .enumerate()
            .max_by_key(|(_, s)| **s)
            .map(|(i, _)| i as u32)
            .unwrap_or(0);
        let mut room_stats = vec![(0usize, 0usize); world.rooms().len()];
        for k in 0..n {
            if !free[k] {
                continue;
            }
            let in_main = comp[k] == main;
            if cell_room[k] != u16::MAX {
                let st = &mut room_stats[cell_room[k] as usize];
                if in_main {
                    st.0 += 1;
                } else {
                    st.1 += 1;
                }
            }
            if !in_main {
                free[k] = false;
            }
        }
        NavGrid {
            origin,
            nx,
            nz,
            radius_m,
            free,
            room_stats,
        }
    }

    /// First room that is not (mostly) reachable from the main component.
    pub(crate) fn first_disconnected_room(&self, _world: &World) -> Option<usize> {
        self.room_stats
            .iter()
            .position(|&(main, other)| main < 20 || other * 10 > main)
    }

    pub fn agent_radius_m(&self) -> f32 {
        self.radius_m
    }
    pub fn cell_m(&self) -> f32 {
        CELL_M
    }
    /// Grid size in cells (x, z).
    pub fn dims(&self) -> (usize, usize) {
        (self.nx, self.nz)
    }

    fn cell_of(&self, x: f32, z: f32) -> Option<usize> {
        let i = ((x - self.origin[0]) / CELL_M).floor();
        let j = ((z - self.origin[1]) / CELL_M).floor();
        if i < 0.0 || j < 0.0 || i as usize >= self.nx || j as usize >= self.nz {
            return None;
        }
        Some(j as usize * self.nx + i as usize)
    }

    fn center(&self, k: usize) -> [f32; 2] {
        [
            self.origin[0] + ((k % self.nx) as f32 + 0.5) * CELL_M,
            self.origin[1] + ((k / self.nx) as f32 + 0.5) * CELL_M,
        ]
    }

    /// Whether the agent can stand at (x, z).
    pub fn is_navigable(&self, x: f32, z: f32) -> bool {
        self.cell_of(x, z).is_some_and(|k| self.free[k])
    }

    /// Nearest navigable point (cell centre) within `max_m`, or the point itself if navigable.
    pub fn snap_to_navigable(&self, p: [f32; 3], max_m: f32) -> Option<[f32; 3]> {
        if self.is_navigable(p[0], p[2]) {
            return Some(p);
        }
        let r = (max_m / CELL_M).ceil() as i32;
        let ci = ((p[0] - self.origin[0]) / CELL_M).floor() as i32;
        let cj = ((p[2] - self.origin[1]) / CELL_M).floor() as i32;
        let mut best: Option<(f32, usize)> = None;
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i as usize >= self.nx || j as usize >= self.nz {
                    continue;
                }
                let k = j as usize * self.nx + i as usize;
                if !self.free[k] {
                    continue;
                }
                let c = self.center(k);
                let d = ((c[0] - p[0]).powi(2) + (c[1] - p[2]).powi(2)).sqrt();
                if d <= max_m && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, k));
                }
            }
        }
        best.map(|(_, k)| {
            let c = self.center(k);
            [c[0], 0.0, c[1]]
        })
    }

    /// A uniformly random navigable cell centre.
    pub fn sample_navigable<R: Rng + ?Sized>(&self, rng: &mut R) -> Option<[f32; 3]> {
        if self.free.is_empty() {
            return None;
        }
        for _ in 0..100_000 {
            let k = rng.random_range(0..self.free.len());
            if self.free[k] {
                let c = self.center(k);
                return Some([c[0], 0.0, c[1]]);
            }
        }
        None
    }

    /// Whether the straight segment a-b stays on navigable cells (exact grid
    /// traversal: every cell the segment touches must be navigable).
    pub fn line_of_sight(&self, a: [f32; 3], b: [f32; 3]) -> bool {
        let fx0 = (a[0] - self.origin[0]) / CELL_M;
        let fz0 = (a[2] - self.origin[1]) / CELL_M;
        let fx1 = (b[0] - self.origin[0]) / CELL_M;
        let fz1 = (b[2] - self.origin[1]) / CELL_M;
        let (mut i, mut j) = (fx0.floor() as i64, fz0.floor() as i64);
        let (ie, je) = (fx1.floor() as i64, fz1.floor() as i64);
        let ok = |i: i64, j: i64| {
            i >= 0
                && j >= 0
                && (i as usize) < self.nx
                && (j as usize) < self.nz
                && self.free[j as usize * self.nx + i as usize]
        };
        if !ok(i, j) {
            return false;
        }
        let dx = fx1 - fx0;
        let dz = fz1 - fz0;
        let si: i64 = if dx > 0.0 { 1 } else { -1 };
        let sj: i64 = if dz > 0.0 { 1 } else { -1 };
        let tdx = if dx.abs() > 1e-9 {
            (1.0 / dx).abs()
        } else {
            f32::INFINITY
        };
        let tdz = if dz.abs() > 1e-9 {
            (1.0 / dz).abs()
        } else {
            f32::INFINITY
        };
        let mut tmx = if dx > 0.0 {
            (fx0.floor() + 1.0 - fx0) * tdx
        } else if dx < 0.0 {
            (fx0 - fx0.floor()) * tdx
        } else {
            f32::INFINITY
        };
        let mut tmz = if dz > 0.0 {
            (fz0.floor() + 1.0 - fz0) * tdz
        } else if dz < 0.0 {
            (fz0 - fz0.floor()) * tdz
        } else {
            f32::INFINITY
        };
        let max_steps = (ie - i).abs() + (je - j).abs() + 2;
        for _ in 0..max_steps {
            if i == ie && j == je {
                return true;
            }
            if (tmx - tmz).abs() < 1e-6 {
                // Passing through a cell corner: both side cells must be free.
                if !ok(i + si, j) || !ok(i, j + sj) {
                    return false;
                }
                i += si;
                j += sj;
                tmx += tdx;
                tmz += tdz;
            } else if tmx < tmz {
                i += si;
                tmx += tdx;
            } else {
                j += sj;
                tmz += tdz;
            }
            if tmx.min(tmz) > 1.0 + 1e-6 && !(i == ie && j == je) {
                // Numerical drift: finish on the end cell check.
                return ok(ie, je) && ok(i, j);
            }
            if !ok(i, j) {
                return false;
            }
        }
        i == ie && j == je
    }

    /// Geodesic distance field to `goal` (snapped to the grid within 0.5 m).
    pub fn distance_field(&self, goal: [f32; 3]) -> Option<DistanceField> {
        let g = self.snap_to_navigable(goal, 0.5)?;
        let gk = self.cell_of(g[0], g[2])?;
        let n = self.free.len();
        let mut dist = vec![f32::INFINITY; n];
        let mut next = vec![u32::MAX; n];
        let c = self.center(gk);
        dist[gk] = ((c[0] - goal[0]).powi(2) + (c[1] - goal[2]).powi(2)).sqrt();
        let mut heap = BinaryHeap::new();
        heap.push(Reverse((dist[gk].to_bits(), gk as u32)));
        let nx = self.nx as i32;
        let nz = self.nz as i32;
        while let Some(Reverse((db, k))) = heap.pop() {
            let k = k as usize;
            let d = f32::from_bits(db);
            if d > dist[k] {
                continue;
            }
            let (ci, cj) = ((k % self.nx) as i32, (k / self.nx) as i32);
            for &(di, dj, w) in &NEIGHBOURS {
                let (ii, jj) = (ci + di, cj + dj);
                if ii < 0 || jj < 0 || ii >= nx || jj >= nz {
                    continue;
                }
                let m = (jj * nx + ii) as usize;
                if !self.free[m] {
                    continue;
                }
                if di != 0
                    && dj != 0
                    && (!self.free[(cj * nx + ii) as usize] || !self.free[(jj * nx + ci) as usize])
                {
                    continue;
                }
                let nd = d + w * CELL_M;
                if nd < dist[m] {
                    dist[m] = nd;
                    next[m] = k as u32;
                    heap.push(Reverse((nd.to_bits(), m as u32)));
                }
            }
        }
        Some(DistanceField {
            origin: self.origin,
            nx: self.nx,
            nz: self.nz,
            dist,
            next,
            goal,
            goal_cell: gk,
        })
    }

    /// Smoothed shortest path from `a` to `b` (both snapped within 0.5 m): waypoints
    /// including both ends, y = 0.
    pub fn shortest_path(&self, a: [f32; 3], b: [f32; 3]) -> Option<Vec<[f32; 3]>> {
        let field = self.distance_field(b)?;
        self.path_on_field(&field, a)
    }

    /// Smoothed path from `a` to the field's goal.
    pub fn path_on_field(&self, field: &DistanceField, a: [f32; 3]) -> Option<Vec<[f32; 3]>> {
        let a = self.snap_to_navigable(a, 0.5)?;
        let mut k = self.cell_of(a[0], a[2])?;
        if !field.dist[k].is_finite() {
            return None;
        }
        let mut pts = vec![a];
        let mut guard = 0;
        while k != field.goal_cell {
            let nk = field.next[k];
            if nk == u32::MAX || guard > self.free.len() {
                return None;
            }
            k = nk as usize;
            let c = self.center(k);
            pts.push([c[0], 0.0, c[1]]);
            guard += 1;
        }
        let g = field.goal;
        let g = if self.is_navigable(g[0], g[2]) {
            g
        } else {
            *pts.last().unwrap_or(&g)
        };
        pts.push([g[0], 0.0, g[2]]);
        let mut path = self.string_pull(&pts);
        self.local_refine(&mut path);
        self.tighten(&mut path);
        Some(path)
    }

    fn string_pull(&self, pts: &[[f32; 3]]) -> Vec<[f32; 3]> {
        if pts.len() <= 2 {
            return pts.to_vec();
        }
        let last = pts.len() - 1;
        let mut out = vec![pts[0]];
        let mut i = 0;
        while i < last {
            let mut j = i + 1;
            // Advance in strides first, then refine.
            while j + 8 <= last && self.line_of_sight(pts[i], pts[j + 8]) {
                j += 8;
            }
            while j < last && self.line_of_sight(pts[i], pts[j + 1]) {
                j += 1;
            }
            out.push(pts[j]);
            i = j;
        }
        out
    }

    /// Move each interior waypoint to the nearby cell centre (within 0.4 m) that
    /// minimises the length through it while keeping line of sight to its
    /// neighbours; drop waypoints that become unnecessary. Escapes the local minima
    /// of greedy string pulling at corners.
    fn local_refine(&self, pts: &mut Vec<[f32; 3]>) {
        const R: i64 = 8;
        let dist =
            |a: [f32; 3], b: [f32; 3]| ((a[0] - b[0]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        for _ in 0..6 {
            let mut improved = false;
            let mut i = 1;
            while i + 1 < pts.len() {
                let (a, p, b) = (pts[i - 1], pts[i], pts[i + 1]);
                if self.line_of_sight(a, b) {
                    pts.remove(i);
                    improved = true;
                    continue;
                }
                let mut best = dist(a, p) + dist(p, b);
                let mut best_p = p;
                let ci = ((p[0] - self.origin[0]) / CELL_M).floor() as i64;
                let cj = ((p[2] - self.origin[1]) / CELL_M).floor() as i64;
                for dj in -R..=R {
                    for di in -R..=R {
                        let (ii, jj) = (ci + di, cj + dj);
                        if ii < 0 || jj < 0 || ii as usize >= self.nx || jj as usize >= self.nz {
                            continue;
                        }
                        let k = jj as usize * self.nx + ii as usize;
                        if !self.free[k] {
                            continue;
                        }
                        let c2 = self.center(k);
                        let c = [c2[0], 0.0, c2[1]];
                        let l = dist(a, c) + dist(c, b);
                        if l < best - 1e-4 && self.line_of_sight(a, c) && self.line_of_sight(c, b) {
                            best = l;
                            best_p = c;
                        }
                    }
                }
                if best_p != p {
                    pts[i] = best_p;
                    improved = true;
                }
                i += 1;
            }
            if !improved {
                break;
            }
        }
    }

    /// Pull interior waypoints toward the chord of their neighbours while keeping line
    /// of sight, so the path hugs (inflated) corners like a taut string.
    fn tighten(&self, pts: &mut Vec<[f32; 3]>) {
        for _ in 0..12 {
            let mut moved = 0.0f32;
            let mut i = 1;
            while i + 1 < pts.len() {
                let (a, p, b) = (pts[i - 1], pts[i], pts[i + 1]);
                if self.line_of_sight(a, b) {
                    pts.remove(i);
                    moved += 1.0;
                    continue;
                }
                let (abx, abz) = (b[0] - a[0], b[2] - a[2]);
                let l2 = (abx * abx + abz * abz).max(1e-9);
                let t = (((p[0] - a[0]) * abx + (p[2] - a[2]) * abz) / l2).clamp(0.0, 1.0);
                let q = [a[0] + abx * t, 0.0, a[2] + abz * t];
                let at = |s: f32| [p[0] + (q[0] - p[0]) * s, 0.0, p[2] + (q[2] - p[2]) * s];
                let (mut lo, mut hi) = (0.0f32, 1.0f32);
                for _ in 0..12 {
                    let mid = 0.5 * (lo + hi);
                    let c = at(mid);
                    if self.line_of_sight(a, c) && self.line_of_sight(c, b) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let c = at(lo);
                moved += ((c[0] - p[0]).powi(2) + (c[2] - p[2]).powi(2)).sqrt();
                pts[i] = c;
                i += 1;
            }
            if moved < 1e-3 {
                break;
            }
        }
    }

    /// Accurate geodesic distance from `a` to the field's goal (smoothed path on a
    /// precomputed field: no new Dijkstra, so cheap enough for per-step metrics).
    pub fn geodesic_on_field(&self, field: &DistanceField, a: [f32; 3]) -> Option<f32> {
        self.path_on_field(field, a).map(|p| path_length(&p))
    }

    /// Geodesic (shortest walkable) distance between two points, metres; None if
    /// unreachable. Accurate to a few centimetres (smoothed grid path).
    pub fn geodesic_distance(&self, a: [f32; 3], b: [f32; 3]) -> Option<f32> {
        self.shortest_path(a, b).map(|p| path_length(&p))
    }
}

/// Length of a polyline in the floor plane.
pub fn path_length(p: &[[f32; 3]]) -> f32 {
    p.windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][2] - w[0][2]).powi(2)).sqrt())
        .sum()
}

impl DistanceField {
    pub fn goal(&self) -> [f32; 3] {
        self.goal
    }

    fn cell_of(&self, x: f32, z: f32) -> Option<(i32, i32)> {
        let i = ((x - self.origin[0]) / CELL_M).floor();
        let j = ((z - self.origin[1]) / CELL_M).floor();
        if i < 0.0 || j < 0.0 || i as usize >= self.nx || j as usize >= self.nz {
            return None;
        }
        Some((i as i32, j as i32))
    }

    /// Approximate geodesic distance (8-neighbour metric) from (x, z) to the goal;
    /// INFINITY when unreachable.
    pub fn distance(&self, x: f32, z: f32) -> f32 {
        let Some((ci, cj)) = self.cell_of(x, z) else {
            return f32::INFINITY;
        };
        let mut best = f32::INFINITY;
        for dj in -1..=1 {
            for di in -1..=1 {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i as usize >= self.nx || j as usize >= self.nz {
                    continue;
                }
                let k = j as usize * self.nx + i as usize;
                let d = self.dist[k];
                if !d.is_finite() {
                    continue;
                }
                let cx = self.origin[0] + (i as f32 + 0.5) * CELL_M;
                let cz = self.origin[1] + (j as f32 + 0.5) * CELL_M;
                best = best.min(d + ((cx - x).powi(2) + (cz - z).powi(2)).sqrt());
            }
        }
        best
    }

    /// Cells along the descent from (x, z) toward the goal, up to `max_cells`, as points.
    pub(crate) fn descent(&self, x: f32, z: f32, max_cells: usize) -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        let Some((i, j)) = self.cell_of(x, z) else {
            return out;
        };
        let mut k = j as usize * self.nx + i as usize;
        for _ in 0..max_cells {
            let nk = self.next[k];
            if nk == u32::MAX {
                break;
            }
            k = nk as usize;
            out.push([
                self.origin[0] + ((k % self.nx) as f32 + 0.5) * CELL_M,
                0.0,
                self.origin[1] + ((k / self.nx) as f32 + 0.5) * CELL_M,
            ]);
        }
        if k == self.goal_cell {
            out.push(self.goal);
        }
        out
    }
}
