"""Preparation-phase wall time of the cycles that re-converge after a model change
(estimation.model_change_iterations = 2) against the same cycles without the setting,
flights alternating (A/B interleaved), on the three heavy points.

python docs/results/estimation/heavy-aperture-st-mpc/prep_time.py [repeats]
"""

from __future__ import annotations

import os
import sys

import numpy as np

from flightctl import load_scenario, make_controller
from sitl.closed_loop import fly

POINTS = {"g0185": [0.0, -0.02, -0.01, 0.1], "g0191": [0.0, -0.02, 0.0, 0.1],
          "g0437": [0.02, 0.02, -0.01, 0.1]}


def times(dp, iterations: int) -> tuple[list[float], list[int]]:
    sc = load_scenario("aperture")
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True,
                                            "estimation.model_change_iterations": iterations})
    prep, changed = [], []
    seen = [0]

    def on_cycle(t, x, u, c):
        prep.append(c.times.preparation)
        changed.append(c.diagnostics.model_changes > seen[0])
        seen[0] = c.diagnostics.model_changes

    fly(sc, ctrl, dp=dp, on_cycle=on_cycle)
    return prep, changed


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    rows = {"mc2 re-converging cycles": [], "mc2 other cycles": [],
            "mc0 same cycles (1-2)": [], "mc0 other cycles": []}
    for _ in range(repeats):
        for dp in POINTS.values():
            p2, ch = times(dp, 2)
            p0, _ = times(dp, 0)
            idx = [k for k, c in enumerate(ch) if c]
            rows["mc2 re-converging cycles"] += [p2[k] for k in idx]
            rows["mc2 other cycles"] += [p for k, p in enumerate(p2) if k not in idx]
            rows["mc0 same cycles (1-2)"] += [p0[k] for k in idx if k < len(p0)]
            rows["mc0 other cycles"] += [p for k, p in enumerate(p0) if k not in idx]
    print(f"load average {os.getloadavg()}")
    print("| cycles | n | median ms | max ms |")
    print("|---|---|---|---|")
    for name, v in rows.items():
        print(f"| {name} | {len(v)} | {np.median(v):.2f} | {np.max(v):.2f} |")


if __name__ == "__main__":
    main()
