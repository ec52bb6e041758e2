"""Diagnostic: the first sample of the worst noisy track-B flight (prior1-11 of
nees_closed_loop.py, same dp and noise seed). Its linearisation at p_c against the truth,
block by block: the linearisation residual f(y0, u0, p) - f(y0, u0, p_c) - M (p - p_c),
normalised by the innovation std sqrt(S_ii) the joint filter's first update uses
(S = A Sigma A' + M P0 M' + Q + Sigma), and the information on m_p per block.

    PYTHONPATH=<tree> python first_sample_probe.py
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from nees_closed_loop import odometry_noise, points_of  # noqa: E402

from flightctl.controllers import make_controller  # noqa: E402
from flightctl.estimation import (  # noqa: E402
    BLOCKS,
    OneStepModel,
    _per_component,
    innovation,
    make_estimator,
)
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

NOISE = (0.002, 0.01, 0.001, 0.01)
FLIGHT = 11
sc = load_scenario("track-B")
delta = np.array(sc.controller.param_deviation_max)
name, *dp = points_of("prior:20:1", delta)[FLIGHT]
short = dataclasses.replace(sc, duration_s=0.06)
ctrl = make_controller("st-mpc", short, **{"estimation.enabled": True})
cc = ctrl.scenario.controller
ctrl.use_estimator(make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                                  cc.estimation, odometry_noise_std=NOISE))
noisy = odometry_noise(NOISE, np.random.default_rng(100 + FLIGHT))
ys, p_hats = [], []


def measure(x):
    y = noisy(x)
    ys.append(y)
    return y


def on_cycle(t, x, u, c):
    p_hats.append(c.estimator.p_hat.copy())


res = fly(short, ctrl, dp=np.array(dp), measure=measure, on_cycle=on_cycle)
p_c = np.array(sc.vehicle.nominal_params)
p_true = p_c + np.array(dp)
model = OneStepModel(sc.vehicle, ctrl.period_s)
y0, u0, y1 = ys[0], res.u[0], ys[1]
model(y0, u0, p_c)
f_c, M = model.x_next.copy(), model.M.copy()
model(y0, u0, p_true)
f_t = model.x_next.copy()
model(res.x[0], u0, p_true)
f_exact = model.x_next.copy()
P0 = np.diag(delta**2)
sigma = _per_component(NOISE) ** 2
# A by finite differences of the one-step model in x (the sensitivity to the start's noise)
A = np.zeros((13, 13))
for j in range(13):
    e = np.zeros(13)
    e[j] = 1e-7
    model(y0 + e, u0, p_c)
    A[:, j] = (model.x_next - f_c) / 1e-7
S = A @ np.diag(sigma) @ A.T + M @ P0 @ M.T + np.diag(sigma)
resid = f_t - f_c - M @ (p_true - p_c)
print(f"{name}: dp {np.round(dp, 4).tolist()}, u0 {np.round(u0, 3).tolist()}")
print("p_hat after the first sample - p_true:", np.round(p_hats[1] - p_true, 4).tolist())
for b, label in zip(BLOCKS, "r v q w".split(), strict=True):
    s = np.sqrt(np.diag(S)[b])
    info = (M[b, 3] ** 2 / np.diag(S)[b]).sum()
    print(f"{label}: |linearisation residual| / sqrt(S) max {np.max(np.abs(resid[b]) / s):.3g}; "
          f"m_p information {info:.3g} 1/kg^2; innovation / sqrt(S) "
          f"{np.round(innovation(y1, f_c)[b] / s, 2).tolist()}")
print("RK4 at the noisy start vs the true start, same p (the start noise through A):",
      np.round((f_t - f_exact)[3:6], 5).tolist())
