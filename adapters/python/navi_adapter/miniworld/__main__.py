"""``python -m navi_adapter.miniworld``: serve, generate episodes, preview a scene.

    python -m navi_adapter.miniworld serve --listen 127.0.0.1:50071 \\
        --episodes adapters/python/episodes/miniworld_val.json.gz
    python -m navi_adapter.miniworld generate --out adapters/python/episodes/miniworld_val -n 20 --seed 7
    python -m navi_adapter.miniworld preview miniworld/hallway/1 /tmp/hallway.png
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

DEFAULT_EPISODES = os.path.normpath(
    os.path.join(os.path.dirname(__file__), "..", "..", "episodes", "miniworld_val.json.gz")
)


def _datasets(specs: list[str]):
    from navi_adapter.episodes import EpisodeSet, split_name_for

    out = {}
    for s in specs:
        name, path = s.split("=", 1) if "=" in s else (split_name_for(s), s)
        out[name] = EpisodeSet.read(name, path)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m navi_adapter.miniworld", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("serve", help="serve navi.v1.Environment and navi.v1.Evaluator")
    s.add_argument("--listen", default="127.0.0.1:50071")
    s.add_argument(
        "--episodes",
        action="append",
        default=[],
        help="R2R-CE file to serve, as PATH (split = file name without .json[.gz]) or NAME=PATH; repeatable "
        f"(default: {DEFAULT_EPISODES})",
    )
    s.add_argument("--max-actions", type=int, default=500)
    s.add_argument("--max-sessions", type=int, default=64)
    s.add_argument("--idle-timeout-s", type=float, default=600.0)
    s.add_argument("--frame-encoding", choices=["raw", "png", "jpeg"], default="raw")
    s.add_argument("--preload", action="store_true", help="build every scene before serving")
    s.add_argument("-v", "--verbose", action="store_true")
    g = sub.add_parser("generate", help="write an R2R-CE episode set and its _gt file")
    g.add_argument("--out", required=True, help="path prefix: writes PREFIX.json.gz and PREFIX_gt.json.gz")
    g.add_argument("-n", type=int, default=20)
    g.add_argument("--seed", type=int, default=7)
    g.add_argument("--scenes", nargs="*", default=None, help="scene ids (default: seven built-in scenes)")
    p = sub.add_parser("preview", help="six views from the first room's centre, as a PNG")
    p.add_argument("scene_id")
    p.add_argument("png")
    args = ap.parse_args(argv)

    logging.basicConfig(level=logging.DEBUG if getattr(args, "verbose", False) else logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")

    if args.cmd == "generate":
        from navi_adapter.miniworld.generate import write

        a, b = write(args.out, args.n, args.seed, args.scenes)
        print(f"wrote {a} and {b}")
        return 0
    if args.cmd == "preview":
        from navi_adapter.miniworld.generate import preview

        preview(args.scene_id, args.png)
        print(f"wrote {args.png}")
        return 0

    from navi_adapter.images import Encoding
    from navi_adapter.miniworld.world import MiniWorldWorld, scene_for
    from navi_adapter.server import ServerConfig, serve

    datasets = _datasets(args.episodes or [DEFAULT_EPISODES])
    for name, ds in datasets.items():
        print(f"split {name}: {len(ds)} episodes", file=sys.stderr)
    if args.preload:
        for sid in sorted({e.scene_id for ds in datasets.values() for e in ds.episodes}):
            scene_for(sid)
    cfg = ServerConfig(
        max_actions=args.max_actions,
        max_sessions=args.max_sessions,
        idle_timeout_s=args.idle_timeout_s,
        frame_encoding=Encoding(args.frame_encoding),
    )
    serve(lambda: MiniWorldWorld(datasets), args.listen, cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
