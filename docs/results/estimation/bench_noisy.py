"""Estimator cost in flight with noisy state estimates (the joint filter on (x, p)).

`flightctl bench --estimate` flies the in-process sim, whose state estimates are exact, so
it times the filter on p alone. This flies track-A (N = 25) with the SITL's odometry noise
on the state the controller gets and the estimator told that noise (what `serve
--odometry-noise` and `sitl --with-serve --noise` build), per controller, and reports the
controller's `estimation` phase (median / p99, ms) with the machine's load.

Run:  python docs/results/estimation/bench_noisy.py  (bench_noisy.md)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from flightctl import make_controller  # noqa: E402
from flightctl.estimation import make_estimator  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

sys.path.insert(0, str(HERE))
from convergence_grid import odometry_noise  # noqa: E402

NOISE = (0.002, 0.01, 0.001, 0.01)


def main():
    sc = load_scenario("track-A")
    lines = ["# Estimator cost in flight with odometry noise (joint filter), track-A, N = 25",
             "", "Command: `python docs/results/estimation/bench_noisy.py`. Estimation phase "
             "of the controller, median / p99 over the flight (ms).", "",
             "| controller | estimator | median | p99 | load before / after |",
             "| --- | --- | --- | --- | --- |"]
    for kind in ("mpc", "st-mpc", "zoro"):
        ctrl = make_controller(kind, sc, **{"estimation.enabled": True})
        cc = ctrl.scenario.controller
        ctrl.use_estimator(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                          cc.estimation, odometry_noise_std=NOISE))
        times, load = [], os.getloadavg()[0]
        fly(sc, ctrl, dp=np.array([0.02, -0.02, 0.01, 0.05]),
            measure=odometry_noise(NOISE, np.random.default_rng(1)),
            on_cycle=lambda t, x, u, c, times=times: times.append(c.times.estimation))
        times = np.array(times[1:])
        lines.append(f"| {kind} | {type(ctrl.estimator).__name__} | {np.median(times):.3f} | "
                     f"{np.percentile(times, 99):.2f} | {load:.1f} / {os.getloadavg()[0]:.1f} |")
        print(lines[-1], flush=True)
    (HERE / "bench_noisy.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
