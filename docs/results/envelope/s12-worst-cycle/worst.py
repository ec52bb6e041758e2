"""The cycles with the largest excess (model.py) of a run directory, with their items.
Usage: python worst.py calib.json DIR SETTING KIND [N]"""
import json
import os
import sys

import numpy as np
from model import Model, read, tag_of

m = Model(json.load(open(sys.argv[1])))
d, setting, kind = sys.argv[2], sys.argv[3], sys.argv[4]
n = int(sys.argv[5]) if len(sys.argv) > 5 else 5
rows = []
for f in read(os.path.join(d, setting + ".jsonl")):
    if f["kind"] != kind:
        continue
    r = m.flight(f)
    med = np.median(r[:, 0])
    for k, c in enumerate(f["cycles"]):
        if r[k, 2]:
            rows.append(((r[k, 0] - r[k, 1]) / med, r[k, 0] / med, f["dp"], k, c))
rows.sort(key=lambda x: -x[0])
for ex, tot, dp, k, c in rows[:n]:
    tag = tag_of(f)
    print(f"excess {ex:.2f} cycle {tot:.2f} dp {dp} k {k} alone {c['alone'][:2]} "
          f"slack {c['slack']:.2g}")
    print("   ", " ".join(f"{i[0]}{i[1]}{i[2]}{i[3]}:{m.item_ms(tag, i):.2f}"
                        + (f"(s{i[7]:.2g})" if i[0] == "q" and i[1] == "s" else "")
                        for i in c["items"]))
