"""Per-rotor coverage of the estimator-on Monte Carlo (held rollouts) on track-B at 3 s,
beside the reference flight's inputs (u_max = 1.21: which rotors ride the bound):
python trackB_rotors.py '{overrides}' [samples]"""
import dataclasses
import json
import sys

import numpy as np

import flightctl
from flightctl import make_controller
from flightctl.coverage import parameter_samples
from sitl.closed_loop import fly

ov = {**json.loads(sys.argv[1] if len(sys.argv) > 1 else "{}"), "estimation.enabled": True}
samples = int(sys.argv[2]) if len(sys.argv) > 2 else 20
probe = make_controller("st-mpc", flightctl.load_scenario("track-B"), **ov)
sc = probe.scenario
N, period, k0 = probe.N, probe.period_s, 150
short = dataclasses.replace(sc, duration_s=(k0 + N + 1) * period)
series = fly(short, probe).estimation["series"]
p_hat, W = np.array(series["p_hat"][k0]), np.array(series["param_weight"][k0])
lam, V = np.linalg.eigh(0.5 * (W + W.T))
dps = parameter_samples(np.ones(4), samples, 0) @ (V * np.sqrt(np.maximum(lam, 0))).T
shift = p_hat - np.array(sc.vehicle.nominal_params)


def flown(dp, log=False):
    def hold(t, x, u, c):
        if int(round(t / period)) == k0:
            c.hold_estimate()
    return fly(short, make_controller("st-mpc", sc), dp=dp, dp_at_s=(k0 - 0.5) * period,
               on_cycle=hold, log_tubes=log)


ref = flown(shift, True)
rho, u_ref = ref.rho_u[k0], ref.u[k0:k0 + N]
dev = np.array([np.abs(flown(shift + dp).u[k0:k0 + N] - u_ref) for dp in dps])
print(json.dumps(ov), f"{samples} samples; per stage: u_ref (4 rotors), coverage per rotor, "
      "max|du|/rho per rotor")
for j in range(1, 13):
    cov = (dev[:, j] <= rho[j] + 1e-12).mean(axis=0)
    print(f"{j:3d}  u {np.round(u_ref[j], 3)}  cov {np.round(100 * cov)}  "
          f"ratio {np.round(dev[:, j].max(axis=0) / rho[j], 2)}")
