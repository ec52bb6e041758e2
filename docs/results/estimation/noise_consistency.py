"""NEES of the estimator with odometry noise, in closed loop (issue 13: consistency).

`RUNS` track-A flights of 3 s with ST-MPC and estimation on, each with its true dp drawn
from the estimator's prior N(0, diag(Delta p_max^2)) (truncated to the box P) and its own
noise seed; the state the controller gets has the SITL's odometry noise (`--noise`, as
`flightctl sitl --noise`), and the estimator is told that noise (`odometry_noise_std`).
Per time, the normalised estimation error squared e' P^-1 e (4 dof) averaged over the
runs, against its two-sided 95 % band chi^2(4 RUNS) / RUNS, for each ODOMETRY_NOISE_GAIN
(how the noise enters the innovation covariance: 2 = n_{k+1} - A n_k with A ~ I).

Run:  nice -n 19 python docs/results/estimation/noise_consistency.py  (noise_consistency.md)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np
from scipy.stats import chi2

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))

from flightctl import estimation, make_controller  # noqa: E402
from flightctl.scenario import load_scenario  # noqa: E402
from sitl.closed_loop import fly  # noqa: E402

sys.path.insert(0, str(HERE))
from convergence_grid import odometry_noise  # noqa: E402

SCENARIO = dataclasses.replace(load_scenario("track-A"), duration_s=3.0)
NOISE = (0.002, 0.01, 0.001, 0.01)        # POS m, VEL m/s, QUAT, RATE rad/s
RUNS = 20
TIMES_S = (0.2, 0.5, 1.0, 2.0, 2.9)
GAINS = (1.0, 2.0)


def run(gain: float, i: int, delta: np.ndarray):
    rng = np.random.default_rng(1000 + i)
    dp = np.clip(rng.normal(0.0, delta), -delta, delta)
    ctrl = make_controller("st-mpc", SCENARIO, **{"estimation.enabled": True})
    estimation.ODOMETRY_NOISE_GAIN = gain
    cc = SCENARIO.controller
    ctrl.use_estimator(estimation.ParameterEstimator(
        SCENARIO.vehicle, ctrl.period_s, cc.param_deviation_max, cc.estimation,
        odometry_noise_std=NOISE))
    nees = []

    def on_cycle(t, x, u, c):
        e = c.estimator.p_hat - (np.array(SCENARIO.vehicle.nominal_params) + dp)
        nees.append(float(e @ np.linalg.solve(c.estimator.covariance, e)))
    res = fly(SCENARIO, ctrl, dp=dp, measure=odometry_noise(NOISE, rng), on_cycle=on_cycle)
    e = res.estimation
    return np.array(res.t), np.array(nees), e["convergence"]["t_converged_s"], res.success


def main():
    delta = np.array(SCENARIO.controller.param_deviation_max)
    lo, hi = (chi2.ppf(q, 4 * RUNS) / RUNS for q in (0.025, 0.975))
    out = {"noise": NOISE, "runs": RUNS, "band": [lo, hi], "load": os.getloadavg()[0],
           "gains": {}}
    lines = ["# NEES with odometry noise, closed loop (track-A, ST-MPC, 3 s)", "",
             f"Noise {NOISE} (POS m, VEL m/s, QUAT, RATE rad/s), {RUNS} runs with dp from "
             f"the prior, 95 % band of the mean NEES (4 dof): [{lo:.2f}, {hi:.2f}]. "
             f"Load {os.getloadavg()[0]:.1f}. Command: `nice -n 19 python "
             "docs/results/estimation/noise_consistency.py`.", "",
             "| noise gain | " + " | ".join(f"t = {t} s" for t in TIMES_S)
             + " | mean over the flight | converged (median, worst) | failed |",
             "| --- " * (len(TIMES_S) + 4) + "|"]
    for gain in GAINS:
        rows = [run(gain, i, delta) for i in range(RUNS)]
        n = min(len(r[1]) for r in rows)
        nees = np.mean([r[1][:n] for r in rows], axis=0)
        t = rows[0][0][:n]
        at = [float(nees[np.argmin(np.abs(t - s))]) for s in TIMES_S]
        conv = [r[2] if r[2] is not None else np.inf for r in rows]
        out["gains"][gain] = {"nees_at": at, "mean": float(nees.mean()),
                              "t_converged": conv, "failed": sum(not r[3] for r in rows)}
        lines.append(f"| {gain:g} | " + " | ".join(f"{v:.2f}" for v in at)
                     + f" | {nees.mean():.2f} | {np.median(conv):.2f}, {max(conv):.2f} s"
                     f" | {out['gains'][gain]['failed']} |")
        print(lines[-1], flush=True)
    (HERE / "noise_consistency.json").write_text(json.dumps(out, indent=1) + "\n")
    (HERE / "noise_consistency.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
