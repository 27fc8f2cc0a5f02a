"""The MiniWorld episode set: R2R-CE episodes and their ground truth.

Each episode: a start in one room, a goal 0.4 m in front of an object in another room
one to three doorways away, a template instruction describing the route (see
:mod:`instructions`), the reference path (start, the doorways' centres, the goal) and,
in the gt file, the locations and actions of a shortest-path follower with Navi's body
(0.25 m, 10 degrees). Deterministic from the seed. Evaluation only.
"""

from __future__ import annotations

import math
import random
from typing import Optional

import numpy as np

from navi_adapter.episodes import DEFAULT_SUCCESS_RADIUS, write_json, yaw_from_direction, yaw_to_quaternion
from navi_adapter.grid import OccupancyGrid
from navi_adapter.miniworld import scenes as sc
from navi_adapter.miniworld.instructions import instruction
from navi_adapter.miniworld.world import BODY, BODY_RADIUS, Scene, move_forward, scene_for

MIN_GEODESIC = 4.0
MAX_GEODESIC = 20.0


def _eroded(grid: OccupancyGrid, cells: int) -> OccupancyGrid:
    f = grid.free.copy()
    for _ in range(cells):
        g = f.copy()
        g[1:, :] &= f[:-1, :]
        g[:-1, :] &= f[1:, :]
        g[:, 1:] &= f[:, :-1]
        g[:, :-1] &= f[:, 1:]
        f = g
    return OccupancyGrid(f, grid.origin_x, grid.origin_z, grid.cell)


def follow(scene: Scene, start: tuple[float, float], yaw: float, goal: tuple[float, float], max_actions: int = 500):
    """A shortest-path follower with the body's discrete actions. Returns (locations
    [x, z] start + one per forward step, actions 0 STOP 1 FORWARD 2 LEFT 3 RIGHT) or
    None if it fails to reach within 0.3 m of the goal."""
    safe = _eroded(scene.grid, 2)
    path = safe.path((start[0], 0, start[1]), (goal[0], 0, goal[1])) or scene.grid.path((start[0], 0, start[1]), (goal[0], 0, goal[1]))
    if path is None:
        return None
    x, z = start
    locs = [(x, z)]
    actions: list[int] = []
    idx = 1
    turn = math.radians(BODY.turn_step_deg)
    while len(actions) < max_actions - 1:
        while idx < len(path) - 1 and math.hypot(path[idx][0] - x, path[idx][1] - z) < 0.2:
            idx += 1
        tx, tz = path[idx]
        dist = math.hypot(tx - x, tz - z)
        if idx == len(path) - 1 and dist < BODY.forward_step_m / 2 + 0.01:
            break
        want = yaw_from_direction(tx - x, tz - z)
        err = math.atan2(math.sin(want - yaw), math.cos(want - yaw))
        if abs(err) > turn * 0.7:
            if err > 0:
                yaw += turn
                actions.append(2)
            else:
                yaw -= turn
                actions.append(3)
            yaw = math.atan2(math.sin(yaw), math.cos(yaw))
            continue
        nx, nz, hit = move_forward(scene, x, z, yaw, BODY.forward_step_m)
        actions.append(1)
        if (nx, nz) != (x, z):
            locs.append((nx, nz))
        x, z = nx, nz
        if hit:
            return None
    actions.append(0)
    if math.hypot(goal[0] - x, goal[1] - z) > 0.3:
        return None
    return locs, actions


def _goal_point(scene: Scene, obj: sc.ObjectSpec, rng: random.Random) -> Optional[tuple[float, float]]:
    room = scene.spec.rooms[obj.room]
    r = next((rad for ox, oz, rad in scene.obstacles if abs(ox - obj.x) < 1e-6 and abs(oz - obj.z) < 1e-6), 0.5)
    cx, cz = room.center
    base = math.atan2(cz - obj.z, cx - obj.x)
    for off in (0, 0.4, -0.4, 0.8, -0.8, 1.2, -1.2):
        a = base + off
        d = r + BODY_RADIUS + 0.4
        gx, gz = obj.x + math.cos(a) * d, obj.z + math.sin(a) * d
        if scene.grid.is_free(gx, gz) and not scene.blocked(gx, gz) and room.contains(gx, gz, 0.1):
            return (gx, gz)
    return None


