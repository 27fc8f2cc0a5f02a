"""The MiniWorld reference adapter: a :class:`navi_adapter.World` rendered by
MiniWorld (Farama, pyglet 1.5 / OpenGL), headless on the CPU.

- Scenes come from :mod:`scenes` (deterministic from the scene id) and are built with
  MiniWorld's own primitives: rectangular rooms with textured walls, floors and
  ceilings, joined by doorways (``connect_rooms`` portals), and its mesh, box and ball
  entities.
- Navi's body: 0.25 m forward steps and 10 degree turns, 90 degree hfov, 224 x 224 RGB,
  camera 1.25 m above the floor. MiniWorld's own step sizes and noise are not used: the
  agent is moved directly. Walls and objects stop the body (no sliding): a forward step
  that would touch one advances to the last free point on the way (in 2 cm steps) and
  counts as a collision.
- Geodesic distances come from an occupancy grid of the scene (5 cm cells, obstacles
  inflated by the body radius), see :mod:`navi_adapter.grid`.
- All OpenGL work (building scenes, rendering) runs on one dedicated thread: a GL
  context is current on one thread at a time, and the gRPC server is multi-threaded.

Headless rendering: ``pyglet.options["headless"] = True`` (EGL; with no GPU Mesa's
llvmpipe software rasteriser is used). Set ``MINIWORLD_ADAPTER_HEADLESS=0`` to use a normal X
display instead (e.g. under ``xvfb-run``).
"""

from __future__ import annotations

import math
import os
import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from typing import Optional, Sequence

import numpy as np

from navi_adapter.episodes import Episode, EpisodeSet, Vec3
from navi_adapter.grid import OccupancyGrid
from navi_adapter.miniworld import scenes as sc
from navi_adapter.world import Action, BodySpec, Pose, World

def _set_pyglet_options() -> None:
    """Must run before anything imports ``pyglet.gl`` (MiniWorld does on import, and
    pyglet opens its shadow window then)."""
    import pyglet

    if os.environ.get("MINIWORLD_ADAPTER_HEADLESS", "1") != "0":
        pyglet.options["headless"] = True
    pyglet.options["debug_gl"] = False


_set_pyglet_options()

BODY = BodySpec(hfov_deg=90.0, image_width=224, image_height=224, forward_step_m=0.25, turn_step_deg=10.0, camera_height_m=1.25)
BODY_RADIUS = 0.2
GRID_CELL = 0.05
SCENE_CACHE = int(os.environ.get("MINIWORLD_ADAPTER_SCENE_CACHE", "8"))


# ---------------------------------------------------------------------------------
# The GL thread


class _GL:
    """One thread owns every GL context; everything GL is submitted to it."""

    _pool: Optional[ThreadPoolExecutor] = None
    _lock = threading.Lock()

    @classmethod
    def run(cls, fn, *args):
        with cls._lock:
            if cls._pool is None:
                cls._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="navi-gl", initializer=_init_pyglet)
            pool = cls._pool
        return pool.submit(fn, *args).result()


def _init_pyglet():
    _set_pyglet_options()
    _patch_texture_loading()


def _patch_texture_loading():
    """MiniWorld's ``Texture.load`` converts pixels with pyglet's pure-Python regex
    swizzle (about 1 s per texture here); with Pillow installed, load the same RGBA
    rows (bottom-up, as pyglet gives them) with Pillow and numpy instead."""
    try:
        from PIL import Image as PilImage
    except ImportError:
        return
    import pyglet
    from miniworld import opengl
    from pyglet import gl

    def load(cls, tex_path):
        im = PilImage.open(tex_path).convert("RGBA")
        rows = np.ascontiguousarray(np.asarray(im)[::-1])
        h, w = rows.shape[:2]
        tex = pyglet.image.Texture.create(w, h, gl.GL_RGBA)
        gl.glEnable(tex.target)
        gl.glBindTexture(tex.target, tex.id)
        gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGB, w, h, 0, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, rows.ctypes.data)
        gl.glHint(gl.GL_GENERATE_MIPMAP_HINT, gl.GL_NICEST)
        gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
        gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
        return tex

    opengl.Texture.load = classmethod(load)


