"""The table of ab.py's JSON lines: per flight and version, per cycle the least CPU of the
repeats; median, p99, the worst cycle that met infeasibility (ms and / median), the loads.
Usage: python ab_table.py ab.jsonl"""
import json
import re
import sys
from collections import defaultdict

import numpy as np

runs = defaultdict(list)
for line in open(sys.argv[1]):
    d = json.loads(line)
    runs[(d["scenario"], d["kind"], d["dp"], d["version"])].append(d)
print("| flight | version | ok | repeats | load (1 min) | median ms | p99 ms | worst infeasible "
      "cycle ms | worst / median | B / A: median, worst |")
print("|---|---|---|---|---|---|---|---|---|---|")
prev = None
for key in runs:
    fs = runs[key]
    n = min(len(f["cycles"]) for f in fs)
    t = np.array([[c[0] for c in f["cycles"][:n]] for f in fs]).min(axis=0)
    met = np.array([c[3] for c in fs[0]["cycles"][:n]], bool)
    loads = [float(re.search(r"load average: ([0-9.]+)", f["load"]).group(1)) for f in fs]
    med, worst = float(np.median(t)), float(t[met].max()) if met.any() else 0.0
    ratio = ""
    if key[3] == "B" and prev is not None and prev[0] == key[:3]:
        ratio = (f"{med / prev[1]:.2f}, {worst / prev[2]:.2f}" if prev[2]
                 else f"{med / prev[1]:.2f}, -")
    print(f"| {key[0]} {key[1]} {key[2]} | {key[3]} | {int(fs[0]['success'])} | {len(fs)} | "
          f"{min(loads):.1f}-{max(loads):.1f} | {med:.2f} | {np.percentile(t, 99):.2f} | "
          f"{worst:.2f} | {worst / med:.2f} | {ratio} |")
    prev = (key[:3], med, worst)
