#!/usr/bin/env python3
"""Functions longer than a bound in a Rust source tree (issue 17: "no function over
about 100 lines"). Text-based: a function runs from its `fn` line to the first line
that is only `}` at the same indent. A check to read, not a test.

    python3 tools/fn_lengths.py services/orchestrator/src [--over 80]
"""
import argparse
import glob
import re

ap = argparse.ArgumentParser()
ap.add_argument("root")
ap.add_argument("--over", type=int, default=80)
args = ap.parse_args()
FN = re.compile(r"^(\s*)(pub(\([^)]*\))?\s+)?(async\s+)?fn\s+(\w+)")
for path in sorted(glob.glob(args.root + "/**/*.rs", recursive=True)):
    lines = open(path).read().split("\n")
    for i, line in enumerate(lines):
        m = FN.match(line)
        if not m:
            continue
        for j in range(i + 1, len(lines)):
            if lines[j] == m.group(1) + "}":
                if j - i + 1 > args.over:
                    print(f"{j - i + 1:4d} {path}:{i + 1} {m.group(5)}")
                break
