"""CPU time of the tube gains, remark3 all-stages (today) against own-stage, on one track-B
cycle at 2.9 s with tightened-only bounds active (compiled Riccati route; the KKT-LU twin
for scale). Usage: python docs/results/coverage/remark3_gain_cost.py
"""

import dataclasses
import time

import numpy as np

import flightctl
from flightctl.gains import own_stage_gains, stage_gains, tube_gain_problem
from sitl.closed_loop import fly


def main() -> None:
    sc = flightctl.load_scenario("track-B")
    sc = dataclasses.replace(sc, duration_s=3.0)
    c = flightctl.make_controller("st-mpc", sc, remark3="own-stage")
    keep = {}

    def record(t, x, u, ctl):
        if abs(t - 2.9) < 0.011:
            keep["qp"], keep["sol"] = ctl.rti.prepared, ctl._solution[0]

    fly(sc, c, on_cycle=record)
    qp, sol = keep["qp"], keep["sol"]
    varrho = sc.controller.prox_regularisation
    own = c.active_set(qp, sol)
    full = c.active_set(qp, sol, tightened_too=True)

    def problem(active):
        return tube_gain_problem(c.tube_gains, qp.A, qp.B, qp.costs.Hx, qp.costs.Hu, active,
                                 varrho, qp.x_bar, c.dare)

    p_r3, p_all = problem(own), problem(full)
    tight = (np.abs(sol.box_multipliers) > 1e-7) & (qp.rho_u > 0)
    print("active input bounds there only because of the tightening:", int(tight.sum()))
    routes = (("all-stages", 200, lambda: stage_gains(c.tube_gains, "riccati", p_r3, c.riccati)),
              ("own-stage", 200,
               lambda: own_stage_gains(c.tube_gains, "riccati", p_all, own, c.riccati)),
              ("own-stage kkt-lu", 10,
               lambda: own_stage_gains(c.tube_gains, "kkt-lu", p_all, own)))
    for name, repeat, gains in routes:
        ms = []
        for _ in range(repeat):
            start = time.thread_time()
            gains()
            ms.append((time.thread_time() - start) * 1e3)
        print(f"{name:18s} CPU median {np.median(ms):.3f} ms, p99 {np.percentile(ms, 99):.3f} ms")


if __name__ == "__main__":
    main()