def _start_point(scene: Scene, room: int, rng: random.Random) -> Optional[tuple[float, float]]:
    r = scene.spec.rooms[room]
    for _ in range(200):
        x = rng.uniform(r.min_x + 0.6, r.max_x - 0.6)
        z = rng.uniform(r.min_z + 0.6, r.max_z - 0.6)
        if scene.blocked(x, z, BODY_RADIUS + 0.3):
            continue
        return (x, z)
    return None


def make_episode(scene_id: str, episode_id: int, rng: random.Random, tries: int = 60):
    scene = scene_for(scene_id)
    spec = scene.spec
    for _ in range(tries):
        goal_obj = rng.choice(spec.objects)
        rooms = [i for i in range(len(spec.rooms)) if i != goal_obj.room]
        start_room = rng.choice(rooms)
        steps = spec.room_route(start_room, goal_obj.room)
        if not steps or len(steps) > 3:
            continue
        goal = _goal_point(scene, goal_obj, rng)
        start = _start_point(scene, start_room, rng)
        if goal is None or start is None:
            continue
        yaw = math.radians(rng.randrange(0, 360, 10)) - math.pi
        l = scene.grid.geodesic((start[0], 0, start[1]), (goal[0], 0, goal[1]))
        if not (MIN_GEODESIC <= l <= MAX_GEODESIC):
            continue
        # the route the shortest path takes must be the room route (trees: it is)
        fol = follow(scene, start, yaw, goal)
        if fol is None:
            continue
        locs, actions = fol
        heading = (-math.sin(yaw), -math.cos(yaw))
        text = instruction(spec, start, heading, start_room, steps, goal_obj, goal, rng)
        ref = [[start[0], 0.0, start[1]]]
        for k, _ in steps:
            cx, cz = spec.doors[k].center
            ref.append([cx, 0.0, cz])
        ref.append([goal[0], 0.0, goal[1]])
        r6 = lambda v: [round(float(c), 6) for c in v]  # noqa: E731
        ep = {
            "episode_id": episode_id,
            "trajectory_id": episode_id,
            "scene_id": scene_id,
            "start_position": r6([start[0], 0.0, start[1]]),
            "start_rotation": r6(yaw_to_quaternion(yaw)),
            "info": {"geodesic_distance": round(float(l), 6)},
            "goals": [{"position": r6([goal[0], 0.0, goal[1]]), "radius": DEFAULT_SUCCESS_RADIUS}],
            "instruction": {"instruction_text": text},
            "reference_path": [r6(p) for p in ref],
            "goal_object": goal_obj.info.phrase,
            "rooms_crossed": len(steps),
        }
        gt = {
            "locations": [r6([x, 0.0, z]) for x, z in locs],
            "actions": actions,
            "forward_steps": sum(1 for a in actions if a == 1),
        }
        return ep, gt
    return None


DEFAULT_SCENES = [
    "miniworld/fourrooms/1",
    "miniworld/fourrooms/2",
    "miniworld/fourrooms/3",
    "miniworld/hallway/1",
    "miniworld/hallway/2",
    "miniworld/threerooms/1",
    "miniworld/threerooms/2",
]


def generate(n: int = 20, seed: int = 7, scenes: Optional[list[str]] = None):
    rng = random.Random(seed)
    scenes = scenes or DEFAULT_SCENES
    episodes, gt = [], {}
    k = 0
    while len(episodes) < n:
        sid = scenes[k % len(scenes)]
        k += 1
        made = make_episode(sid, len(episodes) + 1, rng)
        if made is None:
            if k > n * 10:
                raise RuntimeError("could not generate enough episodes")
            continue
        ep, g = made
        episodes.append(ep)
        gt[str(ep["episode_id"])] = g
    return {"episodes": episodes}, gt


def write(prefix: str, n: int = 20, seed: int = 7, scenes: Optional[list[str]] = None) -> tuple[str, str]:
    """Writes ``{prefix}.json.gz`` and ``{prefix}_gt.json.gz``."""
    eps, gt = generate(n, seed, scenes)
    a, b = f"{prefix}.json.gz", f"{prefix}_gt.json.gz"
    write_json(a, eps)
    write_json(b, gt)
    return a, b


def preview(scene_id: str, path: str) -> None:
    """Six views from the centre of the first room and the occupancy map, as a PNG."""
    from navi_adapter.images import encode_png
    from navi_adapter.miniworld.world import render_at

    scene = scene_for(scene_id)
    cx, cz = scene.spec.rooms[0].center
    views = np.concatenate([render_at(scene, cx, cz, math.radians(a)) for a in range(0, 360, 60)], axis=1)
    with open(path, "wb") as f:
        f.write(encode_png(views))
