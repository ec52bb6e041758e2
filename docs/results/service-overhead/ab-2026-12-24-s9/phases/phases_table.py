"""Median wall us per segment of `Service.cycle` from `instrument.py`'s JSON dumps.

    python phases_table.py A.json B.json ...
"""

import json
import sys

import numpy as np

cols = {}
for path in sys.argv[1:]:
    rows = json.load(open(path))[25:]          # after 25 cycles of warm-up
    d: dict[str, list[float]] = {}
    for r in rows:
        for n, v in r:
            d.setdefault(n, []).append(v / 1e3)
    cols[path] = d
names = list(next(iter(cols.values())).keys())
print("segment (us, median)".ljust(22) + "".join(p.split("/")[-1][:24].rjust(26) for p in cols))
for n in names:
    print(n.ljust(22) + "".join(f"{np.median(d.get(n, [np.nan])):26.1f}"
                                for d in cols.values()))