# ---------------------------------------------------------------------------------
# Scenes


class Scene:
    """A built scene: the MiniWorld env (GL side), its occupancy grid and spec."""

    def __init__(self, spec: sc.SceneSpec, env, grid: OccupancyGrid, wall_segs: np.ndarray, obstacles):
        self.spec = spec
        self.env = env
        self.grid = grid
        self.wall_segs = wall_segs  # (N, 2, 2) x-z segments
        self.obstacles = obstacles  # [(x, z, radius)]
        self.lock = threading.Lock()

    # -- collision geometry (exact, not the grid) --

    def blocked(self, x: float, z: float, radius: float = BODY_RADIUS) -> bool:
        p = np.array([x, z])
        a = self.wall_segs[:, 0, :]
        b = self.wall_segs[:, 1, :]
        ab = b - a
        t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-12), 0, 1)
        c = a + t[:, None] * ab
        if np.any(np.linalg.norm(c - p, axis=1) < radius):
            return True
        for ox, oz, r in self.obstacles:
            if math.hypot(x - ox, z - oz) < r + radius:
                return True
        # outside every room and doorway: off the floor plan
        return not self.on_floor(x, z)

    def on_floor(self, x: float, z: float) -> bool:
        for r in self.spec.rooms:
            if r.min_x <= x <= r.max_x and r.min_z <= z <= r.max_z:
                return True
        for d in self.spec.doors:
            if d.axis == "x":
                if d.lo <= x <= d.hi and abs(z - d.at) <= sc.WALL_GAP / 2 + 1e-6:
                    return True
            elif d.lo <= z <= d.hi and abs(x - d.at) <= sc.WALL_GAP / 2 + 1e-6:
                return True
        return False


def _build_scene(scene_id: str) -> Scene:
    """On the GL thread."""
    from miniworld.entity import Ball, Box, MeshEnt
    from miniworld.miniworld import MiniWorldEnv

    spec = sc.build_scene(scene_id)

    class SceneEnv(MiniWorldEnv):
        def _gen_world(self):
            rooms = []
            for r in spec.rooms:
                rooms.append(
                    self.add_rect_room(
                        min_x=r.min_x,
                        max_x=r.max_x,
                        min_z=r.min_z,
                        max_z=r.max_z,
                        wall_tex=r.wall_tex,
                        floor_tex=r.floor_tex,
                        ceil_tex=r.ceil_tex,
                        wall_height=sc.WALL_HEIGHT,
                    )
                )
            for d in spec.doors:
                kw = {"min_x": d.lo, "max_x": d.hi} if d.axis == "x" else {"min_z": d.lo, "max_z": d.hi}
                self.connect_rooms(rooms[d.a], rooms[d.b], max_y=sc.DOOR_HEIGHT, **kw)
            for o in spec.objects:
                k = o.info
                if k.kind == "mesh":
                    ent = MeshEnt(mesh_name=k.mesh, height=k.size, static=True)
                elif k.kind == "box":
                    ent = Box(color=k.color, size=k.size)
                else:
                    ent = Ball(color=k.color, size=k.size)
                self.place_entity(ent, pos=np.array([o.x, 0.0, o.z]), dir=o.dir)
            cx, cz = spec.rooms[0].center
            self.place_entity(self.agent, pos=np.array([cx, 0.0, cz]), dir=0.0)

    env = SceneEnv(
        obs_width=BODY.image_width,
        obs_height=BODY.image_height,
        window_width=64,
        window_height=64,
        max_episode_steps=10**9,
        domain_rand=False,
    )
    # One light above the middle of the floor plan (MiniWorld's default sits at the
    # origin, a corner of these layouts), then rebuild the static display list.
    env.light_pos = [(env.min_x + env.max_x) / 2, 6.0, (env.min_z + env.max_z) / 2]
    env.light_ambient = [0.45, 0.45, 0.45]
    env._render_static()
    _configure_camera(env.agent)

    segs = np.asarray(env.wall_segs)[:, :, [0, 2]].astype(np.float64)
    obstacles = [(float(e.pos[0]), float(e.pos[2]), float(e.radius)) for e in env.entities if e is not env.agent]
    grid = _occupancy(spec, segs, obstacles)
    return Scene(spec, env, grid, segs, obstacles)


