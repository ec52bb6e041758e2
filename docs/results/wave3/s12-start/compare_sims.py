"""Largest |r| and |u| difference of two `flightctl sim --json` records (base, branch).

    python compare_sims.py BASE.json BRANCH.json
"""
import json
import sys

import numpy as np

a, b = (json.load(open(p)) for p in sys.argv[1:3])
for k in ("r", "u"):
    x, y = np.array(a[k]), np.array(b[k])
    d = "shape differs" if x.shape != y.shape else f"{np.abs(x - y).max():.3g}"
    print(f"{sys.argv[2].split('/')[-1]}: {k} max |diff| {d} ({len(x)} cycles)", end="; ")
print(f"success {a['success']} / {b['success']}")
