# Per-cycle diagnosis of a `navi run` report (evaluation-side): for each episode, the
# decomposition, then per cycle the actions spent so far, the straight-line distance
# to the goal (the reference path's end) after the cycle, and the cycle's decisions.
#   python3 tools/trace_episodes.py REPORT.json [EPISODE_ID ...] [--failed]
import json, math, sys

args = [a for a in sys.argv[1:] if not a.startswith("--")]
failed_only = "--failed" in sys.argv
r = json.load(open(args[0]))
want = set(args[1:])
for e in r["episodes"]:
    if want and e["episode_id"] not in want:
        continue
    if failed_only and e["success"]:
        continue
    t = e.get("trace") or {}
    traj = t.get("trajectory") or {}
    poses, ref = traj.get("poses", []), traj.get("reference_path", [])
    goal = ref[-1] if ref else None
    dist = lambda p: math.hypot(p[0] - goal[0], p[2] - goal[2]) if goal else float("nan")
    print(f"=== {e['episode_id']} success={e['success']} oracle={e['oracle_success']} "
          f"start={e['start_distance_m']:.1f} m NE={e['ne_m']:.2f} actions={e['actions']} "
          f"lost as {e.get('failure')} spend={e['outcome'].get('spend')}")
    for g in t.get("sub_goals", []):
        print("   goal:", g)
    n = 0
    for c in t.get("cycles", []):
        n += c["actions"]
        d = dist(poses[min(n, len(poses) - 1)]) if poses else float("nan")
        print(f"  c{c['cycle']:>2} g{c['sub_goal']} a={n:>3} d={d:5.1f}")
        for line in c["decisions"]:
            print("      ", line[:160])
