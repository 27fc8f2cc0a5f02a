"""The gRPC server: ``navi.v1.Environment`` and ``navi.v1.Evaluator`` over a
:class:`~navi_adapter.world.World`, plus ``grpc.health.v1.Health`` (SERVING).

    from navi_adapter.server import ServerConfig, serve
    serve(lambda: MyWorld(), "127.0.0.1:50071", ServerConfig(max_actions=500))
"""

from __future__ import annotations

import functools
import logging
import re
import signal
import threading
from concurrent import futures
from dataclasses import dataclass, field
from typing import Callable, Optional

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc

from navi_adapter import errors
from navi_adapter.episodes import Episode, EpisodeSet
from navi_adapter.images import Encoding, encode_png, to_wire
from navi_adapter.proto import env_grpc, env_pb2, eval_grpc, eval_pb2
from navi_adapter.sessions import Session, SessionStore
from navi_adapter.world import Action, Pose, World

log = logging.getLogger("navi_adapter")

SERVICES = ("navi.v1.Environment", "navi.v1.Evaluator")


@dataclass
class ServerConfig:
    """The kit's rules; the defaults are navi-sim's."""

    max_sessions: int = 512
    idle_timeout_s: float = 600.0
    max_actions: int = 500
    #: Most episodes one ListEpisodes page holds (a smaller page_size asked for wins).
    max_page_size: int = 1000
    #: Bound on every request and response message (gRPC's own limit, both ways).
    max_message_bytes: int = 8 * 1024 * 1024
    #: Bound on one encoded frame; a larger one fails the call (payload_too_large).
    max_frame_bytes: int = 4 * 1024 * 1024
    frame_encoding: Encoding = Encoding.RAW
    max_workers: int = 16
    reap_interval_s: float = 30.0
    grpc_options: list = field(default_factory=list)


_PAGE_TOKEN = re.compile(r"^\+?[0-9]+$")


def _rpc(method):
    """Turns a NaviError (or any exception) into a status in the richer error model."""

    @functools.wraps(method)
    def wrapper(self, request, context):
        try:
            return method(self, request, context)
        except errors.NaviError as e:
            context.abort_with_status(e.to_status())
        except Exception as e:  # noqa: BLE001 - every other failure is internal
            if isinstance(e, grpc.RpcError) or type(e).__name__ == "_AbortError":
                raise
            # The details (paths, library messages) go to the adapter's log, not to
            # the client: the status names the call and the exception's type only.
            log.exception("%s failed", method.__name__)
            context.abort_with_status(
                errors.internal(f"{method.__name__} failed ({type(e).__name__}); the adapter's log has the details").to_status()
            )

    return wrapper