def _configure_camera(agent) -> None:
    agent.radius = BODY_RADIUS
    agent.cam_height = BODY.camera_height_m
    agent.cam_fwd_disp = 0.0
    agent.cam_pitch = 0.0
    # square image: the vertical fov is the horizontal one
    vf = 2 * math.degrees(math.atan(math.tan(math.radians(BODY.hfov_deg) / 2) * BODY.image_height / BODY.image_width))
    agent.cam_fov_y = vf


def _occupancy(spec: sc.SceneSpec, segs: np.ndarray, obstacles) -> OccupancyGrid:
    min_x = min(r.min_x for r in spec.rooms) - 0.5
    max_x = max(r.max_x for r in spec.rooms) + 0.5
    min_z = min(r.min_z for r in spec.rooms) - 0.5
    max_z = max(r.max_z for r in spec.rooms) + 0.5
    nx = int(math.ceil((max_x - min_x) / GRID_CELL))
    nz = int(math.ceil((max_z - min_z) / GRID_CELL))
    xs = min_x + (np.arange(nx) + 0.5) * GRID_CELL
    zs = min_z + (np.arange(nz) + 0.5) * GRID_CELL
    X, Z = np.meshgrid(xs, zs)
    floor = np.zeros((nz, nx), bool)
    for r in spec.rooms:
        floor |= (X >= r.min_x) & (X <= r.max_x) & (Z >= r.min_z) & (Z <= r.max_z)
    for d in spec.doors:
        h = sc.WALL_GAP / 2 + 1e-6
        if d.axis == "x":
            floor |= (X >= d.lo) & (X <= d.hi) & (np.abs(Z - d.at) <= h)
        else:
            floor |= (Z >= d.lo) & (Z <= d.hi) & (np.abs(X - d.at) <= h)
    free = floor.copy()
    P = np.stack([X, Z], axis=-1)
    for a, b in segs:
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(float(ab @ ab), 1e-12), 0, 1)
        c = a + t[..., None] * ab
        free &= np.linalg.norm(P - c, axis=-1) >= BODY_RADIUS
    for ox, oz, r in obstacles:
        free &= np.hypot(X - ox, Z - oz) >= r + BODY_RADIUS
    return OccupancyGrid(free, min_x, min_z, GRID_CELL)


class _SceneCache:
    _scenes: "OrderedDict[str, Scene]" = OrderedDict()
    _lock = threading.Lock()
    #: The scene whose static display list is compiled now (display lists are shared
    #: between pyglet's contexts, and every MiniWorld env uses list 1).
    current: Optional[str] = None

    @classmethod
    def get(cls, scene_id: str) -> Scene:
        with cls._lock:
            s = cls._scenes.get(scene_id)
            if s is not None:
                cls._scenes.move_to_end(scene_id)
                return s
        s = _GL.run(_build_current, scene_id)
        with cls._lock:
            cls._scenes[scene_id] = s
            while len(cls._scenes) > SCENE_CACHE:
                _, old = cls._scenes.popitem(last=False)
                _GL.run(_close_env, old.env)
        return s


def _build_current(scene_id: str) -> Scene:
    """On the GL thread: build the scene, whose static display list is now the
    compiled one. ``current`` must change here, in the same GL job: set after the job
    returned, a render of another scene queued in between would draw this scene's
    geometry."""
    s = _build_scene(scene_id)
    _SceneCache.current = scene_id
    return s


def _close_env(env) -> None:
    try:
        env.shadow_window.close()
    except Exception:
        pass


