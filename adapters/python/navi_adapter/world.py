"""What an adapter author implements: a :class:`World`.

The kit creates one ``World`` per Environment session (through the factory given to
:func:`navi_adapter.server.serve`) and one more, the *catalogue*, for listing
episodes. A world is one body in one scene at a time: ``reset(episode)`` puts it at the
episode's start, ``step(action)`` executes a motion, ``render()`` gives what its camera
sees and ``pose()`` where it truly is. Share heavy state (loaded scenes, GPU/GL
contexts) between instances yourself, e.g. in a module-level cache.

The kit owns everything else: sessions, the action limit, STOP and ``episode_over``,
paging, errors, limits, health, and the Evaluator's metrics (computed from the recorded
poses and :meth:`World.geodesic_distance`).
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from navi_adapter.episodes import Episode, Vec3


class Action(enum.IntEnum):
    """The wire values of ``navi.v1.Action``."""

    STOP = 1
    MOVE_FORWARD = 2
    TURN_LEFT = 3
    TURN_RIGHT = 4


@dataclass(frozen=True)
class BodySpec:
    """The body's fixed facts (``navi.v1.BodySpec``; ``max_actions`` is the server's)."""

    hfov_deg: float = 90.0
    image_width: int = 224
    image_height: int = 224
    forward_step_m: float = 0.25
    turn_step_deg: float = 10.0
    #: Height of the camera's optical centre above the floor; must be > 0.
    camera_height_m: float = 1.25

    def validate(self) -> None:
        for name in ("hfov_deg", "forward_step_m", "turn_step_deg", "camera_height_m"):
            v = getattr(self, name)
            if not (v > 0 and v < float("inf")):
                raise ValueError(f"BodySpec.{name} must be a positive number, got {v}")
        if self.image_width <= 0 or self.image_height <= 0:
            raise ValueError("BodySpec image size must be positive")


@dataclass(frozen=True)
class Pose:
    """A true pose: position in metres, yaw in degrees about +y (Habitat convention:
    yaw 0 looks along -z, counter-clockwise seen from above is positive)."""

    x: float
    y: float
    z: float
    yaw_deg: float

    @property
    def position(self) -> Vec3:
        return (self.x, self.y, self.z)


class World(abc.ABC):
    """One body in one scene. Subclass it; see the module docstring."""

    #: The body's facts, reported in every ResetResponse.
    body: BodySpec = BodySpec()

    @abc.abstractmethod
    def splits(self) -> Sequence[str]:
        """The split names this world serves."""

    @abc.abstractmethod
    def episodes(self, split: str) -> Optional[Sequence[Episode]]:
        """The episodes of ``split`` in a stable order; ``None`` for an unknown split."""

    @abc.abstractmethod
    def reset(self, episode: Episode) -> None:
        """Load the episode's scene (if needed) and put the body at its start pose."""

    @abc.abstractmethod
    def step(self, action: Action) -> bool:
        """Execute MOVE_FORWARD, TURN_LEFT or TURN_RIGHT (never STOP: the kit handles
        it) by ``body.forward_step_m`` / ``body.turn_step_deg``. Returns whether the
        body collided (and so moved less than asked, or not at all)."""

    @abc.abstractmethod
    def render(self) -> np.ndarray:
        """The camera image: ``(image_height, image_width, 3)`` uint8 RGB."""

    @abc.abstractmethod
    def pose(self) -> Pose:
        """The body's true pose now."""

    @abc.abstractmethod
    def geodesic_distance(self, a: Vec3, b: Vec3) -> float:
        """Shortest walkable distance from ``a`` to ``b`` in the current scene,
        metres; ``inf`` when unreachable. The kit asks for many ``a`` with the same
        ``b`` (the goal): cache per ``b``."""

    #: How much :meth:`fast_geodesic_distance` may read above the exact distance
    #: (relative, e.g. 0.03); 0 when it is the exact one.
    fast_geodesic_overestimate: float = 0.0

    def fast_geodesic_distance(self, a: Vec3, b: Vec3) -> float:
        """Optional: a cheaper estimate that never reads below the exact distance and
        at most ``fast_geodesic_overestimate`` above it. The kit uses it for the
        oracle-success scan over every visited position and asks for the exact one
        where a threshold or a reported number depends on it (as navi-sim does)."""
        return self.geodesic_distance(a, b)

    def top_down_map(self, poses: Sequence[Pose], reference: Sequence[Vec3]) -> np.ndarray:
        """Optional: an RGB top-down map with the trajectory and the reference path.
        The default makes TopDownMap answer UNIMPLEMENTED."""
        raise NotImplementedError("this environment draws no top-down map")

    def close(self) -> None:
        """Release what this instance holds (called when its session ends)."""
