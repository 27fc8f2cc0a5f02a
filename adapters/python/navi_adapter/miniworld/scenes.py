"""Indoor layouts for MiniWorld, as plain data, deterministic from the scene id.

A scene id is ``miniworld/<layout>/<seed>``, layout one of ``fourrooms`` (a 2x2 block
of rooms joined by three doorways), ``hallway`` (a corridor with rooms on both sides)
and ``threerooms`` (three rooms in an L). The same id always gives the same rooms,
doorways, textures and objects (``random.Random`` seeded from the id, independent of
MiniWorld's own generator), so episodes can name a scene and nothing else.

Coordinates are MiniWorld's: the floor is the x-z plane at y = 0 (Habitat's too).
"""

from __future__ import annotations

import hashlib
import math
import random
from dataclasses import dataclass, field
from typing import Optional

WALL_GAP = 0.2  # wall thickness between neighbouring rooms: doorways are 0.2 m deep
DOOR_WIDTH = 1.2
DOOR_HEIGHT = 2.2
WALL_HEIGHT = 2.74

LAYOUTS = ("fourrooms", "hallway", "threerooms")

# (texture name, how an instruction says it)
WALLS = [
    ("brick_wall", "brick walls"),
    ("drywall", "white walls"),
    ("stucco", "stucco walls"),
    ("wood_planks", "wooden walls"),
    ("cinder_blocks", "cinder-block walls"),
    ("marble", "marble walls"),
    ("concrete", "concrete walls"),
]
FLOORS = [
    ("floor_tiles_bw", "checkered floor"),
    ("wood", "wooden floor"),
    ("concrete_tiles", "grey tiled floor"),
    ("concrete", "concrete floor"),
    ("marble", "marble floor"),
    ("wood_planks", "plank floor"),
]
CEILINGS = ["ceiling_tiles", "concrete_tiles", "ceiling_tile_noborder"]


@dataclass(frozen=True)
class ObjectKind:
    key: str
    phrase: str  # "office desk": the instruction says "the office desk"
    kind: str  # "mesh", "box" or "ball"
    mesh: str = ""
    color: str = ""
    size: float = 0.8  # height (mesh, ball) or edge (box), metres


OBJECTS = [
    ObjectKind("office_desk", "office desk", "mesh", "office_desk", size=0.8),
    ObjectKind("office_chair", "office chair", "mesh", "office_chair", size=1.0),
    ObjectKind("barrel", "barrel", "mesh", "barrel", size=1.0),
    ObjectKind("cone", "orange cone", "mesh", "cone", size=0.75),
    ObjectKind("duckie", "yellow rubber duck", "mesh", "duckie", size=0.55),
    ObjectKind("medkit", "first-aid kit", "mesh", "medkit", size=0.5),
    ObjectKind("potted_tree", "potted tree", "mesh", "tree", size=1.3),
    ObjectKind("pine", "small pine tree", "mesh", "tree_pine", size=1.8),
    ObjectKind("box_red", "red box", "box", color="red", size=0.8),
    ObjectKind("box_blue", "blue box", "box", color="blue", size=0.8),
    ObjectKind("box_green", "green box", "box", color="green", size=0.8),
    ObjectKind("box_purple", "purple box", "box", color="purple", size=0.8),
    ObjectKind("ball_red", "red ball", "ball", color="red", size=0.6),
    ObjectKind("ball_blue", "blue ball", "ball", color="blue", size=0.6),
    ObjectKind("ball_yellow", "yellow ball", "ball", color="yellow", size=0.6),
    ObjectKind("ball_green", "green ball", "ball", color="green", size=0.6),
]
OBJECTS_BY_KEY = {o.key: o for o in OBJECTS}


@dataclass
class RoomSpec:
    name: str  # "room0", "hallway"
    min_x: float
    max_x: float
    min_z: float
    max_z: float
    wall_tex: str
    floor_tex: str
    ceil_tex: str
    is_hallway: bool = False

    @property
    def center(self) -> tuple[float, float]:
        return ((self.min_x + self.max_x) / 2, (self.min_z + self.max_z) / 2)

    def contains(self, x: float, z: float, margin: float = 0.0) -> bool:
        return self.min_x + margin <= x <= self.max_x - margin and self.min_z + margin <= z <= self.max_z - margin