def _render(scene: Scene, x: float, z: float, yaw_rad: float) -> np.ndarray:
    """On the GL thread: the view from (x, z) with Habitat yaw."""
    env = scene.env
    if _SceneCache.current != scene.spec.scene_id:
        env.shadow_window.switch_to()
        env._render_static()
        _SceneCache.current = scene.spec.scene_id
    _configure_camera(env.agent)
    env.agent.pos = np.array([x, 0.0, z])
    # MiniWorld heading d looks along (cos d, 0, -sin d); Habitat yaw t along
    # (-sin t, 0, -cos t): d = t + pi/2.
    env.agent.dir = yaw_rad + math.pi / 2
    img = env.render_obs()
    return np.ascontiguousarray(img[:, :, :3], dtype=np.uint8)


# ---------------------------------------------------------------------------------
# The World


class MiniWorldWorld(World):
    """One session's body in a MiniWorld scene. Scenes are shared between sessions."""

    body = BODY
    fast_geodesic_overestimate = OccupancyGrid.FAST_OVERESTIMATE

    def __init__(self, datasets: dict[str, EpisodeSet]):
        self._datasets = datasets
        self._scene: Optional[Scene] = None
        self._x = self._z = 0.0
        self._yaw = 0.0  # Habitat yaw, radians

    # -- catalogue --

    def splits(self) -> Sequence[str]:
        return sorted(self._datasets)

    def episodes(self, split: str) -> Optional[Sequence[Episode]]:
        ds = self._datasets.get(split)
        return None if ds is None else ds.episodes

    # -- the body --

    def reset(self, episode: Episode) -> None:
        self._scene = _SceneCache.get(episode.scene_id)
        self._x, _, self._z = episode.start_position
        self._yaw = episode.start_yaw

    def scene(self) -> Scene:
        if self._scene is None:
            raise RuntimeError("reset() first")
        return self._scene

    def step(self, action: Action) -> bool:
        turn = math.radians(self.body.turn_step_deg)
        if action == Action.TURN_LEFT:
            self._yaw = _wrap(self._yaw + turn)
            return False
        if action == Action.TURN_RIGHT:
            self._yaw = _wrap(self._yaw - turn)
            return False
        if action != Action.MOVE_FORWARD:
            raise ValueError(f"unexpected action {action}")
        x, z, collided = move_forward(self.scene(), self._x, self._z, self._yaw, self.body.forward_step_m)
        self._x, self._z = x, z
        return collided

    def render(self) -> np.ndarray:
        return _GL.run(_render, self.scene(), self._x, self._z, self._yaw)

    def pose(self) -> Pose:
        return Pose(self._x, 0.0, self._z, math.degrees(self._yaw))

    def geodesic_distance(self, a: Vec3, b: Vec3) -> float:
        return self.scene().grid.geodesic(a, b)

    def fast_geodesic_distance(self, a: Vec3, b: Vec3) -> float:
        return self.scene().grid.geodesic_fast(a, b)

    def top_down_map(self, poses: Sequence[Pose], reference: Sequence[Vec3]) -> np.ndarray:
        g = self.scene().grid
        traj = [p.position for p in poses]
        marks = []
        if reference:
            marks.append((reference[-1], (40, 200, 60)))
        if traj:
            marks.append((traj[0], (30, 30, 220)))
        return g.draw(polylines=[(list(reference), (40, 200, 60)), (traj, (220, 40, 40))], markers=marks)


def move_forward(scene: Scene, x: float, z: float, yaw: float, dist: float) -> tuple[float, float, bool]:
    """Forward by ``dist`` along Habitat yaw; stops at the last free point before a
    contact (2 cm resolution). Returns (x, z, collided)."""
    dx, dz = -math.sin(yaw), -math.cos(yaw)
    n = max(1, int(math.ceil(dist / 0.02)))
    last = (x, z)
    for k in range(1, n + 1):
        t = dist * k / n
        px, pz = x + dx * t, z + dz * t
        if scene.blocked(px, pz):
            return last[0], last[1], True
        last = (px, pz)
    return x + dx * dist, z + dz * dist, False


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def scene_for(scene_id: str) -> Scene:
    """The built scene (cached), for tools such as the episode generator."""
    return _SceneCache.get(scene_id)


def render_at(scene: Scene, x: float, z: float, yaw: float) -> np.ndarray:
    return _GL.run(_render, scene, x, z, yaw)
