"""Where the start's cycles go: replay record.py's samples through a K = 5 / cs 2 estimator
(SETTINGS, JSON) and time per cycle the whole update + param_factor and, inside, each
compiled call (the filter, the start's Gauss-Newton steps, the tube factor); the rest is
Python/numpy. FIRST=1: also the process's very first cycles (one repeat, cold code).

    python profile_start.py REC.npz '{"mhe_start_samples": 5, "mhe_cycle_steps": 2}'
"""
import collections
import dataclasses
import json
import os
import sys
import time

import numpy as np

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario

NOISE = (0.002, 0.01, 0.001, 0.01)
REPEAT = int(os.environ.get("REPEAT", 40))
rec = np.load(sys.argv[1])
ys, U = rec["ys"], rec["U"]
settings = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
sc = load_scenario("track-B")
ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
cc = ctrl.scenario.controller
est = make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                     dataclasses.replace(cc.estimation, **settings), odometry_noise_std=NOISE)
acc = collections.defaultdict(float)
if os.environ.get('NOFUSED') and est._mhe is not None:
    est._mhe.first_two = None


def timed(b, label):
    orig = b._call

    def call():
        t0 = time.perf_counter()
        orig()
        acc[label] += time.perf_counter() - t0
    b._call = call


for b in (est._held, est._switched):
    timed(b, "filter")
for b in getattr(est, "_start_pair", None) or ():
    timed(b, "filter1")
if est._mhe is not None and est._mhe.direct:
    fused = getattr(est._mhe, "first_two", None)
    for pair in est._mhe.direct + ([fused] if fused else []):
        for b in pair:
            timed(b, "gn")
timed(est._factor, "factor")
n = len(U)
K = 8
WARM = int(os.environ.get('WARM', 0))
rows = collections.defaultdict(list)
for _r in range(REPEAT):
    est.reset()
    for j in range(n):
        if WARM and j < 5 and est._mhe is not None:
            mhe = est._mhe
            for b in getattr(est, "_start_pair", None) or (est._held,):
                b._call()
            if mhe.direct:
                mhe.direct[j][0]._call()
            est._factor._call()
        acc.clear()
        t0 = time.perf_counter()
        est.update(ys[j], U[j], ys[j + 1])
        est.param_factor()
        t = time.perf_counter() - t0
        if j < K:
            parts = dict(acc)
            parts["total"] = t
            parts["python"] = t - sum(acc.values())
            rows[j].append(parts)
print(os.popen("uptime").read().strip(), json.dumps(settings))
for j in range(K):
    keys = sorted({k for p in rows[j] for k in p})
    med = {k: round(1e3 * float(np.median([p.get(k, 0.0) for p in rows[j]])), 4) for k in keys}
    first = {k: round(1e3 * rows[j][0].get(k, 0.0), 4) for k in keys}
    print(j, "median", med, "| repeat0", first)
