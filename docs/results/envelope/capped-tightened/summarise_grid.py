"""Coarse grid, base against branch (grid_flights.py records and states), per scenario and
controller: flights moved (max |r| difference > 1e-6 m: the run-to-run noise of a sim is
4e-15 m, and the grid's MPC flights, whose code path did not change, differ by up to 2e-9 m),
success, envelope violation samples, max deviation, and the cycles that re-solved their
tightened QP untightened (dropped their tubes) in each version.

    python summarise_grid.py GRID_DIR BASE_TAG TAG
"""
import collections
import json
import os
import sys

import numpy as np

MOVED_M = 1e-6


def load(d, tag):
    with open(os.path.join(d, f"{tag}.jsonl")) as fh:
        return {(r["scenario"], r["controller"], r["index"]): r for r in map(json.loads, fh)}


def violations(r):
    return sum(int(x.split(":")[1]) for x in r["envelope_violations"].split(";") if x)


def main() -> None:
    d, ta, tb = sys.argv[1:4]
    a, b = load(d, ta), load(d, tb)
    groups = collections.defaultdict(list)
    for key in a:
        if key in b:
            groups[key[:2]].append(key)
    print("| scenario | controller | flights | moved | max abs r diff (m) | success | "
          "violation samples (flights) | mean / max max-deviation (m) | tube-dropping cycles | "
          "capped kept | soft QPs |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for (s, c), keys in sorted(groups.items()):
        diffs = []
        for k in keys:
            name = f"{s}-{c}-{k[2]}.npy"
            ra = np.load(os.path.join(d, f"states-{ta}", name))
            rb = np.load(os.path.join(d, f"states-{tb}", name))
            n = min(len(ra), len(rb))
            diffs.append(np.inf if len(ra) != len(rb) else float(np.abs(ra[:n] - rb[:n]).max()))
        diffs = np.array(diffs)
        grid = [k for k in keys if k[2] >= 0]

        def stat(rows, f):
            return [f(r) for r in rows]

        A, B = [a[k] for k in grid], [b[k] for k in grid]
        va, vb = stat(A, violations), stat(B, violations)
        dev_a = stat(A, lambda r: r["max_deviation_m"])
        dev_b = stat(B, lambda r: r["max_deviation_m"])
        moved = int((diffs > MOVED_M).sum())
        finite = diffs[np.isfinite(diffs)]
        dmax = "length differs" if not np.all(np.isfinite(diffs)) else f"{finite.max():.2g}"
        print(f"| {s} | {c} | {len(keys)} | {moved} | {dmax} | "
              f"{sum(r['success'] for r in A)} -> {sum(r['success'] for r in B)} | "
              f"{sum(va)} ({sum(v > 0 for v in va)}) -> {sum(vb)} ({sum(v > 0 for v in vb)}) | "
              f"{np.mean(dev_a):.4f} / {max(dev_a):.4f} -> "
              f"{np.mean(dev_b):.4f} / {max(dev_b):.4f} | "
              f"{sum(a[k]['relaxed'] for k in keys)} -> {sum(b[k]['relaxed'] for k in keys)} | "
              f"{sum(b[k]['capped_kept'] for k in keys)} | "
              f"{sum(a[k]['soft'] for k in keys)} -> {sum(b[k]['soft'] for k in keys)} |")


if __name__ == "__main__":
    main()
