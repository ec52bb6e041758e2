"""ST-MPC against zoRO on the 31-point track-B subset: base (full-s9/ab.jsonl, tree base,
main's defaults) and the JSON lines of ab_subset.py given here (one settings variant).

    python compare_subset.py VARIANT.jsonl
"""

import json
import sys
from pathlib import Path

import numpy as np

BASE = Path(__file__).resolve().parents[1] / "full-s9" / "ab.jsonl"


def load(path, pred=lambda r: True):
    out = {}
    for line in open(path):
        r = json.loads(line)
        if pred(r):
            out[(r["kind"], r["run"])] = r
    return out


def main():
    base = load(BASE, lambda r: r.get("tree") == "base" and r["scenario"] == "track-B"
                and r["settings"] == {"estimation.enabled": True})
    var = load(sys.argv[1])
    for name, rows in (("base (main's defaults, full-s9/ab.jsonl)", base),
                       (sys.argv[1], var)):
        runs = sorted({run for kind, run in rows if kind == "st-mpc"}
                      & {run for kind, run in rows if kind == "zoro"})
        st = np.array([rows[("st-mpc", r)]["max_deviation_m"] for r in runs])
        zo = np.array([rows[("zoro", r)]["max_deviation_m"] for r in runs])
        jumps = sum((rows[(k, r)].get("jumps") or 0) for k in ("st-mpc", "zoro") for r in runs)
        fails = sum(not rows[(k, r)]["success"] for k in ("st-mpc", "zoro") for r in runs)
        d = (st - zo) * 1e3
        print(f"{name}: {len(runs)} points; max ST-MPC {st.max():.4f} m, zoRO {zo.max():.4f}"
              f" m; mean of maxima {st.mean():.4f} / {zo.mean():.4f}; ST-MPC - zoRO per "
              f"point median {np.median(d):+.2f} mm, range {d.min():+.2f}..{d.max():+.2f}, "
              f"ST-MPC above at {int(np.sum(d > 0))}; jumps {jumps}, failures {fails}")


if __name__ == "__main__":
    main()
