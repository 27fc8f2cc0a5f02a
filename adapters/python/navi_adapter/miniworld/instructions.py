"""R2R-style instructions from a route through a MiniWorld scene, from templates.

A route is the start room, then for every doorway crossed the room it leads into, and
the goal object. Each sentence says how to turn (relative to where the walker is
heading: at the start its start heading, after a doorway the direction through it),
which doorway to take (its side, and an ordinal when several on that side come first),
how to recognise the room it leads into (the hallway, or "the room with the <landmark>"
by an object there, or its floor), and where to stop ("next to the orange cone").
"""

from __future__ import annotations

import math
import random
from typing import Optional

from navi_adapter.miniworld.scenes import FLOORS, DoorSpec, ObjectSpec, SceneSpec

ORDINALS = ["first", "second", "third", "fourth", "fifth"]
FLOOR_PHRASE = dict(FLOORS)


def rel_angle(heading: tuple[float, float], to: tuple[float, float]) -> float:
    """Signed angle (degrees) from heading to ``to`` in the x-z plane, positive =
    to the left (counter-clockwise seen from above with -z ahead and -x left)."""
    hx, hz = heading
    tx, tz = to
    # left of heading (hx, hz) is (hz, -hx)
    a = math.atan2(tx * hz - tz * hx, tx * hx + tz * hz)
    return math.degrees(a)


def turn_words(angle: float, rng: random.Random, straight: str = "") -> str:
    if abs(angle) > 125:
        return "turn around"
    if angle > 35:
        return rng.choice(["turn left", "go left"])
    if angle < -35:
        return rng.choice(["turn right", "go right"])
    return straight


def room_phrase(scene: SceneSpec, room: int, avoid: Optional[str], rng: random.Random) -> str:
    r = scene.rooms[room]
    if r.is_hallway:
        return "the hallway"
    objs = [o for o in scene.objects_in(room) if o.kind != avoid]
    if objs and rng.random() < 0.85:
        return f"the room with the {rng.choice(objs).info.phrase}"
    return f"the room with the {FLOOR_PHRASE.get(r.floor_tex, 'tiled floor')}"


def _unit(v):
    n = math.hypot(*v)
    return (v[0] / n, v[1] / n) if n > 1e-9 else (0.0, -1.0)


def door_choice(
    scene: SceneSpec,
    room: int,
    entry: tuple[float, float],
    heading: tuple[float, float],
    target: int,
    entered_by: Optional[int],
    ahead_deg: float = 25.0,
) -> str:
    """'the doorway on your left', 'the second doorway on your right', 'the doorway ahead'."""
    d = scene.doors[target]
    tc = d.center
    side_angle = rel_angle(heading, (tc[0] - entry[0], tc[1] - entry[1]))
    if abs(side_angle) < ahead_deg:
        return "the doorway ahead"
    side = 1 if side_angle > 0 else -1
    same_side = []
    for k, _ in scene.neighbours(room):
        if k == entered_by:
            continue
        c = scene.doors[k].center
        a = rel_angle(heading, (c[0] - entry[0], c[1] - entry[1]))
        t = (c[0] - entry[0]) * heading[0] + (c[1] - entry[1]) * heading[1]
        if abs(a) < ahead_deg or (a > 0) != (side > 0) or t < -0.3:
            continue
        same_side.append((t, k))
    same_side.sort()
    words = "left" if side > 0 else "right"
    if len(same_side) <= 1:
        return f"the doorway on your {words}"
    idx = [k for _, k in same_side].index(target)
    if idx < len(ORDINALS):
        return f"the {ORDINALS[idx]} doorway on your {words}"
    return f"the doorway on your {words}"


def instruction(
    scene: SceneSpec,
    start: tuple[float, float],
    start_heading: tuple[float, float],
    start_room: int,
    steps: list[tuple[int, int]],
    goal_obj: ObjectSpec,
    goal: tuple[float, float],
    rng: random.Random,
) -> str:
    """``steps``: (door index, room entered) from :meth:`SceneSpec.room_route`."""
    sentences: list[str] = []
    room = start_room
    entry = start
    heading = start_heading
    entered_by: Optional[int] = None
    for n, (door_k, nxt) in enumerate(steps):
        d: DoorSpec = scene.doors[door_k]
        dc = d.center
        to_door = (dc[0] - entry[0], dc[1] - entry[1])
        into = room_phrase(scene, nxt, goal_obj.kind if nxt == goal_obj.room else None, rng)
        r = scene.rooms[room]
        if r.is_hallway:
            # the hallway runs along x: walk along it, then take a doorway on a side
            mid = (entry[0], r.center[1])
            dx = dc[0] - entry[0]
            if abs(dx) < 1.0:
                turn = turn_words(rel_angle(heading, to_door), rng)
                s = f"{turn} and cross the hallway into {into}" if turn else f"cross the hallway into {into}"
            else:
                travel = (1.0 if dx > 0 else -1.0, 0.0)
                turn = turn_words(rel_angle(heading, travel), rng, straight="")
                walk = rng.choice(["walk down the hallway", "walk along the hallway", "follow the hallway"])
                lead = f"{turn} and {walk}" if turn else walk
                choice = door_choice(scene, room, mid, travel, door_k, entered_by, ahead_deg=0.0)
                s = f"{lead} and take {choice} into {into}"
        elif n == 0:
            turn = turn_words(rel_angle(heading, to_door), rng)
            here = room_phrase(scene, room, goal_obj.kind, rng)
            out = rng.choice([f"walk out of {here} into {into}", f"exit {here} into {into}", f"leave {here} and go into {into}"])
            s = f"{turn} and {out}" if turn else out
        else:
            turn = turn_words(rel_angle(heading, to_door), rng)
            walk = turn or rng.choice(["go straight", "continue ahead"])
            s = f"{walk} through the doorway into {into}"
        sentences.append(s)
        # walking through the doorway: now heading out of `room`
        heading = d.normal_from(scene.rooms[room])
        entry = dc
        entered_by = door_k
        room = nxt
    # the goal room
    to_goal = (goal[0] - entry[0], goal[1] - entry[1])
    a = rel_angle(heading, (goal_obj.x - entry[0], goal_obj.z - entry[1]))
    where = "" if abs(a) < 30 else (" on your left" if a > 0 else " on your right")
    stop = rng.choice(["stop next to", "wait by", "stop in front of", "stop beside"])
    if len(sentences) and rng.random() < 0.5:
        sentences[-1] += f" and {stop} the {goal_obj.info.phrase}{where}"
    else:
        lead = rng.choice(["then", "there,", ""])
        s = f"{lead} {stop} the {goal_obj.info.phrase}{where}".strip()
        if math.hypot(*to_goal) > 4.0 and rng.random() < 0.6:
            s = f"{lead} walk towards the {goal_obj.info.phrase}{where} and {stop.split(' ')[0]} there".strip()
        sentences.append(s)
    text = ". ".join(s[0].upper() + s[1:] for s in sentences if s) + "."
    return text.replace("  ", " ")
