"""Median wall us per segment from `instrument.py`'s dumps; `fb_gap` / `prep_gap`: the
feedback / preparation segment less the controller's own timer (what the overhead counts of
them); `overhead`: work less fb_ms + prep_ms, per cycle, median.

    python table.py A.json B.json.gz ...
"""
import gzip
import json
import sys

import numpy as np

cols = {}
for path in sys.argv[1:]:
    rows = json.load(gzip.open(path) if path.endswith(".gz") else open(path))[25:]
    d: dict[str, list[float]] = {}
    for r in rows:
        r = dict(r)
        for n, v in r.items():
            d.setdefault(n, []).append(v / 1e3)
        d.setdefault("fb_gap", []).append((r["feedback"] - r["fb_ms"]) / 1e3)
        d.setdefault("prep_gap", []).append((r["prepare"] - r["prep_ms"]) / 1e3)
        d.setdefault("overhead", []).append((r["work"] - r["fb_ms"] - r["prep_ms"]) / 1e3)
        d.setdefault("segments_sum", []).append(
            sum(v for n, v in r.items()
                if n not in ("feedback", "prepare", "fb_ms", "prep_ms", "work")) / 1e3)
    cols[path] = d
names = list(next(iter(cols.values())).keys())
print("segment (us, median)".ljust(22) + "".join(p.split("/")[-1][:24].rjust(26) for p in cols))
for n in names:
    print(n.ljust(22) + "".join(f"{np.median(d.get(n, [np.nan])):26.1f}" for d in cols.values()))
print("cycles".ljust(22) + "".join(f"{len(d['work']):26d}" for d in cols.values()))
