"""Default flights, base against branch: max |r| and |u| difference per (scenario, controller)
from `flightctl sim --json` records BASE_DIR/base-S-C.json and DIR/TAG-S-C.json.

    python compare_sims.py DIR TAG [BASE_TAG]
"""
import glob
import json
import os
import sys

import numpy as np


def main() -> None:
    d, tag = sys.argv[1], sys.argv[2]
    base = sys.argv[3] if len(sys.argv) > 3 else "base"
    print("| scenario | controller | max abs r diff (m) | max abs u diff | success base -> branch "
          "| samples | max slack base -> branch |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for f in sorted(glob.glob(os.path.join(d, f"{base}-*.json"))):
        g = f.replace(f"/{base}-", f"/{tag}-")
        if not os.path.exists(g):
            continue
        a, b = json.load(open(f)), json.load(open(g))
        ra, rb, ua, ub = (np.array(a["r"]), np.array(b["r"]), np.array(a["u"]), np.array(b["u"]))
        n = min(len(ra), len(rb))
        dr = float(np.abs(ra[:n] - rb[:n]).max())
        du = float(np.abs(ua[:n] - ub[:n]).max())
        print(f"| {a['scenario']} | {a['controller']} | {dr:.2g} | {du:.2g} | {a['success']} -> "
              f"{b['success']} | {len(ra)} / {len(rb)} | {a['max_slack']:.2g} -> "
              f"{b['max_slack']:.2g} |")


if __name__ == "__main__":
    main()
