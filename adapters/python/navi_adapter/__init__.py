"""navi-adapter: serve Navi's ``navi.v1.Environment`` and ``navi.v1.Evaluator`` gRPC
contracts from a third-party simulator.

Implement a :class:`World`, then ``serve(lambda: MyWorld(...), "127.0.0.1:50071")``.
"""

from navi_adapter.episodes import Episode, EpisodeSet
from navi_adapter.errors import NaviError, details_of
from navi_adapter.images import Encoding
from navi_adapter.server import ServerConfig, Service, serve, start
from navi_adapter.world import Action, BodySpec, Pose, World

__version__ = "0.1.0"

__all__ = [
    "Action",
    "BodySpec",
    "Encoding",
    "Episode",
    "EpisodeSet",
    "NaviError",
    "Pose",
    "ServerConfig",
    "Service",
    "World",
    "details_of",
    "serve",
    "start",
]
