"""The MiniWorld reference adapter: scenes, motion (walls stop the body), rendering,
geodesics, the committed episode set and an end-to-end replay through the server.
Skipped when MiniWorld is not installed (pip install 'navi-adapter[miniworld]')."""

from __future__ import annotations

import gzip
import json
import math
import os

import grpc
import numpy as np
import pytest

import importlib.util  # noqa: E402

if importlib.util.find_spec("miniworld") is None:  # not imported here: GL belongs to the adapter's thread
    pytest.skip("MiniWorld is not installed (pip install 'navi-adapter[miniworld]')", allow_module_level=True)

from navi_adapter.episodes import EpisodeSet  # noqa: E402
from navi_adapter.miniworld import scenes as sc  # noqa: E402
from navi_adapter.miniworld.generate import generate  # noqa: E402
from navi_adapter.miniworld.world import BODY, BODY_RADIUS, MiniWorldWorld, move_forward, render_at, scene_for  # noqa: E402
from navi_adapter.proto import common_pb2, env_grpc, env_pb2, eval_grpc, eval_pb2  # noqa: E402
from navi_adapter.server import ServerConfig, start  # noqa: E402
from navi_adapter.world import Action  # noqa: E402

HERE = os.path.dirname(__file__)
EPISODES = os.path.join(HERE, "..", "episodes", "miniworld_val.json.gz")
GT = os.path.join(HERE, "..", "episodes", "miniworld_val_gt.json.gz")


def test_scenes_are_deterministic_from_the_id():
    for sid in ("miniworld/fourrooms/1", "miniworld/hallway/2", "miniworld/threerooms/3"):
        a, b = sc.build_scene(sid), sc.build_scene(sid)
        assert a == b
        assert a.doors and a.objects
        kinds = [o.kind for o in a.objects]
        assert len(kinds) == len(set(kinds)), "each object kind once per scene"
    assert sc.build_scene("miniworld/fourrooms/1") != sc.build_scene("miniworld/fourrooms/2")
    with pytest.raises(ValueError):
        sc.parse_scene_id("mp3d/abc/abc.glb")


def test_render_is_224_rgb_and_changes_with_the_view():
    s = scene_for("miniworld/fourrooms/1")
    cx, cz = s.spec.rooms[0].center
    a = render_at(s, cx, cz, 0.0)
    b = render_at(s, cx, cz, math.radians(90))
    assert a.shape == (224, 224, 3) and a.dtype == np.uint8
    assert a.std() > 5 and np.abs(a.astype(int) - b.astype(int)).mean() > 5


def test_a_view_is_the_same_while_other_scenes_are_built_beside_it():
    """Sessions in different scenes share one GL thread and one static display list:
    a render must never draw the geometry of a scene another session is building."""
    import threading

    a = scene_for("miniworld/fourrooms/1")
    cx, cz = a.spec.rooms[0].center
    want = render_at(a, cx, cz, 0.3).copy()
    got = []

    def renders():
        for _ in range(40):
            got.append(render_at(a, cx, cz, 0.3))

    def builds():
        for sid in ("miniworld/hallway/3", "miniworld/threerooms/4", "miniworld/fourrooms/5", "miniworld/hallway/6"):
            scene_for(sid)

    t1, t2 = threading.Thread(target=renders), threading.Thread(target=builds)
    t1.start(), t2.start()
    t1.join(), t2.join()
    bad = [i for i, g in enumerate(got) if not np.array_equal(g, want)]
    assert not bad, f"renders {bad} of 40 differ from the scene's own view"


def test_a_wall_stops_the_body_without_sliding():
    s = scene_for("miniworld/fourrooms/1")
    room = s.spec.rooms[0]
    # 1 m from the room's west wall (x = min_x), facing it (-x is Habitat yaw +90)
    x0, z0 = room.min_x + 1.0, (room.min_z + room.max_z) / 2
    x, z = x0, z0
    hits = 0
    for _ in range(6):
        x, z, hit = move_forward(s, x, z, math.radians(90), 0.25)
        hits += hit
    assert hits >= 2
    assert abs(z - z0) < 1e-9
    assert x - room.min_x == pytest.approx(BODY_RADIUS, abs=0.025)
    # 30 degrees off the wall's normal: a bumper stops at first contact, no sliding
    x, z = x0, z0
    for _ in range(8):
        x, z, hit = move_forward(s, x, z, math.radians(90 + 30), 0.25)
    assert x - room.min_x == pytest.approx(BODY_RADIUS, abs=0.03)
    assert abs(z - z0) < 0.8 / math.tan(math.radians(60)) + 0.05  # the way to the wall only


