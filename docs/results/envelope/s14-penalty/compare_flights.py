"""Two cycles_s14.py records of the same flights: per flight the largest |r_A - r_B| (m) and
whether every cycle ran the same ProxQP iterations. Usage: python compare_flights.py A B"""
import json
import sys

import numpy as np

a = [json.loads(v) for v in open(sys.argv[1])]
b = [json.loads(v) for v in open(sys.argv[2])]
worst, differ = 0.0, 0
for x, y in zip(a, b, strict=True):
    assert (x["kind"], x["dp"]) == (y["kind"], y["dp"])
    ra, rb = np.array(x["r"]), np.array(y["r"])
    n = min(len(ra), len(rb))
    worst = max(worst, float(np.abs(ra[:n] - rb[:n]).max()), 0.0 if len(ra) == len(rb) else 1.0)
    its = [[[i[3] for i in c["items"] if i[0] == "q"] for c in f["cycles"]] for f in (x, y)]
    differ += its[0] != its[1]
print(f"{len(a)} flights: max |dr| {worst:.2g} m, {differ} with different ProxQP iterations")
