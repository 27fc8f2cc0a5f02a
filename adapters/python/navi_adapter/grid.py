"""Geodesic distances on an occupancy grid, for simulators without a navmesh.

``free[i, j]`` says whether the body's *centre* may be at the centre of cell (i, j)
(row i along z, column j along x): obstacles are already inflated by the body radius.
Distances come from Dijkstra over a 16-neighbourhood (the 8 neighbours and the 8 knight
moves, each move allowed only where the cells it crosses are free), which reads at most
~2.7 % above the true shortest path in open space; a point with a free straight line to
the target gets the exact euclidean distance. Fields are cached per target cell.
"""

from __future__ import annotations

import heapq
import math
from collections import OrderedDict
from typing import Optional, Sequence

import numpy as np

_MOVES: list[tuple[int, int, float, tuple[tuple[int, int], ...]]] = []
for di, dj in [(-1, 0), (1, 0), (0, -1), (0, 1)]:
    _MOVES.append((di, dj, 1.0, ()))
for di, dj in [(-1, -1), (-1, 1), (1, -1), (1, 1)]:
    _MOVES.append((di, dj, math.sqrt(2), ((di, 0), (0, dj))))
for di, dj in [(-2, -1), (-2, 1), (2, -1), (2, 1), (-1, -2), (1, -2), (-1, 2), (1, 2)]:
    # the two cells a knight move passes between
    if abs(di) == 2:
        via = ((di // 2, 0), (di // 2, dj))
    else:
        via = ((0, dj // 2), (di, dj // 2))
    _MOVES.append((di, dj, math.sqrt(5), via))


class OccupancyGrid:
    def __init__(self, free: np.ndarray, origin_x: float, origin_z: float, cell_m: float, cache_size: int = 64):
        self.free = np.asarray(free, dtype=bool)
        self.nz, self.nx = self.free.shape
        self.origin_x = float(origin_x)
        self.origin_z = float(origin_z)
        self.cell = float(cell_m)
        self._fields: "OrderedDict[tuple[int, int], np.ndarray]" = OrderedDict()
        self._cache_size = cache_size

    # ---- coordinates ----

    def cell_of(self, x: float, z: float) -> tuple[int, int]:
        return (int(math.floor((z - self.origin_z) / self.cell)), int(math.floor((x - self.origin_x) / self.cell)))

    def center(self, i: int, j: int) -> tuple[float, float]:
        return (self.origin_x + (j + 0.5) * self.cell, self.origin_z + (i + 0.5) * self.cell)

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.nz and 0 <= j < self.nx

    def is_free(self, x: float, z: float) -> bool:
        i, j = self.cell_of(x, z)
        return self.inside(i, j) and bool(self.free[i, j])

    def nearest_free(self, x: float, z: float, max_cells: int = 6) -> Optional[tuple[int, int]]:
        i0, j0 = self.cell_of(x, z)
        best, best_d = None, math.inf
        for r in range(0, max_cells + 1):
            for i in range(i0 - r, i0 + r + 1):
                for j in range(j0 - r, j0 + r + 1):
                    if max(abs(i - i0), abs(j - j0)) != r or not self.inside(i, j) or not self.free[i, j]:
                        continue
                    cx, cz = self.center(i, j)
                    d = math.hypot(cx - x, cz - z)
                    if d < best_d:
                        best, best_d = (i, j), d
            if best is not None:
                return best
        return None

    def line_free(self, ax: float, az: float, bx: float, bz: float) -> bool:
        """Whether every point of the segment lies in a free cell (sampled every half
        cell)."""
        d = math.hypot(bx - ax, bz - az)
        n = max(1, int(math.ceil(d / (self.cell * 0.5))))
        if n <= 4:
            for k in range(n + 1):
                t = k / n
                if not self.is_free(ax + (bx - ax) * t, az + (bz - az) * t):
                    return False
            return True
        t = np.linspace(0.0, 1.0, n + 1)
        i = np.floor((az + (bz - az) * t - self.origin_z) / self.cell).astype(np.int64)
        j = np.floor((ax + (bx - ax) * t - self.origin_x) / self.cell).astype(np.int64)
        if i.min() < 0 or j.min() < 0 or i.max() >= self.nz or j.max() >= self.nx:
            return False
        return bool(self.free[i, j].all())

    # ---- distance fields ----

    def field_to(self, x: float, z: float) -> Optional[np.ndarray]:
        """Distance (m) from every cell centre to (x, z); inf where unreachable.
        ``None`` when (x, z) is not near any free cell."""
        goal = self.nearest_free(x, z)
        if goal is None:
            return None
        f = self._fields.get(goal)
        if f is not None:
            self._fields.move_to_end(goal)
            return f
        f = self._dijkstra(goal, x, z)
        self._fields[goal] = f
        if len(self._fields) > self._cache_size:
            self._fields.popitem(last=False)
        return f

    def _dijkstra(self, goal: tuple[int, int], x: float, z: float) -> np.ndarray:
        nz, nx = self.nz, self.nx
        free = self.free.ravel().tolist()
        dist = [math.inf] * (nz * nx)
        heap: list[tuple[float, int]] = []
        gi, gj = goal
        # Seed the cells around the target that see it in a straight line.
        r = 3
        for i in range(gi - r, gi + r + 1):
            for j in range(gj - r, gj + r + 1):
                if self.inside(i, j) and free[i * nx + j]:
                    cx, cz = self.center(i, j)
                    if (i, j) == goal or self.line_free(cx, cz, x, z):
                        d = math.hypot(cx - x, cz - z)
                        if d < dist[i * nx + j]:
                            dist[i * nx + j] = d
                            heap.append((d, i * nx + j))
        heapq.heapify(heap)
        cell = self.cell
        moves = [(di, dj, c * cell, [(a, b) for a, b in via]) for di, dj, c, via in _MOVES]
        while heap:
            d, k = heapq.heappop(heap)
            if d > dist[k]:
                continue
            i, j = divmod(k, nx)
            for di, dj, c, via in moves:
                ni, nj = i + di, j + dj
                if ni < 0 or nj < 0 or ni >= nz or nj >= nx:
                    continue
                nk = ni * nx + nj
                if not free[nk]:
                    continue
                ok = True
                for a, b in via:
                    if not free[(i + a) * nx + (j + b)]:
                        ok = False
                        break
                if not ok:
                    continue
                nd = d + c
                if nd < dist[nk]:
                    dist[nk] = nd
                    heapq.heappush(heap, (nd, nk))
        return np.array(dist, dtype=np.float64).reshape(nz, nx)

    #: How much :meth:`geodesic_fast` may read above the true distance (relative).
    FAST_OVERESTIMATE = 0.03

    def _straight(self, ax: float, az: float, bx: float, bz: float) -> Optional[float]:
        """The distance a -> b when the straight line between them is walkable."""
        if self.is_free(ax, az) and self.line_free(ax, az, bx, bz):
            return math.hypot(bx - ax, bz - az)
        return None

    def geodesic_fast(self, a: Sequence[float], b: Sequence[float]) -> float:
        """The field's estimate of the walkable distance a -> b (3-vectors; y
        ignored): exact along a free straight line, else at most
        :attr:`FAST_OVERESTIMATE` high."""
        ax, az, bx, bz = float(a[0]), float(a[2]), float(b[0]), float(b[2])
        straight = self._straight(ax, az, bx, bz)
        if straight is not None:
            return straight
        f = self.field_to(bx, bz)
        if f is None:
            return math.inf
        i0, j0 = self.cell_of(ax, az)
        best = math.inf
        for r in (2, 4):
            for i in range(i0 - r, i0 + r + 1):
                for j in range(j0 - r, j0 + r + 1):
                    if not self.inside(i, j) or not self.free[i, j] or not math.isfinite(f[i, j]):
                        continue
                    cx, cz = self.center(i, j)
                    if r == 2 and not self.line_free(ax, az, cx, cz):
                        continue
                    best = min(best, math.hypot(cx - ax, cz - az) + f[i, j])
            if math.isfinite(best):
                return best
        return best

    def geodesic(self, a: Sequence[float], b: Sequence[float]) -> float:
        """Shortest walkable distance a -> b: the length of :meth:`path` (the field's
        path pulled taut), ``inf`` when unreachable."""
        ax, az, bx, bz = float(a[0]), float(a[2]), float(b[0]), float(b[2])
        straight = self._straight(ax, az, bx, bz)
        if straight is not None:
            return straight
        p = self.path(a, b)
        if p is None:
            return math.inf
        return sum(math.hypot(q[0] - p_[0], q[1] - p_[1]) for p_, q in zip(p, p[1:]))

    def _descend(self, f: np.ndarray, start: tuple[int, int], bx: float, bz: float) -> list[tuple[int, int]]:
        cells = [start]
        cur = start
        seen = {cur}
        limit = self.nx * self.nz
        while f[cur] > 0 and len(cells) < limit:
            cx, cz = self.center(*cur)
            if self.line_free(cx, cz, bx, bz):
                break
            i, j = cur
            best, best_v = None, f[cur]
            for di, dj, c, via in _MOVES:
                ni, nj = i + di, j + dj
                if not self.inside(ni, nj) or not self.free[ni, nj]:
                    continue
                if any(not self.free[i + p, j + q] for p, q in via):
                    continue
                v = f[ni, nj]
                if v < best_v - 1e-9:
                    best, best_v = (ni, nj), v
            if best is None or best in seen:
                break
            cur = best
            seen.add(cur)
            cells.append(cur)
        return cells

    def path(self, a: Sequence[float], b: Sequence[float]) -> Optional[list[tuple[float, float]]]:
        """A shortest path a -> b as (x, z) waypoints: down the field, then pulled
        taut (each waypoint joined to the farthest later one it sees in a straight
        line). ``None`` when unreachable."""
        ax, az, bx, bz = float(a[0]), float(a[2]), float(b[0]), float(b[2])
        f = self.field_to(bx, bz)
        if f is None:
            return None
        # start from the free cell next to a that sees it and is nearest the goal
        i0, j0 = self.cell_of(ax, az)
        start, best = None, math.inf
        for i in range(i0 - 2, i0 + 3):
            for j in range(j0 - 2, j0 + 3):
                if self.inside(i, j) and self.free[i, j] and math.isfinite(f[i, j]):
                    cx, cz = self.center(i, j)
                    v = math.hypot(cx - ax, cz - az) + f[i, j]
                    if v < best and (not self.is_free(ax, az) or self.line_free(ax, az, cx, cz)):
                        start, best = (i, j), v
        if start is None:
            start = self.nearest_free(ax, az)
            if start is None or not math.isfinite(f[start]):
                return None
        cells = self._descend(f, start, bx, bz)
        pts = [(ax, az)] + [self.center(*c) for c in cells] + [(bx, bz)]
        out = [pts[0]]
        k = 0
        n = len(pts)
        while k < n - 1:
            # farthest visible point by doubling then bisection (visibility along a
            # taut grid path is monotone enough for this)
            lo, step_ = k + 1, 1
            while lo + step_ < n and self.line_free(*pts[k], *pts[lo + step_]):
                lo += step_
                step_ *= 2
            hi = min(n - 1, lo + step_)
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if self.line_free(*pts[k], *pts[mid]):
                    lo = mid
                else:
                    hi = mid
            if hi != lo and self.line_free(*pts[k], *pts[hi]):
                lo = hi
            out.append(pts[lo])
            k = lo
        return out

    # ---- drawing ----

    def draw(
        self,
        polylines: Sequence[tuple[Sequence[Sequence[float]], tuple[int, int, int]]] = (),
        markers: Sequence[tuple[Sequence[float], tuple[int, int, int]]] = (),
        px_per_cell: int = 3,
    ) -> np.ndarray:
        """An RGB top-down map (+x right, +z down): free space light, the rest dark,
        with polylines and markers given as ([x, y, z] points, colour)."""
        s = px_per_cell
        img = np.where(self.free[:, :, None], np.uint8(235), np.uint8(60)).astype(np.uint8)
        img = np.repeat(np.repeat(img, s, axis=0), s, axis=1)
        img = np.repeat(img, 3, axis=2) if img.shape[2] == 1 else img
        h, w = img.shape[:2]

        def px(p):
            return ((p[0] - self.origin_x) / self.cell * s, (p[2] - self.origin_z) / self.cell * s)

        def dot(x, y, colour, r):
            x0, x1 = max(0, int(x - r)), min(w, int(x + r + 1))
            y0, y1 = max(0, int(y - r)), min(h, int(y + r + 1))
            if x0 < x1 and y0 < y1:
                img[y0:y1, x0:x1] = colour

        for pts, colour in polylines:
            for a, b in zip(pts, list(pts)[1:]):
                (ax, ay), (bx, by) = px(a), px(b)
                n = max(1, int(math.hypot(bx - ax, by - ay)))
                for k in range(n + 1):
                    t = k / n
                    dot(ax + (bx - ax) * t, ay + (by - ay) * t, colour, 1)
            if len(pts) == 1:
                dot(*px(pts[0]), colour, 1)
        for p, colour in markers:
            dot(*px(p), colour, 4)
        return img
