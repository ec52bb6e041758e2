"""Summarise replay.py's lines: per label, every update + tube factor of every repeat
(median / p99 / max, ms), cycles 0-4 (the chain's first five) and the load.

    python summ_replay.py IN.jsonl
"""
import collections
import json
import sys

import numpy as np

rows = collections.defaultdict(lambda: {"all": [], "first5": [], "load": []})
for line in open(sys.argv[1]):
    r = json.loads(line)
    T = np.array(r["times"])
    row = rows[r["label"]]
    row["all"] += T.ravel().tolist()
    row["first5"] += T[:, :5].ravel().tolist()
    row["load"].append(r["load"])
for label, row in rows.items():
    a, f = np.array(row["all"]), np.array(row["first5"])
    print(f"{label} | all n={len(a)} {np.median(a):.4f} / {np.percentile(a, 99):.3f} / "
          f"{a.max():.3f} | cycles 0-4 {np.median(f):.4f} / {np.percentile(f, 99):.3f} | "
          f"load {min(row['load']):.1f}-{max(row['load']):.1f}")
