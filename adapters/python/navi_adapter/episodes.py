"""R2R-CE episodes (the VLN-CE / Habitat ``VLNEpisode`` JSON) and their ground truth.

Episode file ``{name}.json.gz``: ``{"episodes": [...]}``; each episode has
``episode_id``, ``trajectory_id``, ``scene_id``, ``start_position`` [x, y, z],
``start_rotation`` [x, y, z, w] (a rotation about +y), ``info.geodesic_distance``,
``goals`` [{``position``, ``radius``}], ``instruction`` {``instruction_text``} and
``reference_path`` [[x, y, z], ...]. Ground-truth file ``{name}_gt.json.gz``: episode
id (as a string) -> {``locations``, ``actions`` (0 STOP, 1 FORWARD, 2 LEFT, 3 RIGHT),
``forward_steps``}.

Headings follow Habitat: yaw θ about +y is the quaternion [0, sin θ/2, 0, cos θ/2], and
the agent looks along -z at θ = 0, so its forward direction is (-sin θ, 0, -cos θ).
"""

from __future__ import annotations

import gzip
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

Vec3 = tuple[float, float, float]

#: VLN-CE's success distance, metres.
DEFAULT_SUCCESS_RADIUS = 3.0

#: Bound on the decompressed size of an episode file.
MAX_FILE_BYTES = 256 * 1024 * 1024


def yaw_to_quaternion(yaw: float) -> list[float]:
    return [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)]


def wrap_angle(a: float) -> float:
    """Into (-π, π]."""
    r = math.fmod(a, 2 * math.pi)
    if r < 0:
        r += 2 * math.pi
    if r > math.pi:
        r -= 2 * math.pi
    return r


def quaternion_to_yaw(q: Sequence[float]) -> float:
    return wrap_angle(2.0 * math.atan2(q[1], q[3]))


def forward_from_yaw(yaw: float) -> Vec3:
    return (-math.sin(yaw), 0.0, -math.cos(yaw))


def yaw_from_direction(dx: float, dz: float) -> float:
    return math.atan2(-dx, -dz)


@dataclass
class Episode:
    """One episode as the kit needs it (the whole JSON object is kept in ``raw``)."""

    episode_id: str
    scene_id: str
    start_position: Vec3
    start_yaw: float  # radians, Habitat convention
    goal_position: Vec3
    goal_radius: float
    instruction: str
    reference_path: list[Vec3] = field(default_factory=list)
    gt_locations: list[Vec3] = field(default_factory=list)
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def reference(self) -> list[Vec3]:
        """What nDTW compares with: the gt locations, else the reference path."""
        return self.gt_locations if self.gt_locations else self.reference_path


class EpisodeFormatError(ValueError):
    pass


def _vec3(v: Any, what: str) -> Vec3:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise EpisodeFormatError(f"{what}: expected [x, y, z], got {v!r}")
    out = tuple(float(x) for x in v)
    if not all(math.isfinite(x) for x in out):
        raise EpisodeFormatError(f"{what}: non-finite number in {v!r}")
    return out  # type: ignore[return-value]


def read_json(path: str | os.PathLike) -> Any:
    """A JSON file, gzipped or not (detected by the magic bytes), size-bounded."""
    with open(path, "rb") as f:
        head = f.read(2)
    opener = gzip.open if head == b"\x1f\x8b" else open
    with opener(path, "rb") as f:  # type: ignore[operator]
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise EpisodeFormatError(f"{path}: larger than {MAX_FILE_BYTES} bytes")
    return json.loads(data)


def write_json(path: str | os.PathLike, value: Any) -> None:
    """Writes JSON, gzipped when the path ends in .gz (reproducibly: mtime 0)."""
    text = json.dumps(value, indent=None, separators=(",", ":")).encode()
    if str(path).endswith(".gz"):
        with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as f:
            f.write(text)
    else:
        with open(path, "wb") as f:
            f.write(text)


def gt_path_for(path: str | os.PathLike) -> str:
    """The ground-truth file beside an episode file: ``x.json.gz`` -> ``x_gt.json.gz``."""
    d, name = os.path.split(str(path))
    i = name.find(".json")
    stem, ext = (name[:i], name[i:]) if i >= 0 else (name, "")
    return os.path.join(d, f"{stem}_gt{ext}")


def parse_episode(e: dict, gt: Optional[dict] = None) -> Episode:
    eid = str(e.get("episode_id", ""))
    if not eid:
        raise EpisodeFormatError("episode without episode_id")
    scene = str(e.get("scene_id", "")).strip()
    if not scene:
        raise EpisodeFormatError(f"episode {eid}: empty scene_id")
    goals = e.get("goals") or []
    if not goals:
        raise EpisodeFormatError(f"episode {eid}: no goal")
    radius = float(goals[0].get("radius") or 0.0)
    if not math.isfinite(radius) or radius <= 0:
        radius = DEFAULT_SUCCESS_RADIUS
    q = e.get("start_rotation") or [0, 0, 0, 1]
    if abs(q[0]) > 1e-3 or abs(q[2]) > 1e-3:
        raise EpisodeFormatError(f"episode {eid}: start_rotation is not a rotation about y")
    text = (e.get("instruction") or {}).get("instruction_text", "")
    if not text.strip():
        raise EpisodeFormatError(f"episode {eid}: empty instruction")
    ref = [_vec3(p, f"episode {eid}: reference_path[{i}]") for i, p in enumerate(e.get("reference_path") or [])]
    locs: list[Vec3] = []
    if gt is not None:
        locs = [_vec3(p, f"gt {eid}: locations[{i}]") for i, p in enumerate(gt.get("locations") or [])]
    return Episode(
        episode_id=eid,
        scene_id=scene,
        start_position=_vec3(e.get("start_position"), f"episode {eid}: start_position"),
        start_yaw=quaternion_to_yaw(q),
        goal_position=_vec3(goals[0].get("position"), f"episode {eid}: goals[0].position"),
        goal_radius=radius,
        instruction=text,
        reference_path=ref,
        gt_locations=locs,
        raw=e,
    )


class EpisodeSet:
    """A split: its name and its episodes in file order, by id."""

    def __init__(self, name: str, episodes: Sequence[Episode]):
        self.name = name
        self.episodes = list(episodes)
        self._by_id: dict[str, Episode] = {}
        for e in self.episodes:
            if e.episode_id in self._by_id:
                raise EpisodeFormatError(f"split {name}: duplicate episode id {e.episode_id}")
            self._by_id[e.episode_id] = e

    def get(self, episode_id: str) -> Optional[Episode]:
        return self._by_id.get(episode_id)

    def __len__(self) -> int:
        return len(self.episodes)

    @classmethod
    def read(cls, name: str, path: str | os.PathLike) -> "EpisodeSet":
        """An R2R-CE file and, when it exists beside it, its ``_gt`` file."""
        data = read_json(path)
        gt_file = gt_path_for(path)
        gt = read_json(gt_file) if os.path.exists(gt_file) else {}
        eps = [parse_episode(e, gt.get(str(e.get("episode_id")))) for e in data.get("episodes", [])]
        return cls(name, eps)


def split_name_for(path: str | os.PathLike) -> str:
    """The split name a file serves under by default: its file name without
    ``.json[.gz]`` (``episodes/miniworld_val.json.gz`` -> ``miniworld_val``)."""
    name = os.path.basename(str(path))
    i = name.find(".json")
    return name[:i] if i >= 0 else name
