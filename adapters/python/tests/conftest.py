"""A tiny fake World (a corridor and an L-shaped map on an occupancy grid) and an
in-process server fixture."""

from __future__ import annotations

import math
import os
import sys

import grpc
import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from navi_adapter.episodes import Episode  # noqa: E402
from navi_adapter.grid import OccupancyGrid  # noqa: E402
from navi_adapter.proto import env_grpc, eval_grpc  # noqa: E402
from navi_adapter.server import ServerConfig, start  # noqa: E402
from navi_adapter.world import Action, BodySpec, Pose, World  # noqa: E402

CELL = 0.05

REPO = os.path.normpath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


def repo_binary(name: str, variable: str) -> str:
    """A Navi binary a test starts: the one ``variable`` names (``tools/dev.sh test``
    sets it; a named binary that does not exist is an error), else the repository's
    release or debug build; the test is skipped when there is none."""
    named = os.environ.get(variable)
    if named:
        if not os.path.exists(named):
            raise RuntimeError(f"{variable}={named} does not exist")
        return named
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
    for profile in ("release", "debug"):
        path = os.path.join(target, profile, name)
        if os.path.exists(path):
            return path
    pytest.skip(f"no {name} build found (cargo build, or set {variable})")


def l_grid() -> OccupancyGrid:
    """Corridor A: x 0..6, z 0..1.5; corridor B: x 4.5..6, z 1.5..7 (free cells are
    the body centre's room; the body is a point here)."""
    nx, nz = int(6 / CELL), int(7 / CELL)
    free = np.zeros((nz, nx), bool)
    xs = (np.arange(nx) + 0.5) * CELL
    zs = (np.arange(nz) + 0.5) * CELL
    X, Z = np.meshgrid(xs, zs)
    free |= (X > 0) & (X < 6) & (Z > 0) & (Z < 1.5)
    free |= (X > 4.5) & (X < 6) & (Z > 0) & (Z < 7)
    return OccupancyGrid(free, 0.0, 0.0, CELL)


GRID = l_grid()

START = (1.0, 0.0, 0.75)
GOAL = (5.25, 0.0, 6.0)
EAST = -90.0  # yaw facing +x (Habitat: forward = (-sin, 0, -cos))


def episodes() -> list[Episode]:
    out = []
    for k in range(5):
        out.append(
            Episode(
                episode_id=str(k + 1),
                scene_id="fake/l",
                start_position=START,
                start_yaw=math.radians(EAST),
                goal_position=GOAL,
                goal_radius=3.0,
                instruction=f"walk east then turn right ({k})",
                # episode 5 has no reference: nDTW not computed
                reference_path=[START, (5.25, 0.0, 0.75), GOAL] if k < 4 else [],
            )
        )
    return out


class FakeWorld(World):
    body = BodySpec(hfov_deg=90, image_width=8, image_height=6, forward_step_m=0.25, turn_step_deg=10, camera_height_m=1.25)
    closed = 0

    def __init__(self):
        self._pose = Pose(*START, EAST)

    def splits(self):
        return ["fake"]

    def episodes(self, split):
        return episodes() if split == "fake" else None

    def reset(self, episode):
        self._pose = Pose(*episode.start_position, math.degrees(episode.start_yaw))

    def step(self, action):
        p = self._pose
        if action == Action.TURN_LEFT:
            self._pose = Pose(p.x, p.y, p.z, p.yaw_deg + self.body.turn_step_deg)
            return False
        if action == Action.TURN_RIGHT:
            self._pose = Pose(p.x, p.y, p.z, p.yaw_deg - self.body.turn_step_deg)
            return False
        yaw = math.radians(p.yaw_deg)
        nx = p.x - math.sin(yaw) * self.body.forward_step_m
        nz = p.z - math.cos(yaw) * self.body.forward_step_m
        if not GRID.line_free(p.x, p.z, nx, nz):
            return True  # a bumper: no motion
        self._pose = Pose(round(nx, 9), p.y, round(nz, 9), p.yaw_deg)
        return False

    def render(self):
        v = int(self._pose.x * 10) % 256
        return np.full((6, 8, 3), v, np.uint8)

    def pose(self):
        return self._pose

    fast_geodesic_overestimate = GRID.FAST_OVERESTIMATE

    def geodesic_distance(self, a, b):
        return GRID.geodesic(a, b)

    def fast_geodesic_distance(self, a, b):
        return GRID.geodesic_fast(a, b)

    def close(self):
        FakeWorld.closed += 1


@pytest.fixture
def make_server():
    started = []

    def make(**cfg):
        running = start(FakeWorld, "127.0.0.1:0", ServerConfig(**cfg))
        started.append(running)
        ch = grpc.insecure_channel(f"127.0.0.1:{running.port}")
        return running, env_grpc.EnvironmentStub(ch), eval_grpc.EvaluatorStub(ch), ch

    yield make
    for r in started:
        r.stop(grace=None)
