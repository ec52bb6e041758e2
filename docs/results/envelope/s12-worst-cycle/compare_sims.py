"""max |r - r_base| (m) and max |u - u_base| of the default flights in two sims.sh outputs.
Usage: python compare_sims.py BASE_DIR OTHER_DIR"""
import json
import os
import sys

import numpy as np

base, other = sys.argv[1], sys.argv[2]
print("| flight | success base / other | max dr (m) | max du | cycles |")
print("|---|---|---|---|---|")
for fn in sorted(os.listdir(base)):
    if not fn.endswith(".json") or not os.path.exists(os.path.join(other, fn)):
        continue
    a, b = (json.load(open(os.path.join(d, fn))) for d in (base, other))
    ra, rb, ua, ub = (
        np.asarray(a["r"]), np.asarray(b["r"]), np.asarray(a["u"]), np.asarray(b["u"]))
    n = min(len(ra), len(rb))
    dr = float(np.abs(ra[:n] - rb[:n]).max())
    du = float(np.abs(ua[:n] - ub[:n]).max())
    print(f"| {fn[:-5]} | {a['success']} / {b['success']} | {dr:.2g} | {du:.2g} | "
          f"{len(ra)} / {len(rb)} |")