@dataclass
class DoorSpec:
    a: int  # room indices
    b: int
    axis: str  # "x": the doorway spans x (in a wall of constant z); "z": spans z
    lo: float
    hi: float
    at: float  # the wall gap's middle coordinate (z for axis "x", x for axis "z")

    @property
    def center(self) -> tuple[float, float]:
        m = (self.lo + self.hi) / 2
        return (m, self.at) if self.axis == "x" else (self.at, m)

    def normal_from(self, room: "RoomSpec") -> tuple[float, float]:
        """Unit direction through the doorway, out of ``room``."""
        cx, cz = self.center
        rx, rz = room.center
        if self.axis == "x":
            return (0.0, 1.0 if cz > rz else -1.0)
        return (1.0 if cx > rx else -1.0, 0.0)


@dataclass
class ObjectSpec:
    kind: str  # ObjectKind.key
    room: int
    x: float
    z: float
    dir: float  # radians, MiniWorld's convention

    @property
    def info(self) -> ObjectKind:
        return OBJECTS_BY_KEY[self.kind]


@dataclass
class SceneSpec:
    scene_id: str
    layout: str
    rooms: list[RoomSpec] = field(default_factory=list)
    doors: list[DoorSpec] = field(default_factory=list)
    objects: list[ObjectSpec] = field(default_factory=list)

    def neighbours(self, room: int) -> list[tuple[int, int]]:
        """(door index, other room) pairs."""
        out = []
        for k, d in enumerate(self.doors):
            if d.a == room:
                out.append((k, d.b))
            elif d.b == room:
                out.append((k, d.a))
        return out

    def room_route(self, start: int, goal: int) -> Optional[list[tuple[int, int]]]:
        """Breadth-first (door, room) steps from start to goal (the layouts are trees)."""
        prev: dict[int, tuple[int, int]] = {}
        seen = {start}
        queue = [start]
        while queue:
            r = queue.pop(0)
            if r == goal:
                break
            for k, n in self.neighbours(r):
                if n not in seen:
                    seen.add(n)
                    prev[n] = (k, r)
                    queue.append(n)
        if goal not in seen:
            return None
        steps = []
        r = goal
        while r != start:
            k, p = prev[r]
            steps.append((k, r))
            r = p
        return list(reversed(steps))

    def room_at(self, x: float, z: float) -> Optional[int]:
        for i, r in enumerate(self.rooms):
            if r.contains(x, z):
                return i
        return None

    def objects_in(self, room: int) -> list[ObjectSpec]:
        return [o for o in self.objects if o.room == room]


def parse_scene_id(scene_id: str) -> tuple[str, int]:
    parts = scene_id.strip().split("/")
    if len(parts) != 3 or parts[0] != "miniworld" or parts[1] not in LAYOUTS or not parts[2].isdigit():
        raise ValueError(f"not a MiniWorld scene id: {scene_id!r} (expected miniworld/<{'|'.join(LAYOUTS)}>/<seed>)")
    return parts[1], int(parts[2])


def _rng(scene_id: str) -> random.Random:
    return random.Random(int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:8], "big"))


