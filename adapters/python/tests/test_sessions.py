"""Session and limit rules of the kit's server on the fake World (the same rules as
navi-sim: action limit, STOP, episode_over, unknown session, paging, bounds, expiry)."""

import math
import struct
import time
import zlib

import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from conftest import GOAL, FakeWorld
from navi_adapter.errors import details_of
from navi_adapter.images import Encoding, encode_png
from navi_adapter.proto import common_pb2, env_pb2, eval_pb2

FWD = common_pb2.ACTION_MOVE_FORWARD
LEFT = common_pb2.ACTION_TURN_LEFT
RIGHT = common_pb2.ACTION_TURN_RIGHT
STOP = common_pb2.ACTION_STOP


def fails(fn, code, reason, field=""):
    with pytest.raises(grpc.RpcError) as e:
        fn()
    d = details_of(e.value)
    assert e.value.code() == code, e.value.details()
    assert d is not None and d.reason == reason and d.domain == "navi.v1", d
    assert d.field == field, d
    return d


def step(env, sid, action, n=1):
    r = None
    for _ in range(n):
        r = env.Step(env_pb2.StepRequest(session_id=sid, action=action))
    return r


def test_reset_reports_the_body_and_a_raw_frame(make_server):
    _, env, _, _ = make_server(max_actions=40)
    r = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1"))
    assert r.session_id and r.instruction.startswith("walk east")
    b = r.body
    assert (b.hfov_deg, b.image_width, b.image_height) == (90, 8, 6)
    assert (b.forward_step_m, b.turn_step_deg, b.max_actions) == (0.25, 10, 40)
    assert b.camera_height_m > 0
    o = r.observation
    assert (o.actions_taken, o.actions_remaining, o.episode_over) == (0, 40, False)
    assert o.rgb.encoding == common_pb2.IMAGE_ENCODING_RAW_RGB8 == 3
    assert (o.rgb.width, o.rgb.height, len(o.rgb.data)) == (8, 6, 8 * 6 * 3)


def test_png_frames(make_server):
    _, env, _, _ = make_server(frame_encoding=Encoding.PNG)
    r = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1"))
    img = r.observation.rgb
    assert img.encoding == common_pb2.IMAGE_ENCODING_PNG == 2
    assert img.data[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", img.data[16:24]) == (8, 6)


def test_png_encoder_round_trip():
    rgb = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    data = encode_png(rgb)
    # one IDAT chunk right after IHDR (8 + 25 bytes)
    n = struct.unpack(">I", data[33:37])[0]
    assert data[37:41] == b"IDAT"
    raw = zlib.decompress(data[41 : 41 + n])
    rows = np.frombuffer(raw, np.uint8).reshape(4, 1 + 15)
    assert (rows[:, 0] == 0).all()
    assert (rows[:, 1:].reshape(4, 5, 3) == rgb).all()


def test_the_action_limit_ends_the_episode(make_server):
    _, env, ev, _ = make_server(max_actions=5)
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    for k in range(1, 6):
        o = step(env, sid, LEFT).observation
        assert (o.actions_taken, o.actions_remaining, o.episode_over) == (k, 5 - k, k == 5)
    fails(lambda: step(env, sid, FWD), grpc.StatusCode.FAILED_PRECONDITION, "episode_over")
    fails(lambda: step(env, sid, STOP), grpc.StatusCode.FAILED_PRECONDITION, "episode_over")
    m = ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=sid))
    assert m.steps == 5 and not m.stop_called and not m.success


def test_stop_ends_the_episode_and_counts_as_an_action(make_server):
    _, env, ev, _ = make_server(max_actions=50)
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    step(env, sid, FWD, 2)
    o = step(env, sid, STOP).observation
    assert (o.actions_taken, o.actions_remaining, o.episode_over) == (3, 47, True)
    fails(lambda: step(env, sid, FWD), grpc.StatusCode.FAILED_PRECONDITION, "episode_over")
    m = ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=sid))
    assert m.stop_called and m.steps == 3
    assert m.path_length_m == pytest.approx(0.5)
    t = ev.Trajectory(eval_pb2.TrajectoryRequest(session_id=sid))
    assert len(t.poses) == 4  # start + one per action; STOP repeats the last
    assert (t.poses[2].x_m, t.poses[3].x_m) == (1.5, 1.5)
    assert t.poses[0].yaw_deg == pytest.approx(-90.0)
    assert len(t.reference_path) == 3


