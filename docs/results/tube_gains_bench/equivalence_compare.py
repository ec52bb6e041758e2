"""Compare two `equivalence_flights.py` outputs (before / after): the largest |difference|
of the true states x, the commands u and the radii rho per case, and overall.

    python docs/results/tube_gains_bench/equivalence_compare.py BEFORE.npz AFTER.npz
"""

import sys

import numpy as np

a, b = np.load(sys.argv[1]), np.load(sys.argv[2])
keys = sorted(set(a.files) & set(b.files))
cases = sorted({k.rsplit("|", 1)[0] for k in keys})
worst: dict[str, float] = {}
for case in cases:
    diffs = []
    for q in ("x", "u", "rho"):
        x, y = a[f"{case}|{q}"], b[f"{case}|{q}"]
        d = float(np.abs(x - y).max()) if x.shape == y.shape and x.size else (
            0.0 if x.shape == y.shape else float("inf"))
        worst[q] = max(worst.get(q, 0.0), d)
        diffs.append(f"{q} {d:.1e}")
    print(f"{case:70s} {len(a[case + '|x']):4d} cycles  " + "  ".join(diffs))
print(f"{len(cases)} cases; largest difference: "
      + ", ".join(f"{q} {d:.1e}" for q, d in worst.items()))
