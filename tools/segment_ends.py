# Segment ends of a `navi run` report: arrival or the failure reason, as shares.
import json, sys, collections
r = json.load(open(sys.argv[1]))
c = collections.Counter()
for e in r["episodes"]:
    for d in e["outcome"]["decisions"]:
        if " arrival -> " in d:
            c["arrival"] += 1
        elif " failure: " in d:
            c[d.split(" failure: ")[1].split(" after")[0]] += 1
n = sum(c.values())
print(n, "segments:", ", ".join(f"{k} {v} ({100*v/n:.1f} %)" for k, v in c.most_common()))
