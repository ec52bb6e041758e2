"""Per-cycle cost of the joint estimator (update + tube factor, what `Controller._estimate`
does) with and without the moving-horizon start, on recorded noisy track-B samples.

Records a track-B flight of ST-MPC (3 s, the closed-loop test's first dp and noise seed,
odometry noise 0.002, 0.01, 0.001, 0.01), then replays its samples through estimators
with `mhe_start_samples` K in KS (each repeat: reset, then all samples; the estimators
interleaved sample by sample, so they see the same load). Median / p99 / max per phase:
samples 0..K-1 (the window) and after. K = 0 is the recursive filter alone, the code path
of the base; on the base tree only K = 0 exists (run with the base on PYTHONPATH).

    python bench_mhe.py OUT.json K [K ...]
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

import numpy as np

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

NOISE = (0.002, 0.01, 0.001, 0.01)
REPEAT = 8


def main(out: str, ks: list[int]):
    sc = dataclasses.replace(load_scenario("track-B"), duration_s=3.0)
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
    cc = ctrl.scenario.controller
    delta = np.array(cc.param_deviation_max)
    rng = np.random.default_rng(1)
    while True:
        dp = rng.normal(0.0, delta)
        if np.all(np.abs(dp) <= delta):
            break
    ctrl.use_estimator(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                      cc.estimation, odometry_noise_std=NOISE))
    noise_rng, scale, ys = np.random.default_rng(1000), np.repeat(NOISE, [3, 3, 4, 3]), []

    def measure(x):
        y = x + noise_rng.normal(0.0, 1.0, 13) * scale
        y[6:10] /= np.linalg.norm(y[6:10])
        ys.append(y)
        return y
    res = fly(sc, ctrl, dp=dp, measure=measure)
    U = np.array(res.u)
    n = min(len(ys) - 1, len(U))
    ests = []
    for k in ks:
        settings = dataclasses.replace(cc.estimation, **({"mhe_start_samples": k} if k else {}))
        ests.append(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                   settings, odometry_noise_std=NOISE))
    times = np.zeros((len(ks), REPEAT, n))
    load_before = os.getloadavg()
    for r in range(REPEAT):
        for e in ests:
            e.reset()
        for j in range(n):
            for i, e in enumerate(ests):
                t0 = time.perf_counter()
                e.update(ys[j], U[j], ys[j + 1])
                e.param_factor()
                times[i, r, j] = (time.perf_counter() - t0) * 1e3
    result = {"load_before": load_before, "load_after": os.getloadavg(), "samples": n,
              "repeat": REPEAT, "tree": os.environ.get("PYTHONPATH", "")}
    for i, k in enumerate(ks):
        first = max(k, 25)
        row = {}
        for name, sl in (("window", slice(0, first)), ("after", slice(first, n))):
            a = times[i, :, sl].ravel()
            row[name] = {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
                         "max_ms": float(a.max())}
        if k:
            row["evaluations_per_window"] = ests[i]._mhe.evaluations / REPEAT
        result[f"K={k}"] = row
    with open(out, "a") as f:
        f.write(json.dumps(result) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], [int(a) for a in sys.argv[2:]])
