"""NEES figures of s11-start's table from compact NEES files: mean NEES over the flights in
0.02-0.1 s / 0.1-0.5 / 0.5-1 / 1-3 s (cycles 1-4, 5-24, 25-49, 50-149), over cycles 1-25,
the share of cycles where p is outside c P (NEES > chi^2_4(0.99) = 13.28) in cycles 1-25
and 26-150, flights, successes, jumps.

    python nees_summary.py FILE.compact.jsonl [...]
"""
import json
import sys

import numpy as np
from scipy.stats import chi2

C = chi2.ppf(0.99, 4)
print("| file | NEES 0.02-0.1 / 0.1-0.5 / 0.5-1 / 1-3 s | NEES 1-25 "
      "| outside 1-25 / 26-150 | flights (ok) | jumps |")
print("|---|---|---|---|---|---|")
for path in sys.argv[1:]:
    rows = [json.loads(line) for line in open(path)]
    N = np.array([r["nees"][:150] for r in rows])
    bins = [(1, 5), (5, 25), (25, 50), (50, 150)]
    b = " / ".join(f"{N[:, a:c].mean():.2f}" for a, c in bins)
    out1 = 100 * np.mean(N[:, 1:26] > C)
    out2 = 100 * np.mean(N[:, 26:150] > C)
    ok = sum(bool(r["success"]) for r in rows)
    jumps = sum(int(r.get("jumps", 0)) for r in rows)
    print(f"| {path.split('/')[-1]} | {b} | {N[:, 1:26].mean():.2f} | {out1:.1f} % / "
          f"{out2:.1f} % | {len(rows)} ({ok}) | {jumps} |")
