"""Record the noisy 3 s track-B ST-MPC flight of s11-start/bench_start.py (dp drawn from the
prior with seed 1, odometry noise (0.002, 0.01, 0.001, 0.01), noise seed 1000) and save its
state estimates and commands: the samples every bench of this folder replays.

    python record.py OUT.npz
"""
import dataclasses
import sys

import numpy as np

from flightctl import make_controller
from flightctl.estimation import make_estimator
from flightctl.scenario import load_scenario
from sitl.closed_loop import fly

NOISE = (0.002, 0.01, 0.001, 0.01)
sc = dataclasses.replace(load_scenario("track-B"), duration_s=3.0)
ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True,
                                        "estimation.mhe_start_samples": 0})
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
np.savez(sys.argv[1], ys=np.array(ys[:n + 1]), U=U[:n], dp=dp)
print(n, "samples")
