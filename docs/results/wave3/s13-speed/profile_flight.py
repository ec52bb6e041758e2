"""Where an estimator cycle's time goes in flight, track-A against track-B (issue 13, 0.15 ms).

Flies noisy ST-MPC flights (odometry noise (0.002, 0.01, 0.001, 0.01), the estimator told it:
the joint filter; dp from the prior, seed 1), alternating track-A and track-B in one process,
and splits `Controller._estimate`'s time (`times.estimation`) per cycle into: the compiled
update call, the rest of `update` (Python), the tube factor / `_apply_estimate`, and the
timeline. Also saves every update's inputs (for replay / callgrind) to OUT.npz.

    python profile_flight.py OUT.jsonl OUT.npz [SETTINGS_JSON]
"""
import dataclasses  # noqa: I001  (flightctl before numpy, on purpose)
import json
import os
import sys
import time

import flightctl  # noqa: F401  first: its OPENBLAS_NUM_THREADS=1 (as the CLI) precedes numpy
import numpy as np

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

NOISE = (0.002, 0.01, 0.001, 0.01)
out, npz = sys.argv[1], sys.argv[2]
settings = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
FLIGHTS = int(os.environ.get("FLIGHTS", 2))
DURATION = float(os.environ.get("DURATION", 3))
clock = time.perf_counter
DOUBLE = os.environ.get("DOUBLE") == "1"
rows, samples = [], {}


def setup(track):
    sc = dataclasses.replace(load_scenario(track), duration_s=DURATION)
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
    cc = ctrl.scenario.controller
    est = make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                         dataclasses.replace(cc.estimation, **settings), odometry_noise_std=NOISE)
    ctrl.use_estimator(est)
    acc = {}

    def wrap_call(b, key):
        call = b._call

        def timed():
            t0 = clock()
            call()
            t1 = clock()
            acc[key] = acc.get(key, 0.0) + (t1 - t0) * 1e3
            if DOUBLE:      # the same call again at once (pure: same outputs): warm cost
                call()
                acc[key + "_again"] = acc.get(key + "_again", 0.0) + (clock() - t1) * 1e3
        b._call = timed
    for b in (est._held, est._switched):
        wrap_call(b, "compiled")
    if getattr(est, "_mhe", None) is not None and est._mhe.direct:
        for pair in est._mhe.direct:
            for b in pair:
                wrap_call(b, "compiled_start")
    def wrap_method(obj, name, key):
        method = getattr(obj, name)

        def timed(*a):
            t0 = clock()
            r = method(*a)
            acc[key] = acc.get(key, 0.0) + (clock() - t0) * 1e3
            return r
        setattr(obj, name, timed)
    wrap_method(ctrl.timeline, "estimate", "timeline")
    wrap_method(ctrl.timeline, "command", "timeline")
    wrap_method(ctrl, "_apply_estimate", "apply")
    upd = est.update
    rec = []

    def update(*a):
        t0 = clock()
        r = upd(*a)
        acc["update"] = acc.get("update", 0.0) + (clock() - t0) * 1e3
        rec.append([np.array(v, float) if v is not None else None for v in a])
        return r
    est.update = update
    orig = ctrl._estimate

    def estimate():
        acc.clear()
        orig()
        if ctrl._fed is None and "update" in acc:
            pass
        acc["total"] = ctrl.times.estimation
        rows_now.append(dict(acc))
    ctrl._estimate = estimate
    rows_now: list = []
    return sc, ctrl, est, rows_now, rec


runs = {t: setup(t) for t in ("track-A", "track-B")}
delta = np.array(runs["track-A"][1].scenario.controller.param_deviation_max)
rng = np.random.default_rng(1)
for i in range(FLIGHTS):
    while True:
        dp = rng.normal(0.0, delta)
        if np.all(np.abs(dp) <= delta):
            break
    for track, (sc, ctrl, est, rows_now, rec) in runs.items():
        noise_rng, scale = np.random.default_rng(1000 + i), np.repeat(NOISE, [3, 3, 4, 3])

        def measure(x, noise_rng=noise_rng, scale=scale):
            y = x + noise_rng.normal(0.0, 1.0, 13) * scale
            y[6:10] /= np.linalg.norm(y[6:10])
            return y
        est.reset()
        rows_now.clear()
        rec.clear()
        load = os.getloadavg()[0]
        res = fly(sc, ctrl, dp=dp, measure=measure)
        rows.append({"track": track, "flight": i, "load": load, "success": bool(res.success),
                     "cycles": list(rows_now)})
        samples[f"{track}_{i}"] = rec[:]
with open(out, "a") as f:
    for r in rows:
        f.write(json.dumps({**r, "settings": settings, "tree": os.environ.get("PYTHONPATH")})
                + "\n")
arr = {}
for k, rec in samples.items():
    arr[k + "_x"] = np.array([r[0] for r in rec])
    arr[k + "_u"] = np.array([r[1] for r in rec])
    arr[k + "_xn"] = np.array([r[2] for r in rec])
    arr[k + "_iv"] = np.array([np.nan if r[3] is None else float(r[3]) for r in rec])
np.savez(npz, **arr)
for r in rows:
    c = r["cycles"][1:]
    keys = sorted({k for x in c for k in x})
    med = {k: float(np.median([x.get(k, 0.0) for x in c])) for k in keys}
    print(r["track"], r["flight"], f"load {r['load']:.1f}",
          " ".join(f"{k} {v:.4f}" for k, v in med.items()))
