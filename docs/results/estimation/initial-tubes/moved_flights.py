"""Which default flights `initial_tube_iterations` moves: the nominal flight (dp = 0) and
the box corner dp = (1, -1, 1, 1) * dp_max of each scenario of Tables V/VI, ST-MPC with
and without estimation, iterations 0 (the paper's L1-L4, main before) against 2 (the
default). Prints the largest position difference; output in moved_flights.txt.

Run (from the repository root):
    nice -n 19 python docs/results/estimation/initial-tubes/moved_flights.py
"""

from __future__ import annotations

import numpy as np

import flightctl
from sitl.closed_loop import fly

SETTINGS = [("track-A", {}), ("track-A-yaw", {}), ("track-B", {}), ("track-B-yaw", {}),
            ("aperture", {"horizon": 25, "weights.velocity": 0.05}),
            ("aperture", {"horizon": 25, "weights.velocity": 0.02}),
            ("aperture", {"horizon": 35, "weights.velocity": 0.05})]

if __name__ == "__main__":
    for name, sets in SETTINGS:
        sc = flightctl.load_scenario(name)
        dp_max = np.array(sc.controller.param_deviation_max)
        for est in (False, True):
            for dp in (np.zeros(4), dp_max * np.array([1, -1, 1, 1])):
                r = {}
                for it in (0, 2):
                    c = flightctl.make_controller("st-mpc", sc, initial_tube_iterations=it,
                                                  **{"estimation.enabled": est, **sets})
                    r[it] = fly(sc, c, dp=dp)
                n = min(len(r[0].r), len(r[2].r))
                d = np.abs(np.asarray(r[0].r)[:n] - np.asarray(r[2].r)[:n]).max()
                print(name, sets, "est" if est else "no-est", "dp" if dp.any() else "nominal",
                      f"max|dr| {d:.2e} m", "success", r[0].success, r[2].success, flush=True)
