"""NEES of the estimator with odometry noise, in closed loop (issue 13: consistency).

`RUNS` track-A flights of 3 s with ST-MPC and estimation on, each with its true dp drawn
from the estimator's prior N(0, diag(Delta p_max^2)) (truncated to the box P) and its own
noise seed; the state the controller gets has the SITL's odometry noise (`--noise`, as
`flightctl sitl --noise`), and the estimator is told that noise (`odometry_noise_std`).
Per time, the normalised estimation error squared e' P^-1 e (4 dof) averaged over the
runs, against its two-sided 95 % band chi^2(4 RUNS) / RUNS, and per parameter the RMS error
over the runs against the RMS of the filter's std (1 = consistent, < 1 cautious), for:

* `p-only`: the filter on p alone with the noise in R (`ParameterEstimator`, the design
  before the joint filter; ODOMETRY_NOISE_GAIN 1);
* `joint`: what `make_estimator` builds with noise, the filter on (x, p)
  (`flightctl.joint_estimation`), with the default drift allowance `random_walk`;
* `joint, no drift`: the same with random_walk 0 (the true p is constant here).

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
VARIANTS = {"p-only": (estimation.ParameterEstimator, {}),
            "joint": (estimation.make_estimator, {}),
            "joint, no drift": (estimation.make_estimator,
                                {"estimation.random_walk": (0.0, 0.0, 0.0, 0.0)})}


def run(variant: str, i: int, delta: np.ndarray):
    rng = np.random.default_rng(1000 + i)
    dp = np.clip(rng.normal(0.0, delta), -delta, delta)
    build, overrides = VARIANTS[variant]
    ctrl = make_controller("st-mpc", SCENARIO, **{"estimation.enabled": True, **overrides})
    cc = ctrl.scenario.controller
    ctrl.use_estimator(build(SCENARIO.vehicle, ctrl.period_s, cc.param_deviation_max,
                             cc.estimation, odometry_noise_std=NOISE))
    nees, err, std = [], [], []
    p_true = np.array(SCENARIO.vehicle.nominal_params) + dp

    def on_cycle(t, x, u, c):
        e = c.estimator.p_hat - p_true
        nees.append(float(e @ np.linalg.solve(c.estimator.covariance, e)))
        err.append(e)
        std.append(c.estimator.std)
    res = fly(SCENARIO, ctrl, dp=dp, measure=odometry_noise(NOISE, rng), on_cycle=on_cycle)
    e = res.estimation
    return (np.array(res.t), np.array(nees), e["convergence"]["t_converged_s"], res.success,
            np.array(err), np.array(std), e["jumps"])


def main():
    delta = np.array(SCENARIO.controller.param_deviation_max)
    lo, hi = (chi2.ppf(q, 4 * RUNS) / RUNS for q in (0.025, 0.975))
    out = {"noise": NOISE, "runs": RUNS, "band": [lo, hi], "load": os.getloadavg()[0],
           "variants": {}}
    lines = ["# NEES with odometry noise, closed loop (track-A, ST-MPC, 3 s)", "",
             f"Noise {NOISE} (POS m, VEL m/s, QUAT, RATE rad/s), {RUNS} runs with dp from "
             f"the prior, 95 % band of the mean NEES (4 dof): [{lo:.2f}, {hi:.2f}]. "
             f"Load {os.getloadavg()[0]:.1f}. Command: `nice -n 19 python "
             "docs/results/estimation/noise_consistency.py` (the variants: its docstring).",
             "", "| filter | " + " | ".join(f"t = {t} s" for t in TIMES_S)
             + " | mean over the flight | RMS error / RMS std at 0.5 s (gx, gy, gz, m_p) | "
             "at 2.9 s | RMS error at 2.9 s | converged (median, worst) | jumps | failed |",
             "| --- " * (len(TIMES_S) + 8) + "|"]
    for variant in VARIANTS:
        rows = [run(variant, i, delta) for i in range(RUNS)]
        n = min(len(r[1]) for r in rows)
        nees = np.mean([r[1][:n] for r in rows], axis=0)
        t = rows[0][0][:n]
        at = [float(nees[np.argmin(np.abs(t - s))]) for s in TIMES_S]
        conv = [r[2] if r[2] is not None else np.inf for r in rows]
        err = np.sqrt(np.mean([r[4][:n] ** 2 for r in rows], axis=0))
        std = np.sqrt(np.mean([r[5][:n] ** 2 for r in rows], axis=0))
        ratio = {s: (err / std)[np.argmin(np.abs(t - s))] for s in (0.5, 2.9)}
        k_end = np.argmin(np.abs(t - 2.9))
        out["variants"][variant] = {
            "nees_at": at, "mean": float(nees.mean()), "t_converged": conv,
            "failed": sum(not r[3] for r in rows), "jumps": sum(r[6] for r in rows),
            "ratio_0.5": ratio[0.5].tolist(), "ratio_2.9": ratio[2.9].tolist(),
            "rms_error_2.9": err[k_end].tolist()}
        v = out["variants"][variant]
        lines.append(f"| {variant} | " + " | ".join(f"{x:.2f}" for x in at)
                     + f" | {nees.mean():.2f} | "
                     + ", ".join(f"{x:.2f}" for x in ratio[0.5]) + " | "
                     + ", ".join(f"{x:.2f}" for x in ratio[2.9]) + " | "
                     + ", ".join(f"{x:.1e}" for x in err[k_end])
                     + f" | {np.median(conv):.2f}, {max(conv):.2f} s | {v['jumps']} | "
                     f"{v['failed']} |")
        print(lines[-1], flush=True)
    (HERE / "noise_consistency.json").write_text(json.dumps(out, indent=1) + "\n")
    (HERE / "noise_consistency.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
