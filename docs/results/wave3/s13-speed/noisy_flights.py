"""Noisy closed-loop flights with the joint filter, for the before/after comparison of two
trees: per flight the estimate p_hat and its covariance every cycle, the plant's states and
the commands (ST-MPC, odometry noise (0.002, 0.01, 0.001, 0.01), dp from the prior with
seed 1, noise seed 1000 + i; flight 2 of each track has m_p + 0.3 kg at 1.5 s).

    PYTHONPATH=<tree> python noisy_flights.py OUT.npz [SETTINGS_JSON]
    python noisy_flights.py --compare BASE.npz NEW.npz
"""
import dataclasses  # noqa: I001  (flightctl before numpy, on purpose)
import json
import sys

import flightctl  # noqa: F401  (before numpy, as the CLI)
import numpy as np

if sys.argv[1] == "--compare":
    a, b = np.load(sys.argv[2]), np.load(sys.argv[3])
    worst = {}
    for k in sorted(a.files):
        d = np.abs(a[k] - b[k]).max() if a[k].shape == b[k].shape else np.inf
        kind = k.split(":")[-1]
        worst[kind] = max(worst.get(kind, 0.0), d)
        print(f"{k}: max |diff| {d:.3g}")
    print("worst over flights:", ", ".join(f"{k} {v:.3g}" for k, v in worst.items()))
    sys.exit()

from flightctl import make_controller  # noqa: E402
from flightctl.estimation import make_estimator  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

NOISE = (0.002, 0.01, 0.001, 0.01)
out = sys.argv[1]
settings = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
arrays = {}
for track in ("track-A", "track-B"):
    sc = dataclasses.replace(load_scenario(track), duration_s=3.0)
    ctrl = make_controller("st-mpc", sc, **{"estimation.enabled": True})
    cc = ctrl.scenario.controller
    est = make_estimator(sc.vehicle, ctrl.period_s, cc.param_deviation_max,
                         dataclasses.replace(cc.estimation, **settings), odometry_noise_std=NOISE)
    ctrl.use_estimator(est)
    delta = np.array(cc.param_deviation_max)
    rng = np.random.default_rng(1)
    for i in range(3):
        while True:
            dp = rng.normal(0.0, delta)
            if np.all(np.abs(dp) <= delta):
                break
        dp_at = 0.0
        if i == 2:
            dp = dp.copy()
            dp[3] = min(dp[3] + 0.3, 0.5)
            dp_at = 1.5
        noise_rng, scale = np.random.default_rng(1000 + i), np.repeat(NOISE, [3, 3, 4, 3])

        def measure(x, noise_rng=noise_rng, scale=scale):
            y = x + noise_rng.normal(0.0, 1.0, 13) * scale
            y[6:10] /= np.linalg.norm(y[6:10])
            return y
        ps, Ps = [], []
        est.reset()
        res = fly(sc, ctrl, dp=dp, dp_at_s=dp_at, measure=measure,
                  on_cycle=lambda t, x, u, c, ps=ps, Ps=Ps, est=est: (
                      ps.append(est.p_hat.copy()), Ps.append(est.covariance.copy())))
        key = f"{track}_{i}"
        arrays[key + ":p_hat"] = np.array(ps)
        arrays[key + ":P"] = np.array(Ps)
        arrays[key + ":x"] = np.array(res.x)
        arrays[key + ":u"] = np.array(res.u)
        print(key, "success", res.success, "jumps", est.jumps, "p_hat", ps[-1].round(4))
np.savez(out, **arrays)
