"""ProxQP iterations (deterministic, unlike the CPU on the shared VM) of `alone.py` records:
per scenario, controller and version, over the flights: the worst cycle that hit
infeasibility (a soft QP or a re-solve) and the iterations of its QP solved alone; the
excess (cycle - alone) at its worst; and the worst cycle that did not hit infeasibility
(the feasible approach QPs), all against the flight's median iterations + 1.

python iterations_table.py DIR A B SCEN [SCEN ...]
"""

import os
import sys

import numpy as np
from summarise_alone import load


def main():
    folder, a, b, *scens = sys.argv[1:]
    print("| scenario | controller | version | worst infeasible cycle (its alone QP) / (med + 1) "
          "| worst excess / (med + 1) | worst feasible cycle / (med + 1) | infeasible cycles "
          "with excess > 1 x (med + 1) | with a soft QP | of them hh/hhs (retried) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for scen in scens:
        runs = {v: load(os.path.join(folder, f"{v}-{scen}.jsonl")) for v in (a, b)}
        for kind in dict.fromkeys(k for k, _ in runs[a]):
            for v in (a, b):
                worst, ex, feas, n_ex, n_soft, n_retry = (0, 0), 0.0, 0.0, 0, 0, [0, 0]
                for key, d in runs[v].items():
                    if key[0] != kind:
                        continue
                    it, al = d["iterations"], d["alone_it"]
                    n = len(it)
                    mark = (np.asarray(d["soft"][:n]) > 0) | (np.asarray(d["relaxed"][:n]) > 0)
                    m1 = np.median(it) + 1
                    if mark.any():
                        k = np.flatnonzero(mark)[np.argmax(it[mark])]
                        if it[k] / m1 > worst[0]:
                            worst = (it[k] / m1, al[k] / m1)
                        ex = max(ex, float(np.max((it - al)[mark]) / m1))
                        n_ex += int(np.sum((it - al)[mark] > m1))
                    if (~mark).any():
                        feas = max(feas, float(it[~mark].max() / m1))
                    kinds = d["solve_kinds"][:n]
                    n_soft += sum("s" in s for s in kinds)
                    n_retry[0] += sum(s == "hh" for s in kinds)
                    n_retry[1] += sum(s == "hhs" for s in kinds)
                w = f"{worst[0]:.1f} ({worst[1]:.1f})" if worst[0] else "-"
                print(f"| {scen} | {kind} | {v} | {w} | {ex:.1f} | {feas:.1f} | {n_ex} | "
                      f"{n_soft} | {n_retry[0]} / {n_retry[1]} |")


if __name__ == "__main__":
    main()