def build_scene(scene_id: str) -> SceneSpec:
    layout, _ = parse_scene_id(scene_id)
    rng = _rng(scene_id)
    spec = SceneSpec(scene_id=scene_id, layout=layout)
    walls = rng.sample(WALLS, len(WALLS))
    floors = rng.sample(FLOORS, len(FLOORS))

    def add_room(x0, x1, z0, z1, hallway=False):
        i = len(spec.rooms)
        spec.rooms.append(
            RoomSpec(
                name="hallway" if hallway else f"room{i}",
                min_x=round(x0, 3),
                max_x=round(x1, 3),
                min_z=round(z0, 3),
                max_z=round(z1, 3),
                wall_tex=walls[i % len(walls)][0],
                floor_tex=floors[i % len(floors)][0],
                ceil_tex=rng.choice(CEILINGS),
                is_hallway=hallway,
            )
        )
        return i

    def door(a, b, axis, span_lo, span_hi, at):
        # a doorway of DOOR_WIDTH somewhere along the shared span, 0.4 m from its ends
        lo = rng.uniform(span_lo + 0.4, span_hi - 0.4 - DOOR_WIDTH)
        spec.doors.append(DoorSpec(a, b, axis, round(lo, 3), round(lo + DOOR_WIDTH, 3), round(at, 3)))

    g = WALL_GAP
    if layout == "fourrooms":
        w0, w1 = rng.uniform(4.0, 6.0), rng.uniform(4.0, 6.0)
        d0, d1 = rng.uniform(4.0, 6.0), rng.uniform(4.0, 6.0)
        a = add_room(0, w0, 0, d0)
        b = add_room(w0 + g, w0 + g + w1, 0, d0)
        c = add_room(0, w0, d0 + g, d0 + g + d1)
        d = add_room(w0 + g, w0 + g + w1, d0 + g, d0 + g + d1)
        links = [
            (a, b, "z", 0, d0, w0 + g / 2),
            (c, d, "z", d0 + g, d0 + g + d1, w0 + g / 2),
            (a, c, "x", 0, w0, d0 + g / 2),
            (b, d, "x", w0 + g, w0 + g + w1, d0 + g / 2),
        ]
        links.pop(rng.randrange(len(links)))  # a ring minus one: a tree
        for l in links:
            door(*l)
    elif layout == "hallway":
        width = rng.uniform(1.8, 2.4)
        n_north, n_south = rng.choice([(2, 2), (2, 3), (3, 2), (3, 3)])
        wn = [rng.uniform(3.5, 5.0) for _ in range(n_north)]
        ws = [rng.uniform(3.5, 5.0) for _ in range(n_south)]
        length = max(sum(wn) + g * (n_north - 1), sum(ws) + g * (n_south - 1))
        h = add_room(0, length, 0, width, hallway=True)
        for side, widths in (("north", wn), ("south", ws)):
            x = 0.0
            depth = rng.uniform(3.5, 5.0)
            for w in widths:
                if side == "north":
                    r = add_room(x, x + w, -g - depth, -g)
                    door(h, r, "x", x, x + w, -g / 2)
                else:
                    r = add_room(x, x + w, width + g, width + g + depth)
                    door(h, r, "x", x, x + w, width + g / 2)
                x += w + g
    else:  # threerooms: A - B in a row, C below B
        wa, wb = rng.uniform(4.0, 6.0), rng.uniform(4.0, 6.5)
        da, dc = rng.uniform(4.0, 6.0), rng.uniform(4.0, 6.0)
        a = add_room(0, wa, 0, da)
        b = add_room(wa + g, wa + g + wb, 0, da)
        c = add_room(wa + g, wa + g + wb, da + g, da + g + dc)
        door(a, b, "z", 0, da, wa + g / 2)
        door(b, c, "x", wa + g, wa + g + wb, da + g / 2)

    _place_objects(spec, rng)
    return spec


def _place_objects(spec: SceneSpec, rng: random.Random) -> None:
    """One or two landmarks per room (one in a hallway), each kind once per scene,
    along the walls and clear of the doorways."""
    kinds = rng.sample(OBJECTS, len(OBJECTS))
    for ri, room in enumerate(spec.rooms):
        n = 1 if room.is_hallway else rng.choice([1, 2, 2])
        for _ in range(n):
            if not kinds:
                return
            k = kinds.pop()
            r = _footprint(k)
            for _attempt in range(200):
                # a point along a wall: fixed offset from one wall, random along it
                side = rng.randrange(4)
                off = r + 0.15
                if side == 0:
                    x, z = room.min_x + off, rng.uniform(room.min_z + off, room.max_z - off)
                elif side == 1:
                    x, z = room.max_x - off, rng.uniform(room.min_z + off, room.max_z - off)
                elif side == 2:
                    x, z = rng.uniform(room.min_x + off, room.max_x - off), room.min_z + off
                else:
                    x, z = rng.uniform(room.min_x + off, room.max_x - off), room.max_z - off
                if any(math.hypot(x - d.center[0], z - d.center[1]) < r + 1.4 for d in spec.doors):
                    continue
                if any(math.hypot(x - o.x, z - o.z) < r + _footprint(o.info) + 0.8 for o in spec.objects):
                    continue
                if room.is_hallway and min(z - room.min_z, room.max_z - z, x - room.min_x, room.max_x - x) < 0:
                    continue
                # face the room's centre (MiniWorld dir: heading (cos d, -sin d))
                cx, cz = room.center
                d = math.atan2(-(cz - z), cx - x)
                spec.objects.append(ObjectSpec(k.key, ri, round(x, 3), round(z, 3), round(d, 4)))
                break


def _footprint(k: ObjectKind) -> float:
    """Approximate radius on the floor (the MiniWorld entity's own radius is used for
    collisions; this only spaces objects when placing them)."""
    return {
        "office_desk": 0.45,
        "office_chair": 0.45,
        "barrel": 0.35,
        "cone": 0.25,
        "duckie": 0.35,
        "medkit": 0.3,
        "potted_tree": 0.6,
        "pine": 0.45,
    }.get(k.key, k.size * 0.72)
