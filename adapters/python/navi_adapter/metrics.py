"""VLN-CE / habitat-lab episode metrics, with the same definitions and edge cases as
Navi's ``navi-episodes`` crate (``crates/navi-episodes/src/metrics.rs``):

- NE: geodesic distance from the final position to the goal;
- success: STOP called and NE < radius (strictly);
- oracle success: some visited position (the start included) closer than the radius;
- path length: sum of euclidean step lengths;
- SPL = S * l / max(l, p), l the start-goal geodesic; S when both are 0; 0 when l is
  not finite;
- nDTW = exp(-DTW(P, R) / (|R| * radius)), euclidean point cost, exact DTW, P the
  positions with consecutive duplicates removed, R the reference locations;
- SDTW = S * nDTW;
- steps: number of actions = len(positions) - 1.

Without a reference (empty R) nDTW and SDTW are ``None``: "not computed".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

Vec3 = Sequence[float]


def euclid(a: Vec3, b: Vec3) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


def path_length(positions: Sequence[Vec3]) -> float:
    return sum(euclid(positions[i], positions[i + 1]) for i in range(len(positions) - 1))


def dtw(a: Sequence[Vec3], b: Sequence[Vec3]) -> float:
    """Exact dynamic-time-warping distance, euclidean point cost; inf if either is empty."""
    if not a or not b:
        return math.inf
    inf = math.inf
    prev = [0.0] + [inf] * len(b)
    for p in a:
        cur = [inf] * (len(b) + 1)
        for j, q in enumerate(b):
            cur[j + 1] = euclid(p, q) + min(prev[j], prev[j + 1], cur[j])
        prev = cur
    return prev[len(b)]


def ndtw(positions: Sequence[Vec3], reference: Sequence[Vec3], radius: float) -> float:
    dedup: list[Vec3] = []
    for p in positions:
        if not dedup or tuple(dedup[-1]) != tuple(p):
            dedup.append(p)
    d = dtw(dedup, reference)
    return math.exp(-d / (len(reference) * radius))


@dataclass
class EpisodeMetrics:
    ne_m: float
    success: bool
    oracle_success: bool
    stop_called: bool
    path_length_m: float
    start_goal_geodesic_m: float
    spl: float
    ndtw: Optional[float]
    sdtw: Optional[float]
    steps: int


def episode_metrics(
    positions: Sequence[Vec3],
    stop_called: bool,
    reference: Sequence[Vec3],
    geodesic_to_goal: Callable[[Vec3], float],
    success_radius: float = 3.0,
    start_goal_geodesic: Optional[float] = None,
) -> EpisodeMetrics:
    """One episode's metrics. ``positions``: the start, then one per action taken.
    ``geodesic_to_goal`` may return ``inf`` for an unreachable point."""
    if not positions:
        raise ValueError("metrics need at least one agent position")
    if not math.isfinite(success_radius) or success_radius <= 0:
        raise ValueError(f"success radius must be finite and > 0, got {success_radius}")
    for p in list(positions) + list(reference):
        if not all(math.isfinite(v) for v in p):
            raise ValueError(f"non-finite position {p}")
    radius = success_radius
    ne = geodesic_to_goal(positions[-1])
    success = bool(stop_called and ne < radius)
    oracle = any(geodesic_to_goal(p) < radius for p in positions)
    p = path_length(positions)
    l = start_goal_geodesic if start_goal_geodesic is not None else geodesic_to_goal(positions[0])
    denom = max(l, p)
    if not success or not math.isfinite(l):
        spl = 0.0
    elif denom > 0:
        spl = l / denom
    else:
        spl = 1.0
    if reference:
        nd: Optional[float] = ndtw(positions, reference, radius)
        sd: Optional[float] = nd if success else 0.0
    else:
        nd = sd = None
    return EpisodeMetrics(
        ne_m=ne,
        success=success,
        oracle_success=oracle,
        stop_called=bool(stop_called),
        path_length_m=p,
        start_goal_geodesic_m=l,
        spl=spl,
        ndtw=nd,
        sdtw=sd,
        steps=len(positions) - 1,
    )
