"""max |r| and |u| differences of `flightctl sim --json` records, base against branch.

python compare_sims.py DIR   (DIR/base-S-C.json, DIR/branch-S-C.json)"""

import glob
import json
import os
import sys

import numpy as np

folder = sys.argv[1]
print("| scenario | controller | success base / branch | max abs(r) diff [m] | max abs(u) diff |")
print("|---|---|---|---|---|")
for path in sorted(glob.glob(os.path.join(folder, "base-*.json"))):
    other = path.replace("base-", "branch-")
    a, b = (json.load(open(p)) for p in (path, other))
    ra, rb, ua, ub = (np.asarray(x) for x in (a["r"], b["r"], a["u"], b["u"]))
    n, m = min(len(ra), len(rb)), min(len(ua), len(ub))
    print(f"| {a['scenario']} | {a['controller']} | {a['success']} / {b['success']} | "
          f"{np.abs(ra[:n] - rb[:n]).max():.1e} | {np.abs(ua[:m] - ub[:m]).max():.1e} |")