def test_geodesics_on_the_grid():
    s = scene_for("miniworld/fourrooms/1")
    room = s.spec.rooms[0]
    cx, cz = room.center
    a, b = (cx - 1.0, 0.0, cz), (cx + 1.0, 0.0, cz)
    assert s.grid.geodesic(a, b) == pytest.approx(2.0)
    # into another room: longer than the straight line, finite, and the fast estimate
    # is an overestimate within its bound
    other = s.spec.rooms[s.spec.neighbours(0)[0][1]]
    c = (other.center[0], 0.0, other.center[1])
    g = s.grid.geodesic((cx, 0.0, cz), c)
    f = s.grid.geodesic_fast((cx, 0.0, cz), c)
    straight = math.hypot(c[0] - cx, c[2] - cz)
    assert straight <= g < math.inf
    assert g - 0.02 <= f <= g * 1.03 + 0.02


def test_the_committed_episode_set():
    ds = EpisodeSet.read("miniworld_val", EPISODES)
    assert len(ds) == 20
    raw = json.load(gzip.open(GT))
    for e in ds.episodes:
        sc.parse_scene_id(e.scene_id)
        assert e.goal_radius == 3.0 and e.instruction.strip()
        assert len(e.reference_path) >= 3 and e.gt_locations
        g = raw[e.episode_id]
        assert g["actions"][-1] == 0 and g["forward_steps"] == sum(1 for a in g["actions"] if a == 1)
        assert len(g["locations"]) == g["forward_steps"] + 1
        assert 4.0 <= e.raw["info"]["geodesic_distance"] <= 20.0


def test_the_generator_is_deterministic():
    eps, gt = generate(20, 7)
    committed = json.load(gzip.open(EPISODES))
    assert json.loads(json.dumps(eps)) == committed
    assert json.loads(json.dumps(gt)) == json.load(gzip.open(GT))


def test_replaying_the_ground_truth_through_the_server_succeeds():
    ds = EpisodeSet.read("miniworld_val", EPISODES)
    running = start(lambda: MiniWorldWorld({"miniworld_val": ds}), "127.0.0.1:0", ServerConfig())
    try:
        ch = grpc.insecure_channel(f"127.0.0.1:{running.port}")
        env, ev = env_grpc.EnvironmentStub(ch), eval_grpc.EvaluatorStub(ch)
        raw = json.load(gzip.open(GT))
        wire = {0: common_pb2.ACTION_STOP, 1: common_pb2.ACTION_MOVE_FORWARD, 2: common_pb2.ACTION_TURN_LEFT, 3: common_pb2.ACTION_TURN_RIGHT}
        for eid in ("1", "4"):
            r = env.Reset(env_pb2.ResetRequest(split="miniworld_val", episode_id=eid))
            assert r.body.camera_height_m == BODY.camera_height_m > 0
            assert (r.body.image_width, r.body.image_height, r.body.hfov_deg) == (224, 224, 90)
            assert (r.body.forward_step_m, r.body.turn_step_deg) == (0.25, 10)
            for a in raw[eid]["actions"]:
                o = env.Step(env_pb2.StepRequest(session_id=r.session_id, action=wire[a])).observation
            assert o.episode_over
            m = ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=r.session_id))
            assert m.success and m.stop_called and m.collisions == 0
            assert m.distance_to_goal_m < 0.3
            assert m.ndtw > 0.95 and 0.9 < m.spl <= 1.0
            png = ev.TopDownMap(eval_pb2.TopDownMapRequest(session_id=r.session_id)).png
            assert png[:8] == b"\x89PNG\r\n\x1a\n"
            env.Close(env_pb2.CloseRequest(session_id=r.session_id))
        ch.close()
    finally:
        running.stop(grace=None)


def test_world_turns_follow_habitat_yaw():
    ds = EpisodeSet.read("miniworld_val", EPISODES)
    w = MiniWorldWorld({"miniworld_val": ds})
    e = ds.episodes[0]
    w.reset(e)
    y0 = w.pose().yaw_deg
    w.step(Action.TURN_LEFT)
    assert w.pose().yaw_deg == pytest.approx(y0 + 10, abs=1e-6) or w.pose().yaw_deg == pytest.approx(y0 + 10 - 360, abs=1e-6)
    w.step(Action.TURN_RIGHT)
    w.step(Action.TURN_RIGHT)
    assert (w.pose().yaw_deg - y0) % 360 == pytest.approx(350, abs=1e-6)
