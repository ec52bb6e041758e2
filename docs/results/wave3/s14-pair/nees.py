"""NEES of the in-process filter on p (flightctl.estimation) over whole flights, against
chi^2(4) quantiles from scipy: e_k' P_k^-1 e_k, e_k = p_hat_k - p_true, per cycle.
python nees.py SCENARIO '{"overrides": ...}' [dp ...] (dp as gx,gy,gz,mp; default: a set)"""
import json
import sys

import numpy as np
from scipy.stats import chi2

import flightctl
from flightctl import make_controller
from sitl.closed_loop import fly

scenario = sys.argv[1]
overrides = {**json.loads(sys.argv[2]), "estimation.enabled": True}
dps = ([np.array([float(v) for v in s.split(",")]) for s in sys.argv[3:]] or
       [np.array(d) for d in ([0.04, 0.04, 0.02, 0.1], [0.04, -0.04, 0.02, 0.1],
                              [-0.02, 0.01, -0.01, -0.05], [0.0, 0.0, 0.0, 0.0],
                              [0.01, -0.03, 0.015, 0.07])])
sc = flightctl.load_scenario(scenario)
c99 = chi2.ppf(0.99, 4)
lo, hi = chi2.ppf(0.025, 4), chi2.ppf(0.975, 4)
print(json.dumps(overrides), f"chi2(4): mean 4, 95 % [{lo:.3f}, {hi:.3f}], 0.99 quantile "
      f"{c99:.3f}")
rows = []
for dp in dps:
    nees, comp = [], []

    def on_cycle(t, x, u, c, nees=nees, comp=comp, dp=dp):
        e = c.estimator.p_hat - (np.array(sc.vehicle.nominal_params) + dp)
        P = c.estimator.covariance
        nees.append(float(e @ np.linalg.solve(P, e)))
        comp.append(e**2 / np.diag(P))

    r = fly(sc, make_controller("st-mpc", sc, **overrides), dp=dp, on_cycle=on_cycle)
    nees, comp = np.array(nees), np.array(comp)
    rows.append(nees)
    print(f"dp {dp.tolist()}: cycles {len(nees)}, NEES mean 1-25 {nees[1:26].mean():.3g}, "
          f"26-end {nees[26:].mean():.3g}, max {nees.max():.3g} (cycle {nees.argmax()}), "
          f"outside c P (> {c99:.2f}) {100 * np.mean(nees > c99):.1f} % of cycles; "
          f"per-component mean e^2/P (gx gy gz mp) {np.round(comp[1:].mean(axis=0), 3).tolist()}"
          f"; success {r.success}")
n = min(len(x) for x in rows)
avg = np.mean([x[:n] for x in rows], axis=0)
M = len(rows)
band = chi2.ppf([0.025, 0.975], 4 * M) / M
print(f"mean over {M} flights per cycle: time mean {avg[1:].mean():.3g}; cycles with the "
      f"{M}-flight mean inside [{band[0]:.3f}, {band[1]:.3f}]: "
      f"{100 * np.mean((avg[1:] >= band[0]) & (avg[1:] <= band[1])):.1f} %, above: "
      f"{100 * np.mean(avg[1:] > band[1]):.1f} %, below: {100 * np.mean(avg[1:] < band[0]):.1f} %")
