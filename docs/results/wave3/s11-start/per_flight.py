"""Per flight: mean NEES of cycles 1-25 and the cycles with p outside c P (1-25, 26-150),
base against branch (compact or full JSON lines of nees_closed_loop.py, same flights).

    python per_flight.py BASE.jsonl BRANCH.jsonl
"""
import json
import sys

import numpy as np
from scipy.stats import chi2

C = chi2.ppf(0.99, 4)
base, branch = ({json.loads(x)["point"]: json.loads(x) for x in open(p)} for p in sys.argv[1:3])
print("| flight | NEES 1-25 base / branch | outside c P 1-25 base / branch "
      "| 26-150 base / branch |")
print("|---|---|---|---|")
for k in base:
    a, b = np.array(base[k]["nees"]), np.array(branch[k]["nees"])
    print(f"| {k} | {a[1:26].mean():.2f} / {b[1:26].mean():.2f} | {(a[1:26] > C).sum()} / "
          f"{(b[1:26] > C).sum()} | {(a[26:151] > C).sum()} / {(b[26:151] > C).sum()} |")
