"""Summarise flight_bench.py's lines: per label, over all flights, the per-cycle cost
(ms) of the start's cycles (the chain's first 5 updates: the flight's and each one after a
detected change; for a tree without the start the same cycles), the first update of each
chain alone, and the other cycles: median / p99 / max, and the load.

    python summ_flight.py IN.jsonl [IN2.jsonl ...]
"""
import collections
import json
import sys

import numpy as np

K = 5
rows = collections.defaultdict(lambda: {"start": [], "first": [], "other": [], "load": []})
for path in sys.argv[1:]:
    for line in open(path):
        r = json.loads(line)
        row = rows[r["label"]]
        row["load"] += r["load"]
        for f in r["flights"]:
            t = np.array(f["t"])
            # the first update: the first cycle whose time is the estimator's (cycles
            # before have no sample); chains start there and after each detected change
            first = 4          # fly's first sample is cycle 3's; update at 4 (see README)
            starts = [first] + [j + 1 for j in np.flatnonzero(f["jump"])]
            mask = np.zeros(len(t), bool)
            for s in starts:
                mask[s:s + K] = True
            row["start"] += t[mask].tolist()
            row["first"] += t[starts].tolist()
            row["other"] += t[~mask][first + 1:].tolist()
for label, row in rows.items():
    out = [label]
    for k in ("start", "first", "other"):
        a = np.array(row[k])
        out.append(f"{k} n={len(a)} {np.median(a):.3f} / {np.percentile(a, 99):.3f} / "
                   f"{a.max():.3f}")
    out.append(f"load {min(row['load']):.2f}-{max(row['load']):.2f}")
    print(" | ".join(out))
