# Where along the reference path each episode of a `navi run` report goes wrong
# (evaluation-side: reads the evaluator's trajectory and reference path).
# For every pose, the nearest point of the reference polyline gives its arc length s
# and its distance d from the path. "on path" is d <= RADIUS (1.5 m). The episode's
# progress is the largest s reached while on path, as a fraction of the path length;
# the cycle that last reached it is where the body left the path for good.
#   python3 tools/path_progress.py REPORT.json [--failed] [--per-episode]
import json, math, sys

RADIUS = 1.5
args = [a for a in sys.argv[1:] if not a.startswith("--")]
failed_only = "--failed" in sys.argv
per_episode = "--per-episode" in sys.argv


def project(p, path):
    best = (float("inf"), 0.0)
    s0 = 0.0
    for a, b in zip(path, path[1:]):
        ax, az, bx, bz = a[0], a[2], b[0], b[2]
        dx, dz = bx - ax, bz - az
        L = math.hypot(dx, dz)
        t = 0.0 if L == 0 else max(0.0, min(1.0, ((p[0] - ax) * dx + (p[2] - az) * dz) / (L * L)))
        qx, qz = ax + t * dx, az + t * dz
        d = math.hypot(p[0] - qx, p[2] - qz)
        if d < best[0]:
            best = (d, s0 + t * L)
        s0 += L
    return best, s0


buckets = {}
rows = []
for path_ in args:
    r = json.load(open(path_))
    for e in r["episodes"]:
        if failed_only and e["success"]:
            continue
        t = e.get("trace") or {}
        traj = t.get("trajectory") or {}
        poses, ref = traj.get("poses", []), traj.get("reference_path", [])
        if len(ref) < 2 or not poses:
            continue
        cyc_end = []
        n = 0
        for c in t.get("cycles", []):
            n += c["actions"]
            cyc_end.append((n, c["cycle"], c["sub_goal"]))
        best_s, best_i, total = 0.0, 0, 1.0
        for i, p in enumerate(poses):
            (d, s), total = project(p, ref)
            if d <= RADIUS and s > best_s:
                best_s, best_i = s, i
        frac = best_s / total if total else 0.0
        where = next(((c, g) for (n, c, g) in cyc_end if n >= best_i), (None, None))
        rows.append((e["episode_id"], e["success"], frac, where, len(t.get("sub_goals", []))))
        b = min(int(frac * 5), 4)
        buckets[b] = buckets.get(b, 0) + 1
for row in rows if per_episode else []:
    print(f"{row[0]:>12} success={row[1]!s:5} progress={row[2]:.2f} left the path in cycle {row[3][0]} (sub-goal {row[3][1]} of {row[4]})")
print(f"episodes: {len(rows)}")
for b in range(5):
    print(f"  progress {b*20:>3}-{b*20+20:<3} %: {buckets.get(b, 0)}")
