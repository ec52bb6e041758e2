"""Share of cycles at or under 0.15 ms and the medians / p99 per tree (every cycle of every
flight in sim.jsonl; flight_bench.py's lines), and the service's cycle logs' estimation_ms.

    python share.py
"""
import glob
import json

import numpy as np

for label in ("base", "main"):
    t = np.concatenate([np.asarray(f["t"], float) for line in open("sim.jsonl")
                        for r in [json.loads(line)] if r["label"] == label for f in r["flights"]])
    t = t * 1e3 if np.median(t) < 0.01 else t      # s -> ms if recorded in seconds
    print(f"sim {label}: n={t.size} median {np.median(t):.3f} p99 {np.percentile(t, 99):.3f} ms,"
          f" <= 0.15 ms: {np.mean(t <= 0.15):.1%}")
for path in sorted(glob.glob("serve_*_estimation_ms.json")):
    t = np.asarray(json.load(open(path)), float)
    print(f"{path}: n={t.size} median {np.median(t):.3f} p99 {np.percentile(t, 99):.3f} ms,"
          f" <= 0.15 ms: {np.mean(t <= 0.15):.1%}")