def test_invalid_action_names_the_field(make_server):
    _, env, _, _ = make_server()
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    fails(lambda: step(env, sid, 0), grpc.StatusCode.INVALID_ARGUMENT, "invalid_argument", "action")
    fails(lambda: step(env, sid, 9), grpc.StatusCode.INVALID_ARGUMENT, "invalid_argument", "action")
    # checked before the session, as navi-sim does
    fails(lambda: step(env, "nope", 0), grpc.StatusCode.INVALID_ARGUMENT, "invalid_argument", "action")


def test_unknown_sessions_split_and_episode(make_server):
    _, env, ev, _ = make_server()
    nf = grpc.StatusCode.NOT_FOUND
    fails(lambda: step(env, "nope", FWD), nf, "unknown_session", "session_id")
    fails(lambda: env.Close(env_pb2.CloseRequest(session_id="nope")), nf, "unknown_session", "session_id")
    fails(lambda: ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id="x")), nf, "unknown_session", "session_id")
    fails(lambda: ev.Trajectory(eval_pb2.TrajectoryRequest(session_id="x")), nf, "unknown_session", "session_id")
    fails(lambda: ev.TopDownMap(eval_pb2.TopDownMapRequest(session_id="x")), nf, "unknown_session", "session_id")
    fails(lambda: env.Reset(env_pb2.ResetRequest(split="nope", episode_id="1")), nf, "unknown_split", "split")
    fails(lambda: env.ListEpisodes(env_pb2.ListEpisodesRequest(split="nope")), nf, "unknown_split", "split")
    d = fails(lambda: env.Reset(env_pb2.ResetRequest(split="fake", episode_id="99")), nf, "unknown_episode", "episode_id")
    assert "99" in d.message
    # a long client string is echoed cut
    d = fails(lambda: step(env, "x" * 5000, FWD), nf, "unknown_session", "session_id")
    assert len(d.message) < 400


def test_close_ends_the_session(make_server):
    _, env, ev, _ = make_server()
    before = FakeWorld.closed
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    env.Close(env_pb2.CloseRequest(session_id=sid))
    assert FakeWorld.closed == before + 1
    fails(lambda: step(env, sid, FWD), grpc.StatusCode.NOT_FOUND, "unknown_session", "session_id")
    fails(lambda: ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=sid)), grpc.StatusCode.NOT_FOUND, "unknown_session", "session_id")


def test_paging(make_server):
    _, env, _, _ = make_server()
    seen, token, pages = [], "", 0
    while True:
        r = env.ListEpisodes(env_pb2.ListEpisodesRequest(split="fake", page_size=2, page_token=token))
        pages += 1
        seen += [e.episode_id for e in r.episodes]
        assert all(e.split == "fake" and e.scene_id == "fake/l" for e in r.episodes)
        token = r.next_page_token
        if not token:
            break
    assert seen == ["1", "2", "3", "4", "5"] and pages == 3
    # page_size 0: the default (100); all five, no next page
    r = env.ListEpisodes(env_pb2.ListEpisodesRequest(split="fake"))
    assert len(r.episodes) == 5 and r.next_page_token == ""
    # past the end: empty
    r = env.ListEpisodes(env_pb2.ListEpisodesRequest(split="fake", page_token="77"))
    assert len(r.episodes) == 0 and r.next_page_token == ""
    for bad in ("abc", "-1", "1.5"):
        fails(
            lambda: env.ListEpisodes(env_pb2.ListEpisodesRequest(split="fake", page_token=bad)),
            grpc.StatusCode.INVALID_ARGUMENT,
            "bad_page_token",
            "page_token",
        )


def test_the_server_page_bound_wins(make_server):
    _, env, _, _ = make_server(max_page_size=3)
    r = env.ListEpisodes(env_pb2.ListEpisodesRequest(split="fake", page_size=50))
    assert len(r.episodes) == 3 and r.next_page_token == "3"


