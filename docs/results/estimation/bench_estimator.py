"""Cost of one estimator cycle (update + tube factor), against the horizon linearisation.

Records the (x_k, u_k) of a track-A flight (ST-MPC, dp = (0.04, -0.04, 0.02, 0.1)), then
times, interleaved so that both see the same machine load: the estimator's cycle work
(`ParameterEstimator.update` and `param_factor`, what `Controller._estimate` does) and the
N = 25 horizon linearisation of the RTI (one compiled call), as the baseline.

Run:  python docs/results/estimation/bench_estimator.py  (writes bench_estimator.json)
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from flightctl import make_controller  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402


def main(repeat: int = 5):
    sc = load_scenario("track-A")
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
    res = fly(sc, ctrl, dp=np.array([0.04, -0.04, 0.02, 0.1]))
    est, lin = ctrl.estimator, ctrl.rti.linearisation
    x_bar, u_bar = ctrl.rti.x_bar.copy(), ctrl.rti.u_bar.copy()
    est_ms, lin_ms = [], []
    load = os.getloadavg()
    for _ in range(repeat):
        est.reset()
        for k in range(len(res.t) - 1):
            t0 = time.perf_counter()
            est.update(res.x[k], res.u[k], res.x[k + 1])
            est.param_factor()
            t1 = time.perf_counter()
            lin(x_bar, u_bar)
            t2 = time.perf_counter()
            est_ms.append((t1 - t0) * 1e3)
            lin_ms.append((t2 - t1) * 1e3)
    out = {"load_1_5_15": load, "samples": len(est_ms)}
    for name, v in (("estimator_cycle", est_ms), ("linearisation_N25", lin_ms)):
        a = np.array(v)
        out[name] = {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
                     "max_ms": float(a.max())}
    out["ratio_median"] = out["estimator_cycle"]["median_ms"] / out["linearisation_N25"][
        "median_ms"]
    (HERE / "bench_estimator.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