class Service(env_grpc.EnvironmentServicer, eval_grpc.EvaluatorServicer):
    """Both services over one session store."""

    def __init__(self, make_world: Callable[[], World], config: Optional[ServerConfig] = None):
        self.config = config or ServerConfig()
        self.make_world = make_world
        self.catalogue = make_world()
        self.catalogue.body.validate()
        self.sessions = SessionStore(self.config.max_sessions, self.config.idle_timeout_s)
        self._splits: dict[str, EpisodeSet] = {}
        self._splits_lock = threading.Lock()

    # ---- helpers ----

    def split(self, name: str) -> EpisodeSet:
        with self._splits_lock:
            s = self._splits.get(name)
            if s is not None:
                return s
            eps = self.catalogue.episodes(name)
            if eps is None:
                raise errors.unknown_split(name, list(self.catalogue.splits()))
            s = EpisodeSet(name, eps)
            self._splits[name] = s
            return s

    def body(self, world: World) -> env_pb2.BodySpec:
        b = world.body
        return env_pb2.BodySpec(
            hfov_deg=float(b.hfov_deg),
            image_width=int(b.image_width),
            image_height=int(b.image_height),
            forward_step_m=float(b.forward_step_m),
            turn_step_deg=float(b.turn_step_deg),
            max_actions=self.config.max_actions,
            camera_height_m=float(b.camera_height_m),
        )

    def frame(self, world: World):
        rgb = world.render()
        b = world.body
        if rgb.shape != (b.image_height, b.image_width, 3):
            raise errors.internal(
                f"render() gave shape {rgb.shape}, the body says {(b.image_height, b.image_width, 3)}"
            )
        img = to_wire(rgb, self.config.frame_encoding)
        if len(img.data) > self.config.max_frame_bytes:
            raise errors.too_large("observation.rgb", len(img.data), self.config.max_frame_bytes)
        return img

    def observation(self, s: Session) -> env_pb2.Observation:
        return env_pb2.Observation(
            rgb=self.frame(s.world),
            actions_taken=s.actions_taken,
            actions_remaining=s.actions_remaining,
            episode_over=s.is_over,
        )

    def locked(self, session_id: str, fn):
        s = self.sessions.get(session_id)
        with s.lock:
            if s.closed:
                raise errors.unknown_session(session_id)
            s.touch()
            return fn(s)

    # ---- Environment ----

    @_rpc
    def ListEpisodes(self, request, context):
        split = self.split(request.split)
        token = request.page_token
        if token == "":
            start = 0
        elif _PAGE_TOKEN.match(token):
            start = int(token)
        else:
            raise errors.bad_page_token(token)
        size = request.page_size or 100
        size = min(size, self.config.max_page_size)
        n = len(split.episodes)
        end = min(start + size, n)
        page = split.episodes[min(start, n):end]
        return env_pb2.ListEpisodesResponse(
            episodes=[
                env_pb2.EpisodeSummary(episode_id=e.episode_id, split=split.name, scene_id=e.scene_id)
                for e in page
            ],
            next_page_token=str(end) if end < n else "",
        )

    @_rpc
    def Reset(self, request, context):
        split = self.split(request.split)
        episode: Optional[Episode] = split.get(request.episode_id)
        if episode is None:
            raise errors.unknown_episode(split.name, request.episode_id)
        self.sessions.check_room()
        world = self.make_world()
        try:
            world.reset(episode)
            g = world.geodesic_distance(episode.start_position, episode.goal_position)
            if not (g < float("inf")):
                raise errors.unreachable_goal(episode.episode_id)
            s = Session(SessionStore.new_id(), split.name, episode, world, self.config.max_actions)
            obs = self.observation(s)
            self.sessions.insert(s)
        except BaseException:
            world.close()
            raise
        log.debug("session %s opened on %s/%s", s.id, split.name, episode.episode_id)
        return env_pb2.ResetResponse(
            session_id=s.id, instruction=episode.instruction, observation=obs, body=self.body(world)
        )

    @_rpc
    def Step(self, request, context):
        try:
            action = Action(request.action)
        except ValueError:
            raise errors.invalid_enum("action", request.action) from None

        def run(s: Session):
            s.step(action)
            return env_pb2.StepResponse(observation=self.observation(s))

        return self.locked(request.session_id, run)

    @_rpc
    def Close(self, request, context):
        self.sessions.remove(request.session_id)
        return env_pb2.CloseResponse()

    # ---- Evaluator ----

    @_rpc
    def EpisodeMetrics(self, request, context):
        def run(s: Session):
            m = s.metrics()
            r = eval_pb2.EpisodeMetricsResponse(
                episode_id=s.episode.episode_id,
                distance_to_goal_m=m.ne_m,
                success=m.success,
                oracle_success=m.oracle_success,
                spl=m.spl,
                path_length_m=m.path_length_m,
                steps=m.steps,
                geodesic_start_to_goal_m=m.start_goal_geodesic_m,
                success_radius_m=s.episode.goal_radius,
                stop_called=s.stop_called,
                collisions=s.collisions,
            )
            if m.ndtw is not None:
                r.ndtw = m.ndtw
                r.sdtw = m.sdtw
            return r

        return self.locked(request.session_id, run)

    @_rpc
    def Trajectory(self, request, context):
        def run(s: Session):
            return eval_pb2.TrajectoryResponse(
                poses=[_world_pose(p) for p in s.poses],
                reference_path=[
                    eval_pb2.WorldPose(x_m=p[0], y_m=p[1], z_m=p[2], yaw_deg=0.0) for p in s.episode.reference_path
                ],
            )

        return self.locked(request.session_id, run)

    @_rpc
    def TopDownMap(self, request, context):
        def run(s: Session):
            try:
                img = s.world.top_down_map(list(s.poses), list(s.episode.reference_path))
            except NotImplementedError as e:
                raise errors.unimplemented(str(e) or "this environment draws no top-down map") from None
            return eval_pb2.TopDownMapResponse(png=encode_png(img))

        return self.locked(request.session_id, run)


def _world_pose(p: Pose) -> eval_pb2.WorldPose:
    return eval_pb2.WorldPose(x_m=p.x, y_m=p.y, z_m=p.z, yaw_deg=p.yaw_deg)


class Running:
    """A started server: its port, the service, and ``stop()``."""

    def __init__(self, server: grpc.Server, port: int, service: Service, health_servicer, reaper):
        self.server = server
        self.port = port
        self.service = service
        self._health = health_servicer
        self._stop_reaper = reaper

    def stop(self, grace: Optional[float] = 1.0) -> None:
        for name in ("",) + SERVICES:
            self._health.set(name, health_pb2.HealthCheckResponse.NOT_SERVING)
        self._stop_reaper.set()
        self.server.stop(grace).wait()

    def wait(self) -> None:
        self.server.wait_for_termination()


def start(make_world: Callable[[], World], listen: str = "127.0.0.1:0", config: Optional[ServerConfig] = None) -> Running:
    """Builds and starts the server on ``listen`` (port 0: any free port)."""
    config = config or ServerConfig()
    service = Service(make_world, config)
    options = [
        ("grpc.max_receive_message_length", config.max_message_bytes),
        ("grpc.max_send_message_length", config.max_message_bytes),
        ("grpc.so_reuseport", 0),
    ] + list(config.grpc_options)
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=config.max_workers), options=options)
    env_grpc.add_EnvironmentServicer_to_server(service, server)
    eval_grpc.add_EvaluatorServicer_to_server(service, server)
    hs = health.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(hs, server)
    for name in ("",) + SERVICES:
        hs.set(name, health_pb2.HealthCheckResponse.SERVING)
    port = server.add_insecure_port(listen)
    if port == 0:
        raise OSError(f"cannot listen on {listen}")
    server.start()
    stop_reaper = threading.Event()

    def reap():
        while not stop_reaper.wait(config.reap_interval_s):
            n = service.sessions.reclaim_idle()
            if n:
                log.info("reclaimed %d idle sessions", n)

    threading.Thread(target=reap, name="navi-reaper", daemon=True).start()
    log.info("serving navi.v1.Environment and navi.v1.Evaluator on port %d", port)
    return Running(server, port, service, hs, stop_reaper)


def serve(make_world: Callable[[], World], listen: str, config: Optional[ServerConfig] = None) -> None:
    """Serves until SIGINT / SIGTERM."""
    running = start(make_world, listen, config)
    done = threading.Event()

    def on_signal(signum, frame):
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(f"listening on {listen.rsplit(':', 1)[0]}:{running.port}", flush=True)
    done.wait()
    running.stop(grace=2.0)