def test_bounded_sessions_and_idle_expiry(make_server):
    _, env, _, _ = make_server(max_sessions=2, idle_timeout_s=0.3, reap_interval_s=0.1)
    a = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    env.Reset(env_pb2.ResetRequest(split="fake", episode_id="2"))
    fails(
        lambda: env.Reset(env_pb2.ResetRequest(split="fake", episode_id="3")),
        grpc.StatusCode.RESOURCE_EXHAUSTED,
        "too_many_sessions",
    )
    time.sleep(0.6)
    fails(lambda: step(env, a, FWD), grpc.StatusCode.NOT_FOUND, "unknown_session", "session_id")
    env.Reset(env_pb2.ResetRequest(split="fake", episode_id="3"))


def test_a_session_in_use_is_kept_alive(make_server):
    _, env, _, _ = make_server(idle_timeout_s=0.4, reap_interval_s=0.05)
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    for _ in range(8):
        time.sleep(0.1)
        step(env, sid, LEFT)


def test_request_size_limit(make_server):
    _, env, _, _ = make_server(max_message_bytes=4096)
    with pytest.raises(grpc.RpcError) as e:
        step(env, "x" * 10000, FWD)
    assert e.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED


def test_walk_around_the_corner_and_stop_near_the_goal(make_server):
    _, env, ev, _ = make_server()
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    step(env, sid, FWD, 17)  # x 1.0 -> 5.25
    step(env, sid, RIGHT, 9)  # yaw -90 -> -180: facing +z
    step(env, sid, FWD, 12)  # z 0.75 -> 3.75
    step(env, sid, STOP)
    m = ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=sid))
    assert m.episode_id == "1" and m.steps == 39 and m.stop_called
    assert m.distance_to_goal_m == pytest.approx(6.0 - 3.75, abs=1e-6)  # line of sight
    assert m.success and m.oracle_success and m.collisions == 0
    assert m.path_length_m == pytest.approx(17 * 0.25 + 12 * 0.25)
    l = m.geodesic_start_to_goal_m
    hand = math.hypot(4.5 - 1.0, 1.5 - 0.75) + math.hypot(5.25 - 4.5, 6.0 - 1.5)
    assert hand - 0.01 < l < hand * 1.01, (l, hand)
    assert m.spl == pytest.approx(l / max(l, m.path_length_m))
    assert m.success_radius_m == 3.0
    assert m.HasField("ndtw") and m.HasField("sdtw")
    assert 0 < m.ndtw <= 1 and m.sdtw == pytest.approx(m.ndtw)


def test_collisions_are_counted_and_ndtw_absent_without_reference(make_server):
    _, env, ev, _ = make_server()
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="5")).session_id
    step(env, sid, LEFT, 9)  # facing -z: the wall at z = 0 is 0.75 away
    step(env, sid, FWD, 6)
    m = ev.EpisodeMetrics(eval_pb2.EpisodeMetricsRequest(session_id=sid))
    assert m.collisions == 3 and m.path_length_m == pytest.approx(0.75)
    assert not m.HasField("ndtw") and not m.HasField("sdtw")
    assert not m.success and not m.oracle_success
    assert m.distance_to_goal_m == pytest.approx(GOAL[2] + math.hypot(4.5 - 1.0, 1.5 - 0.0) - 1.5, rel=0.05)


def test_top_down_map_unimplemented_is_clear(make_server):
    _, env, ev, _ = make_server()
    sid = env.Reset(env_pb2.ResetRequest(split="fake", episode_id="1")).session_id
    d = fails(lambda: ev.TopDownMap(eval_pb2.TopDownMapRequest(session_id=sid)), grpc.StatusCode.UNIMPLEMENTED, "unimplemented")
    assert "top-down map" in d.message


def test_health_serving(make_server):
    _, _, _, ch = make_server()
    h = health_pb2_grpc.HealthStub(ch)
    for name in ("", "navi.v1.Environment", "navi.v1.Evaluator"):
        r = h.Check(health_pb2.HealthCheckRequest(service=name))
        assert r.status == health_pb2.HealthCheckResponse.SERVING
