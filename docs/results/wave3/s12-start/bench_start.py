"""Per-cycle cost of the joint estimator (update + tube factor, what `Controller._estimate`
does) with and without the moving-horizon start, on recorded noisy track-B samples.

Records a track-B flight of ST-MPC (3 s, the closed-loop test's first dp and noise seed,
odometry noise 0.002, 0.01, 0.001, 0.01), then replays its samples through estimators
with the start settings of SPECS: 'd' the tree's defaults, or K[:ITERATIONS[:EXTRA]]
(`mhe_start_samples`, `mhe_iterations`; EXTRA a JSON dict of further estimation settings).
Each repeat (REPEAT, default 8): reset, then all samples; the estimators interleaved
sample by sample, so they see the same load. Median / p99 / max per phase: "start" the
start's own samples 0..K-1, "window" samples 0..max(K, 25)-1, "after" the rest. K = 0 is
the recursive filter alone, the code path of the base (6abea55's default: run 'd' there).
(s10-mhe/bench_mhe.py with specs and the start phase added; s12-start adds per start
cycle 0..4 the median / p99 / max over the repeats, and the first repeat's cycles 0-5:
the process's first calls, the estimator built just before.)

    REPEAT=40 python bench_start.py OUT.json SPEC [SPEC ...]   # e.g. d 0 25 3:6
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
REPEAT = int(os.environ.get("REPEAT", 8))


def parse(spec: str) -> tuple[int, dict]:
    """'d': the tree's defaults (K read from them); else K[:ITERATIONS[:EXTRA]]."""
    if spec == "d":
        return -1, {}
    k, *rest = spec.split(":", 2)
    settings = {"mhe_start_samples": int(k)}
    if rest:
        settings["mhe_iterations"] = int(rest[0])
    if len(rest) > 1:
        settings.update(json.loads(rest[1]))
    return int(k), settings


def main(out: str, specs: list[str]):
    ks = [parse(s)[0] for s in specs]
    default_k = getattr(load_scenario("track-B").controller.estimation, "mhe_start_samples", 0)
    ks = [default_k if k < 0 else k for k in ks]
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
    for spec in specs:
        settings = dataclasses.replace(cc.estimation, **parse(spec)[1])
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
              "repeat": REPEAT, "tree": os.environ.get("PYTHONPATH", ""),
              "uptime": os.popen("uptime").read().strip()}
    for i, (k, spec) in enumerate(zip(ks, specs, strict=True)):
        first = max(k, 25)
        row = {}
        phases = [("window", slice(0, first)), ("after", slice(first, n))]
        if 0 < k < first:
            phases.insert(0, ("start", slice(0, k)))     # the start's own samples
        for name, sl in phases:
            a = times[i, :, sl].ravel()
            row[name] = {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
                         "max_ms": float(a.max())}
        row["first_samples_median_ms"] = [round(float(np.median(times[i, :, j])), 4)
                                          for j in range(6)]
        row["per_cycle_median_p99_max_ms"] = [
            [round(float(np.median(times[i, :, j])), 4),
             round(float(np.percentile(times[i, :, j], 99)), 4),
             round(float(times[i, :, j].max()), 4)] for j in range(6)]
        row["repeat0_first_samples_ms"] = [round(float(times[i, 0, j]), 4) for j in range(6)]
        if k:
            row["evaluations_per_window"] = ests[i]._mhe.evaluations / REPEAT
        result[spec] = row
    with open(out, "a") as f:
        f.write(json.dumps(result) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
