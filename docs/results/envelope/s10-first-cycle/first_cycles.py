"""The first cycles of infeasible stretches, two versions side by side, from cycle_work.py
records: python first_cycles.py DIR A B SCEN [SCEN ...] (DIR/A-SCEN.jsonl, DIR/B-SCEN.jsonl).

A first cycle: re-solved untightened (or a soft QP solved) where the cycle before was
neither. Per scenario and controller: how many, their ProxQP iterations (median / max) and
their CPU against the flight's median cycle (median / max), per version; and the worst
cycle that solved a soft QP or was re-solved (any of the stretch), CPU / median, with the
cycle's iterations, so that the worst cycle can be named.
"""

import json
import os
import sys

import numpy as np


def load(path):
    with open(path) as fh:
        return [json.loads(line) for line in fh if line.strip()]


def first_cycles(d):
    mark = (np.array(d["soft"]) > 0) | (np.array(d["relaxed"]) > 0)
    prev = np.r_[False, mark[:-1]]
    return mark & ~prev, mark


def main():
    folder, a, b, *scens = sys.argv[1:]
    print("| scenario | controller | version | first cycles | iterations, median / max | "
          "CPU / flight median, median / max | worst infeasible cycle: CPU / median "
          "(flight, cycle, iterations, first?) |")
    print("|---|---|---|---|---|---|---|")
    for scen in scens:
        runs = {v: load(os.path.join(folder, f"{v}-{scen}.jsonl")) for v in (a, b)}
        for kind in dict.fromkeys(d["kind"] for d in runs[a]):
            for v in (a, b):
                its, ratios, worst = [], [], (0.0, None)
                for f, d in enumerate(r for r in runs[v] if r["kind"] == kind):
                    first, mark = first_cycles(d)
                    cpu, it = np.array(d["cpu_ms"]), np.array(d["iterations"])
                    med = np.median(cpu)
                    its += it[first].tolist()
                    ratios += (cpu[first] / med).tolist()
                    for k in np.flatnonzero(mark):
                        if cpu[k] / med > worst[0]:
                            worst = (cpu[k] / med, (f, int(k), int(it[k]), bool(first[k])))
                if not its:
                    print(f"| {scen} | {kind} | {v} | 0 | - | - | - |")
                    continue
                w = worst[1]
                print(f"| {scen} | {kind} | {v} | {len(its)} | {np.median(its):.0f} / "
                      f"{max(its)} | {np.median(ratios):.2f} / {max(ratios):.2f} | "
                      f"{worst[0]:.2f} ({w[0]}, {w[1]}, {w[2]}, {'first' if w[3] else 'later'}) |")


if __name__ == "__main__":
    main()
