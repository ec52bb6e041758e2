"""Per-cycle cost of the estimator inside flights (what `Controller._estimate` times:
update + tube factor + the model's p, `times.estimation`), with the QPs between cycles as
in flight (so the estimator's code is as cold as a flight has it), in a fresh process (its
first flight's first cycle is the process's first estimator call).

Flies FLIGHTS noisy track-B ST-MPC flights of DURATION s (default 2; odometry noise
(0.002, 0.01, 0.001, 0.01), dp from the prior with seed 1 as record.py, noise seeds 1000+i),
every other one with a payload change at 1 s (dp_at_s 1.0, m_p + 0.3 kg from 0: the jump
test fires and the start runs again). SETTINGS (JSON): estimation settings (default: the
tree's defaults). One JSON line appended to OUT: per flight the per-cycle times (ms), the
cycles the start ran in (`_mhe.samples` went up), the jump cycles, load.

    PYTHONPATH=<tree> python flight_bench.py OUT LABEL [SETTINGS]

(s12-start's flight_bench.py with one change: flightctl is imported before numpy, so that
its OPENBLAS_NUM_THREADS=1 takes effect, as in the CLI's loops; s12's imported numpy first
and flew with OpenBLAS's worker threads.)
"""
import dataclasses  # noqa: I001  (flightctl before numpy, on purpose)
import json
import os
import sys
import time

import flightctl  # noqa: F401  (before numpy: single-threaded BLAS, as `flightctl sim` has)
import numpy as np

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

NOISE = (0.002, 0.01, 0.001, 0.01)
FLIGHTS = int(os.environ.get("FLIGHTS", 4))
out, label = sys.argv[1], sys.argv[2]
settings = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
sc = dataclasses.replace(load_scenario("track-B"), duration_s=float(os.environ.get("DURATION", 2)))
ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
cc = ctrl.scenario.controller
delta = np.array(cc.param_deviation_max)
rng = np.random.default_rng(1)
est_cfg = dataclasses.replace(cc.estimation, **settings)
t_build = time.perf_counter()
est = make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max, est_cfg,
                     odometry_noise_std=NOISE)
build_ms = (time.perf_counter() - t_build) * 1e3
ctrl.use_estimator(est)
flights = []
orig = ctrl._estimate
rec: dict = {}


def timed():
    mhe = getattr(est, "_mhe", None)
    before = (mhe.samples, mhe.active) if mhe is not None else None
    jumps = est.jumps
    orig()
    rec["t"].append(ctrl.times.estimation)
    if mhe is not None:
        rec["start"].append(bool(before[1]) and (mhe.samples > before[0] or
                                                 (mhe.samples == 1 and before[0] != 0)))
    else:
        rec["start"].append(False)
    rec["jump"].append(est.jumps > jumps)


ctrl._estimate = timed


def odometry(noise_rng):
    scale = np.repeat(NOISE, [3, 3, 4, 3])

    def measure(x):
        y = x + noise_rng.normal(0.0, 1.0, 13) * scale
        y[6:10] /= np.linalg.norm(y[6:10])
        return y
    return measure


acc: dict = {}
if os.environ.get("PARTS"):       # per compiled call: where a start cycle's time goes
    def wrap(b, label):
        call = b._call

        def timed_call():
            t0 = time.perf_counter()
            call()
            acc[label] = acc.get(label, 0.0) + (time.perf_counter() - t0) * 1e3
        b._call = timed_call
    for b in (est._held, est._switched, *(getattr(est, "_start_pair", None) or ())):
        wrap(b, "filter")
    if getattr(est, "_mhe", None) is not None and est._mhe.direct:
        for pair in est._mhe.direct:
            for b in pair:
                wrap(b, "gn")
    wrap(est._factor, "factor")
    inner = timed

    def timed_parts():
        acc.clear()
        inner()
        rec.setdefault("parts", []).append(dict(acc))
    ctrl._estimate = timed_parts
load = [os.getloadavg()[0]]
for i in range(FLIGHTS):
    while True:
        dp = rng.normal(0.0, delta)
        if np.all(np.abs(dp) <= delta):
            break
    dp_at = 0.0
    if i % 2 == 1:
        dp = dp.copy()
        dp[3] = min(dp[3] + 0.3, 0.5)
        dp_at = 1.0
    measure = odometry(np.random.default_rng(1000 + i))
    est.reset()
    rec = {"t": [], "start": [], "jump": []}
    res = fly(sc, ctrl, dp=dp, dp_at_s=dp_at, measure=measure)
    rec["success"], rec["dp_at_s"] = bool(res.success), dp_at
    flights.append(rec)
    load.append(os.getloadavg()[0])
line = {"label": label, "tree": os.environ.get("PYTHONPATH", ""), "settings": settings,
        "build_ms": build_ms, "load": load, "uptime": os.popen("uptime").read().strip(),
        "flights": flights}
with open(out, "a") as f:
    f.write(json.dumps(line) + "\n")
