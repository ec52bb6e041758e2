"""Median / p99 / max of the service cycle logs' `estimation_ms` (cycles that ran the
estimator), per log:  python serve_summary.py LOG.jsonl [...]"""
import json
import sys

import numpy as np

for path in sys.argv[1:]:
    t = []
    for line in open(path):
        try:
            r = json.loads(line)
        except ValueError:
            continue
        v = r.get("estimation_ms")
        if v is None and isinstance(r.get("times"), dict):
            v = r["times"].get("estimation")
        if v:
            t.append(float(v))
    t = np.array(t)
    if len(t):
        print(f"{path.split('/')[-1]}: n={len(t)} median {np.median(t):.3f} p99 "
              f"{np.percentile(t, 99):.3f} max {t.max():.3f} ms")
    else:
        print(f"{path.split('/')[-1]}: no estimation_ms")
