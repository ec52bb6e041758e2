"""Diagnosis of the estimator-on coverage Monte Carlo (flightctl.coverage.
measure_coverage_estimated, track-A, t = 2 s): the same flights, with

  --freeze   every flight's estimator stops learning after the preparation of k0 (the
             model the plan at k0 was made with is kept over its horizon, which is what
             the tubes of that plan describe)
  --scale s  the samples dp scaled by s (linearity: a p-deviation scales with dp)

and per-flight records: p_hat(k0 + j) - p_hat_ref(k0 + j), jumps detected.
python diagnose_coverage.py '{"estimation.first_sample_feedback": "model", ...}' [--freeze]
    [--scale s] [--samples n]
"""
import argparse
import dataclasses
import json

import numpy as np

import flightctl
from flightctl import make_controller
from flightctl.coverage import parameter_samples
from sitl.closed_loop import fly

ap = argparse.ArgumentParser()
ap.add_argument("overrides", nargs="?", default="{}")
ap.add_argument("--freeze", action="store_true")
ap.add_argument("--scale", type=float, default=1.0)
ap.add_argument("--samples", type=int, default=50)
ap.add_argument("--at", type=float, default=2.0)
ap.add_argument("--scenario", default="track-A")
a = ap.parse_args()
overrides = {**json.loads(a.overrides), "estimation.enabled": True}
sc0 = flightctl.load_scenario(a.scenario)
probe = make_controller("st-mpc", sc0, **overrides)
sc = probe.scenario
N, period = probe.N, probe.period_s
k0 = int(round(a.at / period))
short = dataclasses.replace(sc, duration_s=(k0 + N + 1) * period)
dp_at_s = (k0 - 0.5) * period
history = fly(short, probe, log_tubes=True).estimation["series"]
k_tube = k0 - 1 if sc.controller.tube_alignment == "time" else k0
p_hat = np.array(history["p_hat"][k_tube])
W = np.array(history["param_weight"][k_tube])
lam, V = np.linalg.eigh(0.5 * (W + W.T))
factor = V * np.sqrt(np.maximum(lam, 0.0))
dps = a.scale * parameter_samples(np.ones(4), a.samples, 0) @ factor.T
shift = p_hat - np.array(sc.vehicle.nominal_params)


def on_cycle_factory(phats):
    def on_cycle(t, x, u, c):
        k = int(round(t / period))
        if k >= k0:
            phats.append(c.estimator.p_hat.copy())
        if a.freeze and k == k0:
            c._update = lambda sample: None
    return on_cycle


ref_ph = []
ctrl = make_controller("st-mpc", sc)
nominal = fly(short, ctrl, dp=shift, dp_at_s=dp_at_s, log_tubes=True,
              on_cycle=on_cycle_factory(ref_ph))
rho, u_nom = nominal.rho_u[k_tube], nominal.u[k0:k0 + N]
ref_ph = np.array(ref_ph)
devs, dph, jumps = [], [], []
for dp in dps:
    ph = []
    c = make_controller("st-mpc", sc)
    run = fly(short, c, dp=shift + dp, dp_at_s=dp_at_s, on_cycle=on_cycle_factory(ph))
    assert np.abs(run.u[:k0 + 1] - nominal.u[:k0 + 1]).max() <= 1e-10
    devs.append(np.abs(run.u[k0:k0 + N] - u_nom))
    # how far the flight's estimate has moved towards its true p (fraction of dp)
    learned = np.array(ph)[:N] - ref_ph[:N]
    dph.append(np.einsum("kp,p->k", learned, dp) / (dp @ dp))
    jumps.append(c.estimator.jumps)
dev = np.array(devs)
inside = dev <= rho[None] + 1e-12
half = N // 2
print(json.dumps({"overrides": overrides, "freeze": a.freeze, "scale": a.scale,
                  "samples": a.samples}))
print(f"W(k0) sqrt eig: {np.sqrt(np.maximum(lam, 0))}  p_hat(k0) - p_nom: {shift}")
print("stage  rho_max     max|du|     ratio   coverage  learned(median frac of dp at k0+stage)")
dph = np.array(dph)
for i in range(N):
    r, d = rho[i].max(), dev[:, i].max()
    print(f"{i:5d}  {r:.3e}  {d:.3e}  {d / r if r > 0 else 0:6.3f}  "
          f"{100 * inside[:, i].mean():6.1f} %  {np.median(dph[:, i]):+.3f}")
print(f"stages 1-{half}: {100 * inside[:, 1:half + 1].mean():.1f} %, worst head stage "
      f"{1 + int(np.argmin(inside[:, 1:half + 1].mean(axis=(0, 2))))}: "
      f"{100 * inside[:, 1:half + 1].mean(axis=(0, 2)).min():.1f} %, whole 1-{N - 1}: "
      f"{100 * inside[:, 1:].mean():.1f} %; jumps detected in {sum(j > 0 for j in jumps)} of "
      f"{len(jumps)} flights")
