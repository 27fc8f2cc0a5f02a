"""``navi conformance`` against the kit: the fake world passes every rule, a world that
lies about its body fails with the rule's name, and the MiniWorld adapter passes.

Needs the ``navi`` binary: ``NAVI_BIN``, see ``conftest.repo_binary``."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess

import numpy as np
import pytest

from conftest import FakeWorld, repo_binary
from navi_adapter.server import ServerConfig, start
from navi_adapter.world import Action, BodySpec, Pose

EPISODES = os.path.join(os.path.dirname(__file__), "..", "episodes", "miniworld_val.json.gz")


def conformance(port: int, split: str) -> tuple[int, dict]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NAVI_")}
    out = subprocess.run(
        [repo_binary("navi", "NAVI_BIN"), "conformance", "--environment", f"http://127.0.0.1:{port}", "--split", split, "--json"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    try:
        report = json.loads(out.stdout)
    except json.JSONDecodeError as e:
        raise AssertionError(f"navi conformance printed no JSON ({e}): {out.stdout[-2000:]} {out.stderr[-2000:]}")
    return out.returncode, report


def failed(report: dict) -> list[str]:
    return [r["name"] for r in report["rules"] if r["verdict"] == "failed"]


class SeeingWorld(FakeWorld):
    """The fake corridor with a camera the agent can use: 64 x 48 frames whose content
    follows the heading (a bright band where yaw points) and the position."""

    body = BodySpec(hfov_deg=90, image_width=64, image_height=48, forward_step_m=0.25, turn_step_deg=10, camera_height_m=1.25)

    def render(self):
        p = self._pose
        img = np.full((48, 64, 3), int(p.x * 10) % 256, np.uint8)
        col = int((p.yaw_deg % 360.0) / 360.0 * 64)
        img[:, col : col + 6, 1] = 255
        return img


class TurnsTooFar(SeeingWorld):
    """Says 10 degree turns, turns 15."""

    def step(self, action):
        if action in (Action.TURN_LEFT, Action.TURN_RIGHT):
            p = self._pose
            sign = 1 if action == Action.TURN_LEFT else -1
            self._pose = Pose(p.x, p.y, p.z, p.yaw_deg + sign * 15.0)
            return False
        return super().step(action)


def test_the_fake_world_passes_every_rule():
    running = start(SeeingWorld, "127.0.0.1:0", ServerConfig(max_actions=200))
    try:
        rc, report = conformance(running.port, "fake")
    finally:
        running.stop(grace=None)
    assert failed(report) == [], report
    assert rc == 0
    assert len(report["rules"]) >= 15


def test_a_world_that_lies_about_its_turns_fails_body_turn_step():
    running = start(TurnsTooFar, "127.0.0.1:0", ServerConfig(max_actions=200))
    try:
        rc, report = conformance(running.port, "fake")
    finally:
        running.stop(grace=None)
    assert rc != 0
    assert "body.turn_step" in failed(report), report


@pytest.mark.skipif(importlib.util.find_spec("miniworld") is None, reason="MiniWorld is not installed")
def test_the_miniworld_adapter_passes_every_rule():
    from navi_adapter.episodes import EpisodeSet
    from navi_adapter.miniworld.world import MiniWorldWorld

    datasets = {"miniworld_val": EpisodeSet.read("miniworld_val", EPISODES)}
    running = start(lambda: MiniWorldWorld(datasets), "127.0.0.1:0", ServerConfig())
    try:
        rc, report = conformance(running.port, "miniworld_val")
    finally:
        running.stop(grace=None)
    assert failed(report) == [], report
    assert rc == 0
