"""Environment sessions: one world (body) in one episode. Bounded in number; idle
sessions are reclaimed. The same rules as navi-sim's ``sessions.rs``:

- ``actions_taken`` counts every action, STOP included; the episode is over once STOP
  was executed or ``actions_taken >= max_actions``;
- a Step on a session whose episode is over fails with ``episode_over``
  (FAILED_PRECONDITION) and changes nothing;
- one pose is recorded at the start and one after every action (STOP repeats the last);
- metrics, trajectory and map stay available until the session is closed or reclaimed.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from typing import Callable, Optional

from navi_adapter import errors
from navi_adapter.episodes import Episode
from navi_adapter.metrics import EpisodeMetrics, episode_metrics
from navi_adapter.world import Action, Pose, World


class Session:
    def __init__(self, session_id: str, split: str, episode: Episode, world: World, max_actions: int):
        self.id = session_id
        self.split = split
        self.episode = episode
        self.world = world
        self.max_actions = max_actions
        self.actions_taken = 0
        self.stop_called = False
        self.collisions = 0
        self.poses: list[Pose] = [world.pose()]
        self.lock = threading.Lock()
        self.last_used = time.monotonic()
        self.closed = False

    def touch(self) -> None:
        self.last_used = time.monotonic()

    @property
    def is_over(self) -> bool:
        return self.stop_called or self.actions_taken >= self.max_actions

    @property
    def actions_remaining(self) -> int:
        return max(0, self.max_actions - self.actions_taken)

    def step(self, action: Action) -> None:
        """Executes one action (the caller holds ``lock``)."""
        self.touch()
        if self.is_over:
            raise errors.episode_over(self.id)
        self.actions_taken += 1
        if action == Action.STOP:
            self.stop_called = True
        else:
            if self.world.step(action):
                self.collisions += 1
        self.poses.append(self.world.pose())

    def geodesic_to_goal(self, p, fast: bool = False) -> float:
        w = self.world
        goal = self.episode.goal_position
        d = float(w.fast_geodesic_distance(tuple(p), goal) if fast else w.geodesic_distance(tuple(p), goal))
        return d if not math.isnan(d) else math.inf

    def metrics(self) -> EpisodeMetrics:
        self.touch()
        positions = [p.position for p in self.poses]
        last = positions[-1]
        radius = self.episode.goal_radius
        over = float(getattr(self.world, "fast_geodesic_overestimate", 0.0) or 0.0)
        cache: dict = {}

        def geo(p):
            k = tuple(p)
            if k in cache:
                return cache[k]
            if over > 0 and k != tuple(last):
                # Clearly outside the radius on the fast estimate: that is enough
                # (only the oracle-success threshold reads these points).
                fast = self.geodesic_to_goal(k, fast=True)
                if fast / (1.0 + over) > radius + 0.05:
                    cache[k] = fast
                    return fast
            cache[k] = self.geodesic_to_goal(k)
            return cache[k]

        return episode_metrics(
            positions,
            self.stop_called,
            self.episode.reference,
            geo,
            success_radius=radius,
            start_goal_geodesic=self.geodesic_to_goal(self.episode.start_position),
        )


class SessionStore:
    """The open sessions, bounded, with idle reclamation."""

    def __init__(self, limit: int, idle_timeout_s: float, on_drop: Optional[Callable[[Session], None]] = None):
        self.limit = limit
        self.idle_timeout_s = idle_timeout_s
        self._map: dict[str, Session] = {}
        self._lock = threading.Lock()
        self._on_drop = on_drop or (lambda s: s.world.close())

    @staticmethod
    def new_id() -> str:
        return str(uuid.uuid4())

    def reclaim_idle(self) -> int:
        now = time.monotonic()
        dropped = []
        with self._lock:
            for sid, s in list(self._map.items()):
                # In use right now: certainly not idle.
                if s.lock.locked():
                    continue
                if now - s.last_used >= self.idle_timeout_s:
                    dropped.append(self._map.pop(sid))
        for s in dropped:
            self._drop(s)
        return len(dropped)

    def _drop(self, s: Session) -> None:
        s.closed = True
        try:
            self._on_drop(s)
        except Exception:  # a world that fails to close must not break the store
            pass

    def check_room(self) -> None:
        self.reclaim_idle()
        with self._lock:
            if len(self._map) >= self.limit:
                raise errors.too_many_sessions(len(self._map), self.limit)

    def insert(self, s: Session) -> None:
        self.reclaim_idle()
        with self._lock:
            if len(self._map) >= self.limit:
                raise errors.too_many_sessions(len(self._map), self.limit)
            self._map[s.id] = s

    def get(self, sid: str) -> Session:
        with self._lock:
            s = self._map.get(sid)
        if s is None:
            raise errors.unknown_session(sid)
        return s

    def remove(self, sid: str) -> None:
        with self._lock:
            s = self._map.pop(sid, None)
        if s is None:
            raise errors.unknown_session(sid)
        with s.lock:
            self._drop(s)

    def __len__(self) -> int:
        with self._lock:
            return len(self._map)
